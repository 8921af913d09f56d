"""Calibrate X, Y, Z from flange and sensor poses, with and without a noise model.

Simulates two PUMA 560 arms (the seed paper's setup), adds the paper's medium noise, then
calls axbycz.calibrate() three ways: noise given, noise estimated, and the paper's linear
method; prints each estimate's error against the truth next to its reported 1-sigma.

    python examples/calibrate_poses.py [--n 50] [--seed 0]
"""
from __future__ import annotations

import argparse

import numpy as np

import axbycz
from axbycz.engine.metrics import pose_errors
from axbycz.sim.noise import paper_noise
from axbycz.sim.scenario import default_scenario


def main(seed: int = 0, n: int = 50) -> dict:
    rng = np.random.default_rng(seed)
    cell = default_scenario()
    d = cell.sample(n, rng)
    noise = paper_noise("medium")
    A, B, C = (noise[k].apply(v, rng) for k, v in (("A", d.A), ("B", d.B), ("C", d.C)))
    covs = {f"cov_{k}": noise[k].covariance() for k in "ABC"}
    runs = {"mle, noise given": axbycz.calibrate(A, B, C, **covs),
            "mle, noise estimated": axbycz.calibrate(A, B, C),
            "paper's linear method": axbycz.calibrate(A, B, C, method="linear")}
    for label, r in runs.items():
        print(f"== {label} ({r.initialization.method} initialization, {r.iterations} iterations)")
        for k in "XYZ":
            rot, trans = pose_errors(r.estimates[k], cell.truth[k])
            sig = ""
            if r.joint_cov is not None:
                s_rot, s_trans = r.sigmas_deg_mm(k)
                sig = f"   (1-sigma ~{np.linalg.norm(s_rot):.4f} deg, ~{np.linalg.norm(s_trans):.3f} mm)"
            print(f"   {k}: error {np.degrees(rot):.4f} deg, {1e3 * trans:.3f} mm{sig}")
    return runs


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    main(seed=a.seed, n=a.n)
