"""Efficiency of the default call on the special cases (issue 23): robot-world and hand-eye
from absolute poses of an eye-in-hand camera, default call (noise estimated) against the same
call given the true covariances and against OpenCV's hand-eye methods, on the same data.

    python benchmarks/bench_special_cases.py [--sets 60] [--ns 15,30,100]

Writes benchmarks/results_special_cases.md: per noise structure, the X RMS (deg, mm) of each,
the ratio default / given, and the mean NEES of X with its 99% interval.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import publish  # noqa: E402

from axbycz.handeye import hand_eye, robot_world
from axbycz.metrics import nees, tangent_error
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.protocols import eye_in_hand
from axbycz.stats import chi2_quantile

STRUCTURES = {
    "sensor noisier (arm 0.02 deg / 0.1 mm; sensor 0.05 deg / 0.3 mm)": (0.02, 0.1, 0.05, 0.3),
    "arm noisier (arm 0.05 deg / 0.5 mm; sensor 0.02 deg / 0.1 mm)": (0.05, 0.5, 0.02, 0.1),
    "translation dominated (arm 0.01 deg / 0.5 mm; sensor 0.01 deg / 1 mm)": (0.01, 0.5, 0.01, 1.0),
}


OPENCV_METHODS = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")


def _opencv_errors(A, B, X) -> dict:
    """X's tangent error of each of OpenCV's hand-eye methods on these data."""
    import cv2
    Rg, tg = [a[:3, :3] for a in A], [a[:3, 3:4] for a in A]
    Rt, tt = [b[:3, :3] for b in B], [b[:3, 3:4] for b in B]
    out = {}
    for name in OPENCV_METHODS:
        R, t = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=getattr(cv2, f"CALIB_HAND_EYE_{name}"))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t.ravel()
        out[name] = tangent_error(T, X)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=60)
    ap.add_argument("--ns", default="15,30,100", help="poses per set, comma-separated")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_special_cases.md"))
    args = ap.parse_args(argv)
    lo, hi = chi2_quantile(0.005, 6 * args.sets) / args.sets, chi2_quantile(0.995, 6 * args.sets) / args.sets
    rows = []
    ns = [int(v) for v in args.ns.split(",")]
    for n, (label, (ar, at, sr, st)) in ((n, item) for n in ns for item in STRUCTURES.items()):
        cA = isotropic_covariance(np.radians(ar), at * 1e-3)
        cB = isotropic_covariance(np.radians(sr), st * 1e-3)
        err = {k: [] for k in ("default", "given", "hand-eye") + OPENCV_METHODS}
        ne = {k: [] for k in ("default", "given", "hand-eye")}
        for s in range(args.sets):
            rng = np.random.default_rng(23_000 + s)
            p = eye_in_hand(rng, n)
            m = p.noisy({"A": cA, "B": cB}, rng)
            X = p.truth["X"]
            fits = {"default": robot_world(m["A"], m["B"]),
                    "given": robot_world(m["A"], m["B"], cov_A=cA, cov_B=cB),
                    "hand-eye": hand_eye(m["A"], m["B"])}
            for k, r in fits.items():
                err[k].append(tangent_error(r.X, X))
                ne[k].append(nees(r.X, X, r.covariance("X")))
            for k, e in _opencv_errors(m["A"], m["B"], X).items():
                err[k].append(e)
        rms = {k: (np.degrees(np.sqrt(np.mean(np.sum(np.array(v)[:, :3] ** 2, 1)))),
                   1e3 * np.sqrt(np.mean(np.sum(np.array(v)[:, 3:] ** 2, 1)))) for k, v in err.items()}
        # the best OpenCV method: the smallest RMS rotation error, then translation
        best = min(OPENCV_METHODS, key=lambda k: rms[k][0] / rms["given"][0] + rms[k][1] / rms["given"][1])
        rms["opencv"] = rms[best]
        rows.append((f"N = {n}, {label}; OpenCV best: {best.lower()}", rms,
                     {k: float(np.mean(v)) for k, v in ne.items()}))
    lines = ["# Special cases: the default call against the bound", "",
             f"`python benchmarks/bench_special_cases.py --sets {args.sets} --ns {args.ns}`: eye-in-hand camera "
             f"(axbycz.sim.protocols.eye_in_hand: target 0.5-1.5 m away), {args.sets} sets of N poses per "
             "noise structure, Gaussian per-axis noise; X RMS error (rotation deg, translation mm). "
             "'given': the same call with the true covariances; 'opencv best': of Tsai, Park, Horaud, Andreff, "
             f"Daniilidis the one with the smallest RMS errors (rotation and translation relative to 'given', summed) "
             f"over the sets. Mean NEES of X, 99% "
             f"interval {lo:.2f}-{hi:.2f}.", "",
             "| noise | robot-world default | given | ratio (rot, trans) | hand-eye default | opencv best | "
             "NEES default / given / hand-eye |", "|---|---|---|---|---|---|---|"]
    for label, rms, ne in rows:
        d, g, h, o = rms["default"], rms["given"], rms["hand-eye"], rms["opencv"]
        lines.append(f"| {label} | {d[0]:.4f} / {d[1]:.3f} | {g[0]:.4f} / {g[1]:.3f} | "
                     f"{d[0] / g[0]:.3f}, {d[1] / g[1]:.3f} | {h[0]:.4f} / {h[1]:.3f} | {o[0]:.4f} / {o[1]:.3f} | "
                     f"{ne['default']:.2f} / {ne['given']:.2f} / {ne['hand-eye']:.2f} |")
    text = "\n".join(lines) + "\n"
    return publish(args.out, text)


if __name__ == "__main__":
    raise SystemExit(main())
