"""Two arms on bases related by Y, a sensor X on arm 1's flange, a tool Z on arm 2's flange.

Measurements are sampled from in-limit joint configurations: ``A_i = fk1(q1_i)``,
``C_i = fk2(q2_i)`` and ``B_i = X^-1 A_i^-1 Y C_i Z`` closes the loop (noise-free).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from axbycz.kinematics import Arm

__all__ = ["Scenario", "JointData", "default_scenario", "motion_spread_deg"]


def _pose(rotvec, t) -> np.ndarray:
    return gtsam.Pose3(gtsam.Rot3.Expmap(np.asarray(rotvec, dtype=float)), np.asarray(t, dtype=float)).matrix()


@dataclass
class JointData:
    """Noise-free synchronized measurements: joint readings and the poses they give."""

    q1: np.ndarray
    q2: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray


@dataclass
class Scenario:
    """Arms and true unknowns (4x4, metres) of an AXB=YCZ cell."""

    arm1: Arm
    arm2: Arm
    X: np.ndarray
    Y: np.ndarray
    Z: np.ndarray

    @property
    def truth(self) -> dict:
        return {"X": self.X, "Y": self.Y, "Z": self.Z}

    def loop_b(self, A: np.ndarray, C: np.ndarray) -> np.ndarray:
        """Sensor->tool poses closing the loop for flange poses A, C (n, 4, 4)."""
        return np.linalg.inv(self.X) @ np.linalg.inv(A) @ self.Y @ C @ self.Z

    def sample(self, n: int, rng: np.random.Generator, *, min_spread_deg: float = 30.0,
               margin: float = 0.05, max_tries: int = 20) -> JointData:
        """N measurements from configurations uniform within the joint limits (``margin`` rad
        inside).  Redrawn until the relative motions of each arm span rotation axes at least
        ``min_spread_deg`` apart (the paper's non-parallel-axes condition)."""
        for _ in range(max_tries):
            q1 = self.arm1.random_configurations(n, rng, margin)
            q2 = self.arm2.random_configurations(n, rng, margin)
            A, C = self.arm1.fk(q1), self.arm2.fk(q2)
            if n < 3 or min(motion_spread_deg(A), motion_spread_deg(C)) >= min_spread_deg:
                return JointData(q1, q2, A, self.loop_b(A, C), C)
        raise RuntimeError(f"could not draw {n} well-spread configurations in {max_tries} tries")

    def sample_fixed(self, n: int, rng: np.random.Generator, moving: str, margin: float = 0.05) -> JointData:
        """Measurements where only arm ``moving`` ("arm1" or "arm2") moves; the other holds one
        random configuration (the data protocol of the non-simultaneous methods)."""
        q1 = self.arm1.random_configurations(n if moving == "arm1" else 1, rng, margin)
        q2 = self.arm2.random_configurations(n if moving == "arm2" else 1, rng, margin)
        q1 = np.broadcast_to(q1, (n, self.arm1.dof)).copy()
        q2 = np.broadcast_to(q2, (n, self.arm2.dof)).copy()
        A, C = self.arm1.fk(q1), self.arm2.fk(q2)
        return JointData(q1, q2, A, self.loop_b(A, C), C)


def motion_spread_deg(T: np.ndarray, max_motions: int = 12) -> float:
    """Largest angle (deg, folded to [0, 90]) between rotation axes of relative motions
    ``T_0^-1 T_i`` (the first ``max_motions`` of them): 0 when they rotate about parallel axes."""
    axes = []
    for Ti in T[1:max_motions + 1]:
        w = gtsam.Rot3.Logmap(gtsam.Rot3(T[0, :3, :3].T @ Ti[:3, :3]))
        if np.linalg.norm(w) > 1e-3:
            axes.append(w / np.linalg.norm(w))
    if len(axes) < 2:
        return 0.0
    ax = np.array(axes)
    c = np.abs(ax @ ax.T)
    return float(np.degrees(np.arccos(np.clip(c.min(), 0.0, 1.0))))


def default_scenario(arm1: str | Arm = "puma560", arm2: str | Arm = "puma560") -> Scenario:
    """The bundled default cell: two arms 1.6 m apart facing each other, a sensor 12 cm off
    arm 1's flange and a tool 15 cm off arm 2's flange (fixed values, not random)."""
    a1 = arm1 if isinstance(arm1, Arm) else Arm.by_name(arm1)
    a2 = arm2 if isinstance(arm2, Arm) else Arm.by_name(arm2)
    X = _pose([0.3, -0.2, 0.5], [0.05, -0.03, 0.12])
    Y = _pose([0.0, 0.1, np.pi - 0.2], [1.6, 0.3, 0.05])
    Z = _pose([-0.4, 0.25, 0.1], [-0.02, 0.04, 0.15])
    return Scenario(a1, a2, X, Y, Z)
