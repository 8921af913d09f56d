"""Restricted maximum likelihood (REML) of variance components on matrices: the scoring
system, the non-negative Fisher scoring of :func:`variance_components` and the score test of
one more component (:func:`component_score`).

The residual covariance of measurement i is ``S_i = P_i + sum_k theta_k V_k,i`` (P: the given
part, V: the unit components, axbycz.engine.noise_estimation builds both).  A leaf of numpy, scipy's
NNLS and axbycz.engine.stats: it knows matrices, not poses or components.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from axbycz.engine.stats import chi2_sf, norm_isf

__all__ = ["THETA_FLOOR", "CAP_FACTOR", "total_covariance", "variance_components", "component_score",
           "scoring_sums", "scoring_solution"]

#: Smallest variance component (a sigma of 1e-12 rad or m: noise-free data).
THETA_FLOOR = 1e-24
#: No component's variance exceeds this multiple of its block's residual variance (per axis,
#: corrected for the degrees of freedom the fit uses): more is noise the residuals do not hold.
CAP_FACTOR = 10.0


def total_covariance(P: np.ndarray, V: np.ndarray, theta) -> np.ndarray:
    """(N, 6, 6) ``P + sum_k theta_k V_k``."""
    if len(V) == 0:
        return P.copy()
    return P + np.einsum("k,knij->nij", np.asarray(theta, dtype=float), V)


def _pair_traces(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """sum_n tr(X_k,n Y_l,n) for stacks (K, N, 6, 6): one matrix product."""
    K = len(X)
    return X.reshape(K, -1) @ np.swapaxes(Y, -1, -2).reshape(len(Y), -1).T


def _reml(J, v, P, V, theta, system: bool = True, extra=None):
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
    S = total_covariance(P, V, theta)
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
    if extra is not None:                  # the information of priors on the parameters
        Lam = Lam + extra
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
    if np.any(P):
        # P as one more (fixed, theta 0) component: F[k, K] = tr(R V_k R P), the part of E Q it adds
        _, F, b = _reml(J, v, P, np.concatenate([V, P[None]]), np.r_[theta, 0.0])
        if F is None:
            return float("nan"), float("nan")
        PV = F[:K, K]                          # tr(R V_j R P): P's part of E Q_j and of Q_j
        F, b = F[:K, :K], b[:K]
    else:
        _, F, b = _reml(J, v, P, V, theta)
        if F is None:
            return float("nan"), float("nan")
        PV = np.zeros(K)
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


def scoring_sums(v: np.ndarray, P: np.ndarray, V: np.ndarray, theta) -> tuple:
    """The Fisher-scoring system ``F theta = b`` of the maximum-likelihood variance components
    at fixed residuals, as sums over measurements (so that sets of measurements add):
    ``F_kl = sum_n tr(W V_k W V_l)``, ``b_k = sum_n (v^T W V_k W v - tr(W V_k W P))`` with
    ``W = (P + sum theta V)^-1``.  v (N, 6), P (N, 6, 6), V (K, N, 6, 6).  It is the REML system
    of :func:`variance_components` without the projection on the fit (its terms are of order
    p / N: for residuals at an estimate held from many more measurements).  (F (K, K), b (K,))."""
    W = np.linalg.inv(total_covariance(P, V, theta))
    W = 0.5 * (W + np.swapaxes(W, -1, -2))
    X = W[None] @ V                                       # W V_k
    Wv = (W @ v[..., None])[..., 0]
    b = np.sum((V @ Wv[None, ..., None])[..., 0] * Wv[None], axis=(1, 2))
    if np.any(P):
        b -= _pair_traces(X, (W @ P)[None])[:, 0]
    F = _pair_traces(X, X)
    return 0.5 * (F + F.T), b


def scoring_solution(F: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The non-negative solution (each at least THETA_FLOOR) of a scoring system ``F theta = b``
    (:func:`scoring_sums`): one Fisher-scoring step from the ``theta`` the sums were taken at."""
    return np.maximum(_nonnegative_solve(F, b), THETA_FLOOR)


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


def _apply_floors(theta: np.ndarray, floors, bounds=None) -> np.ndarray:
    """theta within [floor, cap]: THETA_FLOOR, the sensor's relative floor, CAP_FACTOR."""
    theta = np.maximum(theta, THETA_FLOOR)
    if bounds is not None:
        lo, hi = bounds
        theta = np.minimum(np.maximum(theta, lo), hi)
    return theta


def variance_components(J: np.ndarray, v: np.ndarray, P: np.ndarray, V: np.ndarray,
                        theta0, *, inliers: np.ndarray | None = None, floors=None,
                        max_iterations: int = 50, tol: float = 1e-2, extra: np.ndarray | None = None) -> tuple:
    """REML estimates of theta (K,) at a fixed estimate, by non-negative Fisher scoring.

    J: (N, 6, p) unwhitened residual Jacobians, v: (N, 6) residuals, P: (N, 6, 6) known
    part, V: (K, N, 6, 6) unit components, theta0: starting values, inliers: boolean mask
    of the measurements to use (None: all), floors: (block, relative floor) from
    axbycz.engine.noise_estimation.component_floors (None: only THETA_FLOOR).  Stops when every sigma moves by
    less than ``tol`` of the largest sigma of its block.  extra: (p, p) information of priors on
    the parameters (held components, priors: axbycz.engine.constraints), added to J^T W J.
    Returns (theta, cov(theta), iterations).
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
    ll, F, b = _reml(J, v, P, V, theta, extra=extra)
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
            ll_new, F_new, b_new = _reml(J, v, P, V, new, extra=extra)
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
