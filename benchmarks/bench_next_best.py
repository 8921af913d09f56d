"""next_best in an online loop (plan, capture, update) against random visible captures.

Two PUMA 560 arms (the bundled cell), the paper's medium noise given, criterion Y.  Both loops
start from the same 5 random visible captures in an OnlineCalibration; then the planned loop
asks ``next_best`` for each capture (its nominal: the current estimate), the random loop takes
the next random visible candidate; each capture is simulated with the noise and added.  The
target: Y's 1-sigma (rotation and translation, root-trace) of 30 random visible captures (the
median over the seeds).  Reported: the captures each loop needs to reach it (issue 22's target:
the planned loop with <= 60% of the random one's).

    python benchmarks/bench_next_best.py [--seeds 5]

Writes benchmarks/results_next_best.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine, table, write_atomic  # noqa: E402

from axbycz.online.online_calibration import OnlineCalibration  # noqa: E402
from axbycz.planning.planner import Camera, candidate_pool, next_best  # noqa: E402
from axbycz.presets import paper_covariances  # noqa: E402
from axbycz.sim.noise import gaussian_noise  # noqa: E402
from axbycz.sim.scenario import default_scenario  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results_next_best.md")
START, MAX = 5, 40
#: next_best's candidate pool per capture
CANDIDATES = 3000


def _sigma(oc: OnlineCalibration) -> np.ndarray:
    C = oc.covariance("Y")
    return np.array([np.degrees(np.sqrt(np.trace(C[:3, :3]))), 1e3 * np.sqrt(np.trace(C[3:, 3:]))])


def _loop(cell, covs, pool_poses, seed: int, target: np.ndarray, planned: bool) -> tuple:
    """(captures needed, seconds): the loop from the first START pool captures."""
    rng = np.random.default_rng(seed)
    oc = OnlineCalibration(**{f"cov_{k}": covs[k] for k in "ABC"}, chunk=1)
    t0 = time.perf_counter()

    def capture(poses):
        oc.add(*(gaussian_noise(poses[k], covs[k], rng) for k in "ABC"))

    for i in range(START):
        capture({k: pool_poses[k][i:i + 1] for k in "ABC"})
    k = START
    while k < MAX:
        if oc.ready and np.all(_sigma(oc) <= target):
            break
        if planned and oc.ready:
            nb = next_best(cell.arm1, cell.arm2, oc.estimates, covs, oc, candidates=CANDIDATES, seed=seed * 1000 + k,
                           criterion="Y")
            capture(nb.poses)
        else:
            capture({m: pool_poses[m][k:k + 1] for m in "ABC"})
        k += 1
    return k, time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args(argv)
    cell = default_scenario()
    covs = paper_covariances("medium")
    pools, sig30 = [], []
    for s in range(a.seeds):
        _, _, poses = candidate_pool(cell.arm1, cell.arm2, cell.truth and {k: __import__("gtsam").Pose3(v)
                                                                         for k, v in cell.truth.items()},
                                     Camera(), MAX + 10, np.random.default_rng(100 + s))
        pools.append(poses)
        rng = np.random.default_rng(200 + s)
        oc = OnlineCalibration(**{f"cov_{k}": covs[k] for k in "ABC"}, chunk=1)
        for i in range(30):
            oc.add(*(gaussian_noise(poses[k][i:i + 1], covs[k], rng) for k in "ABC"))
        sig30.append(_sigma(oc))
    target = np.median(sig30, axis=0)
    rows = []
    for s, poses in enumerate(pools):
        n_rand, _ = _loop(cell, covs, poses, 300 + s, target, planned=False)
        n_plan, t_plan = _loop(cell, covs, poses, 300 + s, target, planned=True)
        rows.append([s, f"{n_rand}+" if n_rand >= MAX else n_rand, n_plan, f"{n_plan / n_rand:.2f}", f"{t_plan:.1f}"])
    counts = [(int(str(r[1]).rstrip("+")), r[2]) for r in rows]
    ratio = np.mean([c[1] for c in counts]) / np.mean([c[0] for c in counts])
    text = ["# next_best in an online loop", "", f"Machine: {machine()}. `python benchmarks/bench_next_best.py "
            f"--seeds {a.seeds}`: two PUMAs, medium noise given, criterion Y; target Y 1-sigma "
            f"{target[0]:.4f} deg / {target[1]:.3f} mm (median of 30 random visible captures); both loops start "
            f"from {START} random visible captures.", "",
            table(["seed", "random captures", "planned captures", "planned / random", "planned loop s"], rows), "",
            f"Mean planned / random: {ratio:.2f} (target <= 0.60; a random count marked + stopped at {MAX} "
            f"captures without reaching the target, so the ratio there is at most the one shown).", ""]
    write_atomic(OUT, "\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
