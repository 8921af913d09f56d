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

from axbycz.presets import isotropic_covariance
from axbycz.sim.synthetic import Problem, random_pose

__all__ = ["one_arm_still", "eye_in_hand", "eye_to_hand", "scara_poses", "scara", "humanoid_head", "mismatched_stream", "LOW_COST_NOISE",
           "HEAD_NOISE"]

#: Noise covariances (6x6, right perturbation) of a low-cost cell: arms and sensor 1 deg / 5 mm per axis.
LOW_COST_NOISE = {k: isotropic_covariance(np.radians(1.0), 5e-3) for k in "ABC"}
#: Noise covariances of the humanoid head protocol: arms 0.3 deg / 0.5 mm per axis, the camera's
#: target pose 0.6 deg / 1 mm (loop residuals near 0.9 deg / 1.4 mm RMS, as on the real set).
HEAD_NOISE = {"A": isotropic_covariance(np.radians(0.3), 5e-4), "B": isotropic_covariance(np.radians(0.6), 1e-3),
              "C": isotropic_covariance(np.radians(0.3), 5e-4)}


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


def _views(rng: np.random.Generator, n: int, distance_m, tilt_deg: float, lateral_m: float) -> np.ndarray:
    """(n, 4, 4) target poses in a camera's frame: at ``distance_m`` along the optical axis,
    ``lateral_m`` off it, turned by up to ``tilt_deg`` from facing the camera."""
    facing = gtsam.Rot3.Rx(np.pi)                  # the target's z axis towards the camera
    Bs = []
    for _ in range(n):
        t = np.r_[rng.uniform(-lateral_m, lateral_m, 2), rng.uniform(*distance_m)]
        axis = uniform_direction(3).rvs(random_state=rng)
        R = facing.compose(gtsam.Rot3.Expmap(axis * np.radians(tilt_deg) * rng.uniform(0, 1)))
        Bs.append(gtsam.Pose3(R, t).matrix())
    return np.array(Bs)


def eye_to_hand(rng: np.random.Generator, n: int, *, distance_m=(0.5, 1.5), tilt_deg: float = 35.0,
                lateral_m: float = 0.15) -> Problem:
    """Noise-free poses of a fixed camera looking at a target on the flange: B_i the target in the
    camera frame (as PnP reports it, views as :func:`eye_in_hand`'s), ``A_i X = Y B_i`` with
    X = flange -> target (within 10 cm of the flange) and Y = base -> camera (about a metre
    from the base); the arm's pose A_i follows (``A_i = Y B_i X^-1``)."""
    X = random_pose(rng, trans_scale=0.1)
    Y = random_pose(rng, trans_scale=1.0)
    B = _views(rng, n, distance_m, tilt_deg, lateral_m)
    A = Y @ B @ np.linalg.inv(X)
    return Problem(truth={"X": X, "Y": Y}, measurements={"A": A, "B": B})


def eye_in_hand(rng: np.random.Generator, n: int, *, distance_m=(0.5, 1.5), tilt_deg: float = 35.0,
                lateral_m: float = 0.15) -> Problem:
    """Noise-free poses of a camera on the flange looking at a fixed target: ``A_i X B_i = Y``
    with B_i the target in the camera frame (as PnP reports it), at ``distance_m`` along the
    optical axis (metres), ``lateral_m`` off it, the target turned by up to ``tilt_deg`` from
    facing the camera; the arm's pose A_i follows (``A_i = Y B_i^-1 X^-1``).  X is a camera
    within 10 cm of the flange, Y the target about a metre from the base."""
    X = random_pose(rng, trans_scale=0.1)
    Y = random_pose(rng, trans_scale=1.0)
    B = _views(rng, n, distance_m, tilt_deg, lateral_m)
    A = Y @ np.linalg.inv(B) @ np.linalg.inv(X)
    return Problem(truth={"X": X, "Y": Y}, measurements={"A": A, "B": B})


def scara_poses(rng: np.random.Generator, n: int = 30) -> np.ndarray:
    """Flange poses of a SCARA (two revolute links of 0.35 and 0.3 m, a prismatic z, a wrist about
    z): every rotation about the base's z, so a sensor's offset along it is not determined."""
    A = []
    for _ in range(n):
        t1, t2, t4 = rng.uniform(-1.5, 1.5, 3)
        x = 0.35 * np.cos(t1) + 0.3 * np.cos(t1 + t2)
        y = 0.35 * np.sin(t1) + 0.3 * np.sin(t1 + t2)
        A.append(gtsam.Pose3(gtsam.Rot3.Rz(t1 + t2 + t4), np.array([x, y, 0.4 - rng.uniform(0, 0.15)])).matrix())
    return np.array(A)


def scara(rng: np.random.Generator, n: int = 30, *, mount: str = "eye_in_hand") -> Problem:
    """Noise-free poses of a SCARA cell, B the target in the camera frame: "eye_in_hand" (a camera
    8 cm from the flange, X = flange -> camera, looking at a fixed board, Y = base -> board) or
    "eye_to_hand" (a board on the flange, X = flange -> board, seen by a camera 1.2 m above the
    base, Y = base -> camera); ``A X B = Y`` and ``A X = Y B`` respectively."""
    if mount == "eye_in_hand":
        X, Y = random_pose(rng, trans_scale=0.08), random_pose(rng, trans_scale=0.3)
        Y[:3, 3] += [0.4, 0.0, -0.3]
        A = scara_poses(rng, n)
        B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y
    elif mount == "eye_to_hand":
        X = random_pose(rng, trans_scale=0.05)
        Y = gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.1)),
                        np.array([0.3, 0.1, 1.2])).matrix()
        A = scara_poses(rng, n)
        B = np.linalg.inv(Y) @ A @ X
    else:
        raise ValueError(f"mount must be 'eye_in_hand' or 'eye_to_hand', got {mount!r}")
    return Problem(truth={"X": X, "Y": Y}, measurements={"A": A, "B": B})


def _about(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    return gtsam.Rot3.Expmap(np.radians(deg) * a / np.linalg.norm(a)).matrix()


def _pose_of(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def humanoid_head(rng: np.random.Generator, *, per_trial: int = 50, head_deg=(9.0, 3.0),
                  held_head_deg: float = 5.0, arm_deg: float = 27.0, arm_m: float = 0.045,
                  distance_m: float = 0.28) -> Problem:
    """Noise-free AXB=YCZ measurements of a humanoid's head camera watching a target in its hand
    (../shared/NOTES.md, fact 6): arm 1 (A) is the head, which only pans (about its base z) and
    tilts (about y) by up to ``head_deg`` degrees and does not translate; arm 2 (C) holds the
    target ``distance_m`` in front of the camera.  Six trials of ``per_trial``: in the first
    three the head holds one of three poses ``held_head_deg`` apart about nearly one axis while
    the arm moves by up to ``arm_deg`` degrees and ``arm_m`` metres; in the last three the arm
    holds one of three poses (0, 60% and 100% of ``arm_deg`` apart) while the head moves.
    X (head flange -> camera) and Z (hand flange -> target) are random within 5 cm.
    ``info["trial"]``: the trial of each measurement."""
    X, Z = random_pose(rng, trans_scale=0.05), random_pose(rng, trans_scale=0.05)
    A0 = _pose_of(np.eye(3), [0.0, 0.0, 0.45])
    facing = _about([1, 0, 0], 180.0) @ _about([0, 0, 1], rng.uniform(-30, 30))
    B0 = _pose_of(facing, [0.0, 0.0, distance_m])
    C0 = _pose_of(_about([0, 0, 1], 180.0), [0.15, 0.1, 0.25])
    Y = A0 @ X @ B0 @ np.linalg.inv(Z) @ np.linalg.inv(C0)
    axis = np.array([0.1, 0.89, -0.45]) + rng.normal(size=3) * 0.05
    held_A = [A0 @ _pose_of(_about(axis, a), np.zeros(3)) for a in (-held_head_deg, 0.0, held_head_deg)]
    held_C = [C0 @ _near_exact(rng, f * arm_deg, 0.2 * arm_m) for f in (0.0, 0.6, 1.0)]
    As, Cs, trial = [], [], []
    for k in range(6):
        for _ in range(per_trial):
            if k < 3:
                As.append(held_A[k])
                Cs.append(held_C[0] @ _near(rng, arm_deg, arm_m))
            else:
                pan, tilt = rng.uniform(-1, 1, 2) * np.asarray(head_deg)
                As.append(A0 @ _pose_of(_about([0, 0, 1], pan) @ _about([0, 1, 0], tilt), np.zeros(3)))
                Cs.append(held_C[k - 3])
            trial.append(k)
    A, C = np.array(As), np.array(Cs)
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    return Problem(truth={"X": X, "Y": Y, "Z": Z}, measurements={"A": A, "B": B, "C": C},
                   info={"trial": np.array(trial)})


def _near_exact(rng: np.random.Generator, rot_deg: float, trans_m: float) -> np.ndarray:
    """A pose of rotation angle exactly ``rot_deg`` about a random axis and a translation of
    length ``trans_m`` in a random direction."""
    axis, direction = uniform_direction(3).rvs(size=2, random_state=rng)
    return _pose_of(_about(axis, rot_deg) if rot_deg else np.eye(3), direction * trans_m)


def mismatched_stream(rng: np.random.Generator, n: int = 131, *, factor: float = 2.0,
                      arm_deg: float = 60.0, arm_m: float = 0.15) -> Problem:
    """AXB=YCZ measurements of two industrial arms whose arm-2 stream does not match the sensor
    (../shared/NOTES.md, fact 7): the sensor and arm 1 see arm 2's true motion, but the C
    reported are ``factor`` times as far from arm 2's working pose (rotation and translation:
    between two stops C turns 90 deg where the target turns 45), as a stream of the wrong robot
    or the wrong units would be.  Arm 1 and arm 2 both move by up to ``arm_deg`` degrees and
    ``arm_m`` metres about random working poses; noise-free (the truth in ``truth``, the
    inconsistent C in ``measurements``; ``info["C_true"]``: the consistent C)."""
    X, Z = random_pose(rng, trans_scale=0.1), random_pose(rng, trans_scale=0.1)
    Y = random_pose(rng, trans_scale=1.0)
    A0, C0 = random_pose(rng), random_pose(rng)
    A = np.array([A0 @ _near(rng, arm_deg, arm_m) for _ in range(n)])
    C_true = np.array([C0 @ _near(rng, arm_deg, arm_m) for _ in range(n)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C_true @ Z
    rel = [gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(C0) @ c)) for c in C_true]
    C = np.array([C0 @ gtsam.Pose3.Expmap(factor * xi).matrix() for xi in rel])
    return Problem(truth={"X": X, "Y": Y, "Z": Z}, measurements={"A": A, "B": B, "C": C},
                   info={"C_true": C_true})
