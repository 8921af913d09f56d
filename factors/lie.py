"""Batched SE(3) logarithm and its Jacobian in GTSAM's Pose3 tangent, for N poses at once.

``Pose3.Logmap`` one pose at a time is the Python hot spot of every loop evaluation (a Pose3
built and a call made per measurement); these functions do the same for an (N, 4, 4) stack in a
few numpy operations.  Conventions are GTSAM's: the tangent ``xi = [w; u]`` (rotation first),
``T = Exp(xi) = [Exp(w), V(w) u]``, and the Jacobian is that of ``Log`` under a right
perturbation, ``Log(T Exp(d)) = Log(T) + H d + O(|d|^2)``, i.e. the inverse right Jacobian of
SE(3) at ``xi``::

    H = [[Jw,             0 ],          Jw = Jr(w)^-1 = I + W/2 + c(theta) W^2
         [-Jw Q(w, u) Jw, Jw]]          c  = 1/theta^2 - 1 / (2 theta tan(theta/2))

with ``W = hat(w)``, ``theta = |w|`` and ``Q`` the off-diagonal block of SE(3)'s right Jacobian
(Barfoot's Q(rho, phi) at ``(-u, -w)``)::

    Q = -U/2 + a (W U + U W - W U W) + b (W W U + U W W - 3 W U W) + d (W U W W + W W U W)
    a = (theta - sin theta) / theta^3,  b = (2 sin^2(theta/2) - theta^2/2) / theta^4,
    d = (2 theta + theta cos theta - 3 sin theta) / (2 theta^5),   U = hat(u).

``V(w)^-1 = I - W/2 + c W^2`` gives ``u`` from the translation.  The forms with half angles
keep their digits near pi (``1 + cos theta`` would lose them); the coefficients switch to their
Taylor series below :data:`SERIES_BELOW` (the closed forms cancel there).  ``Log`` of the
rotation is :func:`so3_log` (``atan2`` of the skew and trace parts, the axis from the
symmetric part beyond 90 degrees: accurate up to and at pi).  Tested against
GTSAM's ``Pose3.Logmap`` and its Jacobian to 1e-12 at identity, random poses, small angles
and near pi, and against the exact logarithm where GTSAM's own loses digits (within 0.045 rad
of pi, its near-pi branch: tests/test_lie.py).
"""
from __future__ import annotations

import numpy as np

__all__ = ["hat", "so3_log", "se3_log", "se3_log_jacobian", "SERIES_BELOW"]

#: Below this rotation angle (rad) the coefficients are taken from their Taylor series (three
#: terms: the first omitted one is below 1e-16 relative there), where the closed forms lose digits.
SERIES_BELOW = 0.02


def hat(v: np.ndarray) -> np.ndarray:
    """(N, 3) vectors -> (N, 3, 3) skew-symmetric matrices, ``hat(v) x = v x x``."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return out - np.swapaxes(out, -1, -2)


def _coefficients(theta: np.ndarray) -> tuple:
    """(c, a, b, d) of the module docstring per angle, by the closed forms or their series."""
    small = theta < SERIES_BELOW
    t = np.where(small, 1.0, theta)              # the closed forms only where they are accurate
    t2 = theta * theta
    s, co = np.sin(t), np.cos(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(small, 1 / 12 + t2 / 720 + t2 * t2 / 30240, 1 / t ** 2 - 1 / (2 * t * np.tan(t / 2)))
    a = np.where(small, 1 / 6 - t2 / 120 + t2 * t2 / 5040, (t - s) / t ** 3)
    b = np.where(small, -1 / 24 + t2 / 720 - t2 * t2 / 40320, (2 * np.sin(t / 2) ** 2 - t * t / 2) / t ** 4)
    d = np.where(small, 1 / 120 - t2 / 2520 + t2 * t2 / 120960, (2 * t + t * co - 3 * s) / (2 * t ** 5))
    return c, a, b, d


def so3_log(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 3) rotation vectors ``w`` (rad, ``|w| <= pi``), Rot3.Logmap.

    The angle is ``atan2(|v|, (tr R - 1) / 2)`` with ``v = vee(R - R^T) / 2 = sin(theta) a``;
    the axis ``a`` is ``v / |v|`` up to 90 degrees and, beyond, the largest column of
    ``(R + R^T)/2 - cos(theta) I = (1 - cos theta) a a^T`` (well conditioned up to pi), its sign
    that of ``v``.
    """
    v = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    theta = np.arctan2(s, c)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(s > 1e-300, theta / s, 1.0)        # theta / sin(theta) -> 1 at 0
    w = ratio[:, None] * v
    far = c < 0.0                                           # beyond 90 degrees
    if np.any(far):
        Rf, cf = R[far], c[far]
        S = 0.5 * (Rf + np.swapaxes(Rf, 1, 2)) - cf[:, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(S, axis1=1, axis2=2), axis=1)
        col = S[np.arange(len(S)), :, k]
        a = col / np.linalg.norm(col, axis=1, keepdims=True)
        sign = np.where(np.einsum("ni,ni->n", a, v[far]) < 0.0, -1.0, 1.0)
        w[far] = (sign * theta[far])[:, None] * a
    return w


def se3_log(T: np.ndarray, jacobian: bool = False):
    """(N, 4, 4) rigid transforms -> (N, 6) ``Pose3.Logmap``: ``[w; u]`` (rad, m); with
    ``jacobian``, (that, the (N, 6, 6) Jacobians of :func:`se3_log_jacobian`), the angle's
    coefficients computed once for both."""
    T = np.asarray(T, dtype=float)
    w = so3_log(T[:, :3, :3])
    W = hat(w)
    coefficients = _coefficients(np.linalg.norm(w, axis=1))
    # V^-1 = I - W/2 + c W^2, c of the module docstring (the same coefficient as Jr^-1's, with
    # W's sign flipped)
    c = coefficients[0]
    t = T[:, :3, 3]
    Wt = np.einsum("nij,nj->ni", W, t)
    u = t - 0.5 * Wt + c[:, None] * np.einsum("nij,nj->ni", W, Wt)
    xi = np.concatenate([w, u], axis=1)
    return (xi, _jacobian(W, hat(u), coefficients)) if jacobian else xi


def se3_log_jacobian(xi: np.ndarray) -> np.ndarray:
    """(N, 6, 6) Jacobians of ``Pose3.Logmap`` (right perturbation) at the poses ``Exp(xi)``,
    ``xi`` (N, 6) as :func:`se3_log` returns it."""
    w, u = xi[:, :3], xi[:, 3:]
    return _jacobian(hat(w), hat(u), _coefficients(np.linalg.norm(w, axis=1)))


def _jacobian(W: np.ndarray, U: np.ndarray, coefficients: tuple) -> np.ndarray:
    """The module docstring's H from hat(w), hat(u) and the coefficients (c, a, b, d) of |w|."""
    c, a, b, d = (k[:, None, None] for k in coefficients)
    WW = W @ W
    Jw = np.eye(3) + 0.5 * W + c * WW
    WU, UW = W @ U, U @ W
    WUW = WU @ W
    Q = (-0.5 * U + a * (WU + UW - WUW) + b * (W @ WU + UW @ W - 3 * WUW)
         + d * (WUW @ W + W @ WUW))
    H = np.zeros((len(W), 6, 6))
    H[:, :3, :3] = Jw
    H[:, 3:, 3:] = Jw
    H[:, 3:, :3] = -Jw @ Q @ Jw
    return H
