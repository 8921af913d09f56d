"""``axbycz export``: a result's transform for ROS, a URDF, easy_handeye or OpenCV.
"""
from __future__ import annotations

import sys

from axbycz.cli.common import EXIT_OK, UsageError, guard_outputs
from axbycz.io.robot_exports import CAMERA_FORMAT, DEFAULT_FRAMES, FORMATS as EXPORT_FORMATS, RESULT_FORMATS
from axbycz.cli.args import HelpFormatter

def cmd_export(args, out=None) -> int:
    """Write a calibrated transform (or, for RESULT_FORMATS, every unknown) in a robot format: to
    --out, or to stdout (nothing else)."""
    out = out or sys.stdout
    from axbycz.io.robot_exports import export_transform, export_transforms, frames_of, mount_of, parse_frames
    from axbycz.io.pose_files import write_atomic
    from axbycz.io.result_files import load_result
    guard_outputs({"--out": (args.out, None)}, [args.result])
    stored = load_result(args.result)
    if args.to == CAMERA_FORMAT:
        from axbycz.vision.camera import export_camera
        text = export_camera(stored.data, args.result)
        write_atomic(args.out, text) if args.out else out.write(text)
        return EXIT_OK
    poses = [u for u in stored.unknowns if u[:1] in "XYZ"]
    chosen = [args.unknown] if args.unknown else (poses if args.to in RESULT_FORMATS else ["X"])
    for name in chosen:
        if name not in stored.unknowns:
            raise UsageError(f"{args.result}: no unknown {name} (unknowns: {', '.join(stored.unknowns)})")
    frames = frames_of(stored.data, args.result)
    if args.frames:
        frames.update({k: v for k, v in parse_frames(args.frames).items()
                       if f"{k}=" in args.frames})
    held = stored.data.get("held") or {}
    if args.to in RESULT_FORMATS:
        text = export_transforms([(u, stored.pose(u), held.get(u)) for u in chosen], args.to, frames,
                                 mount_of(stored.data))
    else:
        text = export_transform(stored.pose(chosen[0]), chosen[0], args.to, frames, mount_of(stored.data),
                                held=held.get(chosen[0]))
    if args.out:
        write_atomic(args.out, text)
    else:
        out.write(text)
    return EXIT_OK


def add_export_parser(sub) -> None:
    """The ``export`` subcommand's options."""
    ex = sub.add_parser("export", help="write a calibrated transform for ROS, a URDF, easy_handeye, MoveIt or OpenCV",
                        formatter_class=HelpFormatter)
    ex.add_argument("result", help="a result file of axbycz calibrate (.json or .yaml)")
    ex.add_argument("--to", required=True, choices=list(EXPORT_FORMATS) + list(RESULT_FORMATS) + [CAMERA_FORMAT],
                    help="output format; ros2-launch (a ROS 2 launch.py) and xacro (a macro) hold every unknown; "
                         "camera-info: the intrinsics of a calibration from images, ROS YAML")
    ex.add_argument("--unknown", metavar="X|Y|Z|Y[label]",
                    help="X = flange1 -> sensor, Y = base1 -> base2 (robot-world, AX=YB: base1 -> target), "
                         "Z = flange2 -> tool; a group's by its name in the result (e.g. Y[left]) "
                         "(default: X; every unknown for ros2-launch and xacro)")
    ex.add_argument("--frames", help="override frame names: ROLE=NAME,... (roles " + ", ".join(DEFAULT_FRAMES)
                    + "; default: the result file's)")
    ex.add_argument("--out", help="output file (default: stdout, nothing else written there)")
    ex.set_defaults(func=cmd_export)
