"""Truth files of simulated data: the true X, Y, Z beside a data file (``<stem>.truth.json``),
written by ``axbycz simulate`` and read by ``--truth`` to report the errors.

Poses are 4x4 (``T_flange1_sensor``, ``T_base1_base2``, ``T_flange2_tool``, metres).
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


def write_truth(path: str, X, Y, Z, **meta) -> None:
    """Write the true X, Y, Z (4x4, ``T_flange1_sensor``, ``T_base1_base2``, ``T_flange2_tool``,
    metres) and how the data were made (``meta``: JSON-serializable) to ``path``."""
    doc = {"X": np.asarray(X, dtype=float).tolist(), "Y": np.asarray(Y, dtype=float).tolist(),
           "Z": np.asarray(Z, dtype=float).tolist(), **meta}
    write_atomic(path, json.dumps(doc, indent=2) + "\n")


def read_truth(path: str) -> dict:
    """The true X, Y, Z of a truth file as 4x4 arrays (DataFormatError naming what is wrong)."""
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read the truth file: {exc}") from None
    out = {}
    for k in ("X", "Y", "Z"):
        try:
            T = np.array(doc[k], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise DataFormatError(f"{path}: the truth file needs {k} as a 4x4 matrix") from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DataFormatError(f"{path}: {k} must be a finite 4x4 matrix, got shape {T.shape}")
        out[k] = T
    return out
