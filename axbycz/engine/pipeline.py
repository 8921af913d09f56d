"""The pipeline (:func:`solve`): every stage in order, then the result with its noise summary,
warnings and notes; the entry points on one set of unknowns (calibrate_axbycz, calibrate_shifted).

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.factors.loop import SCALE, shift_name
from axbycz.engine.graph import default_keys
from axbycz.engine.noise_estimation import component_sigmas
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.engine.metrics import pose_errors
from axbycz.result import CalibrationResult, Diagnostics, NoiseSummary, Residuals
from axbycz.engine.stats import chi2_sf
from axbycz.engine.params import SENSOR
from axbycz.engine.request import Request, request
from axbycz.engine.constraints import HOLD_SIGMA
from axbycz.engine.inputs import Input, initialize_problem, validated_input
from axbycz.engine.fit import Fit, constrained_start, residual_scale, reweight_and_optimize
from axbycz.engine.covariance import CovarianceOutcome, estimate_covariance
from axbycz.engine.fit_findings import fit_findings
from axbycz.engine.checks import (camera_noise_note, check_degeneracy, check_excitation, check_scale,
                                  check_time_offsets, check_unique, finish, screen_degeneracy, sigma_warnings,
                                  weak_note)
from axbycz.engine.judgement import (check_misspecified, check_plausible, mistake_before_degeneracy, noise_findings,
                                     offset_warnings, outlier_findings, plainly_plausible, screen_plausibility)


def _noise_summary(inp: Input, fit: Fit, adequacy: dict) -> NoiseSummary:
    used = fit.used & ~fit.flags
    w2 = fit.whitened()
    chi2 = float(np.sum(w2[used]))
    dof = 6 * int(used.sum()) - fit.jacobians.shape[-1]
    has_given = any(c is not None for c in inp.given.values())
    source = "given" if not inp.estimated else ("given+estimated" if has_given else "estimated")
    sig, se = component_sigmas(fit.theta, fit.theta_cov)
    comps = [{"name": c.name, "kind": c.kind, "poses": list(c.poses), "axis": c.axis, "shape": c.shape,
              "pooled": c.pooled,
              "sigma": float(sig[k]), "sigma_se": float(se[k])} for k, c in enumerate(fit.components)]
    sensor = [c for c in comps if SENSOR in c["poses"] and c["axis"] is None]
    rot = next((c["sigma"] for c in sensor if c["kind"] == "rotation"), None)
    trans = next((c["sigma"] for c in sensor if c["kind"] == "translation"), None)
    return NoiseSummary(
        source=source, estimated_pose=",".join(inp.estimated) or None,
        sigma_rot_rad=rot, sigma_trans_m=trans, chi2=chi2, dof=dof,
        p_value=chi2_sf(chi2, dof) if dof > 0 else float("nan"), passes=max(fit.passes, 1),
        components=comps, model=inp.params.noise_model if inp.estimated else "given",
        adequacy=adequacy,
        outlier_threshold=math.sqrt(inp.params.outlier_level(inp.n) * residual_scale(w2)),
        outlier_rule=inp.params.outlier_rule(inp.n) + (
            f", times the residuals' own scale {residual_scale(w2):.3g}" if residual_scale(w2) > 1 else ""))


def _constraint_notes(inp: Input) -> list:
    """What the user gave instead of the data: components held (not estimated) and priors."""
    c = inp.constraints
    if not c:
        return []
    return [f"given, not estimated from the data alone: {'; '.join(c.describe())} (their sigmas in the covariance "
            f"are those of the hold, {1e6 * HOLD_SIGMA:g} micrometres, or of the prior; the other sigmas are conditional "
            f"on them)"]


def _start(inp: Input, keys: dict) -> tuple:
    """(input, initial estimate, warnings): the initializer's start, screened for plausibility.  A
    guess the data do not fit (the loop misfits beyond 3x the plausible noise from it, while it
    fits without the guess) is dropped, with a warning naming it, rather than the data refused
    as implausible."""
    init = constrained_start(inp, initialize_problem(inp), keys)
    try:
        screen_plausibility(inp, init)
        return inp, init, []
    except ImplausibleDataError:
        if not inp.guess or inp.method == "fixed":
            raise
        free = dataclasses.replace(inp, guess={})
        free_init = constrained_start(free, initialize_problem(free), keys)
        try:
            screen_plausibility(free, free_init)
        except ImplausibleDataError:
            raise                                # the data's fault, not the guess's: named without it
    moved = []
    for name, g in inp.guess.items():
        rot, trans = pose_errors(g, free_init.estimates[name])
        moved.append(f"{name} {math.degrees(rot):.3g} deg / {1e3 * trans:.3g} mm")
    return free, free_init, [f"the guess does not fit the data (the loop misfits beyond 3x the plausible noise from it) "
                             f"and was dropped: the start from the closed forms is {', '.join(moved)} from it; "
                             f"check the guess's frames, or leave it out"]


@blas_limited
def solve(req: Request) -> CalibrationResult:
    """The pipeline on one problem of the family: every stage of the engine's docstring in
    order on ``req`` (axbycz.engine.request: the problem, the poses, their noise, the options),
    then the result with its noise summary, warnings and notes."""
    inp = validated_input(req)
    method, params, robust = inp.method, inp.params, inp.robust
    check_excitation(inp)
    keys = default_keys(inp.model)
    inp, init, guess_warnings = _start(inp, keys)
    # data that no optimization can make determined are refused before it, where nothing in them
    # looks like a mistake (a mistake is named after the fit, not taken for poor excitation)
    fit = reweight_and_optimize(inp, init, keys, screen=lambda f: screen_degeneracy(inp, f, keys)
                                if plainly_plausible(inp, f) else None)
    lin, Lam, step = finish(inp, fit, keys)
    check_degeneracy(inp, fit, Lam)      # singular whatever the noise
    # mistakes and inconsistency before degeneracy: a set no fix makes plausible is implausible
    check_plausible(inp, fit, noise_findings)
    scale_warnings, scale_test = check_scale(inp, fit)
    scale_warnings = scale_warnings + check_time_offsets(inp, fit)
    camera_notes, camera_test = camera_noise_note(inp, fit)
    check_unique(inp, init)
    check_plausible(inp, fit, outlier_findings)
    try:
        condition, weak = check_degeneracy(inp, fit, Lam, keys)
    except DegenerateDataError as exc:
        mistake_before_degeneracy(inp, exc)
    names = inp.model.unknowns
    if method == "mle":
        joint, cov = estimate_covariance(inp, fit, lin, Lam, keys)
        check_misspecified(inp, fit, cov)
        converged = step <= params.step_tol_sigma
    else:
        joint, cov = None, CovarianceOutcome()
        converged = init.details.converged
    residuals = Residuals.from_vectors(fit.vectors, fit.covs, fit.whitened())
    outliers = np.flatnonzero(fit.flags)
    summary = _noise_summary(inp, fit, cov.adequacy)
    warns, notes = fit_findings(inp, summary, converged, fit, cov)
    diagnostics = Diagnostics(
        condition=condition, step_sigma=step, step_decrease=0.5 * step ** 2, robust=robust,
        used=fit.used.copy(), noise_iterations=fit.noise_iterations,
        warnings=guess_warnings + offset_warnings(inp, fit) + warns + scale_warnings + sigma_warnings(inp, joint),
        notes=_constraint_notes(inp) + weak_note(weak) + notes + camera_notes + ([cov.note] if cov.note else []), covariance=cov.kind,
        model_covariance=cov.model, sandwich_covariance=cov.sandwich, covariance_inflation=cov.inflation,
        covariance_inflation_worst=cov.inflation_worst, scale_test=scale_test,
        camera_test=camera_test, serial_test=cov.serial, hac_covariance=cov.hac,
        held=inp.constraints.held(), priors=tuple(inp.constraints.priors))
    poses_est = {k: v for k, v in fit.estimates.items() if k in names}
    shift_est = None
    if inp.shifted:
        off = 6 * len(names) + (1 if inp.scale else 0)
        shift_est = {m: {"value": fit.estimates[shift_name(m)],
                         "sigma": None if joint is None else float(np.sqrt(max(joint[off + j, off + j], 0.0)))}
                     for j, m in enumerate(inp.shifted)}
    return CalibrationResult(problem=inp.model.name, unknowns=names, estimates=poses_est,
                             scale=fit.estimates.get(SCALE), time_shifts=shift_est,
                             method=method, joint_cov=joint, residuals=residuals, outliers=outliers,
                             iterations=fit.iterations + (init.iterations if method == "linear" else 0),
                             cost=fit.cost, converged=converged, initialization=init, noise=summary,
                             information=Lam, diagnostics=diagnostics)



def calibrate_axbycz(A, B, C, **kwargs) -> CalibrationResult:
    """AXB=YCZ on one set of unknowns: :func:`axbycz.calibrate` without groups (its keywords;
    ``correlated_errors`` as below).

    ``correlated_errors``: pose name -> (K (N, 6, q), Sigma (q, q)), the pose's error in record i
    is ``K_i delta`` with ``delta ~ N(0, Sigma)`` shared by all records (an arm's kinematic
    errors: :func:`axbycz.calibrate_joints` ``kinematic_sigma``); the fit weighs by the
    per-record part and the covariance adds the correlation (axbycz.engine.shared_errors).
    """
    return solve(request("AXB=YCZ", {"A": A, "B": B, "C": C}, **kwargs))


def calibrate_shifted(problem: str, arrays: dict, velocities: dict, *, estimate: bool = True,
                      **kwargs) -> CalibrationResult:
    """calibrate() (or calibrate_axby()) with the poses in ``velocities`` (name -> (N, 6) body
    velocities) read from streams: with ``estimate`` each gets a time-shift variable in the
    graph (axbycz.factors.loop.LoopModel.shifted), in ``r.time_shifts`` with its sigma and last
    in the joint covariance; else the velocities only serve the score test of a clock offset
    left unestimated (for axbycz.streams.stream_calibration).  ``kwargs``: calibrate()'s."""
    return solve(request(problem, arrays, shifts=velocities if estimate else None,
                         probe=None if estimate else velocities, **kwargs))
