"""Plots (matplotlib, optional extra): residuals of one calibration."""
from __future__ import annotations

import io as _io

import numpy as np

from axbycz.io import write_atomic
from axbycz.result import CalibrationResult
from axbycz.stats import chi2_quantile

__all__ = ["plot_residuals", "require_matplotlib"]


def require_matplotlib():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ValueError("plots need matplotlib: pip install 'axbycz[plot]'") from None
    return plt


def save_figure(fig, path: str) -> None:
    """Render to memory first, then write atomically (a failed plot leaves no partial file)."""
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    write_atomic(path, buf.getvalue())


def plot_residuals(result: CalibrationResult, path: str, *, first_line: int | None = None, lines=None) -> None:
    """Per-measurement rotation (deg), translation (mm) and whitened residual norms as a PNG,
    outliers in red; the whitened panel shows the outlier threshold."""
    plt = require_matplotlib()
    r = result.residuals
    idx = np.asarray(lines) if lines is not None else np.arange(len(r.whitened)) + (first_line or 0)
    out = np.zeros(len(r.whitened), dtype=bool)
    out[result.outliers] = True
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, values, label in zip(axes, (r.rotation_deg, r.translation_mm, r.whitened),
                                 ("rotation (deg)", "translation (mm)", "whitened norm")):
        ax.bar(idx[~out], values[~out], color="tab:blue", width=0.8)
        if out.any():
            ax.bar(idx[out], values[out], color="tab:red", width=0.8, label="flagged outlier")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[2].axhline(np.sqrt(chi2_quantile(0.999, 6)), color="k", ls="--", lw=1, label="outlier threshold")
    axes[2].set_ylim(0, max(axes[2].get_ylim()[1], 1.25 * np.sqrt(chi2_quantile(0.999, 6))))
    axes[2].legend(loc="upper right")
    axes[2].set_xlabel("file line" if (first_line or lines is not None) else "measurement")
    axes[0].set_title(f"{result.problem} residuals ({result.method})")
    save_figure(fig, path)
    plt.close(fig)


def plot_plan(plan, path: str, *, arm1, arm2, nominal, noise, camera, seed: int = 0, mount: str = "eye_in_hand",
              collision: bool = False) -> None:
    """Predicted 1-sigma (rotation deg, translation mm) of each unknown against the number of
    captures: the plan (in capture order) and the median of random visible sets (drawn as the
    plan's candidates: the same mount and collision filter)."""
    from axbycz.plan import random_visible_sigmas
    plt = require_matplotlib()
    n = len(plan.predicted_by_step)
    unknowns = list(plan.predicted)
    ns = list(range(4, 2 * n + 1, max(1, n // 5)))
    base = random_visible_sigmas(arm1, arm2, nominal, noise, camera, ns, seed, mount=mount, collision=collision)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, unit in ((axes[0], "rot_deg", "deg"), (axes[1], "trans_mm", "mm")):
        for u in unknowns:
            steps = [s[u][key] for s in plan.predicted_by_step]
            k0 = next((k for k, v in enumerate(steps) if np.isfinite(v)), n)
            k0 = max(k0, 3)                                  # from 4 captures, as the baseline
            line, = ax.plot(range(k0 + 1, n + 1), steps[k0:], "-o", ms=3, label=f"{u} planned")
            ax.plot(ns, [base[m][u][key] for m in ns], "--", color=line.get_color(), label=f"{u} random visible")
        ax.set_xlabel("captures")
        ax.set_ylabel(f"predicted 1-sigma ({unit})")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Planned ({plan.criterion}-criterion) vs random visible captures")
    fig.tight_layout()
    save_figure(fig, path)
