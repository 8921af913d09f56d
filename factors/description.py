"""What a factor of axbycz.factors is made of (:class:`FactorDescription`), kept by the factor
itself so that it can be described, pickled and rebuilt (axbycz.factors.serialize).

A factor built here wraps its error function with :func:`described`: asked for its error at a
private, empty ``gtsam.Values``, it returns its description instead (GTSAM's Python wrapper
gives no other way back from a factor in a graph to the Python callable inside it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

__all__ = ["FactorDescription", "described", "describe", "KINDS"]

KINDS = ("loop", "batch", "whitened", "reprojection")

_PROBE = gtsam.Values()          # a Values no one else holds: asked with it, a factor says what it is
_BOX: list = []


@dataclass
class FactorDescription:
    """What rebuilds one factor.

    kind : "loop" (loop_factor: one measurement, ``noise`` a gtsam noise model), "batch"
        (batch_loop_factor: ``noise`` a list of N gtsam noise models) or "whitened"
        (whitened_batch_factor: ``noise`` the (N, 6, 6) residual covariances, ``robust`` an
        m-estimator or None)
    model : the LoopModel; keys : the gtsam keys in the factor's order
    measured : name -> (N, 4, 4) measured poses (metres); velocities : name -> (N, 6) body
        velocities of shifted poses (GTSAM tangent order, rad/s and m/s)
    data : what else a kind needs ("reprojection": ``model`` the problem, ``measured`` the fixed
        poses (4x4 each), ``data`` the pose keys by name, the target points (M, 3), the detected
        pixels (M, 2) and the intrinsics (a key or the fixed (9,) values))
    """

    kind: str
    model: Any                   # LoopModel (not imported: axbycz.factors.per_frame imports this module)
    keys: tuple
    measured: dict
    noise: Any
    velocities: dict = field(default_factory=dict)
    robust: Any = None
    data: dict = field(default_factory=dict)


def described(error, description: FactorDescription):
    """``error`` (a CustomFactor error function) that also answers :func:`describe`."""
    def wrapped(this, values, jacobians):
        if values is _PROBE:
            _BOX.append(description)
            return np.zeros(this.dim())
        return error(this, values, jacobians)
    return wrapped


def describe(factor) -> FactorDescription:
    """The description of one of this package's factors; TypeError for any other factor."""
    _BOX.clear()
    try:
        factor.unwhitenedError(_PROBE)
    except Exception:          # another factor's error function on an empty Values: not ours
        _BOX.clear()
    if not _BOX:
        raise TypeError(f"{type(factor).__name__} on keys {list(factor.keys())} is not a factor of "
                        f"axbycz.factors (loop_factor, batch_loop_factor, whitened_batch_factor, reprojection_factor): it "
                        f"cannot be "
                        f"described")
    return _BOX.pop()
