"""``axbycz simulate``: a simulated data set and its truth file.
"""
from __future__ import annotations

import os
import sys

from axbycz.cli.common import EXIT_OK, UsageError, guard_outputs
from axbycz.cli.args import COUNT, HelpFormatter, SEED, SIGMA, ranged

SIMULATE_EXAMPLES = """examples:
  axbycz simulate --n 50 --noise medium --seed 1 --out data.csv
  axbycz simulate --arm1 ur5 --arm2 panda --joints --encoder-sigma 0.01 --n 40 --out joints.csv
  axbycz simulate --n 30 --outliers 0.1 --out data.json
  axbycz simulate --arm2 none --n 30 --out hand_eye.csv      # one arm, a camera on its flange
  axbycz hand-eye hand_eye.csv --truth hand_eye.truth.json
  axbycz simulate --arm2 none --mount eye_to_hand --n 30 --out fixed_camera.csv
  axbycz hand-eye fixed_camera.csv --mount eye_to_hand --truth fixed_camera.truth.json

Writes the dataset (CSV or JSON, by the extension of --out) and the truth next to it
(<out stem>.truth.json: X, Y, Z, arms, noise, seed).
"""


def cmd_simulate(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.io.pose_files import write_joint_csv, write_pose_csv, write_pose_json
    from axbycz.io.truth_files import truth_path, write_truth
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
                       outliers=args.outliers, joints=args.joints, encoder_sigma_deg=args.encoder_sigma,
                       mount=args.mount)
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


def add_simulate_parser(sub) -> None:
    """The ``simulate`` subcommand's options."""
    s = sub.add_parser("simulate", help="write a simulated dataset and its truth",
                       epilog=SIMULATE_EXAMPLES, formatter_class=HelpFormatter)
    s.add_argument("--arm1", default="puma560", help="arm holding the sensor (example-robot-data name or URDF; "
                   "'scara' with --arm2 none: a SCARA, every rotation about one axis)")
    s.add_argument("--arm2", default="puma560", help="arm holding the tool; 'none': one arm with a camera on "
                   "its flange and a fixed target (A, B: a hand-eye file; its truth X, Y)")
    s.add_argument("--mount", choices=["eye_in_hand", "eye_to_hand"], default="eye_in_hand",
                   help="with --arm2 none: the camera on the flange and the target fixed, or the camera fixed "
                        "and the target on the flange (then calibrate with hand-eye --mount eye_to_hand)")
    s.add_argument("--n", type=COUNT, default=50, help="measurements")
    s.add_argument("--noise", choices=["none", "low", "medium", "high"], default="medium",
                   help="the paper's Table I level on A, B and C")
    s.add_argument("--seed", type=SEED, default=0, help="seed of every random draw")
    s.add_argument("--joints", action="store_true", help="write joint readings (q1_*, q2_*) instead of A and C")
    s.add_argument("--encoder-sigma", type=SIGMA, metavar="DEG", help="encoder noise for --joints (degrees)")
    s.add_argument("--outliers", type=ranged(float, 0, 1, hi_open=True), default=0.0, metavar="FRACTION", help="corrupt this fraction of B")
    s.add_argument("--out", required=True, help="data file (.csv or .json); the truth goes to <stem>.truth.json")
    s.set_defaults(func=cmd_simulate)
