"""The ``axbycz`` parser (every subcommand's options from its module), ``run`` (known errors
mapped to exit codes) and ``main``; ``demo`` and ``batch`` (commands that run ``calibrate``).
"""
from __future__ import annotations

import argparse
import os
import sys

from axbycz.cli.common import (EXIT_DEGENERATE, EXIT_IMPLAUSIBLE, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, CommandError,
                            UsageError, message_of,
                            guard_outputs)
from axbycz.cli.args import COUNT, HelpFormatter
from axbycz.cli.calibrate import CALIBRATE_EXAMPLES, HANDEYE_EXAMPLES, add_calibrate_parser, cmd_calibrate
from axbycz.cli.simulate import add_simulate_parser
from axbycz.cli.plan import add_plan_parser
from axbycz.cli.export import add_export_parser
from axbycz.cli.study import add_study_parser
from axbycz.cli.page import add_report_parser
from axbycz.cli.verify import add_verify_parser

BATCH_EXAMPLES = """examples:
  axbycz batch cells/*.csv --out-dir results --jobs 2
  axbycz batch cells/*.csv --out-dir results --executor dask --scheduler tcp://10.0.0.5:8786 \\
      --calibrate-options '--noise medium'

  axbycz batch arms/*.csv --out-dir results --command hand-eye --calibrate-options '--mount eye_to_hand'

Calibrates each file as 'axbycz COMMAND FILE --quiet --out DIR/<stem>.json [--calibrate-options]'
and writes DIR/summary.csv (file, status, exit_code, message, the verdict: data_ok and each unknown's
3-sigma bound in its worst direction in deg and mm, the residual RMS, the largest 1-sigma of each
unknown).  A bad file never stops the rest; the command exits 0 when every file calibrated, 1 otherwise.
"""


def add_batch_parser(sub) -> None:
    """The ``batch`` subcommand's options."""
    b = sub.add_parser("batch", help="calibrate many data sets (a fleet), a result each and a summary",
                       epilog=BATCH_EXAMPLES, formatter_class=HelpFormatter)
    b.add_argument("files", nargs="+", help="data files (as calibrate reads them)")
    b.add_argument("--out-dir", required=True, help="folder for <stem>.json and summary.csv")
    b.add_argument("--jobs", type=COUNT, default=None, help="parallel calibrations (default: all cores)")
    b.add_argument("--executor", choices=["processes", "dask"], default="processes",
                   help="this machine's processes, or dask.distributed (extra 'dask')")
    b.add_argument("--scheduler", metavar="ADDR", help="with --executor dask: a scheduler address "
                                                       "(default: a local cluster)")
    b.add_argument("--command", choices=["calibrate", "hand-eye", "robot-world"], default="calibrate",
                   help="what each file is: two arms (calibrate) or one arm (hand-eye, robot-world)")
    b.add_argument("--calibrate-options", default="", metavar="'OPTIONS'",
                   help="options for every calibrate, quoted as one argument, e.g. '--noise medium'")
    b.set_defaults(func=cmd_batch)



def cmd_batch(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.fleet.batch_runs import run_batch, summary_csv
    from axbycz.io.pose_files import write_atomic
    if os.path.exists(args.out_dir) and not os.path.isdir(args.out_dir):
        raise UsageError(f"--out-dir {args.out_dir}: a file, not a folder")
    stems = [os.path.splitext(os.path.basename(f))[0] for f in args.files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise UsageError(f"files with the same name would share a result: {', '.join(dup)}")
    import shlex
    options = shlex.split(args.calibrate_options)
    own = [o for o in options if o.split("=")[0] in BATCH_OWN]
    if own:
        raise UsageError(f"--calibrate-options: {', '.join(own)} {'are' if len(own) > 1 else 'is'} batch's own (each "
                         f"result goes to --out-dir/<stem>.json, one per file): leave {'them' if len(own) > 1 else 'it'} out")
    outputs = {"summary": (os.path.join(args.out_dir, "summary.csv"), "table")}
    outputs.update({f"result of {f}": (os.path.join(args.out_dir, s + ".json"), "result")
                    for f, s in zip(args.files, stems)})
    os.makedirs(args.out_dir, exist_ok=True)
    if not os.access(args.out_dir, os.W_OK):
        raise UsageError(f"{args.out_dir}: not a writable folder")
    guard_outputs(outputs, args.files)
    import functools
    worker = functools.partial(batch_calibrate_file, command=args.command)
    rows, complete = run_batch(args.files, args.out_dir, worker, options, jobs=args.jobs,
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


#: calibrate's options that batch sets itself for each file: not accepted in --calibrate-options
BATCH_OWN = ("--out", "--plot", "--report")


#: The command each bundled sample (axbycz.io.samples) is calibrated with by ``demo``.
DEMO_COMMANDS = {
    "default": ["calibrate", "{data}"],
    "eye_in_hand": ["hand-eye", "{data}"],
    "eye_to_hand": ["hand-eye", "{data}", "--mount", "eye_to_hand"],
    "images": ["hand-eye", "--images", "{data}", "--poses", "{data}/robot.csv", "--image-column", "image",
               "--board", "chessboard:9x6:0.025"],
}


def demo_files(sample: str = "default") -> tuple:
    """A bundled sample's data file (folder, for images) and its truth file."""
    from axbycz.io.samples import sample_path, truth_path_of
    return sample_path(sample), truth_path_of(sample)


def demo_command(sample: str) -> list:
    """The command line ``axbycz demo --sample SAMPLE`` runs (without --truth / --out / ...)."""
    data, _ = demo_files(sample)
    return [a.replace("{data}", data) for a in DEMO_COMMANDS[sample]]


def add_demo_parser(sub) -> None:
    """The ``demo`` subcommand's options."""
    d = sub.add_parser("demo", help="calibrate a bundled sample and compare with its truth",
                       epilog="examples:\n  axbycz demo --out demo_result.json\n"
                              "  axbycz demo --sample eye_in_hand    # one arm, a camera on its flange\n"
                              "  axbycz demo --sample images --report page.html",
                       formatter_class=HelpFormatter)
    d.add_argument("--sample", choices=list(DEMO_COMMANDS), default="default",
                   help="default: two arms (AXB=YCZ); eye_in_hand / eye_to_hand: one arm, the camera on the flange "
                        "/ fixed; images: hand-eye from 15 images of a chessboard")
    d.add_argument("--hand-eye", action="store_true", help="the same as --sample eye_in_hand")
    d.add_argument("--out", help="also write the result file")
    d.add_argument("--plot", metavar="PNG")
    d.add_argument("--report", metavar="HTML", help="also write the HTML report")
    d.set_defaults(func=cmd_demo)


def cmd_demo(args, out=None) -> int:
    from axbycz.io.samples import SAMPLES
    out = out or sys.stdout
    sample = "eye_in_hand" if getattr(args, "hand_eye", False) else getattr(args, "sample", "default")
    data, truth = demo_files(sample)
    print(f"axbycz demo: {SAMPLES[sample][2]}\n(bundled {os.path.relpath(data)}), noise not given: estimated "
          f"from the data.\n", file=out)
    argv = demo_command(sample) + ["--truth", truth]
    for flag in ("out", "plot", "report"):
        if getattr(args, flag, None):
            argv += [f"--{flag}", getattr(args, flag)]
    return cmd_calibrate(build_parser().parse_args(argv), out)


def add_samples_parser(sub) -> None:
    """The ``samples`` subcommand's options."""
    s = sub.add_parser("samples", help="list the bundled samples, or copy them into a folder to try the recipes on",
                       epilog="example:\n  axbycz samples --copy .    # default.csv, eye_in_hand.csv, ..., images/",
                       formatter_class=HelpFormatter)
    s.add_argument("--copy", metavar="DIR", help="copy every sample (data and truth files, the images folder) here")
    s.set_defaults(func=cmd_samples)


def cmd_samples(args, out=None) -> int:
    """List the samples, or copy them into ``--copy`` (a file already there is kept if it is the
    same and refused, before anything is copied, if it differs)."""
    import filecmp
    import shutil

    from axbycz.io.samples import SAMPLES, sample_path, truth_path_of
    out = out or sys.stdout
    here = os.path.dirname(sample_path("default"))
    files = sorted({os.path.relpath(p, here) for name in SAMPLES for p in (
        [os.path.join(sample_path(name), f) for f in sorted(os.listdir(sample_path(name)))]
        if os.path.isdir(sample_path(name)) else [sample_path(name), truth_path_of(name)])})
    if not args.copy:
        for name, (path, truth, what) in SAMPLES.items():
            print(f"{name:12s} {path:18s} {what}", file=out)
        return EXIT_OK
    if not os.path.isdir(args.copy):
        raise UsageError(f"--copy {args.copy}: not a folder")
    clash = [f for f in files if os.path.exists(os.path.join(args.copy, f))
             and not filecmp.cmp(os.path.join(here, f), os.path.join(args.copy, f), shallow=False)]
    if clash:
        raise UsageError(f"--copy {args.copy}: {', '.join(clash[:3])} already there and different; nothing copied")
    for f in files:
        os.makedirs(os.path.dirname(os.path.join(args.copy, f)) or args.copy, exist_ok=True)
        shutil.copyfile(os.path.join(here, f), os.path.join(args.copy, f))
    print(f"copied {len(files)} files of {len(SAMPLES)} samples to {args.copy}", file=out)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="axbycz", description="Simultaneous hand-eye (X), robot-robot (Y) and "
                                "tool-flange (Z) calibration: A X B = Y C Z.",
                                epilog="Run 'axbycz COMMAND --help' for each command's options and examples.")
    from axbycz import __version__
    p.add_argument("--version", action="version", version=f"axbycz {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    add_calibrate_parser(sub, "calibrate", "calibrate from a file of measurements", CALIBRATE_EXAMPLES, "AXB=YCZ")
    add_calibrate_parser(sub, "hand-eye", "hand-eye X (AX=XB) from absolute poses A (base->flange), B (target "
                         "in the sensor frame)", HANDEYE_EXAMPLES, "hand-eye")
    add_calibrate_parser(sub, "robot-world", "robot-world X and Y (A X B = Y) from poses A (base->flange), B "
                         "(target in the sensor frame)", HANDEYE_EXAMPLES, "robot-world")

    add_simulate_parser(sub)
    add_demo_parser(sub)
    add_samples_parser(sub)
    add_plan_parser(sub)
    add_export_parser(sub)
    add_batch_parser(sub)
    add_study_parser(sub)
    add_verify_parser(sub)
    add_report_parser(sub)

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
    except CommandError as exc:
        return exc.code, str(exc)
    except DegenerateDataError as exc:
        return EXIT_DEGENERATE, message_of(exc)
    except ImplausibleDataError as exc:
        return EXIT_IMPLAUSIBLE, message_of(exc)
    except (ValueError, OSError) as exc:
        # files that cannot be read or written, a scheduler that cannot be reached: the
        # message says which
        return EXIT_INPUT, message_of(exc)


def main(argv=None) -> int:
    code, message = run(argv)
    if code == EXIT_INTERRUPTED and not message:
        print("interrupted: no output written", file=sys.stderr)
    elif message:
        print(f"error: {message}", file=sys.stderr)
    return code


def batch_calibrate_file(path: str, out_dir: str, options: tuple = (), command: str = "calibrate") -> dict:
    """The batch's worker: ``axbycz COMMAND PATH --quiet --out OUT_DIR/<stem>.json OPTIONS``
    (calibrate, hand-eye or robot-world) in this process (its report and warnings kept off the
    batch's output), as a summary row."""
    import contextlib
    import io

    from axbycz.fleet.batch_runs import result_path, summary_row
    out = result_path(path, out_dir)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code, message = run([command, path, "--quiet", "--out", out, *options])
        except SystemExit as exc:                     # argparse usage errors: its own last line
            lines = err.getvalue().strip().splitlines()
            code, message = int(exc.code or 2), (lines[-1] if lines else "bad --calibrate-options")
        except Exception as exc:                      # never let one file stop the batch
            code, message = 1, f"{type(exc).__name__}: {exc}"
    if code == EXIT_INTERRUPTED:                      # Ctrl-C stops the batch, not just this file
        raise KeyboardInterrupt
    return summary_row(path, out if code == EXIT_OK else None, code, message)
