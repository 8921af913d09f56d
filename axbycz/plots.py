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


def plot_residuals(result: CalibrationResult, path: str, *, first_line: int | None = None) -> None:
    """Per-measurement rotation (deg), translation (mm) and whitened residual norms as a PNG,
    outliers in red; the whitened panel shows the outlier threshold."""
    plt = require_matplotlib()
    r = result.residuals
    idx = np.arange(len(r.whitened)) + (first_line or 0)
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
    axes[2].set_xlabel("file line" if first_line else "measurement")
    axes[0].set_title(f"{result.problem} residuals ({result.method})")
    save_figure(fig, path)
    plt.close(fig)
