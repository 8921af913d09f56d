"""The information stage and the checks after the fit: convergence (the remaining step in
posterior sigmas), motion excitation, determinacy (directions the data do not determine: the
tests of axbycz.engine.observability and the profile check), B's scale and unestimated clock offsets
(score tests), a unique solution.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.findings import ANYWAY, Finding, Fix, refusal
from axbycz.factors.batch import whitening
from axbycz.factors.evaluation import noise_transfers
from axbycz.factors.loop import SCALE
from axbycz.engine.graph import read_estimates
from axbycz.engine.marginals import information
from axbycz.engine.noise_estimation import NoiseComponent, ResidualNoise
from axbycz.engine.reml import component_score
from axbycz.engine.optimizer import optimize
from axbycz.engine.residuals import residuals_and_jacobians
from axbycz.engine.observability import (SCALAR_KIND, block_layout, check_motion_excitation, check_observability,
                                  describe_weak, determinacy, one_axis_arm, refuse)
from axbycz.factors.measurements import right_perturbed
from axbycz.engine.mistakes import scale_mistake
from axbycz.result import Initialization
from axbycz.engine.stats import norm_sf, p_text
from axbycz.engine.params import (CAMERA_NOTE_ALPHA, DETERMINACY_GATE, DETERMINACY_NOISE_Z, EXACT_EXCITATION_RAD, MIN_NOISE_DOF,
                                  PROFILE_DIRECTIONS, PROFILE_K, SCALE_FIT, SCALE_GROSS_REL, SCALE_WARN_ALPHA,
                                  SCALE_WARN_REL, SCALE_WARN_Z, SCALE_Z, SENSOR, WARN_P)
from axbycz.engine.inputs import Input
from axbycz.engine.fit import Fit, calibration_graph
from axbycz.engine.covariance import hac_meat, robust_weights, serial_correlation


def _relative_noise_sq(inp: Input, fit: Fit) -> float:
    """sigma_eff^2: the residual rotation variance (rad^2) plus the translation variance over
    the data's squared length scale (mean squared translation of the measured poses)."""
    used = fit.used & ~fit.flags
    S = fit.covs[used]
    rot = float(np.mean(np.trace(S[:, :3, :3], axis1=1, axis2=2))) / 3
    trans = float(np.mean(np.trace(S[:, 3:, 3:], axis1=1, axis2=2))) / 3
    L2 = float(np.mean([np.mean(np.sum(T[:, :3, 3] ** 2, axis=1)) for T in inp.arrays.values()]))
    return rot + (trans / L2 if L2 > 0 else 0.0)


def _information(inp: Input, fit: Fit, keys: dict) -> tuple:
    """(linearized graph, Lambda, remaining Gauss-Newton step in posterior sigmas)."""
    graph = calibration_graph(inp, keys, fit.covs, fit.used, fit.loss)
    # the graph's error: from the residuals at hand for a Gaussian loss (fit.vectors are at
    # fit.values), else GTSAM's robust cost
    fit.cost = (0.5 * float(np.sum(fit.whitened()[fit.used]))
                if fit.loss is None else float(graph.error(fit.values)))
    lin = graph.linearize(fit.values)
    Lam, eta = information(lin, keys, inp.names)
    try:
        step = float(np.sqrt(max(eta @ np.linalg.solve(Lam, eta), 0.0)))
    except np.linalg.LinAlgError:
        step = float("inf")
    return lin, Lam, step


def finish(inp: Input, fit: Fit, keys: dict) -> tuple:
    """Information at the final estimate; one more optimization under the final noise model if
    the remaining step is not negligible (the estimate must be its optimum): a Gauss-Newton
    step within a sigma of it (quadratic convergence), else Levenberg-Marquardt."""
    if fit.passes == 0 and inp.method == "mle":     # no optimization ran: Jacobians still needed
        fit.vectors, fit.jacobians = residuals_and_jacobians(inp.model, fit.estimates, inp.stack)
    lin, Lam, step = _information(inp, fit, keys)
    budget = inp.params.max_iterations - fit.iterations
    if inp.method == "mle" and step > inp.params.step_tol_sigma and budget > 0:
        if step <= 1.0:     # within a sigma of the optimum: one Gauss-Newton step converges
            try:
                delta = lin.optimize()
            except RuntimeError:
                # GTSAM finds the system indeterminate (its Cholesky, stricter than the step's
                # solve): no step; the degeneracy check that follows names the direction
                return lin, Lam, step
            fit.values = fit.values.retract(delta)
            fit.iterations += 1
        else:
            out = optimize(calibration_graph(inp, keys, fit.covs, fit.used, fit.loss), fit.values,
                           max_iterations=budget)
            fit.values, fit.iterations = out.values, fit.iterations + out.iterations
        fit.estimates = read_estimates(fit.values, keys, inp.model)
        fit.vectors, fit.jacobians = residuals_and_jacobians(inp.model, fit.estimates, inp.stack)
        lin, Lam, step = _information(inp, fit, keys)
    return lin, Lam, step


def check_excitation(inp: Input) -> None:
    """Refuse, before any fit, arms whose rotations span fewer than two axes exactly (below
    EXACT_EXCITATION_RAD: rotations about one axis to the digits given, no rotation, one pose
    repeated): the unknowns on that arm's side are undetermined whatever the noise, and the
    optimizer would only meet a singular system.  Degeneracy under noise is judged after the
    fit, on the information matrix (check_observability)."""
    check_arms(inp, EXACT_EXCITATION_RAD, "numerical precision")


def check_arms(inp: Input, limit_rad: float, limit_name: str) -> None:
    """check_motion_excitation on the spec's arm poses (their rotations must span two axes by
    more than ``limit_rad``); not where components are held or priors given, which may determine
    what the motions leave undetermined (then the information matrix decides)."""
    if inp.constraints:
        return
    check_motion_excitation([(pose, frame, unknowns, inp.arrays[pose][:, :3, :3], relative)
                             for pose, frame, unknowns, relative in inp.spec.arms],
                            inp.model.name, limit_rad, limit_name)


def _in_fit(fit: Fit) -> np.ndarray:
    """Indices of the measurements the fit's information counts (the flagged ones left out,
    unless a robust loss keeps them down-weighted)."""
    return np.flatnonzero(fit.used & ~fit.flags) if fit.loss is None else np.flatnonzero(fit.used)


def _noise_changes(inp: Input, fit: Fit, idx: np.ndarray) -> tuple:
    """(D (n, C, 6, P), W (n, 6, 6)) of the measurements ``idx``: the change of each residual
    Jacobian (at the fit's estimate) when one measured pose moves by one column of its noise's
    square root (a one-sigma move of a whitened noise coordinate: C of them, 6 per noisy pose;
    estimated levels at their upper DETERMINACY_NOISE_Z standard-error bound), and the inverse
    residual covariances (axbycz.engine.observability.determinacy)."""
    noise = ResidualNoise(inp.model, inp.stack, inp.given, fit.components)
    # estimated noise levels at their upper bound: a level estimated low would pass directions
    # the noise alone informs as determined (params.DETERMINACY_NOISE_Z)
    theta = fit.theta + DETERMINACY_NOISE_Z * np.sqrt(np.clip(np.diag(fit.theta_cov), 0.0, None)) \
        if len(fit.theta) else fit.theta
    stack = inp.stack if len(idx) == inp.n else inp.stack.subset(idx)
    # (the Jacobians at the initial estimate are not taken where no noise is estimated)
    J0 = fit.jacobians[idx] if fit.jacobians.any() else residuals_and_jacobians(inp.model, fit.estimates, stack)[1]
    D = []
    for pose in inp.model.measurements:
        w, U = np.linalg.eigh(noise.pose_covariances(pose, fit.components, theta)[idx])
        roots = U * np.sqrt(np.clip(w, 0.0, None))[:, None, :]
        for c in range(6):
            if not roots[:, :, c].any():
                continue
            moved = stack.replaced(pose, right_perturbed(stack.matrices[pose], roots[:, :, c]))
            D.append(residuals_and_jacobians(inp.model, fit.estimates, moved)[1] - J0)
    if not D:
        D = [np.zeros_like(J0)]
    return np.stack(D, axis=1), np.linalg.inv(fit.covs[idx])


def _weakly_informed(inp: Input, fit: Fit, Lam: np.ndarray) -> bool:
    """Whether the determinacy test could refuse: the smallest eigenvalue of the scaled
    information is below DETERMINACY_GATE times the relative noise level squared (above it the
    noise's share of any direction's information is far too small to matter)."""
    d = np.sqrt(np.clip(np.diag(Lam), 1e-300, None))
    low = float(np.linalg.eigvalsh(Lam / np.outer(d, d))[0])
    return low < DETERMINACY_GATE * _relative_noise_sq(inp, fit)


def _tested(inp: Input, fit: Fit, Lam: np.ndarray) -> list:
    """axbycz.engine.observability.determinacy at the fit where it could matter, else []."""
    if inp.params.determinacy_alpha >= 1 or not _weakly_informed(inp, fit, Lam):
        return []
    D, W = _noise_changes(inp, fit, _in_fit(fit))
    return determinacy(Lam, D, W, inp.names, inp.params.determinacy_alpha)


def _refuse_undetermined(inp: Input, fit: Fit, tested: list) -> None:
    """Refuse the directions of ``tested`` that hold no more information than the noise makes,
    naming the component to hold where an arm rotates about one axis up to its noise."""
    failing = [c for c in tested if c["q"] <= c["q_crit"]]
    if failing:
        refuse(inp.model.name, [dict(p, group=g, q=c["q"], q_crit=c["q_crit"], alpha=inp.params.determinacy_alpha)
                                for g, c in enumerate(failing) for p in c["parts"]], _one_axis(inp, fit))


def _one_axis(inp: Input, fit: Fit) -> tuple | None:
    """axbycz.engine.observability.one_axis_arm on the spec's arms, each pose's rotation noise
    as the fit has it (the RMS over its records and axes)."""
    noise = ResidualNoise(inp.model, inp.stack, inp.given, fit.components)
    sigma = {}
    for pose, _, _, _ in inp.spec.arms:
        if pose in inp.model.measurements:
            S = noise.pose_covariances(pose, fit.components, fit.theta)
            sigma[pose] = float(np.sqrt(np.mean(np.trace(S[:, :3, :3], axis1=1, axis2=2)) / 3.0))
    return one_axis_arm([(pose, frame, unknowns, inp.arrays[pose][:, :3, :3], relative)
                         for pose, frame, unknowns, relative in inp.spec.arms], sigma)


def _profile(inp: Input, fit: Fit, keys: dict, tested: list) -> None:
    """The profile check on the weakest PROFILE_DIRECTIONS directions of ``tested``: moving
    PROFILE_K posterior sigmas along one, either way, must change the cost (under the final
    noise model) by PROFILE_K^2 / 2 within a factor ``profile_factor``; else the covariance does
    not describe the likelihood there, and the direction is refused.  Only at an optimum (the
    maximum-likelihood method): elsewhere the cost falls along some direction."""
    f = inp.params.profile_factor
    if not tested or not np.isfinite(f) or inp.method != "mle":
        return
    graph = calibration_graph(inp, keys, fit.covs, fit.used, fit.loss)
    c0 = graph.error(fit.values)
    dims = [1 if kinds[0][0] == SCALAR_KIND else 6 for _, _, kinds in block_layout(inp.names)]
    off = np.concatenate([[0], np.cumsum(dims)])
    expected = PROFILE_K ** 2 / 2
    for c in tested[:PROFILE_DIRECTIONS]:
        for sign in (1.0, -1.0):
            step = gtsam.VectorValues()
            for a, name in enumerate(inp.names):
                step.insert(keys[name], sign * PROFILE_K * c["vector"][off[a]:off[a + 1]])
            rise = graph.error(fit.values.retract(step)) - c0
            if not expected / f <= rise <= expected * f:
                refuse(inp.model.name, [dict(p, group=0, profile=float(rise), profile_k=PROFILE_K, profile_factor=f)
                                        for p in c["parts"]])


def _initial_information(inp: Input, fit: Fit, keys: dict) -> np.ndarray:
    """The graph's Lambda at the fit, ``sum J_i^T S_i^-1 J_i`` over the measurements used, from
    the Jacobians the noise estimation took there (no second linearization on every call);
    from the graph where there are none (noise given) or the loss is robust."""
    J = fit.jacobians
    if fit.loss is not None or not J.any():
        return _information(inp, fit, keys)[1]
    used = fit.used
    Lam = np.einsum("nia,nib->ab", J[used], np.linalg.solve(fit.covs[used], J[used]))
    extra = inp.prior_information(fit.estimates)
    if extra is not None:
        Lam = Lam + extra
    return 0.5 * (Lam + Lam.T)


def screen_degeneracy(inp: Input, fit: Fit, keys: dict) -> None:
    """Refuse, before any optimization, the directions that the information at the initial
    estimate leaves undetermined by the determinacy test: data that no optimization can make
    determined (one arm about one axis up to its noise) would otherwise spend every noise pass
    before the same refusal (the initial estimate's information is the optimum's to first
    order)."""
    _refuse_undetermined(inp, fit, _tested(inp, fit, _initial_information(inp, fit, keys)))


def check_degeneracy(inp: Input, fit: Fit, Lam: np.ndarray, keys: dict | None = None) -> tuple:
    """Refuse directions not determined by the data: exactly (singular information; without
    ``keys`` only that), a posterior sigma beyond ``max_sigma_rot`` / ``max_sigma_trans``, no
    more information than the noise makes (axbycz.engine.observability), or a likelihood that is not
    the quadratic the covariance assumes (the profile check).  Returns (the scaled condition
    number, the directions the determinacy test examined and passed: weakly determined)."""
    p = inp.params
    if keys is None:
        return check_observability(Lam, inp.names, inp.model.name, max_sigma_rot=np.inf,
                                   max_sigma_trans=np.inf), []
    condition = check_observability(Lam, inp.names, inp.model.name, max_sigma_rot=p.max_sigma_rot,
                                    max_sigma_trans=p.max_sigma_trans)
    tested = _tested(inp, fit, Lam)
    _refuse_undetermined(inp, fit, tested)
    _profile(inp, fit, keys, tested)
    return condition, tested


def weak_note(tested: list) -> list:
    """A note naming the directions the determinacy test examined and passed, with their
    posterior sigmas: weakly excited (the data's information in them is less than
    DETERMINACY_GATE times the noise level's, so the test ran; see params)."""
    if not tested:
        return []
    dirs = [dict(p, group=g) for g, c in enumerate(tested) for p in c["parts"]]
    q = ", ".join(f"{c['q']:.3g}x" for c in tested[:3])
    return [f"weakly excited: {describe_weak(dirs)}; these hold {q} the information the noise alone would give "
            f"(the determinacy test refuses at or below {tested[0]['q_crit']:.3g}x); motions with larger rotations about "
            f"other axes would sharpen them (the sigmas reported account for it)"]


def sigma_warnings(inp: Input, cov: np.ndarray | None) -> list:
    """A warning per unknown whose largest rotation (translation) sigma in ``cov`` (the reported
    covariance, parameters in ``inp.names`` order) exceeds ``warn_sigma_rot`` (``warn_sigma_trans``):
    a result a user would not accept without more data."""
    if cov is None:
        return []
    p = inp.params
    out = []
    for name, start, kinds in block_layout(inp.names):
        if kinds[0][0] == SCALAR_KIND:
            continue
        for kind, sl, limit, option in (("rotation", slice(0, 3), p.warn_sigma_rot, "warn_sigma_rot"),
                                        ("translation", slice(3, 6), p.warn_sigma_trans, "warn_sigma_trans")):
            idx = np.arange(start, start + 6)[sl]
            w, U = np.linalg.eigh(cov[np.ix_(idx, idx)])
            sigma = float(np.sqrt(max(w[-1], 0.0)))
            if sigma > limit:
                part = {"group": 0, "unknown": name, "kind": kind, "axis": U[:, -1], "sigma": sigma}
                out.append(f"weakly determined: {describe_weak([part])} exceeds {_fmt(limit, kind)} "
                           f"({option}); measurements with larger rotations about other axes would determine it better")
    return out


def _fmt(value: float, kind: str) -> str:
    return f"{np.degrees(value):.3g} deg" if kind == "rotation" else f"{1e3 * value:.3g} mm"


def _correlated_in_time(covs: np.ndarray, vectors: np.ndarray) -> bool:
    """Residuals (N, 6) of records in time order, whitened by their covariances (N, 6, 6), fail
    the lag-1 independence test (engine.covariance.serial_correlation) at WARN_P."""
    u = (whitening(covs) @ vectors[..., None])[..., 0]
    return bool(serial_correlation(u)["p_value"] < WARN_P)


def _joint_step(inp: Input, fit: Fit, columns: np.ndarray) -> tuple:
    """The Gauss-Newton step of k extra parameters from 0 jointly with the unknowns, to first
    order, under the fit's noise model (weights of the final graph): columns (N, 6, k) are the
    residuals' derivatives by them; the step's sigma is the larger of the model's and the
    sandwich's (for records in time order whose residuals are correlated, the HAC one:
    engine.covariance.hac_meat).  Returns (steps (k,),
    posterior sigmas (k,), how many times smaller the translation residuals' RMS is after the
    step); sigmas inf where the data cannot tell."""
    k = columns.shape[-1]
    used = np.flatnonzero(fit.used & ~fit.flags) if fit.loss is None else np.flatnonzero(fit.used)
    J = np.concatenate([fit.jacobians[used], columns[used]], axis=2)
    none = (np.zeros(k), np.full(k, np.inf), 1.0)
    if 6 * len(used) - J.shape[-1] < MIN_NOISE_DOF:     # too few residuals to tell
        return none
    e = fit.vectors[used]
    w = np.ones(len(used)) if fit.loss is None else \
        robust_weights(inp, fit)[np.searchsorted(np.flatnonzero(fit.used), used)]
    WJ = (np.linalg.inv(fit.covs[used]) * w[:, None, None]) @ J
    H = np.einsum("nip,niq->pq", J, WJ)
    extra = inp.prior_information(fit.estimates)
    if extra is not None:                       # held components and priors
        P = extra.shape[0]
        H[:P, :P] += extra
    b = -np.einsum("nip,ni->p", WJ, e)
    try:
        step = np.linalg.solve(H, b)
        Hi = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return none
    var = np.diag(Hi)[-k:]
    after = e + (J @ step)
    if inp.ordered:
        # records in time order whose residuals stay correlated once the extra parameters are
        # fitted (the covariance stage's test on the residuals after the step: a scale or a
        # clock offset that is there explains its own smooth residuals, correlated noise does
        # not): the step's variance from the HAC long-run covariance of those residuals'
        # scores, never below the model's
        if _correlated_in_time(fit.covs[used], after):
            meat, _ = hac_meat(np.einsum("nip,ni->np", WJ, after))
            var = np.maximum(var, np.diag(Hi @ meat @ Hi)[-k:])
    # the sandwich (Huber-White) variance where it is larger: a score test whose variance comes
    # from a noise model the residuals reject overstates its evidence; where the model holds the
    # two agree to sampling error and the larger is slightly conservative
    g = np.einsum("nip,ni->np", WJ, after)
    var = np.maximum(var, np.diag(Hi @ (g.T @ g) @ Hi)[-k:])
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x[:, 3:] ** 2, axis=1))))
    return step[-k:], np.sqrt(np.maximum(var, 1e-300)), rms(e) / max(rms(after), 1e-300)


def _transfers(inp: Input, fit: Fit) -> dict:
    """The measured poses' noise transfers at the estimate (the residual's Jacobian by a right
    perturbation of each, axbycz.factors.loop.noise_transfers)."""
    return noise_transfers(inp.model, [fit.estimates[k] for k in inp.model.unknowns], inp.stack,
                           scale=fit.estimates.get(SCALE))


def _scale_step(inp: Input, fit: Fit) -> tuple:
    """(ds, sigma of s, fit ratio): the joint step of a scale of B's translations from s = 1
    (``de/ds = T_B [0; R_B^T t_B]`` with T_B B's noise transfer), its posterior sigma and how
    many times smaller the translation residuals' RMS is after it."""
    T = _transfers(inp, fit)[SENSOR]
    M = inp.arrays[SENSOR]
    v = np.einsum("nji,nj->ni", M[:, :3, :3], M[:, :3, 3])
    step, sigma, ratio = _joint_step(inp, fit, T[:, :, 3:] @ v[..., None])
    return float(step[0]), float(sigma[0]), ratio


def check_time_offsets(inp: Input, fit: Fit) -> list:
    """Streams synchronized at given offsets (velocities probed, not estimated): the score test
    of a further time shift of each robot stream (``de/dd = -T_M v_M``, the joint step from 0
    and its sigma; chi2_1 under the model).  Warned when z > SCALE_WARN_Z (level
    SCALE_WARN_ALPHA): the residuals follow the arm's velocity, a clock offset not estimated."""
    if not inp.probed or inp.method != "mle":
        return []
    T = _transfers(inp, fit)
    cols = np.concatenate([-(T[m] @ inp.stack.velocities[m][..., None]) for m in inp.probed], axis=2)
    step, sigma, _ = _joint_step(inp, fit, cols)
    out = []
    for m, d, sg in zip(inp.probed, step, sigma):
        z = abs(d) / sg
        if z > SCALE_WARN_Z:
            out.append(Finding("the residuals follow {pose}'s velocity: its clock looks offset by a further "
                               "{ms:+.3g} ms ({z:.3g} sigma, score test at level {level:g}); estimate the offsets "
                               "with {fix}", kind="warning", code="clock-offset", fixes=(Fix("time_offset", "estimate"),),
                               pose=m, ms=1e3 * float(d), z=float(z), level=SCALE_WARN_ALPHA))
    return out


def check_scale(inp: Input, fit: Fit) -> tuple:
    """The score test of B's scale s = 1 (unless the scale is estimated): the one-step joint
    estimate ds of a scale of B's translations and its posterior sigma under the fit's noise
    model (chi2_1 under the model: z = |ds| / sigma).

    * Refused: a sensor known only up to scale or in other units: |ds| >= SCALE_GROSS_REL (no
      metric sensor is off that much) and either z > SCALE_Z or the translation residuals
      SCALE_FIT times smaller (the noise estimate absorbs a scale error, so z alone saturates).
      Without it the result would be meaningless; a smaller scale is a calibration error of
      the sensor, which the warning below names.
    * Warned (returned): z > SCALE_WARN_Z (two-sided level SCALE_WARN_ALPHA: on data the model
      describes, one run in a thousand) and |ds| >= SCALE_WARN_REL, a sensor whose scale is
      off (a camera's intrinsics, a depth bias): estimating it changes the answer.  Below
      SCALE_WARN_REL no camera's scale is known better, and unmodelled arm errors alone make
      significant scales of 0.01-0.03% on long captures (axbycz.sim.realistic): nothing to act on.

    Returns (warnings, the test: {"factor", "z", "warned"} or None when not run)."""
    if inp.scale or not inp.params.check_plausibility or inp.method != "mle":
        return [], None
    ds, sigma, ratio = _scale_step(inp, fit)
    z = abs(ds) / sigma
    warned = bool(z > SCALE_WARN_Z and abs(ds) >= SCALE_WARN_REL)
    test = {"factor": float(1 + ds), "z": float(z), "warned": warned}
    if abs(ds) >= SCALE_GROSS_REL and (z > SCALE_Z or ratio >= SCALE_FIT):
        mistake = scale_mistake(SENSOR, 1 + ds)
        finding = (f"the loop fits far better with {SENSOR}'s translations times {1 + ds:.4g}: translation "
                   f"residuals {ratio:.3g}x smaller, {z:.3g} sigma from 1")
        raise ImplausibleDataError(
            refusal("{model}: implausible data ({what}). {advice}. To calibrate anyway pass {fix}.", "sensor-scale",
                    ANYWAY, model=inp.model.name, what=finding, advice=mistake.fix),
            cause=mistake.key, factor=ratio, findings=[finding])
    if warned:
        return [Finding("{sensor}'s translations fit better times {factor:.5g} ({z:.3g} sigma from 1, score test at "
                        "level {level:g}): the sensor's scale looks off (a camera's intrinsics, a depth bias, units); "
                        "estimate it with {fix}", kind="warning", code="sensor-scale", fixes=(Fix("scale", "estimate"),),
                        sensor=SENSOR, factor=1 + float(ds), z=float(z), level=SCALE_WARN_ALPHA)], test
    return [], test


def camera_noise_note(inp: Input, fit: Fit) -> tuple:
    """The score test of a camera's depth noise in B's residuals (noise of B estimated under the
    isotropic or per-axis model, B a target seen by the sensor): the REML score of one more
    component, B's translation along the line of sight growing as the squared distance
    (noise_estimation.CAMERA_SHAPES "depth"), at 0 (axbycz.engine.reml.component_score: its
    quadratic form referred to a scaled chi-square; for records in time order whose residuals
    are correlated, its variance the HAC one of its per-record terms); noted when
    p < CAMERA_NOTE_ALPHA (0.001: measured 0.3% of exact-model sets, 0.7% of realistic ones
    with the arms' kinematic errors).  PnP gives such noise; ``noise_model="camera"`` models it.

    Returns (notes, the test: {"z", "p", "noted"} or None when not run)."""
    if (inp.method != "mle" or SENSOR not in inp.estimated or inp.params.noise_model == "camera"
            or not inp.spec.sensor_sees_target or fit.V is None or not len(fit.components)):
        return [], None
    used = fit.used & ~fit.flags
    depth = NoiseComponent("translation", (SENSOR,), shape="depth")
    noise = ResidualNoise(inp.model, inp.stack, inp.given, [depth])
    P = noise.propagated(fit.estimates)[used]
    V = np.concatenate([fit.V[:, used], noise.component_matrices(fit.estimates)[:, used]])
    z, p = component_score(fit.jacobians[used], fit.vectors[used], P, V, np.r_[fit.theta, 0.0], len(fit.theta))
    test = {"z": z, "p": p}
    if inp.ordered and np.isfinite(z):
        # records in time order with correlated residuals: the quadratic form's variance is the
        # long-run (HAC) variance of its per-record terms d_i = u_i^T G_i u_i - tr G_i (u the
        # whitened residuals, G the component whitened), not that of independent records
        Wc = whitening(fit.covs[used])
        u = (Wc @ fit.vectors[used][..., None])[..., 0]
        if _correlated_in_time(fit.covs[used], fit.vectors[used]):
            G = Wc @ V[-1] @ np.swapaxes(Wc, 1, 2)
            d = np.einsum("ni,nij,nj->n", u, G, u) - np.trace(G, axis1=1, axis2=2)
            d = d - d.mean()
            inflation = float(hac_meat(d[:, None])[0][0, 0] / max(float(np.sum(d ** 2)), 1e-300))
            if inflation > 1:
                z = z / np.sqrt(inflation)
                test.update(z=float(z), p=float(norm_sf(z)), serial_inflation=inflation)
    test["noted"] = bool(test["p"] < CAMERA_NOTE_ALPHA)
    p = test["p"]
    if not test["noted"]:
        return [], test
    return [Finding("{sensor}'s translation noise grows along the line of sight with the target's distance (score "
                    "test of a depth component ~d^2: p {p}, level {level:g}), as a camera's (PnP) does: if {sensor} "
                    "comes from a camera, {fix} weighs each view by its distance, and flags fewer good views as "
                    "outliers", kind="note", code="camera-noise", fixes=(Fix("noise_model", "camera"),),
                    sensor=SENSOR, p=p_text(p), level=CAMERA_NOTE_ALPHA)], test


def check_unique(inp: Input, init: Initialization) -> None:
    other = init.details.other_minima
    if other and not inp.guess:
        raise DegenerateDataError(
            f"{inp.model.name}: {inp.n} measurements have {other + 1} or more solutions that fit "
            f"equally well (the rotation equations are square at 3 measurements); add measurements "
            f"or give a guess of X and Z", [])
