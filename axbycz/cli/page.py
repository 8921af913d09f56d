"""``axbycz report``: a result file's HTML page (axbycz.report.html_report), with the captured
poses where the data file it was computed from is given."""
from __future__ import annotations

import sys

from axbycz.cli.args import HelpFormatter
from axbycz.cli.common import EXIT_OK, UsageError, guard_outputs


def cmd_report(args, out=None) -> int:
    """Write the page of ``args.result`` to ``--out``; ``--data`` must be the file the result was
    computed from (its SHA-256 is in the result)."""
    from axbycz.io.pose_files import PoseFormat, load_dataset, write_atomic
    from axbycz.io.result_files import load_result
    from axbycz.report.html_report import html_report
    guard_outputs({"--out": (args.out, "page")}, [args.result] + ([args.data] if args.data else []))
    stored = load_result(args.result)
    poses = None
    if args.data:
        arms = ("A", "C") if "Z" in stored.unknowns else ("A",)
        names = arms if "pixels" in stored.data else arms[:1] + ("B",) + arms[1:]   # images: the arms' poses
        ds = load_dataset(args.data, None, names, PoseFormat(args.units, args.rotation, args.quat_order))
        recorded = stored.data.get("input_sha256")
        if recorded and ds.sha256 != recorded:
            raise UsageError(f"--data {args.data}: not the file {args.result} was computed from (its SHA-256 "
                             f"differs from the result's input_sha256); give that file, or leave --data out "
                             f"for a page without the captured poses")
        poses = ds.poses
    write_atomic(args.out, html_report(stored.data, poses))
    print(f"HTML report written to {args.out}", file=out or sys.stdout)
    return EXIT_OK


def add_report_parser(sub) -> None:
    """The ``report`` subcommand's options."""
    r = sub.add_parser("report", help="write a result file's report as one self-contained HTML page",
                       epilog="example:\n  axbycz report result.json --data data.csv --out report.html",
                       formatter_class=HelpFormatter)
    r.add_argument("result", help="a result file of axbycz calibrate, hand-eye or robot-world (.json or .yaml)")
    r.add_argument("--out", required=True, metavar="HTML", help="the page to write (.html)")
    r.add_argument("--data", metavar="CSV", help="the pose file the result was computed from (for images its "
                   "--poses file): adds the captured poses to the 3D view, as the file has them (calibrate's "
                   "--invert and --prefix are not applied again)")
    r.add_argument("--units", choices=["m", "mm"], default="m", help="translations in --data")
    r.add_argument("--rotation", default="quat", metavar="quat|rotvec[:deg]|euler:SEQ[:deg]",
                   help="rotation columns of --data, as calibrate's --rotation")
    r.add_argument("--quat-order", choices=["xyzw", "wxyz"], help="as calibrate's --quat-order")
    r.set_defaults(func=cmd_report)
