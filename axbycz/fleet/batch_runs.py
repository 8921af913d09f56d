"""Many data sets at once (one per cell of a fleet): each calibrated by a worker (the CLI's:
as ``axbycz calibrate`` would), its result written to ``<out_dir>/<stem>.json``, a summary row
per file; a bad file never stops the rest."""
from __future__ import annotations

import csv
import io
import json
import os
import time
from typing import Callable

__all__ = ["SUMMARY_COLUMNS", "result_path", "summary_row", "run_batch", "summary_csv"]

SUMMARY_COLUMNS = ("file", "status", "exit_code", "message", "data_ok", "first_warning",
                   "X_3sigma_rot_deg", "X_3sigma_trans_mm", "Y_3sigma_rot_deg", "Y_3sigma_trans_mm",
                   "Z_3sigma_rot_deg", "Z_3sigma_trans_mm", "residual_rms_whitened",
                   "X_sigma_rot_deg", "X_sigma_trans_mm", "Y_sigma_rot_deg", "Y_sigma_trans_mm",
                   "Z_sigma_rot_deg", "Z_sigma_trans_mm")


def result_path(path: str, out_dir: str) -> str:
    """Where the batch writes the result of ``path``: ``<out_dir>/<stem>.json``."""
    return os.path.join(out_dir, os.path.splitext(os.path.basename(path))[0] + ".json")


def summary_row(path: str, out: str | None, code, message: str = "") -> dict:
    """The summary row of ``path``: calibrated into the result ``out`` (its verdict, whitened
    residual RMS and largest sigmas read from it), or not (out None: the exit code and message)."""
    row: dict = {c: "" for c in SUMMARY_COLUMNS}
    if out is None:
        row.update(file=path, status="error", exit_code=code, message=message)
        return row
    row.update(file=path, status="ok", exit_code=0, message="")
    with open(out) as f:
        data = json.load(f)
    w = [r["whitened"] for r in data["residuals"]]
    row["residual_rms_whitened"] = f"{(sum(x * x for x in w) / len(w)) ** 0.5:.6g}"
    verdict = data.get("verdict") or {}
    if verdict:
        row["data_ok"] = "yes" if verdict.get("data_ok") else "no"
        row["first_warning"] = verdict.get("first_warning") or ""
        for k, b in (verdict.get("unknowns") or {}).items():
            if k in "XYZ" and b.get("rot_deg") is not None:
                row[f"{k}_3sigma_rot_deg"] = f"{b['rot_deg']:.6g}"
                row[f"{k}_3sigma_trans_mm"] = f"{b['trans_mm']:.6g}"
    for k in "XYZ":
        entry = data.get(k)
        if isinstance(entry, dict) and entry.get("sigma_rot_deg") is not None:
            row[f"{k}_sigma_rot_deg"] = f"{max(entry['sigma_rot_deg']):.6g}"
            row[f"{k}_sigma_trans_mm"] = f"{max(entry['sigma_trans_mm']):.6g}"
    return row


def run_batch(files, out_dir: str, worker: Callable, options=(), *, jobs: int | None = None,
              executor: str = "processes", scheduler: str | None = None) -> tuple:
    """(summary rows of every file in the given order, complete): ``worker(path, out_dir,
    options)`` (a module-level function: it runs in other processes) calibrates one file into
    :func:`result_path` and returns its :func:`summary_row`.  After Ctrl-C (every worker
    stopped) the files not finished get the status "interrupted" and complete is False."""
    from axbycz.fleet.executors import TasksInterrupted, map_tasks
    started = time.time()
    try:
        return map_tasks(worker, [(f, out_dir, tuple(options)) for f in files], jobs=jobs,
                         executor=executor, scheduler=scheduler), True
    except TasksInterrupted as stop:
        rows = []
        for i, f in enumerate(files):
            if i in stop.done:
                rows.append(stop.done[i])
                continue
            out = result_path(f, out_dir)
            if os.path.exists(out) and os.path.getmtime(out) >= started:     # written (atomically) by this run
                rows.append(summary_row(f, out, 0))                           # as the interrupt came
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
