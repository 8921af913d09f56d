"""The reweight-and-optimize stage: the noise loop (REML variance components at the estimate),
the robust stage (Cauchy loss while measurements are flagged, then left out) and GTSAM's
optimization under the final noise model (Fit: what the later stages read).

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gtsam
import numpy as np

from axbycz.factors.loop import SCALE, shift_name
from axbycz.engine.graph import build_graph, initial_values, read_estimates
from axbycz.engine.optimizer import optimize
from axbycz.engine.residuals import residual_vectors, residuals_and_jacobians
from axbycz.engine.noise_estimation import ResidualNoise, candidate_components, component_floors, pool_step, pool_to_budget
from axbycz.engine.reml import THETA_FLOOR, variance_components
from axbycz.result import Initialization
from axbycz.engine.stats import chi2_quantile
from axbycz.engine.params import COV_SETTLED, REML_TOL, REML_TOL_START, ROBUST_DEFAULT, SENSOR, SINGULAR_RATIO
from axbycz.engine.inputs import Input


@dataclass
class Fit:
    """State of the alternation between optimization and noise estimation."""

    estimates: dict
    values: gtsam.Values
    theta: np.ndarray                # variance components (empty if none estimated)
    components: list
    theta_cov: np.ndarray
    flags: np.ndarray                # (N,) bool: flagged as outliers
    used: np.ndarray                 # (N,) bool: in the final graph
    loss: str | None                 # robust loss of the final graph
    covs: np.ndarray                 # (N, 6, 6) residual covariances at the estimate
    vectors: np.ndarray              # (N, 6) residuals
    jacobians: np.ndarray            # (N, 6, 6U)
    iterations: int = 0
    passes: int = 0
    noise_iterations: int = 0
    cost: float = float("nan")      # the final graph's error (half the robust chi-square)
    V: np.ndarray | None = None      # (K, N, 6, 6) unit components at the estimate
    _w2: tuple = (None, None, None)  # memo of whitened(): (vectors, covs, values)

    def whitened(self) -> np.ndarray:
        """(N,) squared whitened residuals of the current vectors under the current covs."""
        v, S, w2 = self._w2
        if v is not self.vectors or S is not self.covs:
            w2 = _whitened_sq(self.vectors, self.covs)
            self._w2 = (self.vectors, self.covs, w2)
        return w2


@dataclass(frozen=True)
class NoiseEstimate:
    """What :meth:`NoiseState.estimate` returns: the components kept (after pooling), their
    variances theta and its covariance, the scoring iterations taken, and the given part P
    (N, 6, 6) and unit components V (K, N, 6, 6) of the kept components at the estimate."""

    components: list
    theta: np.ndarray
    theta_cov: np.ndarray
    iterations: int
    P: np.ndarray
    V: np.ndarray

    @property
    def covs(self) -> np.ndarray:
        """(N, 6, 6) residual covariances ``P + sum_k theta_k V_k``."""
        return ResidualNoise.total(self.P, self.V, self.theta)


class NoiseState:
    """Residual noise model of one calibration: given part and estimated components."""

    def __init__(self, inp: Input):
        self.inp = inp
        self.model = ResidualNoise(inp.model, inp.stack, inp.given,
                                   candidate_components(inp.estimated, inp.params.noise_model, SENSOR))

    def matrices(self, estimates, components):
        return self.model.propagated(estimates), self.model.component_matrices(estimates, components)

    def estimate(self, estimates, v, J, components, theta, inliers, tol: float = REML_TOL,
                 matrices=None) -> NoiseEstimate:
        """REML components at ``estimates`` on ``inliers``, pooling what is not separable
        (``tol``: of the scoring iteration, relative to the largest sigma of a block).

        ``matrices``: ``self.matrices(estimates, components)`` if already at hand."""
        if not components:
            return NoiseEstimate(components, theta, np.zeros((0, 0)), 0,
                                 *(matrices or self.matrices(estimates, components)))
        dof = 6 * int(np.sum(inliers)) - J.shape[-1]
        pooled_comps, theta = pool_to_budget(components, theta, dof, SENSOR)
        if len(pooled_comps) != len(components):
            matrices = None
        components = pooled_comps
        iterations = 0
        while True:
            P, V = matrices or self.matrices(estimates, components)
            theta, cov, it = variance_components(J, v, P, V, theta, inliers=inliers, tol=tol,
                                                 floors=component_floors(components, SENSOR),
                                                 extra=self.inp.prior_information(estimates))
            iterations += it
            pooled = pool_step(components, theta, cov)
            if pooled is None:
                return NoiseEstimate(components, theta, cov, iterations, P, V)
            components, theta = pooled
            matrices = None

    def start(self, estimates, v, inliers) -> np.ndarray:
        """Starting variances: the median-based residual variance of each block, shared equally
        between the components of that block."""
        comps = self.model.components
        theta = np.empty(len(comps))
        for kind, sl in (("rotation", slice(0, 3)), ("translation", slice(3, 6))):
            idx = [k for k, c in enumerate(comps) if c.kind == kind]
            if not idx:
                continue
            w = v[inliers][:, sl]
            s2 = float(np.median(np.sum(w ** 2, axis=1))) / chi2_quantile(0.5, 3)
            theta[idx] = max(s2, THETA_FLOOR) / len(idx)
        return theta


def _whitened_sq(v: np.ndarray, S: np.ndarray) -> np.ndarray:
    return np.einsum("ni,ni->n", v, np.linalg.solve(S, v[..., None])[..., 0])


_MED6 = chi2_quantile(0.5, 6)


def _flag(w2: np.ndarray, level: float) -> np.ndarray:
    """Outlier flags of squared whitened residuals: above ``level`` times the residuals' own
    scale when that exceeds the model's (median over chi2_6's median; a given noise that is too
    optimistic must not turn good measurements into outliers)."""
    return w2 > level * residual_scale(w2)


def residual_scale(w2: np.ndarray) -> float:
    """The residuals' own scale where it exceeds the model's: median squared whitened norm over
    chi2_6's median, at least 1 (what the outlier level is multiplied by)."""
    return max(1.0, float(np.median(w2)) / _MED6)


def _stages(inp: Input, flags: np.ndarray) -> list:
    """(loss, drop flagged) per stage of the fit; ``flags``: outliers seen at the start
    (left out by the consensus, or flagged at the initial estimate)."""
    if inp.robust is None:
        return [(None, False)]
    if inp.robust != ROBUST_DEFAULT:
        return [(inp.robust, False)]
    return [("cauchy", False), (None, True)] if flags.any() else [(None, True)]


def calibration_graph(inp: Input, keys: dict, covs: np.ndarray, used: np.ndarray, loss: str | None):
    """The batch loop factor of the ``used`` measurements with ``loss``."""
    idx = np.flatnonzero(used)
    stack = inp.stack if len(idx) == inp.n else inp.stack.subset(idx)
    graph = build_graph(inp.model, keys, stack, covs[idx], loss, inp.params.robust_threshold)
    for f in inp.constraints.factors(keys):          # components held, priors
        graph.add(f)
    return graph


def reweight_and_optimize(inp: Input, init: Initialization, keys: dict, screen=None) -> Fit:
    """Alternate optimization and noise estimation through the stages of the robust policy;
    ``screen(fit)``, if given, sees the fit at the initial estimate (its noise estimated there)
    before any optimization and may refuse it."""
    p = inp.params
    noise = NoiseState(inp)
    est = dict(init.estimates)
    if inp.scale:
        est[SCALE] = init.scale
    for m in inp.shifted:
        est[shift_name(m)] = 0.0
    values = initial_values(keys, est)
    all_in = np.ones(inp.n, dtype=bool)
    start_in = init.inliers if init.inliers is not None else all_in
    comps = list(noise.model.components)
    if comps:                   # REML needs the Jacobians; the flags only the residuals
        v, J = residuals_and_jacobians(inp.model, est, inp.stack)
    else:
        v = residual_vectors(inp.model, est, inp.stack)
        J = np.zeros(v.shape + (len(inp.model.unknowns) * 6 + len(inp.names) - len(inp.model.unknowns),))
    theta = noise.start(est, v, start_in) if comps else np.zeros(0)
    # REML at the initial estimate: its residuals are near the optimum's (the linear start is
    # within a few sigma), so the first optimization already runs under nearly final weights
    # (a rough estimate: the pass after the first optimization refines it)
    ne = noise.estimate(est, v, J, comps, theta, start_in, tol=REML_TOL_START if inp.method == "mle" else REML_TOL)
    S = ne.covs
    if not ne.components:
        _check_regular(S)
    level = p.outlier_level(inp.n)
    flags = ~start_in | _flag(_whitened_sq(v, S), level)
    fit = Fit(est, values, ne.theta, ne.components, ne.theta_cov, flags, all_in, None, S, v, J,
              noise_iterations=ne.iterations, V=ne.V)
    if inp.method == "linear":
        return fit
    if inp.method == "fixed":
        _settle_at_estimate(inp, noise, fit, level)
        return fit
    if screen is not None:
        screen(fit)
    stages = _stages(inp, flags)
    for loss, drop in stages:
        _run_stage(inp, noise, keys, fit, loss, drop, level)
    if len(stages) == 1 and inp.robust == ROBUST_DEFAULT and fit.flags.any():
        # the Gaussian fit flags outliers the initial screen did not see: fit robustly first
        for loss, drop in (("cauchy", False), (None, True)):
            _run_stage(inp, noise, keys, fit, loss, drop, level)
    return fit


def _settle_at_estimate(inp: Input, noise: NoiseState, fit: Fit, level: float) -> None:
    """method="fixed": the measurements flagged at the held estimate left out (unless ``robust``
    is None) and the noise re-estimated on the others, until the flags no longer change."""
    if inp.robust is None:
        return
    for _ in range(inp.params.noise_passes):
        if not fit.flags.any() or np.array_equal(fit.used, ~fit.flags):
            break
        fit.used = ~fit.flags
        if fit.components:
            _take(fit, noise.estimate(fit.estimates, fit.vectors, fit.jacobians, fit.components, fit.theta,
                                      fit.used))
        fit.flags = _flag(fit.whitened(), level)


def _run_stage(inp: Input, noise: NoiseState, keys: dict, fit: Fit, loss, drop: bool, level: float) -> None:
    """Optimize with ``loss`` on the measurements not flagged (``drop``) or all, re-estimating
    the noise and the flags after each optimization until neither moves."""
    p = inp.params
    names = inp.model.unknowns
    for _ in range(p.noise_passes):
        used = ~fit.flags if drop else np.ones(inp.n, dtype=bool)
        budget = p.max_iterations - fit.iterations
        if used.sum() * 6 <= 6 * len(names) or budget <= 0:
            break
        graph = calibration_graph(inp, keys, fit.covs, used, loss)
        out = optimize(graph, fit.values, max_iterations=budget)
        fit.values, fit.iterations, fit.passes = out.values, fit.iterations + out.iterations, fit.passes + 1
        fit.estimates = read_estimates(fit.values, keys, inp.model)
        fit.used, fit.loss = used, loss
        fit.vectors, fit.jacobians = residuals_and_jacobians(inp.model, fit.estimates, inp.stack)
        old_theta, old_flags, old_covs = fit.theta, fit.flags, fit.covs
        P, V = noise.matrices(fit.estimates, fit.components)
        flags = _flag(_whitened_sq(fit.vectors, ResidualNoise.total(P, V, fit.theta)), level)
        ne = noise.estimate(fit.estimates, fit.vectors, fit.jacobians, fit.components, fit.theta, ~flags,
                            matrices=(P, V))
        same_structure = len(ne.components) == len(fit.components)
        _take(fit, ne)
        fit.flags = _flag(fit.whitened(), level)
        if not same_structure:
            continue
        if not _noise_moved(old_theta, ne.theta, old_covs, ResidualNoise.total(ne.P, ne.V, old_theta),
                            p.noise_tol) and np.array_equal(fit.flags, old_flags):
            break


def _take(fit: Fit, ne: NoiseEstimate) -> None:
    """The fit's noise model set to the estimate ``ne``."""
    fit.noise_iterations += ne.iterations
    fit.components, fit.theta, fit.theta_cov, fit.V = ne.components, ne.theta, ne.theta_cov, ne.V
    fit.covs = ne.covs


def _noise_moved(old_theta, theta, old_covs, covs_at_old_theta, tol: float) -> bool:
    """The noise model moved: a sigma by more than ``tol`` of its size, or, at the same sigmas,
    the propagated residual covariances (they follow the estimate) by more than COV_SETTLED."""
    if len(theta):
        s_old, s_new = np.sqrt(old_theta), np.sqrt(theta)
        if np.max(np.abs(s_new - s_old) / np.maximum(np.maximum(s_new, s_old), 1e-300)) > tol:
            return True
    change = np.abs(covs_at_old_theta - old_covs).max(axis=(1, 2)) / np.abs(covs_at_old_theta).max(axis=(1, 2))
    return bool(np.max(change) > COV_SETTLED)


def _check_regular(covs: np.ndarray) -> None:
    w = np.linalg.eigvalsh(covs)
    singular = w[:, 0] <= SINGULAR_RATIO * np.maximum(w[:, -1], 1e-300)
    if singular.any():
        i = int(np.flatnonzero(singular)[0])
        raise ValueError(f"measurement {i}: the given covariances leave its residual covariance "
                         f"singular; give a positive definite noise for at least one pose")


#: Starts of the rotation about an arm's one axis tried by :func:`constrained_start` (30 deg apart).
AXIS_STARTS = 12
#: Their residual sigmas (rad, m): a rough scale, only to rank the starts' costs.
START_SIGMAS = (np.radians(1.0), 1e-2)


def constrained_start(inp: Input, init: Initialization, keys: dict) -> Initialization:
    """The initial estimate where components are held or priors given and arm 1 rotates about one
    axis (a SCARA, a planar base; spread about a second axis below the largest plausible arm
    noise): the closed forms leave the unknowns on its side turned arbitrarily about that axis
    (``R_X -> R_u(phi) R_X``, ``R_Y -> R_w(phi) R_Y``, u the axis in the flange frame, w in the
    base frame), which only the translations fix.  Of AXIS_STARTS turns, each optimized with the
    constraints under START_SIGMAS, the start of the lowest cost is kept.  Arm 2's axis (AXB=YCZ)
    is not searched."""
    from axbycz.engine.observability import motion_excitation
    if not inp.constraints or inp.method != "mle":
        return init
    pose, _, unknowns, relative = inp.spec.arms[0]
    R = inp.arrays[pose][:, :3, :3]
    sig, U = motion_excitation(R, relative)
    if sig[1] >= np.radians(inp.params.limits.arm_rot_deg):
        return init
    u = U[:, 2]
    axes = {unknowns[0]: u, **({unknowns[1]: R[0] @ u} if len(unknowns) > 1 else {})}
    covs = np.tile(np.diag(np.repeat(np.square(START_SIGMAS), 3)), (inp.n, 1, 1))
    graph = calibration_graph(inp, keys, covs, np.ones(inp.n, dtype=bool), None)
    best: tuple = (np.inf, dict(init.estimates))
    for phi in np.linspace(0.0, 2 * np.pi, AXIS_STARTS, endpoint=False):
        est = dict(init.estimates)
        for name, axis in axes.items():
            est[name] = gtsam.Pose3(gtsam.Rot3.Expmap(axis * phi), np.zeros(3)).compose(est[name])
        est = inp.constraints.apply(est)
        if inp.scale:
            est[SCALE] = init.scale
        for m in inp.shifted:
            est[shift_name(m)] = 0.0
        out = optimize(graph, initial_values(keys, est), max_iterations=inp.params.max_iterations)
        if out.error < best[0]:
            best = (out.error, read_estimates(out.values, keys, inp.model))
    start = {k: v for k, v in best[1].items() if k in inp.model.unknowns}
    return dataclasses.replace(init, estimates=start,
                               scale=best[1].get(SCALE, init.scale) if inp.scale else init.scale)
