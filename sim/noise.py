"""Measurement noise: right perturbations ``T <- T Exp(xi)`` of poses (xi = [rot; trans]).

All draws take a ``numpy.random.Generator``; nothing here has a global seed.
"""
from __future__ import annotations

import gtsam
import numpy as np

__all__ = ["perturb", "gaussian_noise", "isotropic_covariance"]


def isotropic_covariance(sigma_rot: float, sigma_trans: float) -> np.ndarray:
    """6x6 covariance diag(sigma_rot^2 I3, sigma_trans^2 I3) in rad and m."""
    return np.diag([sigma_rot ** 2] * 3 + [sigma_trans ** 2] * 3)


def perturb(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Poses (N, 4, 4) right-perturbed by tangent vectors (N, 6): ``T_i Exp(xi_i)``."""
    return np.stack([T_i @ gtsam.Pose3.Expmap(x).matrix() for T_i, x in zip(T, xi)])


def gaussian_noise(T: np.ndarray, cov, rng: np.random.Generator) -> np.ndarray:
    """Poses (N, 4, 4) with Gaussian right-perturbation noise of covariance ``cov``.

    cov: one 6x6 covariance for all poses or (N, 6, 6), in GTSAM's Pose3 tangent.
    """
    T = np.asarray(T, dtype=float)
    n = len(T)
    cov = np.broadcast_to(np.asarray(cov, dtype=float), (n, 6, 6))
    L = _psd_sqrt(cov)
    xi = np.einsum("nij,nj->ni", L, rng.standard_normal((n, 6)))
    return perturb(T, xi)


def _psd_sqrt(c: np.ndarray) -> np.ndarray:
    """Square roots L (L L^T = c) of PSD matrices (..., 6, 6), singular ones allowed."""
    w, V = np.linalg.eigh(c)
    return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]
