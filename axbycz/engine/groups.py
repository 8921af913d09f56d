"""Several placements, robots or tools in one calibration: shared and per-group unknowns.

* ``placement=labels``: robot 2's base moved between captures: one Y per label, X and Z shared;
* ``robot=labels``: several robots work with robot 1's sensor: one Y and one Z per label, X shared;
* ``tool=labels``: one Z per label, X and Y shared.

Each group is first calibrated on its own (:func:`axbycz.calibrate`: initialization, noise
estimation, outlier flags, refusals), then the engine's joint stage (axbycz.engine.solve_joint)
refines every unknown at once: a block per group, its batch loop factor on the keys of its
unknowns (``X``, ``Y[label]``, ``Z[label]``),
weighted by that group's residual covariances, started from the group estimates (a shared
unknown from the largest group); with ``scale="estimate"`` the sensor's scale is one more
shared variable (last in the joint covariance).  Estimates are keyed ``"Y[label]"`` / ``"Z[label]"``; the
joint covariance is ordered as ``r.unknowns``: X, the other shared unknown (Y or Z, if any), then
each group's unknowns in the order the labels first appear; degeneracy is checked for every unknown on the joint information.  Covariances are 6x6
in GTSAM's Pose3 tangent at the estimate (right perturbation, rotation first).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.engine import Block, JointProblem, Variable, calibrate_axbycz, resolve_params, scaled_model, solve_joint
from axbycz.engine.params import refuse_constraints
from axbycz.errors import DegenerateDataError
from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.batch import whitened_batch_factor
from axbycz.factors.loop import SCALE, parameter_names
from axbycz.factors.measurements import measurement_stack
from axbycz.engine.residuals import residual_vectors
from axbycz.result import CalibrationResult, Residuals
from axbycz.engine.validation import as_pose_array, check_same_length

__all__ = ["calibrate_groups", "GROUPINGS"]

#: grouping -> the unknowns that get one value per label
GROUPINGS = {"placement": ("Y",), "robot": ("Y", "Z"), "tool": ("Z",)}


def _key_name(name: str, label, grouped: tuple) -> str:
    return f"{name}[{label}]" if name in grouped else name


@blas_limited
def calibrate_groups(A, B, C, *, placement=None, robot=None, tool=None, **kwargs) -> CalibrationResult:
    """AXB=YCZ with per-group unknowns: exactly one of ``placement``, ``robot``, ``tool`` is a
    sequence of N labels (one per measurement); kwargs as :func:`axbycz.calibrate` (per group).
    """
    given = {k: v for k, v in (("placement", placement), ("robot", robot), ("tool", tool)) if v is not None}
    if len(given) != 1:
        raise ValueError("give exactly one of placement=, robot=, tool= (a label per measurement)")
    (grouping, labels), = given.items()
    if kwargs.get("method") == "fixed":
        raise ValueError(f"method='fixed' holds one set of unknowns at the guess; with {grouping}= groups it is not "
                         f"supported: evaluate each group's records on their own")
    if kwargs.get("method") == "linear":
        raise ValueError(f"method='linear' solves one set of unknowns in closed form; with {grouping}= groups the "
                         f"shared unknowns are estimated jointly by maximum likelihood (method='mle'), or calibrate "
                         f"each group's records on their own")
    grouped = GROUPINGS[grouping]
    options = {k: v for k, v in kwargs.items() if k not in ("cov_A", "cov_B", "cov_C", "guess", "robust", "method",
                                                           "params", "scale")}
    params = resolve_params(kwargs.get("params"), options)
    refuse_constraints(params, "several placements, robots or tools")
    A, B, C = as_pose_array(A, "A"), as_pose_array(B, "B"), as_pose_array(C, "C")
    n = check_same_length(A=A, B=B, C=C)
    labels = np.asarray(labels)
    if labels.shape != (n,):
        raise ValueError(f"{grouping}: expected {n} labels (one per measurement), got shape {labels.shape}")
    groups = list(dict.fromkeys(labels.tolist()))
    idx = {g: np.flatnonzero(labels == g) for g in groups}
    per = {}
    for g in groups:
        try:
            per[g] = calibrate_axbycz(A[idx[g]], B[idx[g]], C[idx[g]], **kwargs)
        except DegenerateDataError as exc:
            raise DegenerateDataError(f"{grouping} {g!r} ({len(idx[g])} measurements): {exc}", exc.directions) from None
    if len(groups) == 1:
        return _single_group(per[groups[0]], grouping, groups[0], grouped, n)
    biggest = max(groups, key=lambda g: len(idx[g]))
    names = ["X"] + (["Y"] if "Y" not in grouped else []) + (["Z"] if "Z" not in grouped else [])
    names += [_key_name(u, g, grouped) for g in groups for u in ("Y", "Z") if u in grouped]
    # a sensor scale is one more shared variable (the sensor is robot 1's in every grouping)
    model = scaled_model(AXBYCZ) if kwargs.get("scale") is not None else AXBYCZ
    params_all = names + ([SCALE] if model.scaled else [])
    variables = []
    for name in names:
        base, _, rest = name.partition("[")
        source = per[biggest] if not rest else per[_label(rest, groups)]
        variables.append(Variable(name, source.estimates[base]))
    if model.scaled:
        s0 = per[biggest].scale
        variables.append(Variable(SCALE, np.array([1.0 if s0 is None else float(s0)])))
    used_all = np.zeros(n, dtype=bool)
    covs_all = np.zeros((n, 6, 6))
    blocks = []
    for g in groups:
        r = per[g]
        use = r.diagnostics.used if r.diagnostics.used is not None else np.ones(len(idx[g]), dtype=bool)
        use = use & ~np.isin(np.arange(len(idx[g])), r.outliers)
        assert r.residuals.covariances is not None
        sel = idx[g][use]
        used_all[sel] = True
        covs_all[idx[g]] = r.residuals.covariances
        on = [p if p == SCALE else _key_name(p, g, grouped) for p in parameter_names(model)]
        blocks.append(Block(f"{grouping} {g!r}", _group_factors(model, on, measurement_stack(
            {"A": A[sel], "B": B[sel], "C": C[sel]}), r.residuals.covariances[use])))
    sol = solve_joint(JointProblem("AXB=YCZ", variables, blocks, params, tuple(params_all)))
    joint, Lam, condition = sol.joint_cov, sol.information, sol.condition
    est = {name: sol.estimates[name] for name in names}
    scale = float(sol.estimates[SCALE][0]) if model.scaled else None
    vectors = np.zeros((n, 6))
    for g in groups:
        e: dict = {u: est[_key_name(u, g, grouped)] for u in AXBYCZ.unknowns}
        if scale is not None:
            e[SCALE] = scale
        vectors[idx[g]] = residual_vectors(model, e, measurement_stack({"A": A[idx[g]], "B": B[idx[g]],
                                                                        "C": C[idx[g]]}))
    outliers = np.sort(np.concatenate([idx[g][per[g].outliers] for g in groups]).astype(int))
    warnings = [f"{grouping} {g!r}: {w}" for g in groups for w in per[g].warnings]
    notes = [f"{grouping} {g!r}: {w}" for g in groups for w in per[g].notes]
    notes.append(f"noise estimated (or given) per {grouping}; the report shows {biggest!r}'s")
    if not sol.converged:
        warnings.append("the joint refinement did not converge")
    ref = per[biggest]
    diagnostics = dataclasses.replace(ref.diagnostics, used=used_all, warnings=warnings, notes=notes, condition=condition,
                                      model_covariance=joint, sandwich_covariance=None)
    return dataclasses.replace(
        ref, unknowns=tuple(names), estimates=est, joint_cov=joint, scale=scale,
        residuals=Residuals.from_vectors(vectors, covs_all), outliers=outliers,
        iterations=sol.iterations, cost=sol.cost, converged=all(per[g].converged for g in groups)
        and sol.converged, information=Lam, diagnostics=diagnostics,
        groups={"grouping": grouping, "labels": [str(g) for g in groups],
                "measurements": {str(g): int(len(idx[g])) for g in groups}})


def _group_factors(model, on: list, stack, covs: np.ndarray):
    """A group's block: its batch loop factor on the keys of the variables ``on`` (the model's
    parameters as that group names them), weighted by its residual covariances."""
    return lambda keys: [whitened_batch_factor(model, [keys[name] for name in on], stack, covs)]


def _single_group(r: CalibrationResult, grouping: str, label, grouped: tuple, n: int) -> CalibrationResult:
    """One label (e.g. a fleet's file of a single placement): calibrate()'s result as it is, its
    grouped unknowns keyed by the label as in every grouped result (the covariance's blocks in
    the same order)."""
    rename = {u: _key_name(u, label, grouped) for u in r.unknowns}
    return dataclasses.replace(
        r, unknowns=tuple(rename[u] for u in r.unknowns),
        estimates={rename.get(k, k): v for k, v in r.estimates.items()},
        diagnostics=r.diagnostics.with_notes([f"one {grouping} ({label!r}): calibrate()'s result, "
                                              f"{', '.join(grouped)} keyed by the label"]),
        groups={"grouping": grouping, "labels": [str(label)], "measurements": {str(label): int(n)}})


def _label(rest: str, groups: list):
    text = rest[:-1]
    for g in groups:
        if str(g) == text:
            return g
    raise KeyError(text)
