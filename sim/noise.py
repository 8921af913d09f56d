"""Measurement noise: right perturbations ``T <- T Exp(xi)`` of poses (xi = [rot; trans]).

All draws take a ``numpy.random.Generator``; nothing here has a global seed.
"""
from __future__ import annotations

import gtsam
import numpy as np

__all__ = ["perturb", "gaussian_noise", "isotropic_covariance", "PAPER_LEVELS", "UniformNoise",
           "paper_noise", "inject_outliers", "encoder_noise"]


def isotropic_covariance(sigma_rot: float, sigma_trans: float) -> np.ndarray:
    """6x6 covariance diag(sigma_rot^2 I3, sigma_trans^2 I3) in rad and m."""
    return np.diag([sigma_rot ** 2] * 3 + [sigma_trans ** 2] * 3)


def perturb(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Poses (N, 4, 4) right-perturbed by tangent vectors (N, 6): ``T_i Exp(xi_i)``."""
    return np.asarray(T) @ np.stack([gtsam.Pose3.Expmap(x).matrix() for x in xi])


def gaussian_noise(T: np.ndarray, cov, rng: np.random.Generator) -> np.ndarray:
    """Poses (N, 4, 4) with Gaussian right-perturbation noise of covariance ``cov``.

    cov: one 6x6 covariance for all poses or (N, 6, 6), in GTSAM's Pose3 tangent.
    """
    T = np.asarray(T, dtype=float)
    n = len(T)
    cov = np.broadcast_to(np.asarray(cov, dtype=float), (n, 6, 6))
    L = _psd_sqrt(cov)
    xi = np.einsum("nij,nj->ni", L, rng.standard_normal((n, 6)))
    return perturb(T, xi)


def _psd_sqrt(c: np.ndarray) -> np.ndarray:
    """Square roots L (L L^T = c) of PSD matrices (..., 6, 6), singular ones allowed."""
    w, V = np.linalg.eigh(c)
    return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


# --------------------------------------------------------------------------- paper presets
#: The seed paper's Table I: (rotation half-width deg, translation half-width mm) per level,
#: for A and C, and for B (the sensor, double).
PAPER_LEVELS = {
    "low": {"AC": (0.01, 0.05), "B": (0.02, 0.1)},
    "medium": {"AC": (0.05, 0.25), "B": (0.1, 0.5)},
    "high": {"AC": (0.1, 0.5), "B": (0.2, 1.0)},
}


class UniformNoise:
    """The paper's uniform noise on one pose: ``T <- T Exp([theta u; l w])``.

    theta ~ U(-a, a) (rad) about a uniformly random unit axis u, l ~ U(-b, b) (m) along a
    uniformly random unit direction w, drawn independently for every pose.  The perturbation
    is a right perturbation (as every covariance in axbycz), so the equivalent covariance is
    exact: ``E[xi xi^T] = diag(a^2/9 I3, b^2/9 I3)`` (E[theta^2] = a^2/3, spread over 3 axes).
    """

    def __init__(self, rot_half_width_rad: float, trans_half_width_m: float):
        self.a = float(rot_half_width_rad)
        self.b = float(trans_half_width_m)

    def covariance(self) -> np.ndarray:
        return isotropic_covariance(self.a / 3.0, self.b / 3.0)

    def sample_tangent(self, n: int, rng: np.random.Generator) -> np.ndarray:
        u = _unit_vectors(rng, n)
        w = _unit_vectors(rng, n)
        return np.hstack([u * rng.uniform(-self.a, self.a, (n, 1)), w * rng.uniform(-self.b, self.b, (n, 1))])

    def apply(self, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return perturb(np.asarray(T, dtype=float), self.sample_tangent(len(T), rng))


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def paper_noise(level: str) -> dict:
    """{'A', 'B', 'C'} -> UniformNoise of the paper's Table I level ('low', 'medium', 'high')."""
    if level not in PAPER_LEVELS:
        raise ValueError(f"unknown noise level {level!r}; choose from {sorted(PAPER_LEVELS)}")
    spec = PAPER_LEVELS[level]
    ac = UniformNoise(np.radians(spec["AC"][0]), spec["AC"][1] * 1e-3)
    b = UniformNoise(np.radians(spec["B"][0]), spec["B"][1] * 1e-3)
    return {"A": ac, "B": b, "C": ac}


def inject_outliers(T: np.ndarray, fraction: float, rng: np.random.Generator, *,
                    rot_rad: float = 0.3, trans_m: float = 0.05) -> tuple:
    """Corrupt a random ``fraction`` of poses by large right perturbations (Gaussian with the
    given per-axis scales).  Returns (poses, indices of the corrupted ones)."""
    T = np.array(T, dtype=float)
    k = int(round(fraction * len(T)))
    idx = np.sort(rng.choice(len(T), size=k, replace=False))
    xi = np.hstack([rng.normal(size=(k, 3)) * rot_rad, rng.normal(size=(k, 3)) * trans_m])
    T[idx] = perturb(T[idx], xi)
    return T, idx


def encoder_noise(q: np.ndarray, sigma, rng: np.random.Generator) -> np.ndarray:
    """Joint readings with Gaussian encoder noise of per-joint sigma (rad), scalar or (dof,)."""
    q = np.asarray(q, dtype=float)
    return q + rng.standard_normal(q.shape) * np.broadcast_to(np.asarray(sigma, dtype=float), q.shape[-1:])
