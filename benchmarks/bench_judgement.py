"""The checks' false alarms on data like users' (issue 17): the bare default call on realistic
simulated cells (axbycz.sim.realistic: PnP noise, arm kinematic errors, 17-bit encoders; the
one-arm-still protocol) with nothing wrong in the data: how often it refuses, which warnings it
gives, and how honest its covariance is; and calibrate_joints with the arms' accuracy stated.

    python benchmarks/bench_judgement.py [--sets 100]

Writes benchmarks/results_judgement.md.
"""
from __future__ import annotations

import argparse
import collections
import os
import re
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import publish  # noqa: E402

import axbycz
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.calibration import robot_world
from axbycz.engine.metrics import nees
from axbycz.sim.realistic import quantized, realistic_cell, realistic_eye_in_hand
from axbycz.sim.scenario import default_scenario


def _default(d):
    return (axbycz.calibrate(*(d.measured[k] for k in "ABC")) if d.problem == "AXB=YCZ"
            else robot_world(d.measured["A"], d.measured["B"]))


def _joints(scenario):
    """calibrate_joints on the readings (17-bit encoders) with the arms' accuracy stated: the
    simulator's joint placement errors, 0.1 mm / 0.1 mrad per axis."""
    def call(d):
        q1, q2 = quantized(d.q1, 17), quantized(d.q2, 17)
        return axbycz.calibrate_joints(q1, d.measured["B"], q2, scenario.arm1, scenario.arm2,
                                       encoder_sigma=2 * np.pi / 2 ** 17 / np.sqrt(12), kinematic_sigma=(1e-4, 1e-4))
    return call


def cells() -> dict:
    pumas, ur5_panda = default_scenario(), default_scenario("ur5", "panda")
    return {"two PUMAs, 60 random visible": (lambda rng: realistic_cell(60, rng), 1, _default),
            "two PUMAs, one arm still (6 x 50)": (lambda rng: realistic_cell(300, rng, protocol="one_arm_still"), 4,
                                                  _default),
            "UR5 + Panda, 60 random visible": (lambda rng: realistic_cell(60, rng, scenario=ur5_panda), 1, _default),
            "UR5 eye-in-hand, 30 (robot-world)": (lambda rng: realistic_eye_in_hand(30, rng), 1, _default),
            "two PUMAs, 60 random, joints + kinematic_sigma": (lambda rng: realistic_cell(60, rng), 1, _joints(pumas)),
            "two PUMAs, one arm still, joints + kinematic_sigma": (
                lambda rng: realistic_cell(300, rng, protocol="one_arm_still"), 4, _joints(pumas)),
            "UR5 + Panda, 60 random, joints + kinematic_sigma": (
                lambda rng: realistic_cell(60, rng, scenario=ur5_panda), 1, _joints(ur5_panda))}


def _kind(w: str) -> str:
    for key in ("scale", "velocity", "sandwich", "converge", "millimetres", "given noise"):
        if key in w:
            return key
    return re.sub(r"[0-9.]+", "#", w)[:40]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=100)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_judgement.md"))
    args = ap.parse_args(argv)
    rows = []
    for name, (make, slow, call) in cells().items():
        sets = max(args.sets // slow, 5)
        refused, warned, flagged, ne, camera = collections.Counter(), collections.Counter(), [], [], 0
        t0 = time.perf_counter()
        for s in range(sets):
            d = make(np.random.default_rng(90_000 + s))
            try:
                r = call(d)
            except (ImplausibleDataError, DegenerateDataError) as exc:
                refused[type(exc).__name__] += 1
                continue
            for w in {_kind(w) for w in r.warnings}:
                warned[w] += 1
            flagged.append(len(r.outliers) / len(r.residuals.whitened))
            camera += bool((r.diagnostics.camera_test or {}).get("noted"))
            ne.append(np.mean([nees(r.estimates[k], d.truth[k], r.covariance(k)) for k in r.unknowns]))
        rows.append(f"| {name} | {sets} | {sum(refused.values())} {dict(refused) or ''} | "
                    f"{', '.join(f'{k} {v}' for k, v in warned.items()) or 'none'} | "
                    f"{100 * np.mean(flagged):.1f}% | {camera} | {np.mean(ne):.1f} | {time.perf_counter() - t0:.0f} |")
    text = "\n".join([
        "# Judgement on realistic data: false alarms of the default call", "",
        f"`python benchmarks/bench_judgement.py --sets {args.sets}`: nothing is wrong in these data (no "
        "mistake, no outlier, metric sensor, synchronized); B from the PnP Cramer-Rao covariance of a 9x6 "
        "chessboard (0.3 px), arm joint placements off by 0.1 mm / 0.1 mrad per joint (not in the model), "
        "17-bit encoders. Every refusal and every warning here is a false alarm; 'outliers flagged' is "
        "the share of measurements left out; 'camera noise noted' the sets whose notes name noise_model='camera' "
        "(the score test of a camera's depth noise: B's noise here is PnP's, so a note is right); NEES is the mean over the unknowns (6 expected: above it the "
        "covariance is optimistic, from the unmodelled arm errors). The rows 'joints + kinematic_sigma' "
        "calibrate from the joint readings with the arms' accuracy stated (calibrate_joints, "
        "kinematic_sigma=(1e-4, 1e-4): the simulator's level), so the arm errors are in the covariance.", "",
        "| cell | sets | refused | sets warned (kind) | outliers flagged | camera noise noted | mean NEES | s |",
        "|---|---|---|---|---|---|---|---|"] + rows) + "\n"
    return publish(args.out, text)


if __name__ == "__main__":
    raise SystemExit(main())
