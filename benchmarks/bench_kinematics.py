"""Kinematics throughput and calibrate_joints() timing.

Usage: python benchmarks/bench_kinematics.py [--n 100] [--out FILE]
FK + body Jacobian throughput (configurations per second) per arm, and calibrate_joints()
for N readings in both encoder modes against calibrate() on the same poses.
Target (issue 3): propagated mode within 2x of calibrate() on poses at the same N.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, median_time, table, write_atomic  # noqa: E402

import axbycz  # noqa: E402
from axbycz.kinematics import Arm  # noqa: E402
from axbycz.sim.noise import encoder_noise, gaussian_noise, isotropic_covariance  # noqa: E402
from axbycz.sim.scenario import default_scenario  # noqa: E402


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_kinematics.md"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = []
    for name in ("puma560", "ur5", "panda"):
        arm = Arm.by_name(name)
        q = arm.random_configurations(2000, rng)
        t0 = time.perf_counter()
        for qi in q:
            arm.fk_and_jacobian(qi)
        dt = time.perf_counter() - t0
        rows.append([name, arm.dof, f"{len(q) / dt:,.0f}"])
    text = "# Kinematics and calibrate_joints() timing\n\n" + f"Machine: {machine()}.\n\n"
    text += "FK + body Jacobian (one kinematics pass), 2000 random configurations:\n\n"
    text += table(["arm", "dof", "configurations / s"], rows) + "\n\n"
    cell = default_scenario("ur5", "panda")
    d = cell.sample(args.n, rng)
    sig = 2e-4
    q1, q2 = encoder_noise(d.q1, sig, rng), encoder_noise(d.q2, sig, rng)
    cB = isotropic_covariance(1e-3, 5e-4)
    B = gaussian_noise(d.B, cB, rng)
    A, C = cell.arm1.fk(q1), cell.arm2.fk(q2)
    SA = np.eye(6) * 1e-8
    t_pose = median_time(lambda: axbycz.calibrate(A, B, C, cov_A=SA, cov_B=cB, cov_C=SA), 9)
    t_prop = median_time(lambda: axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=sig,
                                                         cov_B=cB, limits="ignore"), 9)
    t_js = median_time(lambda: axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=sig,
                                                       cov_B=cB, mode="joint_space", limits="ignore"), 3)
    text += f"UR5 + Panda, N = {args.n} readings (median of repeats):\n\n"
    text += table(["solver", "time (ms)", "vs calibrate() on poses"],
                  [["calibrate() on poses", f"{1e3 * t_pose:.1f}", "1.00x"],
                   ["calibrate_joints(mode='propagated')", f"{1e3 * t_prop:.1f}", f"{t_prop / t_pose:.2f}x"],
                   ["calibrate_joints(mode='joint_space')", f"{1e3 * t_js:.1f}", f"{t_js / t_pose:.2f}x"]]) + "\n"
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
