"""Factor graph of a loop calibration: keys, factors, initial values.

Optimization lives in :mod:`axbycz.engine.optimizer`, information and marginals in
:mod:`axbycz.engine.marginals`, residual evaluation in :mod:`axbycz.engine.residuals`.
"""
from __future__ import annotations

from typing import Mapping

import gtsam
import numpy as np

from axbycz.factors.batch import whitened_batch_factor
from axbycz.factors.measurements import MeasurementStack
from axbycz.factors.loop import SCALE, SHIFT, LoopModel, parameter_names, shift_name
from axbycz.factors.per_frame import loop_factor
from axbycz.factors.noise import m_estimator, residual_noise_model

__all__ = ["default_keys", "read_estimates", "build_graph", "initial_values"]


def default_keys(model: LoopModel, index: int = 0) -> dict:
    """gtsam keys of the unknowns: symbol('x', index) for X, etc.; symbol('s', index) for the
    scale of a scaled loop."""
    keys = {name: gtsam.symbol(name.lower(), index) for name in model.unknowns}
    if model.scaled:
        keys[SCALE] = gtsam.symbol("s", index)
    for j, m in enumerate(model.shifted):       # time shifts: symbol('t', 100 * index + j)
        keys[shift_name(m)] = gtsam.symbol("t", 100 * index + j)
    return keys


def read_estimates(values: gtsam.Values, keys: Mapping, model: LoopModel) -> dict:
    """name -> gtsam.Pose3 of the unknowns (and SCALE -> float for a scaled loop)."""
    out: dict = {name: values.atPose3(keys[name]) for name in model.unknowns}
    if model.scaled:
        out[SCALE] = float(values.atVector(keys[SCALE])[0])
    for m in model.shifted:
        out[shift_name(m)] = float(values.atVector(keys[shift_name(m)])[0])
    return out


def build_graph(model: LoopModel, keys: Mapping, stack: MeasurementStack,
                residual_covs: np.ndarray, robust: str | None = None,
                threshold: float | None = None, batch: bool = True) -> gtsam.NonlinearFactorGraph:
    """The loop factors of N measurements, with their residual covariances (N, 6, 6).

    batch: one :func:`~axbycz.factors.batch.whitened_batch_factor` for all measurements (the
    same cost, linearization and marginals, much less Python overhead; a robust loss acts on
    each measurement inside it) or one :func:`~axbycz.factors.loop.loop_factor` per
    measurement.  robust: None, "huber" or "cauchy", threshold on the whitened norm.
    """
    graph = gtsam.NonlinearFactorGraph()
    key_list = [keys[name] for name in parameter_names(model)]
    if batch:
        est = None if robust is None else m_estimator(robust, threshold)
        graph.add(whitened_batch_factor(model, key_list, stack, residual_covs, est))
        return graph
    for i, cov in enumerate(residual_covs):
        graph.add(loop_factor(model, key_list, stack.measurement(i), residual_noise_model(cov, robust, threshold),
                              {m: stack.velocities[m][i] for m in model.shifted if m in stack.velocities}))
    return graph


def initial_values(keys: Mapping, estimates: Mapping) -> gtsam.Values:
    """gtsam.Values of the estimates (a Pose3 per unknown; the scale as a Vector of dim 1)."""
    values = gtsam.Values()
    for name, key in keys.items():
        v = estimates[name]
        values.insert(key, np.array([float(v)]) if name == SCALE or name.startswith(SHIFT) else v)
    return values
