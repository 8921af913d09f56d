"""Time to a refusal (issue 17: <= 3 s at N <= 300): the default call on two-PUMA data with a
usual mistake, median of 3 runs each.

    python benchmarks/bench_refusals.py [--n 300]

Writes benchmarks/results_refusals.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import publish  # noqa: E402

import axbycz
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.presets import isotropic_covariance
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.scenario import default_scenario


def cases(n: int) -> dict:
    cell = default_scenario()
    rng = np.random.default_rng(0)
    d = cell.sample(n, rng)
    c = isotropic_covariance(np.radians(0.05), 0.2e-3)
    m = {k: gaussian_noise(getattr(d, k), c, rng) for k in "ABC"}
    mm = m["B"].copy()
    mm[:, :3, 3] *= 1e3
    still = np.repeat(m["A"][:1], n, 0)
    return {"A and C swapped": (m["C"], m["B"], m["A"]), "B inverted": (m["A"], np.linalg.inv(m["B"]), m["C"]),
            "A inverted": (np.linalg.inv(m["A"]), m["B"], m["C"]),
            "rows shuffled": (m["A"], m["B"][rng.permutation(n)], m["C"]), "B in millimetres": (m["A"], mm, m["C"]),
            "arm 1 still": (still, m["B"], m["C"])}


def streams_cases() -> dict:
    """Streams (calibrate_streams, offsets estimated): 6 s of AXB=YCZ (180 sensor samples) with
    arm 1's clock 1.5 s off, beyond what the offset rounds reach from zero."""
    import dataclasses

    from axbycz.presets import paper_covariances
    from axbycz.sim.streams import simulate_streams

    c = paper_covariances("medium")
    sim = simulate_streams(6.0, seed=0, cov_robot=c["A"], cov_sensor=c["B"], problem="AXB=YCZ")
    A = sim.streams["A"]
    return {"streams: arm 1's clock 1.5 s off": {**sim.streams, "A": dataclasses.replace(A, stamps=A.stamps + 1.5)}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_refusals.md"))
    args = ap.parse_args(argv)
    rows = []
    calls = {name: (lambda m=m: axbycz.calibrate(*m)) for name, m in cases(args.n).items()}
    calls.update({name: (lambda s=s: axbycz.calibrate_streams(s)) for name, s in streams_cases().items()})
    for name, call in calls.items():
        times, what = [], ""
        for _ in range(3):
            t = time.perf_counter()
            try:
                call()
                what = "accepted (!)"
            except (ImplausibleDataError, DegenerateDataError) as exc:
                what = type(exc).__name__
            times.append(time.perf_counter() - t)
        rows.append(f"| {name} | {what} | {np.median(times):.2f} |")
    text = "\n".join(["# Time to a refusal", "",
                      f"`python benchmarks/bench_refusals.py --n {args.n}`: the default `calibrate(A, B, C)` on "
                      f"two-PUMA data (N = {args.n}, arm and sensor noise 0.05 deg / 0.2 mm) with one usual mistake; "
                      "median of 3 runs (this VM's speed drifts by up to 2x); and `calibrate_streams(streams)` "
                      "with a clock beyond the offset search's reach.", "",
                      "| mistake | outcome | seconds |", "|---|---|---|"] + rows) + "\n"
    return publish(args.out, text)


if __name__ == "__main__":
    raise SystemExit(main())
