"""Validation and conversion of pose and covariance inputs.

Poses are 4x4 homogeneous matrices ``T_a_b`` (points of frame b into frame a), metres.
Every check names the argument and the measurement index that failed.
"""
from __future__ import annotations

from typing import Sized

import gtsam
import numpy as np

from axbycz.factors.measurements import pose3_list
from axbycz.engine.linear import project_to_so3

__all__ = ["as_pose_array", "as_pose3", "pose3_list", "as_covariances", "check_same_length", "ORTHONORMAL_TOL"]

#: Largest accepted |R^T R - I| (max abs entry); smaller deviations are projected onto SO(3).
ORTHONORMAL_TOL = 1e-5
#: Deviations up to this are rounding: such rotations are used as given, not re-projected.
_ROUNDING_TOL = 1e-12


def as_pose3(T, name: str = "pose") -> gtsam.Pose3:
    """One pose (gtsam.Pose3 or 4x4 array) as a validated gtsam.Pose3."""
    if isinstance(T, gtsam.Pose3):
        return T
    try:
        return gtsam.Pose3(as_pose_array([T], name)[0])
    except ValueError as exc:                 # one pose: name it without an index
        raise ValueError(str(exc).replace(f"{name}[0]", name, 1)) from None


def as_pose_array(poses, name: str) -> np.ndarray:
    """Validate a sequence of poses and return them as an (N, 4, 4) float array.

    Accepts a sequence of 4x4 arrays or gtsam.Pose3, or an (N, 4, 4) array.  Rotations within
    ``ORTHONORMAL_TOL`` of SO(3) are projected onto it; anything else raises ValueError
    naming ``name[i]``.
    """
    if isinstance(poses, gtsam.Pose3):
        raise ValueError(f"{name}: expected a sequence of poses, got a single Pose3")
    if isinstance(poses, np.ndarray):
        arr = np.asarray(poses, dtype=float)
        if arr.ndim != 3 or arr.shape[1:] != (4, 4):
            raise ValueError(f"{name}: expected shape (N, 4, 4), got {arr.shape}")
        arr = arr.copy()
    else:
        try:
            items = list(poses)
        except TypeError:
            raise ValueError(f"{name}: expected a sequence of 4x4 poses, got {type(poses).__name__}") from None
        arr = np.empty((len(items), 4, 4))
        for i, T in enumerate(items):
            if isinstance(T, gtsam.Pose3):
                arr[i] = T.matrix()
                continue
            try:
                m = np.asarray(T, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{name}[{i}]: not a numeric 4x4 matrix") from None
            if m.shape != (4, 4):
                raise ValueError(f"{name}[{i}]: expected shape (4, 4), got {m.shape}")
            arr[i] = m
    dev = _check_poses(arr, name)
    # project the (tiny) deviations onto SO(3); rotations orthonormal to rounding stay as given
    off = dev > _ROUNDING_TOL
    if off.any():
        arr[off, :3, :3] = project_to_so3(arr[off, :3, :3])
    return arr


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _check_poses(T: np.ndarray, name: str) -> np.ndarray:
    """Vectorized checks of (N, 4, 4) poses; the first failing index is named.

    Returns each rotation's deviation from orthonormality, max |R^T R - I|.
    """
    finite = np.isfinite(T).all(axis=(1, 2))
    if not finite.all():
        i = _first(~finite)
        r, c = np.argwhere(~np.isfinite(T[i]))[0]
        raise ValueError(f"{name}[{i}]: non-finite entry at row {r}, column {c}")
    bottom = np.abs(T[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1) > 1e-9
    if bottom.any():
        i = _first(bottom)
        raise ValueError(f"{name}[{i}]: bottom row must be [0 0 0 1], got {T[i, 3].tolist()}")
    R = T[:, :3, :3]
    dev = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    if (dev > ORTHONORMAL_TOL).any():
        i = _first(dev > ORTHONORMAL_TOL)
        raise ValueError(f"{name}[{i}]: rotation is not orthonormal (max |R^T R - I| = {dev[i]:.3g})")
    det = np.linalg.det(R) if len(R) else np.ones(0)
    if (det < 0).any():
        raise ValueError(f"{name}[{_first(det < 0)}]: rotation has determinant -1 (a reflection)")
    return dev


def as_covariances(cov, n: int, name: str) -> np.ndarray | None:
    """Normalize a noise specification to an (n, 6, 6) covariance array (or None).

    Accepted: None; one 6x6 covariance for all; (n, 6, 6) per measurement; 6 per-axis
    sigmas (rotation rad x3, translation m x3) for all; (n, 6) per-measurement sigmas.
    Covariances are in GTSAM's Pose3 tangent (rotation first, right perturbation).
    With n = 6 a (6, 6) array is read as one covariance, not as per-measurement sigmas.
    """
    if cov is None:
        return None
    try:
        c = np.asarray(cov, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not numeric") from None
    if c.shape == (6,):
        c = np.diag(_sigmas(c, name) ** 2)
    if c.shape == (6, 6):           # one covariance for all: check it once, then broadcast
        one = as_covariances(c[None], 1, name)
        assert one is not None
        return np.array(np.broadcast_to(one[0], (n, 6, 6)))
    elif c.shape == (n, 6, 6):
        pass
    elif c.shape == (n, 6):
        s = np.stack([_sigmas(row, f"{name}[{i}]") for i, row in enumerate(c)])
        c = np.einsum("ij,jk->ijk", s ** 2, np.eye(6))
    else:
        raise ValueError(f"{name}: expected (6,) sigmas, (6, 6), ({n}, 6) or ({n}, 6, 6); got {c.shape}")
    c = np.array(c, dtype=float)
    finite = np.isfinite(c).all(axis=(1, 2))
    if not finite.all():
        raise ValueError(f"{name}[{_first(~finite)}]: non-finite covariance entry")
    scale = np.abs(c).max(axis=(1, 2))
    asym = np.abs(c - np.swapaxes(c, 1, 2)).max(axis=(1, 2)) > 1e-12 + 1e-9 * scale
    if asym.any():
        raise ValueError(f"{name}[{_first(asym)}]: covariance is not symmetric")
    c = 0.5 * (c + np.swapaxes(c, 1, 2))
    w = np.linalg.eigvalsh(c)
    neg = w[:, 0] < -1e-12 * np.maximum(1.0, w[:, -1])
    if neg.any():
        i = _first(neg)
        raise ValueError(f"{name}[{i}]: covariance is not positive semi-definite (eigenvalue {w[i, 0]:.3g})")
    return c


def _sigmas(s: np.ndarray, where: str) -> np.ndarray:
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"{where}: sigmas must be finite and non-negative, got {s.tolist()}")
    return s


def check_same_length(**arrays: Sized) -> int:
    """Common length of the named arrays, or ValueError naming the mismatch."""
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) != 1:
        desc = ", ".join(f"{k}: {v}" for k, v in lengths.items())
        raise ValueError(f"mismatched numbers of measurements ({desc})")
    return next(iter(lengths.values()))
