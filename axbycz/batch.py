"""Many data sets at once (one per cell of a fleet): each calibrated as ``axbycz calibrate``
would, its result written to ``<out_dir>/<stem>.json``, a summary row per file; a bad file
never stops the rest."""
from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import time

__all__ = ["SUMMARY_COLUMNS", "calibrate_file", "run_batch", "summary_csv"]

SUMMARY_COLUMNS = ("file", "status", "exit_code", "message", "residual_rms_whitened",
                   "X_sigma_rot_deg", "X_sigma_trans_mm", "Y_sigma_rot_deg", "Y_sigma_trans_mm",
                   "Z_sigma_rot_deg", "Z_sigma_trans_mm")


def calibrate_file(path: str, out_dir: str, options: tuple = ()) -> dict:
    """Run ``axbycz calibrate PATH --quiet --out OUT_DIR/<stem>.json OPTIONS`` in this process
    and return its summary row (the command's exit code and last error message)."""
    from axbycz.cli import EXIT_INTERRUPTED, main
    out = _result_path(path, out_dir)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(["calibrate", path, "--quiet", "--out", out, *options])
            if code == EXIT_INTERRUPTED:              # Ctrl-C stops the batch, not just this file
                raise KeyboardInterrupt
        except SystemExit as exc:                     # argparse usage errors
            code = int(exc.code or 2)
        except Exception as exc:                      # never let one file stop the batch
            print(f"error: {type(exc).__name__}: {exc}", file=err)
            code = 1
    messages = [line[len("error: "):] for line in err.getvalue().splitlines() if line.startswith("error")]
    if code == 0:
        return _ok_row(path, out)
    row: dict = {c: "" for c in SUMMARY_COLUMNS}
    row.update(file=path, status="error", exit_code=code, message=messages[-1] if messages else "")
    return row


def _result_path(path: str, out_dir: str) -> str:
    return os.path.join(out_dir, os.path.splitext(os.path.basename(path))[0] + ".json")


def _ok_row(path: str, out: str) -> dict:
    """The summary row of a file calibrated into the result ``out``."""
    row: dict = {c: "" for c in SUMMARY_COLUMNS}
    row.update(file=path, status="ok", exit_code=0, message="")
    with open(out) as f:
        data = json.load(f)
    w = [r["whitened"] for r in data["residuals"]]
    row["residual_rms_whitened"] = f"{(sum(x * x for x in w) / len(w)) ** 0.5:.6g}"
    for k in "XYZ":
        entry = data.get(k)
        if isinstance(entry, dict) and entry.get("sigma_rot_deg") is not None:
            row[f"{k}_sigma_rot_deg"] = f"{max(entry['sigma_rot_deg']):.6g}"
            row[f"{k}_sigma_trans_mm"] = f"{max(entry['sigma_trans_mm']):.6g}"
    return row


def run_batch(files, out_dir: str, options=(), *, jobs: int | None = None, executor: str = "processes",
              scheduler: str | None = None) -> tuple:
    """(summary rows of every file in the given order, complete): see :func:`calibrate_file`.
    After Ctrl-C (every worker stopped) the files not finished get the status "interrupted"
    and complete is False."""
    from axbycz.executors import TasksInterrupted, map_tasks
    started = time.time()
    try:
        return map_tasks(calibrate_file, [(f, out_dir, tuple(options)) for f in files], jobs=jobs,
                         executor=executor, scheduler=scheduler), True
    except TasksInterrupted as stop:
        rows = []
        for i, f in enumerate(files):
            if i in stop.done:
                rows.append(stop.done[i])
                continue
            out = _result_path(f, out_dir)
            if os.path.exists(out) and os.path.getmtime(out) >= started:     # written (atomically) by this run
                rows.append(_ok_row(f, out))                                  # as the interrupt came
                continue
            row = {c: "" for c in SUMMARY_COLUMNS}
            row.update(file=f, status="interrupted", exit_code="",
                       message="not calibrated in this run (interrupted); a result beside it is from an earlier run")
            rows.append(row)
        return rows, False


def summary_csv(rows: list) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()
