"""Arm kinematics over Pinocchio: flange poses, body Jacobians, joint-encoder noise."""
from axbycz.kinematics.arm import PUMA560_DH, Arm, dh_transform

__all__ = ["Arm", "PUMA560_DH", "dh_transform"]
from axbycz.kinematics.encoder import flange_poses_and_covariances, joint_covariance  # noqa: E402

__all__ += ["flange_poses_and_covariances", "joint_covariance"]
