"""N measurements of one loop at once: vectorized residuals, Jacobians and a batch factor.

The math is that of :mod:`axbycz.factors.loop` (``e_i = Log(R_i^-1 L_i)``, right
perturbations), evaluated for all N measurements with numpy products of 4x4 poses and 6x6
adjoints instead of one Python call per measurement.  Only ``Logmap`` and its Jacobian
remain per measurement, and they come from GTSAM; every adjoint comes from GTSAM's
``AdjointMap`` (measured poses once per dataset, unknowns once per evaluation).

Jacobians (derivation in axbycz.factors.loop): with ``S_k`` the product of the chain items
after item k and ``D_i = R_i^-1 L_i``,

    de_i/dU = H_log(D_i) [ sum_{k in left, item k = U} Ad(S_k^-1)
                           - Ad(D_i^-1) sum_{k in right, item k = U} Ad(S_k^-1) ],

``Ad(D^-1) = Ad(L^-1) Ad(R)``, each a product of GTSAM adjoints.

:func:`batch_loop_factor` wraps this in one gtsam.CustomFactor of dimension 6N on the
unknowns' keys, with gtsam noise models (one shared or one per measurement): the same cost,
linearization, Hessian and marginals as N separate :func:`axbycz.factors.loop.loop_factor` s,
at a fraction of the Python overhead; its ``noiseModel()`` and ``unwhitenedError()`` are
those of the stacked loop residuals.  :func:`propagated_noise_models` turns measured-pose
covariances into those models.  calibrate() whitens inside its own graph instead
(:func:`whitened_batch_factor`: O(N) for full covariances, per-measurement robust losses).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.description import FactorDescription, described
from axbycz.factors.loop import LoopModel, parameter_names
from axbycz.factors.evaluation import loop_residuals
from axbycz.factors.measurements import MeasurementStack, measurement_stack, pose3_list

# MeasurementStack, measurement_stack and pose3_list live in axbycz.factors.measurements (a leaf
# module every layer may import); they stay importable from here
__all__ = ["MeasurementStack", "measurement_stack", "loop_errors", "whitening", "batch_loop_factor",
           "batch_loop_factors", "propagated_noise_models", "whitened_batch_factor", "pose3_list",
           "MAX_DENSE_MEASUREMENTS"]


def loop_errors(model: LoopModel, unknowns: Sequence, stack: MeasurementStack,
                jacobians: bool = False, scale: float | None = None, shifts: Mapping | None = None):
    """Residuals ``Log(R_i^-1 L_i)`` of all N measurements, optionally with their Jacobians
    (axbycz.factors.loop.loop_residuals, the one chain evaluator).

    Returns
    -------
    e : (N, 6) array, rotation (rad) then translation (m), in the loop's end frame.
    J : list of (N, 6, 6) arrays, one per unknown in ``model.unknowns`` order, then (N, 6, 1)
        for the scale of a scaled loop (only if ``jacobians``).
    """
    if not jacobians:
        return loop_residuals(model, unknowns, stack, scale=scale, shifts=shifts)[0]
    names = parameter_names(model)
    e, J = loop_residuals(model, unknowns, stack, wrt=names, scale=scale, shifts=shifts)
    return e, [J[name] for name in names]


def _read(values: gtsam.Values, keys: list, model: LoopModel) -> tuple:
    """(poses, scale or None, shifts) of the factor's keys."""
    n = len(model.unknowns)
    xs = [values.atPose3(k) for k in keys[:n]]
    s = float(values.atVector(keys[n])[0]) if model.scaled else None
    off = n + (1 if model.scaled else 0)
    shifts = {m: float(values.atVector(keys[off + j])[0]) for j, m in enumerate(model.shifted)}
    return xs, s, shifts


def _key_list(model: LoopModel, keys) -> list:
    names = parameter_names(model)
    out = [int(keys[k]) for k in names] if isinstance(keys, Mapping) else [int(k) for k in keys]
    if len(out) != len(names):
        raise ValueError(f"{model.name}: expected {len(names)} keys ({', '.join(names)}), got {len(out)}")
    return out


def _check_stack(model: LoopModel, stack: MeasurementStack) -> None:
    """ValueError naming what the stack lacks: a measured pose, or a shifted pose's velocities."""
    missing = [m for m in model.measurements if m not in stack.matrices]
    if missing:
        raise ValueError(f"{model.name}: missing measured poses {missing}")
    no_v = [m for m in model.shifted if m not in stack.velocities]
    if no_v:
        raise ValueError(f"{model.name}: shifted poses {no_v} need their body velocities "
                         f"(stack.with_velocities({{name: (N, 6) rotation then translation, per second}}))")


def whitening(covariances: np.ndarray) -> np.ndarray:
    """(N, 6, 6) square-root informations W_i with ``W_i^T W_i = Sigma_i^-1`` (W = chol^-1).

    Raises ValueError naming the first measurement whose covariance is not positive definite.
    """
    covariances = np.asarray(covariances, dtype=float)
    try:
        return np.linalg.inv(np.linalg.cholesky(covariances))
    except np.linalg.LinAlgError:
        for i, S in enumerate(covariances.reshape(-1, 6, 6)):
            try:
                np.linalg.cholesky(S)
            except np.linalg.LinAlgError:
                raise ValueError(f"measurement {i}: residual covariance is not positive definite") from None
        raise


#: A full (non-diagonal) Gaussian batch factor holds its square-root information as one dense
#: (6N, 6N) matrix: at most this many measurements per factor (2.9 MB); batch_loop_factors chunks.
MAX_DENSE_MEASUREMENTS = 100


def _model_list(noise, n: int, name: str) -> list:
    models = list(noise) if isinstance(noise, (list, tuple)) else [noise] * n
    if len(models) != n:
        raise ValueError(f"{name}: {len(models)} noise models for {n} measurements")
    for i, m in enumerate(models):
        if not isinstance(m, gtsam.noiseModel.Base):
            raise TypeError(f"{name}: noise model {i} is {type(m).__name__}, not a gtsam noise model")
        if m.dim() != 6:
            raise ValueError(f"{name}: noise model {i} has dimension {m.dim()}, expected 6")
    return models


def _stacked_noise_model(models: list, name: str):
    """The 6N-dim noise model of the stacked residuals: Diagonal when every model is, else
    Gaussian with the block-diagonal square-root information; a robust model only alone."""
    if any(isinstance(m, gtsam.noiseModel.Robust) for m in models):
        if len(models) == 1:
            return models[0]
        raise ValueError(f"{name}: a robust loss acts on each measurement's residual, which one noise model "
                         f"of the stacked residuals cannot express; use batch_loop_factors(..., chunk=1) "
                         f"(one factor per measurement) or loop_factor")
    if all(isinstance(m, gtsam.noiseModel.Diagonal) for m in models):
        if len(models) == 1:
            return models[0]
        return gtsam.noiseModel.Diagonal.Sigmas(np.concatenate([m.sigmas() for m in models]))
    if len(models) > MAX_DENSE_MEASUREMENTS:
        raise ValueError(f"{name}: {len(models)} measurements with full 6x6 noise need a dense "
                         f"{6 * len(models)}^2 square-root information; use batch_loop_factors(..., "
                         f"chunk<={MAX_DENSE_MEASUREMENTS})")
    R = np.zeros((6 * len(models), 6 * len(models)))
    for i, m in enumerate(models):
        R[6 * i:6 * i + 6, 6 * i:6 * i + 6] = m.R()
    return gtsam.noiseModel.Gaussian.SqrtInformation(R)


def batch_loop_factor(model: LoopModel, keys, stack: MeasurementStack, noise,
                      robust=None) -> gtsam.CustomFactor:
    """One GTSAM factor for all N measurements of ``model`` on the caller's ``keys``.

    Parameters
    ----------
    model : LoopModel (e.g. ``Loop("A X B = Y C Z").model(("X", "Y", "Z"))``)
    keys : gtsam keys of Pose3 values in ``model.unknowns`` order, or a mapping name -> key
    stack : MeasurementStack of the N measured poses (axbycz.factors.measurements)
    noise : gtsam noise model of one 6-dim loop residual (rotation first), shared by all N,
        or a sequence of N of them (e.g. :func:`propagated_noise_models`): Unit, Isotropic,
        Diagonal or Gaussian; Robust only for N = 1 (a robust loss acts per measurement).
        (For an (N, 6, 6) array of residual covariances use :func:`whitened_batch_factor`.)

    The factor's error function returns the stacked loop residuals ``[e_1; ...; e_N]`` (6N)
    and its noise model is theirs: ``unwhitenedError()`` is the residuals, ``noiseModel()``
    their noise (Diagonal when every model is diagonal, else Gaussian with the block-diagonal
    square-root information, dense: at most MAX_DENSE_MEASUREMENTS measurements), so the
    cost, linearization and marginals are those of N :func:`axbycz.factors.loop.loop_factor` s.
    """
    if isinstance(noise, np.ndarray):
        raise TypeError("batch_loop_factor takes gtsam noise models (e.g. propagated_noise_models(...)); for an "
                        "(N, 6, 6) array of residual covariances use whitened_batch_factor")
    key_list = _key_list(model, keys)
    names = parameter_names(model)
    _check_stack(model, stack)
    models = _model_list(noise, stack.n, model.name)
    noise_model = _stacked_noise_model(models, model.name)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs, s, sh = _read(values, key_list, model)
        if jacobians is None:
            return loop_residuals(model, xs, stack, scale=s, shifts=sh)[0].reshape(-1)
        e, J = loop_residuals(model, xs, stack, wrt=names, scale=s, shifts=sh)
        for j, name in enumerate(names):
            Jj = J[name]
            jacobians[j] = np.ascontiguousarray(Jj).reshape(-1, Jj.shape[-1])
        return e.reshape(-1)

    desc = FactorDescription("batch", model, tuple(key_list), dict(stack.matrices), list(models),
                             dict(stack.velocities))
    return gtsam.CustomFactor(noise_model, key_list, described(error, desc))


def batch_loop_factors(model: LoopModel, keys, stack: MeasurementStack, noise, chunk: int = 50) -> list:
    """:func:`batch_loop_factor` s over consecutive chunks of at most ``chunk`` measurements
    (for many measurements with full 6x6 noise, or ``chunk=1`` with a robust loss); ``noise``
    as there (one model or N).  Add them all to the graph."""
    if chunk < 1:
        raise ValueError(f"chunk must be at least 1, got {chunk}")
    models = _model_list(noise, stack.n, model.name)
    return [batch_loop_factor(model, keys, stack.subset(slice(i, i + chunk)), models[i:i + chunk])
            for i in range(0, stack.n, chunk)]


def propagated_noise_models(model: LoopModel, unknowns, stack: MeasurementStack, covariances: Mapping,
                            robust: str | None = None, threshold: float | None = None,
                            scale: float | None = None) -> list:
    """Per measurement, the Gaussian noise model of its loop residual from the measured poses'
    covariances, propagated to first order at reference values ``unknowns`` of the variables
    (gtsam.Pose3 in ``model.unknowns`` order, or a mapping name -> Pose3).  A variable with a
    value per measurement (the camera pose of each frame of a visual-odometry graph, one
    per-frame :func:`axbycz.factors.loop_factor` each) takes a sequence of N Pose3; ``scale``
    is the scale's value for a scaled loop.

    ``covariances``: measured name -> 6x6 or (N, 6, 6) (GTSAM Pose3 tangent at the measured
    pose, right perturbation, rotation first), None for a noise-free pose.  ``robust``:
    "huber" or "cauchy" wraps each model (axbycz.factors.noise.residual_noise_model).

    The propagation depends on the variables (through adjoints), so as the estimate moves
    the models drift from the optimum's.  Refresh them at the new estimate and replace the
    factors: ``graph.replace(i, batch_loop_factor(..., propagated_noise_models(model, new, ...)))``
    in a NonlinearFactorGraph, or in ISAM2 add the new factor and pass the old one's index in
    ``removeFactorIndices`` of ``update``.  calibrate() does this until the models settle.
    """
    from axbycz.factors.evaluation import residual_covariances
    from axbycz.factors.noise import residual_noise_model
    if isinstance(unknowns, Mapping):
        unknowns = [unknowns[name] for name in model.unknowns]
    covs = {k: (None if v is None else np.broadcast_to(np.asarray(v, dtype=float), (stack.n, 6, 6)))
            for k, v in covariances.items()}
    S = residual_covariances(model, unknowns, stack, covs, scale)
    return [residual_noise_model(S_i, robust, threshold) for S_i in S]


def whitened_batch_factor(model: LoopModel, keys: Sequence[int], stack: MeasurementStack,
                          covariances: np.ndarray, robust=None) -> gtsam.CustomFactor:
    """One GTSAM factor for all N measurements of ``model``, whitened inside (calibrate()'s own graph).

    Its error function returns the *whitened* residuals ``W_i e_i`` and its noise model is
    Unit(6N): the cost and the linearization are right, and whitening N full 6x6 blocks
    costs O(N) where a block-diagonal GTSAM noise model would hold a dense 6N x 6N matrix.
    For a factor whose ``noiseModel()`` and ``unwhitenedError()`` describe the loop residuals
    themselves use :func:`batch_loop_factor` with gtsam noise models.

    ``keys``: gtsam keys of Pose3 values in ``model.unknowns`` order; ``covariances``:
    (N, 6, 6) residual covariances (see :func:`axbycz.factors.loop.residual_covariances`).
    The factor's 6N residual is the stack of the whitened residuals ``W_i e_i``; its noise
    model is unit, so its error is ``0.5 sum_i e_i^T Sigma_i^-1 e_i``.

    ``robust``: optionally a GTSAM m-estimator (``gtsam.noiseModel.mEstimator.*``) acting on
    each measurement's whitened norm ``r_i = |W_i e_i|``, as ``gtsam.noiseModel.Robust``
    does per factor: the error is ``sum_i rho(r_i)`` (the estimator's ``loss``) and the
    linearization weights each measurement's rows by ``sqrt(w(r_i))`` (its ``weight``), so
    the cost, the Gauss-Newton steps and the marginals equal those of N robust factors.
    """
    keys = _key_list(model, keys)
    _check_stack(model, stack)
    covariances = np.asarray(covariances, dtype=float)
    if covariances.shape != (stack.n, 6, 6):
        raise ValueError(f"{model.name}: expected ({stack.n}, 6, 6) covariances, got {covariances.shape}")
    W = whitening(covariances)
    noise = gtsam.noiseModel.Unit.Create(6 * stack.n)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs, s, sh = _read(values, keys, model)
        if jacobians is None:
            e = loop_errors(model, xs, stack, scale=s, shifts=sh)
        else:
            e, J = loop_errors(model, xs, stack, jacobians=True, scale=s, shifts=sh)
        we = (W @ e[..., None])[..., 0]
        scale = None
        if robust is not None:
            r = np.linalg.norm(we, axis=1)
            if jacobians is None:       # 0.5 |scale r|^2 = rho(r)
                rho = np.array([robust.loss(x) for x in r])
                scale = np.where(r > 0, np.sqrt(2.0 * rho) / np.maximum(r, 1e-300), 1.0)
            else:                       # IRLS rows, as gtsam.noiseModel.Robust linearizes
                scale = np.sqrt(np.array([robust.weight(x) for x in r]))
            we = we * scale[:, None]
        if jacobians is not None:
            for j, Jj in enumerate(J):
                WJ = W @ Jj
                if scale is not None:
                    WJ = WJ * scale[:, None, None]
                jacobians[j] = WJ.reshape(-1, Jj.shape[-1])
        return we.reshape(-1)

    desc = FactorDescription("whitened", model, tuple(keys), dict(stack.matrices), covariances.copy(),
                             dict(stack.velocities), robust)
    return gtsam.CustomFactor(noise, keys, described(error, desc))
