"""AX=YB batch calibration against OpenCV's Shah closed form, same process, same data.

Usage: python benchmarks/bench_batch_vs_opencv.py [--ns 100,1000,3000] [--rounds 7] [--out FILE]

Data: ``A_i X = Y B_i`` (OpenCV's robot-world equation ``world2cam base2world = gripper2cam
base2gripper``: A = world2cam, X = base2world, Y = gripper2cam, B = base2gripper), random poses, noise 0.05 deg / 0.2 mm on A and 0.02 deg /
0.1 mm on B.  Times (median over rounds, the methods alternating within each round):
``cv2.calibrateRobotWorldHandEye(..., CALIB_ROBOT_WORLD_HAND_EYE_SHAH)``, our closed form alone
(``axbycz.engine.linear.axyb_closed_form``), the linear call through the pipeline (``method="linear"``:
validation, checks, covariance), the default call with the noise given and the default call
(noise estimated).  Wall time and CPU time (``time.process_time``: all threads of the process)
side by side.  Targets (issue 37): the default call <= 2.5x Shah at N=100 and <= 2x at N=1000,
the noise given <= 1.5x at both.  The X errors show what each buys.

Threads (issue 37, item 1): the default call again with BLAS left at the machine's thread count
(``axbycz.engine.threads.BLAS_THREADS = None``) beside the library's cap, each on an idle
machine and with every core busy (one spinning process per core); target: the busy wall time
<= 3x the idle one.
CPU time of a call measured right after an uncapped one (Shah, our closed form) can include
OpenBLAS's worker threads spinning down from it (seen as CPU above wall in "ours linear").
Writes markdown tables to FILE and prints them.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, publish, table  # noqa: E402

import axbycz  # noqa: E402
from axbycz.engine.metrics import tangent_error  # noqa: E402
from axbycz.sim.noise import gaussian_noise, isotropic_covariance  # noqa: E402


def data(n: int, seed: int = 0):
    import gtsam
    rng = np.random.default_rng(seed)
    pose = lambda s: gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), s * rng.normal(size=3)]).matrix()
    X, Y = pose(0.5), pose(0.3)
    B = np.stack([pose(0.5) for _ in range(n)])
    A = np.stack([Y @ b @ np.linalg.inv(X) for b in B])
    cA, cB = isotropic_covariance(np.radians(0.05), 2e-4), isotropic_covariance(np.radians(0.02), 1e-4)
    return gaussian_noise(A, cA, rng), gaussian_noise(B, cB, rng), cA, cB, X


def shah(A, B):
    import cv2
    Rb, tb, Rg, tg = cv2.calibrateRobotWorldHandEye(list(A[:, :3, :3]), list(A[:, :3, 3:]), list(B[:, :3, :3]),
                                                    list(B[:, :3, 3:]), method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH)
    base2world = np.eye(4)
    base2world[:3, :3], base2world[:3, 3] = Rb, np.ravel(tb)
    return base2world                        # X: OpenCV's world2cam base2world = gripper2cam base2gripper


def closed_form(A, B):
    """Our Kronecker closed form alone (axbycz.engine.linear.axyb_closed_form), as X."""
    from axbycz.engine.linear import axyb_closed_form
    RX, tX, _, _ = axyb_closed_form(A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3])
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = RX, tX
    return X


def _spin(stop) -> None:
    while not stop.is_set():
        pass


def busy_cores():
    """One spinning process per core; call the returned function to stop them."""
    import multiprocessing as mp
    stop = mp.Event()
    procs = [mp.Process(target=_spin, args=(stop,), daemon=True) for _ in range(os.cpu_count() or 1)]
    for p in procs:
        p.start()
    time.sleep(0.2)

    def done() -> None:
        stop.set()
        for p in procs:
            p.join()
    return done


def timed(f, rounds: int) -> tuple:
    """Median wall and CPU seconds of ``f()`` over ``rounds`` calls."""
    wall, cpu = [], []
    for _ in range(rounds):
        t, c = time.perf_counter(), time.process_time()
        f()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return float(np.median(wall)), float(np.median(cpu))


def thread_rows(A, B, rounds: int) -> list:
    """The default call: BLAS capped or not, idle or every core busy (wall and CPU ms)."""
    from axbycz.engine import threads
    default = threads.BLAS_THREADS
    out = {}
    for busy in (False, True):
        stop = busy_cores() if busy else None
        try:
            for cap in (default, None):
                threads.BLAS_THREADS = cap
                out[busy, cap] = timed(lambda: axbycz.calibrate_axyb(A, B), rounds)
        finally:
            threads.BLAS_THREADS = default
            if stop:
                stop()
    rows = []
    for cap, label in ((default, f"capped at {default} (library default)"), (None, "machine default")):
        (wi, ci), (wb, cb) = out[False, cap], out[True, cap]
        rows.append([len(A), label, f"{1e3 * wi:.1f}", f"{1e3 * ci:.1f}", f"{1e3 * wb:.1f}", f"{1e3 * cb:.1f}",
                     f"{wb / wi:.1f}"])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="100,1000,3000")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_batch_vs_opencv.md"))
    args = ap.parse_args(argv)
    rows: list = []
    trows: list = []
    for n in (int(v) for v in args.ns.split(",")):
        A, B, cA, cB, X = data(n)
        methods = {
            "OpenCV Shah": lambda: shah(A, B),
            "ours closed form": lambda: closed_form(A, B),
            "ours linear": lambda: axbycz.calibrate_axyb(A, B, method="linear", cov_A=cA, cov_B=cB).estimates["X"].matrix(),
            "ours, noise given": lambda: axbycz.calibrate_axyb(A, B, cov_A=cA, cov_B=cB).estimates["X"].matrix(),
            "ours default": lambda: axbycz.calibrate_axyb(A, B).estimates["X"].matrix(),
        }
        wall: dict = {k: [] for k in methods}
        cpu: dict = {k: [] for k in methods}
        errors = {}
        for k, f in methods.items():
            errors[k] = tangent_error(f(), X)                       # also the warm-up
        for _ in range(args.rounds):
            for k, f in methods.items():
                w, c = timed(f, 1)
                wall[k].append(w)
                cpu[k].append(c)
        mw = {k: float(np.median(v)) for k, v in wall.items()}
        mc = {k: float(np.median(v)) for k, v in cpu.items()}
        for k in methods:
            rot, tra = np.linalg.norm(errors[k][:3]), np.linalg.norm(errors[k][3:])
            rows.append([n, k, f"{1e3 * mw[k]:.1f}", f"{1e3 * mc[k]:.1f}", f"{mw[k] / mw['OpenCV Shah']:.1f}",
                         f"{mc[k] / mc['OpenCV Shah']:.1f}", f"{1e6 * mw[k] / n:.0f}", f"{np.degrees(rot):.4f}",
                         f"{1e3 * tra:.3f}"])
        if n in (100, 1000):
            trows += thread_rows(A, B, args.rounds)
    text = ("# AX=YB: the batch calibration against OpenCV's Shah closed form\n\n"
            f"`python benchmarks/bench_batch_vs_opencv.py --ns {args.ns} --rounds {args.rounds}`. Machine: {machine()}. "
            "Same process and data; the methods alternate within each round; medians over the rounds.\n\n"
            + table(["N", "method", "wall ms", "CPU ms", "x Shah (wall)", "x Shah (CPU)", "wall us / pose",
                     "X rot err (deg)", "X tra err (mm)"], rows)
            + "\n\nTargets (issue 37): the default call <= 2.5x Shah at N = 100 and <= 2x at N = 1000; "
              "the noise given <= 1.5x Shah at both.\n\n"
            "## The default call and BLAS threads, idle and with every core busy\n\n"
            + table(["N", "BLAS threads", "idle wall ms", "idle CPU ms", "busy wall ms", "busy CPU ms",
                     "busy / idle wall"], trows)
            + "\n\nTarget (issue 37): busy wall <= 3x idle wall.\n")
    return publish(args.out, text)


if __name__ == "__main__":
    sys.exit(main())
