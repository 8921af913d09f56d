"""Our per-frame loop factor against a minimal hand-written CustomFactor of the same loop.

Usage: python benchmarks/bench_factor_speed.py [--calls 3000] [--rounds 7] [--out FILE]

Times, in the same process and interleaved round by round (this VM's speed drifts), one
``linearize`` and one ``error`` of ``axbycz.factors.loop_factor`` and of a 25-line
hand-written CustomFactor of the same loop (GTSAM compose / between / Logmap Jacobians, as a
GTSAM user writes it), for AXB=YCZ (X, Y, Z variables) and AX=XB; an LM solve of a graph of
N per-frame factors with each; and the batch factor's cost per measurement over N.
Target (issue 21): linearization <= 1.3x the hand-written factor; batch cost per
measurement flat in N.  Writes a markdown table to FILE and prints it.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import gtsam
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, publish, table  # noqa: E402

from axbycz.factors import Loop, batch_loop_factor, loop_factor, measurement_stack  # noqa: E402


def _pose(rng, s=1.0) -> gtsam.Pose3:
    return gtsam.Pose3.Expmap(s * rng.normal(size=6))


def _F() -> np.ndarray:
    return np.zeros((6, 6), order="F")


def hand_axbycz(noise, kx, ky, kz, A, B, C) -> gtsam.CustomFactor:
    """A X B = Y C Z as a GTSAM user writes it: e = Log((Y C Z)^-1 A X B)."""
    def error(this, values, H):
        x, y, z = values.atPose3(kx), values.atPose3(ky), values.atPose3(kz)
        if H is None:
            return gtsam.Pose3.Logmap(y.compose(C).compose(z).between(A.compose(x).compose(B)))
        Hxb, Hy, Hyc, Hz, Hr, Hl, Hlog = _F(), _F(), _F(), _F(), _F(), _F(), _F()
        L = A.compose(x).compose(B, Hxb, None)
        R = y.compose(C, Hy, None).compose(z, Hyc, Hz)
        e = gtsam.Pose3.Logmap(R.between(L, Hr, Hl), Hlog)
        M = Hlog @ Hr
        H[0], H[1], H[2] = Hlog @ Hl @ Hxb, M @ Hyc @ Hy, M @ Hz
        return e
    return gtsam.CustomFactor(noise, [kx, ky, kz], error)


def hand_axxb(noise, kx, A, B) -> gtsam.CustomFactor:
    """A X = X B: e = Log((X B)^-1 A X)."""
    def error(this, values, H):
        x = values.atPose3(kx)
        if H is None:
            return gtsam.Pose3.Logmap(x.compose(B).between(A.compose(x)))
        Hx, Hr, Hl, Hlog = _F(), _F(), _F(), _F()
        R = x.compose(B, Hx, None)
        e = gtsam.Pose3.Logmap(R.between(A.compose(x), Hr, Hl), Hlog)
        H[0] = Hlog @ (Hl + Hr @ Hx)
        return e
    return gtsam.CustomFactor(noise, [kx], error)


def _problem(rng, spec: str):
    """Truth, one measurement and Values slightly off the truth."""
    noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    if spec == "A X B = Y C Z":
        X, Y, Z, A, C = (_pose(rng) for _ in range(5))
        B = X.inverse().compose(A.inverse()).compose(Y).compose(C).compose(Z)
        keys = {"X": 1, "Y": 2, "Z": 3}
        meas, truth = {"A": A, "B": B, "C": C}, {"X": X, "Y": Y, "Z": Z}
        hand = hand_axbycz(noise, 1, 2, 3, A, B, C)
    else:
        X, A = _pose(rng), _pose(rng)
        B = X.inverse().compose(A).compose(X)
        keys, meas, truth = {"X": 1}, {"A": A, "B": B}, {"X": X}
        hand = hand_axxb(noise, 1, A, B)
    ours = loop_factor(Loop(spec), keys, meas, noise)
    vals = gtsam.Values()
    for s, k in keys.items():
        vals.insert(k, truth[s].compose(gtsam.Pose3.Expmap(1e-3 * rng.normal(size=6))))
    return hand, ours, vals


def per_call(fn, calls: int) -> float:
    t = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t) / calls


def factor_rows(calls: int, rounds: int) -> list:
    rng = np.random.default_rng(0)
    rows = []
    for spec in ("A X B = Y C Z", "A X = X B"):
        hand, ours, vals = _problem(rng, spec)
        gap = np.abs(hand.linearize(vals).augmentedJacobian() - ours.linearize(vals).augmentedJacobian()).max()
        assert gap < 1e-9, gap                                 # the same factor
        t = {(w, op): [] for w in ("hand", "ours") for op in ("lin", "err")}
        for _ in range(rounds):
            for w, f in (("hand", hand), ("ours", ours)):
                t[w, "lin"].append(per_call(lambda: f.linearize(vals), calls))
                t[w, "err"].append(per_call(lambda: f.error(vals), calls))
        med = {k: float(np.median(v)) for k, v in t.items()}
        rows.append([spec, f"{1e6 * med['hand', 'lin']:.1f}", f"{1e6 * med['ours', 'lin']:.1f}",
                     f"{med['ours', 'lin'] / med['hand', 'lin']:.2f}", f"{1e6 * med['hand', 'err']:.1f}",
                     f"{1e6 * med['ours', 'err']:.1f}", f"{med['ours', 'err'] / med['hand', 'err']:.2f}"])
    return rows


def solve_rows(n: int, rounds: int) -> list:
    """LM on n per-frame AXB=YCZ factors (noisy measurements), hand-written vs ours."""
    rng = np.random.default_rng(1)
    X, Y, Z = (_pose(rng) for _ in range(3))
    noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    graphs = {"hand": gtsam.NonlinearFactorGraph(), "ours": gtsam.NonlinearFactorGraph()}
    for _ in range(n):
        A, C = _pose(rng), _pose(rng)
        B = X.inverse().compose(A.inverse()).compose(Y).compose(C).compose(Z).compose(
            gtsam.Pose3.Expmap(1e-3 * rng.normal(size=6)))
        graphs["hand"].add(hand_axbycz(noise, 1, 2, 3, A, B, C))
        graphs["ours"].add(loop_factor(Loop("A X B = Y C Z"), {"X": 1, "Y": 2, "Z": 3}, {"A": A, "B": B, "C": C}, noise))
    init = gtsam.Values()
    for k, T in ((1, X), (2, Y), (3, Z)):
        init.insert(k, T.compose(gtsam.Pose3.Expmap(0.02 * rng.normal(size=6))))
    t = {"hand": [], "ours": []}
    for _ in range(rounds):
        for w, g in graphs.items():
            s = time.perf_counter()
            gtsam.LevenbergMarquardtOptimizer(g, init).optimize()
            t[w].append(time.perf_counter() - s)
    h, o = float(np.median(t["hand"])), float(np.median(t["ours"]))
    return [[n, f"{1e3 * h:.1f}", f"{1e3 * o:.1f}", f"{o / h:.2f}"]]


def batch_rows(ns, rounds: int) -> list:
    """batch_loop_factor linearization per measurement over N (AXB=YCZ)."""
    rng = np.random.default_rng(2)
    model = Loop("A X B = Y C Z").model(("X", "Y", "Z"))
    vals = gtsam.Values()
    for k in (1, 2, 3):
        vals.insert(k, _pose(rng))
    rows = []
    for n in ns:
        stack = measurement_stack({m: np.stack([_pose(rng).matrix() for _ in range(n)]) for m in "ABC"})
        f = batch_loop_factor(model, [1, 2, 3], stack, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3))
        calls = max(3, 3000 // n)
        t = float(np.median([per_call(lambda: f.linearize(vals), calls) for _ in range(rounds)]))
        rows.append([n, f"{1e3 * t:.2f}", f"{1e6 * t / n:.1f}"])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_factor_speed.md"))
    args = ap.parse_args(argv)
    f = factor_rows(args.calls, args.rounds)
    s = solve_rows(250, max(3, args.rounds // 2))
    b = batch_rows((10, 100, 1000, 10000), args.rounds)
    text = ("# Per-frame factor speed against a hand-written CustomFactor\n\n"
            f"`python benchmarks/bench_factor_speed.py --calls {args.calls} --rounds {args.rounds}`. Machine: {machine()}. "
            "Same process, the two factors timed alternately in each round; medians over the rounds.\n\n"
            "## One factor (microseconds per call)\n\n"
            + table(["loop", "hand linearize", "ours linearize", "ratio", "hand error", "ours error", "ratio"], f)
            + "\n\nTarget (issue 21): linearize ratio <= 1.3.\n\n"
            "## LM solve of N per-frame AXB=YCZ factors (ms)\n\n"
            + table(["N", "hand", "ours", "ratio"], s)
            + "\n\n## Batch factor (all N measurements in one factor): one linearization\n\n"
            + table(["N", "ms", "us / measurement"], b) + "\n")
    return publish(args.out, text)


if __name__ == "__main__":
    sys.exit(main())
