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


def kinematic_loop_factor(model: LoopModel, keys: Sequence[int], arms: Mapping,
                          joint_keys: Mapping, measured: Mapping,
                          noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """Loop factor on the unknown pose ``keys`` and on joint-vector keys.

    Parameters
    ----------
    model : LoopModel
        E.g. AXBYCZ.
    keys : gtsam keys of the unknown poses, in ``model.unknowns`` order.
    arms : mapping measured name -> object with ``fk_and_jacobian(q)`` (e.g. axbycz.kinematics.Arm)
    joint_keys : mapping measured name -> gtsam key of that arm's joint vector
    measured : mapping of the remaining measured names -> gtsam.Pose3
    noise : 6-dim noise model of the residual without the joint noise (that is in the priors)
    """
    kin = tuple(arms)
    ext = with_kinematic_poses(model, kin)
    pose_keys = [int(k) for k in keys]
    qkeys = [int(joint_keys[name]) for name in kin]
    arm_list = [arms[name] for name in kin]
    stack = measurement_stack({m: [measured[m] if isinstance(measured[m], gtsam.Pose3) else gtsam.Pose3(measured[m])]
                               for m in ext.measurements})

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs = [values.atPose3(k) for k in pose_keys]
        Js = []
        for arm, k in zip(arm_list, qkeys):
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
        return e

    return gtsam.CustomFactor(noise, pose_keys + qkeys, error)
