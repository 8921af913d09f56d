"""Planned captures moved off the candidate pool: a local search in joint space.

The pool is a finite sample of the configurations that may be captured, and for some unknowns
the best captures lie between its points: on the two-PUMA cell and the UR5 eye-in-hand cell
(criterion X) the pool's relaxation bound is 1.02x the rotation sigma of 30 random visible
captures, and moving each planned configuration in joint space takes 15 of them below that
(benchmarks/results_plan_cells.md).  Each pass proposes, for each capture in turn, random
moves of both configurations (Gaussian, a step shrinking from ``STEP_START`` to ``STEP_END`` rad
over the passes), keeps those the planner's rule allows (axbycz.planning.candidates.feasibility:
limits, visibility, collisions) and takes the one that improves the criterion most with the
other captures held (the Selector's Woodbury gains), if any does.

Part of the planner (axbycz.planning.planner: the method is in its docstring).
"""
from __future__ import annotations

import numpy as np

from axbycz.planning.design import Selector

__all__ = ["PASSES", "PROPOSALS", "STEP_START", "STEP_END", "refine_in_joint_space"]

#: Passes over the captures (each a sweep of every capture).
PASSES = 15
#: Random moves proposed per capture and pass.
PROPOSALS = 64
#: Standard deviation of a move's joint steps (rad) in the first and the last pass.
STEP_START, STEP_END = 0.3, 0.02


def refine_in_joint_space(sel: Selector, L: np.ndarray, q1: np.ndarray, q2: np.ndarray, check, jacobians,
                          rng: np.random.Generator, passes: int = PASSES, proposals: int = PROPOSALS) -> tuple:
    """(q1, q2, L, moved): the captures moved in joint space while that improves the criterion.

    Parameters
    ----------
    sel : Selector whose criterion, weights and prior (information of earlier measurements) are
        the plan's; its candidate Jacobians are not used
    L : (n, 6, p) whitened Jacobians of the n captures (planning.design.whitened_jacobians)
    q1, q2 : (n, dof1), (n, dof2) their configurations (rad; dof2 = 0 for AX=YB)
    check : ``(q1, q2) -> (poses, ok)``, axbycz.planning.candidates.feasibility
    jacobians : ``poses -> (k, 6, p)`` the whitened Jacobians of measured poses
    rng : the proposals' generator (the plan's seed: deterministic)

    Returns the moved configurations, their Jacobians and how many moves were taken.
    """
    q1, q2, L = q1.copy(), q2.copy(), L.copy()
    n = len(L)
    best = sel.score(sel.prior + np.einsum("nip,niq->pq", L, L))
    moved = 0
    for it in range(passes):
        step = STEP_START + (STEP_END - STEP_START) * it / max(passes - 1, 1)
        for k in range(n):
            c1 = q1[k] + rng.normal(scale=step, size=(proposals, q1.shape[1]))
            c2 = q2[k] + rng.normal(scale=step, size=(proposals, q2.shape[1]))
            poses, ok = check(c1, c2)
            if not ok.any():
                continue
            Lc = jacobians({m: T[ok] for m, T in poses.items()})
            rest = np.delete(L, k, axis=0)
            M_rest = sel.prior + np.einsum("nip,niq->pq", rest, rest)
            if sel.criterion == "D" or sel.full_rank(M_rest):
                scores = Selector(Lc, sel.prior, sel.criterion, sel.unknowns, sel.weights).gains(
                    M_rest, np.arange(len(Lc)))
            else:                       # the gains would be the log-determinant's: score each
                scores = np.array([sel.score(M_rest + Lj.T @ Lj) for Lj in Lc])
            j = int(np.argmin(scores))
            if scores[j] < best - 1e-9 * abs(best):
                idx = np.flatnonzero(ok)[j]
                q1[k], q2[k], L[k] = c1[idx], c2[idx], Lc[j]
                best = sel.score(sel.prior + np.einsum("nip,niq->pq", L, L))
                moved += 1
    return q1, q2, L, moved
