"""Plots (matplotlib, optional extra): residuals of one calibration."""
from __future__ import annotations

import io as _io

import numpy as np

from axbycz.io.pose_files import write_atomic
from axbycz.result import CalibrationResult
from axbycz.engine.stats import chi2_quantile

__all__ = ["plot_residuals", "plot_image_residuals", "require_matplotlib"]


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
    from axbycz.planning.planner import random_visible_sigmas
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


def plot_image_residuals(result, observations, path: str, *, images=None, worst: int = 2,
                         magnify: float = 20.0) -> None:
    """A calibration from images (axbycz.vision.image_calibration.ImageCalibrationResult) as a PNG: the
    reprojection RMS of every image used (px), and for the ``worst`` images the detected
    corners (circles) against the fit's (crosses), the residuals drawn ``magnify`` times long,
    corners left out in orange.  ``images``: image name -> array or file, or a folder (the
    pictures under the overlays; without them, the corners alone)."""
    import os

    plt = require_matplotlib()
    names = list(result.images)
    rms = [result.image_rms[n] for n in names]
    order = sorted(names, key=lambda n: -result.image_rms[n])[:max(worst, 0)]
    fig, axes = plt.subplots(1, 1 + len(order), figsize=(5 + 4.5 * len(order), 4), squeeze=False)
    ax = axes[0, 0]
    ax.bar(range(len(names)), rms, color="tab:blue")
    ax.axhline(result.rms, color="k", ls="--", lw=1, label=f"all corners {result.rms:.3f} px")
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=90, fontsize=6)
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_title(f"{result.problem} from images: corners' noise {result.pixel_sigma:.3f} px")
    ax.legend(fontsize=8)
    by_name = {im.name: im for im in observations.images}
    for ax, name in zip(axes[0, 1:], order):
        im = by_name[name]
        picture: object = None
        if isinstance(images, (str, os.PathLike)) and os.path.isdir(images):
            picture = os.path.join(images, name)
        elif isinstance(images, dict):
            picture = images.get(name)
        if isinstance(picture, (str, os.PathLike)):
            import cv2
            picture = cv2.imread(os.fspath(picture), cv2.IMREAD_GRAYSCALE)
        if picture is not None:
            ax.imshow(picture, cmap="gray")
        pred = result.predicted[name]
        out = np.isin(im.ids, result.outlier_corners.get(name, []))
        d = pred - im.uv
        ax.scatter(im.uv[~out, 0], im.uv[~out, 1], s=14, facecolors="none", edgecolors="lime", label="detected")
        ax.scatter(pred[:, 0], pred[:, 1], s=14, marker="+", color="red", label="fit")
        ax.quiver(im.uv[:, 0], im.uv[:, 1], magnify * d[:, 0], magnify * d[:, 1], angles="xy", scale_units="xy",
                  scale=1, color="yellow", width=0.003)
        if out.any():
            ax.scatter(im.uv[out, 0], im.uv[out, 1], s=30, color="orange", label="left out")
        if observations.size is not None:
            ax.set_xlim(-0.5, observations.size[0] - 0.5)
            ax.set_ylim(observations.size[1] - 0.5, -0.5)
        else:
            ax.invert_yaxis()
        ax.set_title(f"{name}: RMS {result.image_rms[name]:.3f} px (residuals x{magnify:g})", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
