"""Time offsets from unsynchronized streams: offset errors and X accuracy against perfectly
synchronized samples, 125 Hz robots and a 30 Hz sensor.

Usage: python benchmarks/bench_streams.py [--sets 20] [--out FILE]
Target (issue 11): offsets of tens of ms recovered to <= 1 ms; X as accurate as from perfectly
synchronized samples (RMS error ratio <= 1.2).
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
from axbycz.sim.noise import isotropic_covariance  # noqa: E402
from axbycz.sim.streams import simulate_streams  # noqa: E402
from axbycz.streams.stream_calibration import calibrate_streams  # noqa: E402


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=int, default=20)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_streams.md"))
    args = ap.parse_args(argv)
    cr, cs = isotropic_covariance(2e-4, 1e-4), isotropic_covariance(1e-3, 1e-3)
    rows = []
    for problem, offsets in (("AXB=YCZ", {"A": 0.023, "C": -0.017}), ("AX=YB", {"A": 0.041})):
        off_err, z, e_st, e_sy, secs = [], [], [], [], []
        for seed in range(args.sets):
            sim = simulate_streams(15.0, seed=100 + seed, cov_robot=cr, cov_sensor=cs, problem=problem,
                                   offsets=offsets)
            t = time.perf_counter()
            r = calibrate_streams(sim.streams)
            secs.append(time.perf_counter() - t)
            s = sim.synchronized
            fit = axbycz.calibrate if problem == "AXB=YCZ" else axbycz.calibrate_axby
            rs = fit(*(s[k] for k in ("A", "B", "C") if k in s))
            for k, d in offsets.items():
                v = r.time_offsets[k]
                off_err.append(abs(v["value"] - d))
                z.append((v["value"] - d) / v["sigma"])
            e_st.append(np.sum(tangent_error(r.X, sim.truth["X"]) ** 2))
            e_sy.append(np.sum(tangent_error(rs.X, sim.truth["X"]) ** 2))
        rows.append([problem, args.sets, f"{1e3 * max(off_err):.3f}", f"{1e3 * np.sqrt(np.mean(np.square(off_err))):.3f}",
                     f"{np.mean(np.square(z)):.2f}", f"{np.sqrt(np.mean(e_st) / np.mean(e_sy)):.3f}",
                     f"{np.median(secs):.2f}"])
    text = ("# Time offsets from unsynchronized streams\n\n"
            f"Machine: {machine()}. 15 s of 125 Hz robots and a 30 Hz sensor (450 sensor samples), robot noise "
            "0.2 mrad / 0.1 mm, sensor 1 mrad / 1 mm; offsets A +23 ms, C -17 ms (AXB=YCZ), A +41 ms (AX=YB). "
            "X ratio: RMS error of X (tangent norm) from the streams with estimated offsets over that from "
            "perfectly synchronized samples; mean z^2 of the offsets (1 if their sigmas are honest).\n\n"
            + table(["problem", "sets", "max offset error (ms)", "RMS offset error (ms)", "mean z^2",
                     "X RMS ratio", "median time (s)"], rows) + "\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
