"""The determinacy rule on the cells users have (issue 38): false refusals of good sets at
industrial and at low-cost noise, refusals of sets that truly leave a direction undetermined,
inconsistent sets named as implausible (never degenerate), and the time a refusal takes.

    python benchmarks/bench_determinacy.py [--sets 40]

Writes benchmarks/results_determinacy.md.  The rule (axbycz.engine.observability): a direction is
undetermined when the information is singular, a posterior sigma exceeds max_sigma_rot /
max_sigma_trans, the information holds no more than the noise alone would give (the
determinacy test at level determinacy_alpha = 1e-3), or moving 3 sigma along a weak
direction changes the cost by more than a factor 2 from 4.5 (the profile check).
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine, publish  # noqa: E402

import axbycz
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.calibration import robot_world
from axbycz.engine.metrics import tangent_error
from axbycz.presets import paper_covariances
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.protocols import HEAD_NOISE, LOW_COST_NOISE, eye_in_hand, humanoid_head, mismatched_stream, one_arm_still
from axbycz.sim.realistic import realistic_cell, realistic_eye_in_hand
from axbycz.sim.scenario import default_scenario
from axbycz.sim.synthetic import Problem

PUMAS, UR5_PANDA = default_scenario(), default_scenario("ur5", "panda")


class Case:
    """Measurements, truth and the call of one simulated set."""

    def __init__(self, measured: dict, truth: dict):
        self.measured, self.truth = measured, truth

    def call(self):
        m = self.measured
        return axbycz.calibrate(m["A"], m["B"], m["C"]) if "C" in m else robot_world(m["A"], m["B"])


def _realistic(d) -> Case:
    return Case(d.measured, d.truth)


def _noisy(p: Problem, covs: dict, rng) -> Case:
    return Case(p.noisy({k: covs[k] for k in p.measurements}, rng), p.truth)


def _cell(scenario, n: int, covs: dict, rng, *, still: str | None = None) -> Case:
    """Random joint configurations of the scenario's two arms (``still``: "arm1 one axis" moves
    only arm 1's first joint, "planar" both arms' first joints only, "repeated" two poses)."""
    d = scenario.sample(n, rng)
    q1, q2 = d.q1.copy(), d.q2.copy()
    if still in ("arm1 one axis", "planar"):
        q1[:, 1:] = q1[0, 1:]
        if still == "planar":
            q2[:, 1:] = q2[0, 1:]
    if still == "repeated":
        q1, q2 = np.repeat(q1[:2], n // 2, 0), np.repeat(q2[:2], n // 2, 0)
    A, C = scenario.arm1.fk(q1), scenario.arm2.fk(q2)
    B = scenario.loop_b(A, C)
    m = {k: gaussian_noise(T, covs[k], rng) for k, T in (("A", A), ("B", B), ("C", C))}
    return Case(m, scenario.truth)


def _one_axis_up_to_noise(rng, n: int = 150) -> Case:
    """Arm 1 rotating about one axis (its own z) with random translations, 1 mrad / 1 mm noise:
    X's translation along that axis trades against Y's, whatever the translations."""
    from axbycz.sim.synthetic import random_pose
    import gtsam
    X, Y, Z = (random_pose(rng) for _ in range(3))
    A = np.array([gtsam.Pose3(gtsam.Rot3.Rz(rng.uniform(-3, 3)), rng.uniform(-0.5, 0.5, 3)).matrix() for _ in range(n)])
    C = np.array([random_pose(rng) for _ in range(n)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    cov = np.diag([1e-6] * 3 + [1e-6] * 3)
    return Case({"A": gaussian_noise(A, cov, rng), "B": gaussian_noise(B, cov, rng), "C": C}, {"X": X, "Y": Y, "Z": Z})


MEDIUM = paper_covariances("medium")

#: name -> (make(rng) -> Case, sets divisor (slow cells), expected: "good", "degenerate", "implausible" or "weak")
CELLS = {
    "two PUMAs, 60 random visible (realistic, industrial)": (lambda rng: _realistic(realistic_cell(60, rng)), 1, "good"),
    "two PUMAs, one arm still 6 x 50 (realistic)": (
        lambda rng: _realistic(realistic_cell(300, rng, protocol="one_arm_still")), 2, "good"),
    "UR5 + Panda, 60 random visible (realistic)": (
        lambda rng: _realistic(realistic_cell(60, rng, scenario=UR5_PANDA)), 1, "good"),
    "UR5 eye-in-hand, 30 (robot-world, realistic)": (lambda rng: _realistic(realistic_eye_in_hand(30, rng)), 1, "good"),
    "two PUMAs, 30 random, low-cost 1 deg / 5 mm": (lambda rng: _cell(PUMAS, 30, LOW_COST_NOISE, rng), 1, "good"),
    "UR5 + Panda, 30 random, low-cost": (lambda rng: _cell(UR5_PANDA, 30, LOW_COST_NOISE, rng), 1, "good"),
    "eye-in-hand, 20 (robot-world), low-cost": (lambda rng: _noisy(eye_in_hand(rng, 20), LOW_COST_NOISE, rng), 1, "good"),
    "one arm still 6 x 50, low-cost": (lambda rng: _noisy(one_arm_still(rng), LOW_COST_NOISE, rng), 2, "good"),
    "humanoid head twin 6 x 50 (NOTES fact 6)": (lambda rng: _noisy(humanoid_head(rng), HEAD_NOISE, rng), 1, "good"),
    "humanoid head twin at low-cost noise": (lambda rng: _noisy(humanoid_head(rng), LOW_COST_NOISE, rng), 2, "weak"),
    "two PUMAs, arm 1 about one joint axis, 40, medium": (
        lambda rng: _cell(PUMAS, 40, MEDIUM, rng, still="arm1 one axis"), 2, "degenerate"),
    "two PUMAs, both about one joint axis, 40, medium": (
        lambda rng: _cell(PUMAS, 40, MEDIUM, rng, still="planar"), 2, "degenerate"),
    "two PUMAs, two poses repeated, 40, medium": (
        lambda rng: _cell(PUMAS, 40, MEDIUM, rng, still="repeated"), 2, "degenerate"),
    "arm 1 about one axis up to 1 mrad noise, random translations, 150": (_one_axis_up_to_noise, 2, "degenerate"),
    "arm-2 stream not matching the sensor, 131 (NOTES fact 7)": (
        lambda rng: _noisy(mismatched_stream(rng), MEDIUM, rng), 4, "implausible"),
}


def _nees(r, truth) -> float:
    names = list(r.unknowns)
    xi = np.concatenate([tangent_error(r.estimates[k], truth[k]) for k in names])
    J = r.joint_covariance()[:6 * len(names), :6 * len(names)]
    return float(xi @ np.linalg.solve(J, xi)) / len(names)


def run_cell(make, sets: int, seed0: int) -> dict:
    out = collections.Counter()
    times, nees, weak_warned, other = [], [], 0, collections.Counter()
    for s in range(sets):
        case = make(np.random.default_rng(seed0 + s))
        t = time.process_time()
        try:
            r = case.call()
            out["calibrated"] += 1
            nees.append(_nees(r, case.truth))
            weak_warned += any(w.startswith("weakly determined") for w in r.warnings)
            for w in {_kind(w) for w in r.warnings if not w.startswith("weakly determined")}:
                other[w] += 1
        except DegenerateDataError:
            out["degenerate"] += 1
        except ImplausibleDataError:
            out["implausible"] += 1
        times.append(time.process_time() - t)
        out["sets"] += 1
    return {"counts": out, "times": times, "nees": nees, "weak_warned": weak_warned, "other": other}


def _kind(w: str) -> str:
    for key in ("scale", "velocity", "sandwich", "converge", "millimetres", "given noise", "HAC"):
        if key in w:
            return key
    return w[:30]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=40)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results_determinacy.md"))
    args = ap.parse_args(argv)
    rows, good, false_refusals = [], 0, 0
    for k, (name, (make, slow, expected)) in enumerate(CELLS.items()):
        sets = max(args.sets // slow, 5)
        res = run_cell(make, sets, 120_000 + 1000 * k)
        c = res["counts"]
        if expected == "good":
            good += c["sets"]
            false_refusals += c["degenerate"] + c["implausible"]
        nees = f"{np.mean(res['nees']):.2f}" if res["nees"] else "-"
        rows.append(f"| {name} | {expected} | {c['sets']} | {c['calibrated']} | {c['degenerate']} | {c['implausible']} | "
                    f"{res['weak_warned']} | {', '.join(f'{k} {v}' for k, v in res['other'].items()) or 'none'} | {nees} | {np.median(res['times']):.2f} / {max(res['times']):.2f} |")
        print(rows[-1], flush=True)
    text = "\n".join([
        "# Determinacy: refusals where the data cannot determine, results where they can", "",
        f"`python benchmarks/bench_determinacy.py --sets {args.sets}` on {machine()}, the default call "
        "(`calibrate`, or `robot_world` for eye-in-hand) with the noise estimated. 'good' sets determine every "
        "unknown (a refusal is a false one); 'degenerate' sets leave a direction undetermined (a result is a "
        "false acceptance); 'implausible' sets are inconsistent (refused, as implausible, not degenerate); "
        "'weak' is reported, not judged. 'weak sigma warned': results warning that a sigma exceeds 1 deg / 5 mm. "
        "NEES per unknown (6 expected; the realistic cells carry arm errors the model does not have). CPU "
        "seconds per call, median / max.", "",
        f"False refusals: **{false_refusals} of {good}** good sets.", "",
        "| cell | expected | sets | calibrated | degenerate | implausible | weak sigma warned | other warnings | "
        "NEES / unknown | CPU s |", "|---|---|---|---|---|---|---|---|---|---|"] + rows) + "\n"
    return publish(args.out, text)


if __name__ == "__main__":
    raise SystemExit(main())
