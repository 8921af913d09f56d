"""Joint-encoder noise: readings, their covariance, and its first-order effect on flange poses."""
from __future__ import annotations


import numpy as np

__all__ = ["encoder_covariance", "flange_poses_and_covariances"]


#: The largest plausible encoder sigma per joint (rad, or m for a prismatic joint): encoders
#: resolve 1e-4 rad and better, and at 0.03 rad the first-order propagation of their noise is
#: already at its limit (tests/test_joints.py); beyond 0.1 a value is a unit mistake (degrees).
ENCODER_SIGMA_MAX = 0.1


def encoder_covariance(sigma, dof: int, name: str = "encoder_sigma") -> np.ndarray:
    """(dof, dof) diagonal covariance of encoder noise: sigma scalar or per joint (rad)."""
    s = np.asarray(sigma, dtype=float)
    if s.ndim == 0:
        s = np.full(dof, float(s))
    if s.shape != (dof,):
        raise ValueError(f"{name}: expected a scalar or {dof} per-joint sigmas, got shape {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"{name}: sigmas must be finite and non-negative, got {s.tolist()}")
    if np.any(s > ENCODER_SIGMA_MAX):
        raise ValueError(f"{name}: {float(s.max()):.3g} per joint is no encoder's noise (at most {ENCODER_SIGMA_MAX:g} "
                         f"rad, {np.degrees(ENCODER_SIGMA_MAX):.3g} deg, or {ENCODER_SIGMA_MAX:g} m for a prismatic "
                         f"joint): sigmas are in radians and metres; degrees? pass np.radians(...)")
    return np.diag(s ** 2)


def flange_poses_and_covariances(arm, q: np.ndarray, cov_q: np.ndarray) -> tuple:
    """Flange poses (n, 4, 4), body Jacobians (n, 6, dof) and the propagated covariances
    ``J Sigma_q J^T`` (n, 6, 6) in GTSAM's Pose3 tangent (rotation first, right perturbation)."""
    T = np.empty((len(q), 4, 4))
    J = np.empty((len(q), 6, arm.dof))
    for i, qi in enumerate(q):
        T[i], J[i] = arm.fk_and_jacobian(qi)
    return T, J, J @ cov_q @ np.swapaxes(J, 1, 2)
