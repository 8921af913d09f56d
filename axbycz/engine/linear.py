"""Linear (algebraic) solvers: the seed paper's method and classical closed forms.

All functions are vectorized over measurements and take (N, 3, 3) rotation and (N, 3)
translation arrays (metres, radians).  Frames as in the README: A_i X B_i = Y C_i Z.

References: Wang, Wu, Meng, Ren (2014), "Towards Simultaneous Coordinate Calibrations for
Cooperative Multiple Robots", eqs. (2)-(27); eq. (23) is used corrected,
``p = -t_A - R_A R_X t_B + R_Y t_C``.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from axbycz.factors.lie import hat

__all__ = [
    "project_to_so3", "chordal_mean", "paper_rotations", "paper_translations",
    "rotation_cost", "kronecker_rotations", "RotationSolution",
    "axxb_closed_form", "axxb_translation", "axyb_closed_form", "axyb_translations",
]


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation(s) in the Frobenius norm to 3x3 matrix/matrices M (det forced to +1)."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    S = np.ones(U.shape[:-2] + (3,))
    S[..., 2] = d
    return (U * S[..., None, :]) @ Vt


def chordal_mean(R: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of rotations (N, 3, 3): the projection of their sum onto SO(3)."""
    return project_to_so3(R.sum(axis=0))


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (..., 3), by GTSAM's Rot3.Expmap."""
    flat = w.reshape(-1, 3)
    out = np.stack([gtsam.Rot3.Expmap(v).matrix() for v in flat])
    return out.reshape(w.shape[:-1] + (3, 3))


def rotation_cost(RA, RB, RC, RX, RY, RZ) -> np.ndarray:
    """Sum over measurements of ||R_A R_X R_B - R_Y R_C R_Z||_F^2 (broadcast over leading axes)."""
    D = RA @ RX[..., None, :, :] @ RB - RY[..., None, :, :] @ RC @ RZ[..., None, :, :]
    return np.einsum("...nij,...nij->...", D, D)


@dataclass
class RotationSolution:
    """Result of the paper's rotation iteration (one or several seeds)."""

    RX: np.ndarray
    RY: np.ndarray
    RZ: np.ndarray
    cost: np.ndarray
    iterations: int
    converged: np.ndarray


def paper_rotations(RA, RB, RC, RX0, RZ0, RY0=None, *, max_iterations: int = 100,
                    tol: float = 1e-13) -> RotationSolution:
    """The paper's linear-approximation iteration for R_X, R_Y, R_Z (eqs. 7-19).

    Each step solves ``F dr = q`` (eqs. 11-18) in least squares for the left
    perturbations ``R <- Exp(dr) R`` (eq. 19).  Vectorized over measurements and over
    seeds: RX0, RZ0 (and RY0) may be (3, 3) or (S, 3, 3).  Without RY0, R_Y starts at the
    chordal mean of ``R_A R_X R_B R_Z^T R_C^T`` over all measurements (eq. 2 uses a single
    one; the mean is less noisy).  Stops when ``|dr| < tol`` for every seed.
    """
    RX = np.array(RX0, dtype=float)
    RZ = np.array(RZ0, dtype=float)
    single = RX.ndim == 2 and RZ.ndim == 2
    RX, RZ = RX.reshape(-1, 3, 3), RZ.reshape(-1, 3, 3)
    S = max(len(RX), len(RZ))
    RX, RZ = np.broadcast_to(RX, (S, 3, 3)).copy(), np.broadcast_to(RZ, (S, 3, 3)).copy()
    if RY0 is None:
        RCt = np.swapaxes(RC, 1, 2)
        RY = project_to_so3(np.stack([np.sum(RA @ rx @ RB @ rz.T @ RCt, axis=0) for rx, rz in zip(RX, RZ)]))
    else:
        RY = np.broadcast_to(np.asarray(RY0, dtype=float).reshape(-1, 3, 3), (S, 3, 3)).copy()
    n = len(RA)
    converged = np.zeros(S, dtype=bool)
    it = 0
    for it in range(1, max_iterations + 1):
        M = RX[:, None] @ RB                              # R_X R_B        (S, n, 3, 3)
        Q = RY[:, None] @ RC                              # R_Y R_C
        P = Q @ RZ[:, None]                               # R_Y R_C R_Z
        F = np.empty((S, n, 3, 3, 9))                     # (seed, meas, column k, row, unknown)
        Mk = np.swapaxes(M, -1, -2)                       # Mk[..., k, :] = k-th column
        Pk = np.swapaxes(P, -1, -2)
        F[..., 0:3] = -(RA[None, :, None] @ hat(Mk))
        F[..., 3:6] = hat(Pk)
        F[..., 6:9] = Q[:, :, None] @ hat(np.swapaxes(RZ, -1, -2))[:, None]
        q = Pk - Mk @ np.swapaxes(RA, 1, 2)[None, :]      # row k: column k of (P - R_A M)
        F = F.reshape(S, 9 * n, 9)  # type: ignore[assignment]
        q = q.reshape(S, 9 * n)
        Ft = np.swapaxes(F, 1, 2)
        FtF = Ft @ F
        Ftq = (Ft @ q[..., None])[..., 0]
        dr = _batched_solve(FtF, Ftq)
        dr[converged] = 0.0
        RX = _exp_so3(dr[:, 0:3]) @ RX
        RY = _exp_so3(dr[:, 3:6]) @ RY
        RZ = _exp_so3(dr[:, 6:9]) @ RZ
        converged |= np.linalg.norm(dr, axis=1) < tol
        if converged.all():
            break
    cost = rotation_cost(RA, RB, RC, RX, RY, RZ)
    if single:
        return RotationSolution(RX[0], RY[0], RZ[0], cost[0], it, converged[0])
    return RotationSolution(RX, RY, RZ, cost, it, converged)


def _batched_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares solutions of the (S, 9, 9) normal equations, robust to singular ones."""
    try:
        return np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.stack([np.linalg.lstsq(a, v, rcond=None)[0] for a, v in zip(A, b)])


def paper_translations(RA, tA, RB, tB, RC, tC, RX, RY, scale: bool = False) -> tuple:
    """Translations t_X, t_Y, t_Z by least squares on eq. (3) (eqs. 20-27, eq. 23 corrected).

    ``[R_A, -I, -R_Y R_C] [t_X; t_Y; t_Z] = -t_A - R_A R_X t_B + R_Y t_C`` stacked over all
    measurements.  With ``scale`` B's translations are known up to a factor s (metric
    ``s t_B``), which enters linearly: the column ``R_A R_X t_B`` joins the system and
    (t_X, t_Y, t_Z, s) are returned.
    """
    n = len(RA)
    J = np.empty((n, 3, 10 if scale else 9))
    J[:, :, 0:3] = RA
    J[:, :, 3:6] = -np.eye(3)
    J[:, :, 6:9] = -RY @ RC
    RXtB = np.einsum("nij,jk,nk->ni", RA, RX, tB)
    p = -tA + np.einsum("ij,nj->ni", RY, tC)
    if scale:
        J[:, :, 9] = RXtB
    else:
        p = p - RXtB
    t = np.linalg.lstsq(J.reshape(3 * n, -1), p.reshape(3 * n), rcond=None)[0]
    if scale:
        return t[0:3], t[3:6], t[6:9], float(t[9])
    return t[0:3], t[3:6], t[6:9]


def kronecker_rotations(RA, RB, RC) -> tuple:
    """Closed-form R_X, R_Y, R_Z from the lifted linear system (needs N >= 10).

    ``vec(R_A R_X R_B) = vec(R_Y R_C R_Z)`` is linear in ``x = vec(R_X)`` and
    ``w = vec(R_Z^T (x) R_Y)``: ``K_x x + K_w w = 0`` with ``K_x = R_B^T (x) R_A`` and
    ``K_w = -(vec(R_C)^T (x) I_9)`` per measurement (column-major vec).  ``K_w^T K_w = S (x) I_9``
    (``S = sum vec(R_C) vec(R_C)^T``, 9x9), so w is eliminated in closed form: x is the smallest
    eigenvector of the 9x9 Schur complement ``K_x^T K_x - sum_ab G_a^T (S^+)_ab G_b`` with
    ``G_a = sum_n vec(R_C)_a K_x``, and ``w = -(S^+ (x) I) K_w^T K_x x`` (block a:
    ``sum_b (S^+)_ab G_b x``), the least-squares w for that x.  w is factored by the rank-1 rearrangement of Van Loan and
    Pitsianis; each factor is scaled to det +1 and projected onto SO(3).  R_Y is then the
    chordal mean of eq. (2).  Returns (RX, RY, RZ, smallest singular value ratio of the reduced
    system), the last a quality measure (0 on noise-free data).
    """
    n = len(RA)
    if n < 10:
        raise ValueError(f"the Kronecker closed form needs at least 10 measurements, got {n}")
    Kx = np.einsum("nlk,nij->nkilj", RB, RA).reshape(n, 9, 9)            # kron(R_B^T, R_A)
    vecC = np.swapaxes(RC, 1, 2).reshape(n, 9)                            # column-major vec
    S = vecC.T @ vecC
    G = np.tensordot(vecC, Kx, axes=(0, 0))                              # (9, 9, 9): G_a
    d, U = np.linalg.eigh(S)
    keep = d > d[-1] * 1e-12
    Sp = (U[:, keep] / d[keep]) @ U[:, keep].T                           # S^+
    H = np.tensordot(Sp, G, axes=(1, 0))                                 # H_a = sum_b (S^+)_ab G_b
    M = np.tensordot(Kx, Kx, axes=([0, 1], [0, 1])) - np.tensordot(G, H, axes=([0, 1], [0, 1]))
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    v = V[:, 0]
    quality = float(np.sqrt(max(w[0], 0.0) / max(w[1], 1e-300)))
    Xm = v.reshape(3, 3, order="F")
    s = np.cbrt(np.linalg.det(Xm))
    if s == 0:
        raise np.linalg.LinAlgError("degenerate Kronecker null vector")
    RX = project_to_so3(Xm / s)
    # w = (S^+ (x) I) sum_n (vecC_n (x) I) K_x,n x: block a is sum_b (S^+)_ab G_b x
    W = (H @ v).T / s                                                   # column a: block a = kron(R_Z^T, R_Y)
    rearranged = W.reshape(3, 3, 3, 3).transpose(0, 2, 1, 3).reshape(9, 9)  # rows (i,j) = vec(block)
    U2, sig, Vt = np.linalg.svd(rearranged)
    P = U2[:, 0].reshape(3, 3)                                           # ~ R_Z^T up to scale
    P = P / np.cbrt(np.linalg.det(P))
    RZ = project_to_so3(P.T)
    RY = chordal_mean(RA @ RX @ RB @ RZ.T @ np.swapaxes(RC, 1, 2))
    return RX, RY, RZ, quality


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rotation R minimizing sum |dst_i - R src_i|^2 for vectors (N, 3)."""
    return project_to_so3(dst.T @ src)


def axxb_closed_form(RA, tA, RB, tB) -> tuple:
    """Closed-form A_i X = X B_i (relative motions): rotation axes aligned by Procrustes
    (Park and Martin 1994, ``alpha_i = R_X beta_i`` for the rotation vectors), translation by
    least squares ``(R_A - I) t_X = R_X t_B - t_A``.  Returns (R_X, t_X)."""
    alpha = np.stack([gtsam.Rot3.Logmap(gtsam.Rot3(R)) for R in RA])
    beta = np.stack([gtsam.Rot3.Logmap(gtsam.Rot3(R)) for R in RB])
    RX = _kabsch(beta, alpha)
    return RX, axxb_translation(RA, tA, tB, RX)


def axxb_translation(RA, tA, tB, RX, scale: bool = False):
    """t_X of A_i X = X B_i by least squares ``(R_A - I) t_X = R_X t_B - t_A``; with ``scale``
    (B's translations up to a factor s) ``(R_A - I) t_X - s R_X t_B = -t_A``, returning (t_X, s)."""
    RXtB = np.einsum("ij,nj->ni", RX, tB)
    if scale:
        J = np.concatenate([RA - np.eye(3), -RXtB[..., None]], axis=2).reshape(-1, 4)
        t = np.linalg.lstsq(J, -tA.reshape(-1), rcond=None)[0]
        return t[:3], float(t[3])
    J = (RA - np.eye(3)).reshape(-1, 3)
    p = (RXtB - tA).reshape(-1)
    return np.linalg.lstsq(J, p, rcond=None)[0]


def axyb_closed_form(RA, tA, RB, tB) -> tuple:
    """Closed-form A_i X = Y B_i (absolute poses), Kronecker form (cf. Li et al. 2010,
    Shah 2013): ``(I (x) R_A) vec(R_X) - (R_B^T (x) I) vec(R_Y) = 0``, null vector scaled to
    det +1 and projected onto SO(3); then ``R_A t_X - t_Y = R_Y t_B - t_A`` by least squares.
    Returns (R_X, t_X, R_Y, t_Y)."""
    n = len(RA)
    K = np.empty((n, 9, 18))
    I3 = np.eye(3)
    K[:, :, :9] = np.einsum("kl,nij->nkilj", I3, RA).reshape(n, 9, 9)      # kron(I, R_A)
    K[:, :, 9:] = -np.einsum("nlk,ij->nkilj", RB, I3).reshape(n, 9, 9)    # kron(R_B^T, I)
    K = K.reshape(9 * n, 18)  # type: ignore[assignment]
    _, V = np.linalg.eigh(K.T @ K)
    v = V[:, 0]
    Xm = v[:9].reshape(3, 3, order="F")
    s = np.cbrt(np.linalg.det(Xm))
    RX = project_to_so3(Xm / s)
    RY = project_to_so3(v[9:].reshape(3, 3, order="F") / s)
    tX, tY = axyb_translations(RA, tA, tB, RY)
    return RX, tX, RY, tY


def axyb_translations(RA, tA, tB, RY, scale: bool = False) -> tuple:
    """t_X, t_Y of A_i X = Y B_i by least squares ``R_A t_X - t_Y = R_Y t_B - t_A``; with
    ``scale`` (B's translations up to a factor s) ``R_A t_X - t_Y - s R_Y t_B = -t_A``,
    returning (t_X, t_Y, s)."""
    n = len(RA)
    RYtB = np.einsum("ij,nj->ni", RY, tB)
    cols = [RA, np.broadcast_to(-np.eye(3), (n, 3, 3))] + ([-RYtB[..., None]] if scale else [])
    J = np.concatenate(cols, axis=2).reshape(3 * n, -1)
    p = (-tA if scale else RYtB - tA).reshape(-1)
    t = np.linalg.lstsq(J, p, rcond=None)[0]
    if scale:
        return t[:3], t[3:6], float(t[6])
    return t[:3], t[3:]
