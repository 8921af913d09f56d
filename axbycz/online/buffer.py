"""What an online calibration holds before and besides ISAM2: the measurements added (in
pieces, joined once), cut into chunks whose measurement stacks are kept, and the schedule of
readiness tries.

Part of axbycz.online (the design is in axbycz.online.online_calibration's docstring).
"""
from __future__ import annotations

import math

import numpy as np

from axbycz.errors import DegenerateDataError
from axbycz.factors.measurements import MeasurementStack, measurement_stack

__all__ = ["MeasurementBuffer", "Readiness", "READY_GROWTH"]

#: While not ready, readiness is tried again once the buffer has grown by this factor.
READY_GROWTH = 1.25


class MeasurementBuffer:
    """Every measurement added so far, per measured pose, and the chunks they are cut into.

    Parameters
    ----------
    names : the measured poses (a loop model's ``measurements``)
    chunk : measurements per chunk (one ISAM2 factor each)
    """

    def __init__(self, names: tuple, chunk: int):
        self.names = tuple(names)
        self.chunk = int(chunk)
        self.n = 0
        self._pieces: dict = {m: [] for m in self.names}
        self._stacks: dict = {}            # (first, last) -> MeasurementStack of a full chunk

    def append(self, arrays: dict) -> int:
        """Add ``arrays`` (name -> (k, 4, 4), the same k for every name, already validated);
        returns k."""
        k = len(arrays[self.names[0]])
        if any(len(arrays[m]) != k for m in self.names):
            raise ValueError("different numbers of poses per measured pose")
        for m in self.names:
            self._pieces[m].append(arrays[m])
        self.n += k
        return k

    def arrays(self) -> dict:
        """name -> (n, 4, 4) every measurement so far; the pieces added are joined once and kept
        joined (a later call joins only the new ones, not all n again).  Read-only: shared."""
        for m, v in self._pieces.items():
            if len(v) != 1:
                joined = np.concatenate(v) if v else np.empty((0, 4, 4))
                joined.setflags(write=False)
                self._pieces[m] = [joined]
        return {m: v[0] for m, v in self._pieces.items()}

    def sample(self, size: int) -> dict:
        """name -> at most ``size`` measurements evenly spread over all (all of them if fewer)."""
        a = self.arrays()
        if self.n <= size:
            return a
        pick = np.linspace(0, self.n - 1, size).round().astype(int)
        return {m: v[pick] for m, v in a.items()}

    def grid(self, first: int, last: int) -> list:
        """The chunk spans (first, last) that cover measurements ``first:last``."""
        return [(f, min(f + self.chunk, last)) for f in range(first, last, self.chunk)]

    def stack(self, first: int, last: int) -> MeasurementStack:
        """The measurement stack of measurements ``first:last``, kept once it is a full chunk
        (it never changes then: an epoch's rebuild re-weights every chunk from it).  Memory:
        poses, inverses and adjoints, about 0.8 KB per measured pose (2.5 KB per AXB=YCZ
        measurement)."""
        key = (first, last)
        stack = self._stacks.get(key)
        if stack is None:
            a = self.arrays()
            stack = measurement_stack({m: v[first:last] for m, v in a.items()})
            if last - first == self.chunk:
                self._stacks[key] = stack
        return stack


class Readiness:
    """When to try whether the data determine every unknown: at ``least`` measurements, then
    each time their number has grown by READY_GROWTH since the last failed try (whose
    DegenerateDataError is kept, to say why the calibration is not ready)."""

    def __init__(self, least: int):
        self.least = int(least)
        self.next_try = self.least
        self.error: ValueError | None = None      # DegenerateDataError or ImplausibleDataError

    def due(self, n: int) -> bool:
        return n >= self.next_try

    def failed(self, n: int, exc: ValueError) -> None:
        self.error = exc
        self.next_try = max(n + 1, math.ceil(READY_GROWTH * n))

    def passed(self) -> None:
        self.error = None
