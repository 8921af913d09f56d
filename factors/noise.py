"""GTSAM noise models for loop residuals: Gaussian from a covariance, optionally robust."""
from __future__ import annotations

import math

import gtsam
import numpy as np

__all__ = ["ROBUST_LOSSES", "robust_threshold", "m_estimator", "residual_noise_model"]

ROBUST_LOSSES = ("huber", "cauchy")


def robust_threshold(dim: int = 6, quantile_value: float | None = None) -> float:
    """Default robust-loss threshold on the whitened residual norm of a ``dim``-vector.

    The square root of the 95% chi-square quantile of ``dim`` degrees of freedom, so that
    inliers keep (nearly) full weight; callers may pass their own value.
    """
    from scipy.stats import chi2

    return math.sqrt(float(chi2.ppf(0.95, dim))) if quantile_value is None else float(quantile_value)


def m_estimator(robust: str, threshold: float | None = None, dim: int = 6):
    """GTSAM m-estimator ``"huber"`` or ``"cauchy"`` with its threshold on the whitened
    norm (default :func:`robust_threshold` of ``dim``)."""
    k = robust_threshold(dim) if threshold is None else float(threshold)
    if robust == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(k)
    if robust == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    raise ValueError(f"robust must be None or one of {ROBUST_LOSSES}, got {robust!r}")


def residual_noise_model(cov: np.ndarray, robust: str | None = None,
                         threshold: float | None = None) -> gtsam.noiseModel.Base:
    """Gaussian noise model of a 6x6 covariance, wrapped in a robust loss if asked.

    robust: None, ``"huber"`` or ``"cauchy"``; threshold on the whitened norm (default
    :func:`robust_threshold`).
    """
    base = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=float))
    if robust is None:
        return base
    return gtsam.noiseModel.Robust.Create(m_estimator(robust, threshold, base.dim()), base)
