"""15 planned captures against 30 random visible ones, per cell and criterion, with the bound.

Cells: two PUMA 560 arms (AXB=YCZ), a UR5 with a camera on the flange and a fixed target
(AX=YB eye in hand), a UR5 with the target on the flange and a fixed camera (eye to hand);
the paper's medium noise; the default camera (70 deg, 0.2-1.6 m, incidence <= 60 deg); 5000
visible candidates.  Per criterion: the plan's predicted rotation and translation sigmas of
each unknown it targets over those of 30 random visible captures (median of 20 sets), and the
*bound*: the smallest rotation sigma any 15 of the candidates can give that unknown (the
continuous relaxation of a rotation-only design, a certified lower bound) over the random
30's.  A bound above 1 means no 15 of these candidates reach 30 random ones on that rotation.

    python benchmarks/bench_plan_cells.py

Writes benchmarks/results_plan_cells.md.
"""
from __future__ import annotations

import os
import sys
import time

import gtsam
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine, table, write_atomic  # noqa: E402

import axbycz.plan as pl  # noqa: E402
from axbycz.kinematics import Arm  # noqa: E402
from axbycz.presets import paper_covariances  # noqa: E402
from axbycz.sim.scenario import default_scenario  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results_plan_cells.md")
N, RANDOM_N, CANDIDATES = 15, 30, 5000


def cells() -> dict:
    puma = default_scenario()
    ur5 = Arm.by_name("ur5")
    eih = {"X": gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([0.0, 0.05, 0.06])),
           "Y": gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Rz(0.4)), np.array([0.5, 0.1, 0.0]))}
    eth = {"X": gtsam.Pose3(gtsam.Rot3.Rz(0.2), np.array([0.02, -0.01, 0.03])),
           "Y": gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.array([0.45, 0.0, 0.75]))}
    return {"two PUMAs": (puma.arm1, puma.arm2, puma.truth, "eye_in_hand"),
            "UR5 eye in hand": (ur5, None, eih, "eye_in_hand"),
            "UR5 eye to hand": (ur5, None, eth, "eye_to_hand")}


def rotation_bound(arm1, arm2, nominal, covs, mount, unknown: str) -> float:
    """The smallest root-trace rotation sigma (deg) of ``unknown`` any N of the pool can give."""
    model, unknowns = pl._problem(arm2)
    nom = pl._nominal(nominal, unknowns)
    _, _, poses = pl.candidate_pool(arm1, arm2, nom, pl.Camera(), CANDIDATES, np.random.default_rng(0), mount=mount)
    L = pl._whitened_jacobians(model, nom, poses,
                               pl._with_pixels(pl._noise(covs, model.measurements), pl.Camera(), poses, arm2 is None,
                                               mount, []))
    p = L.shape[-1]
    j = unknowns.index(unknown)
    w = np.zeros(p)
    w[6 * j:6 * j + 3] = 1.0
    sel = pl._Selector(L, np.zeros((p, p)), unknown, unknowns, w)
    return float(np.degrees(np.sqrt(max(sel.lower_bound(N), 0.0))))


def main() -> None:
    rows = []
    for name, (a1, a2, nom, mount) in cells().items():
        covs = {k: v for k, v in paper_covariances("medium").items() if k in ("ABC" if a2 is not None else "AB")}
        base = pl.random_visible_sigmas(a1, a2, nom, covs, pl.Camera(), [RANDOM_N], seed=0, mount=mount)[RANDOM_N]
        unknowns = ("X", "Y", "Z") if a2 is not None else ("X", "Y")
        bounds = {u: rotation_bound(a1, a2, nom, covs, mount, u) / base[u]["rot_deg"] for u in unknowns}
        for crit in ("D",) + unknowns:
            t = time.perf_counter()
            plan = pl.plan_poses(a1, a2, nom, N, covs, criterion=crit, seed=0, candidates=CANDIDATES, mount=mount)
            dt = time.perf_counter() - t
            for u in (unknowns if crit == "D" else (crit,)):
                rr = plan.predicted[u]["rot_deg"] / base[u]["rot_deg"]
                rt = plan.predicted[u]["trans_mm"] / base[u]["trans_mm"]
                rows.append([name, crit, u, f"{rr:.3f}", f"{rt:.3f}", "yes" if rr <= 1 and rt <= 1 else "no",
                             f"{bounds[u]:.3f}", f"{plan.optimality:.3f}", f"{dt:.1f}"])
    text = ["# 15 planned captures against 30 random visible ones", "",
            f"Machine: {machine()}. `python benchmarks/bench_plan_cells.py`: medium noise, the default camera, "
            f"{CANDIDATES} visible candidates; ratios of the predicted 1-sigma (root-trace) to those of {RANDOM_N} "
            f"random visible captures (median of 20 sets); 'bound': the smallest rotation sigma any {N} of the "
            f"candidates can give (relaxation, certified) over the random one's: above 1, no plan from this pool "
            f"can match {RANDOM_N} random captures on that rotation; 'optimality': the plan's criterion over its "
            f"own relaxation bound.", "",
            table(["cell", "criterion", "unknown", "rot / random", "trans / random", "both <= 1",
                   "rot bound / random", "optimality", "s"], rows), ""]
    write_atomic(OUT, "\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
