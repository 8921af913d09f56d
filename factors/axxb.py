"""The AX = XB factor: classical hand-eye calibration from relative motions.

One measurement i: A_i = relative flange motion, B_i = the matching relative sensor
motion, ``A_i X = X B_i``.  Residual ``e = Log((X B)^-1 (A X))``, rotation first.
Noise ``A <- A Exp(a)``, ``B <- B Exp(b)`` propagates to first order as
``e = Ad(X^-1) a - b``, so ``Sigma_e = Ad(X^-1) Sigma_A Ad(X^-1)^T + Sigma_B`` at a
reference X.
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.factors.loop import Loop

from axbycz.factors.evaluation import residual_covariance

from axbycz.factors.per_frame import loop_error, loop_factor

#: The loop ``A X = X B`` with X the variable.
AXXB = Loop("A X = X B").model(("X",), name="AX=XB")

__all__ = ["AXXB", "axxb_error", "axxb_covariance", "axxb_factor"]


def axxb_error(X, A, B, H=None) -> np.ndarray:
    """Residual ``Log((X B)^-1 A X)`` (6,), with the Jacobian w.r.t. X into list H."""
    return loop_error(AXXB, (X,), {"A": A, "B": B}, H)


def axxb_covariance(X, cov_A=None, cov_B=None) -> np.ndarray:
    """6x6 residual covariance (formula in the module docstring) at reference X."""
    ident = gtsam.Pose3()
    return residual_covariance(AXXB, (X,), {"A": ident, "B": ident}, {"A": cov_A, "B": cov_B})


def axxb_factor(key_x: int, A, B, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """GTSAM factor of one relative-motion pair (A, B) on the caller's key."""
    return loop_factor(AXXB, (key_x,), {"A": A, "B": B}, noise)
