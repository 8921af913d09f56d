"""The result of a calibration from images (axbycz.vision.image_calibration.calibrate_from_observations): data,
indexed by name; covariances 6x6 per pose in GTSAM's Pose3 tangent at the estimate (right
perturbation ``T Exp(xi)``, ``xi = [rot; trans]``), 9x9 for the camera in INTRINSICS order."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from axbycz.vision.camera import CameraModel
from axbycz.factors.reprojection import INTRINSICS
from axbycz.result import CalibrationResult, JointCovariance

__all__ = ["ImageCalibrationResult"]


@dataclass
class ImageCalibrationResult(JointCovariance):
    """Estimates of a calibration from images and their uncertainty, indexed by name.

    ``estimates``: unknown -> gtsam.Pose3; ``camera``: the intrinsics (estimated or as given);
    ``joint_cov``: over ``parameters`` (6 rows per unknown pose, then 9 for "camera" when the
    intrinsics are estimated); ``pixel_sigma``: the estimated corner noise (px);
    ``arm_covariances``: arm pose -> 6x6 covariance of its reported poses (estimated at the pose
    stage unless given; Pose3 tangent, rotation first);
    ``image_rms``: image name -> reprojection RMS of its corners used (px); ``rms``: over all
    corners used; ``outlier_images`` (names) and ``outlier_corners`` (name -> point ids) left
    out; ``images``: the names of the images used; ``pose_result``: the pose-level fit (PnP
    poses, stage 1); ``predicted``: the fit's pixels of each used image's detected corners."""

    problem: str
    unknowns: tuple
    estimates: dict
    camera: CameraModel
    intrinsics: str
    joint_cov: np.ndarray
    pixel_sigma: float
    arm_covariances: dict
    image_rms: dict
    rms: float
    outlier_images: list
    outlier_corners: dict
    images: list
    pose_result: CalibrationResult
    iterations: int = 0
    #: image name -> (k, 2) the predicted pixels of its detected corners (in the detection's order)
    predicted: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def parameters(self) -> tuple:
        """The unknown poses, then "camera" (9 rows, INTRINSICS order) when the intrinsics are estimated."""
        return tuple(self.unknowns) + (("camera",) if self.intrinsics == "estimate" else ())

    def width(self, name: str) -> int:
        return 9 if name == "camera" else 6

    def covariance(self, name: str) -> np.ndarray:
        """6x6 of an unknown pose (GTSAM Pose3 tangent, right perturbation, rotation first), or
        9x9 of "camera" (INTRINSICS order)."""
        return super().covariance(name)

    def camera_sigmas(self) -> dict:
        """1-sigma of each intrinsic (INTRINSICS names; px for fx, fy, cx, cy)."""
        s = np.sqrt(np.diag(self.covariance("camera")))
        return dict(zip(INTRINSICS, s.tolist()))
