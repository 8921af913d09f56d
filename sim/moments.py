"""A correspondence-free moment estimator of AXB=YCZ (the family of Ma, Goh, Ruan, Chirikjian
2018, "Probabilistic approaches to the AXB=YCZ calibration problem in multi-robot systems"):
the comparison for :mod:`axbycz.engine.correspondence`, which recovers the pairing instead.

In a group of records with arm 1 still (A fixed), ``B_i = K C_i Z`` with ``K = X^-1 A^-1 Y`` for
every i, so the *distributions* of {B_i} and {C_i} are related without any pairing:

* the exponential barycenter M (``sum_i Log(M^-1 T_i) = 0``) is equivariant on both sides:
  ``M_B = K M_C Z``;
* the body covariance ``Sigma = mean Log(M^-1 T_i) Log(M^-1 T_i)^T`` conjugates:
  ``Sigma_B = Ad(Z^-1) Sigma_C Ad(Z^-1)^T``.

With arm 2 still (C fixed), ``B_i = X^-1 A_i^-1 Q`` (``Q = Y C Z``): the spatial covariances
(``Log(T_i M^-1)``) give ``Sigma_B = Ad(X^-1) Sigma_{A^-1} Ad(X^-1)^T``.  The conjugating pose W
of ``Sigma_dst = Ad(W) Sigma_src Ad(W)^T`` is found from the rotation blocks' eigenvectors (four
proper sign choices, the one that fits the whole covariances kept) and, given its rotation, its
translation by least squares on the rotation-translation blocks.  Y then follows from the means
of every group (averaged).  Poses as 4x4 matrices (metres); tangents in GTSAM's order (rotation
first).  Exact on noise-free data whose groups' rotation spreads are anisotropic; it needs
that anisotropy (isotropic spreads leave the eigenvectors, hence R_X and R_Z, undetermined).
"""
from __future__ import annotations

import itertools

import gtsam
import numpy as np

from axbycz.engine.correspondence import still_arm

__all__ = ["se3_mean", "moment_covariance", "conjugating_pose", "moment_axbycz"]


def se3_mean(T: np.ndarray, iterations: int = 50, tol: float = 1e-13) -> gtsam.Pose3:
    """The exponential barycenter of poses T (N, 4, 4): ``sum_i Log(M^-1 T_i) = 0``."""
    P = [gtsam.Pose3(t) for t in T]
    M = P[0]
    for _ in range(iterations):
        step = np.mean([gtsam.Pose3.Logmap(M.between(p)) for p in P], axis=0)
        M = M.compose(gtsam.Pose3.Expmap(step))
        if np.linalg.norm(step) < tol:
            break
    return M


def moment_covariance(T: np.ndarray, M: gtsam.Pose3, side: str = "body") -> np.ndarray:
    """(6, 6) second moment of ``Log(M^-1 T_i)`` (side "body") or ``Log(T_i M^-1)`` ("spatial")."""
    Mi = M.inverse()
    xi = np.array([gtsam.Pose3.Logmap(Mi.compose(gtsam.Pose3(t))) if side == "body" else
                   gtsam.Pose3.Logmap(gtsam.Pose3(t).compose(Mi)) for t in T])
    return xi.T @ xi / len(xi)


def conjugating_pose(src: list, dst: list) -> gtsam.Pose3:
    """The pose W with ``dst_g = Ad(W) src_g Ad(W)^T`` for every pair of (6, 6) covariances,
    in least squares: rotation from the pooled rotation blocks' eigenvectors, translation from
    the rotation-translation blocks (``Ad(W) = [[R, 0], [[t]x R, R]]``)."""
    S_src, S_dst = sum(s[:3, :3] for s in src), sum(d[:3, :3] for d in dst)
    _, U = np.linalg.eigh(S_src)
    _, V = np.linalg.eigh(S_dst)
    best = None
    for signs in itertools.product((1.0, -1.0), repeat=3):
        R = V @ np.diag(signs) @ U.T
        if np.linalg.det(R) < 0:
            continue
        # lower-left block: dst_tr = [t]x R src_rr R^T + R src_tr R^T, linear in t
        rows, rhs = [], []
        for s, d in zip(src, dst):
            Mrr = R @ s[:3, :3] @ R.T
            D = d[3:, :3] - R @ s[3:, :3] @ R.T
            for j in range(3):             # [t]x m_j = -[m_j]x t
                m = Mrr[:, j]
                rows.append(-np.array([[0, -m[2], m[1]], [m[2], 0, -m[0]], [-m[1], m[0], 0]]))
                rhs.append(D[:, j])
        t = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        W = gtsam.Pose3(gtsam.Rot3(R), t)
        Ad = W.AdjointMap()
        cost = sum(float(np.sum((Ad @ s @ Ad.T - d) ** 2)) for s, d in zip(src, dst))
        if best is None or cost < best[0]:
            best = (cost, W)
    assert best is not None
    return best[1]


def moment_axbycz(A, B, C, groups) -> dict:
    """{"X", "Y", "Z"}: gtsam.Pose3 from the groups' means and covariances, no pairing used
    within a group (``groups``: a label per record; its records share the still arm's pose).
    Needs groups of both kinds (arm 1 still for Z, arm 2 still for X)."""
    A, B, C = (np.asarray(T, dtype=float) for T in (A, B, C))
    labels = np.asarray(groups)
    stats = []
    for g in dict.fromkeys(labels.tolist()):
        idx = np.flatnonzero(labels == g)
        still = still_arm(A[idx], C[idx])
        if still == "A":
            MB, MC = se3_mean(B[idx]), se3_mean(C[idx])
            stats.append(("A", gtsam.Pose3(A[idx[0]]), MB, MC, moment_covariance(B[idx], MB),
                          moment_covariance(C[idx], MC)))
        else:
            Ai = np.linalg.inv(A[idx])
            MB, MAi = se3_mean(B[idx]), se3_mean(Ai)
            stats.append(("C", gtsam.Pose3(C[idx[0]]), MB, MAi, moment_covariance(B[idx], MB, "spatial"),
                          moment_covariance(Ai, MAi, "spatial")))
    kinds = {s[0] for s in stats}
    if kinds != {"A", "C"}:
        raise ValueError("the moment estimator needs groups with arm 1 still and groups with arm 2 still")
    Z = conjugating_pose([s[5] for s in stats if s[0] == "A"], [s[4] for s in stats if s[0] == "A"]).inverse()
    X = conjugating_pose([s[5] for s in stats if s[0] == "C"], [s[4] for s in stats if s[0] == "C"]).inverse()
    Ys = []
    for kind, held, MB, M, _, _ in stats:
        if kind == "A":        # M_B = X^-1 A^-1 Y M_C Z
            Ys.append(held.compose(X).compose(MB).compose(Z.inverse()).compose(M.inverse()))
        else:                  # M_B = X^-1 M_{A^-1} Y C Z
            Ys.append(M.inverse().compose(X).compose(MB).compose(Z.inverse()).compose(held.inverse()))
    Y = se3_mean(np.array([y.matrix() for y in Ys]))
    return {"X": X, "Y": Y, "Z": Z}
