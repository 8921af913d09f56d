"""Which poses to capture: calibration planning from the Fisher information of the loop.

For AXB=YCZ a candidate is a pair of joint configurations (q1, q2): A = fk1(q1), C = fk2(q2)
and, at the nominal unknowns, ``B = X^-1 A^-1 Y C Z`` (the target in the sensor frame).  Its
information about the unknowns is ``J^T Sigma_e^-1 J`` (J: the loop Jacobian at the nominal
unknowns, Sigma_e: the measured poses' noise propagated to the residual, as calibrate() uses
them; axbycz.bounds), and the information of a set of measurements is the sum.  The planner
draws a pool of candidates that satisfy the constraints (joint limits with a margin; the
sensor on arm 1's flange sees the target: distance within range, off-axis angle within half
the field of view, the target's +z normal facing the sensor within ``max_incidence``), picks
greedily the candidate that most improves the criterion, then exchanges (Fedorov) selected
and unselected ones while that improves it, and orders the final set greedily (capture
order: each prefix is as good as the greedy can make it).

Criteria: "D", the log-determinant of the information (every unknown at once, scale-free), or
an unknown's name ("X", "Y", "Z"): the trace of that unknown's rotation block plus the trace of
its translation block, each in units of what the D-optimal plan of the same size gives (so
neither block dominates whatever the units), once the information is full rank (D-optimal
before).

``predicted`` sigmas are the Cramer-Rao bounds in the study's form: per unknown, the root of
the trace of its rotation (deg) and translation (mm) blocks of the inverse information.
AX=YB (``arm2=None``, ``B = Y^-1 A X``): one arm with the sensor and a fixed target
(``mount="eye_in_hand"``) or a fixed sensor and the target on the arm (``"eye_to_hand"``).

With ``collision=True`` candidates in self-collision or arm-arm collision are rejected, using the
URDF's collision geometry (axbycz.kinematics.collision: Pinocchio and coal, the SRDF's disabled
pairs); arms without geometry are not checked (the plan's ``notes`` say so).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.axyb import AXYB
from axbycz.factors.measurements import measurement_stack
from axbycz.noise_estimation import ResidualNoise
from axbycz.presets import PAPER_LEVELS, paper_covariances
from axbycz.residuals import residuals_and_jacobians

__all__ = ["Camera", "Plan", "plan_poses", "next_best", "poses_needed", "candidate_pool", "predicted_sigmas",
           "random_visible_sigmas", "CRITERIA"]

CRITERIA = ("D", "X", "Y", "Z")
#: Information added before the set is full rank (relative to a measurement's): keeps the
#: log-determinant finite for the first greedy steps without steering them.
_RIDGE = 1e-9


@dataclass(frozen=True)
class Camera:
    """A sensor looking along its +z: it sees a target whose position in the sensor frame is
    within ``range_m`` and ``fov_deg / 2`` of the +z axis, and whose +z normal points back at
    the sensor within ``max_incidence_deg``.

    With ``intrinsics`` (axbycz.camera.CameraModel, with its image size) and ``board``
    (axbycz.vision.Board) the target frame is the board's own (OpenCV's: origin at its first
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


@dataclass
class Plan:
    """Planned captures: ``q1`` (n, dof1) and ``q2`` (n, dof2; None for AX=YB) in capture
    order, rad; ``predicted``: {unknown: {"rot_deg", "trans_mm"}} 1-sigma bounds after all n;
    ``predicted_by_step``: the same after the first k = 1..n (inf while not full rank);
    ``poses``: the measured poses (A, B, C) the plan predicts at the nominal unknowns."""

    q1: np.ndarray
    q2: np.ndarray | None
    predicted: dict
    predicted_by_step: list
    criterion: str
    poses: dict = field(default_factory=dict)
    information: np.ndarray | None = None
    candidates: int = 0
    notes: list = field(default_factory=list)
    #: the plan's criterion over a lower bound of it for any n of the candidates (the continuous
    #: relaxation's, by Frank-Wolfe with its duality gap): 1 means no n of them do better
    #: (D: the ratio of the per-parameter determinant roots; X, Y, Z: of the weighted traces)
    optimality: float | None = None


def _as_matrix(T) -> np.ndarray:
    if isinstance(T, gtsam.Pose3):
        return T.matrix()
    return np.asarray(T, dtype=float)


def _nominal(nominal, unknowns) -> dict:
    """X, Y(, Z) as gtsam.Pose3 from a dict, a CalibrationResult or a StoredResult / file."""
    if isinstance(nominal, str):
        from axbycz.result_io import load_result
        nominal = load_result(nominal)
    if hasattr(nominal, "pose"):
        return {k: nominal.pose(k) for k in unknowns}
    if hasattr(nominal, "estimates"):
        return {k: nominal.estimates[k] for k in unknowns}
    missing = [k for k in unknowns if k not in nominal]
    if missing:
        raise ValueError(f"nominal needs {', '.join(unknowns)}; missing {missing}")
    return {k: gtsam.Pose3(_as_matrix(nominal[k])) for k in unknowns}


def _noise(noise, measured) -> dict:
    """Per measured pose a 6x6 covariance from a dict, a Table I level name or a result."""
    if isinstance(noise, str):
        if noise not in PAPER_LEVELS:
            raise ValueError(f"noise must be covariances, a result or one of {sorted(PAPER_LEVELS)}, got {noise!r}")
        noise = paper_covariances(noise)
    if hasattr(noise, "noise") and hasattr(noise.noise, "pose_covariances"):
        covs = noise.noise.pose_covariances(measured)
        if all(c is None for c in covs.values()):
            raise ValueError("the result's noise was given, not estimated: pass the covariances as noise")
        return covs
    out = {}
    for m in measured:
        c = noise.get(m) if isinstance(noise, dict) else None
        out[m] = None if c is None else np.asarray(c, dtype=float)
    if all(c is None for c in out.values()):
        raise ValueError("noise gives no covariance for any measured pose")
    return out


def _with_pixels(covs: dict, sensor: Camera, poses: dict, one_arm: bool, mount: str, notes: list) -> dict:
    """The noise of the model's B: the sensor's view's (the target in the sensor frame, as every
    command takes B; from the pixels when the sensor has intrinsics and a board: per candidate
    the PnP covariance of its view), mapped to the model's B where that is the view's inverse
    (AX=YB with the sensor on the arm: ``Sigma_B = Ad(V) Sigma_V Ad(V)^T``)."""
    B = poses["B"]
    inverse = one_arm and mount == "eye_in_hand"
    if not sensor.pixels and (not inverse or covs.get("B") is None):
        return covs
    view = np.linalg.inv(B) if inverse else B
    if sensor.pixels:
        S = sensor.pixel_covariances(view)
        if covs.get("B") is not None:
            notes.append("B's noise from the pixels (the camera's board and pixel_sigma), not from noise['B']")
    else:
        S = np.broadcast_to(np.asarray(covs["B"], dtype=float), (len(B), 6, 6))
    if inverse:
        Ad = np.array([gtsam.Pose3(V).AdjointMap() for V in view])
        S = Ad @ S @ np.swapaxes(Ad, 1, 2)
    return {**covs, "B": S}


def _whitened_jacobians(model, nominal: dict, poses: dict, covs: dict) -> np.ndarray:
    """(N, 6, p) ``Sigma_e^-1/2 J`` of candidate measurements at the nominal unknowns."""
    stack = measurement_stack(poses)
    _, J = residuals_and_jacobians(model, nominal, stack)
    n = stack.n
    given = {m: (None if c is None else np.broadcast_to(c, (n, 6, 6))) for m, c in covs.items()}
    S = ResidualNoise(model, stack, given).propagated(nominal)
    L = np.linalg.cholesky(S + 1e-30 * np.eye(6))
    return np.linalg.solve(L, J)


MOUNTS = ("eye_in_hand", "eye_to_hand")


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


def candidate_pool(arm1, arm2, nominal: dict, sensor: Camera, size: int, rng: np.random.Generator,
                   margin: float = 0.05, max_draws: int = 2_000_000, mount: str = "eye_in_hand",
                   collision: bool = False, notes: list | None = None) -> tuple:
    """(q1, q2, poses) of ``size`` visible candidates within the joint limits (``margin`` rad
    inside): uniform draws until a few hundred are visible, then random walks from visible
    ones (steps of 0.3 rad), kept when they stay visible and within the limits; with
    ``collision``, also free of self- and arm-arm collisions (URDF geometry)."""
    notes = notes if notes is not None else []
    free = _collision_filter(arm1, arm2, nominal, notes) if collision else None
    X, Y = nominal["X"].matrix(), nominal["Y"].matrix()
    Z = nominal["Z"].matrix() if "Z" in nominal else None

    def poses_of(q1, q2):
        A = arm1.fk(q1)
        if arm2 is None:
            B = np.linalg.inv(Y) @ A @ X
            return {"A": A, "B": B}, _sensor_view(B, mount)
        C = arm2.fk(q2)
        B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
        return {"A": A, "B": B, "C": C}, B

    def within(arm, q):
        lo = np.maximum(arm.limits[:, 0], -np.pi) + margin
        hi = np.minimum(arm.limits[:, 1], np.pi) - margin
        return np.all((q >= lo) & (q <= hi), axis=1)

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
        _, view = poses_of(q1, q2)
        vis = sensor.visible(view)
        if free is not None:
            vis[vis] = free(q1[vis], q2[vis])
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
        ok = within(arm1, q1) & (within(arm2, q2) if arm2 is not None else True)
        q1, q2 = q1[ok], q2[ok]
        _, view = poses_of(q1, q2)
        vis = sensor.visible(view)
        if free is not None:
            vis[vis] = free(q1[vis], q2[vis])
        Q1, Q2 = np.concatenate([Q1, q1[vis]]), np.concatenate([Q2, q2[vis]])
        drawn += k
    Q1, Q2 = Q1[:size], Q2[:size]
    poses, _ = poses_of(Q1, Q2)
    return Q1, (Q2 if arm2 is not None else None), poses


def _sensor_view(B: np.ndarray, mount: str) -> np.ndarray:
    """The target in the sensor frame for AX=YB, ``B = Y^-1 A X``: with the sensor on the arm
    (eye in hand: X = flange -> sensor, Y = base -> target) B is the sensor in the target
    frame, so the view is B^-1; with a fixed sensor and the target on the arm (eye to hand:
    X = flange -> target, Y = base -> sensor) B is the target in the sensor frame itself."""
    return np.linalg.inv(B) if mount == "eye_in_hand" else B


def predicted_sigmas(information: np.ndarray, unknowns) -> dict:
    """{unknown: {"rot_deg", "trans_mm"}}: sqrt of the trace of each block of the inverse."""
    M = 0.5 * (information + information.T)
    w = np.linalg.eigvalsh(M)
    if w[0] <= 1e-10 * max(w[-1], 1e-300):          # not full rank: some direction undetermined
        return {k: {"rot_deg": math.inf, "trans_mm": math.inf} for k in unknowns}
    cov = np.linalg.inv(M)
    out = {}
    for j, k in enumerate(unknowns):
        b = cov[6 * j:6 * j + 6, 6 * j:6 * j + 6]
        out[k] = {"rot_deg": float(np.degrees(np.sqrt(max(np.trace(b[:3, :3]), 0.0)))),
                  "trans_mm": float(1e3 * np.sqrt(max(np.trace(b[3:, 3:]), 0.0)))}
    return out


class _Selector:
    """Greedy and exchange selection over whitened candidate Jacobians L (N, 6, p)."""

    def __init__(self, L: np.ndarray, prior: np.ndarray, criterion: str, unknowns, weights: np.ndarray):
        self.L = L
        self.prior = prior
        self.criterion = criterion
        self.unknowns = unknowns
        self.weights = weights            # (p,) for the A-type criteria: 1/noise^2 on the unknown's block
        p = L.shape[-1]
        scale = float(np.mean(np.einsum("nij,nij->n", L, L))) / p if len(L) else 1.0
        self.ridge = _RIDGE * max(scale, 1e-300) * np.eye(p)

    def info(self, idx) -> np.ndarray:
        idx = list(idx)
        M = self.prior.copy()
        if idx:
            Ls = self.L[idx]
            M += np.einsum("nip,niq->pq", Ls, Ls)
        return M

    def full_rank(self, M) -> bool:
        w = np.linalg.eigvalsh(0.5 * (M + M.T))
        return w[0] > 1e-9 * max(w[-1], 1e-300)

    def score(self, M) -> float:
        """Lower is better."""
        if self.criterion == "D" or not self.full_rank(M):
            sign, logdet = np.linalg.slogdet(M + self.ridge)
            return -logdet if sign > 0 else math.inf
        return float(np.sum(self.weights * np.diag(np.linalg.inv(M))))

    def gains(self, M, pool) -> np.ndarray:
        """Score after adding each candidate of ``pool`` (vectorized, Woodbury)."""
        Mi = np.linalg.inv(M + self.ridge)
        Lp = self.L[pool]
        G = Lp @ Mi                                          # (k, 6, p)
        K = np.eye(6) + np.einsum("kip,kjp->kij", G, Lp)     # I + L M^-1 L^T
        if self.criterion == "D" or not self.full_rank(M):
            sign, logdet = np.linalg.slogdet(K)
            base = self.score(M)
            return np.where(sign > 0, base - logdet, math.inf)
        # diag of M^-1 - G^T K^-1 G, weighted
        KiG = np.linalg.solve(K, G)
        dec = np.einsum("kip,kip,p->k", G, KiG, self.weights)
        return float(np.sum(self.weights * np.diag(Mi))) - dec

    def lower_bound(self, n: int, iterations: int = 100) -> float:
        """A lower bound of the score over every set of n candidates: the relaxation over weights
        0 <= w_i <= 1, sum n (convex: -log det, or the weighted trace of the inverse) solved by
        Frank-Wolfe; the iterate's score minus its duality gap bounds the optimum from below."""
        N, p = len(self.L), self.L.shape[-1]
        if n >= N:
            return self.score(self.info(range(N)))
        Lf = self.L.reshape(-1, p)                                 # (6N, p): GEMMs, not einsums
        rows = self.L.shape[1]

        def info(w):
            return self.prior + Lf.T @ (np.repeat(w, rows)[:, None] * Lf) + self.ridge

        w = np.full(N, n / N)
        bound = -math.inf
        for _ in range(iterations):
            M = info(w)
            f = self._relaxed_score(M)
            Mi = np.linalg.inv(M)
            Q = Mi if self.criterion == "D" else Mi @ np.diag(self.weights) @ Mi
            grad = -np.sum(((Lf @ Q) * Lf).reshape(N, rows, p), axis=(1, 2))     # d score / d w_i
            vertex = np.zeros(N)
            vertex[np.argpartition(grad, n - 1)[:n]] = 1.0
            gap = float(grad @ (w - vertex))
            bound = max(bound, f - gap)
            if gap <= 1e-4 * max(abs(f), 1e-300):
                break
            Mv = info(vertex) - self.prior - self.ridge
            Mw = M - self.prior - self.ridge
            steps = [(self._relaxed_score(self.prior + self.ridge + (1 - g) * Mw + g * Mv), g)
                     for g in (0.5, 0.2, 0.1, 0.05, 0.02, 0.01)]
            best_f, best_g = min(steps)
            if best_f >= f:
                break
            w = (1 - best_g) * w + best_g * vertex
        return bound

    def _relaxed_score(self, M: np.ndarray) -> float:
        if self.criterion == "D":
            sign, logdet = np.linalg.slogdet(M)
            return -logdet if sign > 0 else math.inf
        return float(np.sum(self.weights * np.diag(np.linalg.inv(M))))

    def optimality(self, chosen: list) -> float:
        """The chosen set's criterion over the lower bound (>= 1; per parameter for D)."""
        score, bound = self.score(self.info(chosen)), self.lower_bound(len(chosen))
        if self.criterion == "D":
            return float(math.exp((score - bound) / self.L.shape[-1]))      # det ratio, per parameter
        return float(score / bound) if bound > 0 else math.inf

    def greedy(self, n: int, chosen=()) -> list:
        chosen = list(chosen)
        free = np.setdiff1d(np.arange(len(self.L)), chosen)
        while len(chosen) < n and len(free):
            g = self.gains(self.info(chosen), free)
            j = int(np.argmin(g))
            chosen.append(int(free[j]))
            free = np.delete(free, j)
        return chosen

    def exchange(self, chosen: list, passes: int = 3) -> list:
        chosen = list(chosen)
        best = self.score(self.info(chosen))
        for _ in range(passes):
            improved = False
            for pos in range(len(chosen)):
                rest = chosen[:pos] + chosen[pos + 1:]
                free = np.setdiff1d(np.arange(len(self.L)), chosen)
                if not len(free):
                    break
                g = self.gains(self.info(rest), free)
                j = int(np.argmin(g))
                if g[j] < best - 1e-12 * abs(best):
                    chosen[pos] = int(free[j])
                    best = float(g[j])
                    improved = True
            if not improved:
                break
        return chosen


def _problem(arm2) -> tuple:
    return (AXBYCZ, ("X", "Y", "Z")) if arm2 is not None else (AXYB, ("X", "Y"))


def _prior_information(existing, p: int) -> np.ndarray:
    if existing is None:
        return np.zeros((p, p))
    if hasattr(existing, "last_result"):             # an OnlineCalibration: its current information
        if not existing.ready:
            raise ValueError("existing must be a CalibrationResult with an information matrix (method='mle') or a "
                             "ready OnlineCalibration")
        info = np.asarray(existing.information())[:p, :p]
        return 0.5 * (info + info.T)
    r = existing
    if r is None or getattr(r, "information", None) is None:
        raise ValueError("existing must be a CalibrationResult with an information matrix (method='mle') or a "
                         "ready OnlineCalibration")
    info = np.asarray(r.information)[:p, :p]
    return 0.5 * (info + info.T)


def plan_poses(arm1, arm2, nominal, n: int, noise, *, sensor: Camera | None = None, criterion: str = "D",
               existing=None, seed: int = 0, candidates: int = 5000, margin: float = 0.05,
               exchange: bool = True, mount: str = "eye_in_hand", collision: bool = False) -> Plan:
    """Plan ``n`` captures for AXB=YCZ (``arm2`` given) or AX=YB (``arm2`` None: the sensor on
    ``arm1``, a fixed target).

    Parameters
    ----------
    arm1, arm2 : axbycz.kinematics.Arm (arm1 holds the sensor; arm2 the target/tool)
    nominal : X, Y (, Z) as a dict of 4x4 / gtsam.Pose3, a CalibrationResult, or a result file
    n : captures to plan
    noise : {"A": 6x6, "B": 6x6, "C": 6x6}, a Table I level ("low", "medium", "high") or a
        CalibrationResult (its estimated noise); B's is the noise of what the sensor measures (the
        target in the sensor frame, as every command takes B), mapped to the model's B when that
        is its inverse (AX=YB eye in hand)
    sensor : Camera (visibility constraints)
    criterion : "D" or an unknown's name (see the module docstring)
    existing : measurements already taken (a CalibrationResult or a ready OnlineCalibration):
        their information is the starting point
    seed : the candidate draws use ``numpy.random.default_rng(seed)`` (deterministic)
    candidates : size of the visible candidate pool
    mount : AX=YB only: "eye_in_hand" (sensor on ``arm1``, fixed target; X = flange -> sensor,
        Y = base -> target) or "eye_to_hand" (fixed sensor, target on ``arm1``; X = flange ->
        target, Y = base -> sensor)
    collision : reject candidates in self-collision or arm-arm collision (URDF collision geometry
        through Pinocchio and coal; arms without it, such as the DH PUMA 560, are not checked and
        the plan's ``notes`` say so)
    """
    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    model, unknowns = _problem(arm2)
    if criterion not in CRITERIA or (criterion == "Z" and arm2 is None):
        raise ValueError(f"criterion must be one of {[c for c in CRITERIA if c in ('D',) + unknowns]}, got {criterion!r}")
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if candidates < n:
        raise ValueError(f"candidates must be at least n ({n}) to choose n captures from, got {candidates}")
    sensor = sensor or Camera()
    nom = _nominal(nominal, unknowns)
    covs = _noise(noise, model.measurements)
    rng = np.random.default_rng(seed)
    notes: list = []
    q1, q2, poses = candidate_pool(arm1, arm2, nom, sensor, candidates, rng, margin, mount=mount,
                                   collision=collision, notes=notes)
    covs = _with_pixels(covs, sensor, poses, arm2 is None, mount, notes)
    L = _whitened_jacobians(model, nom, poses, covs)
    p = L.shape[-1]
    prior = _prior_information(existing, p)
    sel = _Selector(L, prior, "D", unknowns, np.zeros(p))
    chosen = sel.greedy(n)
    if exchange:
        chosen = sel.exchange(chosen)
    if criterion != "D":
        # the unknown's rotation and translation variances, each in units of what the
        # D-optimal plan of the same size gives (scale-free: neither block dominates)
        M = sel.info(chosen)
        weights = np.zeros(p)
        j = unknowns.index(criterion)
        if sel.full_rank(M):
            cov = np.linalg.inv(M)
            weights[6 * j:6 * j + 3] = 1.0 / max(np.trace(cov[6 * j:6 * j + 3, 6 * j:6 * j + 3]), 1e-300)
            weights[6 * j + 3:6 * j + 6] = 1.0 / max(np.trace(cov[6 * j + 3:6 * j + 6, 6 * j + 3:6 * j + 6]), 1e-300)
        else:
            weights[6 * j:6 * j + 6] = 1.0
        sel = _Selector(L, prior, criterion, unknowns, weights)
        chosen = sel.greedy(n)
        if exchange:
            chosen = sel.exchange(chosen)
    # capture order: greedy among the chosen
    order_sel = _Selector(L[chosen], sel.prior, criterion, unknowns, sel.weights)
    order = order_sel.greedy(len(chosen))
    chosen = [chosen[i] for i in order]
    by_step = [predicted_sigmas(sel.info(chosen[:k + 1]), unknowns) for k in range(len(chosen))]
    M = sel.info(chosen)
    opt = sel.optimality(chosen) if sel.full_rank(M) else None
    if opt is not None:
        notes.append(f"the plan's criterion is within {100 * (opt - 1):.2g}% of the best any {len(chosen)} of the "
                     f"{len(q1)} candidates can give (a lower bound by the continuous relaxation)")
    return Plan(q1=q1[chosen], q2=None if q2 is None else q2[chosen], predicted=by_step[-1],
                predicted_by_step=by_step, criterion=criterion,
                poses={k: v[chosen] for k, v in poses.items()}, information=M, candidates=len(q1), notes=notes,
                optimality=opt)


def next_best(arm1, arm2, nominal, noise, existing, **kwargs) -> Plan:
    """The single next capture that most improves the criterion given the measurements so far
    (``existing``: a CalibrationResult or a ready OnlineCalibration); other arguments as
    :func:`plan_poses`."""
    return plan_poses(arm1, arm2, nominal, 1, noise, existing=existing, **kwargs)


def poses_needed(target: dict, arm1, arm2, nominal, noise, max_n: int = 60, **kwargs) -> tuple:
    """(n, Plan): the fewest planned captures whose predicted sigmas reach ``target``
    ({unknown: (rot_deg, trans_mm)}), from one plan of ``max_n`` in capture order; raises
    ValueError if ``max_n`` do not reach it."""
    plan = plan_poses(arm1, arm2, nominal, max_n, noise, **kwargs)
    for k, step in enumerate(plan.predicted_by_step, start=1):
        if all(step[u]["rot_deg"] <= t[0] and step[u]["trans_mm"] <= t[1] for u, t in target.items()):
            return k, plan
    last = plan.predicted_by_step[-1]
    raise ValueError(f"{max_n} planned poses do not reach {target} (they give "
                     f"{ {u: (round(last[u]['rot_deg'], 4), round(last[u]['trans_mm'], 3)) for u in target} })")


def random_visible_sigmas(arm1, arm2, nominal, noise, camera, ns, seed: int = 0, draws: int = 20, *,
                          mount: str = "eye_in_hand", collision: bool = False) -> dict:
    """Median predicted 1-sigma of each unknown after n random visible captures, per n in ns
    ({n: {unknown: {"rot_deg", "trans_mm"}}}) over ``draws`` random sets drawn as plan_poses
    draws its candidates (``mount``, ``collision``): the baseline a plan is measured against."""
    model, unknowns = _problem(arm2)
    nom = _nominal(nominal, unknowns)
    rng = np.random.default_rng(seed + 1)
    _, _, poses = candidate_pool(arm1, arm2, nom, camera, 3000, rng, mount=mount, collision=collision)
    covs = _with_pixels(_noise(noise, model.measurements), camera, poses, arm2 is None, mount, [])
    L = _whitened_jacobians(model, nom, poses, covs)
    out = {}
    for n in ns:
        vals = []
        for d in range(draws):
            idx = np.random.default_rng([seed, d, n]).choice(len(L), n, replace=False)
            vals.append(predicted_sigmas(np.einsum("nip,niq->pq", L[idx], L[idx]), unknowns))
        out[n] = {u: {k: float(np.median([v[u][k] for v in vals])) for k in ("rot_deg", "trans_mm")}
                  for u in unknowns}
    return out
