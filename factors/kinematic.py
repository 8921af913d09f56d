"""Loop factors whose arm poses come from joint variables through forward kinematics.

For the joint-space encoder model: the joint angles of a measurement are graph variables
(gtsam Vector values, radians) with a prior from the encoder reading, and the loop factor
evaluates the arm's forward kinematics inside the graph.  With ``A = fk(q)`` and the body
Jacobian ``J`` (``fk(q + dq) ~ fk(q) Exp(J dq)``), the chain rule gives
``de/dq = (de/dA) J``, where ``de/dA`` is the loop Jacobian of A taken as an unknown pose.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.loop import LoopModel

from axbycz.factors.per_frame import loop_error
from axbycz.factors.measurements import measurement_stack

__all__ = ["with_kinematic_poses", "kinematic_loop_factor"]

_DERIVED: dict = {}


def with_kinematic_poses(model: LoopModel, kinematic: Sequence[str]) -> LoopModel:
    """The same loop with the measured poses ``kinematic`` turned into unknown poses."""
    key = (model, tuple(kinematic))
    if key not in _DERIVED:
        bad = [k for k in kinematic if k not in model.measurements]
        if bad:
            raise ValueError(f"{model.name}: {bad} are not measured poses")
        _DERIVED[key] = LoopModel(
            name=f"{model.name} [{','.join(kinematic)} from joints]",
            unknowns=model.unknowns + tuple(kinematic),
            measurements=tuple(m for m in model.measurements if m not in kinematic),
            left=model.left, right=model.right)
    return _DERIVED[key]


def _right_jacobians(delta: np.ndarray) -> np.ndarray:
    """Block-diagonal ExpmapDerivative of each joint's placement error (6 per joint): an additive
    step d of the vector variable moves ``Exp(delta_j)`` by ``Exp(ExpmapDerivative(delta_j) d_j)``."""
    n = len(delta) // 6
    out = np.zeros((6 * n, 6 * n))
    for j in range(n):
        out[6 * j:6 * j + 6, 6 * j:6 * j + 6] = gtsam.Pose3.ExpmapDerivative(delta[6 * j:6 * j + 6])
    return out


def kinematic_loop_factor(model: LoopModel, keys: Sequence[int], arms: Mapping,
                          joint_keys: Mapping, measured: Mapping,
                          noise: gtsam.noiseModel.Base, placement_keys: Mapping | None = None) -> gtsam.CustomFactor:
    """Loop factor on the unknown pose ``keys`` and on joint-vector keys (and placement-error keys).

    Parameters
    ----------
    model : LoopModel
        E.g. AXBYCZ.
    keys : gtsam keys of the unknown poses, in ``model.unknowns`` order.
    arms : mapping measured name -> object with ``fk_and_jacobian(q)`` (e.g. axbycz.kinematics.Arm),
        and ``fk_jacobians(q, delta)`` for the arms in ``placement_keys``
    joint_keys : mapping measured name -> gtsam key of that arm's joint vector
    measured : mapping of the remaining measured names -> gtsam.Pose3
    noise : 6-dim noise model of the residual without the joint noise (that is in the priors)
    placement_keys : mapping measured name -> gtsam key of a vector variable of that arm's
        joint placement errors (6 per joint, [rot; trans] of ``M_j Exp(delta_j)``, radians and
        metres; the arm's kinematic errors, shared by every measurement); keys order: poses,
        joint vectors, then placement vectors
    """
    kin = tuple(arms)
    ext = with_kinematic_poses(model, kin)
    pose_keys = [int(k) for k in keys]
    qkeys = [int(joint_keys[name]) for name in kin]
    placement_keys = placement_keys or {}
    bad = [m for m in placement_keys if m not in kin]
    if bad:
        raise ValueError(f"placement_keys {bad} are not among the arms {list(kin)}")
    with_delta = [name for name in kin if name in placement_keys]
    dkeys = [int(placement_keys[name]) for name in with_delta]
    arm_list = [arms[name] for name in kin]
    stack = measurement_stack({m: [measured[m] if isinstance(measured[m], gtsam.Pose3) else gtsam.Pose3(measured[m])]
                               for m in ext.measurements})

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs = [values.atPose3(k) for k in pose_keys]
        Js, Ks = [], {}
        for name, arm, k in zip(kin, arm_list, qkeys):
            if name in placement_keys:
                delta = values.atVector(int(placement_keys[name]))
                T, J, K = arm.fk_jacobians(values.atVector(k), delta)
                Ks[name] = (K, delta)
            else:
                T, J = arm.fk_and_jacobian(values.atVector(k))
            xs.append(gtsam.Pose3(T))
            Js.append(J)
        if jacobians is None:
            return loop_error(ext, xs, {}, stack=stack)
        H: list = []
        e = loop_error(ext, xs, {}, H, stack=stack)
        n = len(pose_keys)
        for j in range(n):
            jacobians[j] = H[j]
        for i, J in enumerate(Js):
            jacobians[n + i] = H[n + i] @ J
        for i, name in enumerate(with_delta):
            K, delta = Ks[name]
            jacobians[n + len(Js) + i] = H[n + kin.index(name)] @ K @ _right_jacobians(delta)
        return e

    return gtsam.CustomFactor(noise, pose_keys + qkeys + dkeys, error)
