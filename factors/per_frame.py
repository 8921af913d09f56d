"""One measurement of a loop as a GTSAM factor on the caller's keys (a per-frame factor, e.g. in a
visual-odometry graph): its evaluator from GTSAM's Jacobians (axbycz.factors.chain), held in
the tests to the vectorized one (axbycz.factors.evaluation).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.chain import MeasurementChain
from axbycz.factors.description import FactorDescription, described
from axbycz.factors.measurements import MeasurementStack, as_pose3
from axbycz.factors.loop import SCALE, Loop, LoopModel, parameter_names
from axbycz.factors.evaluation import loop_residuals

__all__ = ["measurement_chain", "loop_factor", "loop_error"]


def measurement_chain(model: LoopModel, measured: Mapping, velocities: Mapping | None = None) -> MeasurementChain:
    """The one-measurement evaluator of ``model`` (axbycz.factors.chain) on the measured poses
    (name -> gtsam.Pose3 or 4x4) and, for shifted poses, their body velocities (name -> (6,))."""
    missing = [m for m in model.measurements if m not in measured]
    if missing:
        raise ValueError(f"{model.name}: missing measured poses {missing}")
    velocities = velocities or {}
    no_v = [m for m in model.shifted if m not in velocities]
    if no_v:
        raise ValueError(f"{model.name}: shifted poses {no_v} need their body velocities (velocities={{name: (6,) "
                         f"rotation then translation, per second}})")
    return MeasurementChain(model.structure, {m: as_pose3(measured[m]) for m in model.measurements},
                            len(model.unknowns), model.scaled, {m: velocities[m] for m in model.shifted})


def loop_factor(loop, keys, measured: Mapping, noise: gtsam.noiseModel.Base,
                velocities: Mapping | None = None) -> gtsam.CustomFactor:
    """A GTSAM factor of one measurement of a loop on the caller's keys.

    Parameters
    ----------
    loop : Loop or LoopModel
        ``Loop("A X B^-1 = Y C Z")``: each symbol is a graph variable (in ``keys``) or a
        measured pose (in ``measured``).  A LoopModel fixes which symbols are variables.
    keys : mapping symbol -> gtsam key of a Pose3 value, or (LoopModel) a sequence of keys
        in :func:`parameter_names` order; a loop with a scaled pose also needs the key of its
        scale (mapping key :data:`SCALE`, or after the poses in the sequence), a gtsam Vector
        of dim 1; a LoopModel with ``shifted`` poses the keys of their time shifts (``dt_A``,
        gtsam Vectors of dim 1, seconds) last
    measured : mapping symbol -> gtsam.Pose3 or 4x4 array (``T_a_b``, metres)
    noise : gtsam noise model of the 6-dim residual (rotation first): Gaussian, diagonal,
        isotropic or robust; e.g. ``gtsam.noiseModel.Gaussian.Covariance(residual_covariance(...))``
    velocities : mapping shifted pose -> (6,) body velocity (rotation rad/s, then translation
        m/s, GTSAM tangent order): a shifted pose is read at its stamp plus the shift ``d``,
        ``M Exp(-d v)``; required for every shifted pose, refused otherwise

    The factor's error is ``Log(R^-1 L)`` (:func:`loop_error`), its Jacobians analytic for
    every variable, inverses included, by the chain rule from GTSAM's compose / inverse /
    between / Logmap Jacobians (axbycz.factors.chain; held to :func:`loop_residuals` in the tests).
    """
    if isinstance(loop, Loop):
        if not isinstance(keys, Mapping):
            raise TypeError(f"loop {loop}: keys must map each variable symbol to a gtsam key")
        keys = dict(keys)
        scale_key = keys.pop(SCALE, None)
        if loop.scaled is not None and scale_key is None:
            raise ValueError(f"loop {loop}: {loop.scaled} is scaled: keys needs {SCALE!r} (a gtsam Vector of dimension 1)")
        if loop.scaled is None and scale_key is not None:
            raise ValueError(f"loop {loop}: a {SCALE!r} key needs Loop(..., scaled=...)")
        both = sorted(set(keys) & set(measured))
        if both:
            raise ValueError(f"loop {loop}: {both} are given both as variables (keys) and as measured")
        missing = [s for s in loop.symbols if s not in keys and s not in measured]
        extra = [s for s in list(keys) + list(measured) if s not in loop.symbols]
        if missing or extra:
            raise ValueError(f"loop {loop}: " + "; ".join(
                ([f"no key or measured pose for {missing}"] if missing else []) +
                ([f"{extra} are not symbols of the loop"] if extra else [])))
        model = loop.model(tuple(s for s in loop.symbols if s in keys))
        if scale_key is not None:
            keys[SCALE] = scale_key
    else:
        model = loop
    names = parameter_names(model)
    if isinstance(keys, Mapping):
        absent = [name for name in names if name not in keys]
        if absent:
            raise ValueError(f"{model.name}: keys has no key for {absent} (the factor's variables: {', '.join(names)})")
        key_list = [int(keys[name]) for name in names]
    else:
        key_list = [int(k) for k in keys]
    if len(key_list) != len(names):
        raise ValueError(f"{model.name}: expected {len(names)} keys ({', '.join(names)}), got {len(key_list)}")
    if noise.dim() != 6:
        raise ValueError(f"{model.name}: the noise model must be 6-dimensional, got {noise.dim()}")
    chain = measurement_chain(model, measured, velocities)
    n_pose = len(model.unknowns)
    scale_at = n_pose if model.scaled else None
    shift_at = [(m, n_pose + (1 if model.scaled else 0) + j) for j, m in enumerate(model.shifted)]
    pose_keys = key_list[:n_pose]

    def plain_error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        """The error of a loop with neither scale nor shifts (the per-call cost of most factors)."""
        xs = [values.atPose3(k) for k in pose_keys]
        if jacobians is None:
            return chain.residual(xs)[0]
        e, J = chain.residual(xs, jacobians=True)
        for j, Jj in enumerate(J):
            jacobians[j] = Jj
        return e

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs = [values.atPose3(k) for k in pose_keys]
        s = None if scale_at is None else float(values.atVector(key_list[scale_at])[0])
        sh = {m: float(values.atVector(key_list[j])[0]) for m, j in shift_at} if shift_at else None
        if jacobians is None:
            return chain.residual(xs, s, sh)[0]
        e, J = chain.residual(xs, s, sh, jacobians=True)
        for j, Jj in enumerate(J):
            jacobians[j] = Jj
        return e

    desc = FactorDescription("loop", model, tuple(key_list),
                             {m: as_pose3(measured[m]).matrix().reshape(1, 4, 4) for m in model.measurements}, noise,
                             {m: np.asarray((velocities or {})[m], dtype=float).reshape(1, 6) for m in model.shifted})
    plain = scale_at is None and not shift_at
    return gtsam.CustomFactor(noise, key_list, described(plain_error if plain else error, desc))


def loop_error(model: LoopModel, unknowns: Sequence, measured: Mapping, H: list | None = None,
               stack: MeasurementStack | None = None):
    """Residual ``Log(R^-1 L)`` of one measurement of ``model``.

    Parameters
    ----------
    model : LoopModel
    unknowns : sequence of gtsam.Pose3
        Values of the unknowns, in ``model.unknowns`` order.
    measured : mapping name -> gtsam.Pose3
        The measured poses of this measurement.
    H : list or None
        If a list, it is filled with one 6x6 Jacobian per unknown (right perturbation).
    stack : the measurement as a MeasurementStack of one, if the caller keeps it

    Returns
    -------
    numpy.ndarray, shape (6,)
        Residual, rotation (rad) first, then translation (m), in the loop's end frame.
    """
    if stack is not None:                         # the vectorized evaluator on the caller's stack
        if H is None:
            return loop_residuals(model, unknowns, stack)[0][0]
        e, J = loop_residuals(model, unknowns, stack, wrt=model.unknowns)
        H.clear()
        H.extend(np.array(J[name][0]) for name in model.unknowns)
        return e[0]
    chain = measurement_chain(model, measured)
    e, J = chain.residual(list(unknowns), jacobians=H is not None)
    if H is not None:
        H.clear()
        H.extend(J[:len(model.unknowns)])
    return e
