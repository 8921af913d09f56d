"""Exceptions of axbycz: each names what is wrong and where."""
from __future__ import annotations

__all__ = ["DegenerateDataError"]


class DegenerateDataError(ValueError):
    """The data leave a direction of an unknown undetermined.

    Attributes
    ----------
    directions : list of dict
        One entry per undetermined direction: ``unknown`` (name), ``kind``
        ("rotation" or "translation"), ``axis`` (unit 3-vector in the unknown's own frame),
        ``sigma`` (posterior standard deviation along it, rad or m; inf if singular).
    """

    def __init__(self, message: str, directions=None):
        super().__init__(message)
        self.directions = list(directions or [])
