"""The AXB = YCZ factor: hand-eye X, robot-robot Y and tool-flange Z at once.

One measurement i closes the loop ``A_i X B_i = Y C_i Z`` with
A_i = base1->flange1, X = flange1->sensor, B_i = sensor->tool,
Y = base1->base2, C_i = base2->flange2, Z = flange2->tool (metres, radians).

Residual: ``e = Log((Y C Z)^-1 (A X B))`` in the tool frame, rotation first.
Noise ``A <- A Exp(a)``, ``B <- B Exp(b)``, ``C <- C Exp(c)`` propagates to first order as
``e = Ad((X B)^-1) a + b - Ad(Z^-1) c``, so

    Sigma_e = Ad((X B)^-1) Sigma_A Ad((X B)^-1)^T + Sigma_B + Ad(Z^-1) Sigma_C Ad(Z^-1)^T,

evaluated at reference values of X and Z (the factor's noise model is fixed).
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.factors.loop import Loop

from axbycz.factors.evaluation import residual_covariance

from axbycz.factors.per_frame import loop_error, loop_factor

#: The loop ``A X B = Y C Z`` with X, Y, Z the variables.
AXBYCZ = Loop("A X B = Y C Z").model(("X", "Y", "Z"), name="AXB=YCZ")

__all__ = ["AXBYCZ", "axbycz_error", "axbycz_covariance", "axbycz_factor"]


def axbycz_error(X, Y, Z, A, B, C, H=None) -> np.ndarray:
    """Residual ``Log((Y C Z)^-1 A X B)`` (6,), with Jacobians w.r.t. X, Y, Z into list H."""
    return loop_error(AXBYCZ, (X, Y, Z), {"A": A, "B": B, "C": C}, H)


def axbycz_covariance(X, Z, B, cov_A=None, cov_B=None, cov_C=None) -> np.ndarray:
    """6x6 residual covariance from the noise of A, B, C (formula in the module docstring).

    X, Z, B are gtsam.Pose3 (reference values; A, C and Y do not enter the formula).
    """
    ident = gtsam.Pose3()
    return residual_covariance(AXBYCZ, (X, ident, Z), {"A": ident, "B": B, "C": ident},
                               {"A": cov_A, "B": cov_B, "C": cov_C})


def axbycz_factor(key_x: int, key_y: int, key_z: int, A, B, C,
                  noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """GTSAM factor of one measurement (A, B, C: gtsam.Pose3 or 4x4) on the caller's keys."""
    return loop_factor(AXBYCZ, (key_x, key_y, key_z), {"A": A, "B": B, "C": C}, noise)
