"""Arm kinematics over Pinocchio: flange poses, body Jacobians, joint-encoder noise.

``Arm`` (and the PUMA 560 DH table) load Pinocchio on first use, so importing axbycz for
pose-only calibration does not pay for it.
"""
from axbycz.kinematics.encoder import encoder_covariance, flange_poses_and_covariances

__all__ = ["Arm", "PUMA560_DH", "dh_transform", "flange_poses_and_covariances", "encoder_covariance"]

_LAZY = ("Arm", "PUMA560_DH", "dh_transform")


def __getattr__(name):
    if name in _LAZY:
        from axbycz.kinematics import arm
        return getattr(arm, name)
    raise AttributeError(f"module 'axbycz.kinematics' has no attribute {name!r}")
