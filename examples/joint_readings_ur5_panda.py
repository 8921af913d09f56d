"""Calibrate a UR5 (holding a camera) and a Panda (holding a marker) from joint readings.

Simulates N synchronized joint readings of both arms with encoder noise and camera
measurements of the marker, then solves A X B = Y C Z in both encoder-noise modes and
prints X, Y, Z with their 1-sigma uncertainties next to the truth.

    python examples/joint_readings_ur5_panda.py [--n 40] [--seed 0]
"""
from __future__ import annotations

import argparse

import numpy as np

import axbycz
from axbycz.engine.metrics import pose_errors
from axbycz.report.text_report import format_pose
from axbycz.sim.noise import encoder_noise, gaussian_noise, isotropic_covariance
from axbycz.sim.scenario import default_scenario


def main(seed: int = 0, n: int = 40, encoder_sigma: float = 2e-4) -> dict:
    rng = np.random.default_rng(seed)
    cell = default_scenario("ur5", "panda")
    data = cell.sample(n, rng)
    q1 = encoder_noise(data.q1, encoder_sigma, rng)
    q2 = encoder_noise(data.q2, encoder_sigma, rng)
    cov_B = isotropic_covariance(np.radians(0.05), 0.5e-3)
    B = gaussian_noise(data.B, cov_B, rng)
    results = {}
    for mode in ("propagated", "joint_space"):
        r = axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=encoder_sigma,
                                    cov_B=cov_B, mode=mode, limits="warn")
        results[mode] = r
        print(f"== {mode} mode: {n} readings, encoder sigma {np.degrees(encoder_sigma):.3f} deg")
        for k in "XYZ":
            rot, trans = pose_errors(r.estimates[k], cell.truth[k])
            print(format_pose(k, r.estimates[k], r.covariance(k)))
            print(f"   error vs truth: {np.degrees(rot):.4f} deg, {1e3 * trans:.3f} mm")
    return results


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    main(seed=a.seed, n=a.n)
