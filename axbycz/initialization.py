"""Initial estimates of the unknowns, with or without a user guess.

AXB=YCZ (the seed paper leaves guess-free initialization open):

1. a guess of both R_X and R_Z  -> the paper's iteration from it (``"guess"``);
2. otherwise, N >= 10           -> the lifted Kronecker closed form, refined by the paper's
   iteration (``"kronecker"``);
3. N < 10, or the closed form leaves a rotation residual above ``poor_rotation_deg``
   -> a multi-start of the paper's iteration from seeded random rotations (any rotation
   the guess gives is kept fixed as seed), the lowest rotation cost wins (``"multistart"``).

Translations always come from the least squares of eq. (3) at the chosen rotations.
AX=XB and AX=YB use their closed forms (``"closed_form"``) unless a full guess is given.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.linear import (axxb_closed_form, axxb_translation, axyb_closed_form,
                           axyb_translations, kronecker_rotations, paper_rotations,
                           paper_translations)

__all__ = ["Initialization", "initialize_axbycz", "initialize_axxb", "initialize_axyb",
           "rotation_rms_deg", "pose_from"]


@dataclass
class Initialization:
    """Which initializer was used and what it gave.

    Attributes
    ----------
    method : str
        ``"guess"``, ``"kronecker"``, ``"multistart"`` or ``"closed_form"``.
    estimates : dict of str -> gtsam.Pose3
    rotation_rms_deg : float
        RMS rotation misfit of the loop at the estimate, degrees (from the algebraic cost).
    iterations : int
        Iterations of the paper's rotation iteration (0 for closed forms).
    details : dict
        Method-specific information (seeds tried, closed-form quality, ...).
    """

    method: str
    estimates: dict
    rotation_rms_deg: float
    iterations: int = 0
    details: dict = field(default_factory=dict)


def pose_from(R: np.ndarray, t: np.ndarray) -> gtsam.Pose3:
    """gtsam.Pose3 of rotation matrix R and translation t (m)."""
    return gtsam.Pose3(gtsam.Rot3(R), np.asarray(t, dtype=float))


def rotation_rms_deg(cost: float, n: int) -> float:
    """RMS angle (deg) equivalent of a summed squared Frobenius rotation misfit.

    ``||R1 - R2||_F^2 = 8 sin^2(theta/2) ~ 2 theta^2`` for small angles.
    """
    return float(np.degrees(np.sqrt(max(cost, 0.0) / (2.0 * n))))


def _rt(T: np.ndarray):
    return T[:, :3, :3], T[:, :3, 3]


def _random_rotations(rng: np.random.Generator, k: int) -> np.ndarray:
    q = rng.standard_normal((k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.stack([gtsam.Rot3.Quaternion(*v).matrix() for v in q])


def initialize_axbycz(A: np.ndarray, B: np.ndarray, C: np.ndarray, guess: dict | None = None, *,
                      seeds: int = 48, seed: int = 0, poor_rotation_deg: float = 2.0,
                      max_iterations: int = 100) -> Initialization:
    """Initial X, Y, Z for ``A_i X B_i = Y C_i Z`` from (N, 4, 4) arrays.

    guess: dict with any of "X", "Y", "Z" as gtsam.Pose3 (validated by the caller).
    seeds: number of multi-start seeds (drawn from ``numpy.random.default_rng(seed)``).
    """
    guess = guess or {}
    RA, tA = _rt(A)
    RB, tB = _rt(B)
    RC, tC = _rt(C)
    n = len(A)
    g = {k: v.rotation().matrix() for k, v in guess.items()}
    RY0 = g.get("Y")
    details: dict = {}
    if "X" in g and "Z" in g:
        method = "guess"
        sol = paper_rotations(RA, RB, RC, g["X"], g["Z"], RY0, max_iterations=max_iterations)
        best = (sol.RX, sol.RY, sol.RZ, float(sol.cost), sol.iterations, bool(sol.converged))
    else:
        best = None
        method = "kronecker"
        if n >= 10:
            try:
                RX, _, RZ, quality = kronecker_rotations(RA, RB, RC)
                details["kronecker_quality"] = quality
                sol = paper_rotations(RA, RB, RC, g.get("X", RX), g.get("Z", RZ), RY0,
                                      max_iterations=max_iterations)
                best = (sol.RX, sol.RY, sol.RZ, float(sol.cost), sol.iterations, bool(sol.converged))
            except np.linalg.LinAlgError as exc:
                details["kronecker_failed"] = str(exc)
        if best is None or rotation_rms_deg(best[3], n) > poor_rotation_deg:
            method = "multistart"
            *cand, details["other_minima"], details["seeds"] = _multistart(
                RA, RB, RC, g, seeds, seed, max_iterations, poor_rotation_deg)
            if best is None or cand[3] < best[3]:
                best = tuple(cand)
            else:
                method = "kronecker"
    RX, RY, RZ, cost, iterations, details["converged"] = best
    tX, tY, tZ = paper_translations(RA, tA, RB, tB, RC, tC, RX, RY)
    est = {"X": pose_from(RX, tX), "Y": pose_from(RY, tY), "Z": pose_from(RZ, tZ)}
    return Initialization(method, est, rotation_rms_deg(cost, n), iterations, details)


def _multistart(RA, RB, RC, g: dict, seeds: int, seed: int, max_iterations: int,
                poor_rotation_deg: float, rounds: int = 3):
    """Paper's iteration from many seeded starts.

    Each round draws new starts (``seeds``, then twice, then four times as many), runs a few
    steps for all of them, takes the best few to convergence and stops once the best fit's
    rotation misfit is below ``poor_rotation_deg`` (the iteration's basin is small: with a
    single round of 48 starts about 2% of 5-measurement problems missed the global minimum).
    """
    rng = np.random.default_rng(seed)
    n = len(RA)
    best = None
    tried = 0
    for r in range(rounds):
        k = seeds * 2 ** r
        tried += k
        SX = np.broadcast_to(g["X"], (k, 3, 3)) if "X" in g else _random_rotations(rng, k)
        SZ = np.broadcast_to(g["Z"], (k, 3, 3)) if "Z" in g else _random_rotations(rng, k)
        first = paper_rotations(RA, RB, RC, SX, SZ, max_iterations=8)
        keep = np.argsort(first.cost)[: max(1, min(8, k))]
        sol = paper_rotations(RA, RB, RC, first.RX[keep], first.RZ[keep], first.RY[keep],
                              max_iterations=max_iterations)
        if best is None or sol.cost.min() < best.cost.min():
            best = sol
        if rotation_rms_deg(float(best.cost.min()), n) <= poor_rotation_deg:
            break
    j = int(np.argmin(best.cost))
    # other minima (nearly) as good as the best: the data do not single out one solution
    near = best.cost <= best.cost[j] * 1.5 + 1e-20 * n
    dist = np.array([np.linalg.norm(best.RX[i] - best.RX[j]) + np.linalg.norm(best.RZ[i] - best.RZ[j])
                     for i in range(len(best.cost))])
    ambiguous = int(np.sum(near & (dist > 1e-3)))
    return (best.RX[j], best.RY[j], best.RZ[j], float(best.cost[j]), best.iterations,
            bool(best.converged[j]), ambiguous, tried)


def initialize_axxb(A: np.ndarray, B: np.ndarray, guess: dict | None = None) -> Initialization:
    """Initial X for ``A_i X = X B_i`` (closed form, or the guess if it has X)."""
    RA, tA = _rt(A)
    RB, tB = _rt(B)
    if guess and "X" in guess:
        RX = guess["X"].rotation().matrix()
        method = "guess"
        tX = axxb_translation(RA, tA, tB, RX)
    else:
        RX, tX = axxb_closed_form(RA, tA, RB, tB)
        method = "closed_form"
    cost = float(np.sum((RA @ RX - RX @ RB) ** 2))
    return Initialization(method, {"X": pose_from(RX, tX)}, rotation_rms_deg(cost, len(A)))


def initialize_axyb(A: np.ndarray, B: np.ndarray, guess: dict | None = None) -> Initialization:
    """Initial X, Y for ``A_i X = Y B_i`` (closed form; translations re-solved if guessed)."""
    RA, tA = _rt(A)
    RB, tB = _rt(B)
    RX, tX, RY, tY = axyb_closed_form(RA, tA, RB, tB)
    method = "closed_form"
    if guess and "X" in guess and "Y" in guess:
        RX, RY = guess["X"].rotation().matrix(), guess["Y"].rotation().matrix()
        tX, tY = axyb_translations(RA, tA, tB, RY)
        method = "guess"
    cost = float(np.sum((RA @ RX - RY @ RB) ** 2))
    return Initialization(method, {"X": pose_from(RX, tX), "Y": pose_from(RY, tY)},
                          rotation_rms_deg(cost, len(A)))
