"""Measured poses as data: gtsam.Pose3 conversion and the stack of N measurements of a loop.

A leaf module (numpy, GTSAM and factors.lie; scipy's batched rotation exponential for moved stacks): the
factors, the noise model and the validation of user input all share these types without
importing each other.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import gtsam
import numpy as np

from axbycz.factors.lie import hat

__all__ = ["pose3_list", "as_pose3", "MeasurementStack", "measurement_stack", "batch_adjoints", "rigid_inverses",
           "right_perturbed"]


def pose3_list(matrices) -> list:
    """(N, 4, 4) rigid transforms -> list of gtsam.Pose3.

    Built as ``Pose3(Rot3(r11, ..., r33), t)``: pybind's 4x4 array conversion costs more
    than the pose itself, and this overload takes plain floats.
    """
    matrices = np.asarray(matrices, dtype=float).reshape(-1, 4, 4)
    rows = matrices[:, :3, :3].reshape(-1, 9).tolist()
    t = np.ascontiguousarray(matrices[:, :3, 3])
    return [gtsam.Pose3(gtsam.Rot3(*r), ti) for r, ti in zip(rows, t)]


def as_pose3(T) -> gtsam.Pose3:
    """A gtsam.Pose3 as it is, or a 4x4 rigid transform (metres) as a gtsam.Pose3."""
    if isinstance(T, gtsam.Pose3):
        return T
    return gtsam.Pose3(np.asarray(T, dtype=float))


def batch_adjoints(T: np.ndarray) -> np.ndarray:
    """(N, 6, 6) adjoints of poses T (N, 4, 4) in GTSAM's Pose3 tangent (rotation first):
    ``[[R, 0], [t^ R, R]]``, as ``gtsam.Pose3.AdjointMap`` (batched numpy, no per-pose call)."""
    T = np.asarray(T, dtype=float)
    R, t = T[:, :3, :3], T[:, :3, 3]
    out = np.zeros((len(T), 6, 6))
    out[:, :3, :3] = R
    out[:, 3:, 3:] = R
    out[:, 3:, :3] = hat(t) @ R
    return out


def right_perturbed(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Poses T (N, 4, 4) moved by xi (N, 6) = [w; v] (rad, m) in their own frame, to first
    order the right perturbation ``T Exp(xi)`` of GTSAM's tangent: ``T [Exp(w), v]`` (scipy's
    batched rotation-vector exponential; equal to GTSAM's Expmap to second order in xi)."""
    from scipy.spatial.transform import Rotation

    E = np.tile(np.eye(4), (len(T), 1, 1))
    E[:, :3, :3] = Rotation.from_rotvec(xi[:, :3]).as_matrix()
    E[:, :3, 3] = xi[:, 3:]
    return np.asarray(T, dtype=float) @ E


@dataclass(frozen=True)
class MeasurementStack:
    """The measured poses of N measurements of a loop model, with what evaluation reuses.

    Attributes (each a dict: measured name -> array over the N measurements)
    ----------
    matrices : (N, 4, 4) poses T_i
    inverses : (N, 4, 4) T_i^-1
    inv_adjoints : (N, 6, 6) Ad(T_i^-1) (GTSAM Pose3 tangent, rotation first)
    adjoints : (N, 6, 6) Ad(T_i)
    velocities : (N, 6) body velocity of a pose read from a stream at an adjustable time
        (GTSAM tangent order, per second; only the poses of a loop's ``shifted`` names)
    memo : the last shift factors computed per name (:meth:`shift_factors`)
    """

    n: int
    matrices: dict
    inverses: dict
    inv_adjoints: dict
    adjoints: dict
    velocities: dict = field(default_factory=dict)
    memo: dict = field(default_factory=dict, repr=False, compare=False)

    def measurement(self, i: int) -> dict:
        """Measurement i as a dict name -> gtsam.Pose3 (the per-measurement factor's input)."""
        return {m: gtsam.Pose3(T[i]) for m, T in self.matrices.items()}

    def subset(self, index) -> "MeasurementStack":
        """The measurements selected by ``index`` (integer indices or a boolean mask)."""
        idx = np.arange(self.n)[index]
        pick = lambda d: {m: a[idx] for m, a in d.items()}
        return MeasurementStack(len(idx), pick(self.matrices), pick(self.inverses),
                                pick(self.inv_adjoints), pick(self.adjoints), pick(self.velocities))

    def shift_factors(self, name: str, d: float) -> tuple:
        """(matrices, inverses, Ad, Ad of inverses), each (N, ...), of ``E_i = Exp(-d v_i)``:
        a pose read ``d`` seconds later through its body velocities ``v_i`` is ``T_i E_i``
        (GTSAM's Expmap and AdjointMap).  The last ``d`` asked per name is kept: an optimizer
        evaluates a cost and then linearizes at the same values."""
        hit = self.memo.get(name)
        if hit is not None and hit[0] == d:
            return hit[1]
        E = [gtsam.Pose3.Expmap(-d * v) for v in self.velocities[name]]
        mats, ads = np.array([e.matrix() for e in E]), np.array([e.AdjointMap() for e in E])
        # E_i^-1 = Exp(d v_i) and Ad(E_i^-1) = Ad(E_i)^-1: inverted in one batch (an optimizer
        # asks a new d at every trial step, so GTSAM's per-pose calls are the cost)
        out = (mats, np.linalg.inv(mats), ads, np.linalg.inv(ads))
        for a in out:
            a.setflags(write=False)                             # shared by the calls that hit
        self.memo[name] = (d, out)
        return out

    def replaced(self, name: str, matrices: np.ndarray) -> "MeasurementStack":
        """The same measurements with pose ``name`` replaced by ``matrices`` (N, 4, 4): its
        inverses and adjoints in batched numpy (for many evaluations at moved poses)."""
        inv = rigid_inverses(np.asarray(matrices, dtype=float))
        put = lambda d, a: {**d, name: a}
        return MeasurementStack(self.n, put(self.matrices, matrices), put(self.inverses, inv),
                                put(self.inv_adjoints, batch_adjoints(inv)),
                                put(self.adjoints, batch_adjoints(matrices)), self.velocities)

    def with_velocities(self, velocities: Mapping) -> "MeasurementStack":
        """The same measurements with body velocities (name -> (N, 6)) of shifted poses."""
        v = {k: np.asarray(a, dtype=float).reshape(self.n, 6) for k, a in velocities.items()}
        return MeasurementStack(self.n, self.matrices, self.inverses, self.inv_adjoints, self.adjoints, v)


def rigid_inverses(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) inverses of rigid transforms, ``[R^T, -R^T t]`` (batched numpy)."""
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[:, :3, :3], 1, 2)
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def measurement_stack(measured: Mapping) -> MeasurementStack:
    """Stack measured poses: name -> (N, 4, 4) array or sequence of gtsam.Pose3 / 4x4 arrays.

    Inverses and adjoints are computed once here, in batched numpy (:func:`rigid_inverses`,
    :func:`batch_adjoints`: GTSAM's ``inverse`` and ``AdjointMap`` over the stack).
    """
    mats, invs, ads_inv, ads = {}, {}, {}, {}
    n = None
    for name, poses in measured.items():
        if not isinstance(poses, np.ndarray):
            poses = [p.matrix() if isinstance(p, gtsam.Pose3) else p for p in poses]
        T = np.array(poses, dtype=float).reshape(-1, 4, 4)
        if n is not None and len(T) != n:
            raise ValueError(f"measured pose {name!r} has {len(T)} entries, expected {n}")
        n = len(T)
        mats[name], invs[name] = T, rigid_inverses(T)
        ads[name], ads_inv[name] = batch_adjoints(T), batch_adjoints(invs[name])
    return MeasurementStack(0 if n is None else n, mats, invs, ads_inv, ads)
