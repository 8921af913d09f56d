"""Hand-eye calibration from images: a camera on a UR5's flange photographs a fixed chessboard.

Renders the board as the camera sees it from n arm configurations (distortion, blur, sensor
noise; boards partly outside the image are not found and are skipped), writes the images and
the robot's poses (one CSV row per image) to a folder, then, as a user would:

1. ``axbycz.vision.targets.detect`` finds the board's corners in each image;
2. ``axbycz.calibrate_from_observations`` estimates X (flange -> camera), Y (base -> board)
   and the camera's intrinsics from the pixels, with their covariance;

and prints the estimates next to the truth, in units of the reported sigma.

    python examples/from_images.py [--n 20] [--seed 0] [--folder shots]
"""
from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np

import axbycz
from axbycz.engine.metrics import pose_errors
from axbycz.sim.images import DEFAULT_CAMERA, write_capture
from axbycz.vision.targets import detect


def main(seed: int = 0, n: int = 20, folder: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = folder or tmp
        os.makedirs(folder, exist_ok=True)
        board, truth = write_capture(folder, seed, n)
        obs = detect(folder, board)
        poses = axbycz.load_dataset(os.path.join(folder, "robot.csv"), poses=("A",), label_columns=("image",))
        result = axbycz.calibrate_from_observations(poses.poses["A"], obs, problem="eye_in_hand",
                                                    image_names=list(poses.labels["image"]))
    print(f"{len(obs.images)} of {n} images show the whole board; {len(result.images)} used, "
          f"corners' noise {result.pixel_sigma:.3f} px, reprojection RMS {result.rms:.3f} px")
    for name in ("X", "Y"):
        rot, trans = pose_errors(result.estimates[name], truth[name])
        s_rot, s_trans = result.sigmas_deg_mm(name)
        print(f"{name}: error {np.degrees(rot):.4f} deg, {1e3 * trans:.3f} mm; "
              f"1-sigma {np.linalg.norm(s_rot):.4f} deg, {np.linalg.norm(s_trans):.3f} mm")
    sig = result.camera_sigmas()
    print(f"camera: fx {result.camera.fx:.2f} +- {sig['fx']:.2f} px (true {DEFAULT_CAMERA.fx}), "
          f"cx {result.camera.cx:.2f} +- {sig['cx']:.2f} px (true {DEFAULT_CAMERA.cx})")
    return {"result": result, "truth": truth, "observations": obs}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--folder", help="keep the images and robot.csv here (default: a temporary folder)")
    a = ap.parse_args()
    main(seed=a.seed, n=a.n, folder=a.folder)
