"""Data with the error sources of real captures, for testing the checks on data like users'.

* **B from PnP**: the target (a chessboard) seen by a pinhole camera; the pose's noise is the
  PnP Cramer-Rao covariance of its corners' pixel noise, ``sigma_px^2 (sum_j J_j^T J_j)^-1``
  with ``J_j = d(pixel_j) / d xi`` for a right perturbation ``B Exp(xi)`` of the target pose:
  anisotropic (depth along the optical axis worse than lateral), growing with distance and
  tilt, different for every pose.
* **Arm kinematic errors** the model does not have: the true arm's joint placements perturbed
  (``kinematic_error_m`` / ``_rad`` per joint), the flange poses A, C computed by the nominal
  model from the readings.
* **Encoder quantization**: readings rounded to ``2 pi / 2^bits``.
* **Sensor scale**: B's translations times ``scale`` (a focal length or depth bias).
* **Capture protocols**: random visible poses, or trials with one arm still (``one_arm_still``).

Poses are visible to the camera (axbycz.planning.planner.Camera) and within the joint limits
(axbycz.planning.planner.candidate_pool).  Frames: A = base1 -> flange1, B = the target in the camera frame
(what solvePnP returns), C = base2 -> flange2; robot-world (no arm 2): ``A X B = Y``, Y = base ->
target.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
import pinocchio as pin

from axbycz.kinematics import Arm
from axbycz.planning.planner import Camera, candidate_pool
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.scenario import Scenario, default_scenario

__all__ = ["Chessboard", "pnp_covariances", "perturbed_arm", "quantized", "RealisticData", "realistic_cell",
           "realistic_eye_in_hand"]


@dataclass(frozen=True)
class Chessboard:
    """Inner corners of a chessboard in the target frame (z = 0 plane, metres), seen by a
    pinhole camera of focal length ``focal_px`` with corner noise ``pixel_sigma`` (px)."""

    cols: int = 9
    rows: int = 6
    square_m: float = 0.03
    focal_px: float = 600.0
    pixel_sigma: float = 0.3

    def points(self) -> np.ndarray:
        i, j = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        P = np.stack([i.ravel() * self.square_m, j.ravel() * self.square_m, np.zeros(i.size)], axis=1)
        return P - P.mean(axis=0)


def pnp_covariances(B: np.ndarray, board: Chessboard) -> np.ndarray:
    """(N, 6, 6) PnP Cramer-Rao covariances of target poses B (N, 4, 4) in the camera frame,
    GTSAM Pose3 tangent of B (rotation first), right perturbation.  For a corner P (target
    frame) at p = R P + t (camera frame): ``dp = R (-[P]x w + v)`` and the projection
    ``u = f (x / z, y / z)`` has ``du/dp = f / z [[1, 0, -x/z], [0, 1, -y/z]]``."""
    P = board.points()
    R, t = B[:, :3, :3], B[:, :3, 3]
    p = np.einsum("nij,mj->nmi", R, P) + t[:, None, :]                      # (N, M, 3)
    z = p[..., 2]
    Jp = np.zeros(p.shape[:2] + (2, 3))
    Jp[..., 0, 0] = Jp[..., 1, 1] = board.focal_px / z
    Jp[..., 0, 2] = -board.focal_px * p[..., 0] / z ** 2
    Jp[..., 1, 2] = -board.focal_px * p[..., 1] / z ** 2
    skew = np.zeros((len(P), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -P[:, 2], P[:, 1], -P[:, 0]
    skew -= np.swapaxes(skew, 1, 2)
    G = np.concatenate([-skew, np.broadcast_to(np.eye(3), skew.shape)], axis=2)   # (M, 3, 6)
    J = np.einsum("nmab,nbc,mcd->nmad", Jp, R, G)                                  # (N, M, 2, 6)
    info = np.einsum("nmai,nmaj->nij", J, J) / board.pixel_sigma ** 2
    return np.linalg.inv(info)


def perturbed_arm(arm: Arm, rng: np.random.Generator, trans_m: float = 1e-4, rot_rad: float = 1e-4) -> Arm:
    """A copy of ``arm`` whose joint placements are moved by random twists (translation
    ``trans_m`` and rotation ``rot_rad`` 1-sigma per axis): the real arm beside its model."""
    model = pin.Model(arm.model)
    for j in range(1, model.njoints):
        xi = np.r_[rng.normal(scale=trans_m, size=3), rng.normal(scale=rot_rad, size=3)]   # (linear, angular)
        model.jointPlacements[j] = model.jointPlacements[j] * pin.exp6(pin.Motion(xi))
    out = Arm.__new__(Arm)
    out.__dict__.update(arm.__dict__)
    out.model, out.data = model, model.createData()
    out._scratch = None
    out.name = f"{arm.name} (perturbed)"
    return out


def quantized(q: np.ndarray, bits: int | None) -> np.ndarray:
    """Joint readings rounded to the encoder's step ``2 pi / 2^bits`` (None: exact)."""
    if bits is None:
        return np.array(q, dtype=float)
    step = 2 * np.pi / 2 ** bits
    return np.round(np.asarray(q) / step) * step


@dataclass
class RealisticData:
    """What a user measures (``measured``: A, B and C, or A and B for robot-world), the truth,
    the true joint angles and the error sources applied (``info``)."""

    problem: str
    measured: dict
    truth: dict
    q1: np.ndarray
    q2: np.ndarray | None
    info: dict = field(default_factory=dict)


def _trials(q1: np.ndarray, q2: np.ndarray, trials: int, per: int, rng: np.random.Generator) -> tuple:
    """One arm still per trial: trial k holds arm 1 (k even) or arm 2 (k odd) at one visible
    configuration while the other takes the next visible ones."""
    out1, out2, label = [], [], []
    idx = iter(rng.permutation(len(q1)))
    for k in range(trials):
        held = next(idx)
        for _ in range(per):
            i = next(idx)
            out1.append(q1[held] if k % 2 == 0 else q1[i])
            out2.append(q2[held] if k % 2 == 1 else q2[i])
            label.append(k)
    return np.array(out1), np.array(out2), np.array(label)


def _measure(truth_arm: Arm, model_arm: Arm, q: np.ndarray, bits, cov, rng) -> tuple:
    """(true flange poses, what the controller reports: the model's FK of the quantized readings
    with an optional extra pose noise)."""
    true = truth_arm.fk(q)
    reported = model_arm.fk(quantized(q, bits))
    return true, (gaussian_noise(reported, cov, rng) if cov is not None else reported)


def realistic_cell(n: int, rng: np.random.Generator, *, scenario: Scenario | None = None,
                   board: Chessboard = Chessboard(), camera: Camera = Camera(),
                   kinematic_error: tuple = (1e-4, 1e-4), encoder_bits: int | None = 17, scale: float = 1.0,
                   protocol: str = "random", trials: int = 6, arm_cov=None) -> RealisticData:
    """AXB=YCZ with a camera on arm 1 seeing a chessboard on arm 2 (``scenario``: the two-PUMA
    default cell), every error source of the module docstring.  ``protocol``: "random"
    (n visible poses) or "one_arm_still" (``trials`` trials of n // trials, one arm held in
    each).  kinematic_error: (m, rad) 1-sigma per joint placement, (0, 0) for none."""
    sc = scenario or default_scenario()
    nominal = {k: gtsam.Pose3(v) for k, v in sc.truth.items()}
    size = n if protocol == "random" else n + trials
    q1, q2, _ = candidate_pool(sc.arm1, sc.arm2, nominal, camera, max(size, 50), rng)
    label = None
    if protocol == "one_arm_still":
        q1, q2, label = _trials(q1, q2, trials, n // trials, rng)
    elif protocol == "random":
        q1, q2 = q1[:n], q2[:n]
    else:
        raise ValueError(f"protocol must be 'random' or 'one_arm_still', got {protocol!r}")
    t_m, t_r = kinematic_error
    real1 = perturbed_arm(sc.arm1, rng, t_m, t_r) if t_m or t_r else sc.arm1
    real2 = perturbed_arm(sc.arm2, rng, t_m, t_r) if t_m or t_r else sc.arm2
    A_true, A = _measure(real1, sc.arm1, q1, encoder_bits, arm_cov, rng)
    C_true, C = _measure(real2, sc.arm2, q2, encoder_bits, arm_cov, rng)
    B_true = np.linalg.inv(sc.X) @ np.linalg.inv(A_true) @ sc.Y @ C_true @ sc.Z
    B = _pnp(B_true, board, scale, rng)
    return RealisticData("AXB=YCZ", {"A": A, "B": B, "C": C}, dict(sc.truth), q1, q2,
                         {"board": board, "kinematic_error": kinematic_error, "encoder_bits": encoder_bits,
                          "scale": scale, "protocol": protocol, "trial": label})


def _pnp(B_true: np.ndarray, board: Chessboard, scale: float, rng: np.random.Generator) -> np.ndarray:
    B = gaussian_noise(B_true, pnp_covariances(B_true, board), rng)
    B[:, :3, 3] *= scale
    return B


def realistic_eye_in_hand(n: int, rng: np.random.Generator, *, arm: str | Arm = "ur5",
                          X: np.ndarray | None = None, Y: np.ndarray | None = None,
                          board: Chessboard = Chessboard(), camera: Camera = Camera(),
                          kinematic_error: tuple = (1e-4, 1e-4), encoder_bits: int | None = 17,
                          scale: float = 1.0, arm_cov=None) -> RealisticData:
    """Robot-world ``A X B = Y`` (hand-eye): a camera on the flange (X, default 8 cm off it,
    looking along the flange's z) sees a fixed chessboard (Y = base -> target, default 0.6 m in
    front of the base, facing up), from n visible configurations; error sources as
    realistic_cell."""
    a = arm if isinstance(arm, Arm) else Arm.by_name(arm)
    X = X if X is not None else gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([0.0, 0.05, 0.06])).matrix()
    Y = Y if Y is not None else gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Rz(0.4)),
                                            np.array([0.5, 0.1, 0.0])).matrix()
    # candidate_pool's AX=YB form: B' = Y'^-1 A X' with X' = X (flange -> camera) and
    # Y' = base -> target, the view is B'^-1 (eye in hand)
    nominal = {"X": gtsam.Pose3(X), "Y": gtsam.Pose3(Y)}
    q, _, _ = candidate_pool(a, None, nominal, camera, max(n, 50), rng)
    q = q[:n]
    t_m, t_r = kinematic_error
    real = perturbed_arm(a, rng, t_m, t_r) if t_m or t_r else a
    A_true, A = _measure(real, a, q, encoder_bits, arm_cov, rng)
    B_true = np.linalg.inv(X) @ np.linalg.inv(A_true) @ Y
    B = _pnp(B_true, board, scale, rng)
    return RealisticData("AXB=Y", {"A": A, "B": B}, {"X": X, "Y": Y}, q, None,
                         {"board": board, "kinematic_error": kinematic_error, "encoder_bits": encoder_bits,
                          "scale": scale})
