"""Serial arms over Pinocchio models: forward kinematics and body Jacobians of one end frame.

Poses are base->end 4x4 matrices (metres).  Jacobians are body (end-frame) Jacobians in
GTSAM's Pose3 tangent order (rotation first, then translation), so that
``fk(q + dq) ~ fk(q) Exp(J dq)``; Pinocchio's LOCAL Jacobian is (linear, angular) and is
reordered here, once, in :meth:`Arm.jacobian`.
"""
from __future__ import annotations

import importlib.metadata
import os
from functools import lru_cache

import gtsam
import numpy as np
import pinocchio as pin

__all__ = ["Arm", "PUMA560_DH", "dh_transform"]

#: Curated example-robot-data manipulators: name -> (URDF file name, flange frame).
ROBOT_DATA = {
    "ur3": ("ur3_robot.urdf", "tool0"),
    "ur5": ("ur5_robot.urdf", "tool0"),
    "ur10": ("ur10_robot.urdf", "tool0"),
    "ur3_limited": ("ur3_joint_limited_robot.urdf", "tool0"),
    "ur5_limited": ("ur5_joint_limited_robot.urdf", "tool0"),
    "ur10_limited": ("ur10_joint_limited_robot.urdf", "tool0"),
    "panda": ("panda.urdf", "panda_link8"),
    "xarm7": ("xarm7.urdf", "link_eef"),
    "z1": ("z1.urdf", "link06"),
}

#: Standard DH parameters of the PUMA 560 (Corke, Robotics, Vision and Control), metres/rad,
#: and its joint limits (degrees in the book).
PUMA560_DH = {
    "a": np.array([0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]),
    "d": np.array([0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0]),
    "alpha": np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]),
    "qlim": np.radians([[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100], [-266, 266]]),
}


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` (4x4)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


@lru_cache(maxsize=1)
def _robot_data_urdfs() -> dict:
    """URDF file name -> absolute path, inside the installed example-robot-data package."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return {}
    out: dict[str, str] = {}
    for f in dist.files or []:
        s = str(f)
        if s.endswith(".urdf") and "/urdf/" in s:
            out.setdefault(os.path.basename(s), str(dist.locate_file(f)))
    return out


class Arm:
    """A serial arm: a Pinocchio model reduced to the joints that move one end frame.

    Build with :meth:`from_urdf`, :meth:`from_robot_data` or :meth:`puma560`.

    Attributes
    ----------
    name : str
    frame : str
        Name of the end (flange) frame.
    dof : int
    limits : (dof, 2) array
        Lower and upper joint limits, radians (metres for prismatic joints).
    joint_names : list of str
    revolute : (dof,) bool array
        True for a revolute joint (radians), False for a prismatic one (metres).
    """

    def __init__(self, model: pin.Model, frame: str, name: str = "arm"):
        if not model.existFrame(frame):
            names = [f.name for f in model.frames]
            raise ValueError(f"{name}: no frame {frame!r}; frames are {names}")
        model = _reduce_to_chain(model, model.getFrameId(frame))
        if model.nq != model.nv:
            raise ValueError(f"{name}: joints with nq != nv (continuous or free joints) are not supported")
        self.model = model
        self.data = model.createData()
        self.name = name
        self.frame = frame
        self.frame_id = model.getFrameId(frame)
        self.dof = model.nq
        self.limits = np.stack([model.lowerPositionLimit, model.upperPositionLimit], axis=1).copy()
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        #: (dof,) bool: the joint turns (its reading in radians), else it slides (metres)
        self.revolute = np.array([model.joints[i].shortname().startswith("JointModelR")     # RX.., Revolute..
                                  for i in range(1, model.njoints)], dtype=bool)
        self.urdf: str | None = None        # the URDF it came from (collision geometry), if any
        self._scratch: tuple | None = None  # (model, data) with perturbed placements (fk_jacobians)

    def __repr__(self) -> str:
        return f"Arm({self.name!r}, frame={self.frame!r}, dof={self.dof})"

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_urdf(cls, path: str, frame: str | None = None, name: str | None = None) -> "Arm":
        """Arm of a URDF file; ``frame`` defaults to the last frame of the model."""
        if not os.path.isfile(path):
            raise FileNotFoundError(f"URDF file not found: {path}")
        try:
            model = pin.buildModelFromUrdf(path)
        except Exception as exc:  # Pinocchio raises plain RuntimeError/ValueError
            raise ValueError(f"{path}: not a valid URDF ({exc})") from None
        frame = frame or model.frames[len(model.frames) - 1].name
        arm = cls(model, frame, name or os.path.splitext(os.path.basename(path))[0])
        arm.urdf = path
        return arm

    @classmethod
    def from_robot_data(cls, name: str, frame: str | None = None) -> "Arm":
        """Arm of an example-robot-data manipulator by name (see :meth:`available`)."""
        if name not in ROBOT_DATA:
            raise ValueError(f"unknown robot {name!r}; available: {cls.available()}")
        file, default_frame = ROBOT_DATA[name]
        path = _robot_data_urdfs().get(file)
        if path is None:
            raise ValueError(f"robot {name!r}: {file} is not in the installed example-robot-data")
        return cls.from_urdf(path, frame or default_frame, name)

    @classmethod
    def puma560(cls) -> "Arm":
        """The PUMA 560 of the seed paper: exactly the standard DH product, no base or tool offset."""
        model = pin.Model()
        model.name = "puma560"
        parent = 0
        placement = pin.SE3.Identity()
        dh = PUMA560_DH
        for i in range(6):
            jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}",
                                 np.array([1e3]), np.array([1e3]),
                                 dh["qlim"][i, :1].copy(), dh["qlim"][i, 1:].copy())
            model.appendBodyToJoint(jid, pin.Inertia.Identity(), pin.SE3.Identity())
            link = dh_transform(0.0, dh["d"][i], dh["a"][i], dh["alpha"][i])
            placement = pin.SE3(link[:3, :3], link[:3, 3])
            parent = jid
        model.addFrame(pin.Frame("flange", parent, placement, pin.FrameType.OP_FRAME))
        return cls(model, "flange", "puma560")

    @staticmethod
    def available() -> list:
        """Names accepted by :meth:`from_robot_data` whose URDF is installed, plus 'puma560'."""
        urdfs = _robot_data_urdfs()
        return sorted(n for n, (f, _) in ROBOT_DATA.items() if f in urdfs) + ["puma560"]

    @classmethod
    def by_name(cls, spec: str) -> "Arm":
        """'puma560', an example-robot-data name, or a URDF path (optionally 'path.urdf:frame')."""
        if spec == "puma560":
            return cls.puma560()
        if spec in ROBOT_DATA:
            return cls.from_robot_data(spec)
        path, _, frame = spec.partition(".urdf:")
        if frame:
            return cls.from_urdf(path + ".urdf", frame)
        if spec.endswith(".urdf") or os.path.isfile(spec):
            return cls.from_urdf(spec)
        raise ValueError(f"unknown arm {spec!r}: give a URDF path or one of {cls.available()}")

    # ------------------------------------------------------------------ kinematics
    def _as_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape[-1] != self.dof or q.ndim > 2:
            raise ValueError(f"{self.name}: expected {self.dof} joint values per configuration, got shape {q.shape}")
        return q

    def fk(self, q) -> np.ndarray:
        """Base->end pose(s): (4, 4) for one configuration, (n, 4, 4) for an (n, dof) array."""
        q = self._as_q(q)
        if q.ndim == 1:
            return self._fk1(q)
        return np.stack([self._fk1(qi) for qi in q])

    def _fk1(self, q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].homogeneous.copy()

    def jacobian(self, q) -> np.ndarray:
        """(6, dof) body Jacobian, rows (rotation, translation): fk(q+dq) ~ fk(q) Exp(J dq).

        (n, 6, dof) for an (n, dof) array.
        """
        q = self._as_q(q)
        if q.ndim == 2:
            return np.stack([self.jacobian(qi) for qi in q])
        return self.fk_and_jacobian(q)[1]

    def fk_and_jacobian(self, q) -> tuple:
        """(pose (4, 4), body Jacobian (6, dof)) of one configuration, one kinematics pass."""
        q = self._as_q(q)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.getFrameJacobian(self.model, self.data, self.frame_id, pin.ReferenceFrame.LOCAL)
        return self.data.oMf[self.frame_id].homogeneous.copy(), np.vstack([J[3:], J[:3]])

    def placement_jacobian(self, q) -> np.ndarray:
        """(6, 6 dof) how the flange pose moves with errors of the joint placements (the fixed
        transforms between consecutive joints, where a real arm departs from its model).

        Column block j is joint j's placement perturbed on its right, ``M_j Exp(xi_j)`` with
        ``xi_j = [rot; trans]`` (GTSAM's Pose3 tangent): ``fk(q) ~ fk(q) Exp(K xi)`` to first
        order, ``K_j = Ad(R_j^-1)`` with R_j the pose of the flange in the perturbed placement's
        frame.  (n, 6, 6 dof) for an (n, dof) array.
        """
        q = self._as_q(q)
        if q.ndim == 2:
            return np.stack([self.placement_jacobian(qi) for qi in q])
        pin.framesForwardKinematics(self.model, self.data, q)
        return _placement_jacobian(self.model, self.data, self.frame_id, self.dof)

    def fk_jacobians(self, q, delta=None) -> tuple:
        """(pose (4, 4), body Jacobian (6, dof), placement Jacobian (6, 6 dof)) of one
        configuration of the arm whose joint placements are ``M_j Exp(delta_j)`` (``delta``:
        (6 dof,), blocks [rot; trans] per joint, GTSAM's tangent; None or zeros: the model).
        The placement Jacobian is taken on the right of the perturbed placements (as
        :meth:`placement_jacobian`); an additive step of ``delta_j`` moves them by
        ``Exp(ExpmapDerivative(delta_j) d)``."""
        q = self._as_q(q)
        model, data = self.model, self.data
        if delta is not None:
            delta = np.asarray(delta, dtype=float)
            if delta.shape != (6 * self.dof,):
                raise ValueError(f"{self.name}: expected {6 * self.dof} placement errors, got shape {delta.shape}")
            if np.any(delta):
                model, data = self._perturbed(delta)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, self.frame_id, pin.ReferenceFrame.LOCAL)
        K = _placement_jacobian(model, data, self.frame_id, self.dof)
        return data.oMf[self.frame_id].homogeneous.copy(), np.vstack([J[3:], J[:3]]), K

    def _perturbed(self, delta: np.ndarray) -> tuple:
        """(model, data) with the joint placements ``M_j Exp(delta_j)``: one scratch copy of the
        model per arm, its placements overwritten from the nominal ones at every call."""
        if self._scratch is None:
            scratch = pin.Model(self.model)
            self._scratch = (scratch, scratch.createData())
        model, data = self._scratch
        for j in range(1, self.model.njoints):
            E = gtsam.Pose3.Expmap(delta[6 * (j - 1):6 * j]).matrix()
            model.jointPlacements[j] = self.model.jointPlacements[j] * pin.SE3(E[:3, :3], E[:3, 3])
        return model, data

    def random_configurations(self, n: int, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """(n, dof) configurations uniform within the limits (shrunk by ``margin`` each side);
        unbounded or huge limits are clipped to [-pi, pi]."""
        lo = np.maximum(self.limits[:, 0], -np.pi) + margin
        hi = np.minimum(self.limits[:, 1], np.pi) - margin
        return rng.uniform(lo, hi, size=(n, self.dof))

    def within_limits(self, q, tol: float = 1e-9) -> np.ndarray:
        """Boolean mask (n,) or scalar: configuration within the joint limits."""
        q = self._as_q(q)
        return np.all((q >= self.limits[:, 0] - tol) & (q <= self.limits[:, 1] + tol), axis=-1)


def _placement_jacobian(model: pin.Model, data, frame_id: int, dof: int) -> np.ndarray:
    """Arm.placement_jacobian at the kinematics ``data`` holds (forward kinematics done)."""
    flange = data.oMf[frame_id]
    K = np.empty((6, 6 * dof))
    for j in range(1, model.njoints):
        P = data.oMi[model.parents[j]] * model.jointPlacements[j]
        R = P.inverse() * flange                 # flange in the perturbed placement's frame
        K[:, 6 * (j - 1):6 * j] = gtsam.Pose3(R.homogeneous).inverse().AdjointMap()
    return K


def _reduce_to_chain(model: pin.Model, frame_id: int) -> pin.Model:
    """Lock (at their neutral value) every joint that does not move the given frame."""
    support = set(model.supports[model.frames[frame_id].parentJoint])
    locked = [j for j in range(1, model.njoints) if j not in support]
    if not locked:
        return model
    return pin.buildReducedModel(model, locked, pin.neutral(model))
