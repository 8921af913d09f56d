"""Levenberg-Marquardt on a factor graph (GTSAM's), with the outcome as data."""
from __future__ import annotations

from dataclasses import dataclass

import gtsam

__all__ = ["OptimizationOutcome", "optimize"]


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
    ``diagnostics.step_decrease`` and counts it in ``converged``).
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_tol)
    params.setAbsoluteErrorTol(absolute_tol)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    return OptimizationOutcome(result, int(opt.iterations()), float(opt.error()),
                               int(opt.iterations()) >= max_iterations)
