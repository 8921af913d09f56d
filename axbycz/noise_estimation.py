"""The residual noise model of a loop calibration, and the estimation of unknown noise levels.

Each measured pose's noise is either given (a covariance), absent (noise-free) or to be
estimated: an isotropic rotation sigma and translation sigma in that pose's tangent,
``Sigma = diag(s_rot^2 I3, s_trans^2 I3)``.  The residual covariance of measurement i is

    Sigma_e,i = P_i + s_rot^2 V_rot,i + s_trans^2 V_trans,i,

with ``P_i`` the first-order propagation of the given covariances and ``V_*,i`` that of
the unit components of the estimated pose (axbycz.factors.loop.residual_covariances).

The two sigmas are variance components, estimated by Foerstner's iteration (the REML fixed
point): ``s_k^2 <- s_k^2 (v^T W V_k W v) / tr(W V_k W Q_vv)`` with W the inverse residual
covariances, v the residuals and ``Q_vv = Sigma_e - J Lambda^-1 J^T`` their covariance; this
removes the degrees of freedom the fit uses (with P = 0 it is the hat-matrix-corrected mean
square of each block).  With a robust loss the measurements flagged as outliers are left out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from axbycz.factors.batch import MeasurementStack
from axbycz.factors.loop import LoopModel, residual_covariances
from axbycz.stats import chi2_quantile

__all__ = ["ResidualNoise", "SIGMA_FLOOR", "initial_sigmas", "variance_components"]

#: Smallest estimated sigmas (noise-free data): rad, m.
SIGMA_FLOOR = np.array([1e-12, 1e-12])

_UNIT = (np.diag([1.0, 1, 1, 0, 0, 0]), np.diag([0.0, 0, 0, 1, 1, 1]))


@dataclass
class ResidualNoise:
    """Residual covariances of N measurements from given and estimated pose noise.

    Parameters
    ----------
    model : LoopModel
    stack : MeasurementStack
        The measured poses (their inverse adjoints are what propagation needs).
    given : dict name -> (N, 6, 6) array or None
    estimated : name of the pose whose noise level is estimated, or None
    """

    model: LoopModel
    stack: MeasurementStack
    given: dict
    estimated: str | None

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
        return residual_covariances(self.model, self._xs(estimates), self.adjoints, self.given)

    def components(self, estimates) -> tuple:
        """(V_rot, V_trans), each (N, 6, 6): the unit noise components of the estimated pose."""
        if self.estimated is None:
            return ()
        xs = self._xs(estimates)
        return tuple(residual_covariances(self.model, xs, self.adjoints,
                                          {self.estimated: np.broadcast_to(u, (self.n, 6, 6))})
                     for u in _UNIT)

    @staticmethod
    def total(P: np.ndarray, components: tuple, sig) -> np.ndarray:
        out = P.copy()
        for s, V in zip(sig if components else (), components):
            out += s ** 2 * V
        return out


def initial_sigmas(vectors: np.ndarray) -> np.ndarray:
    """Robust first guess of (sigma_rot, sigma_trans) of residual vectors (N, 6): the median
    squared norm of each block over the median of chi2_3."""
    med = chi2_quantile(0.5, 3)
    s = [math.sqrt(float(np.median(np.sum(vectors[:, sl] ** 2, axis=1))) / med)
         for sl in (slice(0, 3), slice(3, 6))]
    return np.maximum(np.array(s), SIGMA_FLOOR)


def variance_components(J: np.ndarray, v: np.ndarray, P: np.ndarray, components: tuple,
                        sig: np.ndarray, *, inliers: np.ndarray | None = None,
                        max_iterations: int = 100, tol: float = 1e-7) -> np.ndarray:
    """Foerstner's iteration for (sigma_rot, sigma_trans) at a fixed estimate.

    J: (N, 6, p) unwhitened residual Jacobians, v: (N, 6) residuals, P: (N, 6, 6) known part,
    components: (V_rot, V_trans), sig: starting sigmas, inliers: boolean mask or None.
    """
    if inliers is not None:
        J, v, P = J[inliers], v[inliers], P[inliers]
        components = tuple(V[inliers] for V in components)
    s2 = np.maximum(np.asarray(sig, dtype=float), SIGMA_FLOOR) ** 2
    p = J.shape[-1]
    Jt = np.swapaxes(J, 1, 2)
    for _ in range(max_iterations):
        S = P + s2[0] * components[0] + s2[1] * components[1]
        W = np.linalg.inv(S)
        WJ = W @ J
        Lam = J.reshape(-1, p).T @ WJ.reshape(-1, p)
        Q = S - J @ np.linalg.pinv(Lam) @ Jt                  # residual covariance blocks
        Wv = (W @ v[..., None])[..., 0]
        new = s2.copy()
        for k, V in enumerate(components):
            num = float(np.sum((Wv[:, None, :] @ V @ Wv[:, :, None])))
            den = float(np.einsum("nij,nji->", W @ V @ W, Q))
            if den > 0:
                new[k] = s2[k] * num / den
        new = np.maximum(new, SIGMA_FLOOR ** 2)
        done = np.max(np.abs(new - s2) / s2) < tol
        s2 = new
        if done:
            break
    return np.sqrt(s2)
