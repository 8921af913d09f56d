"""Which poses to capture: calibration planning from the Fisher information of the loop.

For AXB=YCZ a candidate is a pair of joint configurations (q1, q2): A = fk1(q1), C = fk2(q2)
and, at the nominal unknowns, ``B = X^-1 A^-1 Y C Z`` (the target in the sensor frame).  Its
information about the unknowns is ``J^T Sigma_e^-1 J`` (J: the loop Jacobian at the nominal
unknowns, Sigma_e: the measured poses' noise propagated to the residual, as calibrate() uses
them; axbycz.engine.bounds), and the information of a set of measurements is the sum.  The planner
draws a pool of candidates that satisfy the constraints (joint limits with a margin; the
sensor on arm 1's flange sees the target: distance within range, off-axis angle within half
the field of view, the target's +z normal facing the sensor within ``max_incidence``), picks
greedily the candidate that most improves the criterion, then exchanges (Fedorov) selected
and unselected ones while that improves it, then moves each selected capture in joint space
while that improves it, under the same constraints (axbycz.planning.joint_refine; ``refine=False`` keeps
the pool's), and orders the final set greedily (capture order: each prefix is as good as the
greedy can make it).

Criteria: "D", the log-determinant of the information (every unknown at once, scale-free), or
an unknown's name ("X", "Y", "Z"): the worse of that unknown's rotation and translation
variances (traces of its blocks of the inverse information), each in units of what n captures
drawn at random from the pool give (the pool's mean information n times, after any existing
measurements): minimax, scale-free, so the plan improves on random captures in both blocks as
far as it can in the one that improves least.  Where one block cannot improve much (the
information each capture gives on it hardly depends on the configuration: the two-PUMA Z
rotation, the UR5 eye-to-hand X rotation) the plan spends the captures on that block; the D
criterion balances all unknowns instead.  Until the information is full rank the score is
D's.

``predicted`` sigmas are the Cramer-Rao bounds in the study's form: per unknown, the root of
the trace of its rotation (deg) and translation (mm) blocks of the inverse information.
AX=YB (``arm2=None``, ``B = Y^-1 A X``): one arm with the sensor and a fixed target
(``mount="eye_in_hand"``) or a fixed sensor and the target on the arm (``"eye_to_hand"``).

With ``collision=True`` candidates in self-collision or arm-arm collision are rejected, using the
URDF's collision geometry (axbycz.kinematics.collision: Pinocchio and coal, the SRDF's disabled
pairs); arms without geometry are not checked (the plan's ``notes`` say so).

Modules: axbycz.planning.candidates (the sensor and the candidates), axbycz.planning.design (information,
selection, bound); this one the entry points and the Plan.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.axyb import AXYB
from axbycz.planning.joint_refine import refine_in_joint_space
from axbycz.planning.candidates import Camera, MOUNTS, as_matrix, candidate_pool, feasibility
from axbycz.planning.design import (CRITERIA, Selector, capture_floor, pose_noise, predicted_sigmas, prior_information,
                                whitened_jacobians, with_pixel_noise)
from axbycz.engine.validation import as_covariances

__all__ = ["Camera", "Plan", "plan_poses", "next_best", "poses_needed", "candidate_pool", "predicted_sigmas",
           "random_visible_sigmas", "planning_problem", "nominal_poses", "CRITERIA"]

@dataclass
class Plan:
    """Planned captures: ``q1`` (n, dof1) and ``q2`` (n, dof2; None for AX=YB) in capture
    order, rad; ``predicted``: {unknown: {"rot_deg", "trans_mm"}} 1-sigma bounds after all n;
    ``predicted_by_step``: the same after the first k = 1..n (inf while not full rank);
    ``poses``: the measured poses (A, B, C) the plan predicts at the nominal unknowns."""

    q1: np.ndarray
    q2: np.ndarray | None
    predicted: dict
    predicted_by_step: list
    criterion: str
    poses: dict = field(default_factory=dict)
    information: np.ndarray | None = None
    candidates: int = 0
    notes: list = field(default_factory=list)
    #: the plan's criterion over a lower bound of it for any n of the candidates (the continuous
    #: relaxation's, by Frank-Wolfe with its duality gap): 1 means no n of them do better
    #: (D: the ratio of the per-parameter determinant roots; X, Y, Z: of the weighted traces)
    optimality: float | None = None


def nominal_poses(nominal, unknowns) -> dict:
    """X, Y(, Z) as gtsam.Pose3 from a dict, a CalibrationResult or a StoredResult / file."""
    if isinstance(nominal, str):
        from axbycz.io.result_files import load_result
        nominal = load_result(nominal)
    if hasattr(nominal, "pose"):
        return {k: nominal.pose(k) for k in unknowns}
    if hasattr(nominal, "estimates"):
        return {k: nominal.estimates[k] for k in unknowns}
    missing = [k for k in unknowns if k not in nominal]
    if missing:
        raise ValueError(f"nominal needs {', '.join(unknowns)}; missing {missing}")
    return {k: gtsam.Pose3(as_matrix(nominal[k])) for k in unknowns}


def planning_problem(arm2) -> tuple:
    """(loop model, unknowns) planned for: AXB=YCZ with a second arm, AX=YB without."""
    return (AXBYCZ, ("X", "Y", "Z")) if arm2 is not None else (AXYB, ("X", "Y"))


def _noise_argument(noise, covs: dict):
    """``noise`` as given, or the cov_* arguments as a dict of 6x6 covariances (one of the two)."""
    given = {m: c for m, c in covs.items() if c is not None}
    if noise is not None and given:
        raise ValueError(f"give the noise as noise= or as {', '.join('cov_' + m for m in given)}, not both")
    if noise is not None:
        return noise
    if not given:
        raise ValueError("plan_poses needs the poses' noise: noise= (a Table I level, covariances by pose or a "
                         "result) or cov_A, cov_B, cov_C (as calibrate() takes them)")
    out = {}
    for m, c in given.items():
        cov = as_covariances(c, 1, f"cov_{m}")
        assert cov is not None                  # c is not None
        out[m] = cov[0]
    return out


def _as_arm(arm, name: str):
    """An Arm as it is, or an arm by name (example-robot-data name or URDF path, as the CLI's
    --arm1 takes it)."""
    from axbycz.kinematics import Arm
    if isinstance(arm, Arm):
        return arm
    if isinstance(arm, str):
        return Arm.by_name(arm)
    raise TypeError(f"{name} must be an axbycz.kinematics.Arm or an arm's name, got {type(arm).__name__}")


@blas_limited
def plan_poses(arm1, arm2, nominal, n: int, noise=None, *, cov_A=None, cov_B=None, cov_C=None,
               sensor: Camera | None = None, criterion: str = "D",
               existing=None, seed: int = 0, candidates: int = 5000, margin: float = 0.05,
               exchange: bool = True, mount: str = "eye_in_hand", collision: bool = False,
               refine: bool = True) -> Plan:
    """Plan ``n`` captures for AXB=YCZ (``arm2`` given) or AX=YB (``arm2`` None: the sensor on
    ``arm1``, a fixed target).

    Parameters
    ----------
    arm1, arm2 : axbycz.kinematics.Arm or an arm's name (``Arm.by_name``: example-robot-data or a
        URDF path); arm1 holds the sensor, arm2 the target/tool
    nominal : X, Y (, Z) as a dict of 4x4 / gtsam.Pose3, a CalibrationResult, or a result file
    n : captures to plan
    noise : {"A": 6x6, "B": 6x6, "C": 6x6}, a Table I level ("low", "medium", "high") or a
        CalibrationResult (its estimated noise); B's is the noise of what the sensor measures (the
        target in the sensor frame, as every command takes B), mapped to the model's B when that
        is its inverse (AX=YB eye in hand)
    cov_A, cov_B, cov_C : or the poses' noise as calibrate() takes it (a 6x6 covariance in the
        Pose3 tangent, rotation first, rad and m, or six 1-sigmas; a pose not given is
        noise-free), instead of ``noise``
    sensor : Camera (visibility constraints)
    criterion : "D" or an unknown's name (see the module docstring)
    existing : measurements already taken (a CalibrationResult or a ready OnlineCalibration):
        their information is the starting point
    seed : the candidate draws use ``numpy.random.default_rng(seed)`` (deterministic)
    candidates : size of the visible candidate pool
    mount : AX=YB only: "eye_in_hand" (sensor on ``arm1``, fixed target; X = flange -> sensor,
        Y = base -> target) or "eye_to_hand" (fixed sensor, target on ``arm1``; X = flange ->
        target, Y = base -> sensor)
    collision : reject candidates in self-collision or arm-arm collision (URDF collision geometry
        through Pinocchio and coal; arms without it, such as the DH PUMA 560, are not checked and
        the plan's ``notes`` say so)
    refine : after the selection, move each capture in joint space while that improves the
        criterion, under the same constraints (axbycz.planning.joint_refine): the plan may leave the pool
    """
    if arm2 is None and cov_C is not None:
        raise ValueError("cov_C: without arm2 the plan is for AX=YB, which has no C")
    arm1, arm2 = _as_arm(arm1, "arm1"), None if arm2 is None else _as_arm(arm2, "arm2")
    noise = _noise_argument(noise, {"A": cov_A, "B": cov_B, "C": cov_C})
    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    model, unknowns = planning_problem(arm2)
    if criterion not in CRITERIA or (criterion == "Z" and arm2 is None):
        raise ValueError(f"criterion must be one of {[c for c in CRITERIA if c in ('D',) + unknowns]}, got {criterion!r}")
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if candidates < n:
        raise ValueError(f"candidates must be at least n ({n}) to choose n captures from, got {candidates}")
    sensor = sensor or Camera()
    nom = nominal_poses(nominal, unknowns)
    covs = pose_noise(noise, model.measurements)
    rng = np.random.default_rng(seed)
    notes: list = []
    q1, q2, poses = candidate_pool(arm1, arm2, nom, sensor, candidates, rng, margin, mount=mount,
                                   collision=collision, notes=notes)

    def jacobians(ps: dict, notes: list) -> np.ndarray:
        return whitened_jacobians(model, nom, ps, with_pixel_noise(covs, sensor, ps, arm2 is None, mount, notes))
    L = jacobians(poses, notes)
    p = L.shape[-1]
    prior = prior_information(existing, p)
    weights = np.zeros(p)
    if criterion != "D":
        # the unknown's rotation and translation variances, each in units of what n random
        # captures from the pool give (the pool's mean information, n times, after the prior):
        # scale-free; the score is the worse of the two (Selector: minimax over the blocks)
        j = unknowns.index(criterion)
        M = prior + n * np.einsum("nip,niq->pq", L, L) / len(L)
        w = np.linalg.eigvalsh(0.5 * (M + M.T))
        if w[0] > 1e-9 * max(w[-1], 1e-300):
            cov = np.linalg.inv(M)
            weights[6 * j:6 * j + 3] = 1.0 / max(np.trace(cov[6 * j:6 * j + 3, 6 * j:6 * j + 3]), 1e-300)
            weights[6 * j + 3:6 * j + 6] = 1.0 / max(np.trace(cov[6 * j + 3:6 * j + 6, 6 * j + 3:6 * j + 6]), 1e-300)
        else:
            weights[6 * j:6 * j + 6] = 1.0
    sel = Selector(L, prior, criterion, unknowns, weights)
    start = sel
    if criterion != "D" and n > 1:
        # the minimax is not smooth, which greedy and exchange handle poorly: they choose by the
        # sum its relaxation bound weighs the blocks with (its Lagrangian weights), whose best
        # design is the minimax's; the moves below then score the minimax itself
        sel.lower_bound(n)
        start = Selector(L, prior, criterion, unknowns, sel.dual_weights, combine="sum")
    chosen = start.greedy(n)
    if exchange:
        chosen = start.exchange(chosen)
    Q1 = q1[chosen]
    Q2 = q2[chosen] if q2 is not None else np.zeros((len(chosen), 0))
    Lc = L[chosen]
    if refine:
        check = feasibility(arm1, arm2, nom, sensor, margin, mount, collision)
        Q1, Q2, Lc, moved = refine_in_joint_space(sel, Lc, Q1, Q2, check, lambda ps: jacobians(ps, []), rng)
        if moved:
            notes.append(f"{moved} move(s) in joint space took the captures off the candidate pool where that "
                         f"improved the criterion (axbycz.planning.joint_refine)")
    # capture order: greedy among the chosen
    order_sel = Selector(Lc, sel.prior, criterion, unknowns, sel.weights)
    order = order_sel.greedy(len(chosen))
    Q1, Q2, Lc = Q1[order], Q2[order], Lc[order]
    by_step = [predicted_sigmas(order_sel.info(order[:k + 1]), unknowns) for k in range(len(order))]
    M = order_sel.info(order)
    opt = sel.optimality_of(M, len(order)) if sel.full_rank(M) else None
    if opt is not None and opt >= 1:
        notes.append(f"the plan's criterion is within {100 * (opt - 1):.2g}% of the best any {len(order)} of the "
                     f"{len(q1)} candidates can give (a lower bound by the continuous relaxation)")
    elif opt is not None:
        notes.append(f"the plan's criterion is {100 * (1 - opt):.2g}% better than the best any {len(order)} of the "
                     f"{len(q1)} candidates can give (their relaxation's lower bound): the joint-space moves went "
                     f"beyond the pool")
    if criterion != "D":
        # how far planning can go on the unknown at all: the floor of n captures as informative
        # as the best seen (the candidates and the moved captures)
        floor = capture_floor(np.concatenate([L, Lc]), sel.prior, len(order), unknowns.index(criterion))
        got = by_step[-1][criterion]
        notes.append(f"{criterion}: the plan's {got['rot_deg']:.3g} deg / {got['trans_mm']:.3g} mm; no "
                     f"{len(order)} captures, none more informative than the best candidate, go below "
                     f"{floor['rot_deg']:.3g} deg / {floor['trans_mm']:.3g} mm (the trace bound; where the plan "
                     f"is near it, only more captures help)")
    poses_final, _ = feasibility(arm1, arm2, nom, sensor, margin, mount)(Q1, Q2)
    return Plan(q1=Q1, q2=None if q2 is None else Q2, predicted=by_step[-1],
                predicted_by_step=by_step, criterion=criterion,
                poses=poses_final, information=M, candidates=len(q1), notes=notes,
                optimality=opt)


@blas_limited
def next_best(arm1, arm2, nominal, noise, existing, **kwargs) -> Plan:
    """The single next capture that most improves the criterion given the measurements so far
    (``existing``: a CalibrationResult or a ready OnlineCalibration); other arguments as
    :func:`plan_poses`."""
    return plan_poses(arm1, arm2, nominal, 1, noise, existing=existing, **kwargs)


def poses_needed(target: dict, arm1, arm2, nominal, noise, max_n: int = 60, **kwargs) -> tuple:
    """(n, Plan): the fewest planned captures whose predicted sigmas reach ``target``
    ({unknown: (rot_deg, trans_mm)}), from one plan of ``max_n`` in capture order; raises
    ValueError if ``max_n`` do not reach it."""
    plan = plan_poses(arm1, arm2, nominal, max_n, noise, **kwargs)
    for k, step in enumerate(plan.predicted_by_step, start=1):
        if all(step[u]["rot_deg"] <= t[0] and step[u]["trans_mm"] <= t[1] for u, t in target.items()):
            return k, plan
    last = plan.predicted_by_step[-1]
    raise ValueError(f"{max_n} planned poses do not reach {target} (they give "
                     f"{ {u: (round(last[u]['rot_deg'], 4), round(last[u]['trans_mm'], 3)) for u in target} })")


def random_visible_sigmas(arm1, arm2, nominal, noise, camera, ns, seed: int = 0, draws: int = 20, *,
                          mount: str = "eye_in_hand", collision: bool = False) -> dict:
    """Median predicted 1-sigma of each unknown after n random visible captures, per n in ns
    ({n: {unknown: {"rot_deg", "trans_mm"}}}) over ``draws`` random sets drawn as plan_poses
    draws its candidates (``mount``, ``collision``): the baseline a plan is measured against."""
    model, unknowns = planning_problem(arm2)
    nom = nominal_poses(nominal, unknowns)
    rng = np.random.default_rng(seed + 1)
    _, _, poses = candidate_pool(arm1, arm2, nom, camera, 3000, rng, mount=mount, collision=collision)
    covs = with_pixel_noise(pose_noise(noise, model.measurements), camera, poses, arm2 is None, mount, [])
    L = whitened_jacobians(model, nom, poses, covs)
    out = {}
    for n in ns:
        vals = []
        for d in range(draws):
            idx = np.random.default_rng([seed, d, n]).choice(len(L), n, replace=False)
            vals.append(predicted_sigmas(np.einsum("nip,niq->pq", L[idx], L[idx]), unknowns))
        out[n] = {u: {k: float(np.median([v[u][k] for v in vals])) for k in ("rot_deg", "trans_mm")}
                  for u in unknowns}
    return out
