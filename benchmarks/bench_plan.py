"""Planning captures: time to plan 15 poses from 5000 visible candidates, and the data
efficiency against random visible poses (two PUMA 560 cell, medium noise, criterion Y).

Usage: python benchmarks/bench_plan.py [--out FILE]
Target (issue 12): planning 15 poses from 5000 candidates <= 10 s; 15 planned poses reach Y
bounds <= those of 30 random visible poses (aim: 12).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, table, write_atomic  # noqa: E402

from axbycz.planning.planner import Camera, plan_poses  # noqa: E402
from axbycz.planning.planner import random_visible_sigmas  # noqa: E402
from axbycz.sim.scenario import default_scenario  # noqa: E402


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_plan.md"))
    args = ap.parse_args(argv)
    cell = default_scenario()
    rows = []
    for n in (10, 12, 15):
        t = time.perf_counter()
        plan = plan_poses(cell.arm1, cell.arm2, cell.truth, n, "medium", criterion="Y", seed=0, candidates=5000)
        secs = time.perf_counter() - t
        y = plan.predicted["Y"]
        rows.append([f"planned {n}", f"{y['rot_deg']:.4f}", f"{y['trans_mm']:.3f}", f"{secs:.2f}"])
    base = random_visible_sigmas(cell.arm1, cell.arm2, cell.truth, "medium", Camera(), [10, 15, 30], seed=0)
    for n, v in base.items():
        rows.append([f"random visible {n} (median of 20)", f"{v['Y']['rot_deg']:.4f}", f"{v['Y']['trans_mm']:.3f}", ""])
    text = ("# Planning captures\n\n"
            f"Machine: {machine()}. Two PUMA 560 arms (the bundled cell), the paper's medium noise, a camera "
            "with a 70 deg field of view, range 0.2-1.6 m, incidence <= 60 deg; criterion Y; 5000 visible "
            "candidates (their generation included in the time).\n\n"
            + table(["captures", "Y rot 1-sigma (deg)", "Y trans 1-sigma (mm)", "plan time (s)"], rows) + "\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
