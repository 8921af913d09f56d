"""Each image's target pose by PnP, with its covariance from the corners: the poses a
calibration from images starts from (axbycz.vision.image_calibration).  B = the target in the camera frame
(OpenCV's target2cam); covariances in GTSAM's Pose3 tangent of B (right perturbation, rotation
first), per unit pixel variance."""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from axbycz.vision.camera import CameraModel
from axbycz.vision.targets import Observations

__all__ = ["PnPPoses", "pnp_poses", "MIN_CORNERS"]

#: Fewest corners of an image for a pose.
MIN_CORNERS = 4


@dataclass
class PnPPoses:
    """Per image: ``B`` (N, 4, 4) the target in the camera frame (NaN where PnP failed),
    ``unit_cov`` (N, 6, 6) its covariance per unit pixel variance, ``(J^T J)^-1`` with J the
    corners' pixel Jacobian (GTSAM Pose3 tangent of B, right perturbation, rotation first),
    ``sq`` (N,) the sum of squared pixel residuals, ``corners`` (N,) the corners used."""

    B: np.ndarray
    unit_cov: np.ndarray
    sq: np.ndarray
    corners: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return np.isfinite(self.B[:, 0, 0])

    def pixel_sigma(self, idx) -> float:
        """The corners' noise (px, per coordinate) from the PnP residuals of images ``idx``."""
        dof = float(np.sum(2 * self.corners[idx] - 6))
        return float(np.sqrt(np.sum(self.sq[idx]) / dof)) if dof > 0 else float("nan")


def pnp_poses(obs: Observations, camera: CameraModel) -> PnPPoses:
    """Each image's target pose by PnP: IPPE on the planar board, refined by
    Levenberg-Marquardt on its corners."""
    import cv2

    from axbycz.factors.reprojection import reprojection_error

    n = len(obs.images)
    out = PnPPoses(np.full((n, 4, 4), np.nan), np.full((n, 6, 6), np.nan), np.zeros(n), np.zeros(n, int))
    ident = gtsam.Pose3()
    for i, im in enumerate(obs.images):
        if len(im.ids) < MIN_CORNERS:
            continue
        P = obs.points(i).astype(np.float64)
        uv = im.uv.astype(np.float64)
        planar = np.ptp(P[:, 2]) < 1e-9
        ok, rvec, tvec = cv2.solvePnP(P, uv, camera.K, camera.dist,
                                      flags=cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(P, uv, camera.K, camera.dist, rvec, tvec)
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        if np.any(P @ T[:3, :3].T[:, 2] + T[2, 3] <= 0):
            continue
        H: list = []
        e = reprojection_error([ident], [gtsam.Pose3(T)], camera.params, P, uv, H)
        info = H[1].T @ H[1]
        if np.linalg.cond(info) > 1e12:
            continue
        out.B[i], out.unit_cov[i] = T, np.linalg.inv(info)
        out.sq[i], out.corners[i] = float(e @ e), len(P)
    return out
