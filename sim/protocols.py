"""Capture protocols of real dual-arm data sets (no arm model): one arm holds a pose while the
other moves, trial after trial.

A real dual-arm set is taken in trials (about six of about 50 captures): in each, one arm holds
a fixed pose while the other moves about a working pose within the sensor's view (rotations of
a few tens of degrees, translations of a few centimetres); the arm held still alternates from
trial to trial.  Every unknown is determined, but the information is spread unlike random
motions of both arms: the checks must accept it (see ../shared/NOTES.md, fact 1).
"""
from __future__ import annotations

import gtsam
import numpy as np
from scipy.stats import uniform_direction

from axbycz.sim.synthetic import Problem, random_pose

__all__ = ["one_arm_still", "eye_in_hand"]


def _near(rng: np.random.Generator, rot_deg: float, trans_m: float) -> np.ndarray:
    """A pose of rotation angle uniform in [0, rot_deg] about a random axis, translation
    uniform in a cube of half-width trans_m (metres)."""
    axis = uniform_direction(3).rvs(random_state=rng)
    R = gtsam.Rot3.Expmap(axis * np.radians(rot_deg) * rng.uniform(0, 1))
    return gtsam.Pose3(R, rng.uniform(-trans_m, trans_m, 3)).matrix()


def one_arm_still(rng: np.random.Generator, *, trials: int = 6, per_trial: int = 50, rot_deg: float = 25.0,
                  trans_m: float = 0.1, reach_m: float = 1.0) -> Problem:
    """Noise-free AXB=YCZ measurements in ``trials`` trials of ``per_trial``: in trial k arm 1
    (A) holds still when k is even, arm 2 (C) when k is odd; the other moves about its working
    pose by up to ``rot_deg`` degrees and ``trans_m`` metres; each trial's held pose is the
    working pose moved the same way.  X and Z are within 10 cm of the flanges, Y within
    ``reach_m`` (metres).  ``info["trial"]``: the trial of each measurement."""
    X, Z = random_pose(rng, trans_scale=0.1), random_pose(rng, trans_scale=0.1)
    Y = random_pose(rng, trans_scale=reach_m)
    A0, C0 = random_pose(rng), random_pose(rng)
    As: list = []
    Cs: list = []
    trial: list = []
    for k in range(trials):
        held_A, held_C = A0 @ _near(rng, rot_deg, trans_m), C0 @ _near(rng, rot_deg, trans_m)
        for _ in range(per_trial):
            As.append(held_A if k % 2 == 0 else A0 @ _near(rng, rot_deg, trans_m))
            Cs.append(held_C if k % 2 == 1 else C0 @ _near(rng, rot_deg, trans_m))
            trial.append(k)
    A, C = np.array(As), np.array(Cs)
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    return Problem(truth={"X": X, "Y": Y, "Z": Z}, measurements={"A": A, "B": B, "C": C},
                   info={"trial": np.array(trial)})


def eye_in_hand(rng: np.random.Generator, n: int, *, distance_m=(0.5, 1.5), tilt_deg: float = 35.0,
                lateral_m: float = 0.15) -> Problem:
    """Noise-free poses of a camera on the flange looking at a fixed target: ``A_i X B_i = Y``
    with B_i the target in the camera frame (as PnP reports it), at ``distance_m`` along the
    optical axis (metres), ``lateral_m`` off it, the target turned by up to ``tilt_deg`` from
    facing the camera; the arm's pose A_i follows (``A_i = Y B_i^-1 X^-1``).  X is a camera
    within 10 cm of the flange, Y the target about a metre from the base."""
    X = random_pose(rng, trans_scale=0.1)
    Y = random_pose(rng, trans_scale=1.0)
    facing = gtsam.Rot3.Rx(np.pi)                  # the target's z axis towards the camera
    Bs = []
    for _ in range(n):
        t = np.r_[rng.uniform(-lateral_m, lateral_m, 2), rng.uniform(*distance_m)]
        axis = uniform_direction(3).rvs(random_state=rng)
        R = facing.compose(gtsam.Rot3.Expmap(axis * np.radians(tilt_deg) * rng.uniform(0, 1)))
        Bs.append(gtsam.Pose3(R, t).matrix())
    B = np.array(Bs)
    A = Y @ np.linalg.inv(B) @ np.linalg.inv(X)
    return Problem(truth={"X": X, "Y": Y}, measurements={"A": A, "B": B})
