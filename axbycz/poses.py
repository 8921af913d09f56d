"""Deprecated: renamed :mod:`axbycz.validation` (it validates and converts user input)."""
from __future__ import annotations

import warnings

from axbycz import validation as _validation


def __getattr__(name: str):
    if name in _validation.__all__:
        warnings.warn("axbycz.poses is deprecated: import from axbycz.validation", DeprecationWarning,
                      stacklevel=2)
        return getattr(_validation, name)
    raise AttributeError(f"module 'axbycz.poses' has no attribute {name!r}")
