"""The default path with gross outliers: time and peak memory against clean data.

Usage: python benchmarks/bench_outliers.py [--n 20000] [--fractions 0,0.3] [--out FILE]
Each case runs in its own process (peak RSS is per process).  The data: the two-PUMA cell
with the paper's medium noise on A, B and C; a fraction of B replaced by random poses.
Target (issue 9): 30% outliers at N = 20000 in <= 5x the clean time and <= 1.5 GB.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, table, write_atomic  # noqa: E402

CASE = r"""
import json, resource, sys, time
import numpy as np
import axbycz
from axbycz.engine.metrics import pose_errors
from axbycz.sim.noise import paper_noise
from axbycz.sim.scenario import default_scenario
from axbycz.sim.synthetic import random_pose
n, frac = int(sys.argv[1]), float(sys.argv[2])
rng = np.random.default_rng(7)
cell = default_scenario()
d = cell.sample(n, rng)
nz = paper_noise("medium")
m = {k: nz[k].apply(getattr(d, k), rng) for k in "ABC"}
bad = np.sort(rng.choice(n, int(round(frac * n)), replace=False))
m["B"][bad] = np.stack([random_pose(rng) for _ in bad]) if len(bad) else m["B"][bad]
t = time.perf_counter()
r = axbycz.calibrate(m["A"], m["B"], m["C"])
dt = time.perf_counter() - t
flag = set(r.outliers.tolist()); truth = set(bad.tolist())
rot, trans = pose_errors(r.Y, cell.Y)
print(json.dumps({"seconds": dt, "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "init": r.initialization.method, "flagged": len(flag),
                  "recall": len(flag & truth) / max(len(truth), 1), "precision": len(flag & truth) / max(len(flag), 1),
                  "y_rot_deg": float(np.degrees(rot)), "y_trans_mm": 1e3 * trans}))
"""


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--fractions", default="0,0.3")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_outliers.md"))
    args = ap.parse_args(argv)
    rows, base = [], None
    for frac in (float(f) for f in args.fractions.split(",")):
        proc = subprocess.run([sys.executable, "-c", CASE, str(args.n), str(frac)], capture_output=True,
                              text=True, check=True)
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        base = base or res["seconds"]
        rows.append([args.n, f"{100 * frac:.0f}%", f"{res['seconds']:.2f}", f"{res['seconds'] / base:.2f}",
                     f"{res['max_rss_mb']:.0f}", res["init"], res["flagged"], f"{res['recall']:.3f}",
                     f"{res['precision']:.3f}", f"{res['y_rot_deg']:.5f}", f"{res['y_trans_mm']:.4f}"])
    text = ("# Default path with gross outliers\n\n"
            f"Machine: {machine()}. `python benchmarks/bench_outliers.py --n {args.n}`; one process per case.\n"
            "Two-PUMA cell, the paper's medium noise on A, B and C, a fraction of B replaced by random poses;\n"
            "calibrate() with no option (robust 'auto', noise estimated).\n\n"
            + table(["N", "outliers", "time (s)", "x clean", "peak RSS (MB)", "init", "flagged", "recall",
                     "precision", "Y rot err (deg)", "Y trans err (mm)"], rows) + "\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
