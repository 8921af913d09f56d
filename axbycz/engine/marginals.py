"""Information and marginal covariances of the unknowns from a linearized graph (GTSAM's).

Blocks are in the caller's order of unknown names, each in GTSAM's Pose3 tangent
(rotation, translation; right perturbation at the estimate).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import gtsam
import numpy as np

__all__ = ["information", "joint_marginal_covariance"]


def _ordering(keys: Mapping, names: Sequence[str]) -> gtsam.Ordering:
    return gtsam.Ordering([int(keys[n]) for n in names])


def information(lin: gtsam.GaussianFactorGraph, keys: Mapping, names: Sequence[str]) -> tuple:
    """Gauss-Newton information matrix and vector of a linearized graph.

    Returns (Lambda, eta), blocks in ``names`` order, each block in Pose3 tangent order
    (rotation, translation); the Gauss-Newton step is ``Lambda^-1 eta``.
    """
    Lam, eta = lin.hessian(_ordering(keys, names))
    return np.asarray(Lam), np.asarray(eta).reshape(-1)


def joint_marginal_covariance(marginals: gtsam.Marginals, keys: Mapping, names: Sequence[str]) -> np.ndarray:
    """GTSAM joint marginal covariance of the named unknowns (blocks in ``names`` order, each
    of its variable's dimension: 6 for a Pose3, 1 for a scale).

    ``marginals``: gtsam.Marginals of the graph, e.g. ``gtsam.Marginals(linearized, values)``.
    """
    kv = gtsam.KeyVector()
    for n in names:
        kv.append(int(keys[n]))
    J = marginals.jointMarginalCovariance(kv)
    # assemble by blocks so the ordering is ours, whatever order GTSAM stores them in
    dims = [np.asarray(J.at(int(keys[n]), int(keys[n]))).shape[0] for n in names]
    off = np.concatenate([[0], np.cumsum(dims)])
    out = np.empty((off[-1], off[-1]))
    for a, na in enumerate(names):
        for b, nb in enumerate(names):
            out[off[a]:off[a + 1], off[b]:off[b + 1]] = J.at(int(keys[na]), int(keys[nb]))
    return 0.5 * (out + out.T)
