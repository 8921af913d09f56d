"""calibrate(), calibrate_axxb(), calibrate_axyb(): one pipeline for the loop family.

dataset -> validation -> initialization -> graph -> optimize -> marginals -> result.

Noise: when the caller gives covariances of the measured poses, each factor's residual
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
from axbycz.factors.loop import LoopModel, residual_covariance
from axbycz.factors.noise import ROBUST_LOSSES
from axbycz.graph import (build_graph, default_keys, information, initial_values,
                          joint_marginal_covariance, optimize, residual_vectors,
                          whitened_jacobian)
from axbycz.initialization import (Initialization, initialize_axbycz, initialize_axxb,
                                   initialize_axyb)
from axbycz.observability import check_observability
from axbycz.poses import as_covariances, as_pose3, as_pose_array, check_same_length, pose3_list
from axbycz.result import CalibrationResult, NoiseSummary, Residuals
from axbycz.stats import chi2_quantile, chi2_sf

__all__ = ["calibrate", "calibrate_axxb", "calibrate_axyb", "METHODS"]

METHODS = ("mle", "linear")

#: Smallest residual sigmas used when noise is estimated (noise-free data): rad, m.
SIGMA_FLOOR = (1e-12, 1e-12)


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
    cov = {name: as_covariances(covs[name], n, f"cov_{name}") for name in model.measurements}
    noise_given = any(c is not None for c in cov.values())
    init = spec.initialize(arrays, _guess(guess, model), opts)
    measured = [dict(zip(model.measurements, ps))
                for ps in zip(*(pose3_list(arrays[m]) for m in model.measurements))]
    keys = default_keys(model)
    names = model.unknowns
    est = dict(init.estimates)

    def residual_covs(estimates):
        if noise_given:
            return _propagated_covariances(model, estimates, measured, cov)
        return None

    vectors = residual_vectors(model, est, measured)
    sig = None if noise_given else _initial_sigmas(vectors)
    covs_res = residual_covs(est) if noise_given else _sigma_covariances(sig, n)
    iterations = init.iterations if method == "linear" else 0
    passes = 0
    hit_max = False
    graph = build_graph(model, keys, measured, covs_res, robust, opts["robust_threshold"])
    values = initial_values(keys, est)
    lin = None                      # the graph linearized at values, once it is final
    if method == "mle":
        for passes in range(1, opts["noise_passes"] + 1):
            out = optimize(graph, values, max_iterations=opts["max_iterations"])
            values, hit_max = out.values, out.hit_max_iterations
            iterations += out.iterations
            est = {name: values.atPose3(keys[name]) for name in names}
            vectors = residual_vectors(model, est, measured)
            if noise_given:
                new = residual_covs(est)
                change = float(np.max(np.abs(new - covs_res)) / max(np.max(np.abs(covs_res)), 1e-300))
            else:
                lin = graph.linearize(values)
                new_sig = _estimate_sigmas(lin, keys, names, vectors, robust)
                change = float(np.max(np.abs(np.log(new_sig / sig))))
            if change < 1e-3:
                break
            lin = None
            if noise_given:
                covs_res = new
            else:
                sig = new_sig
                covs_res = _sigma_covariances(sig, n)
            graph = build_graph(model, keys, measured, covs_res, robust, opts["robust_threshold"])
    elif not noise_given:
        sig = _estimate_sigmas(graph.linearize(values), keys, names, vectors, robust)
        covs_res = _sigma_covariances(sig, n)
        graph = build_graph(model, keys, measured, covs_res, robust, opts["robust_threshold"])
    if lin is None:
        lin = graph.linearize(values)
    Lam, eta = information(lin, keys, names)
    condition = check_observability(Lam, names, model.name, max_sigma_rot=opts["max_sigma_rot"],
                                    max_sigma_trans=opts["max_sigma_trans"])
    cost = float(graph.error(values))
    joint = joint_marginal_covariance(lin, values, keys, names) if method == "mle" else None
    step_decrease = 0.5 * float(eta @ np.linalg.solve(Lam, eta))
    converged = (not hit_max and step_decrease <= 1e-6 * max(1.0, cost)) if method == "mle" \
        else bool(np.all(init.details.get("converged", True)))

    residuals = Residuals.from_vectors(vectors, covs_res)
    outliers = np.flatnonzero(residuals.whitened ** 2 > chi2_quantile(opts["outlier_quantile"], 6))
    chi2 = float(np.sum(residuals.whitened ** 2))
    dof = 6 * n - 6 * len(names)
    noise = NoiseSummary(
        source="given" if noise_given else "estimated",
        sigma_rot_rad=None if noise_given else float(sig[0]),
        sigma_trans_m=None if noise_given else float(sig[1]),
        chi2=chi2, dof=dof, p_value=chi2_sf(chi2, dof) if dof > 0 else float("nan"),
        passes=max(passes, 1))
    warnings = _warnings(condition, noise, converged, outliers, n, method)
    if init.details.get("other_minima"):
        warnings.append(f"the initializer found {init.details['other_minima']} other solution(s) fitting "
                        f"the rotations about as well: with {n} measurements the result may not be "
                        f"unique; add measurements or give a guess")
    diagnostics = {"condition": condition, "step_decrease": step_decrease, "warnings": warnings}
    return CalibrationResult(problem=model.name, unknowns=names, estimates=est, method=method,
                             joint_cov=joint, residuals=residuals, outliers=outliers,
                             iterations=iterations, cost=cost, converged=converged,
                             initialization=init, noise=noise, information=Lam,
                             diagnostics=diagnostics)


def _propagated_covariances(model: LoopModel, estimates: dict, measured, cov: dict) -> np.ndarray:
    xs = [estimates[name] for name in model.unknowns]
    out = np.stack([residual_covariance(model, xs, meas,
                                        {k: (None if c is None else c[i]) for k, c in cov.items()})
                    for i, meas in enumerate(measured)])
    w = np.linalg.eigvalsh(out)
    singular = w[:, 0] <= 1e-14 * np.maximum(w[:, -1], 1e-300)
    if singular.any():
        i = int(np.flatnonzero(singular)[0])
        raise ValueError(f"measurement {i}: the given covariances leave its residual covariance "
                         f"singular; give a positive definite noise for at least one pose")
    return out


def _sigma_covariances(sig, n: int) -> np.ndarray:
    c = np.diag([sig[0] ** 2] * 3 + [sig[1] ** 2] * 3)
    return np.broadcast_to(c, (n, 6, 6)).copy()


def _initial_sigmas(vectors: np.ndarray) -> np.ndarray:
    """Robust first guess of (sigma_rot, sigma_trans) from residual vectors (N, 6)."""
    med = chi2_quantile(0.5, 3)
    s = [math.sqrt(float(np.median(np.sum(vectors[:, sl] ** 2, axis=1))) / med)
         for sl in (slice(0, 3), slice(3, 6))]
    return np.maximum(np.array(s), SIGMA_FLOOR)


def _estimate_sigmas(lin, keys, names, vectors: np.ndarray, robust) -> np.ndarray:
    """Residual sigmas (rot rad, trans m) with the fit's degrees of freedom removed.

    Least squares: ``sigma_b^2 = sum_b |e|^2 / (3N - tr(H_bb))`` with H the hat matrix of
    the whitened Jacobian.  Robust: ``median(|e_b|^2) / median(chi2_3)`` scaled by
    ``3N / (3N - 3U)``.
    """
    n = len(vectors)
    p = 6 * len(names)
    if robust is not None:
        corr = 3 * n / max(3 * n - p / 2, 1)
        s = _initial_sigmas(vectors) * math.sqrt(corr)
        return np.maximum(s, SIGMA_FLOOR)
    A = whitened_jacobian(lin, keys, names)
    Lam = A.T @ A
    h = np.einsum("ij,ij->i", A, np.linalg.lstsq(Lam, A.T, rcond=None)[0].T).reshape(n, 6)
    out = []
    for sl in (slice(0, 3), slice(3, 6)):
        ss = float(np.sum(vectors[:, sl] ** 2))
        dof = max(3 * n - float(np.sum(h[:, sl])), 1.0)
        out.append(math.sqrt(ss / dof))
    return np.maximum(np.array(out), SIGMA_FLOOR)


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
