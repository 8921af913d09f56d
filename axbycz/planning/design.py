"""The design of a plan: each candidate's information (whitened loop Jacobians at the nominal
unknowns), the pose noise (presets, covariances, pixels), the criteria (D or an unknown's
blocks), greedy selection and Fedorov exchange (Selector), the continuous relaxation's lower
bound (Frank-Wolfe), and the predicted sigmas.

Part of the planner (axbycz.planning.planner: the method is in its docstring).
"""
from __future__ import annotations

import math

import gtsam
import numpy as np

from axbycz.factors.measurements import measurement_stack
from axbycz.engine.noise_estimation import ResidualNoise
from axbycz.presets import PAPER_LEVELS, paper_covariances
from axbycz.engine.residuals import residuals_and_jacobians
from axbycz.planning.candidates import Camera

__all__ = ["predicted_sigmas", "capture_floor", "Selector", "CRITERIA"]

CRITERIA = ("D", "X", "Y", "Z")


#: Information added before the set is full rank (relative to a measurement's): keeps the
#: log-determinant finite for the first greedy steps without steering them.
_RIDGE = 1e-9


def pose_noise(noise, measured) -> dict:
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
        out[m] = None if c is None else _covariance(np.asarray(c, dtype=float), m)
    if all(c is None for c in out.values()):
        raise ValueError("noise gives no covariance for any measured pose")
    if not any(c is not None and np.linalg.eigvalsh(c)[0] > 0 for c in out.values()):
        raise ValueError(f"noise: every pose's covariance is zero or singular ({', '.join(m for m in out)}): a plan "
                         f"weighs captures by the information their noise leaves, so at least one pose needs a "
                         f"positive definite covariance (sigmas > 0)")
    return out


def _covariance(c: np.ndarray, pose: str) -> np.ndarray:
    """A pose's planning noise as a symmetric positive semi-definite 6x6 (rad, m), or a
    ValueError naming the pose."""
    if c.shape != (6, 6) or not np.all(np.isfinite(c)):
        raise ValueError(f"noise[{pose!r}]: expected a finite 6x6 covariance (rotation rad first, then "
                         f"translation m), got shape {c.shape}")
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-15):
        raise ValueError(f"noise[{pose!r}]: the covariance is not symmetric")
    w = np.linalg.eigvalsh(c)
    if w[0] < -1e-12 * max(abs(w[-1]), 1e-300):
        raise ValueError(f"noise[{pose!r}]: the covariance is not positive semi-definite (eigenvalue {w[0]:.3g})")
    return c


def with_pixel_noise(covs: dict, sensor: Camera, poses: dict, one_arm: bool, mount: str, notes: list) -> dict:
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


def whitened_jacobians(model, nominal: dict, poses: dict, covs: dict) -> np.ndarray:
    """(N, 6, p) ``Sigma_e^-1/2 J`` of candidate measurements at the nominal unknowns."""
    stack = measurement_stack(poses)
    _, J = residuals_and_jacobians(model, nominal, stack)
    n = stack.n
    given = {m: (None if c is None else np.broadcast_to(c, (n, 6, 6))) for m, c in covs.items()}
    S = ResidualNoise(model, stack, given).propagated(nominal)
    L = np.linalg.cholesky(S + 1e-30 * np.eye(6))
    return np.linalg.solve(L, J)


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


#: Shares of the first block in the weighted sums whose relaxation bounds bound the minimax
#: criterion of two blocks from below (the largest of them is kept).
_SHARES = (0.2, 0.35, 0.5, 0.65, 0.8)


def capture_floor(L: np.ndarray, prior: np.ndarray, n: int, j: int) -> dict:
    """{"rot_deg", "trans_mm"}: root-trace sigmas of unknown ``j``'s blocks below which no n
    captures go if none gives more information on a block than the best of L (N, 6, p) does
    (prior: the information already held).  A block's marginal covariance is at least the
    inverse of its information block, and the trace of a 3x3 inverse at least 9 over the trace:
    ``sigma^2 >= 9 / (tr(prior block) + n max_i tr(L_i,b^T L_i,b))``.  Where every capture gives
    a block nearly the same information, a plan sits near this floor and only more captures
    lower it."""
    out = {}
    for key, b, unit in (("rot_deg", slice(6 * j, 6 * j + 3), 180.0 / math.pi),
                         ("trans_mm", slice(6 * j + 3, 6 * j + 6), 1e3)):
        t = float(np.max(np.einsum("nip,nip->n", L[:, :, b], L[:, :, b]))) if len(L) else 0.0
        total = float(np.trace(prior[b, b])) + n * t
        out[key] = unit * math.sqrt(9.0 / total) if total > 0 else math.inf
    return out


class Selector:
    """Greedy and exchange selection over whitened candidate Jacobians L (N, 6, p).

    ``criterion`` "D": the negative log-determinant of the information.  Otherwise the
    *weights* (p,) mark the blocks of three parameters that count (nonzero weights): the score
    is the largest of the blocks' weighted traces of the inverse information (minimax: with
    the weights in units of a reference design, the worse of rotation and translation), the
    weighted trace itself where one block counts; with ``combine="sum"`` the sum of the blocks'
    weighted traces (smooth: what greedy and exchange handle best).  :meth:`lower_bound` leaves
    in ``dual_weights`` the combination of the blocks whose bound is the largest (the minimax
    criterion's Lagrangian weights: its sum is the smooth criterion whose best design is the
    minimax one)."""

    def __init__(self, L: np.ndarray, prior: np.ndarray, criterion: str, unknowns, weights: np.ndarray,
                 combine: str = "max"):
        self.L = L
        self.prior = prior
        self.criterion = criterion
        self.unknowns = unknowns
        self.weights = weights
        self.combine = combine
        self.dual_weights = weights
        self._bounds: dict = {}
        p = L.shape[-1]
        w = np.asarray(weights, dtype=float)
        self.blocks = [np.arange(b, b + 3) for b in range(0, p - 2, 3) if np.any(w[b:b + 3] != 0)]
        scale = float(np.mean(np.einsum("nij,nij->n", L, L))) / p if len(L) else 1.0
        self.ridge = _RIDGE * max(scale, 1e-300) * np.eye(p)
        self._outer: np.ndarray | None = None

    def _block_score(self, diag: np.ndarray) -> np.ndarray:
        """The blocks' weighted traces of the inverse's diagonal(s) ``diag`` (..., p), combined: the
        largest (minimax) or, with ``combine="sum"``, their sum."""
        sums = [np.sum(diag[..., b] * self.weights[b], axis=-1) for b in self.blocks]
        if not sums:
            return np.zeros(diag.shape[:-1])
        return np.sum(sums, axis=0) if self.combine == "sum" else np.max(sums, axis=0)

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
        return float(self._block_score(np.diag(np.linalg.inv(M))))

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
        # diag of M^-1 - G^T K^-1 G, then the blocks combined
        KiG = np.linalg.solve(K, G)
        return self._block_score(np.diag(Mi)[None] - np.einsum("kip,kip->kp", G, KiG))

    def lower_bound(self, n: int, iterations: int = 100) -> float:
        """A lower bound of the score over every set of n candidates: the relaxation over weights
        0 <= w_i <= 1, sum n (convex: -log det, or a weighted trace of the inverse) solved by
        Frank-Wolfe; the iterate's score minus its duality gap bounds the optimum from below.
        The minimax of two blocks is at least any convex combination of them, so its bound is
        the largest of the combinations' (shares :data:`_SHARES`).  For n = 1 the best single
        candidate's score, exact."""
        if n not in self._bounds:
            self._bounds[n] = self._lower_bound(n, iterations)
        return self._bounds[n]

    def _lower_bound(self, n: int, iterations: int) -> float:
        N = len(self.L)
        if n >= N:
            return self.score(self.info(range(N)))
        if n == 1:                  # one capture: the best single candidate, exactly
            return float(np.min(self.gains(self.prior, np.arange(N))))
        if self.criterion == "D" or len(self.blocks) < 2 or self.combine == "sum":
            return self._fw_bound(n, self.weights, iterations)
        out = -math.inf
        for share in _SHARES:
            w = np.zeros_like(self.weights)
            w[self.blocks[0]] = share * self.weights[self.blocks[0]]
            for b in self.blocks[1:]:
                w[b] = (1 - share) / (len(self.blocks) - 1) * self.weights[b]
            bound = self._fw_bound(n, w, iterations)
            if bound > out:
                out, self.dual_weights = bound, w
        return out

    def _fw_bound(self, n: int, weights: np.ndarray, iterations: int) -> float:
        """The Frank-Wolfe bound of -log det (criterion D) or of the trace weighted by
        ``weights`` (a smooth convex score)."""
        N, p = len(self.L), self.L.shape[-1]
        if self._outer is None:
            # each candidate's information L_i^T L_i, flattened (N, p^2): the relaxed information
            # and the gradient are then one matrix-vector product each, for every share
            self._outer = np.einsum("nip,niq->npq", self.L, self.L).reshape(N, -1)
        outer = self._outer

        def info(w):
            return self.prior + (w @ outer).reshape(p, p) + self.ridge

        w = np.full(N, n / N)
        bound = -math.inf
        for _ in range(iterations):
            M = info(w)
            f = self._relaxed_score(M, weights)
            Mi = np.linalg.inv(M)
            Q = Mi if self.criterion == "D" else Mi @ np.diag(weights) @ Mi
            grad = -(outer @ Q.reshape(-1))                       # d score / d w_i = -tr(Q L_i^T L_i)
            vertex = np.zeros(N)
            vertex[np.argpartition(grad, n - 1)[:n]] = 1.0
            gap = float(grad @ (w - vertex))
            bound = max(bound, f - gap)
            if gap <= 1e-4 * max(abs(f), 1e-300):
                break
            Mv = info(vertex) - self.prior - self.ridge
            Mw = M - self.prior - self.ridge
            steps = [(self._relaxed_score(self.prior + self.ridge + (1 - g) * Mw + g * Mv, weights), g)
                     for g in (0.5, 0.2, 0.1, 0.05, 0.02, 0.01)]
            best_f, best_g = min(steps)
            if best_f >= f:
                break
            w = (1 - best_g) * w + best_g * vertex
        return bound

    def _relaxed_score(self, M: np.ndarray, weights: np.ndarray) -> float:
        if self.criterion == "D":
            sign, logdet = np.linalg.slogdet(M)
            return -logdet if sign > 0 else math.inf
        return float(np.sum(weights * np.diag(np.linalg.inv(M))))

    def optimality(self, chosen: list) -> float:
        """The chosen set's criterion over the lower bound (>= 1; per parameter for D)."""
        return self.optimality_of(self.info(chosen), len(chosen))

    def optimality_of(self, M: np.ndarray, n: int) -> float:
        """The criterion of information M (n captures, wherever they are) over the lower bound
        for any n of the candidates: below 1 where the captures beat every n of the pool
        (moved off it in joint space, axbycz.planning.joint_refine)."""
        score, bound = self.score(M), self.lower_bound(n)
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


def prior_information(existing, p: int) -> np.ndarray:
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
