"""End-to-end time of `axbycz calibrate` on a 1,000-row CSV, process start included.

Usage: python benchmarks/bench_cli.py [--rows 1000] [--repeats 5] [--out FILE]
Also measures the import time of the command (python -c 'import axbycz.cli') separately.
Target (issue 5): under 2 s end to end.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, table, write_atomic  # noqa: E402


def _median_run(cmd: list, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ts.append(time.perf_counter() - t)
    ts.sort()
    return ts[len(ts) // 2]


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_cli.md"))
    args = ap.parse_args(argv)
    exe = [sys.executable, "-m", "axbycz.cli"]
    with tempfile.TemporaryDirectory() as d:
        data = os.path.join(d, "data.csv")
        subprocess.run(exe + ["simulate", "--n", str(args.rows), "--noise", "medium", "--seed", "1", "--out", data],
                       check=True, stdout=subprocess.DEVNULL)
        t_import = _median_run([sys.executable, "-c", "import axbycz.cli"], args.repeats)
        t_python = _median_run([sys.executable, "-c", "pass"], args.repeats)
        t_given = _median_run(exe + ["calibrate", data, "--noise", "medium", "--out", os.path.join(d, "r.json")],
                              args.repeats)
        t_est = _median_run(exe + ["calibrate", data, "--out", os.path.join(d, "r2.json")], args.repeats)
    text = (f"# axbycz calibrate end to end ({args.rows}-row CSV)\n\nMachine: {machine()}. "
            f"Median of {args.repeats} runs, process start included.\n\n"
            + table(["what", "time (s)"],
                    [["python -c pass (interpreter start)", f"{t_python:.3f}"],
                     ["import axbycz.cli (gtsam, numpy, pinocchio...)", f"{t_import:.3f}"],
                     ["axbycz calibrate --noise medium --out r.json", f"{t_given:.3f}"],
                     ["axbycz calibrate --out r.json (noise estimated)", f"{t_est:.3f}"]]) + "\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
