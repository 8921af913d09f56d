"""Time the default call ``calibrate(A, B, C)`` against the same call of an earlier commit.

Usage: python benchmarks/bench_default_vs_ref.py [--ref bbe00b7] [--n 100] [--rounds 6] [--out FILE]

This VM's timings drift by up to 2x within minutes, so an absolute figure measured today is
not comparable with one measured on another day.  This benchmark builds the package of
``--ref`` from git (``git archive``; the subpackages laid out as installed) in a temporary
directory and times both versions in alternating subprocesses on the same data (the bench
data of bench_calibrate.py: noise on A, B and C, no covariance given), so both see the same
machine state.  Writes a markdown table (median per round, ms) to FILE and prints it.
Target (issue 9): the default path at N = 100 at most 20 ms median where the default of the
issue's day (bbe00b7) took 13 ms, i.e. at most 20/13 = 1.54 times the reference's time.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, table, write_atomic  # noqa: E402
from bench_calibrate import data  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SUBPACKAGES = ("factors", "kinematics", "sim")

CHILD = """
import sys, time
import numpy as np
import axbycz
d = np.load(sys.argv[1])
A, B, C = d["A"], d["B"], d["C"]
for _ in range(5):
    axbycz.calibrate(A, B, C)
ts = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter()
    axbycz.calibrate(A, B, C)
    ts.append(time.perf_counter() - t)
print(1e3 * float(np.median(ts)), axbycz.__file__)
"""


def reference_package(ref: str, into: str) -> str:
    """Extract commit ``ref``'s package into ``into``/axbycz, subpackages inside it."""
    archive = os.path.join(into, "ref.tar")
    subprocess.run(["git", "-C", ROOT, "archive", "-o", archive, ref, "axbycz", *SUBPACKAGES],
                   check=True)
    src = os.path.join(into, "src")
    with tarfile.open(archive) as tar:
        tar.extractall(src, filter="data")
    site = os.path.join(into, "site")
    os.makedirs(site)
    os.rename(os.path.join(src, "axbycz"), os.path.join(site, "axbycz"))
    for sub in SUBPACKAGES:
        if os.path.isdir(os.path.join(src, sub)):
            os.rename(os.path.join(src, sub), os.path.join(site, "axbycz", sub))
    return site


def child_time(npz: str, repeats: int, site: str | None) -> tuple:
    env = dict(os.environ)
    env["PYTHONPATH"] = site or ""
    out = subprocess.run([sys.executable, "-c", CHILD, npz, str(repeats)], env=env, cwd=tempfile.gettempdir(),
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), out[1]


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="bbe00b7")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=41)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_default_vs_ref.md"))
    args = ap.parse_args(argv)
    m, _ = data(args.n)
    rows, ratios = [], []
    with tempfile.TemporaryDirectory() as tmp:
        site = reference_package(args.ref, tmp)
        npz = os.path.join(tmp, "data.npz")
        np.savez(npz, **{k: np.asarray(v, dtype=float) for k, v in m.items()})
        for r in range(args.rounds):
            ref_ms, ref_file = child_time(npz, args.repeats, site)
            cur_ms, cur_file = child_time(npz, args.repeats, None)
            if not ref_file.startswith(site) or cur_file.startswith(site):
                raise RuntimeError(f"wrong package imported: {ref_file}, {cur_file}")
            ratios.append(cur_ms / ref_ms)
            rows.append([r + 1, f"{ref_ms:.1f}", f"{cur_ms:.1f}", f"{cur_ms / ref_ms:.2f}"])
    text = (f"# Default call against {args.ref}\n\n"
            f"Machine: {machine()}. N = {args.n}, noise on A, B and C, no covariance given; "
            f"median of {args.repeats} calls per round, rounds alternate the two versions.\n\n"
            + table(["round", f"{args.ref} (ms)", "current (ms)", "ratio"], rows)
            + f"\n\nMedian ratio {np.median(ratios):.2f} (target: at most {20 / 13:.2f}, issue 9).\n")
    write_atomic(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
