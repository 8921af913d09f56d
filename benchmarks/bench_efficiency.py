"""Efficiency of the default call on every problem (issue 23): the default call (noise
estimated where it is measured) against the same call given the true covariances, on the same
data, for AXB=YCZ, AX=YB, AX=XB from absolute poses (hand_eye(pairs="disjoint")) and
robot-world (= hand_eye's default), two cells each, three noise structures, N = 15, 30, 100
(axbycz.sim.efficiency).  For the hand-eye problems, the best of OpenCV's five hand-eye
methods on the same absolute poses.

    python benchmarks/bench_efficiency.py [--sets 60] [--ns 15,30,100] [--jobs 2]

Writes benchmarks/results_efficiency.md.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import publish, table  # noqa: E402

from axbycz.fleet.executors import map_tasks
from axbycz.sim.efficiency import CELLS, STRUCTURES, efficiency_trial, summarize_efficiency


def _opencv_best(trials: list, given_rms: tuple) -> str:
    """The OpenCV method with the smallest RMS (rotation and translation relative to 'given',
    summed) over the trials where it succeeded, as 'name deg / mm (failures)'."""
    best = None
    for k in trials[0]["opencv"]:
        e = np.array([t["opencv"][k] for t in trials if t["opencv"][k] is not None])
        if len(e) == 0:
            continue
        rms = (np.degrees(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1)))), 1e3 * np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, 1))))
        score = rms[0] / given_rms[0] + rms[1] / given_rms[1]
        if best is None or score < best[0]:
            best = (score, k, rms, len(trials) - len(e))
    if best is None:
        return "failed"
    _, k, rms, failed = best
    return f"{k.lower()} {rms[0]:.4f} / {rms[1]:.3f}" + (f" ({failed} failed)" if failed else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=60)
    ap.add_argument("--ns", default="15,30,100", help="poses per set, comma-separated")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_efficiency.md"))
    args = ap.parse_args(argv)
    ns = [int(v) for v in args.ns.split(",")]
    configs = [(p, c, s, n) for p, cells in CELLS.items() for c in cells for s in STRUCTURES for n in ns]
    tasks = [(*cfg, k, True) for cfg in configs for k in range(args.sets)]
    results = map_tasks(efficiency_trial, tasks, jobs=args.jobs)
    rows, worst, outside, tested = [], (0.0, 0.0, ""), [], 0
    per_cell: dict = {}
    for i, (p, c, s, n) in enumerate(configs):
        trials = results[i * args.sets:(i + 1) * args.sets]
        summ = summarize_efficiency(trials)
        cell = per_cell.setdefault((p, c), {"ratio": [], "nees": [], "given": []})
        cell["ratio"] += [v for r in summ.ratio.values() for v in r]
        cell["nees"] += list(summ.nees["default"].values())
        cell["given"] += list(summ.nees["given"].values())
        for u, r in summ.ratio.items():
            for j in range(2):
                if r[j] > worst[0]:
                    worst = (r[j], summ.ratio_se[u][j], f"{u} {('rotation', 'translation')[j]}, {p}, {c}, {s}, N = {n}")
        for u, v in summ.nees["default"].items():
            tested += 1
            if not summ.band[0] <= v <= summ.band[1]:
                outside.append(f"{u} of {p}, {c}, {s}, N = {n}: {v:.2f}")
        d, g = summ.rms["default"]["X"], summ.rms["given"]["X"]
        ratios = ", ".join(f"{u} {r[0]:.2f}/{r[1]:.2f}" for u, r in summ.ratio.items())
        ne = " / ".join(f"{summ.nees['default'][u]:.2f}" for u in summ.nees["default"])
        neg = " / ".join(f"{summ.nees['given'][u]:.2f}" for u in summ.nees["given"])
        cv = _opencv_best(trials, g) if "opencv" in trials[0] else "-"
        rows.append([p, c, s, n, f"{d[0]:.4f} / {d[1]:.3f}", f"{g[0]:.4f} / {g[1]:.3f}", ratios, ne, neg, cv])
    lo, hi = summarize_efficiency(results[:args.sets]).band
    text = "\n".join([
        "# Efficiency of the default call on every problem", "",
        f"`python benchmarks/bench_efficiency.py --sets {args.sets} --ns {args.ns}` (axbycz.sim.efficiency): "
        f"{args.sets} data sets per row, Gaussian per-axis noise on the poses as measured (arm: A and C; "
        "sensor: B), structures " + "; ".join(f"{k}: arm {v[0]} deg / {v[1]} mm, sensor {v[2]} deg / {v[3]} mm"
                                              for k, v in STRUCTURES.items()) + ". "
        "'default': the call with nothing given (noise estimated); 'given': the same call with the true "
        "covariances. X RMS error (rotation deg / translation mm); 'ratio': default / given RMS per unknown "
        "(rotation/translation); mean NEES per unknown (X / Y / Z), 99% interval "
        f"{lo:.2f}-{hi:.2f}. AX=XB is hand_eye(A, B, pairs='disjoint') on absolute poses; robot-world is "
        "robot_world(A, B), what hand_eye(A, B) does by default. 'OpenCV best': of Tsai, Park, Horaud, "
        "Andreff, Daniilidis on the same absolute poses, the smallest RMS (relative to 'given', summed).", "",
        f"Worst ratio over all rows and unknowns: **{worst[0]:.3f}** (bootstrap standard error {worst[1]:.3f}; "
        f"{worst[2]}). Default mean NEES outside the 99% interval: {len(outside)} of {tested} (unknown, row) "
        f"pairs, {0.01 * tested:.1f} expected by chance" + (" (" + "; ".join(outside) + ")" if outside else "")
        + ". With the noise estimated the mean NEES runs a few percent above the given call's at N = 15: "
        "the inverse of an estimated covariance is biased up (by d / (d - 2) for one component with d degrees "
        "of freedom; components the data separate poorly have few), while the covariance itself (corrected for "
        "the estimated components, Kackar-Harville) is not optimistic.", "",
        "## Per problem and cell (all structures, N and unknowns)", "",
        table(["problem", "cell", "default / given RMS", "mean NEES default", "mean NEES given"],
              [[p, c, f"{min(v['ratio']):.2f}-{max(v['ratio']):.2f}", f"{min(v['nees']):.2f}-{max(v['nees']):.2f}",
                f"{min(v['given']):.2f}-{max(v['given']):.2f}"] for (p, c), v in per_cell.items()]), "",
        "## Every row", "",
        table(["problem", "cell", "noise", "N", "X default", "X given", "ratio", "NEES default", "NEES given",
               "OpenCV best (X)"], rows)]) + "\n"
    return publish(args.out, text)


if __name__ == "__main__":
    raise SystemExit(main())
