"""Candidate captures for planning: the sensor model (Camera: field of view, range, incidence; from
pixels with intrinsics and a board), the candidate pool of joint configurations the arms reach
within their limits where the sensor sees the target, collisions rejected on request.

Part of the planner (axbycz.planning.planner: the method is in its docstring).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

__all__ = ["Camera", "candidate_pool", "feasibility", "MOUNTS"]

MOUNTS = ("eye_in_hand", "eye_to_hand")


@dataclass(frozen=True)
class Camera:
    """A sensor looking along its +z: it sees a target whose position in the sensor frame is
    within ``range_m`` and ``fov_deg / 2`` of the +z axis, and whose +z normal points back at
    the sensor within ``max_incidence_deg``.

    With ``intrinsics`` (axbycz.vision.camera.CameraModel, with its image size) and ``board``
    (axbycz.vision.targets.Board) the target frame is the board's own (OpenCV's: origin at its first
    corner, z away from a camera that sees the printed side; the frame calibrate_from_observations
    reports), the cone and incidence tests apply to its centre and printed side
    (:meth:`Board.centre_pose`), the camera sees the whole board in its image (every point in
    front of it, ``margin_px`` inside the borders), and the target pose's noise is the PnP
    Cramer-Rao covariance of its corners with ``pixel_sigma`` (px) noise each: planning from
    pixels."""

    fov_deg: float = 70.0
    range_m: tuple = (0.2, 1.6)
    max_incidence_deg: float = 60.0
    intrinsics: object = None
    board: object = None
    pixel_sigma: float = 0.3
    margin_px: float = 2.0

    @property
    def pixels(self) -> bool:
        """Planning from pixels: intrinsics and a board given."""
        return self.intrinsics is not None and self.board is not None

    def visible(self, B: np.ndarray) -> np.ndarray:
        """(N,) bool: the target pose in the sensor frame, B (N, 4, 4), is seen."""
        view = B
        if self.pixels:                         # the cone tests on the board's centre, printed side
            B = B @ np.linalg.inv(self.board.centre_pose())      # type: ignore[attr-defined]
        p = B[:, :3, 3]
        d = np.linalg.norm(p, axis=1)
        dirs = p / np.maximum(d, 1e-12)[:, None]
        off = np.degrees(np.arccos(np.clip(dirs[:, 2], -1.0, 1.0)))
        inc = np.degrees(np.arccos(np.clip(-np.einsum("ni,ni->n", B[:, :3, 2], dirs), -1.0, 1.0)))
        ok = (d >= self.range_m[0]) & (d <= self.range_m[1]) & (off <= self.fov_deg / 2) & \
            (inc <= self.max_incidence_deg)
        if self.pixels and ok.any():
            cam = self.intrinsics
            w, h = cam.size                     # type: ignore[attr-defined]
            P = self.board.points               # type: ignore[attr-defined]
            pc = np.einsum("nij,mj->nmi", view[ok, :3, :3], P) + view[ok, None, :3, 3]
            front = np.all(pc[..., 2] > 1e-3, axis=1)
            uv = cam.project(np.where(pc[..., 2:] > 1e-3, pc, 1.0).reshape(-1, 3)).reshape(pc.shape[:2] + (2,))  # type: ignore[attr-defined]
            m = self.margin_px
            inside = np.all((uv[..., 0] > m - 0.5) & (uv[..., 0] < w - 0.5 - m) &
                            (uv[..., 1] > m - 0.5) & (uv[..., 1] < h - 0.5 - m), axis=1)
            ok[ok] = front & inside
        return ok

    def pixel_covariances(self, view: np.ndarray) -> np.ndarray:
        """(N, 6, 6) PnP Cramer-Rao covariances of target poses ``view`` (N, 4, 4; the target
        in the camera frame), GTSAM Pose3 tangent of the view (right perturbation, rotation
        first): ``pixel_sigma^2 (J^T J)^-1``, J the corners' pixel Jacobian."""
        from axbycz.factors.reprojection import reprojection_error

        k = self.intrinsics.params               # type: ignore[attr-defined]
        P = self.board.points                    # type: ignore[attr-defined]
        ident = gtsam.Pose3()
        out = np.empty((len(view), 6, 6))
        for i, T in enumerate(view):
            H: list = []
            reprojection_error([ident], [gtsam.Pose3(T)], k, P, np.zeros((len(P), 2)), H)
            out[i] = self.pixel_sigma ** 2 * np.linalg.inv(H[1].T @ H[1])
        return out


def as_matrix(T) -> np.ndarray:
    if isinstance(T, gtsam.Pose3):
        return T.matrix()
    return np.asarray(T, dtype=float)


def _collision_filter(arm1, arm2, nominal: dict, notes: list):
    """keep(q1, q2) -> bool mask: no self-collision of either arm and (two arms) no arm-arm
    contact with arm 2's base at the nominal Y; arms without URDF geometry are not checked."""
    from axbycz.kinematics.collision import arms_collide, collision_model
    m1 = collision_model(arm1)
    m2 = collision_model(arm2) if arm2 is not None else None
    for arm, m in ((arm1, m1), (arm2, m2)):
        if arm is not None and m is None:
            notes.append(f"{arm.name} has no collision geometry (no URDF): its collisions are not checked")
    Y = nominal["Y"].matrix()

    def keep(q1, q2) -> np.ndarray:
        ok = np.ones(len(q1), dtype=bool)
        for k in range(len(q1)):
            if m1 is not None and m1.self_collision(q1[k]):
                ok[k] = False
            elif m2 is not None and m2.self_collision(q2[k]):
                ok[k] = False
            elif m1 is not None and m2 is not None and arms_collide(m1, q1[k], m2, q2[k], Y):
                ok[k] = False
        return ok
    return keep


def feasibility(arm1, arm2, nominal: dict, sensor: Camera, margin: float = 0.05, mount: str = "eye_in_hand",
                collision: bool = False, notes: list | None = None):
    """The planner's one rule of what may be captured: ``check(q1, q2) -> (poses, ok)`` for
    configurations q1 (k, dof1), q2 (k, dof2; (k, 0) for AX=YB), with ``poses`` the measured
    poses at the nominal unknowns ({"A", "B"(, "C")}: (k, 4, 4)) and ``ok`` (k,) True where
    both arms are within their limits (``margin`` rad inside), the sensor sees the target and,
    with ``collision``, neither arm collides (URDF geometry).  The candidate pool and the
    joint-space refinement (axbycz.planning.joint_refine) both use it."""
    notes = notes if notes is not None else []
    free = _collision_filter(arm1, arm2, nominal, notes) if collision else None
    X, Y = nominal["X"].matrix(), nominal["Y"].matrix()
    Z = nominal["Z"].matrix() if "Z" in nominal else None

    def within(arm, q):
        lo = np.maximum(arm.limits[:, 0], -np.pi) + margin
        hi = np.minimum(arm.limits[:, 1], np.pi) - margin
        return np.all((q >= lo) & (q <= hi), axis=1)

    def check(q1, q2) -> tuple:
        A = arm1.fk(q1)
        if arm2 is None:
            B = np.linalg.inv(Y) @ A @ X
            poses, view = {"A": A, "B": B}, _sensor_view(B, mount)
        else:
            C = arm2.fk(q2)
            B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
            poses, view = {"A": A, "B": B, "C": C}, B
        ok = within(arm1, q1) & (within(arm2, q2) if arm2 is not None else True)
        ok &= sensor.visible(view)
        if free is not None and ok.any():
            ok[ok] = free(q1[ok], q2[ok])
        return poses, ok
    return check


def candidate_pool(arm1, arm2, nominal: dict, sensor: Camera, size: int, rng: np.random.Generator,
                   margin: float = 0.05, max_draws: int = 2_000_000, mount: str = "eye_in_hand",
                   collision: bool = False, notes: list | None = None) -> tuple:
    """(q1, q2, poses) of ``size`` visible candidates within the joint limits (``margin`` rad
    inside): uniform draws until a few hundred are visible, then random walks from visible
    ones (steps of 0.3 rad), kept when they stay visible and within the limits; with
    ``collision``, also free of self- and arm-arm collisions (URDF geometry)."""
    check = feasibility(arm1, arm2, nominal, sensor, margin, mount, collision, notes)
    dof2 = arm2.dof if arm2 is not None else 0          # AX=YB: an empty second configuration

    def draw2(k):
        return arm2.random_configurations(k, rng, margin) if arm2 is not None else np.zeros((k, 0))

    keep_q1: list = []
    keep_q2: list = []
    drawn = 0
    seeds_needed = min(size, 300)
    while sum(len(q) for q in keep_q1) < seeds_needed and drawn < max_draws:
        k = 20000
        q1, q2 = arm1.random_configurations(k, rng, margin), draw2(k)
        _, vis = check(q1, q2)
        keep_q1.append(q1[vis])
        keep_q2.append(q2[vis])
        drawn += k
    Q1, Q2 = np.concatenate(keep_q1), np.concatenate(keep_q2)
    if len(Q1) == 0:
        raise ValueError(f"no visible candidate in {drawn} random configurations: check the nominal X, Y, Z "
                         f"and the camera (fov {sensor.fov_deg} deg, range {sensor.range_m} m)")
    while len(Q1) < size and drawn < max_draws:
        k = 4 * (size - len(Q1)) + 100
        pick = rng.integers(0, len(Q1), k)
        q1 = Q1[pick] + rng.normal(scale=0.3, size=(k, Q1.shape[1]))
        q2 = Q2[pick] + rng.normal(scale=0.3, size=(k, dof2))
        _, vis = check(q1, q2)
        Q1, Q2 = np.concatenate([Q1, q1[vis]]), np.concatenate([Q2, q2[vis]])
        drawn += k
    Q1, Q2 = Q1[:size], Q2[:size]
    poses, _ = check(Q1, Q2)
    return Q1, (Q2 if arm2 is not None else None), poses


def _sensor_view(B: np.ndarray, mount: str) -> np.ndarray:
    """The target in the sensor frame for AX=YB, ``B = Y^-1 A X``: with the sensor on the arm
    (eye in hand: X = flange -> sensor, Y = base -> target) B is the sensor in the target
    frame, so the view is B^-1; with a fixed sensor and the target on the arm (eye to hand:
    X = flange -> target, Y = base -> sensor) B is the target in the sensor frame itself."""
    return np.linalg.inv(B) if mount == "eye_in_hand" else B
