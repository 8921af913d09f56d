"""The seed paper's non-simultaneous baselines, through OpenCV (optional extra ``baselines``).

Data protocols (the paper's Section II):

* protocol "X": arm 2 holds still while arm 1 moves: ``A_i X B_i = const``, an AX=XB
  hand-eye problem for X (OpenCV: gripper2base = A_i, target2cam = B_i, cam2gripper = X);
* protocol "Z": arm 1 holds still while arm 2 moves: ``C_i Z B_i^-1 = const``, an AX=XB
  problem for Z (gripper2base = C_i, target2cam = B_i^-1, cam2gripper = Z).

3-step: Tsai for X (protocol X), Tsai for Z (protocol Z), then Y by least squares over all
measurements (``R_Y`` by Procrustes on eq. 2, ``t_Y`` as the mean of eq. 3's solutions).
2-step: Tsai for X (protocol X), then Li's AX=YB for Y and Z on protocol Z:
``(A_i X B_i) Z^-1 = Y C_i`` (OpenCV's calibrateRobotWorldHandEye with world2cam =
(A_i X B_i)^-1, base2gripper = C_i^-1; base2world = Y, gripper2cam = Z^-1).

OpenCV 4.10+ Tsai silently drops motion pairs whose rotation angle lies outside about
17..116 degrees and returns the identity when fewer than two remain; that, a non-finite
result, or too few usable pairs marks the baseline as failed (BaselineFailed), never as a
silently wrong answer.
"""
from __future__ import annotations

import numpy as np

from axbycz.engine.linear import chordal_mean

__all__ = ["BaselineFailed", "tsai_axxb", "opencv_hand_eye", "HAND_EYE_METHODS", "li_axyb", "three_step", "two_step", "usable_tsai_pairs"]

#: The motion-pair rotation window OpenCV's Tsai keeps (degrees), see the module docstring.
TSAI_WINDOW_DEG = (17.0, 116.0)


class BaselineFailed(RuntimeError):
    """A baseline could not produce a trustworthy estimate on these data."""


def _cv2():
    try:
        import cv2
    except ImportError:
        raise BaselineFailed("the baselines need OpenCV: pip install 'axbycz[baselines]'") from None
    return cv2


def _split(T: np.ndarray) -> tuple:
    """OpenCV-friendly lists of contiguous 3x3 rotations and 3x1 translations."""
    return ([np.ascontiguousarray(M[:3, :3]) for M in T],
            [np.ascontiguousarray(M[:3, 3:4]) for M in T])


def _compose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.ravel(t)
    return T


def usable_tsai_pairs(G: np.ndarray) -> int:
    """Number of pose pairs (i < j) whose relative rotation lies in the Tsai window."""
    R = G[:, :3, :3]
    rel = np.einsum("iba,jbc->ijac", R, R)                 # R_i^T R_j
    cos = np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)
    ang = np.degrees(np.arccos(cos))
    iu = np.triu_indices(len(G), 1)
    lo, hi = TSAI_WINDOW_DEG
    return int(np.sum((ang[iu] > lo) & (ang[iu] < hi)))


def tsai_axxb(G: np.ndarray, H: np.ndarray) -> np.ndarray:
    """OpenCV Tsai hand-eye: X with ``G_i X H_i = const`` (G = gripper2base, H = target2cam)."""
    cv2 = _cv2()
    if len(G) < 3:
        raise BaselineFailed(f"Tsai needs at least 3 poses, got {len(G)}")
    if usable_tsai_pairs(G) < 2:
        raise BaselineFailed("Tsai: fewer than two motion pairs with rotation in its 17..116 deg window")
    R, t = cv2.calibrateHandEye(*_split(G), *_split(H), method=cv2.CALIB_HAND_EYE_TSAI)
    X = _compose(R, t)
    if not np.all(np.isfinite(X)) or (np.allclose(R, np.eye(3), atol=1e-12) and np.allclose(t, 0, atol=1e-12)):
        raise BaselineFailed("Tsai returned the identity (no usable motion pairs)")
    return X


#: OpenCV's hand-eye methods (cv2.CALIB_HAND_EYE_<name>).
HAND_EYE_METHODS = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")


def opencv_hand_eye(G: np.ndarray, H: np.ndarray, method: str) -> np.ndarray:
    """X (cam2gripper) by OpenCV's hand-eye ``method`` (one of HAND_EYE_METHODS) with
    ``G_i X H_i = const`` (G = gripper2base, H = target2cam; (N, 4, 4), metres)."""
    if method not in HAND_EYE_METHODS:
        raise ValueError(f"method must be one of {HAND_EYE_METHODS}, got {method!r}")
    if method == "TSAI":
        return tsai_axxb(G, H)
    cv2 = _cv2()
    R, t = cv2.calibrateHandEye(*_split(G), *_split(H), method=getattr(cv2, f"CALIB_HAND_EYE_{method}"))
    X = _compose(R, t)
    if not np.all(np.isfinite(X)):
        raise BaselineFailed(f"OpenCV {method.lower()} returned a non-finite result")
    return X


def li_axyb(W2C: np.ndarray, B2G: np.ndarray) -> tuple:
    """OpenCV Li robot-world/hand-eye: (base2world, gripper2cam) with
    ``world2cam_i = gripper2cam base2gripper_i base2world``."""
    cv2 = _cv2()
    if len(W2C) < 3:
        raise BaselineFailed(f"Li needs at least 3 poses, got {len(W2C)}")
    Rb, tb, Rg, tg = cv2.calibrateRobotWorldHandEye(*_split(W2C), *_split(B2G),
                                                    method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI)
    out = _compose(Rb, tb), _compose(Rg, tg)
    if not all(np.all(np.isfinite(T)) for T in out):
        raise BaselineFailed("Li returned a non-finite result")
    return out


def _y_least_squares(A, B, C, X, Z) -> np.ndarray:
    """Y of A X B = Y C Z with X, Z known: Procrustes rotation, mean translation (eqs. 2-3)."""
    L = A @ X @ B                      # base1 -> tool via arm 1
    M = C @ Z                          # base2 -> tool via arm 2
    RY = chordal_mean(L[:, :3, :3] @ np.swapaxes(M[:, :3, :3], 1, 2))
    tY = np.mean(L[:, :3, 3] - np.einsum("ij,nj->ni", RY, M[:, :3, 3]), axis=0)
    return _compose(RY, tY)


def three_step(data_x: dict, data_z: dict, X: np.ndarray | None = None) -> dict:
    """X, Y, Z by the 3-step method from the two protocols' data (dicts of A, B, C arrays).

    X: the first step's result if already computed (it is the 2-step method's first step too).
    """
    X = tsai_axxb(data_x["A"], data_x["B"]) if X is None else X
    Z = tsai_axxb(data_z["C"], np.linalg.inv(data_z["B"]))
    A, B, C = (np.concatenate([data_x[k], data_z[k]]) for k in "ABC")
    return {"X": X, "Y": _y_least_squares(A, B, C, X, Z), "Z": Z}


def two_step(data_x: dict, data_z: dict, X: np.ndarray | None = None) -> dict:
    """X, Y, Z by the 2-step method: Tsai for X, then Li's AX=YB for Y and Z (X as in three_step)."""
    X = tsai_axxb(data_x["A"], data_x["B"]) if X is None else X
    D = data_z["A"] @ X @ data_z["B"]
    Y, Zinv = li_axyb(np.linalg.inv(D), np.linalg.inv(data_z["C"]))
    return {"X": X, "Y": Y, "Z": np.linalg.inv(Zinv)}
