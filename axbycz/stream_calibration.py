"""calibrate_streams(): calibration from unsynchronized, timestamped pose streams.

The sensor stream B is the clock; the robot streams are interpolated at its stamps
(axbycz.streams.synchronize).  With ``time_offset="estimate"`` each robot stream's offset
(seconds added to its stamps to put them on the sensor clock) is initialized by the
cross-correlation of angular speeds and refined jointly with the unknowns: a robot pose read
at ``t - d`` moves with d as ``A(t - d) = A Exp(-d v)`` (v its body velocity on the
interpolation geodesic), so ``de/dd = -J_A v`` with J_A the loop Jacobian of the measured
pose (axbycz.factors.loop.loop_residuals).  Each round re-synchronizes at the current offsets,
calibrates (from the previous estimate), and takes the Gauss-Newton step of the offsets with
the unknowns profiled out, under the fit's noise model; it stops when the step is below
``OFFSET_TOL``.  The offsets' sigmas come from that joint information, and the unknowns'
covariance is widened by what the offsets' uncertainty adds (``G Sigma_d G^T``,
``G = -Lambda_tt^-1 Lambda_td``), so it stays honest.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from axbycz.calibration import _SPECS, calibrate, calibrate_axyb
from axbycz.factors.loop import SCALE, loop_residuals
from axbycz.factors.measurements import measurement_stack
from axbycz.result import CalibrationResult
from axbycz.residuals import residuals_and_jacobians
from axbycz.streams import MAX_GAP_PERIODS, Stream, correlation_offset, read_stream, synchronize

__all__ = ["calibrate_streams", "OFFSET_TOL", "MAX_ROUNDS"]

#: The offset refinement stops when every offset moves by less than this (s).
OFFSET_TOL = 1e-5
#: At most this many rounds of re-synchronization and calibration.
MAX_ROUNDS = 8


def _problem_of(names) -> str:
    names = set(names)
    if names == {"A", "B", "C"}:
        return "AXB=YCZ"
    if names == {"A", "B"}:
        return "AX=YB"
    raise ValueError(f"streams must be A, B, C (AXB=YCZ) or A, B (AX=YB), got {', '.join(sorted(names))}")


def calibrate_streams(streams: dict, *, time_offset="estimate", max_gap_periods: float = MAX_GAP_PERIODS,
                      max_offset: float = 0.5, **kwargs) -> CalibrationResult:
    """Calibrate from timestamped streams: name ("A", "B", "C"; B the sensor and the clock)
    -> Stream or a file spec for :func:`axbycz.streams.read_stream`.

    time_offset : "estimate", None (0 for every stream) or a dict name -> seconds (the value
        added to that stream's stamps to put them on the sensor clock).
    max_gap_periods : interpolation never bridges a longer gap (in the stream's median periods).
    max_offset : the cross-correlation searches offsets within +- this (s).
    kwargs : as calibrate() (noise, robust, scale, params, ...).

    The result carries ``time_offsets`` (name -> {"value", "sigma"}; sigma None unless
    estimated) and ``sync`` (sensor samples, measurements kept, dropped per stream).
    """
    streams = {k: (v if isinstance(v, Stream) else read_stream(v)) for k, v in streams.items()}
    problem = _problem_of(streams)
    fit = calibrate if problem == "AXB=YCZ" else calibrate_axyb
    robots = [k for k in streams if k != "B"]
    if time_offset is None:
        offsets = {k: 0.0 for k in robots}
    elif isinstance(time_offset, dict):
        bad = set(time_offset) - set(robots)
        if bad:
            raise ValueError(f"time_offset has streams {sorted(bad)}; the robot streams are {robots}")
        offsets = {k: float(time_offset.get(k, 0.0)) for k in robots}
    elif time_offset == "estimate":
        # AX=YB: B's angular speed is A's (B = Y^-1 A X), so their cross-correlation finds the
        # offset; AXB=YCZ: B turns with both arms, its speed is no arm's, so the joint
        # refinement starts from zero (it converges from offsets far beyond the sensor period)
        offsets = ({k: correlation_offset(streams["B"], streams[k], max_offset) for k in robots}
                   if problem == "AX=YB" else {k: 0.0 for k in robots})
    else:
        raise ValueError(f"time_offset must be 'estimate', None or a dict of seconds, got {time_offset!r}")
    estimate = time_offset == "estimate"
    model = _SPECS[problem].model
    guess = None
    sigma: dict = {k: None for k in robots}
    # while the offsets are being found the loop may misfit beyond any plausible noise, which
    # also raises the noise-relative degeneracy floor: both checks apply to the final fit only
    rounds_kw = {**kwargs, "check_plausibility": False, "degeneracy_ratio": 0.0} if estimate else kwargs
    for _ in range(MAX_ROUNDS if estimate else 1):
        sync = synchronize(streams, "B", offsets, max_gap_periods)
        r = fit(*(sync.arrays[m] for m in model.measurements), guess=guess, **rounds_kw)
        guess = {k: v for k, v in r.estimates.items()}
        if not estimate:
            break
        step, cov_d, G = _offset_step(r, sync, robots, model)
        step = np.clip(step, -max_offset / 4, max_offset / 4)      # a trust region per round
        offsets = {k: offsets[k] + float(step[j]) for j, k in enumerate(robots)}
        sigma = {k: float(np.sqrt(max(cov_d[j, j], 0.0))) for j, k in enumerate(robots)}
        if np.max(np.abs(step)) < OFFSET_TOL:
            break
    if estimate:
        sync = synchronize(streams, "B", offsets, max_gap_periods)
        r = fit(*(sync.arrays[m] for m in model.measurements), guess=guess, **kwargs)
        step, cov_d, G = _offset_step(r, sync, robots, model)
        sigma = {k: float(np.sqrt(max(cov_d[j, j], 0.0))) for j, k in enumerate(robots)}
        if r.joint_cov is not None:
            widened = r.joint_cov.copy()
            p = G.shape[0]
            widened[:p, :p] += G @ cov_d @ G.T
            r = dataclasses.replace(r, joint_cov=0.5 * (widened + widened.T))
    return dataclasses.replace(
        r, time_offsets={k: {"value": offsets[k], "sigma": sigma[k]} for k in robots}, sync=sync.report())


def _offset_step(r: CalibrationResult, sync, robots: list, model) -> tuple:
    """(Gauss-Newton step of the offsets, their covariance, G = d theta / d offsets) at the fit
    ``r``, the unknowns profiled out, under r's residual covariances (measurements used)."""
    stack = measurement_stack({m: sync.arrays[m] for m in model.measurements})
    est = dict(r.estimates)
    if r.scale is not None:
        est[SCALE] = r.scale
    e, J = residuals_and_jacobians(model if r.scale is None else _scaled(model), est, stack)
    xs = [r.estimates[k] for k in model.unknowns]
    _, Jm = loop_residuals(model if r.scale is None else _scaled(model), xs, stack, wrt=robots, scale=r.scale)
    Jd = np.stack([-(Jm[k] @ sync.velocities[k][..., None])[..., 0] for k in robots], axis=2)   # (N, 6, D)
    used = r.diagnostics.used if r.diagnostics.used is not None else np.ones(len(e), dtype=bool)
    used = used & ~np.isin(np.arange(len(e)), r.outliers)
    Jall = np.concatenate([J, Jd], axis=2)[used]
    covs = r.residuals.covariances
    if covs is None:
        raise ValueError("the fit has no residual covariances (method='linear'): use method='mle'")
    W = np.linalg.inv(covs[used])
    WJ = W @ Jall
    H = np.einsum("nip,niq->pq", Jall, WJ)
    b = -np.einsum("nip,ni->p", WJ, e[used])
    p = J.shape[-1]
    step = np.linalg.solve(H, b)
    cov = np.linalg.inv(H)
    G = -np.linalg.solve(H[:p, :p], H[:p, p:])
    # the offsets' marginal covariance, and the unknowns' shift per offset
    return step[p:], cov[p:, p:], G


def _scaled(model):
    from axbycz.calibration import _scaled_model
    return _scaled_model(model)
