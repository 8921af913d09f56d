"""Initial estimates of the unknowns, with or without a user guess.

AXB=YCZ (the seed paper leaves guess-free initialization open):

1. a guess of both R_X and R_Z  -> the paper's iteration from it (``"guess"``);
2. otherwise, N >= 10           -> the lifted Kronecker closed form, refined by the paper's
   iteration (``"kronecker"``);
3. with ``robust=True`` and N >= 20, when the closed form's rotation misfits hold gross
   outliers or it fits poorly -> a consensus (least median of squares) over random subsets
   of 10 measurements, refined on the measurements it keeps (``"consensus"``);
4. N < 10, or the fit is still poor -> a multi-start of the paper's iteration from seeded
   random rotations (any rotation the guess gives is kept fixed as seed) on at most
   ``MULTISTART_MAX`` measurements, the lowest rotation cost wins and is refined on all
   (``"multistart"``).

Translations always come from the least squares of eq. (3) at the chosen rotations.
AX=XB and AX=YB use their closed forms (``"closed_form"``) unless a full guess is given,
with the same consensus (subsets of 3) when ``robust=True``.

The consensus is scale-free: a hypothesis is scored by the median of its per-measurement
rotation misfits over at most ``CONSENSUS_SCORE_SAMPLE`` measurements (50% breakdown), the
number of subsets adapts to the inlier fraction seen (99% confidence of one clean subset,
at most ``CONSENSUS_MAX_SUBSETS``), and the measurements kept are those whose misfit is
within the family-wise ``alpha`` threshold of the median-based scale.  Cost and memory are
bounded whatever N and the outlier fraction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from axbycz.engine.linear import (RotationSolution, axxb_closed_form, axxb_translation, axyb_closed_form,
                           axyb_translations, kronecker_rotations, paper_rotations,
                           paper_translations)
from axbycz.engine.mistakes import PlausibilityLimits
from axbycz.result import Initialization, InitializationDetails
from axbycz.engine.stats import chi2_isf, chi2_quantile

__all__ = ["Initialization", "initialize_axbycz", "initialize_axxb", "initialize_axyb",
           "rotation_rms_deg", "pose_from", "MULTISTART_MAX", "CONSENSUS_SCORE_SAMPLE",
           "CONSENSUS_MAX_SUBSETS"]

#: The multi-start runs on at most this many (evenly spaced) measurements, then refines on all.
MULTISTART_MAX = 200
#: Consensus hypotheses are scored on at most this many measurements.
CONSENSUS_SCORE_SAMPLE = 1000
#: At most this many random subsets are tried by the consensus.
CONSENSUS_MAX_SUBSETS = 400
#: Largest plausible rotation noise of a loop (rad) unless the caller says: the default
#: plausibility limits of a sensor (5 deg) and two arms (2 deg each), root-sum-square.
PLAUSIBLE_ROT_SIGMA = PlausibilityLimits().loop_rotation_sigma("ABC")


@dataclass
class _Rotations:
    """A candidate of the rotation unknowns with its algebraic cost (summed squared Frobenius
    misfit) and the paper iteration's count and convergence."""

    RX: np.ndarray
    RY: np.ndarray
    RZ: np.ndarray
    cost: float
    iterations: int = 0
    converged: bool = True

    @classmethod
    def of(cls, sol, j=None) -> "_Rotations":
        """From a paper_rotations solution (the ``j``-th of a batch when given)."""
        if j is None:
            return cls(sol.RX, sol.RY, sol.RZ, float(sol.cost), int(sol.iterations), bool(sol.converged))
        return cls(sol.RX[j], sol.RY[j], sol.RZ[j], float(sol.cost[j]), int(sol.iterations),
                   bool(sol.converged[j]))


@dataclass
class _Multistart:
    best: _Rotations
    other_minima: int
    seeds: int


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
    """k rotation matrices uniform on SO(3) (scipy's Rotation.random), (k, 3, 3)."""
    return Rotation.random(k, random_state=rng).as_matrix().reshape(k, 3, 3)


def initialize_axbycz(A: np.ndarray, B: np.ndarray, C: np.ndarray, guess: dict | None = None, *,
                      seeds: int = 48, seed: int = 0, poor_rotation_deg: float = 2.0,
                      max_iterations: int = 100, robust: bool = False,
                      alpha: float = 0.01, max_rot_sigma: float = PLAUSIBLE_ROT_SIGMA,
                      scale: bool = False, max_subsets: int = CONSENSUS_MAX_SUBSETS,
                      multistart_rounds: int = 3) -> Initialization:
    """Initial X, Y, Z for ``A_i X B_i = Y C_i Z`` from (N, 4, 4) arrays.

    guess: dict with any of "X", "Y", "Z" as gtsam.Pose3 (validated by the caller).
    seeds: number of multi-start seeds (drawn from ``numpy.random.default_rng(seed)``).
    robust: look for gross outliers and, if there are any, initialize by consensus.
    alpha: family-wise rate of the consensus' outlier screen; max_rot_sigma: the largest
    plausible rotation noise of the loop (rad); scale: B's translations are known up to a
    factor, solved for with the translations (``Initialization.scale``).  multistart_rounds:
    rounds of the multi-start (each doubling its starts) while the fit stays poor.
    """
    guess = guess or {}
    RA, tA = _rt(A)
    RB, tB = _rt(B)
    RC, tC = _rt(C)
    n = len(A)
    g = {k: v.rotation().matrix() for k, v in guess.items()}
    RY0 = g.get("Y")
    details = InitializationDetails()
    best: _Rotations | None = None
    if "X" in g and "Z" in g:
        method = "guess"
        best = _Rotations.of(paper_rotations(RA, RB, RC, g["X"], g["Z"], RY0, max_iterations=max_iterations))
    else:
        method = "kronecker"
        if n >= 10:
            try:
                RX, _, RZ, quality = kronecker_rotations(RA, RB, RC)
                details.kronecker_quality = quality
                best = _Rotations.of(paper_rotations(RA, RB, RC, g.get("X", RX), g.get("Z", RZ), RY0,
                                                     max_iterations=max_iterations))
            except np.linalg.LinAlgError as exc:
                details.kronecker_failed = str(exc)
    inliers = None
    if robust and n >= 2 * _AXBYCZ_SUBSET and method != "guess" and (
            best is None or rotation_rms_deg(best.cost, n) > poor_rotation_deg
            or _gross_misfits(_axbycz_misfit(RA, RB, RC, (best.RX, best.RY, best.RZ)), alpha).any()):
        found = _consensus_axbycz(RA, RB, RC, g, seed, alpha, max_iterations, max_rot_sigma, max_subsets)
        if found is not None:
            cand, inliers, details.consensus_subsets = found
            m = int(inliers.sum())
            if best is None or rotation_rms_deg(cand.cost, m) < rotation_rms_deg(best.cost, n):
                best, method = cand, "consensus"
            else:
                inliers = None
    if method != "guess" and method != "consensus" and (
            best is None or rotation_rms_deg(best.cost, n) > poor_rotation_deg):
        ms = _multistart(RA, RB, RC, g, seeds, seed, max_iterations, poor_rotation_deg, multistart_rounds)
        details.other_minima, details.seeds = ms.other_minima, ms.seeds
        if best is None or ms.best.cost < best.cost:
            best, method = ms.best, "multistart"
    assert best is not None            # the multi-start always gives a candidate
    details.converged = best.converged
    use = slice(None) if inliers is None else inliers
    sol = paper_translations(RA[use], tA[use], RB[use], tB[use], RC[use], tC[use], best.RX, best.RY,
                             scale=scale)
    tX, tY, tZ = sol[:3]
    est = {"X": pose_from(best.RX, tX), "Y": pose_from(best.RY, tY), "Z": pose_from(best.RZ, tZ)}
    m = n if inliers is None else int(inliers.sum())
    return Initialization(method, est, rotation_rms_deg(best.cost, m), best.iterations, details, inliers,
                          scale=sol[3] if scale else None)


_AXBYCZ_SUBSET = 10
_MED3 = chi2_quantile(0.5, 3)
#: The initializer screens for *gross* misfits only: this factor above the family-wise chi2_3
#: threshold (per-measurement misfits of a closed form under anisotropic noise are a mixture
#: of chi-squares, heavier-tailed than chi2_3; the fit's own flags come later).
SCREEN_MARGIN = 10.0


def _axbycz_misfit(RA, RB, RC, rotations) -> np.ndarray:
    """Per-measurement squared Frobenius rotation misfit ``|R_A R_X R_B - R_Y R_C R_Z|^2``."""
    RX, RY, RZ = rotations
    D = RA @ RX @ RB - RY @ RC @ RZ
    return np.einsum("nij,nij->n", D, D)


def _consensus(n: int, size: int, fit, misfit, rng: np.random.Generator, alpha: float,
               confidence: float = 0.99, max_rot_sigma: float = PLAUSIBLE_ROT_SIGMA,
               max_subsets: int = CONSENSUS_MAX_SUBSETS):
    """Least-median-of-squares consensus over random subsets of ``size`` measurements.

    fit(idx) -> hypothesis or None; misfit(hyp, idx) -> squared Frobenius rotation misfits
    (~ 2 sigma^2 chi2_3) of measurements idx; max_rot_sigma: the largest plausible rotation
    noise of the loop (rad).  Returns (hypothesis, inlier mask over all n, subsets tried) or None.
    """
    score_idx = np.arange(n) if n <= CONSENSUS_SCORE_SAMPLE else \
        np.sort(rng.choice(n, CONSENSUS_SCORE_SAMPLE, replace=False))
    h = (len(score_idx) + 1) // 2
    best = None
    needed, tried = max_subsets, 0
    while tried < min(needed, max_subsets):
        tried += 1
        hyp = fit(np.sort(rng.choice(n, size, replace=False)))
        if hyp is None:
            continue
        d = misfit(hyp, score_idx)
        score = float(np.partition(d, h - 1)[h - 1])
        if best is None or score < best[0]:
            best = (score, hyp)
            # inlier fraction seen by this hypothesis: misfits within both its own scale and
            # a plausible rotation noise (a garbage hypothesis must not claim every measurement)
            thr = min(score / _MED3 * chi2_quantile(0.99, 3), 2 * max_rot_sigma ** 2 * chi2_quantile(0.99, 3))
            w = float(np.mean(d <= thr))
            p_clean = w ** size
            needed = tried if p_clean >= 1 - 1e-12 else \
                int(math.ceil(math.log(1 - confidence) / math.log(1 - max(p_clean, 1e-12))))
    if best is None:
        return None
    d = misfit(best[1], np.arange(n))
    inliers = ~_gross_misfits(d, alpha)
    return best[1], inliers, tried


def _gross_misfits(d: np.ndarray, alpha: float) -> np.ndarray:
    """Gross misfits among squared rotation misfits d (~ 2 sigma^2 chi2_3 for inliers): above
    SCREEN_MARGIN times the family-wise ``alpha`` chi2_3 threshold of a scale taken from the
    smaller half (robust to up to 50% outliers: its median ~ the inliers' 25% quantile)."""
    n = len(d)
    low = np.sort(d)[: max((n + 1) // 2, 1)]
    scale = max(float(np.median(low)) / chi2_quantile(0.25, 3), 1e-300)
    return d > SCREEN_MARGIN * scale * chi2_isf(min(alpha / max(n, 1), 0.5), 3)


def _consensus_axbycz(RA, RB, RC, g: dict, seed: int, alpha: float, max_iterations: int,
                      max_rot_sigma: float, max_subsets: int = CONSENSUS_MAX_SUBSETS):
    rng = np.random.default_rng([seed, 1])
    n = len(RA)

    def fit(idx):
        try:
            RX, RY, RZ, _ = kronecker_rotations(RA[idx], RB[idx], RC[idx])
        except (np.linalg.LinAlgError, ValueError):
            return None
        return RX, RY, RZ

    def misfit(hyp, idx):
        return _axbycz_misfit(RA[idx], RB[idx], RC[idx], hyp)

    found = _consensus(n, _AXBYCZ_SUBSET, fit, misfit, rng, alpha, max_rot_sigma=max_rot_sigma,
                       max_subsets=max_subsets)
    if found is None:
        return None
    hyp, inliers, tried = found
    for _ in range(2):      # refine on the kept measurements, then screen again
        sol = paper_rotations(RA[inliers], RB[inliers], RC[inliers], g.get("X", hyp[0]),
                              g.get("Z", hyp[2]), hyp[1], max_iterations=max_iterations)
        hyp = (sol.RX, sol.RY, sol.RZ)
        inliers = ~_gross_misfits(_axbycz_misfit(RA, RB, RC, hyp), alpha)
    cost = float(np.sum(_axbycz_misfit(RA[inliers], RB[inliers], RC[inliers], hyp)))
    return _Rotations(sol.RX, sol.RY, sol.RZ, cost, int(sol.iterations), bool(sol.converged)), inliers, tried


def _multistart(RA, RB, RC, g: dict, seeds: int, seed: int, max_iterations: int,
                poor_rotation_deg: float, rounds: int = 3) -> _Multistart:
    """Paper's iteration from many seeded starts.

    Each round draws new starts (``seeds``, then twice, then four times as many), runs a few
    steps for all of them, takes the best few to convergence and stops once the best fit's
    rotation misfit is below ``poor_rotation_deg`` (the iteration's basin is small: with a
    single round of 48 starts about 2% of 5-measurement problems missed the global minimum).
    """
    rng = np.random.default_rng(seed)
    n_all = len(RA)
    full = (RA, RB, RC)
    if n_all > MULTISTART_MAX:
        pick = np.linspace(0, n_all - 1, MULTISTART_MAX).round().astype(int)
        RA, RB, RC = RA[pick], RB[pick], RC[pick]
    n = len(RA)
    best: RotationSolution | None = None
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
    assert best is not None             # rounds >= 1
    j = int(np.argmin(best.cost))
    # other minima (nearly) as good as the best: the data do not single out one solution
    near = best.cost <= best.cost[j] * 1.5 + 1e-20 * n
    dist = np.array([np.linalg.norm(best.RX[i] - best.RX[j]) + np.linalg.norm(best.RZ[i] - best.RZ[j])
                     for i in range(len(best.cost))])
    ambiguous = int(np.sum(near & (dist > 1e-3)))
    if n_all > n:       # refine the winner on every measurement
        sol = paper_rotations(*full, best.RX[j], best.RZ[j], best.RY[j], max_iterations=max_iterations)
        return _Multistart(_Rotations.of(sol), ambiguous, tried)
    return _Multistart(_Rotations.of(best, j), ambiguous, tried)


def initialize_axxb(A: np.ndarray, B: np.ndarray, guess: dict | None = None, *,
                    robust: bool = False, seed: int = 0, alpha: float = 0.01,
                    max_rot_sigma: float = PLAUSIBLE_ROT_SIGMA, scale: bool = False,
                    max_subsets: int = CONSENSUS_MAX_SUBSETS) -> Initialization:
    """Initial X for ``A_i X = X B_i`` (closed form, or the guess if it has X; consensus over
    subsets of 3 motions when ``robust`` and gross outliers are seen)."""
    RA, tA = _rt(A)
    RB, tB = _rt(B)
    inliers = None
    details = InitializationDetails()
    if guess and "X" in guess:
        RX = guess["X"].rotation().matrix()
        method = "guess"
    else:
        RX, _ = axxb_closed_form(RA, tA, RB, tB)
        method = "closed_form"
        misfit = lambda R, idx: np.einsum("nij,nij->n", *(2 * [RA[idx] @ R - R @ RB[idx]]))
        if robust and len(A) >= 2 * _PAIR_SUBSET and _gross_misfits(misfit(RX, slice(None)), alpha).any():
            fit = lambda idx: axxb_closed_form(RA[idx], tA[idx], RB[idx], tB[idx])[0]
            found = _consensus(len(A), _PAIR_SUBSET, fit, misfit, np.random.default_rng([seed, 1]), alpha,
                               max_rot_sigma=max_rot_sigma, max_subsets=max_subsets)
            if found is not None:
                _, inliers, details.consensus_subsets = found
                RX, _ = axxb_closed_form(RA[inliers], tA[inliers], RB[inliers], tB[inliers])
                method = "consensus"
    use = slice(None) if inliers is None else inliers
    s = None
    if scale:
        tX, s = axxb_translation(RA[use], tA[use], tB[use], RX, scale=True)
    else:
        tX = axxb_translation(RA[use], tA[use], tB[use], RX)
    cost = float(np.sum((RA[use] @ RX - RX @ RB[use]) ** 2))
    return Initialization(method, {"X": pose_from(RX, tX)},
                          rotation_rms_deg(cost, len(RA[use])), 0, details, inliers, scale=s)


_PAIR_SUBSET = 3


def initialize_axyb(A: np.ndarray, B: np.ndarray, guess: dict | None = None, *,
                    robust: bool = False, seed: int = 0, alpha: float = 0.01,
                    max_rot_sigma: float = PLAUSIBLE_ROT_SIGMA, scale: bool = False,
                    max_subsets: int = CONSENSUS_MAX_SUBSETS) -> Initialization:
    """Initial X, Y for ``A_i X = Y B_i`` (closed form; translations re-solved if guessed;
    consensus over subsets of 3 poses when ``robust`` and gross outliers are seen)."""
    RA, tA = _rt(A)
    RB, tB = _rt(B)
    RX, tX, RY, tY = axyb_closed_form(RA, tA, RB, tB)
    method = "closed_form"
    inliers = None
    details = InitializationDetails()
    if guess and "X" in guess and "Y" in guess:
        RX, RY = guess["X"].rotation().matrix(), guess["Y"].rotation().matrix()
        tX, tY = axyb_translations(RA, tA, tB, RY)
        method = "guess"
    else:
        misfit = lambda h, idx: np.einsum("nij,nij->n", *(2 * [RA[idx] @ h[0] - h[1] @ RB[idx]]))
        if robust and len(A) >= 2 * _PAIR_SUBSET and _gross_misfits(misfit((RX, RY), slice(None)), alpha).any():
            def fit(idx):
                rx, _, ry, _ = axyb_closed_form(RA[idx], tA[idx], RB[idx], tB[idx])
                return rx, ry
            found = _consensus(len(A), _PAIR_SUBSET, fit, misfit, np.random.default_rng([seed, 1]), alpha,
                               max_rot_sigma=max_rot_sigma, max_subsets=max_subsets)
            if found is not None:
                _, inliers, details.consensus_subsets = found
                RX, tX, RY, tY = axyb_closed_form(RA[inliers], tA[inliers], RB[inliers], tB[inliers])
                method = "consensus"
    use = slice(None) if inliers is None else inliers
    s = None
    if scale:       # the rotations stand; the translations are re-solved with the scale
        tX, tY, s = axyb_translations(RA[use], tA[use], tB[use], RY, scale=True)
    cost = float(np.sum((RA[use] @ RX - RY @ RB[use]) ** 2))
    return Initialization(method, {"X": pose_from(RX, tX), "Y": pose_from(RY, tY)},
                          rotation_rms_deg(cost, len(RA[use])), 0, details, inliers, scale=s)
