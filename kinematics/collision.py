"""Collision checks of arm configurations with the URDF's collision geometry (Pinocchio + coal).

Self-collision: every pair of an arm's collision objects, less the pairs its SRDF disables
(example-robot-data ships one per robot) or, without an SRDF, the pairs on the same or on
adjacent links (those touch by construction).  Arm-arm: every pair of one object of each arm,
arm 2's base placed at ``T_base1_base2`` in arm 1's base frame.  Arms built without a URDF
(the PUMA 560's DH table) have no geometry: :func:`collision_model` returns None for them.
"""
from __future__ import annotations

import glob
import os

import numpy as np
import pinocchio as pin

__all__ = ["CollisionModel", "collision_model", "arms_collide"]


class CollisionModel:
    """The collision geometry of an :class:`axbycz.kinematics.Arm` built from a URDF."""

    def __init__(self, arm):
        import coal  # noqa: F401
        self.arm = arm
        self.model = pin.buildModelFromUrdf(arm.urdf)
        share = arm.urdf.split(os.sep + "example-robot-data" + os.sep)[0]
        dirs = [share, os.path.dirname(os.path.dirname(arm.urdf))]
        self.geom = pin.buildGeomFromUrdf(self.model, arm.urdf, pin.GeometryType.COLLISION, package_dirs=dirs)
        self.geom.addAllCollisionPairs()
        srdf = self._srdf()
        if srdf:
            pin.removeCollisionPairs(self.model, self.geom, srdf)
        else:
            self._remove_adjacent()
        self.data = self.model.createData()
        self.gdata = pin.GeometryData(self.geom)
        # the arm's (reduced) joints in the full model's configuration vector
        self.index = [self.model.idx_qs[self.model.getJointId(n)] for n in arm.joint_names]
        self.q0 = pin.neutral(self.model)

    def _srdf(self) -> str | None:
        folder = os.path.join(os.path.dirname(os.path.dirname(self.arm.urdf)), "srdf")
        stem = os.path.splitext(os.path.basename(self.arm.urdf))[0]
        names = [stem, stem.replace("_robot", ""), self.arm.name]
        for name in names:
            path = os.path.join(folder, name + ".srdf")
            if os.path.isfile(path):
                return path
        found = sorted(glob.glob(os.path.join(folder, "*.srdf")))
        return found[0] if len(found) == 1 else None

    def _remove_adjacent(self) -> None:
        parents = self.model.parents
        for cp in list(self.geom.collisionPairs):
            a = self.geom.geometryObjects[cp.first].parentJoint
            b = self.geom.geometryObjects[cp.second].parentJoint
            if a == b or parents[a] == b or parents[b] == a:
                self.geom.removeCollisionPair(cp)

    def _q(self, q) -> np.ndarray:
        full = self.q0.copy()
        full[self.index] = np.asarray(q, dtype=float)
        return full

    def self_collision(self, q) -> bool:
        """The configuration q (the arm's joints, rad) puts two of its links in contact."""
        return bool(pin.computeCollisions(self.model, self.data, self.geom, self.gdata, self._q(q), True))

    def placements(self, q) -> list:
        """(coal geometry, 4x4 placement in the arm's base frame) of each collision object."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata, self._q(q))
        return [(o.geometry, self.gdata.oMg[k].homogeneous) for k, o in enumerate(self.geom.geometryObjects)]


def collision_model(arm) -> CollisionModel | None:
    """The arm's collision model, or None when it has no URDF geometry."""
    if getattr(arm, "urdf", None) is None:
        return None
    return CollisionModel(arm)


def arms_collide(m1: CollisionModel, q1, m2: CollisionModel, q2, T_base1_base2: np.ndarray) -> bool:
    """Any object of arm 1 at q1 touches any object of arm 2 at q2 (arm 2's base at T_base1_base2)."""
    import coal
    req, res = coal.CollisionRequest(), coal.CollisionResult()
    p1 = m1.placements(q1)
    p2 = [(g, T_base1_base2 @ M) for g, M in m2.placements(q2)]
    for g1, M1 in p1:
        t1 = coal.Transform3s(M1[:3, :3], M1[:3, 3])
        for g2, M2 in p2:
            res.clear()
            if coal.collide(g1, t1, g2, coal.Transform3s(M2[:3, :3], M2[:3, 3]), req, res):
                return True
    return False
