"""Correspondence-free AXB=YCZ: recovering which sensor pose B_i belongs with which arm pose,
in captures where one arm holds still while the other moves (the setting of Ma, Goh, Ruan,
Chirikjian 2018).

In a group of records where arm 1 holds still (A fixed), ``B_i = K C_i Z`` with ``K = X^-1 A^-1 Y``
the same for every record: the relative motions ``B_r^-1 B_i = Z^-1 (C_r^-1 C_i) Z`` are those
of arm 2 seen through Z, a conjugation.  A conjugation keeps a motion's screw invariants: its
rotation angle ``theta`` and its translation along the rotation axis ``d = (w . t) / |w|``
(``w = Log(R)``).  So, for a reference record r of B and each candidate partner c of the
moving arm, the invariants of ``B_r^-1 B_i`` (all i) and of ``C_c^-1 C_j`` (all j) match one to
one when c is r's partner; the assignment (Hungarian, scipy's ``linear_sum_assignment``) of
least total mismatch over the candidates is the pairing.  With arm 2 still (C fixed),
``B_i B_r^-1 = X^-1 (A_i^-1 A_r) X`` alike.  Which arm is still is read from the data: the arm
whose poses spread least in the group.

The mismatch of a pair is ``(d_theta / s_theta)^2 + (d_d / s_d)^2`` with s the invariants'
spread over the group (scale-free).  A record keeps its given partner unless another fits better
by more than the median mismatch of the pairs found (the noise's level), so data in order stay
in order.  The pairing is then handed to the engine as if the file
had been in order (:func:`axbycz.calibrate`): the usual maximum-likelihood fit, its noise
estimate, outlier flags (a record the invariants could not place is an outlier there) and its
covariance.  This needs motions whose invariants differ (random motions do; pure translations
or one rotation angle repeated do not, and the result says how many records the fit flagged).
"""
from __future__ import annotations

import gtsam
import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["screw_invariants", "still_arm", "recover_pairing", "still_runs", "CORRESPONDENCE", "MIN_RUN"]

#: calibrate(correspondence=...): the records are paired ("known") or not ("unknown").
CORRESPONDENCE = ("known", "unknown")
#: Candidates of the reference's partner kept for the full assignment (by a cheap pre-score).
SHORTLIST = 64
#: References beyond the first whose invariants join each record's signature.
REFERENCES = 2
#: Fewest consecutive records with one arm still that :func:`still_runs` counts as a group.
MIN_RUN = 5
#: An arm counts as still between two records when it moved less than this (rad, m) and, in
#: these units (rotation and translation summed), less than STILL_RATIO of the other arm's
#: motion: an arm's pose noise is below 2 deg and 20 mm (axbycz.engine.mistakes's limits), a
#: moving arm's steps are far larger.
STILL_MOTION = (np.radians(2.0), 0.02)
STILL_RATIO = 0.1


def screw_invariants(T: np.ndarray) -> np.ndarray:
    """(N, 2) rotation angle ``theta`` (rad) and ``w . t`` (rad m: theta times the translation
    along the rotation axis, smooth where the axis is not defined) of motions T (N, 4, 4), with
    ``w = Log(R)``: invariant under conjugation ``M^-1 T M``."""
    out = np.empty((len(T), 2))
    for k, M in enumerate(T):
        w = gtsam.Rot3.Logmap(gtsam.Rot3(M[:3, :3]))
        out[k] = float(np.linalg.norm(w)), float(w @ M[:3, 3])
    return out


def _spread(T: np.ndarray) -> float:
    """Spread of poses T (N, 4, 4) about their first: RMS rotation angle (rad) plus RMS
    translation over 1 m, of T_0^-1 T_i."""
    rel = np.linalg.inv(T[0]) @ T
    inv = screw_invariants(rel)
    return float(np.sqrt(np.mean(inv[:, 0] ** 2)) + np.sqrt(np.mean(np.sum(rel[:, :3, 3] ** 2, axis=1))))


def still_arm(A: np.ndarray, C: np.ndarray) -> str:
    """"A" or "C": the arm that holds still over these records (its poses spread least)."""
    return "A" if _spread(A) <= _spread(C) else "C"


def _cost(inv_b: np.ndarray, inv_m: np.ndarray, scale: np.ndarray) -> np.ndarray:
    d = (inv_b[:, None, :] - inv_m[None, :, :]) / scale
    return np.sum(d ** 2, axis=-1)


def _group_pairing(B: np.ndarray, moving: np.ndarray, still: str) -> tuple:
    """(perm, cost): ``moving[perm[i]]`` is B_i's partner in one group; ``still`` the arm held."""
    n = len(B)
    if still == "A":                       # B_r^-1 B_i ~ C_r^-1 C_i
        rel_b = lambda r: np.linalg.inv(B[r]) @ B                                   # noqa: E731
        rel_m = lambda c: np.linalg.inv(moving[c]) @ moving                         # noqa: E731
    else:                                  # B_i B_r^-1 ~ A_i^-1 A_r
        rel_b = lambda r: B @ np.linalg.inv(B[r])                                   # noqa: E731
        rel_m = lambda c: np.linalg.inv(moving) @ moving[c]                         # noqa: E731
    r = 0                                  # the reference record of B
    inv_b = screw_invariants(rel_b(r))
    scale = np.maximum(np.std(inv_b, axis=0), 1e-9)
    cand_inv = [screw_invariants(rel_m(c)) for c in range(n)]
    # shortlist by the sorted angles (a cheap lower bound of the matching's mismatch); the given
    # partner of the reference always in it
    sb = np.sort(inv_b[:, 0])
    pre = np.array([np.sum((np.sort(ci[:, 0]) - sb) ** 2) for ci in cand_inv])
    shortlist = list(dict.fromkeys([r] + list(np.argsort(pre)[:SHORTLIST])))
    best_total, perm, first = np.inf, np.arange(n), np.zeros((n, n))
    for c in shortlist:
        cost = _cost(inv_b, cand_inv[c], scale)
        rows, cols = linear_sum_assignment(cost)
        total = float(cost[rows, cols].sum())
        if total < best_total:
            best_total, perm, first = total, cols[np.argsort(rows)], cost
    # two more references (their partners now known) make each record's signature 6 numbers, so
    # two records that happen to move alike relative to one reference are told apart; then keep
    # the given pairing where the invariants cannot tell it from the best one: a record keeps
    # its given partner unless leaving it gains more than the typical mismatch of a true pair
    # (the noise's); a scrambled record's true partner gains far more
    # the references: the records matched with the widest margin (the runner-up in their row
    # farthest above their match), so a wrong partner does not corrupt every signature
    others = first.copy()
    others[np.arange(n), perm] = np.inf
    margin = others.min(axis=1) - first[np.arange(n), perm]
    margin[r] = -np.inf
    refs = [r] + [int(k) for k in np.argsort(-margin)[:REFERENCES]]
    cost = np.zeros((n, n))
    for q in dict.fromkeys(refs):
        inv_q = screw_invariants(rel_b(q))
        cost += _cost(inv_q, screw_invariants(rel_m(int(perm[q]))), np.maximum(np.std(inv_q, axis=0), 1e-9))
    rows, cols = linear_sum_assignment(cost)
    perm = cols[np.argsort(rows)]
    tau = float(np.median(cost[np.arange(n), perm]))
    rows, cols = linear_sum_assignment(cost - tau * np.eye(n))
    return cols[np.argsort(rows)], best_total / n


def recover_pairing(A, B, C, groups) -> tuple:
    """(A', C', details) with the moving arm's rows of each group reordered to pair with B's
    rows (B keeps its order); ``groups``: a label per record (records of one label share the
    still arm's pose).  ``details``: {"still": label -> "A"/"C", "reassigned": records whose
    partner moved, "perm": (N,) the moving arm's row paired with each B row, "rows": {"A": (N,),
    "C": (N,)} the rows of A and C that A' and C' hold (per-record covariances follow them)}."""
    A, B, C = (np.asarray(T, dtype=float) for T in (A, B, C))
    labels = np.asarray(groups)
    if labels.shape != (len(B),):
        raise ValueError(f"groups must give one label per record ({len(B)}), got shape {labels.shape}")
    A2, C2 = A.copy(), C.copy()
    perm_all = np.arange(len(B))
    rows = {"A": np.arange(len(B)), "C": np.arange(len(B))}
    still: dict = {}
    for g in dict.fromkeys(labels.tolist()):
        idx = np.flatnonzero(labels == g)
        if len(idx) < 3:
            raise ValueError(f"group {g!r} has {len(idx)} record(s): a correspondence-free group needs at least 3 "
                             f"(the still arm's pose and the other arm's motions)")
        s = still_arm(A[idx], C[idx])
        still[g] = s
        moving = C[idx] if s == "A" else A[idx]
        perm, _ = _group_pairing(B[idx], moving, s)
        perm_all[idx] = idx[perm]
        rows["C" if s == "A" else "A"][idx] = idx[perm]
        if s == "A":
            C2[idx] = moving[perm]
        else:
            A2[idx] = moving[perm]
    details = {"still": still, "reassigned": int(np.sum(perm_all != np.arange(len(B)))), "perm": perm_all,
               "rows": rows}
    return A2, C2, details


def _step(T: np.ndarray) -> np.ndarray:
    """(N-1, 2) rotation angle (rad) and translation (m) between consecutive poses."""
    rel = np.linalg.inv(T[:-1]) @ T[1:]
    ang = np.array([np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(M[:3, :3]))) for M in rel])
    return np.column_stack([ang, np.linalg.norm(rel[:, :3, 3], axis=1)])


def still_runs(A, C) -> np.ndarray | None:
    """A group label per record from the data alone: maximal runs of consecutive records (at
    least MIN_RUN) in which one arm stays still (each step below STILL_MOTION and STILL_RATIO of
    the other arm's); None when runs do not cover every record."""
    A, C = np.asarray(A, dtype=float), np.asarray(C, dtype=float)
    n = len(A)
    if n < 2 * MIN_RUN:
        return None
    sa, sc = _step(A), _step(C)

    def still(s, other):
        # the step in units of the limits (rotation and translation together), against the other arm's
        size, osize = s[:, 0] / STILL_MOTION[0] + s[:, 1] / STILL_MOTION[1], \
            other[:, 0] / STILL_MOTION[0] + other[:, 1] / STILL_MOTION[1]
        return (s[:, 0] < STILL_MOTION[0]) & (s[:, 1] < STILL_MOTION[1]) & (size <= STILL_RATIO * osize)

    which = np.where(still(sa, sc), 1, np.where(still(sc, sa), 2, 0))      # per step: A still, C still
    labels = np.full(n, -1)
    k, i = 0, 0
    while i < n - 1:
        if which[i] == 0:
            i += 1
            continue
        j = i
        while j + 1 < n - 1 and which[j + 1] == which[i]:
            j += 1
        if j - i + 2 >= MIN_RUN:                 # steps i..j join records i..j+1
            labels[i:j + 2] = k
            k += 1
        i = j + 1
    return labels if np.all(labels >= 0) and k >= 2 else None
