"""Named noise levels: the seed paper's Table I, as covariances for calibrate().

The paper draws uniform noise: a rotation of angle U(-a, a) about a random axis and a
translation of length U(-b, b) along a random direction, per pose.  Its covariance in
GTSAM's Pose3 tangent (right perturbation, rotation first) is ``diag(a^2/9 I3, b^2/9 I3)``
(see axbycz.sim.noise.UniformNoise, which draws it).
"""
from __future__ import annotations

import numpy as np

__all__ = ["PAPER_LEVELS", "isotropic_covariance", "paper_half_widths", "paper_covariances"]

#: The seed paper's Table I: (rotation half-width deg, translation half-width mm) per level,
#: for A and C, and for B (the sensor, double).
PAPER_LEVELS = {
    "low": {"AC": (0.01, 0.05), "B": (0.02, 0.1)},
    "medium": {"AC": (0.05, 0.25), "B": (0.1, 0.5)},
    "high": {"AC": (0.1, 0.5), "B": (0.2, 1.0)},
}


def isotropic_covariance(sigma_rot: float, sigma_trans: float) -> np.ndarray:
    """6x6 covariance diag(sigma_rot^2 I3, sigma_trans^2 I3) in rad and m."""
    return np.diag([sigma_rot ** 2] * 3 + [sigma_trans ** 2] * 3)


def paper_half_widths(level: str) -> dict:
    """{'A', 'B', 'C'} -> (rotation half-width rad, translation half-width m) of a Table I level."""
    if level not in PAPER_LEVELS:
        raise ValueError(f"unknown noise level {level!r}; choose from {sorted(PAPER_LEVELS)}")
    spec = PAPER_LEVELS[level]
    ac = (float(np.radians(spec["AC"][0])), spec["AC"][1] * 1e-3)
    b = (float(np.radians(spec["B"][0])), spec["B"][1] * 1e-3)
    return {"A": ac, "B": b, "C": ac}


def paper_covariances(level: str) -> dict:
    """{'A', 'B', 'C'} -> 6x6 covariance of the uniform noise of a Table I level."""
    return {k: isotropic_covariance(a / 3.0, b / 3.0) for k, (a, b) in paper_half_widths(level).items()}
