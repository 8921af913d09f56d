"""Arm kinematics over Pinocchio: flange poses, body Jacobians, joint-encoder noise."""
from axbycz.kinematics.arm import PUMA560_DH, Arm, dh_transform

__all__ = ["Arm", "PUMA560_DH", "dh_transform"]
