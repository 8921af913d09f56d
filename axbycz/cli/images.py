"""The CLI's calibration from images: ``hand-eye``, ``robot-world`` and ``calibrate`` with
``--images DIR`` (the board detected in each image) or ``--corners FILE`` (detections made by
another tool: ``image, point_id, u, v``), the arms' poses in ``--poses FILE`` (columns A_* and,
for calibrate, C_*, as every pose file), the target in ``--board`` and the intrinsics in
``--camera`` (estimated when not given).

Images are matched to the poses' rows in order (one row per image, in the images' natural file
order, including images where the board is not found), or by name with ``--image-column`` (the column ``image`` when the file has one).
Same report, result file, exit codes and output guards as the pose commands.
"""
from __future__ import annotations

import dataclasses
import os
import sys
import time

from axbycz.cli.common import (EXIT_OK, UsageError, apply_inversions, check_outputs, emit_result, parse_prefixes,
                               progress, write_page)

__all__ = ["add_image_options", "uses_images", "cmd_images"]

MOUNTS = ("eye_in_hand", "eye_to_hand")


def add_image_options(c, full: bool) -> None:
    """The ``from images`` options of a calibrate / hand-eye / robot-world parser."""
    g = c.add_argument_group("from images (instead of a pose file with B)")
    g.add_argument("--images", metavar="DIR", help="a folder of images of the board (B is measured from them)")
    g.add_argument("--corners", metavar="CSV", help="the board's detections: columns image, point_id, u, v (px)")
    g.add_argument("--poses", metavar="CSV", help="the arms' poses, one row per image: A_* columns"
                   + (" and C_*" if full else "") + " (same conventions as a pose file)")
    g.add_argument("--board", metavar="SPEC", help="chessboard:CxR:SQUARE_M, charuco:CxR:SQUARE_M:MARKER_M[:DICT], "
                   "circles:CxR:M[:asymmetric], aprilgrid:CxR:TAG_M:SPACING, marker:SIZE_M:ID:DICT or a Kalibr YAML")
    g.add_argument("--camera", metavar="FILE", help="intrinsics: a ROS camera_info or OpenCV YAML file (default: "
                   "estimated from the images)")
    g.add_argument("--intrinsics", choices=["fixed", "estimate"], default="estimate",
                   help="estimate the intrinsics jointly (default; from --camera's values or calibrateCamera's) "
                        "or keep --camera's fixed (their uncertainty then left out of the covariance)")
    g.add_argument("--hold-intrinsics", metavar="NAMES",
                   help="intrinsics held at --camera's (or calibrateCamera's) values while the others are "
                        "estimated, comma-separated from fx,fy,cx,cy,k1,k2,p1,p2,k3 (e.g. k3)")
    g.add_argument("--image-column", metavar="NAME",
                   help="the --poses column naming each row's image (default: its column 'image' if it has one, "
                        "else the rows in the images' order)")
    g.add_argument("--image-size", metavar="WxH", help="with --corners and no --camera: the images' size in px")
    if not full:
        g.add_argument("--mount", choices=list(MOUNTS), default="eye_in_hand",
                       help="eye_in_hand: camera on the flange, board fixed (X = flange -> camera, Y = base -> "
                            "board); eye_to_hand: camera fixed, board on the flange (X = flange -> board, Y = "
                            "base -> camera); for pose files too (B the board in the camera frame either way)")


def uses_images(args) -> bool:
    return bool(getattr(args, "images", None) or getattr(args, "corners", None))


def _image_size(text: str | None):
    if not text:
        return None
    w, x, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = None
    if not x or size is None or min(size) <= 0:
        raise UsageError(f"--image-size: expected WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}")
    return size


def _refuse_pose_options(args) -> None:
    """Options of the pose-file path that mean nothing here."""
    if set(getattr(args, "invert", None) or []) - {"A", "C"}:
        raise UsageError("--invert B: B is measured from the images; --invert A (or C) inverts the arms' poses, "
                         "--mount the other mount")
    for attr in ("hold", "prior"):
        if getattr(args, attr, None):
            raise UsageError(f"--{attr} holds an unknown's component or prior for pose files; from images hold "
                             f"intrinsics with --hold-intrinsics")
    for attr in ("scale", "stream", "placement_column", "robot_column", "tool_column", "arm1", "arm2",
                 "encoder_sigma"):
        if getattr(args, attr, None):
            raise UsageError(f"--{attr.replace('_', '-')} applies to pose files, not to a calibration from images")
    if getattr(args, "pairs", "none") != "none":
        raise UsageError("--pairs applies to pose files; from images every image is used once")
    if args.method != "mle":
        raise UsageError(f"--method {args.method} applies to pose files; from images the fit is maximum likelihood")
    from axbycz.engine.option_contract import IMAGE_REFUSALS
    if getattr(args, "noise_model", None) is not None:
        raise UsageError(f"--noise-model applies to pose files: {IMAGE_REFUSALS['noise_model'][1]}")
    if args.covariance not in ("auto", "model"):
        raise UsageError(f"--covariance {args.covariance} applies to pose files: {IMAGE_REFUSALS['covariance'][1]}")


def _arm_options(args, full: bool) -> dict:
    """The guesses (--guess-*) and the arms' noise (--noise A=..., C=...) of a calibration from
    images; B's noise comes from the corners (--noise B=... refused, naming why)."""
    from axbycz.cli.args import guesses, parse_noise
    out: dict = {}
    guess = guesses(args)
    if guess:
        out["guess"] = guess
    if args.noise:
        noise = parse_noise(args.noise, ("A", "B", "C") if full else ("A", "B"))
        if "B" in noise:
            raise UsageError("--noise B=...: from images B's noise comes from the corners (each image's PnP "
                             "covariance); --noise gives the arms' (A, C)")
        out.update({f"cov_{k}": v for k, v in noise.items() if not isinstance(v, str)})
    return out


def _image_column_of(path: str) -> str | None:
    """The poses file's column named ``image`` (any case), used to match images by name when
    --image-column is not given; None for a file without one."""
    from axbycz.io.csv_dialect import csv_rows
    try:
        table, _ = csv_rows(path)
    except (OSError, ValueError):
        return None                     # (load_dataset names what is wrong with the file)
    header = [h.strip() for h in table[0][1]] if table else []
    return next((h for h in header if h.lower() == "image"), None)


def cmd_images(args, out=None) -> int:
    """Calibrate from images: check the options, read the poses and the detections, fit, then
    report and write (a failed run writes nothing)."""
    out = out or sys.stdout
    from axbycz.vision.image_calibration import calibrate_from_observations

    t0 = time.perf_counter()
    board, frames, hold, size = _checked_image_options(args)
    fmt = check_outputs(args, [args.poses] + [p for p in (args.corners, args.camera) if p])
    report_to = sys.stderr if (args.out == "-" or (args.format and not args.out)) else out
    full = args.problem == "AXB=YCZ"
    ds, obs, names = _poses_and_detections(args, board, size, full)
    options = dict(robust=None if args.robust == "none" else args.robust, covariance=args.covariance,
                   outlier_alpha=args.outlier_alpha, check_plausibility=not args.no_plausibility)
    if args.noise_model is not None:
        options["noise_model"] = args.noise_model
    if args.max_iterations is not None:
        options["max_iterations"] = args.max_iterations
    options.update(_arm_options(args, full))
    with progress(f"calibrating from {len(obs.images)} images", args.quiet):
        result = calibrate_from_observations(ds.poses["A"], obs, problem="AXB=YCZ" if full else args.mount,
                                             C=ds.poses.get("C"), camera=args.camera,
                                             intrinsics=args.intrinsics, image_names=names, hold=hold, **options)
    if ds.notes:
        result = dataclasses.replace(result, notes=list(ds.notes) + list(result.notes))
    _report_and_write(args, result, ds, obs, board, fmt, report_to,
                      {"frames": frames, "elapsed_s": time.perf_counter() - t0})
    return EXIT_OK


def _checked_image_options(args) -> tuple:
    """(board, frames, intrinsics held, image size) from the options, every combination that
    means nothing for images refused (UsageError naming the flag)."""
    from axbycz.io.robot_exports import parse_frames
    from axbycz.vision.camera import INTRINSICS
    from axbycz.vision.targets import parse_board
    if args.data:
        raise UsageError("give either a pose file or --images / --corners with --poses, not both")
    if args.images and args.corners:
        raise UsageError("give --images DIR or --corners CSV, not both")
    if not args.poses:
        raise UsageError("--images / --corners need --poses CSV (the arms' poses, one row per image)")
    if not args.board:
        raise UsageError("--images / --corners need --board (e.g. chessboard:9x6:0.025)")
    _refuse_pose_options(args)
    if args.intrinsics == "fixed" and not args.camera:
        raise UsageError("--intrinsics fixed needs --camera FILE")
    try:
        board = parse_board(args.board)
        frames = parse_frames(getattr(args, "frames", None))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    hold = tuple(h.strip() for h in (args.hold_intrinsics or "").split(",") if h.strip())
    if any(h not in INTRINSICS for h in hold):
        raise UsageError(f"--hold-intrinsics: expected names from {','.join(INTRINSICS)}, got {args.hold_intrinsics!r}")
    return board, frames, hold, _image_size(args.image_size)


def _poses_and_detections(args, board, size, full: bool) -> tuple:
    """(the poses file's Dataset, inversions applied; the board's detections; the image name of
    each pose row or None)."""
    from axbycz.io.pose_files import PoseFormat, load_dataset
    from axbycz.vision.targets import detect, read_corners
    try:
        fmt_in = PoseFormat(args.units, args.rotation, args.quat_order)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    column = args.image_column or _image_column_of(args.poses)
    ds = load_dataset(args.poses, parse_prefixes(args.prefix), ("A", "C") if full else ("A",), fmt_in,
                      (column,) if column else ())
    with progress(f"detecting {board.spec()}" if args.images else f"reading {args.corners}", args.quiet) as shown:
        obs = detect(args.images, board, progress=shown.update) if args.images else \
            read_corners(args.corners, board, size)
    if size is not None and obs.size is None:
        obs.size = size
    for pose in apply_inversions(ds, getattr(args, "invert", None)):
        ds.notes.append(f"{pose} inverted as asked (--invert {pose})")
    return ds, obs, (list(ds.labels[column]) if column else None)


def _report_and_write(args, result, ds, obs, board, fmt: str, report_to, extra: dict) -> None:
    """The report (or with --quiet the warnings), the result file, the HTML page and the plot."""
    import axbycz
    from axbycz.findings import in_words
    from axbycz.io.result_files import image_result_to_dict
    from axbycz.report.html_report import worst_images
    from axbycz.report.text_report import format_image_report
    for w in ds.warnings:
        print(f"warning: {w}", file=sys.stderr)
    truth = None
    if getattr(args, "truth", None):
        from axbycz.io.truth_files import read_truth
        truth = read_truth(args.truth)
    source = args.images or args.corners
    if args.quiet:
        for w in result.warnings:
            print(f"warning: {in_words(w, 'cli')}", file=sys.stderr)
    else:
        print(format_image_report(result, source=source, truth=truth, audience="cli",
                                  details=getattr(args, "details", False)), file=report_to)
    extra = {"input": os.path.basename(args.poses), "images": os.path.abspath(source), "board": board.spec(), **extra}
    data = image_result_to_dict(result, input_sha256=ds.sha256, version=axbycz.__version__, extra=extra)
    emit_result(args, data, fmt, report_to)
    write_page(args, data, {"A": ds.poses["A"]}, report_to, corners=worst_images(result, obs), result=result)
    if args.plot:
        from axbycz.report.plots import plot_image_residuals
        plot_image_residuals(result, obs, args.plot, images=args.images)
        if not args.quiet:
            print(f"residual plot written to {args.plot}", file=report_to)
