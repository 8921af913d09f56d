"""Calibration from images: speed of detection + calibration, and accuracy against PnP + poses.

1. **Speed**: 30 rendered 640x480 images of a 9x6 chessboard (camera on a UR5's flange; the
   rendering is not timed), ``detect`` then ``calibrate_from_observations`` with the intrinsics
   estimated (and with them given); target: detection and calibration in <= 10 s.
2. **Accuracy** (``--sets`` sets of ``--n`` images; corners with 0.3 px noise, the arm's poses
   with 0.1 mrad / 0.1 mm): RMS error of X and Y (rotation deg, translation mm) and mean NEES of
   the pixel fit (intrinsics given; estimated) against PnP (the true intrinsics) + the default
   pose call, and PnP + OpenCV's best hand-eye closed form (eye in hand, X).

    python benchmarks/bench_images.py [--sets 20] [--n 20]

Writes benchmarks/results_images.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import gtsam
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine, table, write_atomic  # noqa: E402

from axbycz import calibrate_axyb, robot_world  # noqa: E402
from axbycz.vision.image_calibration import calibrate_from_observations, pnp_poses  # noqa: E402
from axbycz.sim.baselines import HAND_EYE_METHODS, BaselineFailed, opencv_hand_eye  # noqa: E402
from axbycz.sim.images import DEFAULT_CAMERA, Renderer, image_scenario, projected_corners  # noqa: E402
from axbycz.vision.targets import Board, detect  # noqa: E402

BOARD = Board.chessboard(9, 6, 0.025)
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results_images.md")
TARGET_S = 10.0


def speed(n: int = 30, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    sc = image_scenario(n, rng, problem="eye_in_hand", arm_sigma=(1e-4, 1e-4))
    r = Renderer(DEFAULT_CAMERA, supersample=2)
    images = [r.render(BOARD, B, rng) for B in sc.B]
    rows = []
    for camera in (None, DEFAULT_CAMERA):
        t0 = time.perf_counter()
        obs = detect(images, BOARD)
        t1 = time.perf_counter()
        res = calibrate_from_observations(sc.A, obs, camera=camera, intrinsics="fixed" if camera else None)
        t2 = time.perf_counter()
        total = t2 - t0
        rows.append([("estimated" if camera is None else "given"), n, len(res.images), f"{t1 - t0:.2f}",
                     f"{t2 - t1:.2f}", f"{total:.2f}", "yes" if total <= TARGET_S else "NO"])
    return rows


def _err(truth, est) -> np.ndarray:
    return gtsam.Pose3.Logmap(gtsam.Pose3(truth).between(est if isinstance(est, gtsam.Pose3) else gtsam.Pose3(est)))


def accuracy(problem: str, sets: int, n: int) -> list:
    errs: dict = {}
    nees: dict = {}
    for s in range(sets):
        rng = np.random.default_rng(1000 + s)
        sc = image_scenario(n, rng, problem=problem, arm_sigma=(1e-4, 1e-4))
        obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
        fits = {}
        for label, cam in (("pixels, intrinsics given", DEFAULT_CAMERA), ("pixels, intrinsics estimated", None)):
            fits[label] = calibrate_from_observations(sc.A, obs, problem=problem, camera=cam,
                                                      intrinsics="fixed" if cam else None)
        B = pnp_poses(obs, DEFAULT_CAMERA).B
        fits["PnP + default pose call"] = robot_world(sc.A, B) if problem == "eye_in_hand" else calibrate_axyb(sc.A, B)
        for label, r in fits.items():
            for u in ("X", "Y"):
                e = _err(sc.truth[u], r.estimates[u])
                errs.setdefault((label, u), []).append(e)
                nees.setdefault((label, u), []).append(float(e @ np.linalg.solve(r.covariance(u), e)))
        if problem == "eye_in_hand":
            best = None
            for m in HAND_EYE_METHODS:
                try:
                    e = _err(sc.truth["X"], opencv_hand_eye(sc.A, B, m))
                except BaselineFailed:
                    continue
                if best is None or np.linalg.norm(e[3:]) < np.linalg.norm(best[3:]):
                    best = e
            if best is not None:
                errs.setdefault(("PnP + OpenCV's best closed form (per set)", "X"), []).append(best)
    rows = []
    for (label, u), es in errs.items():
        E = np.array(es)
        ne = nees.get((label, u))
        rows.append([problem, label, u, f"{np.degrees(np.sqrt(np.mean(np.sum(E[:, :3] ** 2, 1)))):.4f}",
                     f"{1e3 * np.sqrt(np.mean(np.sum(E[:, 3:] ** 2, 1))):.3f}",
                     f"{np.mean(ne):.2f}" if ne else "-"])
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", type=int, default=20)
    ap.add_argument("--n", type=int, default=20)
    a = ap.parse_args(argv)
    sp = speed()
    acc = accuracy("eye_in_hand", a.sets, a.n) + accuracy("eye_to_hand", a.sets, a.n)
    text = ["# Calibration from images", "", f"Machine: {machine()}. `python benchmarks/bench_images.py "
            f"--sets {a.sets} --n {a.n}`.", "",
            "## Speed: 30 images of a 9x6 chessboard, detection + calibration (target <= 10 s)", "",
            table(["intrinsics", "images", "used", "detect s", "calibrate s", "total s", "<= 10 s"], sp), "",
            f"## Accuracy: {a.sets} sets of {a.n} images, 0.3 px corners, arm 0.1 mrad / 0.1 mm", "",
            "RMS error over the sets (rotation deg, translation mm, norms of the tangent error); NEES: mean "
            "over the sets (6 expected).", "",
            table(["problem", "method", "unknown", "rot deg", "trans mm", "NEES"], acc), ""]
    write_atomic(OUT, "\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
