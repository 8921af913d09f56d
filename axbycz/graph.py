"""Factor graph of a loop calibration: keys, factors, optimization, information, marginals."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.loop import LoopModel, loop_error, loop_factor
from axbycz.factors.noise import residual_noise_model

__all__ = ["default_keys", "build_graph", "initial_values", "optimize", "information",
           "joint_marginal_covariance", "residual_vectors", "residuals_and_jacobians",
           "OptimizationOutcome"]


def default_keys(model: LoopModel, index: int = 0) -> dict:
    """gtsam keys of the unknowns: symbol('x', index) for X, etc."""
    return {name: gtsam.symbol(name.lower(), index) for name in model.unknowns}


def build_graph(model: LoopModel, keys: Mapping, measured: Sequence[Mapping],
                residual_covs: np.ndarray, robust: str | None = None,
                threshold: float | None = None, adjoints: Mapping | None = None) -> gtsam.NonlinearFactorGraph:
    """One loop factor per measurement, with its residual covariance (N, 6, 6).

    adjoints: optional name -> (N, 6, 6) ``Ad(M_i^-1)`` of the measured poses, if known.
    """
    graph = gtsam.NonlinearFactorGraph()
    key_list = [keys[name] for name in model.unknowns]
    for i, (meas, cov) in enumerate(zip(measured, residual_covs)):
        ads = None if adjoints is None else {m: a[i] for m, a in adjoints.items()}
        graph.add(loop_factor(model, key_list, meas, residual_noise_model(cov, robust, threshold), ads))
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
             max_iterations: int = 100, relative_tol: float = 1e-10) -> OptimizationOutcome:
    """Levenberg-Marquardt on ``graph`` from ``values``."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_tol)
    params.setAbsoluteErrorTol(0.0)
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


def residuals_and_jacobians(model: LoopModel, estimates: Mapping, measured: Sequence[Mapping],
                            adjoints: Mapping | None = None) -> tuple:
    """(N, 6) loop residuals and (N, 6, 6U) Jacobians (unknowns in ``model.unknowns`` order).

    adjoints: optional name -> (N, 6, 6) ``Ad(M_i^-1)`` of the measured poses, if known.
    """
    xs = [estimates[name] for name in model.unknowns]
    v = np.empty((len(measured), 6))
    J = np.empty((len(measured), 6, 6 * len(xs)))
    for i, m in enumerate(measured):
        H: list = []
        ads = None if adjoints is None else {k: a[i] for k, a in adjoints.items()}
        v[i] = loop_error(model, xs, m, H, ads)
        J[i] = np.hstack(H)
    return v, J


def residual_vectors(model: LoopModel, estimates: Mapping, measured: Sequence[Mapping]) -> np.ndarray:
    """(N, 6) loop residuals of all measurements at ``estimates``."""
    xs = [estimates[name] for name in model.unknowns]
    return np.stack([loop_error(model, xs, m) for m in measured])
