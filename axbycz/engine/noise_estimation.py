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
Fisher scoring, in axbycz.engine.reml): ``sum_l tr(R V_k R V_l) theta_l = (R v)^T V_k (R v) - tr(R V_k R P)`` with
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

from axbycz.factors.measurements import MeasurementStack
from axbycz.factors.loop import SCALE, LoopModel
from axbycz.factors.evaluation import noise_transfers, residual_covariances
from axbycz.engine.reml import THETA_FLOOR, total_covariance

__all__ = ["NoiseComponent", "ResidualNoise", "component_sigmas",
           "POOL_REL_SE", "DOF_PER_COMPONENT", "BASE_FLOOR", "NOISE_MODELS",
           "candidate_components", "pool_step", "pool_to_budget", "component_floors"]

#: A component whose REML standard error exceeds this fraction of its block's total
#: variance is not separable from the others of that block and is pooled.
POOL_REL_SE = 0.5
#: Residual degrees of freedom needed per estimated component; with fewer, components are
#: pooled beforehand (arms first, then everything of a block).
DOF_PER_COMPONENT = 20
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
        """P + sum_k theta_k V_k (axbycz.engine.reml.total_covariance)."""
        return total_covariance(P, V, theta)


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


def component_floors(components: list, sensor: str = "B") -> tuple:
    """(block index (K,), relative floor (K,)): 0/1 for rotation/translation; BASE_FLOOR for
    the sensor's components (they alone span their block), 0 for the others.  Per-axis
    components share the floor of their block equally."""
    block = np.array([0 if c.kind == "rotation" else 1 for c in components], dtype=int)
    share = {None: 1.0, "rot": 1.0, "lateral": 2 / 3, "depth": 1 / 3}
    rel = np.array([(BASE_FLOOR * share[c.shape] if c.axis is None else BASE_FLOOR / 3) if sensor in c.poses
                    else 0.0 for c in components])
    return block, rel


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
                with np.errstate(invalid="ignore"):
                    r = theta_cov[k, l] / max(se[k] * se[l], 1e-300)
                if not np.isfinite(r):            # no information on either (inf / inf): wholly confounded
                    r = -1.0
                if best is None or r < best[0]:
                    best = (r, k, l)
    if best is None:
        return None
    _, k, l = best
    a, b = components[k], components[l]
    merged = NoiseComponent(a.kind, tuple(dict.fromkeys(a.poses + b.poses)), a.axis)
    keep = [j for j in range(len(components)) if j not in (k, l)]
    return [components[j] for j in keep] + [merged], np.r_[theta[keep], theta[k] + theta[l]]
