"""The joint stage: several measurement blocks on shared variables, as one problem description
(:class:`JointProblem`: named variables, measurement blocks, priors, the options) and its one
solve (:func:`solve_joint`: graph -> Levenberg-Marquardt -> information, degeneracy ->
marginals).

Where a calibration holds more than one set of measurements on shared unknowns, each set is
first run through the pipeline (:func:`axbycz.engine.solve`: noise, outliers, checks), then the
sets are refined jointly here: several placements, robots or tools (axbycz.engine.groups: one batch
loop factor per group on its keys) and joint readings as variables (axbycz.joints,
``mode="joint_space"``: a kinematic loop factor per reading, the joint angles and the arms'
placement errors as variables with priors).  A new kind of block is a :class:`Block` whose
``factors`` builds its GTSAM factors from the variables' keys.

Covariances are GTSAM's marginals: 6x6 per Pose3 in its tangent at the estimate (right
perturbation, rotation first), d x d per vector variable.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import gtsam
import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.errors import DegenerateDataError
from axbycz.factors.loop import SCALE, SHIFT
from axbycz.engine.marginals import information, joint_marginal_covariance
from axbycz.engine.observability import check_observability
from axbycz.engine.optimizer import optimize
from axbycz.engine.params import CalibrationParams

__all__ = ["Variable", "Block", "JointProblem", "JointSolution", "solve_joint"]


@dataclass(frozen=True)
class Variable:
    """A named variable of the joint problem: a gtsam.Pose3 or a vector (np.ndarray) at its
    initial value; ``prior``: the (d, d) covariance of a Gaussian prior at that value (vectors
    only: joint readings, placement errors), None for none."""

    name: str
    value: object
    prior: np.ndarray | None = None


@dataclass(frozen=True)
class Block:
    """A measurement block: ``factors(keys)`` returns its GTSAM factors on the variables'
    keys (``keys``: variable name -> gtsam key)."""

    name: str
    factors: Callable[[dict], list]


@dataclass
class JointProblem:
    """Several measurement blocks on shared variables.

    ``report``: the variables whose joint covariance is returned (in that order), and, with
    ``check_degeneracy``, whose information is checked for undetermined directions (every
    variable of the graph must then be among them, each a Pose3 or a scalar parameter: SCALE,
    a time shift); ``marginals``: further variables whose
    own marginal covariance is returned; ``params``: the options (``max_iterations``)."""

    problem: str
    variables: list
    blocks: list
    params: CalibrationParams
    report: tuple
    marginals: tuple = ()
    check_degeneracy: bool = True


@dataclass
class JointSolution:
    """The joint optimum: every variable's estimate (name -> gtsam.Pose3 or np.ndarray), the
    joint covariance of ``report`` (and its information when checked), the marginal covariance
    of each name in ``marginals``, and the optimizer's outcome."""

    estimates: dict
    joint_cov: np.ndarray
    information: np.ndarray | None
    condition: float
    marginal: dict = field(default_factory=dict)
    iterations: int = 0
    cost: float = float("nan")
    converged: bool = True


def _read(values: gtsam.Values, key: int, like) -> object:
    return values.atPose3(key) if isinstance(like, gtsam.Pose3) else np.asarray(values.atVector(key))


@blas_limited
def solve_joint(problem: JointProblem) -> JointSolution:
    """Optimize the blocks' factors and the priors over every variable (Levenberg-Marquardt
    from the initial values, at most ``params.max_iterations``), check the reported variables'
    information for undetermined directions (DegenerateDataError naming them) and return the
    estimates with GTSAM's marginal covariances."""
    names = [v.name for v in problem.variables]
    if len(set(names)) != len(names):
        raise ValueError(f"{problem.problem}: variable names repeat: {names}")
    like = {v.name: v.value for v in problem.variables}
    odd = [n for n in problem.report if not isinstance(like[n], gtsam.Pose3) and n != SCALE and not n.startswith(SHIFT)]
    if problem.check_degeneracy and odd:
        raise ValueError(f"{problem.problem}: the degeneracy check reads Pose3 unknowns and the scalar "
                         f"parameters ({SCALE}, time shifts), not {odd}; pass check_degeneracy=False")
    keys = {v.name: gtsam.symbol("j", k) for k, v in enumerate(problem.variables)}
    values = gtsam.Values()
    graph = gtsam.NonlinearFactorGraph()
    for v in problem.variables:
        if isinstance(v.value, gtsam.Pose3):
            values.insert(keys[v.name], v.value)
        else:
            values.insert(keys[v.name], np.asarray(v.value, dtype=float).reshape(-1))
        if v.prior is not None:
            graph.add(gtsam.PriorFactorVector(keys[v.name], np.asarray(v.value, dtype=float).reshape(-1),
                                              gtsam.noiseModel.Gaussian.Covariance(np.asarray(v.prior, dtype=float))))
    for block in problem.blocks:
        for factor in block.factors(keys):
            graph.add(factor)
    touched = set(graph.keys())
    untouched = [n for n in names if keys[n] not in touched]
    if untouched:
        raise DegenerateDataError(f"{problem.problem}: no measurement or prior involves {', '.join(untouched)}, so "
                                  f"nothing determines {'it' if len(untouched) == 1 else 'them'}", [])
    out = optimize(graph, values, max_iterations=problem.params.max_iterations)
    lin = graph.linearize(out.values)
    Lam, condition = None, float("nan")
    if problem.check_degeneracy:
        Lam, _ = information(lin, keys, problem.report)
        condition = check_observability(Lam, list(problem.report), problem.problem,
                                        max_sigma_rot=problem.params.max_sigma_rot,
                                        max_sigma_trans=problem.params.max_sigma_trans)
    marginals = gtsam.Marginals(lin, out.values)
    return JointSolution(
        estimates={n: _read(out.values, keys[n], like[n]) for n in names},
        joint_cov=joint_marginal_covariance(marginals, keys, problem.report), information=Lam,
        condition=condition, marginal={n: np.asarray(marginals.marginalCovariance(keys[n])) for n in problem.marginals},
        iterations=out.iterations, cost=out.error, converged=not out.hit_max_iterations)
