"""Per-add latency of OnlineCalibration (ISAM2, chunked batch factors) up to N measurements.

Usage: python benchmarks/bench_online.py [--n 1000,2000,8000] [--out FILE]
Writes a markdown table to FILE and prints it.
Target (issue 11): per-add latency at 1000 measurements median <= 2 ms and p95 <= 10 ms; the
final result within 0.05 sigma of calibrate() on the same data.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, table, write_atomic  # noqa: E402

import axbycz  # noqa: E402
from axbycz.engine.metrics import tangent_error  # noqa: E402
from axbycz.online.online_calibration import OnlineCalibration  # noqa: E402
from axbycz.sim.noise import isotropic_covariance  # noqa: E402
from axbycz.sim.synthetic import random_problem  # noqa: E402


def run(n: int, given: bool, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    p = random_problem(n, rng)
    cov = isotropic_covariance(1e-3, 1e-3)
    m = p.noisy({k: cov for k in "ABC"}, rng)
    kw = {f"cov_{k}": cov for k in "ABC"} if given else {}
    oc = OnlineCalibration(**kw)
    lat = np.empty(n)
    reads = []
    for i in range(n):
        t = time.perf_counter()
        oc.add(m["A"][i], m["B"][i], m["C"][i])
        lat[i] = time.perf_counter() - t
        if oc.ready:                              # a user printing the estimate after every add
            t = time.perf_counter()
            oc.estimates
            reads.append(time.perf_counter() - t)
    batch = axbycz.calibrate(m["A"], m["B"], m["C"], **kw)
    oc.flush()
    est = oc.estimates
    dist = max(float(np.sqrt(d @ np.linalg.solve(batch.covariance(k), d)))
               for k in "XYZ" for d in [tangent_error(est[k], batch.estimates[k].matrix())])
    window = lat[int(0.8 * n):] * 1e3          # the adds near N (the last 20%)
    return ["given" if given else "estimated", n, f"{np.median(window):.3f}", f"{np.percentile(window, 95):.3f}",
            f"{np.percentile(window, 99):.2f}", f"{window.max():.1f}", f"{1e3 * lat.max():.1f}",
            f"{1e3 * np.median(reads):.3f} / {1e3 * np.max(reads):.2f}", f"{1e3 * lat.sum() / n:.3f}", f"{dist:.3g}"]


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="1000,2000,8000", help="comma-separated N (each run adds N one at a time)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_online.md"))
    args = ap.parse_args(argv)
    rows = []
    for n in (int(v) for v in str(args.n).split(",")):
        for given in (True, False):
            row = run(n, given)
            worst = float(row[-1])
            if not given:         # the distance depends on the draw of the noise: its largest over seeds 0-3
                worst = max([worst] + [float(run(n, given, seed=s)[-1]) for s in range(1, 4)])
            rows.append(row + [f"{worst:.3g}"])
    text = ("# OnlineCalibration latency\n\n"
            f"Machine: {machine()}. Measurements added one at a time; latency of the adds among the last "
            "20% (up to N), chunks of 50 measurements per ISAM2 factor, re-weighted when the residual "
            "covariances would change by 1%; 'max all' over every add: an epoch when the data have doubled "
            "since the last (the noise re-estimated at ISAM2's estimate: one Fisher-scoring step of statistics "
            "taken a chunk per add, or calibrate(method='fixed') on 192 measurements while they hold fewer; "
            "ISAM2 rebuilt on all data a chunk per add, swapped in when done). "
            "`.estimates` read after every add (median / max). Distance: ISAM2's estimate (after flush()) "
            "from calibrate() on the same data, in posterior sigmas (worst unknown); with the noise estimated "
            "also the worst over seeds 0-3 (the noise estimate's draw).\n\n"
            + table(["noise", "N", "median (ms)", "p95 (ms)", "p99 (ms)", "max (ms)", "max all (ms)",
                     ".estimates (ms)", "mean over all adds (ms)", "distance (sigma)",
                     "distance, worst of seeds 0-3"], rows) + "\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
