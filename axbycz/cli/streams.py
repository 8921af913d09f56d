"""``axbycz calibrate --stream NAME=FILE ...``: timestamped streams (B the sensor clock) -> the
library's calibrate_streams -> the report and the result file.
"""
from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from axbycz.cli.common import (EXIT_NO_CONVERGENCE, EXIT_OK, UsageError, check_outputs, emit_result, print_report,
                               progress, write_page)
from axbycz.cli.args import fit_options, guesses, parse_noise, truth_for

__all__ = ["calibrate_streams_command"]


def _time_offset_arg(text):
    """--time-offset: 'estimate', one value for every robot stream, A=v,C=w (seconds), or
    'estimate:A=v,C=w' (estimated, starting there): (offset, start or None)."""
    if text in (None, "estimate"):
        return text, None
    if text.startswith("estimate:"):
        start = _fixed_offsets(text[len("estimate:"):])
        if not isinstance(start, dict):
            raise UsageError(f"--time-offset: expected estimate:A=SECONDS,C=SECONDS, got {text!r}")
        return "estimate", start
    return _fixed_offsets(text), None


def _fixed_offsets(text):
    try:
        if "=" not in text:
            return float(text)
        out = {}
        for part in text.split(","):
            name, _, v = part.partition("=")
            if name not in ("A", "C"):
                raise ValueError
            out[name] = float(v)
        return out
    except ValueError:
        raise UsageError(f"--time-offset: expected 'estimate', SECONDS, A=SECONDS,C=SECONDS or "
                         f"estimate:A=SECONDS,C=SECONDS, got {text!r}") from None


def calibrate_streams_command(args, out):
    """--stream NAME=SPEC ...: timestamped streams, B the sensor clock."""
    import axbycz
    from axbycz.io.result_files import result_to_dict
    from axbycz.streams.stream_calibration import calibrate_streams
    t0 = time.perf_counter()
    specs = {}
    for item in args.stream:
        name, eq, spec = item.partition("=")
        if not eq or name not in ("A", "B", "C") or not spec:
            raise UsageError(f"--stream: expected NAME=FILE or NAME=BAG:TOPIC with NAME in A/B/C, got {item!r}")
        if name in specs:
            raise UsageError(f"--stream: {name} given twice")
        specs[name] = spec
    if "B" not in specs:
        raise UsageError("--stream: the sensor stream B (the clock) is needed")
    if getattr(args, "correspondence", "known") == "unknown":
        raise UsageError("--correspondence unknown applies to pose files: streams are paired by their time stamps")
    if args.method == "fixed":
        raise UsageError("--method fixed holds every unknown at the guess, but the streams' clock offsets are "
                         "estimated (give pose files to evaluate a calibration: axbycz verify)")
    offset, start = ("estimate", None) if args.time_offset is None else _time_offset_arg(args.time_offset)
    if isinstance(offset, float):
        offset = {k: offset for k in specs if k != "B"}
    noise = parse_noise(args.noise, tuple(specs))
    kw = fit_options(args)
    kw.update({f"cov_{k}": v for k, v in noise.items()})
    guess = guesses(args)
    if guess:
        kw["guess"] = guess
    if getattr(args, "scale", None):
        kw["scale"] = args.scale
    inputs = [v.split(":")[0] for v in specs.values()]
    fmt = check_outputs(args, inputs)
    report_to = sys.stderr if (args.out == "-" or (args.format and not args.out)) else out
    truth = truth_for(args)
    from axbycz.streams.pose_streams import read_stream
    streams = {k: read_stream(v) for k, v in specs.items()}
    for name in dict.fromkeys(getattr(args, "invert", None) or []):
        if name not in streams:
            raise UsageError(f"--invert: {name} is not one of the streams ({', '.join(streams)})")
        s = streams[name]
        streams[name] = dataclasses.replace(s, poses=np.linalg.inv(s.poses),
                                            notes=s.notes + [f"{name} inverted as asked (--invert {name})"])
    with progress(f"calibrating the streams {', '.join(streams)}", args.quiet):
        result = calibrate_streams(streams, time_offset=offset, max_gap_periods=args.max_gap_periods,
                                   offset_start=start, **kw)
    source = ", ".join(f"{k}={v}" for k, v in specs.items())
    print_report(args, result, report_to, source=source, truth=truth)
    if not result.converged:
        print("error: the optimization did not converge; no output written", file=sys.stderr)
        return EXIT_NO_CONVERGENCE
    data = result_to_dict(result, n_measurements=len(result.residuals.whitened), version=axbycz.__version__,
                          extra={"input": source, "elapsed_s": time.perf_counter() - t0})
    emit_result(args, data, fmt, report_to)
    write_page(args, data, None, report_to, result=result)   # (the matched poses are not kept: frames only)
    return EXIT_OK
