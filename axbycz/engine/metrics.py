"""Error measures between estimated and true poses."""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.engine.validation import as_pose3

__all__ = ["pose_errors", "tangent_error", "nees"]


def pose_errors(est, true) -> tuple:
    """The seed paper's eq. (28): (angle of R_est R_true^-1 in rad, |t_est - t_true| in m)."""
    E, T = as_pose3(est), as_pose3(true)
    rot = gtsam.Rot3.Logmap(E.rotation().compose(T.rotation().inverse()))
    return float(np.linalg.norm(rot)), float(np.linalg.norm(E.translation() - T.translation()))


def tangent_error(est, true) -> np.ndarray:
    """xi with ``true = est Exp(xi)``: the error in the covariance's own tangent (rot; trans)."""
    return gtsam.Pose3.Logmap(as_pose3(est).between(as_pose3(true)))


def nees(est, true, cov: np.ndarray) -> float:
    """Normalized estimation error squared ``xi^T cov^-1 xi`` (6 dof if cov is honest)."""
    xi = tangent_error(est, true)
    return float(xi @ np.linalg.solve(cov, xi))
