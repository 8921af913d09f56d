"""``axbycz verify``: does a calibration still hold on new captures?
"""
from __future__ import annotations

import sys

from axbycz.cli.common import EXIT_OK, UsageError
from axbycz.cli.args import HelpFormatter, ranged

#: Exit code of a verification whose calibration does not hold on the new captures.
EXIT_MOVED = 6

VERIFY_EXAMPLES = """examples:
  axbycz hand-eye poses.csv --out x.json        # last month
  axbycz verify x.json today.csv                # today: a few new captures, the same columns

Exit codes: 0 the calibration holds, 6 it does not (the unknown that moved named), 2 bad input.
"""


def cmd_verify(args, out=None) -> int:
    """Test a result file against a file of new captures in its calibration's conventions."""
    out = out or sys.stdout
    from axbycz.cli.args import parse_noise
    from axbycz.engine import SPECS
    from axbycz.findings import in_words
    from axbycz.io.pose_files import load_dataset
    from axbycz.io.result_files import load_result
    from axbycz.verification import verify
    stored = load_result(args.result)
    problem = stored.data.get("problem")
    if problem not in SPECS:
        raise UsageError(f"{args.result}: not a result verify can test (problem {problem!r})")
    poses = SPECS[problem].model.measurements
    ds = load_dataset(args.data, {}, poses)
    noise = parse_noise(args.noise, poses)
    v = verify(stored, *(ds.poses[m] for m in poses), alpha=args.alpha,
               **{f"cov_{m}": noise[m] for m in noise if noise[m] != "estimate"})
    print(("ok: " if v.holds else "MOVED: ") + in_words(v.findings[0], "cli"), file=out)
    for m in v.moved:
        print(f"   {m['unknown']}: the new captures ask for a move of {m['rot_deg']:.3g} deg / {m['trans_mm']:.3g} mm "
              f"(1-sigma {m['sigma_rot_deg']:.2g} deg / {m['sigma_trans_mm']:.2g} mm)", file=out)
    return EXIT_OK if v.holds else EXIT_MOVED


def add_verify_parser(sub) -> None:
    """The ``verify`` subcommand's options."""
    v = sub.add_parser("verify", help="test a calibration (a result file) against new captures",
                       epilog=VERIFY_EXAMPLES, formatter_class=HelpFormatter)
    v.add_argument("result", help="a result file of axbycz calibrate / hand-eye / robot-world (.json or .yaml)")
    v.add_argument("data", help="new captures: a CSV or JSON file with the columns the calibration read (>= 3 rows)")
    v.add_argument("--noise", action="append", metavar="SPEC",
                   help="the new captures' noise as calibrate takes it (default: the result's estimated noise)")
    v.add_argument("--alpha", type=ranged(float, 0, 1, lo_open=True, hi_open=True), default=1e-3,
                   help="level of the test (the chance of calling a good calibration moved)")
    v.set_defaults(func=cmd_verify)
