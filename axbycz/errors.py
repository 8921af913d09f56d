"""Exceptions of axbycz: each names what is wrong and where."""
from __future__ import annotations

__all__ = ["DegenerateDataError", "ImplausibleDataError", "DataFormatError"]


class DataFormatError(ValueError):
    """A malformed measurement file; the message names file, line and column."""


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


class ImplausibleDataError(ValueError):
    """The data fit only with a noise level no sensor or arm has: a gross mistake.

    Attributes
    ----------
    cause : str or None
        The mistake that explains the data (e.g. ``"invert B"``), if one was found.
    factor : float or None
        How many times better the loop fits with that mistake undone.
    findings : list of str
        What was implausible (component, sigma, limit).
    """

    def __init__(self, message: str, cause: str | None = None, factor: float | None = None,
                 findings=None):
        super().__init__(message)
        self.cause = cause
        self.factor = factor
        self.findings = list(findings or [])
