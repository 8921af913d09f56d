"""Markdown tables of a study CSV (from `axbycz study --out results.csv`).

Usage: python benchmarks/study_tables.py results.csv [--ns 10,20,60,100] [--out docs/study_results.md]
For each noise level: RMS rotation (deg) and translation (mm) error of each method at the
chosen N, with RMS / bound in parentheses, and failure counts.
"""
from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from _common import table, write_atomic  # noqa: E402

from axbycz.sim.study import LEVELS, METHODS, read_rows, summarize  # noqa: E402


def tables(rows, ns) -> str:
    cells = {(s["method"], s["level"], s["n"], s["unknown"]): s for s in summarize(rows)}
    out = []
    for level in LEVELS:
        body = []
        for n in ns:
            for m in METHODS:
                if (m, level, n, "X") not in cells:
                    continue
                line = [n, m]
                for k in "XYZ":
                    s = cells[(m, level, n, k)]
                    line.append(f"{s['rms_rot_deg']:.4f} ({s['ratio_rot']:.2f})")
                    line.append(f"{s['rms_trans_mm']:.3f} ({s['ratio_trans']:.2f})")
                line.append(f"{s['failed']}/{s['trials']}")
                body.append(line)
        if body:
            out.append(f"### {level} noise\n\n" + table(
                ["N", "method", "X rot deg", "X trans mm", "Y rot deg", "Y trans mm", "Z rot deg", "Z trans mm",
                 "failed"], body))
    return "\n\n".join(out) + "\n"


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv")
    ap.add_argument("--ns", default="10,20,60,100")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    ns = [int(v) for v in args.ns.split(",")]
    text = ("# Study results\n\nRMS error over the successful trials, with RMS / Cramer-Rao bound in "
            "parentheses (bound: sqrt(trace) of the rotation / translation block of the inverse Fisher "
            "information of the simultaneous data at the truth, with the level's equivalent covariance).\n\n"
            + tables(read_rows(args.csv), ns))
    if args.out:
        write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
