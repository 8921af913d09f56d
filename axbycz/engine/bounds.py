"""Fisher information and the Cramer-Rao bound of AXB=YCZ at given (true) unknowns.

For Gaussian measurement noise of covariances cov_A, cov_B, cov_C (right perturbations),
the information is ``sum_i J_i^T Sigma_e,i^-1 J_i`` with J_i the loop Jacobian at the
unknowns and Sigma_e,i the propagated residual covariance (axbycz.factors.loop); its inverse
bounds the covariance of any unbiased estimator, to first order.  For non-Gaussian noise of
the same covariance (e.g. the paper's uniform noise) it is the bound of estimators linear in
the noise, not a strict CRLB.
"""
from __future__ import annotations

import numpy as np

from axbycz.factors.axbycz import AXBYCZ
from axbycz.engine.residuals import residuals_and_jacobians
from axbycz.engine.noise_estimation import ResidualNoise
from axbycz.factors.measurements import measurement_stack
from axbycz.engine.validation import as_covariances, as_pose3, as_pose_array, check_same_length

__all__ = ["fisher_information", "crlb", "crlb_sigmas"]


def fisher_information(A, B, C, X, Y, Z, *, cov_A=None, cov_B=None, cov_C=None) -> np.ndarray:
    """18x18 information matrix (blocks X, Y, Z; Pose3 tangent, rotation first)."""
    arrays = {k: as_pose_array(v, k) for k, v in (("A", A), ("B", B), ("C", C))}
    n = check_same_length(**arrays)
    given = {k: as_covariances(c, n, f"cov_{k}") for k, c in (("A", cov_A), ("B", cov_B), ("C", cov_C))}
    stack = measurement_stack(arrays)
    est = {"X": as_pose3(X), "Y": as_pose3(Y), "Z": as_pose3(Z)}
    noise = ResidualNoise(AXBYCZ, stack, given)
    S = noise.propagated(est)
    _, J = residuals_and_jacobians(AXBYCZ, est, stack)
    WJ = np.linalg.solve(S, J)
    return np.einsum("nip,niq->pq", J, WJ)


def crlb(*args, **kwargs) -> np.ndarray:
    """18x18 bound covariance: the inverse of :func:`fisher_information`."""
    return np.linalg.inv(fisher_information(*args, **kwargs))


def crlb_sigmas(cov: np.ndarray, names=("X", "Y", "Z")) -> dict:
    """name -> (sqrt(trace) of the rotation block in rad, of the translation block in m)."""
    out = {}
    for j, name in enumerate(names):
        b = cov[6 * j:6 * j + 6, 6 * j:6 * j + 6]
        out[name] = (float(np.sqrt(np.trace(b[:3, :3]))), float(np.sqrt(np.trace(b[3:, 3:]))))
    return out
