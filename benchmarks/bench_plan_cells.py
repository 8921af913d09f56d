"""15 planned captures against 30 random visible ones, per cell and criterion, with the bound.

Cells: two PUMA 560 arms (AXB=YCZ), a UR5 with a camera on the flange and a fixed target
(AX=YB eye in hand), a UR5 with the target on the flange and a fixed camera (eye to hand);
the paper's medium noise; the default camera (70 deg, 0.2-1.6 m, incidence <= 60 deg); 5000
visible candidates.  Per criterion: the plan's predicted rotation and translation sigmas of
each unknown it targets over those of 30 random visible captures (median of 20 sets), and the
*bound*: the smallest rotation sigma any 15 of the candidates can give that unknown (the
continuous relaxation of a rotation-only design, a certified lower bound) over the random
30's.  A bound above 1 means no 15 of these candidates reach 30 random ones on that rotation.
The *bound anywhere* (:func:`rotation_bound_anywhere`) holds for 15 captures anywhere in joint
space; the plans themselves are moved in joint space after the selection (the default).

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

import axbycz.planning.planner as pl  # noqa: E402
from axbycz.planning.design import Selector, pose_noise, whitened_jacobians, with_pixel_noise  # noqa: E402
from axbycz.planning.candidates import feasibility  # noqa: E402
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
    model, unknowns = pl.planning_problem(arm2)
    nom = pl.nominal_poses(nominal, unknowns)
    _, _, poses = pl.candidate_pool(arm1, arm2, nom, pl.Camera(), CANDIDATES, np.random.default_rng(0), mount=mount)
    L = whitened_jacobians(model, nom, poses, with_pixel_noise(pose_noise(covs, model.measurements), pl.Camera(),
                                                               poses, arm2 is None, mount, []))
    p = L.shape[-1]
    j = unknowns.index(unknown)
    w = np.zeros(p)
    w[6 * j:6 * j + 3] = 1.0
    sel = Selector(L, np.zeros((p, p)), unknown, unknowns, w)
    return float(np.degrees(np.sqrt(max(sel.lower_bound(N), 0.0))))


def rotation_bound_anywhere(arm1, arm2, nominal, covs, mount, unknown: str, seed: int = 2) -> float:
    """A lower bound of the root-trace rotation sigma (deg) of ``unknown`` for N captures
    anywhere in joint space, not only in the pool: the marginal covariance of the rotation block
    is at least the inverse of its information block, whose trace over N captures is at most N
    times the largest per-capture trace t(q) = tr(L_rot^T L_rot); with the block's eigenvalues
    summing to that, tr(inverse) >= 9 / (N max t).  max t: over the pool, then a local ascent
    in joint space (axbycz.planning.candidates.feasibility's constraints) from its 20 best candidates."""
    model, unknowns = pl.planning_problem(arm2)
    nom = pl.nominal_poses(nominal, unknowns)
    cam = pl.Camera()
    q1, q2, poses = pl.candidate_pool(arm1, arm2, nom, cam, CANDIDATES, np.random.default_rng(0), mount=mount)
    q2 = q2 if q2 is not None else np.zeros((len(q1), 0))
    noise = pose_noise(covs, model.measurements)
    j = unknowns.index(unknown)
    blk = slice(6 * j, 6 * j + 3)

    def traces(ps):
        L = whitened_jacobians(model, nom, ps, with_pixel_noise(noise, cam, ps, arm2 is None, mount, []))
        return np.einsum("nip,nip->n", L[:, :, blk], L[:, :, blk])
    t = traces(poses)
    best = float(t.max())
    check = feasibility(arm1, arm2, nom, cam, mount=mount)
    rng = np.random.default_rng(seed)
    for k in np.argsort(-t)[:20]:
        c1, c2, cur = q1[k], q2[k], t[k]
        for it in range(40):
            step = 0.2 * (1 - it / 40) + 0.01
            p1 = c1 + rng.normal(scale=step, size=(64, len(c1)))
            p2 = c2 + rng.normal(scale=step, size=(64, len(c2)))
            ps, ok = check(p1, p2)
            if not ok.any():
                continue
            tc = traces({m: T[ok] for m, T in ps.items()})
            i = int(np.argmax(tc))
            if tc[i] > cur:
                cur, c1, c2 = tc[i], p1[ok][i], p2[ok][i]
        best = max(best, float(cur))
    return float(np.degrees(np.sqrt(9.0 / (N * best))))


def main() -> None:
    rows = []
    for name, (a1, a2, nom, mount) in cells().items():
        covs = {k: v for k, v in paper_covariances("medium").items() if k in ("ABC" if a2 is not None else "AB")}
        base = pl.random_visible_sigmas(a1, a2, nom, covs, pl.Camera(), [RANDOM_N], seed=0, mount=mount)[RANDOM_N]
        unknowns = ("X", "Y", "Z") if a2 is not None else ("X", "Y")
        bounds = {u: rotation_bound(a1, a2, nom, covs, mount, u) / base[u]["rot_deg"] for u in unknowns}
        anywhere = {u: rotation_bound_anywhere(a1, a2, nom, covs, mount, u) / base[u]["rot_deg"] for u in unknowns}
        for crit in ("D",) + unknowns:
            t = time.perf_counter()
            plan = pl.plan_poses(a1, a2, nom, N, covs, criterion=crit, seed=0, candidates=CANDIDATES, mount=mount)
            dt = time.perf_counter() - t
            for u in (unknowns if crit == "D" else (crit,)):
                rr = plan.predicted[u]["rot_deg"] / base[u]["rot_deg"]
                rt = plan.predicted[u]["trans_mm"] / base[u]["trans_mm"]
                rows.append([name, crit, u, f"{rr:.3f}", f"{rt:.3f}", "yes" if rr <= 1 and rt <= 1 else "no",
                             f"{bounds[u]:.3f}", f"{anywhere[u]:.3f}", f"{plan.optimality:.3f}", f"{dt:.1f}"])
    text = ["# 15 planned captures against 30 random visible ones", "",
            f"Machine: {machine()}. `python benchmarks/bench_plan_cells.py`: medium noise, the default camera, "
            f"{CANDIDATES} visible candidates; ratios of the predicted 1-sigma (root-trace) to those of {RANDOM_N} "
            f"random visible captures (median of 20 sets); 'bound': the smallest rotation sigma any {N} of the "
            f"candidates can give (relaxation, certified) over the random one's: above 1, no plan from this pool "
            f"can match {RANDOM_N} random captures on that rotation; 'bound anywhere': a lower bound of that "
            f"rotation sigma for {N} captures anywhere in joint space (the trace bound 9 / ({N} max_q t(q)), t the "
            f"per-capture trace of the rotation block's information, its maximum over the pool and a local ascent "
            f"under the same constraints): above 1, no {N} captures reach {RANDOM_N} random ones on that rotation; "
            f"'optimality': the plan's criterion over the pool's relaxation bound (below 1: the joint-space moves "
            f"went beyond the pool). The plans move their captures in joint space (plan_poses(refine=True), "
            f"the default).", "",
            table(["cell", "criterion", "unknown", "rot / random", "trans / random", "both <= 1",
                   "rot bound / random", "bound anywhere / random", "optimality", "s"], rows), ""]
    write_atomic(OUT, "\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
