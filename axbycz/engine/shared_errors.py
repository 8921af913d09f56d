"""Measured poses whose error is shared between measurements: an arm held still.

When an arm holds a pose while the other moves (the capture protocol of real dual-arm sets:
trials of ~50 records with one arm still), its controller reports the *same* reading for every
record of the trial, and whatever error that reading has (kinematic errors not in the arm's
model, a bias of the tracker) is one draw shared by all of them, not an independent draw per
record.  The loop's noise model treats each record's pose noise as independent, so the
records of a trial look like 50 independent looks at the held pose and the covariance is
optimistic by up to sqrt(50) in the directions the held pose determines (mean NEES 70 where 6
is right on the simulated protocol with kinematic errors).

The rule is exact, no constant tuned to data: records whose reading of a measured pose repeats
*bit for bit* (to ``REPEAT_DECIMALS`` places: the round trip of a decimal file) carry the same pose and
so the same error.  The estimate stays the maximum-likelihood fit of the independent model (a
consistent estimator: the held pose only correlates the residuals); its covariance is the
model covariance plus the correlation it ignores (a model-based sandwich):

    Cov = Phi + Phi [sum_g a_g D_g a_g^T - sum_i b_i D_g b_i^T] Phi,
    b_i = J_i^T W_i T_i,   a_g = sum_{i in g} b_i,

with Phi the model covariance, J_i the residual's Jacobian by the parameters, W_i its inverse
covariance (times the robust weight), T_i how the pose's noise enters residual i and D_g the
pose's noise covariance (given or estimated) for the records of reading g.

**Errors through shared parameters** (an arm's kinematic errors: joint placements off their
model, one error of the arm for every record).  When the error of pose i is ``K_i delta``
with ``delta ~ N(0, Sigma)`` shared by all records (K_i: how the pose moves with delta, e.g.
Arm.placement_jacobian), the records' errors correlate as ``K_i Sigma K_j^T``.  The per-record
part ``K_i Sigma K_i^T`` is in the pose's noise covariance (the fit weighs by it); the
covariance adds the cross terms the independent model leaves out:

    Cov = Phi + Phi [G Sigma G^T - sum_i b_i K_i Sigma K_i^T b_i^T] Phi,   G = sum_i b_i K_i.

Exact under the model to first order in delta; the estimate keeps the independent fit.
"""
from __future__ import annotations

import numpy as np

__all__ = ["repeated_readings", "shared_error_information", "correlated_error_information", "REPEAT_DECIMALS"]

#: Readings equal to this many decimals (rad and m per matrix entry) are the same reading:
#: far below any arm's resolution (a 20-bit encoder resolves 6e-6 rad), above the 1e-16 of a
#: float written with 17 digits.
REPEAT_DECIMALS = 12


def repeated_readings(M: np.ndarray, decimals: int = REPEAT_DECIMALS) -> np.ndarray:
    """(N,) int labels of the records whose reading of pose ``M`` (N, 4, 4) equals another
    record's (to ``decimals`` places, rad and m): one label per repeated reading, in order of
    first appearance; -1 for a reading no other record has."""
    M = np.asarray(M, dtype=float).reshape(len(M), 16)
    labels = np.full(len(M), -1)
    if len(M) < 2:
        return labels
    _, first, inverse, counts = np.unique(np.round(M, decimals) + 0.0, axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    repeated = np.flatnonzero(counts >= 2)
    order = repeated[np.argsort(first[repeated])]
    relabel = np.full(len(counts), -1)
    relabel[order] = np.arange(len(order))
    return relabel[inverse]


def shared_error_information(J: np.ndarray, W: np.ndarray, T: np.ndarray, D: np.ndarray,
                             labels: np.ndarray) -> np.ndarray:
    """(p, p) the middle term ``sum_g a_g D_g a_g^T - sum_i b_i D_g b_i^T`` of the module
    docstring for one measured pose.

    Parameters
    ----------
    J : (N, 6, p) residual Jacobians by the parameters of the records in the fit
    W : (N, 6, 6) their inverse residual covariances (times the robust weights)
    T : (N, 6, 6) how the pose's noise (its right tangent, [rot; trans]) enters each residual
    D : (N, 6, 6) the pose's noise covariance per record (equal for equal readings)
    labels : (N,) labels of repeated readings (repeated_readings), -1 for a reading not repeated
    """
    p = J.shape[-1]
    out = np.zeros((p, p))
    b = np.swapaxes(J, 1, 2) @ W @ T                             # (N, p, 6)
    for g in np.unique(labels[labels >= 0]):
        idx = np.flatnonzero(labels == g)
        if len(idx) < 2:
            continue
        Dg = D[idx].mean(axis=0)
        a = b[idx].sum(axis=0)
        out += a @ Dg @ a.T - np.einsum("nij,jk,nlk->il", b[idx], Dg, b[idx])
    return 0.5 * (out + out.T)


def correlated_error_information(J: np.ndarray, W: np.ndarray, T: np.ndarray, K: np.ndarray,
                                 Sigma: np.ndarray) -> np.ndarray:
    """(p, p) the middle term ``G Sigma G^T - sum_i b_i K_i Sigma K_i^T b_i^T`` of errors through
    shared parameters (module docstring) for one measured pose.

    Parameters
    ----------
    J, W, T : as in :func:`shared_error_information`
    K : (N, 6, q) how each record's pose (right tangent, [rot; trans]) moves with the shared
        parameters
    Sigma : (q, q) their covariance
    """
    b = np.swapaxes(J, 1, 2) @ W @ T                             # (N, p, 6)
    bK = b @ K                                                   # (N, p, q)
    G = bK.sum(axis=0)
    out = G @ Sigma @ G.T - np.einsum("nij,jk,nlk->il", bK, Sigma, bK)
    return 0.5 * (out + out.T)
