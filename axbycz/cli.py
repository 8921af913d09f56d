"""The ``axbycz`` command: calibrate, simulate, demo, study.

Exit codes: 0 success; 2 bad usage or bad input (the message names file, line and
column); 3 degenerate data (which unknown, which direction) or too little data for the noise
model; 4 no convergence; 5 implausible data (a noise level no sensor or arm has: a gross
mistake such as an inverted pose, named when it can be found); 130 interrupted (Ctrl-C).
Output files are written only by a successful run, atomically, so a failed run leaves any
existing output untouched.  A run longer than 2 s says so on stderr every 5 s (not with --quiet).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
import time

import numpy as np

from axbycz.cliutil import (EXIT_DEGENERATE, EXIT_IMPLAUSIBLE, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_NO_CONVERGENCE,
                            EXIT_OK, UsageError, check_outputs, emit_result, guard_outputs, parse_prefixes,
                            print_report, progress)
from axbycz.export import CAMERA_FORMAT, DEFAULT_FRAMES, FORMATS as EXPORT_FORMATS

CALIBRATE_EXAMPLES = """examples:
  axbycz calibrate data.csv --out result.json
  axbycz calibrate data.csv --noise medium --robust cauchy --plot residuals.png
  axbycz calibrate data.csv --invert B --covariance sandwich
  axbycz calibrate data.csv --noise A=0.05,0.25 --noise C=0.05,0.25 --noise B=estimate
  axbycz calibrate joints.csv --arm1 ur5 --arm2 panda --encoder-sigma 0.01 --out result.yaml
  axbycz calibrate --corners corners.csv --poses arms.csv --board chessboard:9x6:0.025 --camera cam.yaml

noise: a preset of the seed paper's Table I (low, medium, high: uniform noise, given to the
estimator as its equivalent covariance), or POSE=ROT_DEG,TRANS_MM (1-sigma, isotropic) per pose,
or POSE=estimate; poses not named are noise-free once any is named.  Default: the noise of
every pose (A, B, C) is estimated from the residuals (REML), pooled where the data cannot
separate it.

outliers: by default (--robust auto) gross outliers are found by consensus and a Cauchy fit,
flagged when their whitened residual exceeds the family-wise threshold (chi2_6 quantile
1 - alpha/N, --outlier-alpha 0.01), and left out of the final Gaussian fit; --robust none
keeps every measurement in a Gaussian fit.

exit codes: 0 ok, 2 bad input, 3 degenerate data or too few measurements for the noise model,
4 not converged, 5 implausible data (e.g. an inverted pose: the likely mistake is named;
--invert POSE applies the fix, --no-plausibility calibrates anyway), 130 interrupted.
"""

SIMULATE_EXAMPLES = """examples:
  axbycz simulate --n 50 --noise medium --seed 1 --out data.csv
  axbycz simulate --arm1 ur5 --arm2 panda --joints --encoder-sigma 0.01 --n 40 --out joints.csv
  axbycz simulate --n 30 --outliers 0.1 --out data.json

Writes the dataset (CSV or JSON, by the extension of --out) and the truth next to it
(<out stem>.truth.json: X, Y, Z, arms, noise, seed).
"""


# ------------------------------------------------------------------------------ parsing helpers
def _pose_arg(text: str, what: str) -> np.ndarray:
    from axbycz.io import matrix_from_xyzq
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"{what}: expected x,y,z,qx,qy,qz,qw (m, quaternion), got {text!r}") from None
    if len(v) != 7:
        raise UsageError(f"{what}: expected 7 numbers x,y,z,qx,qy,qz,qw, got {len(v)}")
    q = np.array(v[3:])
    if abs(np.linalg.norm(q) - 1) > 1e-3:
        raise UsageError(f"{what}: the quaternion must have unit norm")
    v[3:] = q / np.linalg.norm(q)
    return matrix_from_xyzq(v)


def parse_noise(items: list | None, poses=("A", "B", "C")) -> dict:
    """--noise values -> {pose: covariance | 'estimate' | None} (empty: estimate the default)."""
    from axbycz.presets import PAPER_LEVELS, isotropic_covariance, paper_covariances
    if not items:
        return {}
    out: dict = {}
    for item in items:
        for part in re.split(r"[;\s]+", item.strip()):
            if not part:
                continue
            if part in PAPER_LEVELS:
                out.update({k: v for k, v in paper_covariances(part).items() if k in poses})
                continue
            name, eq, val = part.partition("=")
            if not eq or name not in poses:
                raise UsageError(f"--noise: expected low|medium|high or POSE=ROT_DEG,TRANS_MM with POSE in "
                                 f"{'/'.join(poses)}, got {part!r}")
            if val == "estimate":
                out[name] = "estimate"
                continue
            try:
                rot_deg, trans_mm = (float(x) for x in val.split(","))
            except ValueError:
                raise UsageError(f"--noise {part}: expected ROT_DEG,TRANS_MM (two numbers)") from None
            if rot_deg < 0 or trans_mm < 0:
                raise UsageError(f"--noise {part}: sigmas must be non-negative")
            out[name] = isotropic_covariance(np.radians(rot_deg), trans_mm * 1e-3)
    return out


def _line_hint(msg: str, ds) -> str:
    """Append the file line to 'B[3]'-style measurement references (CSV inputs)."""
    if ds.line_of(0) is None:
        return msg

    def sub(m):
        i = int(m.group(2))
        return f"{m.group(0)} (line {ds.line_of(i)})" if i < len(ds) else m.group(0)
    return re.sub(r"\b(A|B|C|q1|q2)\[(\d+)\]", sub, msg)


# ------------------------------------------------------------------------------ commands
def _fit_options(args) -> dict:
    """calibrate() keywords from the common options (robust, method, covariance, ...)."""
    kw = dict(robust=None if args.robust == "none" else args.robust, method=args.method,
              covariance=args.covariance, noise_model=args.noise_model, outlier_alpha=args.outlier_alpha,
              check_plausibility=not args.no_plausibility)
    if getattr(args, "max_iterations", None) is not None:
        if args.max_iterations < 0:
            raise UsageError("--max-iterations must be >= 0")
        kw["max_iterations"] = args.max_iterations
    return kw


def _special_case(ds, args, problem: str):
    """hand-eye (AX=XB from absolute poses) or robot-world (A X B = Y) on a pose file."""
    from axbycz.handeye import hand_eye, robot_world
    guess = {k: _pose_arg(getattr(args, f"guess_{k}"), f"--guess-{k}")
             for k in "XY" if getattr(args, f"guess_{k}", None)}
    noise = parse_noise(args.noise, ("A", "B"))
    kw = _fit_options(args)
    kw["guess"] = guess or None
    covs = {f"cov_{k}": v for k, v in noise.items()}
    for k, c in ds.covariances.items():
        covs.setdefault(f"cov_{k}", c)
    if getattr(args, "scale", None):
        kw["scale"] = args.scale
    if problem == "hand-eye":
        return hand_eye(ds.poses["A"], ds.poses["B"], pairs=None if args.pairs == "none" else args.pairs,
                        **covs, **kw)
    return robot_world(ds.poses["A"], ds.poses["B"], **covs, **kw)


def _calibrate_dataset(ds, args):
    import axbycz
    guess = {k: _pose_arg(getattr(args, f"guess_{k}"), f"--guess-{k}")
             for k in "XYZ" if getattr(args, f"guess_{k}", None)}
    noise = parse_noise(args.noise, ("B",) if ds.kind == "joints" else ("A", "B", "C"))
    kw = _fit_options(args)
    kw["guess"] = guess or None
    if ds.kind == "joints" and getattr(args, "scale", None):
        raise UsageError("--scale applies to pose files (A, B, C), not to joint readings")
    if ds.kind != "joints":
        given = [f for f, v in (("--encoder-sigma", getattr(args, "encoder_sigma", None)),
                                ("--arm1", getattr(args, "arm1", None)), ("--arm2", getattr(args, "arm2", None)))
                 if v is not None]
        if given:
            raise UsageError(f"{ds.path}: {', '.join(given)} apply to joint readings (columns q1_*, q2_*); this "
                             f"file holds poses")
    if ds.kind == "joints":
        from axbycz.kinematics import Arm
        if not args.arm1 or not args.arm2:
            raise UsageError(f"{ds.path}: joint readings need --arm1 and --arm2 (names: "
                             f"{', '.join(Arm.available())}, or a URDF path)")
        if args.encoder_sigma is None:
            raise UsageError(f"{ds.path}: joint readings need --encoder-sigma DEG (1-sigma per joint)")
        arm1, arm2 = Arm.by_name(args.arm1), Arm.by_name(args.arm2)
        for arm, key in ((arm1, "q1"), (arm2, "q2")):
            got = ds.joints[key].shape[1]
            if got != arm.dof:
                raise UsageError(f"{ds.path}: {got} columns {key}_0..{key}_{got - 1}, but {arm.name} has "
                                 f"{arm.dof} joints")
        return axbycz.calibrate_joints(ds.joints["q1"], ds.poses["B"], ds.joints["q2"], arm1, arm2,
                                       encoder_sigma=np.radians(args.encoder_sigma),
                                       cov_B=noise.get("B", "estimate"), mode=args.encoder_mode,
                                       limits=args.limits, **kw)
    covs = {f"cov_{k}": v for k, v in noise.items()}
    for k, c in ds.covariances.items():
        covs.setdefault(f"cov_{k}", c)
    groups = {g: ds.labels[getattr(args, f"{g}_column")] for g in ("placement", "robot", "tool")
              if getattr(args, f"{g}_column", None)}
    if getattr(args, "correspondence", "known") == "unknown":
        if args.group_column:
            groups["groups"] = ds.labels[args.group_column]
        groups["correspondence"] = "unknown"
    elif getattr(args, "group_column", None):
        raise UsageError("--group-column applies with --correspondence unknown")
    return axbycz.calibrate(ds.poses["A"], ds.poses["B"], ds.poses["C"], **covs, scale=getattr(args, "scale", None),
                            **groups, **kw)


def _apply_inversions(ds, items) -> list:
    """--invert POSE: replace that pose by its inverse in the dataset (in memory)."""
    done: list = []
    for name in items or []:
        if name in done:
            raise UsageError(f"--invert {name} given twice (twice cancels out: give it once, or not at all)")
        if name not in ds.poses or (ds.kind == "joints" and name != "B"):
            raise UsageError(f"--invert: {name} is not a measured pose of this file "
                             f"({'B' if ds.kind == 'joints' else 'A, B, C'})")
        if name in ds.covariances:
            raise UsageError(f"--invert {name}: the file gives covariances of {name}; invert them in the file")
        ds.poses[name] = np.linalg.inv(ds.poses[name])
        done.append(name)
    return done


def _has_pose_columns(path: str, pose: str) -> bool:
    """The CSV's header names columns of ``pose`` (e.g. C_x): a file for another problem."""
    if not path.lower().endswith(".csv"):
        return False
    try:
        with open(path, encoding="utf-8-sig") as f:
            header = f.readline()
    except (OSError, UnicodeDecodeError):
        return False
    return any(c.strip().startswith(f"{pose}_") for c in header.split(","))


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


def _calibrate_streams(args, out):
    """--stream NAME=SPEC ...: timestamped streams, B the sensor clock."""
    import axbycz
    from axbycz.result_io import result_to_dict
    from axbycz.stream_calibration import calibrate_streams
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
    offset, start = ("estimate", None) if args.time_offset is None else _time_offset_arg(args.time_offset)
    if isinstance(offset, float):
        offset = {k: offset for k in specs if k != "B"}
    noise = parse_noise(args.noise, tuple(specs))
    kw = _fit_options(args)
    kw.update({f"cov_{k}": v for k, v in noise.items()})
    if getattr(args, "scale", None):
        kw["scale"] = args.scale
    inputs = [v.split(":")[0] for v in specs.values()]
    fmt = check_outputs(args, inputs)
    report_to = sys.stderr if (args.out == "-" or (args.format and not args.out)) else out
    truth = _truth_for(args)
    from axbycz.streams import read_stream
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
    return EXIT_OK


def cmd_calibrate(args, out=None) -> int:
    out = out or sys.stdout
    import axbycz
    from axbycz.io import load_dataset
    from axbycz.result_io import result_to_dict
    from axbycz.cli_images import cmd_images, uses_images
    if uses_images(args):
        return cmd_images(args, out)
    if getattr(args, "poses", None) or getattr(args, "board", None) or getattr(args, "camera", None):
        raise UsageError("--poses, --board and --camera are for a calibration from images: add --images DIR "
                         "or --corners CSV")
    if getattr(args, "stream", None):
        if args.data:
            raise UsageError("give either a data file or --stream ..., not both")
        return _calibrate_streams(args, out)
    if not args.data:
        raise UsageError("calibrate needs a data file (or --stream NAME=FILE for timestamped streams)")
    if getattr(args, "time_offset", None) is not None:
        raise UsageError("--time-offset applies to --stream inputs")
    t0 = time.perf_counter()
    fmt = check_outputs(args, [args.data] + ([args.truth] if getattr(args, "truth", None) else []))
    from axbycz.export import parse_frames
    try:
        frames = parse_frames(getattr(args, "frames", None))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    # with the result document on stdout, the report goes to stderr
    report_to = sys.stderr if (args.out == "-" or (args.format and not args.out)) else out
    problem = getattr(args, "problem", "AXB=YCZ")
    from axbycz.io import PoseFormat
    try:
        fmt_in = PoseFormat(args.units, args.rotation, args.quat_order)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    group_cols = {g: getattr(args, f"{g}_column", None) for g in ("placement", "robot", "tool")}
    group_cols = {g: c for g, c in group_cols.items() if c}
    if len(group_cols) > 1:
        raise UsageError("give at most one of --placement-column, --robot-column, --tool-column")
    if getattr(args, "group_column", None):
        group_cols["group"] = args.group_column
    ds = load_dataset(args.data, parse_prefixes(args.prefix), ("A", "B", "C") if problem == "AXB=YCZ" else ("A", "B"),
                      fmt_in, tuple(group_cols.values()))
    truth = _truth_for(args)
    inverted = _apply_inversions(ds, getattr(args, "invert", None))
    for name in inverted:
        ds.notes.append(f"{name} inverted as asked (--invert {name})")
    try:
        with progress(f"calibrating {len(ds)} measurements of {ds.path}", args.quiet):
            result = _calibrate_dataset(ds, args) if problem == "AXB=YCZ" else _special_case(ds, args, problem)
    except ValueError as exc:
        msg = str(exc)
        undone = [n for n in inverted if getattr(exc, "cause", None) == f"invert {n}"]
        if undone:
            # the fix named is the inversion the user asked for: the pose was right as given
            n = undone[0]
            msg = (f"implausible data with --invert {n}: the loop fits {exc.factor:.3g}x better without it, "  # type: ignore[attr-defined]
                   f"so {n} was right as given; drop --invert {n}")
        if getattr(exc, "findings", None) is not None and getattr(exc, "cause", None) is None:
            from axbycz.readings import better_euler_sequence
            loop = "AXB=YCZ" if problem == "AXB=YCZ" else "AXB=Y"
            found = better_euler_sequence(ds.path, loop, fmt_in, parse_prefixes(args.prefix), tuple(ds.poses))
            if found is not None:
                msg += (f" The angles fit as Euler sequence {found[0].split(':')[1]!r} ({found[1]:.3g}x better than "
                        f"{fmt_in.rotation.split(':')[1]!r}): pass --rotation {found[0]}")
        if problem != "AXB=YCZ" and getattr(exc, "findings", None) and _has_pose_columns(ds.path, "C"):
            msg += (f" The file also has C columns (a second arm): for two arms use 'axbycz calibrate "
                    f"{ds.path}'")
        msg = msg if msg.startswith(ds.path) else f"{ds.path}: {msg}"
        # hand-eye residuals are motions between rows, not rows: no line hints
        exc.args = (_line_hint(msg, ds) if problem != "hand-eye" else msg,) + exc.args[1:]
        raise
    for w in ds.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if ds.notes:
        result = dataclasses.replace(result, diagnostics=result.diagnostics.with_notes(ds.notes))
    lines = [ds.line_of(i) for i in range(len(ds))] \
        if ds.line_of(0) is not None and problem != "hand-eye" else None
    print_report(args, result, report_to, source=ds.path, lines=lines, truth=truth)
    if not result.converged:
        print("error: the optimization did not converge; no output written", file=sys.stderr)
        return EXIT_NO_CONVERGENCE
    extra = {"input": os.path.basename(ds.path), "elapsed_s": time.perf_counter() - t0, "frames": frames}
    if ds.kind == "joints":
        from axbycz.kinematics import Arm
        arms = {k: Arm.by_name(getattr(args, k)) for k in ("arm1", "arm2")}
        extra["joints"] = {"arm1": {"name": args.arm1, "frame": arms["arm1"].frame},
                           "arm2": {"name": args.arm2, "frame": arms["arm2"].frame},
                           "encoder_sigma_deg": args.encoder_sigma, "encoder_mode": args.encoder_mode}
    data = result_to_dict(result, input_sha256=ds.sha256, n_measurements=len(ds), version=axbycz.__version__,
                          extra=extra, lines=lines)
    emit_result(args, data, fmt, report_to)
    if args.plot:
        from axbycz.plots import plot_residuals
        plot_residuals(result, args.plot, lines=lines)
        if not args.quiet:
            print(f"residual plot written to {args.plot}", file=report_to)
    return EXIT_OK


def _truth_for(args):
    from axbycz.io import read_truth
    path = getattr(args, "truth", None)
    return read_truth(path) if path else None


def truth_path(out: str) -> str:
    from axbycz.io import truth_path as path_of
    return path_of(out)


def cmd_simulate(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.io import truth_path, write_joint_csv, write_pose_csv, write_pose_json, write_truth
    from axbycz.sim.dataset import simulate
    if args.encoder_sigma is not None and not args.joints:
        raise UsageError("--encoder-sigma is the encoder noise of joint readings: add --joints")
    ext = os.path.splitext(args.out)[1].lower()
    if args.joints and ext == ".json":
        raise UsageError("--joints writes CSV only (joint columns q1_*, q2_*)")
    tp = truth_path(args.out)
    guard_outputs({"--out": (args.out, "data"), "its truth": (tp, "truth")}, [])
    if os.path.exists(tp):              # never overwrite another data set's truth
        import json
        try:
            with open(tp) as f:
                owner = json.load(f).get("data")
        except (OSError, ValueError):
            owner = None
        if owner != os.path.basename(args.out):
            raise UsageError(f"{tp} is the truth of {owner or 'another data set'}; choose another --out")
    try:
        sim = simulate(args.n, seed=args.seed, arm1=args.arm1, arm2=args.arm2, noise=args.noise,
                       outliers=args.outliers, joints=args.joints, encoder_sigma_deg=args.encoder_sigma)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.joints:
        write_joint_csv(args.out, sim.q1, sim.B, sim.q2)
    elif ext == ".json":
        write_pose_json(args.out, sim.A, sim.B, sim.C)
    else:
        write_pose_csv(args.out, sim.A, sim.B, sim.C)
    write_truth(truth_path(args.out), sim.X, sim.Y, sim.Z, data=os.path.basename(args.out), **sim.meta)
    print(f"wrote {args.n} measurements to {args.out} and the truth to {truth_path(args.out)}", file=out)
    return EXIT_OK


def demo_files() -> tuple:
    """The bundled default dataset and its truth file."""
    here = os.path.join(os.path.dirname(__file__), "data")
    return os.path.join(here, "default.csv"), os.path.join(here, "default.truth.json")


def cmd_demo(args, out=None) -> int:
    out = out or sys.stdout
    data, truth = demo_files()
    print(f"axbycz demo: two PUMA 560 arms, 50 measurements with the paper's medium noise\n"
          f"(bundled {os.path.relpath(data)}), noise not given: estimated for A, B and C from the residuals.\n",
          file=out)
    argv = ["calibrate", data, "--truth", truth]
    if args.out:
        argv += ["--out", args.out]
    if args.plot:
        argv += ["--plot", args.plot]
    return cmd_calibrate(build_parser().parse_args(argv), out)


STUDY_EXAMPLES = """examples:
  axbycz study                                   # the paper's full grid: 3 levels x N=5..100 x 500 trials
  axbycz study --trials 50 --ns 10,20,60,100 --out results.csv --plot fig2.png
  axbycz study --levels high --methods mle,two_step --jobs 2 --seed 7

Writes a tidy CSV (one row per trial x method x unknown) with the columns
method,level,n,trial,unknown,rot_err_deg,trans_err_mm,crlb_rot_deg,crlb_trans_mm,failed,solve_ms
and prints RMS errors and RMS / bound per cell.
"""


def _int_list(text: str, what: str) -> tuple:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"{what}: expected comma-separated integers, got {text!r}") from None


PLAN_EXAMPLES = """examples:
  axbycz plan --arm1 ur5 --arm2 panda --nominal result.json --n 15 --criterion Y --out plan.csv
  axbycz plan --arm1 puma560 --arm2 puma560 --n 12 --noise medium --fov 70 --range 0.2,1.6 --plot plan.png

Writes the joint configurations (rad) in capture order, q1_0.. and q2_0.., with the predicted
1-sigma of every unknown after each capture (deg, mm: root of the trace of each block of the
Cramer-Rao bound, as in the study).  Without --nominal the bundled default cell's X, Y, Z are used.
"""


def cmd_plan(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.io import write_atomic
    from axbycz.kinematics import Arm
    from axbycz.plan import Camera, plan_poses
    try:
        lo, hi = (float(v) for v in args.range.split(","))
    except ValueError:
        raise UsageError(f"--range: expected MIN,MAX metres, got {args.range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise UsageError(f"--range: expected 0 < MIN < MAX metres, got {args.range!r}")
    if args.arm2 and args.mount is not None:
        raise UsageError("--mount is for a fixed target or camera (without --arm2, AX=YB); with two arms the "
                         "sensor is on arm 1")
    guard_outputs({"--out": (args.out, "table"), "--plot": (args.plot, "plot")}, [args.nominal])
    arm1 = Arm.by_name(args.arm1)
    arm2 = Arm.by_name(args.arm2) if args.arm2 else None
    if args.nominal:
        nominal = args.nominal
    elif arm2 is None:
        raise UsageError("without --arm2 (AX=YB) give --nominal with X and Y")
    else:
        from axbycz.sim.scenario import default_scenario
        nominal = default_scenario(arm1, arm2 or arm1).truth
    noise = parse_noise([args.noise], ("A", "B", "C") if arm2 else ("A", "B")) if args.noise else {}
    if not noise:
        raise UsageError("--noise: give low|medium|high or POSE=ROT_DEG,TRANS_MM for the poses")
    pixels = {}
    if args.camera or args.board:
        if not (args.camera and args.board):
            raise UsageError("planning from pixels needs both --camera FILE and --board SPEC")
        from axbycz.camera import load_camera
        from axbycz.vision import parse_board
        try:
            pixels = dict(intrinsics=load_camera(args.camera), board=parse_board(args.board),
                          pixel_sigma=args.pixel_sigma)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        if pixels["intrinsics"].size is None:
            raise UsageError(f"--camera {args.camera}: the image size (image_width, image_height) is needed to "
                             f"plan views that show the whole board")
    camera = Camera(fov_deg=args.fov, range_m=(lo, hi), max_incidence_deg=args.max_incidence, **pixels)
    plan = plan_poses(arm1, arm2, nominal, args.n, noise, sensor=camera, criterion=args.criterion, seed=args.seed,
                      candidates=args.candidates, mount=args.mount or "eye_in_hand", collision=args.collision)
    for note in plan.notes:
        print(f"warning: {note}", file=sys.stderr)
    unknowns = list(plan.predicted)
    header = [f"q1_{j}" for j in range(plan.q1.shape[1])]
    if plan.q2 is not None:
        header += [f"q2_{j}" for j in range(plan.q2.shape[1])]
    header += [f"{u}_{k}" for u in unknowns for k in ("rot_deg", "trans_mm")]
    rows = []
    for k in range(args.n):
        row = list(plan.q1[k]) + (list(plan.q2[k]) if plan.q2 is not None else [])
        row += [plan.predicted_by_step[k][u][c] for u in unknowns for c in ("rot_deg", "trans_mm")]
        rows.append(",".join(repr(float(v)) for v in row))
    text = ",".join(header) + "\n" + "\n".join(rows) + "\n"
    print(f"axbycz plan: {args.n} captures for {'AXB=YCZ' if arm2 else 'AX=YB'} ({plan.candidates} visible "
          f"candidates, criterion {args.criterion}); predicted 1-sigma after all:", file=out)
    for u, v in plan.predicted.items():
        print(f"   {u}: {v['rot_deg']:.4g} deg, {v['trans_mm']:.4g} mm", file=out)
    if args.out:
        write_atomic(args.out, text)
        print(f"plan written to {args.out}", file=out)
    else:
        print(text, file=out, end="")
    if args.plot:
        from axbycz.plots import plot_plan
        plot_plan(plan, args.plot, arm1=arm1, arm2=arm2, nominal=nominal, noise=noise, camera=camera, seed=args.seed,
                  mount=args.mount or "eye_in_hand", collision=args.collision)
        print(f"plot written to {args.plot}", file=out)
    return EXIT_OK


def cmd_export(args, out=None) -> int:
    """Write one calibrated transform in a robot format: to --out, or to stdout (nothing else)."""
    out = out or sys.stdout
    from axbycz.export import export_transform, frames_of, parse_frames
    from axbycz.io import write_atomic
    from axbycz.result_io import load_result
    guard_outputs({"--out": (args.out, None)}, [args.result])
    stored = load_result(args.result)
    if args.to == CAMERA_FORMAT:
        from axbycz.export import export_camera
        text = export_camera(stored.data, args.result)
        write_atomic(args.out, text) if args.out else out.write(text)
        return EXIT_OK
    if args.unknown not in stored.unknowns:
        raise UsageError(f"{args.result}: no unknown {args.unknown} (unknowns: {', '.join(stored.unknowns)})")
    frames = frames_of(stored.data, args.result)
    if args.frames:
        frames.update({k: v for k, v in parse_frames(args.frames).items()
                       if f"{k}=" in args.frames})
    text = export_transform(stored.pose(args.unknown), args.unknown, args.to, frames, stored.data.get("problem"))
    if args.out:
        write_atomic(args.out, text)
    else:
        out.write(text)
    return EXIT_OK


BATCH_EXAMPLES = """examples:
  axbycz batch cells/*.csv --out-dir results --jobs 2
  axbycz batch cells/*.csv --out-dir results --executor dask --scheduler tcp://10.0.0.5:8786 \\
      --calibrate-options '--noise medium'

Calibrates each file as 'axbycz calibrate FILE --quiet --out DIR/<stem>.json [--calibrate-options]'
and writes DIR/summary.csv (file, status, exit_code, message, residual_rms_whitened, the largest
1-sigma of each unknown in deg and mm).  A bad file never stops the rest; the command exits 0 when
every file calibrated, 1 otherwise.
"""


def cmd_batch(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.batch import run_batch, summary_csv
    from axbycz.io import write_atomic
    if os.path.exists(args.out_dir) and not os.path.isdir(args.out_dir):
        raise UsageError(f"--out-dir {args.out_dir}: a file, not a folder")
    stems = [os.path.splitext(os.path.basename(f))[0] for f in args.files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise UsageError(f"files with the same name would share a result: {', '.join(dup)}")
    outputs = {"summary": (os.path.join(args.out_dir, "summary.csv"), "table")}
    outputs.update({f"result of {f}": (os.path.join(args.out_dir, s + ".json"), "result")
                    for f, s in zip(args.files, stems)})
    os.makedirs(args.out_dir, exist_ok=True)
    if not os.access(args.out_dir, os.W_OK):
        raise UsageError(f"{args.out_dir}: not a writable folder")
    guard_outputs(outputs, args.files)
    import shlex
    options = shlex.split(args.calibrate_options)
    rows, complete = run_batch(args.files, args.out_dir, batch_calibrate_file, options, jobs=args.jobs,
                               executor=args.executor, scheduler=args.scheduler)
    path = os.path.join(args.out_dir, "summary.csv")
    write_atomic(path, summary_csv(rows))
    if not complete:
        done = sum(r["status"] != "interrupted" for r in rows)
        print(f"interrupted: {done} of {len(rows)} files finished; {path} lists them (the others "
              f"'interrupted')", file=sys.stderr)
        return EXIT_INTERRUPTED
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"{len(rows) - len(bad)} of {len(rows)} calibrated; summary in {path}", file=out)
    for r in bad:
        print(f"   {r['file']}: exit {r['exit_code']}: {r['message']}", file=out)
    return EXIT_OK if not bad else 1


def cmd_study(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.io import write_atomic
    from axbycz.sim.study import StudyConfig, format_summary, plot_study, rows_to_csv, run_study, summarize
    cfg = StudyConfig(trials=args.trials, ns=_int_list(_joined(args.ns), "--ns"),
                      levels=tuple(_joined(args.levels).split(",")), methods=tuple(_joined(args.methods).split(",")),
                      seed=args.seed, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler)
    guard_outputs({"--out": (args.out, "table"), "--plot": (args.plot, "plot")}, [])
    total = cfg.trials * len(cfg.ns) * len(cfg.levels)
    bar = _progress_bar(total, args.quiet)
    t0 = time.perf_counter()
    rows = run_study(cfg, progress=bar.update if bar else None)
    elapsed = time.perf_counter() - t0
    if bar:
        bar.close()
    summary = summarize(rows)
    if args.out:
        write_atomic(args.out, rows_to_csv(rows))
    print(format_summary(summary, ns=set(_int_list(_joined(args.summary_ns), "--summary-ns")) or None), file=out)
    per: dict[str, list] = {}
    for r in rows:
        per.setdefault(r["method"], []).append(r["solve_ms"])
    print(f"\n{total} trials in {elapsed:.1f} s ({cfg.jobs or os.cpu_count()} jobs); mean solve time per method: "
          + ", ".join(f"{m} {np.mean(v):.2f} ms" for m, v in per.items()), file=out)
    if args.out:
        print(f"rows written to {args.out}", file=out)
    if args.plot:
        plot_study(rows, args.plot)
        print(f"figure written to {args.plot}", file=out)
    return EXIT_OK


def _progress_bar(total: int, quiet: bool):
    """A tqdm bar on stderr updated with absolute counts (None when quiet or tqdm is missing)."""
    if quiet:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None

    class _Bar:
        def __init__(self):
            self.bar = tqdm(total=total, unit="trial", file=sys.stderr, smoothing=0.05)

        def update(self, done, _total):
            self.bar.update(done - self.bar.n)

        def close(self):
            self.bar.close()
    return _Bar()


# ------------------------------------------------------------------------------ parser
def _add_calibrate_parser(sub, name: str, help_text: str, epilog: str, problem: str) -> None:
    """The options of calibrate (problem "AXB=YCZ", also streams and joint readings) and of the
    pose-file special cases hand-eye and robot-world (same report, result file, noise options,
    exit codes)."""
    full = problem == "AXB=YCZ"
    poses = ("A", "B", "C") if full else ("A", "B")
    unknowns = {"AXB=YCZ": "XYZ", "hand-eye": "X", "robot-world": "XY"}[problem]
    c = sub.add_parser(name, help=help_text, epilog=epilog, formatter_class=_Help)
    c.add_argument("data", nargs="?", help="CSV (poses or joint readings) or JSON measurement file")
    if full:
        c.add_argument("--stream", action="append", metavar="NAME=SPEC",
                       help="timestamped stream of pose NAME (A, B, C; B the sensor clock): a TUM file, a "
                            "stamped CSV, or BAG:TOPIC[#CHILD_FRAME]; repeatable (A, B, C: AXB=YCZ; A, B: AX=YB)")
        c.add_argument("--time-offset", metavar="estimate|S|A=S,C=S|estimate:A=S,C=S",
                       help="with --stream: seconds added to a robot stream's stamps to put them on the sensor "
                            "clock, or 'estimate' (default), or 'estimate:A=S,C=S' to estimate them starting "
                            "there (clocks known roughly)")
        c.add_argument("--max-gap-periods", type=_ranged(float, 0, lo_open=True), default=3.0, metavar="K",
                       help="with --stream: never interpolate across a gap longer than K periods (default 3)")
    c.add_argument("--out", help="result file (.json or .yaml; '-' for stdout); written only on success")
    c.add_argument("--quiet", action="store_true", help="no report (warnings and errors still on stderr)")
    c.add_argument("--frames", metavar="ROLE=NAME,...",
                   help="frame names kept in the result for exports (roles base1, flange1, sensor, base2, "
                        "flange2, tool; default: the role names)")
    c.add_argument("--format", choices=["json", "yaml"], help="result format (default: by the extension)")
    c.add_argument("--noise", action="append", metavar="SPEC", help="measurement noise (see below); repeatable")
    if full:
        c.add_argument("--encoder-sigma", type=_SIGMA, metavar="DEG",
                       help="joint-encoder 1-sigma in degrees (the API's encoder_sigma is in radians)")
        c.add_argument("--encoder-mode", choices=["propagated", "joint_space"], default="propagated",
                       help="encoder noise propagated to the flange poses, or joint angles as graph variables")
        c.add_argument("--limits", choices=["refuse", "warn", "ignore"], default="refuse",
                       help="joint readings outside the limits (default: refuse)")
        c.add_argument("--arm1", help="arm 1 (sensor): example-robot-data name, puma560, or URDF path[:frame]")
        c.add_argument("--arm2", help="arm 2 (tool): as --arm1")
    for k in unknowns:
        c.add_argument(f"--guess-{k}", metavar="x,y,z,qx,qy,qz,qw", help=f"initial guess of {k} (m, quaternion)")
    c.add_argument("--robust", choices=["auto", "cauchy", "huber", "none"], default="auto",
                   help="outlier handling (default auto: consensus + Cauchy, then flagged measurements left out)")
    c.add_argument("--outlier-alpha", type=_ranged(float, 0, 1, lo_open=True, hi_open=True), default=0.01, metavar="A",
                   help="family-wise false-flag rate on clean data (default 0.01)")
    c.add_argument("--covariance", choices=["model", "sandwich"], default="model",
                   help="reported covariance: the noise model's, or the Huber-White sandwich (default model)")
    c.add_argument("--noise-model", choices=["isotropic", "per_axis", "camera"], default="isotropic",
                   help="estimated noise: isotropic per pose, per axis for the sensor B, or camera: B's noise "
                        "shaped as PnP's (rotation and lateral translation growing with the distance, depth "
                        "with its square) (default isotropic)")
    c.add_argument("--invert", action="append", choices=list(poses), metavar="POSE",
                   help="use POSE^-1 instead of POSE (repeatable): the fix for an inverted pose")
    c.add_argument("--no-plausibility", action="store_true",
                   help="do not refuse noise levels no sensor or arm has (exit 5 otherwise)")
    c.add_argument("--scale", choices=["estimate"],
                   help="B's translations known up to a scale (e.g. monocular visual odometry): estimate it")
    c.add_argument("--method", choices=["mle", "linear"], default="mle",
                   help="maximum likelihood on the factor graph, or the paper's linear method")
    c.add_argument("--max-iterations", type=_ranged(int, 0), metavar="K", help="Levenberg-Marquardt iteration limit (default 100)")
    c.add_argument("--plot", metavar="PNG", help="write a residual plot (needs matplotlib)")
    c.add_argument("--prefix", action="append", metavar="POSE=PREFIX",
                   help="read pose POSE from columns PREFIX_x.. (default: the pose's name)")
    c.add_argument("--units", choices=["m", "mm"], default="m", help="translations in the file")
    if full:
        c.add_argument("--placement-column", metavar="NAME",
                       help="a column labelling robot 2's base placement: one Y per label, X and Z shared")
        c.add_argument("--robot-column", metavar="NAME",
                       help="a column labelling the robot: one Y and one Z per label, X shared")
        c.add_argument("--tool-column", metavar="NAME", help="a column labelling the tool: one Z per label")
        c.add_argument("--correspondence", choices=["known", "unknown"], default="known",
                       help="unknown: the rows of B are not paired with those of A and C within each group of "
                            "--group-column (one arm still per group); the pairing is recovered from the motions")
        c.add_argument("--group-column", metavar="NAME",
                       help="with --correspondence unknown: the column labelling the records of one arm-still group "
                            "(default: runs of consecutive records with one arm still, read from the data)")
    c.add_argument("--rotation", default="quat", metavar="quat|rotvec[:deg]|euler:SEQ[:deg]",
                   help="rotation columns: P_qx..P_qw, P_rx..P_rz (rotation vector, rad: UR), or P_e1..P_e3 "
                        "(Euler angles in scipy's sequence SEQ, e.g. euler:ZYX:deg for KUKA A, B, C)")
    c.add_argument("--quat-order", choices=["xyzw", "wxyz"],
                   help="positional quaternion columns P_q1..P_q4 in this order (ABB: wxyz)")
    if problem == "hand-eye":
        c.add_argument("--pairs", choices=["none", "disjoint", "consecutive", "all"], default="none",
                       help="none: every pose in the robot-world loop A X B = Y, the target pose a second "
                            "unknown (honest covariance, every pose used once); or the motions between poses "
                            "0-1, 2-3, ... (disjoint: honest), consecutive poses or all pairs (optimistic "
                            "covariance)")
    c.add_argument("--truth", metavar="JSON", help="a truth file (from simulate) to report errors against")
    from axbycz.cli_images import add_image_options
    add_image_options(c, full)
    c.set_defaults(func=cmd_calibrate, problem=problem)


HANDEYE_EXAMPLES = """examples:
  axbycz hand-eye poses.csv --out x.json             # columns A_* (base->flange), B_* (target in the camera)
  axbycz hand-eye --images shots/ --poses robot.csv --board chessboard:9x6:0.025 --out x.json
  axbycz robot-world --corners corners.csv --poses robot.csv --board chessboard:9x6:0.025 --camera cam.yaml
  axbycz hand-eye poses.csv --pairs all --noise B=0.05,0.3
  axbycz robot-world poses.csv --out xy.json         # X = flange->camera, Y = base->target

The same columns as calibrate's files with the same meaning: A_x..A_qw the flange in the robot's
base frame, B_x..B_qw the target in the sensor frame (OpenCV's target2cam, solvePnP's output).
"""


def _ranged(kind, lo=None, hi=None, *, lo_open=False, hi_open=False):
    """An argparse type: ``kind`` (int or float) within [lo, hi] (open ends where asked), its
    error naming the range."""
    lo_s = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
    hi_s = "" if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
    what = " and ".join(x for x in (lo_s, hi_s) if x)

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        ok = (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or (v < hi if hi_open else v <= hi))
        if not ok or (kind is float and not np.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return v
    parse.__name__ = kind.__name__            # argparse names the type in its messages
    return parse


_COUNT = _ranged(int, 1)                      # measurements, captures, trials, workers, iterations
_SEED = _ranged(int, 0)
_SIGMA = _ranged(float, 0, lo_open=True)


class _Help(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Examples kept as written; every option's default shown."""


def _joined(value) -> str:
    """A list option given as '--ns 10 20' or '--ns 10,20' (or both) -> '10,20'."""
    if isinstance(value, (list, tuple)):
        return ",".join(v.strip(",") for v in value if v.strip(","))
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="axbycz", description="Simultaneous hand-eye (X), robot-robot (Y) and "
                                "tool-flange (Z) calibration: A X B = Y C Z.",
                                epilog="Run 'axbycz COMMAND --help' for each command's options and examples.")
    from axbycz import __version__
    p.add_argument("--version", action="version", version=f"axbycz {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    _add_calibrate_parser(sub, "calibrate", "calibrate from a file of measurements", CALIBRATE_EXAMPLES, "AXB=YCZ")
    _add_calibrate_parser(sub, "hand-eye", "hand-eye X (AX=XB) from absolute poses A (base->flange), B (target "
                          "in the sensor frame)", HANDEYE_EXAMPLES, "hand-eye")
    _add_calibrate_parser(sub, "robot-world", "robot-world X and Y (A X B = Y) from poses A (base->flange), B "
                          "(target in the sensor frame)", HANDEYE_EXAMPLES, "robot-world")

    s = sub.add_parser("simulate", help="write a simulated dataset and its truth",
                       epilog=SIMULATE_EXAMPLES, formatter_class=_Help)
    s.add_argument("--arm1", default="puma560", help="arm holding the sensor (example-robot-data name or URDF)")
    s.add_argument("--arm2", default="puma560", help="arm holding the tool")
    s.add_argument("--n", type=_COUNT, default=50, help="measurements")
    s.add_argument("--noise", choices=["none", "low", "medium", "high"], default="medium",
                   help="the paper's Table I level on A, B and C")
    s.add_argument("--seed", type=_SEED, default=0, help="seed of every random draw")
    s.add_argument("--joints", action="store_true", help="write joint readings (q1_*, q2_*) instead of A and C")
    s.add_argument("--encoder-sigma", type=_SIGMA, metavar="DEG", help="encoder noise for --joints (degrees)")
    s.add_argument("--outliers", type=_ranged(float, 0, 1, hi_open=True), default=0.0, metavar="FRACTION", help="corrupt this fraction of B")
    s.add_argument("--out", required=True, help="data file (.csv or .json); the truth goes to <stem>.truth.json")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="calibrate the bundled default dataset and compare with its truth",
                       epilog="example:\n  axbycz demo --out demo_result.json",
                       formatter_class=_Help)
    d.add_argument("--out", help="also write the result file")
    d.add_argument("--plot", metavar="PNG")
    d.set_defaults(func=cmd_demo)

    pl = sub.add_parser("plan", help="plan which poses to capture (from the Cramer-Rao bound)",
                        epilog=PLAN_EXAMPLES, formatter_class=_Help)
    pl.add_argument("--arm1", default="puma560", help="arm holding the sensor (example-robot-data name or URDF)")
    pl.add_argument("--arm2", default="puma560", help="arm holding the target/tool ('' for a fixed target: AX=YB)")
    pl.add_argument("--nominal", metavar="RESULT", help="a result file with X, Y, Z (default: the bundled cell)")
    pl.add_argument("--n", type=_COUNT, default=15, help="captures to plan")
    pl.add_argument("--noise", default="medium", help="low|medium|high or POSE=ROT_DEG,TRANS_MM (repeatable via ;)")
    pl.add_argument("--criterion", choices=["D", "X", "Y", "Z"], default="D")
    pl.add_argument("--fov", type=_ranged(float, 0, 180, lo_open=True, hi_open=True), default=70.0, metavar="DEG", help="camera field of view (full angle)")
    pl.add_argument("--range", default="0.2,1.6", metavar="MIN,MAX", help="target distance range (m)")
    pl.add_argument("--max-incidence", type=_ranged(float, 0, 90, lo_open=True), default=60.0, metavar="DEG")
    pl.add_argument("--candidates", type=_COUNT, default=5000, help="visible candidates to choose from")
    pl.add_argument("--camera", metavar="FILE", help="with --board: plan from pixels (intrinsics: camera_info / "
                    "OpenCV YAML; B's noise from the board's corners, views that show the whole board)")
    pl.add_argument("--board", metavar="SPEC", help="the target, e.g. chessboard:9x6:0.025 (with --camera)")
    pl.add_argument("--pixel-sigma", type=_ranged(float, 0, lo_open=True), default=0.3, metavar="PX",
                    help="with --camera/--board: the corners' 1-sigma noise (default 0.3 px)")
    pl.add_argument("--collision", action="store_true",
                    help="reject self- and arm-arm collisions (URDF collision geometry; not for DH arms)")
    pl.add_argument("--mount", choices=["eye_in_hand", "eye_to_hand"],
                    help="without --arm2 (AX=YB): sensor on the arm and a fixed target, or the reverse "
                         "(default eye_in_hand)")
    pl.add_argument("--seed", type=_SEED, default=0)
    pl.add_argument("--out", help="CSV of the plan (default: stdout)")
    pl.add_argument("--plot", metavar="PNG", help="predicted sigma vs captures, plan against random visible poses")
    pl.set_defaults(func=cmd_plan)

    ex = sub.add_parser("export", help="write a calibrated transform for ROS, a URDF, easy_handeye or OpenCV",
                        formatter_class=_Help)
    ex.add_argument("result", help="a result file of axbycz calibrate (.json or .yaml)")
    ex.add_argument("--to", required=True, choices=list(EXPORT_FORMATS) + [CAMERA_FORMAT],
                    help="output format (camera-info: the intrinsics of a calibration from images, ROS YAML)")
    ex.add_argument("--unknown", default="X", metavar="X|Y|Z|Y[label]",
                    help="X = flange1 -> sensor, Y = base1 -> base2 (robot-world, AX=YB: base1 -> target), "
                         "Z = flange2 -> tool; a group's by its name in the result (e.g. Y[left])")
    ex.add_argument("--frames", help="override frame names: ROLE=NAME,... (roles " + ", ".join(DEFAULT_FRAMES)
                    + "; default: the result file's)")
    ex.add_argument("--out", help="output file (default: stdout, nothing else written there)")
    ex.set_defaults(func=cmd_export)

    b = sub.add_parser("batch", help="calibrate many data sets (a fleet), a result each and a summary",
                       epilog=BATCH_EXAMPLES, formatter_class=_Help)
    b.add_argument("files", nargs="+", help="data files (as calibrate reads them)")
    b.add_argument("--out-dir", required=True, help="folder for <stem>.json and summary.csv")
    b.add_argument("--jobs", type=_COUNT, default=None, help="parallel calibrations (default: all cores)")
    b.add_argument("--executor", choices=["processes", "dask"], default="processes",
                   help="this machine's processes, or dask.distributed (extra 'dask')")
    b.add_argument("--scheduler", metavar="ADDR", help="with --executor dask: a scheduler address "
                                                       "(default: a local cluster)")
    b.add_argument("--calibrate-options", default="", metavar="'OPTIONS'",
                   help="options for every calibrate, quoted as one argument, e.g. '--noise medium'")
    b.set_defaults(func=cmd_batch)

    st = sub.add_parser("study", help="rerun the seed paper's simulation study (Fig. 2) with our MLE and the bound",
                        epilog=STUDY_EXAMPLES, formatter_class=_Help)
    st.add_argument("--trials", type=_COUNT, default=500, help="data sets per (level, N)")
    st.add_argument("--ns", nargs="+", default=",".join(str(n) for n in range(5, 101, 5)),
                    help="numbers of measurements: '10 20 30' or '10,20,30'")
    st.add_argument("--levels", nargs="+", default="low,medium,high", help="Table I noise levels")
    st.add_argument("--methods", nargs="+", default="mle,linear,two_step,three_step",
                    help="from mle, mle_estimated (the default call: noise not given), linear, two_step, three_step")
    st.add_argument("--seed", type=_SEED, default=0, help="seed of every random draw")
    st.add_argument("--jobs", type=_COUNT, default=None, help="worker processes (default: all cores)")
    st.add_argument("--executor", choices=["processes", "dask"], default="processes",
                    help="this machine's processes, or dask.distributed (extra 'dask')")
    st.add_argument("--scheduler", metavar="ADDR", help="with --executor dask: a scheduler address "
                                                        "(default: a local cluster)")
    st.add_argument("--out", metavar="CSV", help="write the tidy rows")
    st.add_argument("--plot", metavar="PNG", help="write the Fig. 2 layout plot")
    st.add_argument("--summary-ns", nargs="+", default="10,20,60,100",
                    help="N values printed in the summary ('' for all)")
    st.add_argument("--quiet", action="store_true", help="no progress bar")
    st.set_defaults(func=cmd_study)

    return p


def run(argv=None) -> tuple:
    """(exit code, error message or "") of the command ``argv``: the known errors mapped to
    their exit codes (main prints the message)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from axbycz.errors import DegenerateDataError, ImplausibleDataError
    try:
        return args.func(args), ""
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED, ""
    except DegenerateDataError as exc:
        return EXIT_DEGENERATE, str(exc)
    except ImplausibleDataError as exc:
        return EXIT_IMPLAUSIBLE, str(exc)
    except (ValueError, OSError) as exc:
        # files that cannot be read or written, a scheduler that cannot be reached: the
        # message says which
        return EXIT_INPUT, str(exc)


def main(argv=None) -> int:
    code, message = run(argv)
    if code == EXIT_INTERRUPTED and not message:
        print("interrupted: no output written", file=sys.stderr)
    elif message:
        print(f"error: {message}", file=sys.stderr)
    return code


def batch_calibrate_file(path: str, out_dir: str, options: tuple = ()) -> dict:
    """The batch's worker: ``axbycz calibrate PATH --quiet --out OUT_DIR/<stem>.json OPTIONS``
    in this process (its report and warnings kept off the batch's output), as a summary row."""
    import contextlib
    import io

    from axbycz.batch import result_path, summary_row
    out = result_path(path, out_dir)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code, message = run(["calibrate", path, "--quiet", "--out", out, *options])
        except SystemExit as exc:                     # argparse usage errors: its own last line
            lines = err.getvalue().strip().splitlines()
            code, message = int(exc.code or 2), (lines[-1] if lines else "bad --calibrate-options")
        except Exception as exc:                      # never let one file stop the batch
            code, message = 1, f"{type(exc).__name__}: {exc}"
    if code == EXIT_INTERRUPTED:                      # Ctrl-C stops the batch, not just this file
        raise KeyboardInterrupt
    return summary_row(path, out if code == EXIT_OK else None, code, message)


if __name__ == "__main__":
    sys.exit(main())
