"""The running noise statistics of an online calibration: the Fisher-scoring system of the
variance components summed over chunks of measurements, one chunk at a time, and the noise
one scoring step from the sums (axbycz.engine.reml.scoring_sums, scoring_solution).

Part of axbycz.online (the design is in axbycz.online.online_calibration's docstring).
"""
from __future__ import annotations

import numpy as np

from axbycz.engine.reml import scoring_solution, scoring_sums

__all__ = ["NoiseStatistics"]


class NoiseStatistics:
    """Sums ``F`` (K x K) and ``b`` (K) of the scoring system over the measurements taken, and
    the chunk spans still to take, first queued first (:meth:`next_span`)."""

    def __init__(self) -> None:
        self.F: np.ndarray | None = None
        self.b: np.ndarray | None = None
        self.count = 0                     # measurements in the sums
        self._queue: list = []

    def restart(self, spans: list) -> None:
        """Empty sums, and ``spans`` queued (taken in their order)."""
        self.F, self.b, self.count = None, None, 0
        self._queue = list(reversed(spans))

    def stop(self) -> None:
        """Empty sums and nothing queued (the noise is not estimated by running statistics)."""
        self.restart([])

    def queue(self, spans: list) -> None:
        """``spans`` queued behind those queued before them (taken in their order)."""
        self._queue[:0] = list(reversed(spans))

    @property
    def pending(self) -> bool:
        return bool(self._queue)

    def next_span(self) -> tuple:
        """The next chunk span (first, last) to take."""
        return self._queue.pop()

    def add(self, v: np.ndarray, P: np.ndarray, V: np.ndarray, theta: np.ndarray) -> None:
        """Add the scoring system of residuals ``v`` (n, 6) with given part ``P`` (n, 6, 6),
        unit components ``V`` (K, n, 6, 6) at variances ``theta``."""
        F, b = scoring_sums(v, P, V, theta)
        if self.F is not None and self.b is not None:
            F, b = F + self.F, b + self.b
        self.F, self.b, self.count = F, b, self.count + len(v)

    def solution(self) -> np.ndarray:
        """The variances one scoring step from the sums (the ML noise of the measurements taken,
        at the estimate each was taken at)."""
        if self.F is None or self.b is None:
            raise ValueError("no measurement in the running noise statistics")
        return scoring_solution(self.F, self.b)
