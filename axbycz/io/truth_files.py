"""Truth files of simulated data: the true X, Y, Z beside a data file (``<stem>.truth.json``),
written by ``axbycz simulate`` and read by ``--truth`` to report the errors.

Poses are 4x4 (``T_flange1_sensor``, ``T_base1_base2``, ``T_flange2_tool``, metres); a one-arm
set's truth has X (flange -> sensor) and Y (base -> target) and no Z.
"""
from __future__ import annotations

import json
import os

import numpy as np

from axbycz.errors import DataFormatError
from axbycz.io.pose_files import write_atomic

__all__ = ["truth_path", "write_truth", "read_truth"]


def truth_path(data_path: str) -> str:
    """The truth file that goes with a simulated data file: ``<stem>.truth.json``."""
    stem, _ = os.path.splitext(data_path)
    return stem + ".truth.json"


def write_truth(path: str, X, Y, Z=None, **meta) -> None:
    """Write the true X, Y and Z (4x4, ``T_flange1_sensor``, ``T_base1_base2``, ``T_flange2_tool``,
    metres; Z None for a one-arm set, whose Y is base -> target) and how the data were made
    (``meta``: JSON-serializable) to ``path``."""
    doc = {k: np.asarray(T, dtype=float).tolist() for k, T in (("X", X), ("Y", Y), ("Z", Z)) if T is not None}
    doc.update(meta)
    write_atomic(path, json.dumps(doc, indent=2) + "\n")


def read_truth(path: str) -> dict:
    """The true X, Y and Z (Z where the file has it: two arms) of a truth file as 4x4 arrays
    (DataFormatError naming what is wrong)."""
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read the truth file: {exc}") from None
    out = {}
    for k in ("X", "Y", "Z"):
        if k == "Z" and isinstance(doc, dict) and "Z" not in doc:
            continue                          # a one-arm set
        try:
            T = np.array(doc[k], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise DataFormatError(f"{path}: the truth file needs {k} as a 4x4 matrix") from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DataFormatError(f"{path}: {k} must be a finite 4x4 matrix, got shape {T.shape}")
        out[k] = T
    return out
