"""calibrate(), calibrate_axxb(), calibrate_axyb(): one pipeline for the loop family.

dataset -> validation -> initialization -> graph -> optimize -> marginals -> result.
The graph holds one batch factor for all measurements (axbycz.factors.batch), or one factor
per measurement when a robust loss is asked.

Noise: when the caller gives covariances of the measured poses, each measurement's residual
covariance is their first-order propagation (see axbycz.factors.loop), evaluated at the
current estimate of the unknowns; the graph is rebuilt and re-optimized until that
reference stops moving.  When no covariance is given, the residual noise is modelled as
``diag(sigma_rot^2 I3, sigma_trans^2 I3)`` and both sigmas are estimated from the
residuals with the degrees of freedom of the fit removed (hat-matrix trace per block;
median-based when a robust loss is used), alternating with the optimization.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import gtsam
import numpy as np

from axbycz.errors import DegenerateDataError
from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.axxb import AXXB
from axbycz.factors.axyb import AXYB
from axbycz.factors.batch import measurement_stack
from axbycz.factors.loop import LoopModel
from axbycz.factors.noise import ROBUST_LOSSES
from axbycz.graph import (build_graph, default_keys, information, initial_values,
                          joint_marginal_covariance, optimize, residual_vectors,
                          residuals_and_jacobians)
from axbycz.noise_estimation import ResidualNoise, initial_sigmas, variance_components
from axbycz.initialization import (Initialization, initialize_axbycz, initialize_axxb,
                                   initialize_axyb)
from axbycz.observability import check_observability
from axbycz.poses import as_covariances, as_pose3, as_pose_array, check_same_length
from axbycz.result import CalibrationResult, NoiseSummary, Residuals
from axbycz.stats import chi2_quantile, chi2_sf

__all__ = ["calibrate", "calibrate_axxb", "calibrate_axyb", "METHODS"]

METHODS = ("mle", "linear")


@dataclass(frozen=True)
class _Spec:
    model: LoopModel
    min_measurements: int
    initialize: Callable[..., Initialization]


def _init_axbycz(arrays, guess, opts):
    return initialize_axbycz(arrays["A"], arrays["B"], arrays["C"], guess,
                             seeds=opts["seeds"], seed=opts["seed"])


def _init_axxb(arrays, guess, opts):
    return initialize_axxb(arrays["A"], arrays["B"], guess)


def _init_axyb(arrays, guess, opts):
    return initialize_axyb(arrays["A"], arrays["B"], guess)


_SPECS = {
    "AXB=YCZ": _Spec(AXBYCZ, 3, _init_axbycz),
    "AX=XB": _Spec(AXXB, 2, _init_axxb),
    "AX=YB": _Spec(AXYB, 3, _init_axyb),
}

_DEFAULTS = dict(robust_threshold=None, max_iterations=100, outlier_quantile=0.999,
                 max_sigma_rot=0.5, max_sigma_trans=1.0, seeds=48, seed=0, noise_passes=6)


def calibrate(A, B, C, *, cov_A=None, cov_B=None, cov_C=None, guess=None, robust=None,
              method: str = "mle", **options) -> CalibrationResult:
    """Solve ``A_i X B_i = Y C_i Z`` for X (flange1->sensor), Y (base1->base2), Z (flange2->tool).

    Parameters
    ----------
    A, B, C : sequences of 4x4 arrays or gtsam.Pose3, or (N, 4, 4) arrays
        A_i = base1->flange1, B_i = sensor->tool, C_i = base2->flange2 (metres).
    cov_A, cov_B, cov_C : optional
        Noise of that pose: one 6x6 covariance, (N, 6, 6), 6 sigmas or (N, 6) sigmas, in
        GTSAM's Pose3 tangent (rotation rad first, then translation m; right perturbation
        ``T Exp(xi)``).  If any is given the others are taken as noise-free; if none is,
        the noise level is estimated from the residuals (see ``result.noise``).
    guess : dict, optional
        Any of "X", "Y", "Z" (4x4 or gtsam.Pose3); rotations of X and Z seed the paper's
        iteration.  Without them a guess-free initializer is used (see axbycz.initialization).
    robust : None, "huber" or "cauchy"
        Robust loss on each measurement's whitened residual norm (GTSAM m-estimators).
    method : "mle" or "linear"
        Maximum-likelihood factor graph (Levenberg-Marquardt) or the paper's linear method.
    **options
        robust_threshold (whitened norm, default sqrt of the 95% chi2_6 quantile),
        max_iterations (100), outlier_quantile (0.999: chi2_6 quantile above which a
        measurement is flagged), max_sigma_rot (0.5 rad) and max_sigma_trans (1.0 m):
        posterior sigmas above which a direction counts as undetermined, seeds (48) and
        seed (0) for the multi-start initializer, noise_passes (6).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ValueError
        Invalid input, naming the argument and measurement index.
    DegenerateDataError
        Too few measurements, or motions that leave a direction undetermined (names the
        unknown and the direction).
    """
    return _calibrate(_SPECS["AXB=YCZ"], {"A": A, "B": B, "C": C},
                      {"A": cov_A, "B": cov_B, "C": cov_C}, guess, robust, method, options)


def calibrate_axxb(A, B, *, cov_A=None, cov_B=None, guess=None, robust=None,
                   method: str = "mle", **options) -> CalibrationResult:
    """Hand-eye calibration ``A_i X = X B_i`` from N relative motions (same options as calibrate).

    A_i: relative flange motions, B_i: the matching relative sensor motions.  method="linear"
    is the Park-Martin closed form.
    """
    return _calibrate(_SPECS["AX=XB"], {"A": A, "B": B}, {"A": cov_A, "B": cov_B},
                      guess, robust, method, options)


def calibrate_axyb(A, B, *, cov_A=None, cov_B=None, guess=None, robust=None,
                   method: str = "mle", **options) -> CalibrationResult:
    """Robot-world / hand-eye calibration ``A_i X = Y B_i`` from N absolute poses (same options).

    method="linear" is the Kronecker closed form.
    """
    return _calibrate(_SPECS["AX=YB"], {"A": A, "B": B}, {"A": cov_A, "B": cov_B},
                      guess, robust, method, options)


def _options(options: dict) -> dict:
    unknown = set(options) - set(_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)}; known: {sorted(_DEFAULTS)}")
    return {**_DEFAULTS, **options}


def _guess(guess, model: LoopModel) -> dict:
    if guess is None:
        return {}
    if not isinstance(guess, dict):
        raise ValueError(f"guess must be a dict with keys among {model.unknowns}")
    bad = set(guess) - set(model.unknowns)
    if bad:
        raise ValueError(f"guess has keys {sorted(bad)}; {model.name} unknowns are {model.unknowns}")
    return {k: as_pose3(v, f"guess[{k!r}]") for k, v in guess.items()}


def _noise_spec(model: LoopModel, covs: dict, n: int) -> tuple:
    """(given: name -> (N,6,6) or None, estimated pose name or None)."""
    estimated = [m for m in model.measurements if isinstance(covs[m], str)]
    for m in estimated:
        if covs[m] != "estimate":
            raise ValueError(f"cov_{m}: expected a covariance, sigmas, None or 'estimate', got {covs[m]!r}")
    if len(estimated) > 1:
        raise ValueError(f"only one pose's noise level can be estimated, got {estimated}")
    given = {m: (None if m in estimated else as_covariances(covs[m], n, f"cov_{m}"))
             for m in model.measurements}
    if not estimated and all(c is None for c in given.values()):
        # nothing known: estimate the noise of the pose that enters the residual directly
        estimated = [c[-1] for c in (model.left, model.right) if c[-1] in model.measurements][:1]
    return given, (estimated[0] if estimated else None)


def _calibrate(spec: _Spec, poses: dict, covs: dict, guess, robust, method, options) -> CalibrationResult:
    opts = _options(options)
    model = spec.model
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if robust is not None and robust not in ROBUST_LOSSES:
        raise ValueError(f"robust must be None or one of {ROBUST_LOSSES}, got {robust!r}")
    arrays = {name: as_pose_array(poses[name], name) for name in model.measurements}
    n = check_same_length(**arrays)
    if n < spec.min_measurements:
        raise DegenerateDataError(
            f"{model.name}: {n} measurement(s) cannot determine {', '.join(model.unknowns)}; "
            f"at least {spec.min_measurements} with rotations about non-parallel axes are needed")
    given, estimated = _noise_spec(model, covs, n)
    init = spec.initialize(arrays, _guess(guess, model), opts)
    stack = measurement_stack(arrays)
    keys = default_keys(model)
    names = model.unknowns
    noise = ResidualNoise(model, stack, given, estimated)
    outlier_level = chi2_quantile(opts["outlier_quantile"], 6)

    def noise_at(estimates, sig):
        """Residual covariances at ``estimates``; estimated sigmas refined there first."""
        P, comps = noise.propagated(estimates), noise.components(estimates)
        if estimated is None:
            return P, sig
        v, J = residuals_and_jacobians(model, estimates, stack)
        if sig is None:
            sig = initial_sigmas(v) if not noise.has_given else initial_sigmas(v) / 2
        inliers = None
        if robust is not None:
            S = ResidualNoise.total(P, comps, sig)
            w2 = np.einsum("ni,ni->n", v, np.linalg.solve(S, v[..., None])[..., 0])
            inliers = w2 <= outlier_level
        sig = variance_components(J, v, P, comps, sig, inliers=inliers)
        return ResidualNoise.total(P, comps, sig), sig

    est = dict(init.estimates)
    covs_res, sig = noise_at(est, None)
    if estimated is None:
        _check_positive_definite(covs_res)
    graph = build_graph(model, keys, stack, covs_res, robust, opts["robust_threshold"])
    values = initial_values(keys, est)
    iterations = init.iterations if method == "linear" else 0
    passes, hit_max, final_error = 0, False, None
    if method == "mle":
        for passes in range(1, opts["noise_passes"] + 1):
            out = optimize(graph, values, max_iterations=opts["max_iterations"])
            values, hit_max, final_error = out.values, out.hit_max_iterations, out.error
            iterations += out.iterations
            est = {name: values.atPose3(keys[name]) for name in names}
            new_covs, new_sig = noise_at(est, sig)
            # how much the noise model moved with the estimate (relative, per measurement)
            change = float(np.max(np.abs(new_covs - covs_res).max(axis=(1, 2))
                                  / np.abs(covs_res).max(axis=(1, 2))))
            if change < 1e-3:
                break
            prev_sig = sig
            covs_res, sig = new_covs, new_sig
            graph = build_graph(model, keys, stack, covs_res, robust, opts["robust_threshold"])
            final_error = None
            if not noise.has_given and abs(math.log((sig[0] / sig[1]) / (prev_sig[0] / prev_sig[1]))) < 1e-2:
                # the fit's weights depend only on the rotation/translation ratio: with it
                # within 1% the estimate stands (an efficiency change of order 1e-4); only the
                # noise model, hence the covariance, is updated
                break
    lin = graph.linearize(values)
    Lam, eta = information(lin, keys, names)
    condition = check_observability(Lam, names, model.name, max_sigma_rot=opts["max_sigma_rot"],
                                    max_sigma_trans=opts["max_sigma_trans"])
    cost = final_error if final_error is not None else float(graph.error(values))
    joint = joint_marginal_covariance(gtsam.Marginals(lin, values), keys, names) if method == "mle" else None
    step_decrease = 0.5 * float(eta @ np.linalg.solve(Lam, eta))
    converged = (not hit_max and step_decrease <= 1e-6 * max(1.0, cost)) if method == "mle" \
        else bool(init.details.get("converged", True))

    residuals = Residuals.from_vectors(residual_vectors(model, est, stack), covs_res)
    outliers = np.flatnonzero(residuals.whitened ** 2 > outlier_level)
    chi2 = float(np.sum(residuals.whitened ** 2))
    dof = 6 * n - 6 * len(names)
    source = "estimated" if not noise.has_given else ("given+estimated" if estimated else "given")
    summary = NoiseSummary(
        source=source, estimated_pose=estimated,
        sigma_rot_rad=None if sig is None else float(sig[0]),
        sigma_trans_m=None if sig is None else float(sig[1]),
        chi2=chi2, dof=dof, p_value=chi2_sf(chi2, dof) if dof > 0 else float("nan"),
        passes=max(passes, 1))
    warnings = _warnings(condition, summary, converged, outliers, n, method)
    if init.details.get("other_minima"):
        warnings.append(f"the initializer found {init.details['other_minima']} other solution(s) fitting "
                        f"the rotations about as well: with {n} measurements the result may not be "
                        f"unique; add measurements or give a guess")
    diagnostics = {"condition": condition, "step_decrease": step_decrease, "warnings": warnings}
    return CalibrationResult(problem=model.name, unknowns=names, estimates=est, method=method,
                             joint_cov=joint, residuals=residuals, outliers=outliers,
                             iterations=iterations, cost=cost, converged=converged,
                             initialization=init, noise=summary, information=Lam,
                             diagnostics=diagnostics)


def _check_positive_definite(covs: np.ndarray) -> None:
    w = np.linalg.eigvalsh(covs)
    singular = w[:, 0] <= 1e-14 * np.maximum(w[:, -1], 1e-300)
    if singular.any():
        i = int(np.flatnonzero(singular)[0])
        raise ValueError(f"measurement {i}: the given covariances leave its residual covariance "
                         f"singular; give a positive definite noise for at least one pose")


def _warnings(condition, noise: NoiseSummary, converged, outliers, n, method) -> list:
    w = []
    if condition > 1e6:
        w.append(f"weak excitation: the scaled information matrix has condition number "
                 f"{condition:.2g}; add motions with rotations about different axes")
    if noise.source == "given" and noise.dof > 0 and noise.p_value < 1e-3:
        w.append(f"residuals are inconsistent with the given noise (chi2/dof = "
                 f"{noise.chi2 / noise.dof:.3g}, p = {noise.p_value:.2g}): the covariances are "
                 f"likely too optimistic or the data hold outliers")
    if method == "mle" and not converged:
        w.append("the optimization did not converge")
    if len(outliers):
        w.append(f"{len(outliers)} of {n} measurement(s) flagged as outliers")
    return w
