"""``axbycz study``: the seed paper's simulation study with our estimator and the bound.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from axbycz.cli.common import EXIT_OK, guard_outputs
from axbycz.cli.args import COUNT, HelpFormatter, SEED, int_list, joined

STUDY_EXAMPLES = """examples:
  axbycz study                                   # the paper's full grid: 3 levels x N=5..100 x 500 trials
  axbycz study --trials 50 --ns 10,20,60,100 --out results.csv --plot fig2.png
  axbycz study --levels high --methods mle,two_step --jobs 2 --seed 7

Writes a tidy CSV (one row per trial x method x unknown) with the columns
method,level,n,trial,unknown,rot_err_deg,trans_err_mm,crlb_rot_deg,crlb_trans_mm,failed,solve_ms
and prints RMS errors and RMS / bound per cell.
"""


def cmd_study(args, out=None) -> int:
    out = out or sys.stdout
    from axbycz.io.pose_files import write_atomic
    from axbycz.sim.study import StudyConfig, format_summary, plot_study, rows_to_csv, run_study, summarize
    cfg = StudyConfig(trials=args.trials, ns=int_list(joined(args.ns), "--ns"),
                      levels=tuple(joined(args.levels).split(",")), methods=tuple(joined(args.methods).split(",")),
                      seed=args.seed, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler)
    guard_outputs({"--out": (args.out, "table"), "--plot": (args.plot, "plot")}, [])
    total = cfg.trials * len(cfg.ns) * len(cfg.levels)
    bar = progress_bar(total, args.quiet)
    t0 = time.perf_counter()
    rows = run_study(cfg, progress=bar.update if bar else None)
    elapsed = time.perf_counter() - t0
    if bar:
        bar.close()
    summary = summarize(rows)
    if args.out:
        write_atomic(args.out, rows_to_csv(rows))
    print(format_summary(summary, ns=set(int_list(joined(args.summary_ns), "--summary-ns")) or None), file=out)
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


def progress_bar(total: int, quiet: bool):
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


def add_study_parser(sub) -> None:
    """The ``study`` subcommand's options."""
    st = sub.add_parser("study", help="rerun the seed paper's simulation study (Fig. 2) with our MLE and the bound",
                        epilog=STUDY_EXAMPLES, formatter_class=HelpFormatter)
    st.add_argument("--trials", type=COUNT, default=500, help="data sets per (level, N)")
    st.add_argument("--ns", nargs="+", default=",".join(str(n) for n in range(5, 101, 5)),
                    help="numbers of measurements: '10 20 30' or '10,20,30'")
    st.add_argument("--levels", nargs="+", default="low,medium,high", help="Table I noise levels")
    st.add_argument("--methods", nargs="+", default="mle,linear,two_step,three_step",
                    help="from mle, mle_estimated (the default call: noise not given), linear, two_step, three_step")
    st.add_argument("--seed", type=SEED, default=0, help="seed of every random draw")
    st.add_argument("--jobs", type=COUNT, default=None, help="worker processes (default: all cores)")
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
