"""Online calibration: measurements arrive one by one (or in chunks), the estimate follows on
gtsam.ISAM2.

Design
------
* **Not ready, no ISAM2.**  Measurements are buffered until the data determine every unknown:
  readiness is a full :func:`axbycz.calibrate` on the buffer (tried at the least number of
  measurements, then each time the buffer grows by ``READY_GROWTH``), so poorly excited
  partial data never reach ISAM2 (whose first update on an indeterminate system would throw)
  and :meth:`OnlineCalibration.result` raises that DegenerateDataError, naming the missing
  direction, while not ready.
* **Chunked batch factors.**  Once ready, the measurements go into ISAM2 as batch factors of
  ``chunk`` measurements each (axbycz.factors.batch, whitened inside), so an update that
  relinearizes X, Y, Z re-evaluates N / chunk vectorized Python callbacks instead of N; a
  measurement waits in a pending buffer until its chunk is full (``add`` is then O(1)).
* **Weights follow the estimate.**  A chunk's weights are its residual covariances propagated
  at the estimate of the moment; they are refreshed (every factor replaced through
  ``removeFactorIndices``) when they would change by more than ``reweight_tol`` (relative, on
  the newest chunk's residual covariances: the estimate's efficiency loss from weights off by
  a fraction e is of order e^2, so 1% costs nothing measurable, while re-weighting whenever
  the estimate moves a tenth of a shrinking sigma re-weighted at every chunk), and at each
  *epoch*: when the data have doubled since the last one, the noise (if estimated) is
  re-estimated at ISAM2's estimate and ISAM2 is rebuilt on every measurement with weights at
  it.  The rebuild is spread over the adds that follow, one chunk each (its factor linearized
  at the epoch's estimate, as a compaction would), the old ISAM2 serving until the last chunk
  swaps the new one in: its measurements as one linear factor, those since as chunk factors
  (:meth:`flush` finishes it at once).
* **Noise from every measurement, a chunk at a time.**  After each rebuild and each flush the
  chunks are queued; an add with nothing else to do takes one chunk's Fisher-scoring system of
  the variance components (axbycz.engine.reml.scoring_sums: its residuals at the estimate of the
  moment, weights at the epoch's noise, outliers by the chunk's own scale left out) and adds it
  to running sums.  An epoch's noise is then one scoring step from them
  (axbycz.engine.reml.scoring_solution): the ML noise of all data at ISAM2's estimate, at the cost of a
  K x K solve.  Until the sums hold EPOCH_SAMPLE measurements, and for a camera-shaped or
  scaled noise model, calibrate() re-estimates it on an evenly spread sample with the estimate
  held (method="fixed"; from it, for a scaled loop).
* :meth:`OnlineCalibration.result` gives the full CalibrationResult: calibrate() on all the
  data from the current estimate (so it is within convergence tolerance of the batch
  result on the same data); :attr:`estimates`, :meth:`covariance` and :meth:`sigmas_deg_mm`
  cover every measurement added: ISAM2's, with the :attr:`pending` ones (waiting for their
  chunk to fill; :meth:`flush` puts them in) counted by one Gauss-Newton step, cheap enough to
  read after every add.

The parts, each a module of axbycz.online tested alone: the buffer and the readiness schedule
(``buffer``), the incremental solver (``incremental``: ISAM2, its chunk factors and summary),
the running noise statistics (``noise_statistics``); :class:`OnlineCalibration` composes them
with the weights, the epochs and their spread rebuild.

Covariances are 6x6 in GTSAM's Pose3 tangent at the estimate (right perturbation
``T * Exp(xi)``, ``xi = [rot; trans]``).
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import gtsam
import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.calibration import calibrate, calibrate_axxb, calibrate_axyb
from axbycz.engine import SPECS, resolve_params, residual_scale, scaled_model
from axbycz.engine.params import refuse_constraints
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.factors.batch import whitened_batch_factor
from axbycz.factors.loop import SCALE, parameter_names
from axbycz.factors.evaluation import residual_covariances
from axbycz.engine.noise_estimation import NoiseComponent, ResidualNoise
from axbycz.engine.residuals import residual_vectors
from axbycz.engine.graph import default_keys, initial_values
from axbycz.result import CalibrationResult, NoiseSummary, PoseEstimates
from axbycz.engine.validation import as_pose_array
from axbycz.online.buffer import READY_GROWTH, MeasurementBuffer, Readiness
from axbycz.online.incremental import IncrementalSolver
from axbycz.online.noise_statistics import NoiseStatistics
from axbycz.findings import Finding
from axbycz.verification import drift

__all__ = ["OnlineCalibration", "READY_GROWTH", "EPOCH_GROWTH"]

#: A new epoch (noise re-estimated, ISAM2 rebuilt on all data) when the data have grown by this factor.
EPOCH_GROWTH = 2.0
#: Chunk factors kept as such; older ones are summarized into one linear factor (below).
COMPACT_AFTER = 4
#: Before the running noise statistics hold this many measurements (and for a camera-shaped or
#: scaled noise model, which they do not update), an epoch re-estimates the noise by calibrate()
#: on at most this many measurements evenly spread over all (its cost bounded whatever N).  On
#: 192 alone the distance to the batch result was 0.03-0.17 sigma at N = 1000-2000 (six runs): the
#: variances' 4-8% standard errors, where the statistics of every measurement give 0.03.
EPOCH_SAMPLE = 192

_FIT: dict[str, Callable[..., CalibrationResult]] = {
    "AXB=YCZ": calibrate, "AX=XB": calibrate_axxb, "AX=YB": calibrate_axyb}


@dataclasses.dataclass
class _Rebuild:
    """An epoch's rebuild of ISAM2 in progress: the result and noise it is for, the weights'
    pose covariances, the estimate (and its Values) it linearizes at, the measurements it covers
    (those in ISAM2 at the epoch), the chunk spans still to do and the linear factors done."""

    result: CalibrationResult
    noise: NoiseSummary
    pose_covs: dict
    est: dict
    values: gtsam.Values
    n_in: int
    spans: list
    linear: gtsam.GaussianFactorGraph


class OnlineCalibration(PoseEstimates):
    """Incremental calibration of ``problem`` ("AXB=YCZ", "AX=YB" or "AX=XB") on gtsam.ISAM2.

    Parameters
    ----------
    problem : str
    cov_A, cov_B, cov_C : 6x6 covariance, 6 sigmas, None (noise-free) or "estimate" per
        measured pose, as calibrate() takes them (one for all measurements); nothing given:
        every pose's noise is estimated.
    robust, scale, params, **options : as calibrate() (used at every epoch and by result()).
    reference : an earlier calibration of the same cell (a CalibrationResult or a loaded result
        file): :attr:`drift` says when the estimate leaves its confidence region.
    drift_alpha : the level of that test (axbycz.verification.drift).
    chunk : measurements per ISAM2 factor.
    reweight_tol : re-weight when the residual covariances at the current estimate differ from
        the weights' by more than this fraction (Frobenius norm, relative).
    """

    def __init__(self, problem: str = "AXB=YCZ", *, cov_A=None, cov_B=None, cov_C=None, robust="auto",
                 scale: str | None = None, params=None, chunk: int = 50, reweight_tol: float = 0.01,
                 reference=None, drift_alpha: float = 1e-3, **options):
        if problem not in SPECS:
            raise ValueError(f"problem must be one of {sorted(SPECS)}, got {problem!r}")
        if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
        if not (isinstance(reweight_tol, (int, float)) and np.isfinite(reweight_tol) and reweight_tol > 0):
            raise ValueError(f"reweight_tol must be a number > 0, got {reweight_tol!r}")
        self._params = resolve_params(params, options)   # an unknown or out-of-range option: now, not at the first fit
        refuse_constraints(self._params, "an online calibration")
        spec = SPECS[problem]
        self.problem = problem
        self.model = scaled_model(spec.model) if scale else spec.model
        covs = {"A": cov_A, "B": cov_B, "C": cov_C}
        self._covs = {m: covs[m] for m in self.model.measurements}
        self._fit_kw = dict(robust=robust, scale=scale, params=params, **options)
        self._fit_kw.update({f"cov_{m}": c for m, c in self._covs.items()})
        self.chunk = int(chunk)
        self.reweight_tol = float(reweight_tol)
        ref_problem = None if reference is None else (
            reference.problem if hasattr(reference, "problem") else reference.data.get("problem"))
        if ref_problem is not None and ref_problem != problem:
            raise ValueError(f"reference: a calibration of another problem ({ref_problem!r}), not {problem!r}")
        if not 0.0 < drift_alpha < 1.0:
            raise ValueError(f"drift_alpha must be in (0, 1), got {drift_alpha!r}")
        self.reference, self.drift_alpha = reference, float(drift_alpha)
        self.keys = default_keys(self.model)
        self._names = parameter_names(self.model)
        self._buffer = MeasurementBuffer(self.model.measurements, self.chunk)
        self._readiness = Readiness(spec.min_measurements)
        self._solver: IncrementalSolver | None = None
        self._stats = NoiseStatistics()
        self._pose_covs: dict = {}         # measured pose -> 6x6 used for the weights
        self._weighted_at: dict = {}       # the estimate the weights were computed at
        self._epoch_n = 0
        self._noise: NoiseSummary | None = None     # the noise the weights are at
        self._pending: _Rebuild | None = None      # an epoch's rebuild of ISAM2, a chunk per add
        self._stepped: tuple | None = None         # _with_pending's last answer, with what it holds for
        self._maintenance = False          # the last flush's re-weighting check and compaction are due
        self.last_result: CalibrationResult | None = None

    @property
    def n(self) -> int:
        """Measurements added so far."""
        return self._buffer.n

    # ------------------------------------------------------------------ data in
    @blas_limited
    def add(self, *poses) -> None:
        """Add one measurement (one 4x4 pose per measured pose, in ``model.measurements``
        order: A, B, C for AXB=YCZ) or a chunk of them ((k, 4, 4) each)."""
        if len(poses) != len(self.model.measurements):
            raise ValueError(f"{self.problem}: add({', '.join(self.model.measurements)}) takes "
                             f"{len(self.model.measurements)} poses, got {len(poses)}")
        arrays = {}
        for m, T in zip(self.model.measurements, poses):
            a = np.asarray(T, dtype=float)
            arrays[m] = as_pose_array(a[None] if a.shape == (4, 4) else a, m)
        try:
            self._buffer.append(arrays)
        except ValueError:
            raise ValueError(f"{self.problem}: add() got different numbers of poses per measured pose") from None
        if self._solver is None:
            if self._readiness.due(self.n):
                self._try_start()
            return
        busy = self.n - self._solver.n_in >= self.chunk
        if busy:                           # first, so that an epoch covers every measurement added
            self._flush(maintain=False)
        if self.n >= EPOCH_GROWTH * self._epoch_n and self._noise_estimated():
            self._epoch()
        elif not busy:
            self._idle_step()

    def _idle_step(self) -> None:
        """What an add with nothing else to do takes on, the first due of: the last flush's
        upkeep, one chunk of an epoch's rebuild, one chunk's noise statistics."""
        if self._maintenance:
            self._maintain()
        elif self._pending is not None:
            self._rebuild_step()
        elif self._stats.pending:
            self._accumulate(*self._stats.next_span())

    @property
    def ready(self) -> bool:
        """The data determine every unknown (ISAM2 is running)."""
        return self._solver is not None

    def _calibrate(self, guess=None, sample: int | None = None, method: str | None = None) -> CalibrationResult:
        a = self._buffer.arrays() if sample is None else self._buffer.sample(sample)
        kw = dict(self._fit_kw)
        if guess:
            kw["guess"] = {k: v for k, v in guess.items() if k != SCALE}
        if method is not None:
            kw["method"] = method
        return _FIT[self.problem](*(a[m] for m in self.model.measurements), **kw)

    def _try_start(self) -> None:
        try:
            r = self._calibrate()
        except DegenerateDataError as exc:
            self._readiness.failed(self.n, exc)
            return
        except ImplausibleDataError as exc:
            # kept too, so that result() says why (not an earlier try's reason), then raised
            self._readiness.failed(self.n, exc)
            raise
        self._readiness.passed()
        self._rebuild(r)

    # ------------------------------------------------------------------ weights
    def _noise_covs(self, noise) -> dict:
        """Per measured pose, the 6x6 covariance the weights use: the given one, or from the
        estimated components (a pooled component's variance split equally between its poses)."""
        out = {}
        for m in self.model.measurements:
            c = self._given_covariance(m)
            out[m] = np.zeros((6, 6)) if c is None else c
        for pose, c in noise.pose_covariances(self.model.measurements).items():
            if c is not None:
                out[pose] = out[pose] + c
        return out

    def _chunk_factor(self, first: int, last: int, est: dict, pose_covs: dict | None = None):
        stack = self._buffer.stack(first, last)
        xs = [est[k] for k in self.model.unknowns]
        covs = {m: np.broadcast_to(c, (last - first, 6, 6)) for m, c in (pose_covs or self._pose_covs).items()}
        S = residual_covariances(self.model, xs, stack, covs, scale=est.get(SCALE))
        S = S + 1e-18 * np.eye(6)              # noise-free data: keep the whitening finite
        return whitened_batch_factor(self.model, [self.keys[k] for k in self._names], stack, S)

    def _chunk_graph(self, spans: list, est: dict, pose_covs: dict | None = None) -> gtsam.NonlinearFactorGraph:
        graph = gtsam.NonlinearFactorGraph()
        for first, last in spans:
            graph.add(self._chunk_factor(first, last, est, pose_covs))
        return graph

    def _given_covariance(self, pose: str) -> np.ndarray | None:
        """The 6x6 given noise of measured ``pose`` (None: noise-free or estimated)."""
        c = self._covs[pose]
        if c is None or isinstance(c, str):
            return None
        c = np.asarray(c, dtype=float)
        return np.diag(c ** 2) if c.shape == (6,) else c

    def _weights_change(self, est: dict, span: tuple) -> float:
        """Largest relative change (Frobenius) of the residual covariances of the measurements
        ``span`` between the weights' estimate and ``est``."""
        first, last = span
        stack = self._buffer.stack(first, last)           # the chunk's own, built by its factor
        covs = {m: np.broadcast_to(c, (last - first, 6, 6)) for m, c in self._pose_covs.items()}
        S = {}
        for label, e in (("new", est), ("old", self._weighted_at)):
            S[label] = residual_covariances(self.model, [e[k] for k in self.model.unknowns], stack, covs,
                                            scale=e.get(SCALE))
        num = np.linalg.norm(S["new"] - S["old"], axis=(1, 2))
        den = np.maximum(np.linalg.norm(S["old"], axis=(1, 2)), 1e-300)
        return float(np.max(num / den))

    # ------------------------------------------------------------------ epochs
    def _rebuild(self, r: CalibrationResult) -> None:
        """A new epoch's ISAM2 from result ``r`` (its noise, weights at its estimate); the running
        noise statistics start again at that noise, every chunk queued for them."""
        self.last_result = r
        est = dict(r.estimates)
        if self.model.scaled:
            est[SCALE] = r.scale
        self._noise = r.noise
        self._pose_covs = self._noise_covs(self._noise)
        spans = self._buffer.grid(0, self.n)
        self._solver = IncrementalSolver(self.model, self.keys, self._chunk_graph(spans, est),
                                         initial_values(self.keys, est), spans)
        self._epoch_n = self.n
        self._weighted_at = est
        self._restart_statistics()

    def _restart_statistics(self) -> None:
        assert self._solver is not None
        if self._running_statistics():
            self._stats.restart(self._buffer.grid(0, self._solver.n_in))
        else:
            self._stats.stop()

    def _epoch(self) -> None:
        """The noise re-estimated at ISAM2's estimate of all data, the weights at that estimate:
        one Fisher-scoring step of the running statistics once they hold EPOCH_SAMPLE
        measurements, else calibrate() on an evenly spread sample with the estimate held."""
        # adds of many measurements at once can reach an epoch before the adds in between have
        # finished the last rebuild and taken the statistics: both at once, then
        while self._pending is not None:
            self._rebuild_step()
        while self._stats.pending:
            self._accumulate(*self._stats.next_span())
        est = self._current()
        if self._stats.count >= EPOCH_SAMPLE:
            assert self._noise is not None and self.last_result is not None
            theta = self._stats.solution()
            comps = [{**c, "sigma": float(np.sqrt(t)), "sigma_se": float("nan")}
                     for c, t in zip(self._noise.components, theta)]
            r, noise = self.last_result, dataclasses.replace(self._noise, components=comps)
        else:
            # the noise at ISAM2's estimate of all data (held, method="fixed"): the sample's own
            # fit would not be used, and costs as much again
            r = self._calibrate(est, sample=EPOCH_SAMPLE, method="mle" if self.model.scaled else "fixed")
            noise = r.noise
        assert self._solver is not None
        n_in = self._solver.n_in
        self._pending = _Rebuild(r, noise, self._noise_covs(noise), est, initial_values(self.keys, est),
                                 n_in, self._buffer.grid(0, n_in)[::-1], gtsam.GaussianFactorGraph())
        self._epoch_n = self.n

    def _rebuild_step(self) -> None:
        """One chunk of the pending rebuild: its factor at the epoch's estimate and noise,
        linearized there; the last one swaps the new ISAM2 in."""
        p = self._pending
        assert p is not None
        if p.spans:
            first, last = p.spans.pop()
            p.linear.push_back(self._chunk_factor(first, last, p.est, p.pose_covs).linearize(p.values))
        if not p.spans:
            self._finish_rebuild()

    def _finish_rebuild(self) -> None:
        """The new ISAM2: the measurements of the epoch as one linear factor (their Hessian at the
        epoch's estimate and noise, as a compaction makes), those that came since as chunk
        factors at the current estimate, with the new noise's weights."""
        p = self._pending
        assert p is not None and self._solver is not None
        est = self._current()
        self._pose_covs = p.pose_covs
        graph = gtsam.NonlinearFactorGraph()
        graph.push_back(gtsam.LinearContainerFactor(gtsam.HessianFactor(p.linear), p.values))
        spans = self._buffer.grid(p.n_in, self._solver.n_in)
        for first, last in spans:
            graph.add(self._chunk_factor(first, last, est))
        self._solver = IncrementalSolver(self.model, self.keys, graph, initial_values(self.keys, est), spans,
                                         summary_span=(0, p.n_in))
        self.last_result, self._noise, self._weighted_at = p.result, p.noise, est
        self._pending = None
        self._restart_statistics()

    def _running_statistics(self) -> bool:
        """The epochs' noise can come from running statistics: estimated isotropic or per-axis
        components (not a camera's, whose shape follows each pose), an unscaled loop."""
        noise = self._noise
        return (noise is not None and noise.source != "given" and bool(noise.components)
                and not self.model.scaled and all(c.get("shape") is None for c in noise.components))

    def _accumulate(self, first: int, last: int) -> None:
        """Add the scoring system of the measurements ``first:last`` (at the current estimate and
        the weights' noise; those the chunk's own residual scale flags left out, unless robust is
        None) to the running noise statistics."""
        assert self._noise is not None
        est = self._current()
        stack = self._buffer.stack(first, last)
        given = {m: None if c is None else np.broadcast_to(c, (last - first, 6, 6))
                 for m, c in ((m, self._given_covariance(m)) for m in self.model.measurements)}
        comps = [NoiseComponent(c["kind"], tuple(c["poses"]), c["axis"]) for c in self._noise.components]
        rn = ResidualNoise(self.model, stack, given, comps)
        P, V = rn.propagated(est), rn.component_matrices(est)
        theta = np.array([c["sigma"] ** 2 for c in self._noise.components])
        v = residual_vectors(self.model, est, stack)
        S = ResidualNoise.total(P, V, theta)
        w2 = np.einsum("ni,ni->n", v, np.linalg.solve(S, v[..., None])[..., 0])
        keep = (np.ones(len(v), dtype=bool) if self._fit_kw["robust"] is None
                else w2 <= self._params.outlier_level(self.n) * residual_scale(w2))
        self._stats.add(v[keep], P[keep], V[:, keep], theta)

    # ------------------------------------------------------------------ ISAM2 upkeep
    def _flush(self, maintain: bool = True) -> None:
        """Pending measurements into ISAM2 as chunk factors, then (``maintain``; else at the next
        add with nothing else to do) :meth:`_maintain`."""
        if self._solver is None or self._solver.n_in >= self.n:
            return
        spans = self._buffer.grid(self._solver.n_in, self.n)
        self._solver.add(self._chunk_graph(spans, self._current()), spans)
        if self._running_statistics():
            self._stats.queue(spans)
        self._maintenance = True
        if maintain:
            self._maintain()

    def _maintain(self) -> None:
        """After a flush: re-weight if the estimate moved the newest chunk's weights by more than
        ``reweight_tol``, and summarize the older chunk factors (their weights are settled by
        then; the next epoch rebuilds from every measurement)."""
        self._maintenance = False
        if self._solver is None or not self._solver.factors:
            return
        _, first, last = self._solver.factors[-1]
        est = self._current()
        if self._weights_change(est, (first, last)) > self.reweight_tol:
            self._solver.replace_chunks(self._chunk_graph([(f, l) for _, f, l in self._solver.factors], est))
            self._weighted_at = est
        if len(self._solver.factors) > COMPACT_AFTER:
            self._solver.compact(self._solver.factors[:-1])

    def _noise_estimated(self) -> bool:
        return self.last_result is not None and self.last_result.noise.source != "given"

    @blas_limited
    def flush(self) -> None:
        """Put the measurements still waiting for a full chunk into ISAM2 now, and finish an
        epoch's rebuild in progress (ISAM2 then weighs every measurement by the newest noise)."""
        while self._pending is not None:
            self._rebuild_step()
        self._flush()

    def _current(self) -> dict:
        assert self._solver is not None
        return self._solver.estimate()

    # ------------------------------------------------------------------ results out
    def _require_ready(self) -> None:
        if self._solver is None:
            err = self._readiness.error
            if isinstance(err, ImplausibleDataError):
                raise ImplausibleDataError(f"not ready after {self.n} measurement(s): {err}", cause=err.cause,
                                           factor=err.factor, findings=err.findings)
            if err is not None:
                raise DegenerateDataError(f"not ready after {self.n} measurement(s): {err}", getattr(err, "directions", []))
            raise DegenerateDataError(
                f"{self.problem}: not ready: {self.n} measurement(s), at least {self._readiness.least} needed", [])

    @property
    def pending(self) -> int:
        """Measurements added and not yet in ISAM2's factors (every one, while not ready; then at
        most ``chunk - 1``: a full chunk goes in at the add that fills it).  :attr:`estimates`,
        :meth:`covariance` and :meth:`information` count them all the same."""
        return self.n if self._solver is None else self.n - self._solver.n_in

    def _with_pending(self) -> tuple:
        """(estimate, joint covariance of the parameters or None, its information or None) over
        every measurement added: ISAM2's, and where some are pending, one Gauss-Newton step with
        their factor at the current weights (IncrementalSolver.stepped); kept until the next add
        or ISAM2 update (the solver itself in the key: a rebuilt one is another object)."""
        solver = self._solver
        assert solver is not None
        held = self._stepped
        if held is None or held[0] != (self.n, solver.version) or held[1] is not solver:
            if self.pending == 0:
                held = ((self.n, solver.version), solver, self._current(), None, None)
            else:
                factor = self._chunk_factor(solver.n_in, self.n, self._current())
                held = ((self.n, solver.version), solver, *solver.stepped(factor, self._names))
            self._stepped = held
        return held[2], held[3], held[4]

    @property
    def estimates(self) -> dict:
        """The current estimate over every measurement added (name -> gtsam.Pose3, and SCALE ->
        float when estimated): ISAM2's, the :attr:`pending` measurements counted by one
        Gauss-Newton step; DegenerateDataError while not ready."""
        self._require_ready()
        return self._with_pending()[0]

    @property
    def noise(self) -> NoiseSummary:
        """The noise model the weights use now (NoiseSummary): the given one, or the last epoch's
        estimate (the components' ``sigma_se`` is nan where it came from the running statistics);
        DegenerateDataError while not ready."""
        self._require_ready()
        assert self._noise is not None
        return self._noise

    def covariance(self, name: str) -> np.ndarray:
        """The current marginal covariance of unknown ``name`` over every measurement added (ISAM2's,
        the pending ones counted as in :attr:`estimates`; 6x6, GTSAM Pose3 tangent at
        the estimate, right perturbation, rotation rad first, then translation m)."""
        self._require_ready()
        assert self._solver is not None
        if name not in self.keys:
            raise KeyError(f"{self.problem} has no unknown {name!r}; unknowns are {tuple(self.keys)}")
        cov = self._with_pending()[1]
        if cov is None:
            return self._solver.marginal_covariance(name)
        i = 6 * list(self._names).index(name)
        return cov[i:i + 6, i:i + 6]

    def information(self) -> np.ndarray:
        """ISAM2's current joint information of the estimated parameters (the unknowns' 6
        columns each in ``model.unknowns`` order, then the scale when estimated): the inverse
        of their joint marginal covariance, over every measurement added (what a planner
        starts from: axbycz.planning.planner.next_best)."""
        self._require_ready()
        assert self._solver is not None
        info = self._with_pending()[2]
        return self._solver.joint_information(self._names) if info is None else info

    @property
    def drift(self) -> Finding | None:
        """A warning when ISAM2's estimate has left the reference calibration's confidence region
        (axbycz.verification.drift at ``drift_alpha``), else None (also without a reference or
        while not ready)."""
        if self.reference is None or self._solver is None:
            return None
        return drift(self.reference, self.estimates, self.covariance, self.drift_alpha)[1]

    @blas_limited
    def result(self) -> CalibrationResult:
        """The full CalibrationResult of all data so far: calibrate() from the current estimate
        (estimates, covariances, noise, residuals, diagnostics; with a reference, its drift
        warning when the batch estimate has left the reference's confidence region);
        DegenerateDataError naming the missing direction while not ready."""
        self._require_ready()
        r = self._calibrate(self.estimates)
        if self.reference is not None:
            moved = drift(self.reference, r.estimates, r.covariance, self.drift_alpha)[1]
            if moved is not None:
                r = dataclasses.replace(r, diagnostics=r.diagnostics.with_warnings([moved]))
        self.last_result = r
        return r
