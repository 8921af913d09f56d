"""The seed paper's simulation study (Section III, Table I, Fig. 2), extended with our MLE and
the Cramer-Rao bound.

For every noise level x number of measurements N x trial, one seeded draw of the default
two-PUMA-560 cell gives

* N synchronized measurements (both arms moving) for the simultaneous methods ``mle``
  (calibrate() with the level's equivalent covariances), ``mle_estimated`` (the default
  call: calibrate() with nothing given, the noise of A, B and C estimated, robust default)
  and ``linear`` (the paper's method);
* the same total N split over the two acquisition protocols (ceil(N/2) with arm 2 still,
  floor(N/2) with arm 1 still) for ``two_step`` and ``three_step`` (sim.baselines);

all with the paper's uniform noise of that level.  Errors follow the paper's eq. (28).  The
bound columns are sqrt(trace) of the rotation / translation blocks of the inverse Fisher
information of the simultaneous data at the trial's truth with the level's covariance (the
same bound is repeated on the baseline rows, whose designs differ).  The random stream of a
trial depends only on (seed, level, N, trial), so results do not depend on --jobs.
"""
from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass

import numpy as np

from axbycz.engine.bounds import crlb, crlb_sigmas
from axbycz.calibration import calibrate
from axbycz.errors import DegenerateDataError
from axbycz.fleet.executors import map_tasks
from axbycz.factors.measurements import pose3_list
from axbycz.engine.initialization import initialize_axbycz
from axbycz.engine.metrics import pose_errors
from axbycz.sim.baselines import BaselineFailed, three_step, tsai_axxb, two_step
from axbycz.sim.noise import PAPER_LEVELS, paper_noise
from axbycz.sim.scenario import default_scenario

__all__ = ["METHODS", "DEFAULT_METHODS", "COLUMNS", "StudyConfig", "run_trial", "run_study", "rows_to_csv", "read_rows",
           "summarize", "format_summary", "plot_study"]

METHODS = ("mle", "mle_estimated", "linear", "two_step", "three_step")
#: The default grid's methods: the paper's comparison and our MLE told the noise.  The default
#: call (mle_estimated) doubles the cost of a study: ask for it with ``methods=METHODS``
#: (``--methods mle,mle_estimated,linear,two_step,three_step``).
DEFAULT_METHODS = ("mle", "linear", "two_step", "three_step")
LEVELS = ("low", "medium", "high")
COLUMNS = ("method", "level", "n", "trial", "unknown", "rot_err_deg", "trans_err_mm",
           "crlb_rot_deg", "crlb_trans_mm", "failed", "solve_ms")


@dataclass
class StudyConfig:
    """The study grid (defaults: the paper's, N = 5..100 step 5, 500 trials, all methods)."""

    trials: int = 500
    ns: tuple = tuple(range(5, 101, 5))
    levels: tuple = LEVELS
    methods: tuple = DEFAULT_METHODS
    seed: int = 0
    jobs: int | None = None
    arm1: str = "puma560"
    arm2: str = "puma560"
    executor: str = "processes"        # or "dask" (axbycz.fleet.executors)
    scheduler: str | None = None       # a Dask scheduler address (default: a LocalCluster)

    def __post_init__(self):
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise ValueError(f"unknown method(s) {bad}; choose from {METHODS}")
        bad = [lv for lv in self.levels if lv not in PAPER_LEVELS]
        if bad:
            raise ValueError(f"unknown level(s) {bad}; choose from {LEVELS}")
        if any(n < 1 for n in self.ns) or self.trials < 1:
            raise ValueError("ns and trials must be positive")


def _apply(noise: dict, d, rng) -> dict:
    return {k: noise[k].apply(getattr(d, k), rng) for k in "ABC"}


def _solve(method: str, sim: dict, split: tuple, covs: dict, linear: dict | None, shared: dict) -> dict:
    """Estimates (gtsam.Pose3) of one method.  ``linear`` (the paper's method on the same data, if it
    was run) seeds the MLE as its guess: the same optimum as calibrate()'s own initializer,
    without solving the linear problem twice.  ``shared`` keeps the Tsai X of protocol X, the
    common first step of the 2-step and 3-step methods (its time is counted once)."""
    if method == "mle":
        return calibrate(sim["A"], sim["B"], sim["C"], guess=linear, **covs).estimates
    if method == "mle_estimated":       # the default call, exactly as a user makes it
        return calibrate(sim["A"], sim["B"], sim["C"]).estimates
    if method == "linear":     # what calibrate(method="linear") returns as estimates
        return initialize_axbycz(sim["A"], sim["B"], sim["C"]).estimates
    if "X" not in shared:
        shared["X"] = tsai_axxb(split[0]["A"], split[0]["B"])
    data_x, data_z = split
    est = (two_step if method == "two_step" else three_step)(data_x, data_z, X=shared["X"])
    return dict(zip("XYZ", pose3_list(np.stack([est[k] for k in "XYZ"]))))


def run_trial(cfg: StudyConfig, level: str, n: int, trial: int, cell=None) -> list:
    """Rows (dicts with COLUMNS) of one trial: every method x unknown."""
    cell = cell or default_scenario(cfg.arm1, cfg.arm2)
    rng = np.random.default_rng([cfg.seed, LEVELS.index(level), n, trial])
    noise = paper_noise(level)
    covs = {f"cov_{k}": noise[k].covariance() for k in "ABC"}
    d = cell.sample(n, rng)
    sim = _apply(noise, d, rng)
    n1 = (n + 1) // 2
    dx, dz = cell.sample_fixed(n1, rng, "arm1"), cell.sample_fixed(n - n1, rng, "arm2")
    split = (_apply(noise, dx, rng), _apply(noise, dz, rng))
    try:
        bound = crlb_sigmas(crlb(d.A, d.B, d.C, cell.X, cell.Y, cell.Z, **covs))
    except np.linalg.LinAlgError:
        bound = {k: (math.nan, math.nan) for k in "XYZ"}
    truth = dict(zip("XYZ", pose3_list(np.stack([cell.truth[k] for k in "XYZ"]))))
    rows = []
    linear = None
    shared: dict = {}
    for method in sorted(cfg.methods, key=lambda m: m != "linear"):    # linear first, it seeds mle
        t0 = time.perf_counter()
        try:
            est = _solve(method, sim, split, covs, linear, shared)
            if method == "linear":
                linear = est
            failed = False
        except (BaselineFailed, DegenerateDataError, np.linalg.LinAlgError, ValueError):
            est, failed = None, True
        ms = 1e3 * (time.perf_counter() - t0)
        for k in "XYZ":
            rot, trans = (math.nan, math.nan) if failed or est is None else pose_errors(est[k], truth[k])
            rows.append({"method": method, "level": level, "n": n, "trial": trial, "unknown": k,
                         "rot_err_deg": math.degrees(rot), "trans_err_mm": 1e3 * trans,
                         "crlb_rot_deg": math.degrees(bound[k][0]), "crlb_trans_mm": 1e3 * bound[k][1],
                         "failed": int(failed), "solve_ms": ms})
    return rows


def _opencv_log(cv2):
    """OpenCV's logging module, if this build has one (it logs Tsai failures to stderr; the
    study records them as failed rows instead)."""
    logging = getattr(getattr(cv2, "utils", None), "logging", None) if cv2 else None
    return logging if logging is not None and hasattr(logging, "setLogLevel") else None


def _run_chunk(cfg: StudyConfig, tasks: list) -> list:
    """Trials of one chunk, with one BLAS and one OpenCV thread (restored afterwards): the
    solvers work on tiny matrices, and thread pools competing with the other workers for the
    cores only slow them down (measured: 2.8x slower per trial with 2 workers on 2 cores)."""
    from threadpoolctl import threadpool_limits
    try:
        import cv2
    except ImportError:
        cv2 = None  # type: ignore[assignment]
    cv_threads = cv2.getNumThreads() if cv2 else 1
    log = _opencv_log(cv2)
    log_level = log.getLogLevel() if log else None
    cell = default_scenario(cfg.arm1, cfg.arm2)
    rows = []
    try:
        if cv2:
            cv2.setNumThreads(1)
        if log:
            log.setLogLevel(log.LOG_LEVEL_SILENT)
        with threadpool_limits(1):
            for level, n, trial in tasks:
                rows.extend(run_trial(cfg, level, n, trial, cell))
    finally:
        if cv2:
            cv2.setNumThreads(cv_threads)
        if log:
            log.setLogLevel(log_level)
    return rows


def run_study(cfg: StudyConfig, progress=None, chunk: int = 25) -> list:
    """All rows of the study, in a fixed order.  ``progress(done, total)`` is called as
    trials complete (the core prints nothing)."""
    tasks = [(lv, n, t) for lv in cfg.levels for n in cfg.ns for t in range(cfg.trials)]
    chunks = [tasks[i:i + chunk] for i in range(0, len(tasks), chunk)]
    done = [0]

    def on_done(i):
        done[0] += len(chunks[i])
        if progress:
            progress(done[0], len(tasks))
    results = map_tasks(_run_chunk, [(cfg, c) for c in chunks], jobs=cfg.jobs, executor=cfg.executor,
                        scheduler=cfg.scheduler, on_done=on_done)
    return [row for chunk_rows in results for row in chunk_rows]


def rows_to_csv(rows: list) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{r[k]:.9g}" if isinstance(r[k], float) else r[k]) for k in COLUMNS})
    return buf.getvalue()


def read_rows(path: str) -> list:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in ("n", "trial", "failed"):
            r[k] = int(r[k])
        for k in ("rot_err_deg", "trans_err_mm", "crlb_rot_deg", "crlb_trans_mm", "solve_ms"):
            r[k] = float(r[k])
    return rows


def summarize(rows: list) -> list:
    """Per (method, level, n, unknown): RMS errors, RMS bounds, their ratio, failures."""
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["method"], r["level"], r["n"], r["unknown"]), []).append(r)
    out = []
    for (method, level, n, unknown), rs in cells.items():
        ok = [r for r in rs if not r["failed"]]
        def rms(key, sel):
            v = np.array([r[key] for r in sel])
            return float(np.sqrt(np.mean(v ** 2))) if len(v) else math.nan
        s = {"method": method, "level": level, "n": n, "unknown": unknown, "trials": len(rs),
             "failed": len(rs) - len(ok), "rms_rot_deg": rms("rot_err_deg", ok),
             "rms_trans_mm": rms("trans_err_mm", ok), "bound_rot_deg": rms("crlb_rot_deg", rs),
             "bound_trans_mm": rms("crlb_trans_mm", rs),
             "solve_ms": float(np.mean([r["solve_ms"] for r in rs]))}
        s["ratio_rot"] = s["rms_rot_deg"] / s["bound_rot_deg"]
        s["ratio_trans"] = s["rms_trans_mm"] / s["bound_trans_mm"]
        out.append(s)
    order = {m: i for i, m in enumerate(METHODS)}
    lv = {m: i for i, m in enumerate(LEVELS)}
    return sorted(out, key=lambda s: (lv[s["level"]], s["n"], order[s["method"]], s["unknown"]))


def format_summary(summary: list, ns=None) -> str:
    """Text table: RMS error and RMS / bound per cell (rot deg | trans mm)."""
    lines = [f"{'level':7s} {'N':>4s} {'method':13s} {'unk':3s} {'rot RMS deg':>12s} {'/bound':>7s} "
             f"{'trans RMS mm':>13s} {'/bound':>7s} {'failed':>7s}"]
    for s in summary:
        if ns is not None and s["n"] not in ns:
            continue
        lines.append(f"{s['level']:7s} {s['n']:4d} {s['method']:13s} {s['unknown']:3s} "
                     f"{s['rms_rot_deg']:12.5f} {s['ratio_rot']:7.3f} {s['rms_trans_mm']:13.4f} "
                     f"{s['ratio_trans']:7.3f} {s['failed']:4d}/{s['trials']}")
    return "\n".join(lines)


def plot_study(rows: list, path: str) -> None:
    """The paper's Fig. 2 layout: RMS rotation (top) and translation (bottom) error vs N for X,
    Y, Z; color = noise level (red high, orange medium, blue low), marker/line = method; the
    bound as thin dotted black lines.  Saved as PNG."""
    from axbycz.report.plots import require_matplotlib, save_figure
    plt = require_matplotlib()
    summary = summarize(rows)
    colors = {"high": "tab:red", "medium": "tab:orange", "low": "tab:blue"}
    styles = {"mle": ("-", "o"), "mle_estimated": (":", "d"), "linear": ("-", "x"),
              "two_step": ("--", "s"), "three_step": ("-.", "^")}
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5), sharex=True)
    for col, unknown in enumerate("XYZ"):
        for row, (key, bkey, label) in enumerate((("rms_rot_deg", "bound_rot_deg", "rotation error (deg)"),
                                                  ("rms_trans_mm", "bound_trans_mm", "translation error (mm)"))):
            ax = axes[row, col]
            for level in LEVELS:
                cells = [s for s in summary if s["level"] == level and s["unknown"] == unknown]
                if not cells:
                    continue
                for method in METHODS:
                    pts = sorted((s["n"], s[key]) for s in cells if s["method"] == method)
                    if pts:
                        ls, mk = styles[method]
                        ax.plot(*zip(*pts), ls=ls, marker=mk, ms=4, color=colors[level], lw=1.2,
                                label=f"{method} ({level})")
                bpts = sorted({(s["n"], s[bkey]) for s in cells if s["method"] == cells[0]["method"]})
                ax.plot(*zip(*bpts), ls=":", color="k", lw=1.0, label="Cramer-Rao bound (per level)" if level == "high" else None)
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
            if row == 0:
                ax.set_title(unknown)
            if col == 0:
                ax.set_ylabel(f"RMS {label}")
            if row == 1:
                ax.set_xlabel("number of measurements N")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=7, fontsize=8, frameon=False)
    fig.suptitle("AXB=YCZ: errors vs N (paper's Fig. 2 layout), with the Cramer-Rao bound (dotted)")
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    save_figure(fig, path)
    plt.close(fig)
