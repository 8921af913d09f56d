"""``axbycz plan``: which poses to capture (the library's planner), as CSV and a plot.
"""
from __future__ import annotations

import sys

import numpy as np

from axbycz.cli.common import EXIT_OK, UsageError, guard_outputs
from axbycz.cli.args import COUNT, HelpFormatter, SEED, parse_noise, ranged

PLAN_EXAMPLES = """examples:
  axbycz plan --arm1 ur5 --arm2 panda --nominal result.json --n 15 --criterion Y --out plan.csv
  axbycz plan --arm1 puma560 --arm2 puma560 --n 12 --noise medium --fov 70 --range 0.2,1.6 --plot plan.png

Writes the joint configurations (rad) in capture order, q1_0.. and q2_0.., with the predicted
1-sigma of every unknown after each capture (deg, mm: root of the trace of each block of the
Cramer-Rao bound, as in the study).  Without --nominal the bundled default cell's X, Y, Z are used.
"""


def cmd_plan(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.io.pose_files import write_atomic
    from axbycz.kinematics import Arm
    from axbycz.planning.planner import Camera, plan_poses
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
        from axbycz.vision.camera import load_camera
        from axbycz.vision.targets import parse_board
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
    for note in plan.notes:                     # information (how the plan was made, how good it is)
        print(f"note: {note}", file=sys.stderr)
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
        from axbycz.report.plots import plot_plan
        plot_plan(plan, args.plot, arm1=arm1, arm2=arm2, nominal=nominal, noise=noise, camera=camera, seed=args.seed,
                  mount=args.mount or "eye_in_hand", collision=args.collision)
        print(f"plot written to {args.plot}", file=out)
    return EXIT_OK


def add_plan_parser(sub) -> None:
    """The ``plan`` subcommand's options."""
    pl = sub.add_parser("plan", help="plan which poses to capture (from the Cramer-Rao bound)",
                        epilog=PLAN_EXAMPLES, formatter_class=HelpFormatter)
    pl.add_argument("--arm1", default="puma560", help="arm holding the sensor (example-robot-data name or URDF)")
    pl.add_argument("--arm2", default="puma560", help="arm holding the target/tool ('' for a fixed target: AX=YB)")
    pl.add_argument("--nominal", metavar="RESULT", help="a result file with X, Y, Z (default: the bundled cell)")
    pl.add_argument("--n", type=COUNT, default=15, help="captures to plan")
    pl.add_argument("--noise", default="medium", help="low|medium|high or POSE=ROT_DEG,TRANS_MM (repeatable via ;)")
    pl.add_argument("--criterion", choices=["D", "X", "Y", "Z"], default="D")
    pl.add_argument("--fov", type=ranged(float, 0, 180, lo_open=True, hi_open=True), default=70.0, metavar="DEG", help="camera field of view (full angle)")
    pl.add_argument("--range", default="0.2,1.6", metavar="MIN,MAX", help="target distance range (m)")
    pl.add_argument("--max-incidence", type=ranged(float, 0, 90, lo_open=True), default=60.0, metavar="DEG")
    pl.add_argument("--candidates", type=COUNT, default=5000, help="visible candidates to choose from")
    pl.add_argument("--camera", metavar="FILE", help="with --board: plan from pixels (intrinsics: camera_info / "
                    "OpenCV YAML; B's noise from the board's corners, views that show the whole board)")
    pl.add_argument("--board", metavar="SPEC", help="the target, e.g. chessboard:9x6:0.025 (with --camera)")
    pl.add_argument("--pixel-sigma", type=ranged(float, 0, lo_open=True), default=0.3, metavar="PX",
                    help="with --camera/--board: the corners' 1-sigma noise (default 0.3 px)")
    pl.add_argument("--collision", action="store_true",
                    help="reject self- and arm-arm collisions (URDF collision geometry; not for DH arms)")
    pl.add_argument("--mount", choices=["eye_in_hand", "eye_to_hand"],
                    help="without --arm2 (AX=YB): sensor on the arm and a fixed target, or the reverse "
                         "(default eye_in_hand)")
    pl.add_argument("--seed", type=SEED, default=0)
    pl.add_argument("--out", help="CSV of the plan (default: stdout)")
    pl.add_argument("--plot", metavar="PNG", help="predicted sigma vs captures, plan against random visible poses")
    pl.set_defaults(func=cmd_plan)
