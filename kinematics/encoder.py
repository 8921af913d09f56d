"""Joint-encoder noise: readings, their covariance, and its first-order effect on flange poses."""
from __future__ import annotations


import numpy as np

__all__ = ["encoder_covariance", "flange_poses_and_covariances"]


def encoder_covariance(sigma, dof: int, name: str = "encoder_sigma") -> np.ndarray:
    """(dof, dof) diagonal covariance of encoder noise: sigma scalar or per joint (rad)."""
    s = np.asarray(sigma, dtype=float)
    if s.ndim == 0:
        s = np.full(dof, float(s))
    if s.shape != (dof,):
        raise ValueError(f"{name}: expected a scalar or {dof} per-joint sigmas, got shape {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"{name}: sigmas must be finite and non-negative, got {s.tolist()}")
    return np.diag(s ** 2)


def flange_poses_and_covariances(arm, q: np.ndarray, cov_q: np.ndarray) -> tuple:
    """Flange poses (n, 4, 4), body Jacobians (n, 6, dof) and the propagated covariances
    ``J Sigma_q J^T`` (n, 6, 6) in GTSAM's Pose3 tangent (rotation first, right perturbation)."""
    T = np.empty((len(q), 4, 4))
    J = np.empty((len(q), 6, arm.dof))
    for i, qi in enumerate(q):
        T[i], J[i] = arm.fk_and_jacobian(qi)
    return T, J, J @ cov_q @ np.swapaxes(J, 1, 2)
