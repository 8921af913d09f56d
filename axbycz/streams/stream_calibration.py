"""calibrate_streams(): calibration from unsynchronized, timestamped pose streams.

The sensor stream B is the clock; the robot streams are interpolated at its stamps
(axbycz.streams.pose_streams.synchronize).  With ``time_offset="estimate"`` each robot stream's offset
(seconds added to its stamps to put them on the sensor clock) is initialized by the
cross-correlation of angular speeds (robot-world AXB=Y; AXB=YCZ from zero: its sensor turns with both arms,
so its angular speed is neither arm's) and refined as variables of the graph: a robot pose read
``d`` later moves as ``A(t - d) = A Exp(-d v)`` (v its body velocity on the interpolation
geodesic), a time-shift variable per robot stream in the loop factor (``de/dd = -J_A v``,
axbycz.factors.loop), estimated with X, Y, Z by calibrate()'s pipeline (noise estimation,
robust loss, marginals).  Each round re-synchronizes at the offsets found and calibrates again
(from the previous estimate) until the shift left is below ``OFFSET_TOL``; the offsets' sigmas
are their GTSAM marginals and the unknowns' covariance is marginal over them.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os

import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.engine import GROSS_ADEQUACY_P, GROSS_NOISE_FRACTION, calibrate_shifted, loop_misfit, resolve_params
from axbycz.errors import DataFormatError, DegenerateDataError, ImplausibleDataError
from axbycz.findings import ANYWAY, Fix, refusal
from axbycz.result import CalibrationResult
from axbycz.streams.pose_streams import (MAX_GAP_PERIODS, Stream, correlation_offset, overlap_seconds, read_stream, synchronize,
                            wide_correlation_offset)

__all__ = ["calibrate_streams", "OFFSET_TOL", "MAX_ROUNDS", "ROUND_ITERATIONS"]

#: The offset refinement stops when every offset moves by less than this (s).
OFFSET_TOL = 1e-5
#: At most this many rounds of re-synchronization and calibration.
MAX_ROUNDS = 8
#: Levenberg-Marquardt iterations of a round (the final fit has the caller's max_iterations):
#: rounds near the offsets converge in 2-21, and a clock 0.8 s off is found as before (measured).
ROUND_ITERATIONS = 30


def _problem_of(names) -> str:
    names = set(names)
    if names == {"A", "B", "C"}:
        return "AXB=YCZ"
    if names == {"A", "B"}:
        return "AXB=Y"          # robot-world: B the target in the sensor frame
    raise ValueError(f"streams must be A, B, C (AXB=YCZ) or A, B (robot-world A X B = Y), got {', '.join(sorted(names))}")


@blas_limited
def calibrate_streams(streams: dict, *, time_offset="estimate", max_gap_periods: float = MAX_GAP_PERIODS,
                      max_offset: float = 0.5, offset_start: dict | None = None, **kwargs) -> CalibrationResult:
    """Calibrate from timestamped streams: name ("A", "B", "C"; B the sensor and the clock)
    -> Stream or a file spec for :func:`axbycz.streams.pose_streams.read_stream`.

    B is what the sensor reports in every problem: the target (A, B: the fixed target of the
    robot-world loop A X B = Y, Y = base -> target, as :func:`axbycz.calibration.robot_world`;
    AXB=YCZ: the tool) in the sensor frame.
    A and C are base -> flange.

    time_offset : "estimate", None (0 for every stream) or a dict name -> seconds (the value
        added to that stream's stamps to put them on the sensor clock).
    max_gap_periods : interpolation never bridges a longer gap (in the stream's median periods).
    max_offset : the cross-correlation searches offsets within +- this (s); each round of the
        estimation moves an offset by at most a quarter of it.
    offset_start : with time_offset="estimate", name -> seconds to start the estimation from
        (clocks known roughly, e.g. 1.5 s apart); default 0 (AXB=YCZ) or the cross-correlation
        (robot-world).
    kwargs : as calibrate() (noise, robust, scale, params, ...).

    The result carries ``time_offsets`` (name -> {"value", "sigma"}; sigma None unless
    estimated) and ``sync`` (sensor samples, measurements kept, dropped per stream); with
    estimated offsets the joint covariance ends with their rows (``time_shifts`` order).

    AXB=YCZ streams that are refused as implausible (or as degenerate while their loop misfits
    at GROSS_NOISE_FRACTION of the plausible limits or more), or whose fit the noise model does
    not describe at all with a noise near its limits, are tried with A and B exchanged (the
    sensor's file given as arm 1's), then A and C (the arms' files exchanged): when one fits
    FIT_FACTOR times better, the data are refused with the exchange named (the clocks make it a
    question of the streams, not of the synchronized poses).
    """
    if not isinstance(streams, dict):
        raise TypeError(f"streams must be a dict name -> Stream or file spec, got {type(streams).__name__}")
    for k, v in streams.items():
        if not isinstance(v, (Stream, str, os.PathLike)):
            raise TypeError(f"streams[{k!r}]: expected a Stream or a file spec (a path, or BAG:TOPIC), got "
                            f"{type(v).__name__}")
    streams = {k: (v if isinstance(v, Stream) else read_stream(os.fspath(v))) for k, v in streams.items()}
    check_stamp_units(streams)
    if offset_start is not None:
        robots = set(streams) - {"B"}
        if time_offset != "estimate" or not isinstance(offset_start, dict) or set(offset_start) - robots or \
                not all(isinstance(v, (int, float)) and math.isfinite(v) for v in offset_start.values()):
            raise ValueError(f"offset_start: expected, with time_offset='estimate', a dict of seconds for the robot "
                             f"stream(s) {sorted(robots)}, got {offset_start!r}")
    run = functools.partial(_calibrate_streams, time_offset=time_offset, max_gap_periods=max_gap_periods,
                            max_offset=max_offset, offset_start=offset_start)
    check = _problem_of(streams) == "AXB=YCZ" and kwargs.get("check_plausibility", True)
    given = time_offset if isinstance(time_offset, dict) else {}
    try:
        r = run(streams, **kwargs)
    except ImplausibleDataError as exc:
        if check and exc.cause not in ("swap A B", "swap A C"):
            _refuse_if_exchanged(streams, run, kwargs, None, "; ".join(exc.findings) or str(exc), given,
                                 max_gap_periods)
        if "C" not in streams and exc.cause is None:
            # A and B alone are the robot-world loop: a recording of two arms without arm 2's
            # stream fits no such loop, and only the user knows whether one was left out
            raise ImplausibleDataError(_with_hint(exc.args[0], " With streams A and B only the loop is "
                                                  "robot-world's (A X B = Y, a fixed target): if the target moved on "
                                                  "a second arm, give that arm's stream as C"),
                                       cause=exc.cause, factor=exc.factor, findings=exc.findings) from None
        raise
    except DegenerateDataError:
        # exchanged streams whose loop does not close can also look degenerate (their noise
        # level leaves no direction determined beyond it): named when, as given, they misfit
        # near the plausible limits (where the engine's misspecification diagnosis also looks)
        # and the exchanged ones fit
        if check:
            _refuse_if_exchanged(streams, run, kwargs, None, "refused as degenerate: the loop's misfit as given leaves "
                                 "no direction determined beyond it", given, max_gap_periods,
                                 min_misfit=GROSS_NOISE_FRACTION)
        raise
    if check and _suspect(r, kwargs):
        _refuse_if_exchanged(streams, run, kwargs, r, "the noise model does not describe the residuals at all "
                             f"(adequacy p = {(r.noise.adequacy or {}).get('p_value', 0.0):.2g}) and the noise sits "
                             f"near its limits", given, max_gap_periods)
    return r


def _with_hint(message, hint: str):
    """``message`` (a Finding, kept one so that each audience reads its fixes in its own words, or
    text) with ``hint`` appended."""
    from axbycz.findings import Finding
    if isinstance(message, Finding):
        return Finding(message.template + hint, kind=message.kind, code=message.code, fixes=message.fixes, **message.quantities)
    return f"{message}{hint}"


#: a pose stream sampled more slowly than this (median period, s) is no stream: its stamps are
#: in another unit (a robot controller or a camera reports 10-1000 Hz; interpolating an arm's
#: motion over seconds between samples would mean nothing)
MAX_STREAM_PERIOD_S = 1.0


def check_stamp_units(streams: dict) -> None:
    """DataFormatError naming the stream and the likely unit (milliseconds, microseconds,
    nanoseconds) where a stream's samples are MAX_STREAM_PERIOD_S or more apart: time stamps are
    seconds, and a stream that slow holds a unit mistake (otherwise the offsets come out 1000x
    off, or the streams do not overlap and look degenerate)."""
    for name, s in streams.items():
        if len(s.stamps) < 2:
            continue
        period = s.period
        if period >= MAX_STREAM_PERIOD_S:
            unit, factor = next(((u, f) for u, f in (("nanoseconds", 1e9), ("microseconds", 1e6),
                                                     ("milliseconds", 1e3)) if period >= f / 1000.0),
                                ("milliseconds", 1e3))
            raise DataFormatError(f"stream {name} ({s.source or 'given'}): its samples are {period:.4g} apart "
                                  f"(median), {1.0 / period:.3g} Hz if that were seconds: the stamps look like "
                                  f"{unit} (a pose stream runs at 10-1000 Hz); write them in seconds (divide by "
                                  f"{factor:g})")


def _noise_fraction(r: CalibrationResult, limits) -> float:
    """The largest estimated noise component of ``r`` over its plausible limit."""
    from axbycz.engine.mistakes import noise_fraction

    return noise_fraction(((c["poses"], c["kind"], c["sigma"]) for c in r.noise.components), limits)


def _suspect(r: CalibrationResult, kwargs: dict) -> bool:
    p = (r.noise.adequacy or {}).get("p_value")
    limits = resolve_params(kwargs.get("params"), {}).limits
    return p is not None and p < GROSS_ADEQUACY_P and _noise_fraction(r, limits) >= GROSS_NOISE_FRACTION


#: The exchanged streams get a full calibration only when, synchronized as given, their quick
#: misfit (axbycz.engine.loop_misfit) is this many times smaller than the streams' own: the
#: quick misfit is rough (clock offsets not yet found), the full run decides (FIT_FACTOR).
EXCHANGE_SCREEN = 2.0


def _quick_misfit(streams: dict, offsets: dict, max_gap_periods: float, params) -> float:
    """loop_misfit of AXB=YCZ on the streams synchronized at ``offsets`` (inf if they cannot be)."""
    try:
        sync = synchronize(streams, "B", {k: offsets.get(k, 0.0) for k in streams if k != "B"}, max_gap_periods)
    except ValueError:
        return math.inf
    return loop_misfit("AXB=YCZ", sync.arrays, params)


#: The exchanges tried on refused AXB=YCZ streams: (first, second, what the mistake is, the CLI fix).
_EXCHANGES = (
    ("A", "B", "the sensor's stream given as arm 1's and arm 1's as the sensor's",
     "--stream A=<arm 1's file> --stream B=<the sensor's>"),
    ("A", "C", "arm 2's stream given as arm 1's and arm 1's as arm 2's",
     "--stream A=<arm 1's file> --stream C=<arm 2's>"),
)


def _refuse_if_exchanged(streams: dict, run, kwargs: dict, r: CalibrationResult | None, finding: str,
                         offsets: dict, max_gap_periods: float, min_misfit: float = 0.0) -> None:
    """Refuse naming an exchange of two streams (_EXCHANGES) when the streams exchanged back fit
    FIT_FACTOR times better (a full run, after the quick screen); not at all when the streams as
    given misfit by less than ``min_misfit`` (their quick misfit over the plausible limits)."""
    from axbycz.engine.mistakes import FIT_FACTOR

    params = kwargs.get("params")
    mine = _quick_misfit(streams, offsets, max_gap_periods, params)
    if not mine >= min_misfit:
        return
    limits = resolve_params(params, {}).limits
    for a, b, what, cli in _EXCHANGES:
        other = {**streams, a: streams[b], b: streams[a]}
        theirs = _quick_misfit(other, {a: offsets.get(b, 0.0), b: offsets.get(a, 0.0)} if b != "B" else offsets,
                               max_gap_periods, params)
        if not theirs * EXCHANGE_SCREEN <= mine:
            continue            # the exchange fits no better, even roughly: no full run (seconds)
        try:
            r2 = run(other, **kwargs)
        except (ImplausibleDataError, DegenerateDataError, ValueError):
            continue
        f2 = _noise_fraction(r2, limits)
        f1 = _noise_fraction(r, limits) if r is not None else math.inf
        if f2 > 0 and f1 / f2 < FIT_FACTOR:
            continue
        factor = f1 / f2 if f2 > 0 else math.inf
        fits = (f"{factor:.3g}x better the other way round (noise sigma over its limit)" if math.isfinite(factor)
                else "plausibly the other way round")
        raise ImplausibleDataError(
            refusal("AXB=YCZ: implausible data ({what}). {a} and {b} look exchanged ({how}): the streams fit {fits}; "
                    "exchange them{fix0}. To calibrate anyway pass {fix1}.", "streams-exchanged",
                    Fix("streams", None, python=f" (streams[{a!r}] and streams[{b!r}] exchanged)", cli=f" ({cli})"), ANYWAY, what=finding, a=a, b=b, how=what,
                    fits=fits),
            cause=f"swap {a} {b}", factor=factor, findings=[finding])


def _initial_offset(sensor: Stream, robot: Stream, name: str, max_offset: float) -> tuple:
    """(offset of ``robot``'s clock, a note or None): the angular speeds' cross-correlation
    within +-``max_offset``; where the recordings overlap too little for that window, the clocks
    cannot be that close, so over every shift leaving half the shorter recording overlapping
    (streams.wide_correlation_offset: devices keeping their own time), with a note."""
    overlap = overlap_seconds(sensor, robot)
    if overlap > 2 * max_offset + 2 * max(sensor.period, robot.period):
        return correlation_offset(sensor, robot, max_offset), None
    offset, r = wide_correlation_offset(sensor, robot)
    return offset, (f"the clocks of B and {name} differ by {offset:+.3f} s (their stamps overlap by {overlap:.3g} s, "
                    f"too little for the +-{max_offset:g} s search): aligned by the cross-correlation of their angular "
                    f"speeds over every shift (peak r = {r:.3f}), then estimated")


def _calibrate_streams(streams: dict, *, time_offset="estimate", max_gap_periods: float = MAX_GAP_PERIODS,
                       max_offset: float = 0.5, offset_start: dict | None = None, **kwargs) -> CalibrationResult:
    """The calibration of :func:`calibrate_streams` on streams already read."""
    problem = _problem_of(streams)
    notes = [n for s in streams.values() for n in s.notes]
    robots = [k for k in streams if k != "B"]
    if time_offset is None:
        offsets = {k: 0.0 for k in robots}
    elif isinstance(time_offset, dict):
        bad = set(time_offset) - set(robots)
        if bad:
            raise ValueError(f"time_offset has streams {sorted(bad)}; the robot streams are {robots}")
        offsets = {k: float(time_offset.get(k, 0.0)) for k in robots}
    elif time_offset == "estimate":
        # robot-world: B's angular speed is A's (B = X^-1 A^-1 Y), so their cross-correlation finds the
        # offset; AXB=YCZ: B turns with both arms, its speed is no arm's, so the joint
        # refinement starts from zero (it converges from offsets far beyond the sensor period)
        start = offset_start or {}
        offsets = {}
        for k in robots:
            if k in start:
                offsets[k] = float(start[k])
            elif problem != "AXB=Y":
                offsets[k] = 0.0
            else:
                offsets[k], note = _initial_offset(streams["B"], streams[k], k, max_offset)
                notes += [note] if note else []
    else:
        raise ValueError(f"time_offset must be 'estimate', None or a dict of seconds, got {time_offset!r}")
    estimate = time_offset == "estimate"
    if not estimate:
        sync = synchronize(streams, "B", offsets, max_gap_periods)
        # the velocities probe the residuals for a clock offset left unestimated (a warning)
        r = calibrate_shifted(problem, sync.arrays, sync.velocities, estimate=False, **kwargs)
        return dataclasses.replace(
            r, time_offsets={k: {"value": offsets[k], "sigma": None} for k in robots}, sync=sync.report(),
            diagnostics=r.diagnostics.with_notes(notes))
    # the offsets are graph variables (time shifts of the robot poses through their velocities,
    # axbycz.factors.loop.LoopModel.shifted); each round re-synchronizes at the offsets found,
    # so the first-order shift stays small.  While they are being found the loop may misfit
    # beyond any plausible noise, which also widens every sigma and the noise's share of the
    # information: the plausibility and determinacy checks apply to the final fit only.  A round
    # only moves the offsets (by at most max_offset / 4), so its optimization stops at
    # ROUND_ITERATIONS: near the offsets a round converges in fewer, far from them more
    # iterations move them no further than the clip
    given = kwargs.get("max_iterations", ROUND_ITERATIONS)
    guess = kwargs.pop("guess", None)
    relaxed = {**kwargs, "check_plausibility": False, "determinacy_alpha": 1.0, "profile_factor": float("inf"),
               "max_sigma_rot": float("inf"), "max_sigma_trans": float("inf"),
               "max_iterations": min(given, ROUND_ITERATIONS) if isinstance(given, int) else given}
    for k in range(MAX_ROUNDS):
        sync = synchronize(streams, "B", offsets, max_gap_periods)
        # robot-world: the correlation puts the offsets within a few ms, so data no fit can make
        # plausible (an inverted pose, the wrong streams) are refused in the first round, by the
        # screen at the initial estimate, not after every round
        screen = k == 0 and problem == "AXB=Y" and kwargs.get("check_plausibility", True)
        r = calibrate_shifted(problem, sync.arrays, sync.velocities, guess=guess,
                               **({**relaxed, "check_plausibility": True} if screen else relaxed))
        guess = dict(r.estimates)
        shifts = r.time_shifts or {}
        step = {k: float(np.clip(shifts[k]["value"], -max_offset / 4, max_offset / 4)) for k in robots}
        offsets = {k: offsets[k] + step[k] for k in robots}
        if max(abs(v) for v in step.values()) < OFFSET_TOL:
            break
    sync = synchronize(streams, "B", offsets, max_gap_periods)
    try:
        r = calibrate_shifted(problem, sync.arrays, sync.velocities, guess=guess, **kwargs)
    except ImplausibleDataError as exc:
        if exc.cause is None and problem == "AXB=YCZ":
            # no mistake named: the offsets may lie beyond what the rounds reach from zero
            reached = ", ".join(f"{k} {1e3 * offsets[k]:+.0f} ms" for k in robots)
            where = "from the start given" if offset_start else "from zero"
            raise ImplausibleDataError(refusal(
                "{refusal} The clock offsets were searched {where} (reached {reached}; they move at most {reach:g} s "
                "in {rounds} rounds): if the clocks differ by more, start the search near them ({fix}).",
                "clock-search", Fix("offset_start", None, python="offset_start={'A': seconds, 'C': seconds}",
                                    cli="--time-offset estimate:A=SECONDS,C=SECONDS"),
                refusal=exc.args[0] if exc.args else str(exc), where=where, reached=reached,
                reach=MAX_ROUNDS * max_offset / 4, rounds=MAX_ROUNDS),
                cause=exc.cause, factor=exc.factor, findings=exc.findings) from exc
        raise
    shifts = r.time_shifts or {}
    offsets = {k: offsets[k] + shifts[k]["value"] for k in robots}
    return dataclasses.replace(
        r, time_offsets={k: {"value": offsets[k], "sigma": shifts[k]["sigma"]} for k in robots},
        sync=sync.report(), diagnostics=r.diagnostics.with_notes(notes))
