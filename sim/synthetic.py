"""Synthetic AXB=YCZ problems with random, well-spread motions (no arm model).

For studies on real arm kinematics see :mod:`axbycz.sim.scenario`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import uniform_direction

__all__ = ["Problem", "random_pose", "random_problem", "random_axxb_problem", "random_axyb_problem"]


@dataclass
class Problem:
    """True unknowns (4x4) and noise-free measurements ((N, 4, 4) arrays) of a loop problem."""

    truth: dict
    measurements: dict
    info: dict = field(default_factory=dict)

    def noisy(self, covariances: dict, rng: np.random.Generator) -> dict:
        """The measurements with Gaussian right-perturbation noise: name -> 6x6 covariance
        (GTSAM Pose3 tangent, rotation first); a name without one (or None) stays exact."""
        from axbycz.sim.noise import gaussian_noise
        return {k: (gaussian_noise(v, covariances[k], rng) if covariances.get(k) is not None else v)
                for k, v in self.measurements.items()}


def random_pose(rng: np.random.Generator, rot_scale: float = np.pi, trans_scale: float = 0.5) -> np.ndarray:
    """A random 4x4 pose: rotation uniform on SO(3) (rot_scale=pi) or of angle <= rot_scale,
    translation uniform in a cube of half-width trans_scale metres."""
    if rot_scale >= np.pi:
        R = Rotation.random(random_state=rng).as_matrix()
    else:
        axis = uniform_direction(3).rvs(random_state=rng)
        R = gtsam.Rot3.Expmap(axis * rng.uniform(0, rot_scale)).matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = rng.uniform(-trans_scale, trans_scale, 3)
    return T


def random_problem(n: int, rng: np.random.Generator, *, motion_scale: float = np.pi,
                   trans_scale: float = 0.5) -> Problem:
    """N noise-free measurements of ``A_i X B_i = Y C_i Z`` with random truth.

    A_i and C_i are random poses (rotations of angle up to ``motion_scale``); B_i closes the
    loop: ``B_i = X^-1 A_i^-1 Y C_i Z``.
    """
    X, Y, Z = (random_pose(rng, trans_scale=trans_scale) for _ in range(3))
    A = np.stack([random_pose(rng, motion_scale, trans_scale) for _ in range(n)])
    C = np.stack([random_pose(rng, motion_scale, trans_scale) for _ in range(n)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    return Problem(truth={"X": X, "Y": Y, "Z": Z}, measurements={"A": A, "B": B, "C": C})


def random_axxb_problem(n: int, rng: np.random.Generator, *, motion_scale: float = np.pi) -> Problem:
    """N noise-free relative motions of ``A_i X = X B_i``: ``B_i = X^-1 A_i X``."""
    X = random_pose(rng)
    A = np.stack([random_pose(rng, motion_scale) for _ in range(n)])
    B = np.linalg.inv(X) @ A @ X
    return Problem(truth={"X": X}, measurements={"A": A, "B": B})


def random_axyb_problem(n: int, rng: np.random.Generator, *, motion_scale: float = np.pi) -> Problem:
    """N noise-free absolute poses of ``A_i X = Y B_i``: ``B_i = Y^-1 A_i X``."""
    X, Y = random_pose(rng), random_pose(rng)
    A = np.stack([random_pose(rng, motion_scale) for _ in range(n)])
    B = np.linalg.inv(Y) @ A @ X
    return Problem(truth={"X": X, "Y": Y}, measurements={"A": A, "B": B})
