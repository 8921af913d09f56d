"""The AX = YB factor: robot-world / hand-eye calibration from absolute poses.

One measurement i: ``A_i X = Y B_i`` (e.g. A_i = base->flange, X = flange->marker,
Y = base->tracker, B_i = tracker->marker).  Residual ``e = Log((Y B)^-1 (A X))``.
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

#: The loop ``A X = Y B`` with X, Y the variables.
AXYB = Loop("A X = Y B").model(("X", "Y"), name="AX=YB")
#: Robot-world with the sensor's measurement as it reports it: ``A X B = Y`` (B the target
#: in the sensor frame, Y = base -> target).  Its noise is that of B itself, not of B^-1.
AXBY = Loop("A X B = Y").model(("X", "Y"), name="AXB=Y")

__all__ = ["AXYB", "AXBY", "axyb_error", "axyb_covariance", "axyb_factor"]


def axyb_error(X, Y, A, B, H=None) -> np.ndarray:
    """Residual ``Log((Y B)^-1 A X)`` (6,), with Jacobians w.r.t. X and Y into list H."""
    return loop_error(AXYB, (X, Y), {"A": A, "B": B}, H)


def axyb_covariance(X, cov_A=None, cov_B=None) -> np.ndarray:
    """6x6 residual covariance (formula in the module docstring) at reference X."""
    ident = gtsam.Pose3()
    return residual_covariance(AXYB, (X, ident), {"A": ident, "B": ident}, {"A": cov_A, "B": cov_B})


def axyb_factor(key_x: int, key_y: int, A, B, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """GTSAM factor of one absolute-pose pair (A, B) on the caller's keys."""
    return loop_factor(AXYB, (key_x, key_y), {"A": A, "B": B}, noise)
