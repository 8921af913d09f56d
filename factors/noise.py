"""GTSAM noise models for loop residuals: Gaussian from a covariance, optionally robust."""
from __future__ import annotations

import math

import gtsam
import numpy as np

__all__ = ["ROBUST_LOSSES", "robust_threshold", "residual_noise_model"]

ROBUST_LOSSES = ("huber", "cauchy")


def robust_threshold(dim: int = 6, quantile_value: float | None = None) -> float:
    """Default robust-loss threshold on the whitened residual norm of a ``dim``-vector.

    The square root of the 95% chi-square quantile of ``dim`` degrees of freedom, so that
    inliers keep (nearly) full weight; callers may pass their own value.
    """
    from axbycz.stats import chi2_quantile

    return math.sqrt(chi2_quantile(0.95, dim)) if quantile_value is None else float(quantile_value)


def residual_noise_model(cov: np.ndarray, robust: str | None = None,
                         threshold: float | None = None) -> gtsam.noiseModel.Base:
    """Gaussian noise model of a 6x6 covariance, wrapped in a robust loss if asked.

    robust: None, ``"huber"`` or ``"cauchy"``; threshold on the whitened norm (default
    :func:`robust_threshold`).
    """
    base = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=float))
    if robust is None:
        return base
    k = robust_threshold(base.dim()) if threshold is None else float(threshold)
    if robust == "huber":
        est = gtsam.noiseModel.mEstimator.Huber.Create(k)
    elif robust == "cauchy":
        est = gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    else:
        raise ValueError(f"robust must be None or one of {ROBUST_LOSSES}, got {robust!r}")
    return gtsam.noiseModel.Robust.Create(est, base)
