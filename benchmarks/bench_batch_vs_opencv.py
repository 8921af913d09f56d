"""AX=YB batch calibration against OpenCV's Shah closed form, same process, same data.

Usage: python benchmarks/bench_batch_vs_opencv.py [--ns 100,1000,3000] [--rounds 7] [--out FILE]

Data: ``A_i X = Y B_i`` (OpenCV's robot-world equation ``world2cam base2world = gripper2cam
base2gripper``: A = world2cam, X = base2world, Y = gripper2cam, B = base2gripper), random poses, noise 0.05 deg / 0.2 mm on A and 0.02 deg /
0.1 mm on B.  Times (median over rounds, the methods alternating within each round):
``cv2.calibrateRobotWorldHandEye(..., CALIB_ROBOT_WORLD_HAND_EYE_SHAH)``, our closed form alone
(``axbycz.linear.axyb_closed_form``), the linear call through the pipeline (``method="linear"``:
validation, checks, covariance), the default call with the noise given and the default call
(noise estimated).  Target (issue 21): the default call within 2x Shah at N=100 and 3x at N=1000,
linear in N; our closed form within 1.5x Shah.  The X errors show what each buys.
Writes a markdown table to FILE and prints it.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, publish, table  # noqa: E402

import axbycz  # noqa: E402
from axbycz.metrics import tangent_error  # noqa: E402
from axbycz.sim.noise import gaussian_noise, isotropic_covariance  # noqa: E402


def data(n: int, seed: int = 0):
    import gtsam
    rng = np.random.default_rng(seed)
    pose = lambda s: gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), s * rng.normal(size=3)]).matrix()
    X, Y = pose(0.5), pose(0.3)
    B = np.stack([pose(0.5) for _ in range(n)])
    A = np.stack([Y @ b @ np.linalg.inv(X) for b in B])
    cA, cB = isotropic_covariance(np.radians(0.05), 2e-4), isotropic_covariance(np.radians(0.02), 1e-4)
    return gaussian_noise(A, cA, rng), gaussian_noise(B, cB, rng), cA, cB, X


def shah(A, B):
    import cv2
    Rb, tb, Rg, tg = cv2.calibrateRobotWorldHandEye(list(A[:, :3, :3]), list(A[:, :3, 3:]), list(B[:, :3, :3]),
                                                    list(B[:, :3, 3:]), method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH)
    base2world = np.eye(4)
    base2world[:3, :3], base2world[:3, 3] = Rb, np.ravel(tb)
    return base2world                        # X: OpenCV's world2cam base2world = gripper2cam base2gripper


def closed_form(A, B):
    """Our Kronecker closed form alone (axbycz.linear.axyb_closed_form), as X."""
    from axbycz.linear import axyb_closed_form
    RX, tX, _, _ = axyb_closed_form(A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3])
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = RX, tX
    return X


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="100,1000,3000")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_batch_vs_opencv.md"))
    args = ap.parse_args(argv)
    rows = []
    for n in (int(v) for v in args.ns.split(",")):
        A, B, cA, cB, X = data(n)
        methods = {
            "OpenCV Shah": lambda: shah(A, B),
            "ours closed form": lambda: closed_form(A, B),
            "ours linear": lambda: axbycz.calibrate_axyb(A, B, method="linear", cov_A=cA, cov_B=cB).estimates["X"].matrix(),
            "ours, noise given": lambda: axbycz.calibrate_axyb(A, B, cov_A=cA, cov_B=cB).estimates["X"].matrix(),
            "ours default": lambda: axbycz.calibrate_axyb(A, B).estimates["X"].matrix(),
        }
        times: dict = {k: [] for k in methods}
        errors = {}
        for k, f in methods.items():
            errors[k] = tangent_error(f(), X)                       # also the warm-up
        for _ in range(args.rounds):
            for k, f in methods.items():
                t = time.perf_counter()
                f()
                times[k].append(time.perf_counter() - t)
        med = {k: float(np.median(v)) for k, v in times.items()}
        for k in methods:
            rot, tra = np.linalg.norm(errors[k][:3]), np.linalg.norm(errors[k][3:])
            rows.append([n, k, f"{1e3 * med[k]:.1f}", f"{med[k] / med['OpenCV Shah']:.1f}",
                         f"{1e6 * med[k] / n:.0f}", f"{np.degrees(rot):.4f}", f"{1e3 * tra:.3f}"])
    text = ("# AX=YB: the batch calibration against OpenCV's Shah closed form\n\n"
            f"`python benchmarks/bench_batch_vs_opencv.py --ns {args.ns} --rounds {args.rounds}`. Machine: {machine()}. "
            "Same process and data; the methods alternate within each round; medians over the rounds.\n\n"
            + table(["N", "method", "ms", "x Shah", "us / pose", "X rot err (deg)", "X tra err (mm)"], rows)
            + "\n\nTargets (issue 21): the default call <= 2x Shah at N = 100 and <= 3x at N = 1000; "
              "our closed form <= 1.5x Shah.\n")
    return publish(args.out, text)


if __name__ == "__main__":
    sys.exit(main())
