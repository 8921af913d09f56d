"""The incremental solver of an online calibration: gtsam.ISAM2 over chunk factors of the
measurements and linear summaries of the older ones, with the bookkeeping of which factor
holds which measurements.

Part of axbycz.online (the design is in axbycz.online.online_calibration's docstring).
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.engine.graph import read_estimates
from axbycz.factors.loop import SCALE, LoopModel

__all__ = ["IncrementalSolver"]


class IncrementalSolver:
    """ISAM2 on the unknowns of ``model`` (``keys``: name -> gtsam key).

    Attributes
    ----------
    factors : (ISAM2 factor index, first, last) per chunk factor, oldest first
    summaries : (ISAM2 factor index, first, last) of the linear summary (at most one)
    n_in : measurements in ISAM2's factors (chunks and summary)
    """

    def __init__(self, model: LoopModel, keys: dict, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                 spans: list, summary_span: tuple | None = None):
        """ISAM2 started on ``graph``: its first factor the linear summary of ``summary_span``
        when given, then one chunk factor per span of ``spans``; ``values`` the initial estimate."""
        self.model, self.keys = model, keys
        self._isam = gtsam.ISAM2(gtsam.ISAM2Params())
        idx = list(self._isam.update(graph, values).getNewFactorsIndices())
        self.summaries = [(idx.pop(0), *summary_span)] if summary_span is not None else []
        self.factors = [(i, f, l) for i, (f, l) in zip(idx, spans)]
        ends = [l for _, _, l in self.summaries + self.factors]
        self.n_in = max(ends, default=0)
        #: counts ISAM2's updates: what is computed from its estimate holds while it stands
        self.version = 0

    def estimate(self) -> dict:
        """The current estimate: name -> gtsam.Pose3 (and SCALE -> float when estimated)."""
        return read_estimates(self._isam.calculateEstimate(), self.keys, self.model)

    def add(self, graph: gtsam.NonlinearFactorGraph, spans: list) -> None:
        """Chunk factors ``graph`` (one per span of ``spans``, newer than every factor in)."""
        res = self._isam.update(graph, gtsam.Values())
        self.version += 1
        self.factors += [(i, f, l) for i, (f, l) in zip(res.getNewFactorsIndices(), spans)]
        self.n_in = max(self.n_in, max((l for _, l in spans), default=0))

    def replace_chunks(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """Every chunk factor replaced by the one of ``graph`` in the same order (re-weighted)."""
        res = self._isam.update(graph, gtsam.Values(), [idx for idx, _, _ in self.factors])
        self.version += 1
        self.factors = [(i, f, l) for i, (_, f, l) in zip(res.getNewFactorsIndices(), self.factors)]

    def compact(self, entries: list) -> None:
        """Summarize the chunk factors ``entries`` and the summary before into one linear factor
        (their Hessian at the current estimate, gtsam.LinearContainerFactor): ISAM2 re-eliminates
        every factor on the unknowns at each update (they are all the variables), so the old
        measurements then cost a small dense factor instead of their loop residuals."""
        values = self._isam.calculateEstimate()
        factors = self._isam.getFactorsUnsafe()
        old = self.summaries + entries
        linear = gtsam.GaussianFactorGraph()
        for idx, _, _ in old:
            linear.push_back(factors.at(idx).linearize(values))
        summary = gtsam.NonlinearFactorGraph()
        summary.push_back(gtsam.LinearContainerFactor(gtsam.HessianFactor(linear), values))
        res = self._isam.update(summary, gtsam.Values(), [idx for idx, _, _ in old])
        self.version += 1
        first = min(f for _, f, _ in old)
        self.summaries = [(res.getNewFactorsIndices()[0], first, entries[-1][2])]
        self.factors = [e for e in self.factors if e not in entries]

    def marginal_covariance(self, name: str) -> np.ndarray:
        """(6, 6) marginal covariance of unknown ``name`` (GTSAM's Pose3 tangent at the estimate,
        right perturbation, rotation first)."""
        return np.asarray(self._isam.marginalCovariance(self.keys[name]))

    def stepped(self, factor, names: tuple) -> tuple:
        """(estimate, joint covariance of ``names``, its information) with ``factor`` (measurements not in ISAM2 yet,
        on the variables ``names`` in that order) counted too: one Gauss-Newton step from ISAM2's
        estimate, on ISAM2's joint information of ``names`` plus the factor's at that estimate
        (the exact optimum of the quadratic model both make)."""
        values = self._isam.calculateEstimate()
        A, b = factor.linearize(values).jacobian()
        H = self.joint_information(names) + A.T @ A
        delta = np.linalg.solve(H, A.T @ b)
        step = gtsam.VectorValues()
        off = 0
        for name in names:
            dim = 1 if name == SCALE else 6
            step.insert(self.keys[name], delta[off:off + dim])
            off += dim
        H_inv = np.linalg.inv(H)
        return read_estimates(values.retract(step), self.keys, self.model), 0.5 * (H_inv + H_inv.T), H

    def joint_information(self, names: tuple) -> np.ndarray:
        """Joint information of the variables ``names`` (their marginal covariance's inverse)."""
        keys = gtsam.KeyVector([self.keys[k] for k in names])
        return np.asarray(self._isam.jointMarginalInformation(keys).fullMatrix())
