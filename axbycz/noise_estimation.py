"""The residual noise model of a loop calibration, and the estimation of unknown noise levels.

Each measured pose's noise is either given (a covariance), absent (noise-free) or estimated.
An estimated pose has *components*: an isotropic rotation and an isotropic translation
variance in that pose's own tangent (right perturbation), ``Sigma = diag(s_rot^2 I3,
s_trans^2 I3)``; with ``noise_model="per_axis"`` the sensor pose B has one variance per axis
of its tangent instead (rotation x, y, z and translation x, y, z of B's own frame, the frame
of the target).  The residual covariance of measurement i is

    Sigma_e,i = P_i + sum_k theta_k V_k,i,

with ``P_i`` the first-order propagation of the given covariances and ``V_k,i`` that of the
unit covariance of component k (axbycz.factors.loop.residual_covariances).

The theta_k are variance components estimated by restricted maximum likelihood (REML,
Fisher scoring): ``sum_l tr(R V_k R V_l) theta_l = (R v)^T V_k (R v) - tr(R V_k R P)`` with
``W = Sigma_e^-1``, v the residuals at the estimate and ``R = W - W J Lambda^-1 J^T W``, so
the degrees of freedom the fit uses are removed.  The scoring step is solved under
``theta >= 0`` (a non-negative least-squares form of the same equations).

Components the data cannot separate are pooled.  Isotropic translation noise of A, B and C
propagates to the same residual covariance (``s^2 I`` in the translation block), so their
translation components are always one pooled component.  Rotation components differ only
through the lever arms they create; a component whose REML standard error exceeds
``POOL_REL_SE`` times the total variance of its block is merged with the component it is
most confounded with (equal split between the members).  A pooled component's sigma is the
root-sum-square of its members' sigmas.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import nnls

from axbycz.factors.measurements import MeasurementStack
from axbycz.factors.loop import SCALE, LoopModel
from axbycz.factors.evaluation import noise_transfers, residual_covariances
from axbycz.stats import chi2_sf, norm_isf

__all__ = ["NoiseComponent", "ResidualNoise", "component_sigmas", "THETA_FLOOR",
           "POOL_REL_SE", "DOF_PER_COMPONENT", "BASE_FLOOR", "NOISE_MODELS",
           "candidate_components", "variance_components", "pool_step", "pool_to_budget",
           "component_floors", "component_score"]

#: Smallest variance component (a sigma of 1e-12 rad or m: noise-free data).
THETA_FLOOR = 1e-24
#: A component whose REML standard error exceeds this fraction of its block's total
#: variance is not separable from the others of that block and is pooled.
POOL_REL_SE = 0.5
#: Residual degrees of freedom needed per estimated component; with fewer, components are
#: pooled beforehand (arms first, then everything of a block).
DOF_PER_COMPONENT = 20
#: No component's variance exceeds this multiple of its block's residual variance (per axis,
#: corrected for the degrees of freedom the fit uses): more is noise the residuals do not hold.
CAP_FACTOR = 10.0
#: The sensor's components keep at least this fraction of their block's residual variance
#: (per axis, corrected for the fit's degrees of freedom): at a boundary estimate the lever
#: arms of the other poses' rotation noise could otherwise stand in for all translation
#: noise and leave translations nearly exact (NEES of 100+ seen at N = 10 without it).
BASE_FLOOR = 0.05
NOISE_MODELS = ("isotropic", "per_axis", "camera")
#: The camera model's components of the sensor pose (a target seen by a camera, as PnP
#: gives it): noise in the camera frame, rotation and lateral translation growing as the
#: target's distance d, depth (along the line of sight) as d^2 (the PnP Cramer-Rao bound's
#: shape; variances relative to the median distance).
CAMERA_SHAPES = ("rot", "lateral", "depth")

_KIND_SLICE = {"rotation": slice(0, 3), "translation": slice(3, 6)}


@dataclass(frozen=True)
class NoiseComponent:
    """One variance component: a block (rotation or translation) of one or more poses.

    ``axis`` is None for an isotropic block, else 0, 1, 2 (an axis of the pose's own
    tangent).  ``poses`` has several members when the data cannot tell them apart.
    """

    kind: str
    poses: tuple
    axis: int | None = None
    #: None, or one of CAMERA_SHAPES: the camera model's component of the sensor pose
    shape: str | None = None

    @property
    def name(self) -> str:
        ax = "" if self.axis is None else "_" + "xyz"[self.axis]
        if self.shape is not None:
            growth = "d^2" if self.shape == "depth" else "d"
            what = "rot" if self.shape == "rot" else f"tra_{self.shape}"
            return f"{'+'.join(self.poses)} {what} (camera, ~{growth})"
        return f"{'+'.join(self.poses)} {self.kind[:3]}{ax}"

    @property
    def pooled(self) -> bool:
        return len(self.poses) > 1

    @property
    def columns(self) -> slice:
        """Tangent coordinates (rotation first) of each member pose that this component's noise
        moves: its unit covariance is the identity on them."""
        sl = _KIND_SLICE[self.kind]
        return sl if self.axis is None else slice(sl.start + self.axis, sl.start + self.axis + 1)



def candidate_components(estimated: tuple, noise_model: str = "isotropic",
                         sensor: str = "B") -> list:
    """The components to estimate for the poses ``estimated`` (before data-driven pooling).

    Translation components of isotropic poses are pooled from the start (identical residual
    covariances).  With ``noise_model="per_axis"`` the ``sensor`` pose gets per-axis
    components and the other poses' isotropic translation is pooled into its axes.  With
    ``noise_model="camera"`` the sensor pose gets the three camera components (CAMERA_SHAPES)
    and the others' translations are pooled among themselves.
    """
    if noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model must be one of {NOISE_MODELS}, got {noise_model!r}")
    estimated = tuple(estimated)
    if not estimated:
        return []
    if noise_model == "camera" and sensor in estimated:
        others = tuple(p for p in estimated if p != sensor)
        comps = [NoiseComponent("rotation", (sensor,), shape="rot")]
        comps += [NoiseComponent("rotation", (pose,)) for pose in others]
        comps += [NoiseComponent("translation", (sensor,), shape="lateral"),
                  NoiseComponent("translation", (sensor,), shape="depth")]
        if others:
            comps.append(NoiseComponent("translation", others))
        return comps
    per_axis = noise_model == "per_axis" and sensor in estimated
    comps = []
    for pose in estimated:
        if per_axis and pose == sensor:
            comps += [NoiseComponent("rotation", (pose,), a) for a in range(3)]
        else:
            comps.append(NoiseComponent("rotation", (pose,)))
    if per_axis:
        others = tuple(p for p in estimated if p != sensor)
        comps += [NoiseComponent("translation", (sensor,) + others, a) for a in range(3)]
    else:
        comps.append(NoiseComponent("translation", estimated))
    return comps


@dataclass
class ResidualNoise:
    """Residual covariances of N measurements from given and estimated pose noise.

    Parameters
    ----------
    model : LoopModel
    stack : MeasurementStack
        The measured poses (their inverse adjoints are what propagation needs).
    given : dict name -> (N, 6, 6) array or None
    components : list of NoiseComponent (estimated), possibly empty
    """

    model: LoopModel
    stack: MeasurementStack
    given: dict
    components: list = field(default_factory=list)

    def __post_init__(self):
        self.n = self.stack.n
        self.adjoints = self.stack.inv_adjoints
        self.has_given = any(c is not None for c in self.given.values())

    def _xs(self, estimates):
        return [estimates[name] for name in self.model.unknowns]

    def propagated(self, estimates) -> np.ndarray:
        """(N, 6, 6) residual covariance of the given noise at reference ``estimates``."""
        if not self.has_given:
            return np.zeros((self.n, 6, 6))
        return residual_covariances(self.model, self._xs(estimates), self.stack, self.given,
                                    scale=estimates.get(SCALE))

    def component_matrices(self, estimates, components=None) -> np.ndarray:
        """(K, N, 6, 6): each component's unit residual covariance (mean over its members)."""
        components = self.components if components is None else components
        T = noise_transfers(self.model, self._xs(estimates), self.stack, scale=estimates.get(SCALE))
        out = np.zeros((len(components), self.n, 6, 6))
        for k, c in enumerate(components):
            for pose in c.poses:
                if c.shape is not None:
                    U = camera_unit_covariances(self.stack.matrices[pose], c.shape)
                    out[k] += T[pose] @ U @ np.swapaxes(T[pose], 1, 2)
                    continue
                Tc = T[pose][:, :, c.columns]            # T U T^T for a 0/1 diagonal U
                out[k] += Tc @ np.swapaxes(Tc, 1, 2)
            out[k] /= len(c.poses)
        return out

    def transfers(self, estimates) -> dict:
        """name -> (N, 6, 6): how each measured pose's noise enters the residual at ``estimates``
        (noise_transfers)."""
        return noise_transfers(self.model, self._xs(estimates), self.stack, scale=estimates.get(SCALE))

    def pose_covariances(self, pose: str, components, theta) -> np.ndarray:
        """(N, 6, 6) covariance of measured ``pose``'s own noise per measurement, in its right
        tangent ([rot; trans], rad and m): the given part plus each estimated component that
        holds it (a pooled component's variance shared equally among its poses, as in
        component_matrices)."""
        out = np.zeros((self.n, 6, 6)) if self.given.get(pose) is None else np.array(self.given[pose], dtype=float)
        for k, c in enumerate(components):
            if pose not in c.poses:
                continue
            if c.shape is not None:
                U = camera_unit_covariances(self.stack.matrices[pose], c.shape)
            else:
                U = np.zeros((6, 6))
                U[c.columns, c.columns] = np.eye(c.columns.stop - c.columns.start)
            out += float(theta[k]) * U / len(c.poses)
        return out

    @staticmethod
    def total(P: np.ndarray, V: np.ndarray, theta) -> np.ndarray:
        """P + sum_k theta_k V_k."""
        if len(V) == 0:
            return P.copy()
        return P + np.einsum("k,knij->nij", np.asarray(theta, dtype=float), V)


def camera_unit_covariances(B: np.ndarray, shape: str) -> np.ndarray:
    """(N, 6, 6) unit covariance, in the right tangent of the target pose B (target in the
    camera frame), of one camera component: noise of the target about and along its own origin
    in the camera's axes (``B Exp(xi)`` with ``xi = [R_B^T w; R_B^T v]``; the shape of PnP's
    error, whose rotation and translation are nearly uncorrelated there), with covariance
    ``(d/d0)^2 I`` on the rotation ("rot"), ``(d/d0)^2 (I - u u^T)`` on the translation across
    the line of sight u ("lateral") or ``(d/d0)^4 u u^T`` along it ("depth"); d the target's
    distance, d0 the median."""
    R, t = B[:, :3, :3], B[:, :3, 3]
    d = np.linalg.norm(t, axis=1)
    d0 = max(float(np.median(d)), 1e-12)
    r = np.maximum(d, 1e-12) / d0
    u = t / np.maximum(d, 1e-12)[:, None]
    U = np.zeros((len(B), 6, 6))
    if shape == "rot":
        U[:, :3, :3] = np.eye(3) * (r ** 2)[:, None, None]
        return U
    if shape == "lateral":
        E = (np.eye(3) - u[:, :, None] * u[:, None, :]) * (r ** 2)[:, None, None]
    elif shape == "depth":
        E = u[:, :, None] * u[:, None, :] * (r ** 4)[:, None, None]
    else:
        raise ValueError(f"camera component shape must be one of {CAMERA_SHAPES}, got {shape!r}")
    U[:, 3:, 3:] = np.swapaxes(R, 1, 2) @ E @ R
    return U


def component_sigmas(theta: np.ndarray, theta_cov: np.ndarray) -> tuple:
    """(sigma, standard error of sigma) of each variance component (delta method; inf at 0)."""
    sigma = np.sqrt(np.maximum(theta, 0.0))
    se_theta = np.sqrt(np.maximum(np.diag(theta_cov), 0.0)) if len(theta) else np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        se = np.where(sigma > 0, se_theta / (2 * sigma), np.inf)
    return sigma, se


def _pair_traces(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """sum_n tr(X_k,n Y_l,n) for stacks (K, N, 6, 6): one matrix product."""
    K = len(X)
    return X.reshape(K, -1) @ np.swapaxes(Y, -1, -2).reshape(len(Y), -1).T


def _reml(J, v, P, V, theta, system: bool = True):
    """REML log-likelihood (up to a constant) at ``theta`` and, with ``system``, the scoring
    system ``F theta = b`` (F_kl = tr(R V_k R V_l)) at a fixed linearization.

    ``loglik = -0.5 (log det S + log det Lambda + v^T W v - g^T Lambda^-1 g)``, g = J^T W v.
    With ``R = W - M``, ``M = W J Li J^T W`` (Li = Lambda^-1) and block-diagonal V_k:
    ``tr(R A R B) = sum_n tr(W A W B) - 2 sum_n tr(W A M_nn B) + tr(Li G_A Li G_B)``,
    ``G_A = J^T W A W J``; only M's diagonal blocks are needed.  Returns (loglik, F, b), with
    loglik = -inf (and F, b None) where S or Lambda is singular.
    """
    p = J.shape[-1]
    K = len(V)
    S = ResidualNoise.total(P, V, theta)
    sign, logdet = np.linalg.slogdet(S)
    if np.any(sign <= 0):
        return -np.inf, None, None
    try:
        W = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return -np.inf, None, None
    W = 0.5 * (W + np.swapaxes(W, -1, -2))
    WJ = W @ J
    WJf = WJ.reshape(-1, p)
    Lam = J.reshape(-1, p).T @ WJf
    Lam = 0.5 * (Lam + Lam.T)
    try:
        Lc = np.linalg.cholesky(Lam)
    except np.linalg.LinAlgError:
        return -np.inf, None, None
    logdet_lam = 2.0 * float(np.sum(np.log(np.diag(Lc))))
    Lci = np.linalg.inv(Lc)
    Li = Lci.T @ Lci
    Wv = (W @ v[..., None])[..., 0]
    g = WJf.T @ v.reshape(-1)
    ll = -0.5 * (float(np.sum(logdet)) + logdet_lam + float(np.sum(v * Wv)) - float(g @ Li @ g))
    if not system:
        return ll, None, None
    M = WJ @ Li @ np.swapaxes(WJ, 1, 2)                    # diagonal blocks of W J Li J^T W
    X = W[None] @ V                                       # (K, N, 6, 6): W V_k
    Y = M[None] @ V                                       # M V_k
    T = (V @ WJ[None]).reshape(K, -1, p)                  # V_k W J
    GL = (WJf.T[None] @ T) @ Li                           # G_k Li
    F = _pair_traces(X, X) - 2 * _pair_traces(X, Y) + _pair_traces(GL, GL)
    Rv = Wv - (WJ @ (Li @ g))                             # R v: v need not be the GLS residual
    b = np.sum((V @ Rv[None, ..., None])[..., 0] * Rv[None], axis=(1, 2))
    if np.any(P):
        XP, YP = (W @ P)[None], (M @ P)[None]
        GPL = (WJf.T @ (P @ WJ).reshape(-1, p)) @ Li
        b -= (_pair_traces(X, XP)[:, 0] - _pair_traces(X, YP)[:, 0] - _pair_traces(Y, XP)[:, 0]
              + _pair_traces(GL, GPL[None])[:, 0])
    return ll, 0.5 * (F + F.T), b


def component_score(J, v, P, V, theta, k: int) -> tuple:
    """The REML score test of variance component ``k`` at 0 (``theta[k] == 0``), the others at
    ``theta``: (z, p), p the one-sided p-value (large z, small p: the residuals hold that
    component).  J (N, 6, p), v (N, 6), P (N, 6, 6), V (K, N, 6, 6).

    The statistic is the quadratic form ``Q = v^T R V_k R v`` (R the REML projection at the
    noise ``S = P + sum theta V``), with the nuisance components' score projected out
    (``s = Q - E Q - F_kr F_rr^-1 s_r``, F the scoring system of :func:`_reml`).  Under the
    model Q has mean ``tr(R V_k R S)`` and the projected score variance ``2 (F_kk - F_kr F_rr^-1
    F_rk)``; a quadratic form in Gaussian residuals, it is referred to the scaled chi-square of
    that mean and variance (Satterthwaite: right-skewed, as Q is, where the normal
    approximation of the score test is not at N of a few dozen).  z = the normal quantile of p.
    (nan, nan) where the system is singular."""
    theta = np.asarray(theta, dtype=float)
    K = len(theta)
    # P as one more (fixed, theta 0) component: F[k, K] = tr(R V_k R P), the part of E Q it adds
    _, F, b = _reml(J, v, P, np.concatenate([V, P[None]]), np.r_[theta, 0.0])
    if F is None:
        return float("nan"), float("nan")
    PV = F[:K, K]                              # tr(R V_j R P): P's part of E Q_j and of Q_j
    F, b = F[:K, :K], b[:K]
    score = b - F @ theta                      # Q_j - E Q_j (b is Q_j less P's part)
    mean = float((F @ theta)[k] + PV[k])
    rest = [j for j in range(K) if j != k]
    eff, s = float(F[k, k]), float(score[k])
    if rest:
        Frr, Fkr = F[np.ix_(rest, rest)], F[k, rest]
        eff -= float(Fkr @ np.linalg.lstsq(Frr, Fkr, rcond=None)[0])
        s -= float(Fkr @ np.linalg.lstsq(Frr, score[rest], rcond=None)[0])
    if not (eff > 0 and mean > 0):
        return float("nan"), float("nan")
    a, dof = eff / mean, mean ** 2 / eff
    p = chi2_sf(max(mean + s, 0.0) / a, dof)
    return (norm_isf(p) if 0.0 < p < 1.0 else (np.inf if p == 0.0 else -np.inf)), p


def _nonnegative_solve(F: np.ndarray, b: np.ndarray) -> np.ndarray:
    """argmin_{theta >= 0} 0.5 theta^T F theta - b^T theta (F symmetric positive definite)."""
    dF = np.diag(F)
    scale = np.sqrt(np.maximum(dF, 1e-12 * max(float(dF.max()), 1e-300)))
    Fs = F / np.outer(scale, scale)
    w, U = np.linalg.eigh(Fs)
    w = np.maximum(w, 1e-12 * max(w[-1], 1e-300))
    Lt = (U * np.sqrt(w)).T                               # Lt^T Lt = Fs
    rhs = (U / np.sqrt(w)).T @ (b / scale)
    x, _ = nnls(Lt, rhs)
    return x / scale


def component_floors(components: list, sensor: str = "B") -> tuple:
    """(block index (K,), relative floor (K,)): 0/1 for rotation/translation; BASE_FLOOR for
    the sensor's components (they alone span their block), 0 for the others.  Per-axis
    components share the floor of their block equally."""
    block = np.array([0 if c.kind == "rotation" else 1 for c in components], dtype=int)
    share = {None: 1.0, "rot": 1.0, "lateral": 2 / 3, "depth": 1 / 3}
    rel = np.array([(BASE_FLOOR * share[c.shape] if c.axis is None else BASE_FLOOR / 3) if sensor in c.poses
                    else 0.0 for c in components])
    return block, rel


def _apply_floors(theta: np.ndarray, floors, bounds=None) -> np.ndarray:
    """theta within [floor, cap]: THETA_FLOOR, the sensor's relative floor, CAP_FACTOR."""
    theta = np.maximum(theta, THETA_FLOOR)
    if bounds is not None:
        lo, hi = bounds
        theta = np.minimum(np.maximum(theta, lo), hi)
    return theta


def variance_components(J: np.ndarray, v: np.ndarray, P: np.ndarray, V: np.ndarray,
                        theta0, *, inliers: np.ndarray | None = None, floors=None,
                        max_iterations: int = 50, tol: float = 1e-2) -> tuple:
    """REML estimates of theta (K,) at a fixed estimate, by non-negative Fisher scoring.

    J: (N, 6, p) unwhitened residual Jacobians, v: (N, 6) residuals, P: (N, 6, 6) known
    part, V: (K, N, 6, 6) unit components, theta0: starting values, inliers: boolean mask
    of the measurements to use (None: all), floors: (block, relative floor) from
    :func:`component_floors` (None: only THETA_FLOOR).  Stops when every sigma moves by
    less than ``tol`` of the largest sigma of its block.  Returns (theta, cov(theta),
    iterations).
    """
    if inliers is not None:
        J, v, P, V = J[inliers], v[inliers], P[inliers], V[:, inliers]
    theta0 = np.asarray(theta0, dtype=float)
    block = floors[0] if floors is not None else np.arange(len(theta0))
    caps = None
    if floors is not None:
        dof_frac = max(1.0 - J.shape[-1] / (6.0 * len(v)), 1e-3)
        raw = np.array([float(np.mean(np.sum(v[:, sl] ** 2, axis=1))) / 3 / dof_frac
                        for sl in (slice(0, 3), slice(3, 6))])[block]
        caps = (np.maximum(floors[1] * raw, THETA_FLOOR), CAP_FACTOR * np.maximum(raw, THETA_FLOOR))
    theta = _apply_floors(theta0.copy(), floors, caps)
    it, step = 0, 0.5
    ll, F, b = _reml(J, v, P, V, theta)
    for it in range(1, max_iterations + 1):
        if F is None:                 # residual covariance singular (noise-free data)
            break
        target = _apply_floors(_nonnegative_solve(F, b), floors, caps)
        # Fisher scoring can overshoot when components are confounded: halve the step until
        # the REML likelihood does not decrease (a convex combination stays feasible); the
        # step length carries over, doubling after each accepted step
        step = min(1.0, 2 * step)
        while True:
            new = _apply_floors(theta + step * (target - theta), floors, caps)
            ll_new, F_new, b_new = _reml(J, v, P, V, new)
            if ll_new >= ll - 1e-9 * abs(ll) or step < 1e-3 or _settled(theta, new, block, tol):
                break
            step *= 0.5
        done = _settled(theta, new, block, tol)
        theta, ll, F, b = new, ll_new, F_new, b_new
        if done:
            break
    if F is None:
        return theta, np.full((len(theta), len(theta)), np.inf), it
    # the Fisher information of theta is F / 2
    cov = 2.0 * np.linalg.pinv(F)
    return theta, cov, it


def _settled(old: np.ndarray, new: np.ndarray, block: np.ndarray, tol: float) -> bool:
    """Every sigma moved by at most ``tol`` of the largest sigma of its block."""
    s_old, s_new = np.sqrt(old), np.sqrt(new)
    ref = np.array([s_new[block == block[k]].max() for k in range(len(new))])
    return bool(np.all(np.abs(s_new - s_old) <= tol * ref))


def pool_to_budget(components: list, theta: np.ndarray, dof: int, sensor: str = "B") -> tuple:
    """Pool rotation components until at most ``max(2, dof // DOF_PER_COMPONENT)`` remain:
    first the isotropic rotations of the poses other than the sensor (the arms), then those
    with the sensor's isotropic rotation."""
    budget = max(2, dof // DOF_PER_COMPONENT)
    components, theta = list(components), np.asarray(theta, dtype=float)
    while len(components) > budget:
        iso = [k for k, c in enumerate(components) if c.kind == "rotation" and c.axis is None and c.shape is None]
        others = [k for k in iso if sensor not in components[k].poses]
        pair = others[:2] if len(others) >= 2 else iso[:2]
        if len(pair) < 2:
            break
        k, l = pair
        merged = NoiseComponent("rotation", tuple(dict.fromkeys(components[k].poses + components[l].poses)))
        keep = [j for j in range(len(components)) if j not in (k, l)]
        components = [components[j] for j in keep] + [merged]
        theta = np.r_[theta[keep], theta[k] + theta[l]]
    return components, theta


def pool_step(components: list, theta: np.ndarray, theta_cov: np.ndarray):
    """Merge the most confounded pair of one block whose split the data cannot resolve.

    A block is the rotation (or translation) components; one whose standard error exceeds
    ``POOL_REL_SE`` times the block's total variance is not separable.  Of the pairs with
    the same axis that include such a component, the one whose estimates are most
    negatively correlated is merged.  Returns (components, theta) after one merge, or None
    when nothing is to be merged.
    """
    se = np.sqrt(np.maximum(np.diag(theta_cov), 0.0))
    best = None
    for kind in ("rotation", "translation"):
        group = [k for k, c in enumerate(components) if c.kind == kind]
        total = max(float(np.sum(theta[group])), THETA_FLOOR)
        bad = {k for k in group if se[k] > POOL_REL_SE * total}
        for a, k in enumerate(group):
            for l in group[a + 1:]:
                if components[k].axis != components[l].axis or not ({k, l} & bad) \
                        or components[k].shape is not None or components[l].shape is not None:
                    continue
                r = theta_cov[k, l] / max(se[k] * se[l], 1e-300)
                if best is None or r < best[0]:
                    best = (r, k, l)
    if best is None:
        return None
    _, k, l = best
    a, b = components[k], components[l]
    merged = NoiseComponent(a.kind, tuple(dict.fromkeys(a.poses + b.poses)), a.axis)
    keep = [j for j in range(len(components)) if j not in (k, l)]
    return [components[j] for j in keep] + [merged], np.r_[theta[keep], theta[k] + theta[l]]
