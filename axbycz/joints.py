"""Calibration from joint-encoder readings: flange poses and their noise from arm kinematics.

Two encoder-noise models (``mode``):

* ``"propagated"``: the encoder covariance Sigma_q maps to the flange pose covariance
  ``J Sigma_q J^T`` (first order, body Jacobian J) and enters the AXB=YCZ factor's noise;
* ``"joint_space"``: each reading's joint angles are graph variables with a Gaussian prior
  at the reading, and the loop factor evaluates the forward kinematics (and its Jacobian)
  inside the graph, so large encoder noise is not linearized away.  It starts from the
  propagated solution and also returns the joint posteriors; with ``kinematic_sigma`` the
  arms' joint placement errors are graph variables too (one vector per arm, shared by every
  measurement, with that prior), so the marginals count the arms' kinematic errors.

Readings outside the joint limits are refused by default (``limits="refuse"``); with
``limits="warn"`` they are kept and listed in the result's warnings; ``"ignore"`` skips the
check.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.engine.params import refuse_constraints
from axbycz.engine import (ROBUST_DEFAULT, Block, JointProblem, Variable, calibrate_axbycz, resolve_params,
                           solve_joint)
from axbycz.errors import ImplausibleDataError
from axbycz.findings import ANYWAY, Fix, refusal
from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.measurements import measurement_stack
from axbycz.factors.kinematic import kinematic_loop_factor
from axbycz.factors.noise import residual_noise_model
from axbycz.engine.residuals import residual_vectors
from axbycz.kinematics.arm import Arm
from axbycz.kinematics.encoder import encoder_covariance, flange_poses_and_covariances
from axbycz.engine.noise_estimation import NoiseComponent, ResidualNoise
from axbycz.engine.stats import p_text
from axbycz.engine.validation import as_covariances, as_pose_array, check_same_length, pose3_list
from axbycz.result import CalibrationResult, Residuals

__all__ = ["calibrate_joints", "ENCODER_MODES", "LIMIT_POLICIES"]

ENCODER_MODES = ("propagated", "joint_space")
LIMIT_POLICIES = ("refuse", "warn", "ignore")


def _as_joints(q, arm, name: str) -> np.ndarray:
    try:
        q = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: joint readings must be numeric") from None
    if q.ndim != 2 or q.shape[1] != arm.dof:
        raise ValueError(f"{name}: expected shape (N, {arm.dof}) for {arm.name} ({arm.dof} joints), got {q.shape}")
    bad = ~np.isfinite(q)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{name}[{i}]: non-finite reading of joint {j} ({arm.joint_names[j]})")
    return q


def _check_radians(q: np.ndarray, arm, name: str) -> None:
    """Refuse readings of revolute joints beyond a turn and beyond the arm's limits: degrees
    (no radian reading of a calibration capture exceeds both; a degree reading of any pose
    but one within 6 degrees of zero in every joint does)."""
    rev = np.asarray(arm.revolute, dtype=bool)
    if not rev.any() or q.size == 0:
        return
    bound = max(2 * np.pi, float(np.max(np.abs(arm.limits[rev]))) if np.all(np.isfinite(arm.limits[rev])) else 0.0)
    size = np.abs(q[:, rev])
    if size.max() > bound + 1e-9:
        i, k = np.unravel_index(int(np.argmax(size)), size.shape)
        j = int(np.flatnonzero(rev)[k])
        raise ValueError(refusal(
            "{name}[{i}]: joint {j} ({joint}) reads {value:.6g}, beyond a turn and {arm}'s limits: the readings look "
            "like degrees; give them in radians{fix}", "joints-in-degrees",
            Fix(name, "radians", python=f" (np.radians({name}))", cli=" (the joint columns in radians)"),
            name=name, i=int(i), j=j, joint=arm.joint_names[j], value=float(q[i, j]), arm=arm.name))


def _limit_violations(q: np.ndarray, arm, name: str) -> list:
    lo, hi = arm.limits[:, 0], arm.limits[:, 1]
    out = []
    for i, j in np.argwhere((q < lo - 1e-9) | (q > hi + 1e-9)):
        out.append(f"{name}[{i}]: joint {j} ({arm.joint_names[j]}) = {q[i, j]:.6g} rad is outside "
                   f"its limits [{lo[j]:.6g}, {hi[j]:.6g}]")
    return out


def _better_arm_model(q1, B, q2, arm1, arm2, A, C):
    """(which arm, the model that fits, the model given, fit factor) when another of the arms
    the package knows (same number of joints, other kinematics) makes the loop fit plausibly and
    FIT_FACTOR times better than the models given, else None."""
    from axbycz.engine import loop_misfit
    from axbycz.kinematics import Arm
    from axbycz.engine.mistakes import FIT_FACTOR

    base = loop_misfit("AXB=YCZ", {"A": A, "B": B, "C": C})
    best = None
    for which, arm, q in (("arm 1", arm1, q1), ("arm 2", arm2, q2)):
        ref = arm.fk(q[:3])
        for name in Arm.available():
            try:
                cand = Arm.by_name(name)
            except (ValueError, OSError):
                continue
            if cand.dof != arm.dof or np.allclose(cand.fk(q[:3]), ref, atol=1e-9):
                continue                      # another joint count, or the same kinematics
            poses = {"A": cand.fk(q1) if which == "arm 1" else A, "B": B, "C": C if which == "arm 1" else cand.fk(q2)}
            m = loop_misfit("AXB=YCZ", poses)
            if m <= 1.0 and base / max(m, 1e-300) >= FIT_FACTOR and (best is None or m < best[0]):
                best = (m, which, name, arm.name, base / max(m, 1e-300))
    return None if best is None else best[1:]


def _as_arm(arm, name: str) -> Arm:
    """An Arm, or one made from a name or URDF path (Arm.by_name); TypeError naming ``name`` else."""
    if isinstance(arm, str):
        return Arm.by_name(arm)
    if not isinstance(arm, Arm):
        raise TypeError(f"{name}: expected an axbycz.kinematics.Arm or an arm name, got {type(arm).__name__}")
    return arm


def _placement_covariance(sigma, dof: int, name: str) -> np.ndarray | None:
    """(6 dof, 6 dof) covariance of the joint placements' errors from (trans_m, rot_rad), each
    the 1-sigma per axis of every joint's placement (None: the model is exact)."""
    if sigma is None:
        return None
    try:
        s = np.asarray(sigma, dtype=float)
    except (TypeError, ValueError):
        s = np.array([np.nan])
    if s.shape != (2,) or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"{name}: expected (metres, radians), the 1-sigma per axis of each joint "
                         f"placement's error, got {sigma!r}")
    return np.kron(np.eye(dof), np.diag([s[1] ** 2] * 3 + [s[0] ** 2] * 3))


@blas_limited
def calibrate_joints(q1, B, q2, arm1, arm2, *, encoder_sigma, encoder_sigma2=None,
                     kinematic_sigma=None, kinematic_sigma2=None,
                     cov_B="estimate", mode: str = "propagated", limits: str = "refuse",
                     guess=None, robust=ROBUST_DEFAULT, method: str = "mle", **options) -> CalibrationResult:
    """Solve A X B = Y C Z from joint readings of both arms and sensor poses B.

    Parameters
    ----------
    q1, q2 : (N, dof1), (N, dof2) arrays
        Joint readings of arm 1 (holding the sensor) and arm 2 (holding the tool), radians.
    B : N sensor->tool poses (4x4 or gtsam.Pose3)
    arm1, arm2 : axbycz.kinematics.Arm, or a name for Arm.by_name ("ur5", a URDF path)
        A_i = arm1.fk(q1_i) (base1->flange1), C_i = arm2.fk(q2_i) (base2->flange2).
    encoder_sigma : float or (dof1,) array
        Encoder noise sigma (rad) of arm 1, and of arm 2 unless ``encoder_sigma2`` is given.
    kinematic_sigma : (metres, radians) or None
        How far arm 1's joint placements (the fixed transforms between its joints) may be off its
        model: 1-sigma per axis of each placement's translation and rotation (an arm's absolute
        accuracy; e.g. (1e-4, 1e-4)), and arm 2's unless ``kinematic_sigma2`` is given.  These
        errors are one draw of the arm shared by every record: the flange poses' noise gets
        their per-record part (Arm.placement_jacobian) and the covariance their correlation
        (axbycz.engine.shared_errors), so the sigmas stay honest where the model is not exact; with
        ``mode="joint_space"`` each arm's placement errors are one vector variable of the graph
        with that prior (both sigmas > 0), their posterior in ``r.joint_angles``.  None: the
        arms' models are exact (the covariance is then optimistic by the kinematic errors).
        With it, B's noise estimated and no ``noise_model`` given, B's noise is estimated in a
        camera's shape (``noise_model="camera"``) when the score test of a camera's depth
        noise fires (B from PnP): with the arms' accuracy stated that model's covariance is as
        honest as the isotropic one's and its estimates more accurate (a note says so).
    cov_B : covariance spec of B (as in calibrate) or "estimate" (default: the sensor noise
        level is estimated on top of the known encoder noise).
    mode : "propagated" or "joint_space" (see the module docstring).
    limits : "refuse", "warn" or "ignore" readings outside the joint limits.
    guess, robust, method, **options : as in :func:`axbycz.calibrate`.
    """
    if mode not in ENCODER_MODES:
        raise ValueError(f"mode must be one of {ENCODER_MODES}, got {mode!r}")
    given = [k for k in ("cov_A", "cov_C") if k in options]
    if given:
        raise ValueError(f"{', '.join(given)}: calibrate_joints computes the flange poses' noise from the joint "
                         f"readings (encoder_sigma, encoder_sigma2; the arms' accuracy: kinematic_sigma); "
                         f"give those instead")
    arm1, arm2 = _as_arm(arm1, "arm1"), _as_arm(arm2, "arm2")
    if limits not in LIMIT_POLICIES:
        raise ValueError(f"limits must be one of {LIMIT_POLICIES}, got {limits!r}")
    q1 = _as_joints(q1, arm1, "q1")
    q2 = _as_joints(q2, arm2, "q2")
    B = as_pose_array(B, "B")
    n = check_same_length(q1=q1, B=B, q2=q2)
    _check_radians(q1, arm1, "q1")
    _check_radians(q2, arm2, "q2")
    violations = [] if limits == "ignore" else _limit_violations(q1, arm1, "q1") + _limit_violations(q2, arm2, "q2")
    if violations and limits == "refuse":
        more = f" (and {len(violations) - 1} more)" if len(violations) > 1 else ""
        raise ValueError(violations[0] + more + "; pass limits='warn' to keep such readings")
    S1 = encoder_covariance(encoder_sigma, arm1.dof, "encoder_sigma")
    S2 = encoder_covariance(encoder_sigma if encoder_sigma2 is None else encoder_sigma2, arm2.dof,
                          "encoder_sigma" if encoder_sigma2 is None else "encoder_sigma2")
    A, _, cov_A = flange_poses_and_covariances(arm1, q1, S1)
    C, _, cov_C = flange_poses_and_covariances(arm2, q2, S2)
    P1 = _placement_covariance(kinematic_sigma, arm1.dof, "kinematic_sigma")
    P2 = _placement_covariance(kinematic_sigma if kinematic_sigma2 is None else kinematic_sigma2, arm2.dof,
                               "kinematic_sigma" if kinematic_sigma2 is None else "kinematic_sigma2")
    correlated = {name: (arm.placement_jacobian(q), P) for name, arm, q, P in (("A", arm1, q1, P1), ("C", arm2, q2, P2))
                  if P is not None and np.any(P > 0)}
    for name, (_, P) in correlated.items():
        if mode == "joint_space" and np.any(np.diag(P) <= 0):
            arg = "kinematic_sigma2" if name == "C" and kinematic_sigma2 is not None else "kinematic_sigma"
            raise ValueError(f"{arg}: mode='joint_space' makes the placement errors graph variables with "
                             f"that prior, so both sigmas must be > 0 (or pass None)")
    try:
        result = calibrate_axbycz(A, B, C, cov_A=cov_A, cov_B=cov_B, cov_C=cov_C, guess=guess,
                           robust=robust, method=method, correlated_errors=correlated or None, **options)
        if correlated and _camera_shaped(result) and "noise_model" not in options and options.get("params") is None:
            # the arms' accuracy stated: the camera model is then as honest as the isotropic one
            # and more accurate (README "What each check decides"), so it is used
            first = result.diagnostics.camera_test or {}
            result = calibrate_axbycz(A, B, C, cov_A=cov_A, cov_B=cov_B, cov_C=cov_C, guess=guess, robust=robust,
                                      method=method, correlated_errors=correlated, noise_model="camera", **options)
            result = dataclasses.replace(result, diagnostics=result.diagnostics.with_notes([
                f"B's translation noise grows along the line of sight with the target's distance (score test of a "
                f"depth component: p {p_text(first['p'])}), so B's noise was estimated in a camera's shape "
                f"(noise_model='camera'; with the arms' accuracy stated its covariance stays honest); pass "
                f"noise_model='isotropic' to keep the isotropic model"]))
    except ImplausibleDataError as exc:
        if exc.cause is not None:       # a named mistake of B (e.g. inverted) stands as it is
            raise
        other = _better_arm_model(q1, B, q2, arm1, arm2, A, C)
        which = "arm1" if other is not None and other[0] == "arm 1" else "arm2"
        hint = (refusal("{arm} looks like a {model!r}, not a {given!r}: the loop fits {factor:.3g}x better with its "
                        "kinematics (pass {fix})", "arm-model", Fix(which, other[1]), arm=other[0], model=other[1],
                        given=other[2], factor=other[3]) if other is not None else
                f"check the arms ({arm1.name}, {arm2.name}: model, URDF and flange frame) and that the rows of "
                f"q1, B and q2 belong together")
        raise ImplausibleDataError(
            refusal("the arm model does not fit the joint readings ({what}): {hint}. To calibrate anyway pass {fix}.",
                    "arm-model", ANYWAY, what="; ".join(exc.findings), hint=hint),
            cause=None if other is None else f"arm {other[1]}", factor=None if other is None else other[3],
            findings=exc.findings) from None
    result = dataclasses.replace(result, diagnostics=dataclasses.replace(
        result.diagnostics, encoder_mode=mode, warnings=result.diagnostics.warnings + violations))
    if mode == "propagated" or method != "mle":
        return result
    if np.any(np.diag(S1) <= 0) or np.any(np.diag(S2) <= 0):
        raise ValueError("mode='joint_space' needs a positive encoder sigma for every joint")
    cov_B_given = None if isinstance(cov_B, str) else as_covariances(cov_B, n, "cov_B")
    placements = {name: P for name, (_, P) in correlated.items()}
    # the readings' residuals are reported with the kinematic errors' per-record part, as fitted
    per_record = {name: K @ P @ np.swapaxes(K, 1, 2) for name, (K, P) in correlated.items()}
    cov_A, cov_C = cov_A + per_record.get("A", 0.0), cov_C + per_record.get("C", 0.0)
    return _joint_space(result, q1, q2, A, B, C, arm1, arm2, S1, S2, cov_A, cov_B_given, cov_C,
                        robust, options, placements)


def _camera_shaped(r: CalibrationResult) -> bool:
    """The run's score test of a camera's depth noise in B's residuals noted it."""
    return bool((r.diagnostics.camera_test or {}).get("noted"))


def _sensor_covariances(r0: CalibrationResult, stack) -> np.ndarray:
    """(N, 6, 6) B's noise per record as the propagated run estimated it (each component of
    r0's noise that holds B, in its shape: isotropic, per axis or a camera's), B's right tangent;
    ``stack``: the measurements' MeasurementStack."""
    comps = [NoiseComponent(c["kind"], tuple(c["poses"]), c["axis"], c["shape"]) for c in r0.noise.components]
    theta = np.array([c["sigma"] ** 2 for c in r0.noise.components])
    return ResidualNoise(AXBYCZ, stack, {"A": None, "B": None, "C": None}).pose_covariances("B", comps, theta)


def _joint_space(r0: CalibrationResult, q1, q2, A, B, C, arm1, arm2, S1, S2, cov_A, cov_B, cov_C,
                 robust, options, placements: dict | None = None) -> CalibrationResult:
    """Joint angles as graph variables, started from the propagated-mode result ``r0``;
    ``placements`` (measured arm pose -> (6 dof, 6 dof) covariance): that arm's joint placement
    errors one vector variable with that prior, shared by every measurement (the marginals of
    the unknowns then count them).  One block of the engine's joint stage
    (axbycz.engine.solve_joint): the readings' kinematic loop factors, the joint angles and the
    placement errors variables with their priors."""
    model = AXBYCZ
    n = len(B)
    stack = measurement_stack({"A": A, "B": B, "C": C})
    if cov_B is None:       # estimated in the propagated run, in its shape
        cov_B = _sensor_covariances(r0, stack)
    # every option as the propagated fit read it: params= with the keyword options applied
    opts = resolve_params(options.get("params"), {k: v for k, v in options.items() if k != "params"})
    refuse_constraints(opts, "calibrate_joints(mode='joint_space')")
    placements = placements or {}
    pnames = {name: f"placement_{name}" for name in placements}
    # robust="auto": as in the propagated fit, Gaussian factors without its flagged outliers
    used = r0.diagnostics.used if robust == ROBUST_DEFAULT and r0.diagnostics.used is not None \
        else np.ones(n, dtype=bool)
    loss = None if robust == ROBUST_DEFAULT else robust
    # every reading keeps its prior (a flagged one is then its reading, with the encoder
    # covariance); only the measurements used enter the loop
    variables = [Variable(name, r0.estimates[name]) for name in model.unknowns]
    variables += [Variable(pnames[name], np.zeros(len(P)), P) for name, P in placements.items()]
    variables += [Variable(f"q1[{i}]", q1[i], S1) for i in range(n)]
    variables += [Variable(f"q2[{i}]", q2[i], S2) for i in range(n)]
    readings = Block("joint readings", _reading_factors(model, arm1, arm2, pose3_list(B), cov_B, used, loss,
                                                        opts.robust_threshold, pnames))
    q_names = tuple(f"q{a}[{i}]" for a in (1, 2) for i in range(n))
    sol = solve_joint(JointProblem(model.name, variables, [readings], opts, tuple(model.unknowns),
                                   q_names + tuple(pnames.values()), check_degeneracy=False))
    est = {name: sol.estimates[name] for name in model.unknowns}
    joint_angles = {
        "q1": np.stack([sol.estimates[f"q1[{i}]"] for i in range(n)]),
        "q2": np.stack([sol.estimates[f"q2[{i}]"] for i in range(n)]),
        "cov_q1": np.stack([sol.marginal[f"q1[{i}]"] for i in range(n)]),
        "cov_q2": np.stack([sol.marginal[f"q2[{i}]"] for i in range(n)]),
    }
    for name, pname in pnames.items():
        joint_angles[pname] = sol.estimates[pname]
        joint_angles[f"cov_{pname}"] = sol.marginal[pname]
    # residuals of the readings themselves (A, C from the encoders) under the propagated model
    noise = ResidualNoise(model, stack, {"A": cov_A, "B": np.array(cov_B), "C": cov_C})
    residuals = Residuals.from_vectors(residual_vectors(model, est, stack), noise.propagated(est))
    diagnostics = r0.diagnostics
    if not sol.converged:
        diagnostics = dataclasses.replace(
            diagnostics, warnings=diagnostics.warnings + ["the joint-space optimization did not converge"])
    return dataclasses.replace(
        r0, estimates=est, joint_cov=sol.joint_cov,
        residuals=residuals, iterations=r0.iterations + sol.iterations, cost=sol.cost,
        converged=r0.converged and sol.converged, diagnostics=diagnostics,
        joint_angles=joint_angles, information=None)


def _reading_factors(model, arm1: Arm, arm2: Arm, Bs: list, cov_B: np.ndarray, used: np.ndarray, loss,
                     threshold: float | None, pnames: dict):
    """The joint readings' block: a kinematic loop factor per used reading on the unknowns, its
    joint-angle variables (``q1[i]``, ``q2[i]``) and the arms' placement errors (``pnames``:
    measured arm pose -> variable name), weighted by B's noise."""
    def factors(keys: dict) -> list:
        pose_keys = [keys[name] for name in model.unknowns]
        pkeys = {name: keys[v] for name, v in pnames.items()}
        return [kinematic_loop_factor(model, pose_keys, {"A": arm1, "C": arm2},
                                      {"A": keys[f"q1[{i}]"], "C": keys[f"q2[{i}]"]}, {"B": Bs[i]},
                                      residual_noise_model(cov_B[i], loss, threshold), pkeys)
                for i in range(len(Bs)) if used[i]]
    return factors
