"""``axbycz calibrate | hand-eye | robot-world``: a data file, streams, joint readings or images
-> the library's calibration -> the report and the result file.
"""
from __future__ import annotations

import dataclasses
import os
import re
import sys
import time

import numpy as np

from axbycz.cli.common import (EXIT_NO_CONVERGENCE, EXIT_OK, CommandError, UsageError, check_outputs, emit_result,
                            apply_inversions, exit_code, message_of, parse_prefixes, write_page,
                            print_report, progress)
from axbycz.cli.args import (SIGMA, HelpFormatter, brief_help, fit_options, guesses, mm_deg, parse_noise, ranged,
                             truth_for)
from axbycz.cli.streams import calibrate_streams_command
from axbycz.engine import METHODS

CALIBRATE_EXAMPLES = """examples:
  axbycz calibrate data.csv --out result.json
  axbycz calibrate data.csv --noise medium --robust cauchy --plot residuals.png
  axbycz calibrate data.csv --invert B --report report.html
  axbycz calibrate joints.csv --arm1 ur5 --arm2 panda --encoder-sigma 0.01 --out result.yaml
  axbycz calibrate --corners corners.csv --poses arms.csv --board chessboard:9x6:0.025 --camera cam.yaml

noise: a preset of the seed paper's Table I (low, medium, high: uniform noise, given to the
estimator as its equivalent covariance), or POSE=ROT_DEG,TRANS_MM (1-sigma, isotropic) per pose,
or POSE=estimate; poses not named are noise-free once any is named.  Default: the noise of
every pose (A, B, C) is estimated from the residuals (REML), pooled where the data cannot
separate it.

outliers: found by consensus and a Cauchy fit, flagged beyond the family-wise chi2_6 threshold
(--outlier-alpha) and left out of the final Gaussian fit (--robust; see --help-all).

exit codes: 0 ok, 2 bad input, 3 degenerate data or too few measurements for the noise model,
4 not converged, 5 implausible data (e.g. an inverted pose: the likely mistake is named;
--invert POSE applies the fix, --no-plausibility calibrates anyway), 130 interrupted.
"""


HANDEYE_EXAMPLES = """examples:
  axbycz hand-eye poses.csv --out x.json             # columns A_* (base->flange), B_* (target in the camera)
  axbycz hand-eye --images shots/ --poses robot.csv --board chessboard:9x6:0.025 --out x.json
  axbycz robot-world --corners corners.csv --poses robot.csv --board chessboard:9x6:0.025 --camera cam.yaml
  axbycz hand-eye poses.csv --pairs all --noise B=0.05,0.3
  axbycz robot-world poses.csv --out xy.json         # X = flange->camera, Y = base->target

The same columns as calibrate's files with the same meaning: A_x..A_qw the flange in the robot's
base frame, B_x..B_qw the target in the sensor frame (OpenCV's target2cam, solvePnP's output).
"""


def _line_hint(msg: str, ds) -> str:
    """Append the file line to 'B[3]'-style measurement references (CSV inputs)."""
    if ds.line_of(0) is None:
        return msg

    def sub(m):
        i = int(m.group(2))
        return f"{m.group(0)} (line {ds.line_of(i)})" if i < len(ds) else m.group(0)
    return re.sub(r"\b(A|B|C|q1|q2)\[(\d+)\]", sub, msg)


def _special_case(ds, args, problem: str):
    """hand-eye (AX=XB from absolute poses) or robot-world (A X B = Y) on a pose file."""
    from axbycz.calibration import hand_eye, robot_world
    guess = guesses(args, "XY")
    noise = parse_noise(args.noise, ("A", "B"))
    kw = fit_options(args)
    kw["guess"] = guess or None
    covs = {f"cov_{k}": v for k, v in noise.items()}
    for k, c in ds.covariances.items():
        covs.setdefault(f"cov_{k}", c)
    if getattr(args, "scale", None):
        kw["scale"] = args.scale
    mount = getattr(args, "mount", "eye_in_hand")
    if problem == "hand-eye":
        return hand_eye(ds.poses["A"], ds.poses["B"], pairs=None if args.pairs == "none" else args.pairs,
                        mount=mount, **covs, **kw)
    return robot_world(ds.poses["A"], ds.poses["B"], mount=mount, **covs, **kw)


def _calibrate_dataset(ds, args):
    import axbycz
    guess = guesses(args)
    noise = parse_noise(args.noise, ("B",) if ds.kind == "joints" else ("A", "B", "C"))
    kw = fit_options(args)
    kw["guess"] = guess or None
    if getattr(args, "scale", None):
        kw["scale"] = args.scale
    if ds.kind == "joints" and getattr(args, "correspondence", "known") == "unknown":
        raise UsageError(f"{ds.path}: --correspondence unknown applies to pose files (A, B, C): the pairing of "
                         f"rows is recovered for AXB=YCZ poses only")
    if ds.kind != "joints":
        given = [f for f, v in (("--encoder-sigma", getattr(args, "encoder_sigma", None)),
                                ("--kinematic-sigma", getattr(args, "kinematic_sigma", None)),
                                ("--arm1", getattr(args, "arm1", None)), ("--arm2", getattr(args, "arm2", None)))
                 if v is not None]
        if given:
            raise UsageError(f"{ds.path}: {', '.join(given)} {'apply' if len(given) > 1 else 'applies'} to joint readings (columns q1_*, q2_*); this "
                             f"file holds poses")
    if ds.kind == "joints":
        from axbycz.kinematics import Arm
        if not args.arm1 or not args.arm2:
            raise UsageError(f"{ds.path}: joint readings need --arm1 and --arm2 (names: "
                             f"{', '.join(Arm.available())}, or a URDF path)")
        if args.encoder_sigma is None:
            raise UsageError(f"{ds.path}: joint readings need --encoder-sigma DEG (1-sigma per joint)")
        from axbycz.kinematics.encoder import ENCODER_SIGMA_MAX
        if np.radians(args.encoder_sigma) > ENCODER_SIGMA_MAX:
            raise UsageError(f"--encoder-sigma {args.encoder_sigma:g} (degrees per joint) is no encoder's noise (at most "
                             f"{np.degrees(ENCODER_SIGMA_MAX):.3g} deg; encoders resolve 0.01 deg and better): check "
                             f"its units")
        arm1, arm2 = Arm.by_name(args.arm1), Arm.by_name(args.arm2)
        for arm, key in ((arm1, "q1"), (arm2, "q2")):
            got = ds.joints[key].shape[1]
            if got != arm.dof:
                raise UsageError(f"{ds.path}: {got} columns {key}_0..{key}_{got - 1}, but {arm.name} has "
                                 f"{arm.dof} joints")
        return axbycz.calibrate_joints(ds.joints["q1"], ds.poses["B"], ds.joints["q2"], arm1, arm2,
                                       encoder_sigma=np.radians(args.encoder_sigma),
                                       kinematic_sigma=None if args.kinematic_sigma is None else
                                       (args.kinematic_sigma[0] * 1e-3, np.radians(args.kinematic_sigma[1])),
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
    return axbycz.calibrate(ds.poses["A"], ds.poses["B"], ds.poses["C"], **covs, **groups, **kw)


#: (loop, pose inverted as asked) -> (the fix that fits exactly as well, what it would mean): an
#: exactly equivalent fix exchanges the meaning of the unknowns (README "What each check decides")
EQUIVALENT_FIXES = {
    ("AXB=YCZ", "B"): ("A and C exchanged", "X and Z exchange their meaning (X would be the tool's offset on arm 2, "
                       "Z the sensor's on arm 1)"),
    ("AXB=Y", "B"): ("A inverted", "X and Y exchange their meaning (X the target's pose, Y the sensor's)"),
    ("AXB=Y", "A"): ("B inverted", "X and Y exchange their meaning (X the target's pose, Y the sensor's)"),
}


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


def cmd_calibrate(args, out=None) -> int:
    """Calibrate a measurement file (or streams, or images): read it, fit, report, write (a
    failed run writes nothing)."""
    out = out or sys.stdout
    from axbycz.io.pose_files import load_dataset
    from axbycz.cli.images import cmd_images, uses_images
    if uses_images(args):
        return cmd_images(args, out)
    if getattr(args, "poses", None) or getattr(args, "board", None) or getattr(args, "camera", None):
        raise UsageError("--poses, --board and --camera are for a calibration from images: add --images DIR "
                         "or --corners CSV")
    if getattr(args, "stream", None):
        if args.data:
            raise UsageError("give either a data file or --stream ..., not both")
        return calibrate_streams_command(args, out)
    if not args.data:
        raise UsageError("calibrate needs a data file (or --stream NAME=FILE for timestamped streams)")
    if getattr(args, "time_offset", None) is not None:
        raise UsageError("--time-offset applies to --stream inputs")
    t0 = time.perf_counter()
    fmt = check_outputs(args, [args.data] + ([args.truth] if getattr(args, "truth", None) else []))
    from axbycz.io.robot_exports import parse_frames
    try:
        frames = parse_frames(getattr(args, "frames", None))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    # with the result document on stdout, the report goes to stderr
    report_to = sys.stderr if (args.out == "-" or (args.format and not args.out)) else out
    problem = getattr(args, "problem", "AXB=YCZ")
    from axbycz.io.pose_files import PoseFormat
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
    truth = truth_for(args)
    inverted = apply_inversions(ds, getattr(args, "invert", None))
    for name in inverted:
        loop = {"AXB=YCZ": "AXB=YCZ", "robot-world": "AXB=Y"}.get(problem, "")
        alt = EQUIVALENT_FIXES.get((loop, name))
        ds.notes.append(f"{name} inverted as asked (--invert {name})" + (
            f"; the data fit exactly as well with {alt[0]} instead: only the set-up tells which was wrong, and "
            f"if it was that, {alt[1]}" if alt else ""))
    try:
        with progress(f"calibrating {len(ds)} measurements of {ds.path}", args.quiet):
            result = _calibrate_dataset(ds, args) if problem == "AXB=YCZ" else _special_case(ds, args, problem)
    except ValueError as exc:
        raise CommandError(exit_code(exc), _refusal_message(exc, ds, args, problem, fmt_in, inverted)) from exc
    for w in ds.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if ds.notes:
        result = dataclasses.replace(result, diagnostics=result.diagnostics.with_notes(ds.notes))
    lines = [ds.line_of(i) for i in range(len(ds))] \
        if ds.line_of(0) is not None and problem != "hand-eye" else None
    print_report(args, result, report_to, source=ds.path, lines=lines, truth=truth, frame_names=frames)
    if not result.converged:
        print("error: the optimization did not converge; no output written", file=sys.stderr)
        return EXIT_NO_CONVERGENCE
    _write_outputs(args, result, ds, lines, fmt, report_to,
                   {"input": os.path.basename(ds.path), "elapsed_s": time.perf_counter() - t0, "frames": frames})
    return EXIT_OK


def _refusal_message(exc: ValueError, ds, args, problem: str, fmt_in, inverted: list) -> str:
    """A refusal of the library in the command's own words: an --invert the data say was wrong,
    a better Euler sequence, a two-arm file given to a one-arm command, the file's lines."""
    msg = message_of(exc)
    undone = [n for n in inverted if getattr(exc, "cause", None) == f"invert {n}"]
    if undone:
        # the fix named is the inversion the user asked for: the pose was right as given
        n = undone[0]
        msg = (f"implausible data with --invert {n}: the loop fits {exc.factor:.3g}x better without it, "  # type: ignore[attr-defined]
               f"so {n} was right as given; drop --invert {n}")
    if getattr(exc, "findings", None) is not None and getattr(exc, "cause", None) is None:
        from axbycz.io.euler_sequence import better_euler_sequence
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
    return _line_hint(msg, ds) if problem != "hand-eye" else msg


def _write_outputs(args, result, ds, lines, fmt: str, report_to, extra: dict) -> None:
    """The result file (with the joint readings' arms), the HTML page and the plot."""
    import axbycz
    from axbycz.io.result_files import result_to_dict
    if ds.kind == "joints":
        from axbycz.kinematics import Arm
        arms = {k: Arm.by_name(getattr(args, k)) for k in ("arm1", "arm2")}
        extra["joints"] = {"arm1": {"name": args.arm1, "frame": arms["arm1"].frame},
                           "arm2": {"name": args.arm2, "frame": arms["arm2"].frame},
                           "encoder_sigma_deg": args.encoder_sigma, "encoder_mode": args.encoder_mode,
                           "kinematic_sigma_mm_deg": None if args.kinematic_sigma is None else
                           list(args.kinematic_sigma)}
    data = result_to_dict(result, input_sha256=ds.sha256, n_measurements=len(ds), version=axbycz.__version__,
                          extra=extra, lines=lines)
    emit_result(args, data, fmt, report_to)
    write_page(args, data, ds.poses if ds.kind == "poses" else {"B": ds.poses["B"]}, report_to, result=result)
    if args.plot:
        from axbycz.report.plots import plot_residuals
        plot_residuals(result, args.plot, lines=lines)
        if not args.quiet:
            print(f"residual plot written to {args.plot}", file=report_to)


#: The options ``--help`` shows (the dests); ``--help-all`` shows every one.
COMMON_OPTIONS = {"data", "out", "report", "quiet", "details", "noise", "invert", "truth", "mount", "pairs", "stream", "images", "poses",
                  "board", "encoder_sigma", "arm1", "arm2"}


def add_calibrate_parser(sub, name: str, help_text: str, epilog: str, problem: str) -> None:
    """The options of calibrate (problem "AXB=YCZ", also streams and joint readings) and of the
    pose-file special cases hand-eye and robot-world (same report, result file, noise options,
    exit codes)."""
    full = problem == "AXB=YCZ"
    poses = ("A", "B", "C") if full else ("A", "B")
    unknowns = {"AXB=YCZ": "XYZ", "hand-eye": "XY", "robot-world": "XY"}[problem]
    c = sub.add_parser(name, help=help_text, epilog=epilog, formatter_class=HelpFormatter)
    c.add_argument("data", nargs="?", help="CSV (poses or joint readings) or JSON measurement file")
    if full:
        c.add_argument("--stream", action="append", metavar="NAME=SPEC",
                       help="stamped poses NAME (A, B, C; B the sensor clock): TUM, stamped CSV or "
                            "BAG:TOPIC[#CHILD]; repeatable")
        c.add_argument("--time-offset", metavar="estimate|S|A=S,C=S|estimate:A=S,C=S",
                       help="with --stream: seconds added to a robot stream's stamps to put them on the sensor "
                            "clock, or 'estimate' (default), or 'estimate:A=S,C=S' to estimate them starting "
                            "there (clocks known roughly)")
        c.add_argument("--max-gap-periods", type=ranged(float, 0, lo_open=True), default=3.0, metavar="K",
                       help="with --stream: never interpolate across a gap longer than K periods (default 3)")
    c.add_argument("--out", help="result file (.json or .yaml; '-' for stdout); written only on success")
    c.add_argument("--quiet", action="store_true", help="no report (warnings and errors still on stderr)")
    c.add_argument("--details", action="store_true", help="the report's statistics too (noise, tests, convergence)")
    c.add_argument("--frames", metavar="ROLE=NAME,...",
                   help="frame names kept in the result for exports (roles base1, flange1, sensor, base2, "
                        "flange2, tool; default: the role names)")
    c.add_argument("--format", choices=["json", "yaml"], help="result format (default: by the extension)")
    c.add_argument("--noise", action="append", metavar="SPEC", help="measurement noise (see below); repeatable")
    if full:
        c.add_argument("--encoder-sigma", type=SIGMA, metavar="DEG",
                       help="joint-encoder 1-sigma, degrees (Python: radians)")
        c.add_argument("--kinematic-sigma", type=mm_deg, metavar="MM,DEG",
                       help="how far the arms' joint placements may be off their models (1-sigma per axis, "
                            "mm and degrees; the API's kinematic_sigma is in metres and radians): counted "
                            "in the covariance as one error of each arm shared by all records")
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
    c.add_argument("--outlier-alpha", type=ranged(float, 0, 1, lo_open=True, hi_open=True), default=0.01, metavar="A",
                   help="family-wise false-flag rate on clean data (default 0.01)")
    c.add_argument("--covariance", choices=["auto", "model", "sandwich", "hac"], default="auto",
                   help="reported covariance: the noise model's, the Huber-White sandwich, or the HAC (Newey-West) "
                        "sandwich for records in time order whose errors are correlated; auto: the model's, or "
                        "for streams whose residuals are correlated in time the HAC where it raises a sigma 1.5x "
                        "(default auto)")
    c.add_argument("--noise-model", choices=["isotropic", "per_axis", "camera"], default=None,
                   help="estimated noise: isotropic per pose, per axis for the sensor B, or camera: B's noise "
                        "shaped as PnP's (rotation and lateral translation growing with the distance, depth "
                        "with its square) (default isotropic; from joint readings with --kinematic-sigma, "
                        "camera where B's residuals show a camera's depth noise)")
    c.add_argument("--invert", action="append", choices=list(poses), metavar="POSE",
                   help="use POSE^-1 instead of POSE (repeatable): the fix for an inverted pose")
    c.add_argument("--hold", action="append", metavar="U.COMP=METRES",
                   help="hold a component instead of estimating it, e.g. X.tz=0.12 (the translation of X along "
                        "its parent frame's z, m; repeatable): for an arm that can only rotate about one axis")
    c.add_argument("--prior", action="append", metavar="U=RESULT",
                   help="a Gaussian prior on unknown U from an earlier result file (its estimate and "
                        "covariance; repeatable)")
    c.add_argument("--no-plausibility", action="store_true",
                   help="do not refuse noise levels no sensor or arm has (exit 5 otherwise)")
    c.add_argument("--scale", choices=["estimate"],
                   help="B's translations known up to a scale (e.g. monocular visual odometry): estimate it")
    c.add_argument("--method", choices=list(METHODS), default="mle",
                   help="maximum likelihood on the factor graph, the paper's linear method, or 'fixed': the "
                        "estimates held at the guess (every --guess-* given), to see how a calibration fits new data")
    c.add_argument("--max-iterations", type=ranged(int, 0), metavar="K", help="Levenberg-Marquardt iteration limit (default 100)")
    c.add_argument("--plot", metavar="PNG", help="write a residual plot (needs matplotlib)")
    c.add_argument("--report", metavar="HTML", help="also write the report as a self-contained HTML page")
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
    from axbycz.cli.images import add_image_options
    add_image_options(c, full)
    brief_help(c, COMMON_OPTIONS)
    c.set_defaults(func=cmd_calibrate, problem=problem)
