"""OpenCV's hand-eye and robot-world calibration calls, with OpenCV's argument names, on axbycz's
maximum-likelihood estimator (noise estimated unless given; covariances returned).

Mapping to axbycz's conventions (``T_a_b`` maps points of b into a):

* ``R_gripper2base, t_gripper2base``: the gripper (flange) in the base frame, ``T_base_gripper``
  = our A (base -> flange).
* ``R_target2cam, t_target2cam``: the target in the camera frame, ``T_cam_target`` = our B
  (sensor -> target), what solvePnP returns.
* ``R_cam2gripper, t_cam2gripper`` (output of calibrateHandEye): ``T_gripper_cam`` = our X.
* calibrateRobotWorldHandEye's ``R_world2cam, t_world2cam`` (``T_cam_world``, the world being
  the target) = our B, ``R_base2gripper, t_base2gripper`` (``T_gripper_base``) = A^-1; its
  outputs ``R_base2world`` (``T_world_base`` = Y^-1 with Y = base -> target) and
  ``R_gripper2cam`` (``T_cam_gripper`` = X^-1).

Rotations are 3x3 matrices or 3-vectors (Rodrigues, as OpenCV accepts both); translations
metres (or the caller's unit, consistently).  Covariances: 6x6 in GTSAM's Pose3 tangent of the
returned transform (right perturbation, rotation first).
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.calibration import hand_eye, robot_world

__all__ = ["calibrate_hand_eye", "calibrate_robot_world_hand_eye"]


def _poses(R_list, t_list, what: str) -> np.ndarray:
    if len(R_list) != len(t_list):
        raise ValueError(f"{what}: {len(R_list)} rotations and {len(t_list)} translations")
    out = np.empty((len(R_list), 4, 4))
    for i, (R, t) in enumerate(zip(R_list, t_list)):
        R = np.asarray(R, dtype=float)
        if R.shape in ((3,), (3, 1), (1, 3)):
            R = gtsam.Rot3.Expmap(R.reshape(3)).matrix()
        if R.shape != (3, 3):
            raise ValueError(f"{what}[{i}]: a rotation must be 3x3 or a 3-vector, got shape {R.shape}")
        out[i] = np.eye(4)
        out[i, :3, :3] = R
        out[i, :3, 3] = np.asarray(t, dtype=float).reshape(3)
    return out


def _split(T) -> tuple:
    M = T.matrix() if isinstance(T, gtsam.Pose3) else np.asarray(T)
    return M[:3, :3].copy(), M[:3, 3:4].copy()


def calibrate_hand_eye(R_gripper2base, t_gripper2base, R_target2cam, t_target2cam, *, cov_gripper=None,
                       cov_target=None, **kwargs) -> tuple:
    """As ``cv2.calibrateHandEye``: returns (R_cam2gripper, t_cam2gripper (3x1), covariance 6x6 of
    the cam -> gripper transform, the CalibrationResult).  ``cov_gripper``, ``cov_target``: the
    poses' noise (axbycz's cov_A, cov_B); kwargs as axbycz.calibration.hand_eye (pairs, robust, ...)."""
    A = _poses(R_gripper2base, t_gripper2base, "R_gripper2base")
    B = _poses(R_target2cam, t_target2cam, "R_target2cam")
    r = hand_eye(A, B, cov_A=cov_gripper, cov_B=cov_target, **kwargs)
    R, t = _split(r.X)
    return R, t, r.covariance("X") if r.joint_cov is not None else None, r


def calibrate_robot_world_hand_eye(R_world2cam, t_world2cam, R_base2gripper, t_base2gripper, *,
                                   cov_gripper=None, cov_target=None, **kwargs) -> tuple:
    """As ``cv2.calibrateRobotWorldHandEye``: returns (R_base2world, t_base2world, R_gripper2cam,
    t_gripper2cam, the CalibrationResult); the result's covariances are those of X = gripper ->
    cam and Y = base -> world (our frames: the inverses of OpenCV's outputs)."""
    B = _poses(R_world2cam, t_world2cam, "R_world2cam")
    A = np.linalg.inv(_poses(R_base2gripper, t_base2gripper, "R_base2gripper"))
    r = robot_world(A, B, cov_A=cov_gripper, cov_B=cov_target, **kwargs)
    X, Y = r.estimates["X"], r.estimates["Y"]
    Rbw, tbw = _split(np.linalg.inv(Y.matrix()))
    Rgc, tgc = _split(np.linalg.inv(X.matrix()))
    return Rbw, tbw, Rgc, tgc, r
