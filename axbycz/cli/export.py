"""``axbycz export``: a result's transform for ROS, a URDF, easy_handeye or OpenCV.
"""
from __future__ import annotations

import sys

from axbycz.cli.common import EXIT_OK, UsageError, guard_outputs
from axbycz.io.robot_exports import CAMERA_FORMAT, DEFAULT_FRAMES, FORMATS as EXPORT_FORMATS
from axbycz.cli.args import HelpFormatter

def cmd_export(args, out=None) -> int:
    """Write one calibrated transform in a robot format: to --out, or to stdout (nothing else)."""
    out = out or sys.stdout
    from axbycz.io.robot_exports import export_transform, frames_of, mount_of, parse_frames
    from axbycz.io.pose_files import write_atomic
    from axbycz.io.result_files import load_result
    guard_outputs({"--out": (args.out, None)}, [args.result])
    stored = load_result(args.result)
    if args.to == CAMERA_FORMAT:
        from axbycz.vision.camera import export_camera
        text = export_camera(stored.data, args.result)
        write_atomic(args.out, text) if args.out else out.write(text)
        return EXIT_OK
    if args.unknown not in stored.unknowns:
        raise UsageError(f"{args.result}: no unknown {args.unknown} (unknowns: {', '.join(stored.unknowns)})")
    frames = frames_of(stored.data, args.result)
    if args.frames:
        frames.update({k: v for k, v in parse_frames(args.frames).items()
                       if f"{k}=" in args.frames})
    text = export_transform(stored.pose(args.unknown), args.unknown, args.to, frames, mount_of(stored.data),
                            held=(stored.data.get("held") or {}).get(args.unknown))
    if args.out:
        write_atomic(args.out, text)
    else:
        out.write(text)
    return EXIT_OK


def add_export_parser(sub) -> None:
    """The ``export`` subcommand's options."""
    ex = sub.add_parser("export", help="write a calibrated transform for ROS, a URDF, easy_handeye or OpenCV",
                        formatter_class=HelpFormatter)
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
