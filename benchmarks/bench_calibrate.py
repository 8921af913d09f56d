"""Time calibrate() (initialization + optimization + marginals) for growing N.

Usage: python benchmarks/bench_calibrate.py [--ns 10,100,1000,10000] [--out FILE]
Writes a markdown table (median of repeats) to FILE and prints it.
Target (issue 2): N=100 under 30 ms on a 2-core machine, cost linear in N.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, median_time, table, write_atomic  # noqa: E402

import axbycz  # noqa: E402
from axbycz.sim.noise import gaussian_noise, isotropic_covariance  # noqa: E402
from axbycz.sim.synthetic import random_problem  # noqa: E402


def data(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    p = random_problem(n, rng)
    cAC, cB = isotropic_covariance(1e-3, 5e-4), isotropic_covariance(2e-3, 1e-3)
    m = {k: gaussian_noise(v, cB if k == "B" else cAC, rng) for k, v in p.measurements.items()}
    return m, {"cov_A": cAC, "cov_B": cB, "cov_C": cAC}


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="10,100,1000,10000")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_calibrate.md"))
    args = ap.parse_args(argv)
    rows = []
    for n in (int(v) for v in args.ns.split(",")):
        m, cov = data(n)
        repeats = 21 if n <= 100 else (5 if n <= 1000 else 3)
        cells = [n]
        for label, kw in (("given", cov), ("estimated", {})):
            t = median_time(lambda: axbycz.calibrate(m["A"], m["B"], m["C"], **kw), repeats)
            cells += [f"{1e3 * t:.1f}", f"{1e6 * t / n:.0f}"]
        t = median_time(lambda: axbycz.calibrate(m["A"], m["B"], m["C"], method="linear", **cov), repeats)
        cells += [f"{1e3 * t:.1f}"]
        rows.append(cells)
    text = ("# calibrate() timing\n\n"
            f"Machine: {machine()}. Median of repeats (21 for N <= 100, 5 for 1000, 3 for 10000).\n"
            "`given`: cov_A/B/C given; `estimated`: no covariance, noise level estimated.\n\n"
            + table(["N", "mle given (ms)", "us / meas.", "mle estimated (ms)", "us / meas.",
                     "linear (ms)"], rows) + "\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
