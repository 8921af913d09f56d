"""Factor graph of a loop calibration: keys, factors, optimization, information, marginals."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.batch import MeasurementStack, batch_loop_factor, loop_errors
from axbycz.factors.loop import LoopModel, loop_factor
from axbycz.factors.noise import m_estimator, residual_noise_model

__all__ = ["default_keys", "build_graph", "initial_values", "optimize", "information",
           "joint_marginal_covariance", "residual_vectors", "residuals_and_jacobians",
           "OptimizationOutcome"]


def default_keys(model: LoopModel, index: int = 0) -> dict:
    """gtsam keys of the unknowns: symbol('x', index) for X, etc."""
    return {name: gtsam.symbol(name.lower(), index) for name in model.unknowns}


def build_graph(model: LoopModel, keys: Mapping, stack: MeasurementStack,
                residual_covs: np.ndarray, robust: str | None = None,
                threshold: float | None = None, batch: bool = True) -> gtsam.NonlinearFactorGraph:
    """The loop factors of N measurements, with their residual covariances (N, 6, 6).

    batch: one :func:`~axbycz.factors.batch.batch_loop_factor` for all measurements (the
    same cost, linearization and marginals, much less Python overhead; a robust loss acts on
    each measurement inside it) or one :func:`~axbycz.factors.loop.loop_factor` per
    measurement.  robust: None, "huber" or "cauchy", threshold on the whitened norm.
    """
    graph = gtsam.NonlinearFactorGraph()
    key_list = [keys[name] for name in model.unknowns]
    if batch:
        est = None if robust is None else m_estimator(robust, threshold)
        graph.add(batch_loop_factor(model, key_list, stack, residual_covs, est))
        return graph
    for i, cov in enumerate(residual_covs):
        ads = {m: a[i] for m, a in stack.inv_adjoints.items()}
        graph.add(loop_factor(model, key_list, stack.measurement(i),
                              residual_noise_model(cov, robust, threshold), ads))
    return graph


def initial_values(keys: Mapping, estimates: Mapping) -> gtsam.Values:
    values = gtsam.Values()
    for name, key in keys.items():
        values.insert(key, estimates[name])
    return values


@dataclass
class OptimizationOutcome:
    values: gtsam.Values
    iterations: int
    error: float
    hit_max_iterations: bool


def optimize(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, *,
             max_iterations: int = 100, relative_tol: float = 1e-10,
             absolute_tol: float = 1e-6) -> OptimizationOutcome:
    """Levenberg-Marquardt on ``graph`` from ``values``.

    Stops when an iteration lowers the cost (half the whitened chi-square) by less than
    ``absolute_tol`` or by a relative ``relative_tol``.  A decrease of 1e-6 means the last
    step moved the estimate by about 1.4e-3 of its standard deviation; the Gauss-Newton
    decrement left after it is typically far smaller (calibrate() reports it as
    ``diagnostics["step_decrease"]`` and counts it in ``converged``).
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_tol)
    params.setAbsoluteErrorTol(absolute_tol)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    return OptimizationOutcome(result, int(opt.iterations()), float(opt.error()),
                               int(opt.iterations()) >= max_iterations)


def _ordering(keys: Mapping, names: Sequence[str]) -> gtsam.Ordering:
    return gtsam.Ordering([int(keys[n]) for n in names])


def information(lin: gtsam.GaussianFactorGraph, keys: Mapping, names: Sequence[str]) -> tuple:
    """Gauss-Newton information matrix and vector of a linearized graph.

    Returns (Lambda, eta), blocks in ``names`` order, each block in Pose3 tangent order
    (rotation, translation); the Gauss-Newton step is ``Lambda^-1 eta``.
    """
    Lam, eta = lin.hessian(_ordering(keys, names))
    return np.asarray(Lam), np.asarray(eta).reshape(-1)


def joint_marginal_covariance(marginals: gtsam.Marginals, keys: Mapping, names: Sequence[str]) -> np.ndarray:
    """GTSAM joint marginal covariance of the named unknowns (blocks in ``names`` order).

    ``marginals``: gtsam.Marginals of the graph, e.g. ``gtsam.Marginals(linearized, values)``.
    """
    kv = gtsam.KeyVector()
    for n in names:
        kv.append(int(keys[n]))
    J = marginals.jointMarginalCovariance(kv)
    # assemble by blocks so the ordering is ours, whatever order GTSAM stores them in
    out = np.empty((6 * len(names), 6 * len(names)))
    for a, na in enumerate(names):
        for b, nb in enumerate(names):
            out[6 * a:6 * a + 6, 6 * b:6 * b + 6] = J.at(int(keys[na]), int(keys[nb]))
    return 0.5 * (out + out.T)


def residuals_and_jacobians(model: LoopModel, estimates: Mapping, stack: MeasurementStack) -> tuple:
    """(N, 6) loop residuals and (N, 6, 6U) Jacobians (unknowns in ``model.unknowns`` order)."""
    v, J = loop_errors(model, [estimates[name] for name in model.unknowns], stack, jacobians=True)
    return v, np.concatenate(J, axis=2)


def residual_vectors(model: LoopModel, estimates: Mapping, stack: MeasurementStack) -> np.ndarray:
    """(N, 6) loop residuals of all measurements at ``estimates``."""
    return loop_errors(model, [estimates[name] for name in model.unknowns], stack)
