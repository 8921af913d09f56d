"""Measurement noise: right perturbations ``T <- T Exp(xi)`` of poses (xi = [rot; trans]).

All draws take a ``numpy.random.Generator``; nothing here has a global seed.
"""
from __future__ import annotations

import gtsam
import numpy as np
from scipy.stats import uniform_direction

from axbycz.presets import PAPER_LEVELS, isotropic_covariance, paper_half_widths

__all__ = ["perturb", "gaussian_noise", "isotropic_covariance", "PAPER_LEVELS", "UniformNoise",
           "paper_noise", "inject_outliers", "encoder_noise", "shared_gaussian_noise"]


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


def shared_gaussian_noise(T: np.ndarray, cov, rng: np.random.Generator) -> np.ndarray:
    """As gaussian_noise, but one draw per distinct pose: records that repeat a pose (an arm
    held still) keep one reading with one error, as a held arm's controller reports it.

    cov: one 6x6 covariance (GTSAM's Pose3 tangent, rad and m)."""
    T = np.asarray(T, dtype=float)
    _, first, inverse = np.unique(T.reshape(len(T), 16), axis=0, return_index=True, return_inverse=True)
    return gaussian_noise(T[first], cov, rng)[inverse.reshape(-1)]


def _psd_sqrt(c: np.ndarray) -> np.ndarray:
    """Square roots L (L L^T = c) of PSD matrices (..., 6, 6), singular ones allowed."""
    w, V = np.linalg.eigh(c)
    return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


# --------------------------------------------------------------------------- paper presets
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
    """n directions uniform on the unit sphere (scipy's uniform_direction), (n, 3)."""
    return uniform_direction(3).rvs(n, random_state=rng).reshape(n, 3)


def paper_noise(level: str) -> dict:
    """{'A', 'B', 'C'} -> UniformNoise of the paper's Table I level ('low', 'medium', 'high')."""
    hw = paper_half_widths(level)
    ac = UniformNoise(*hw["A"])          # one model for both arms (A and C share the level)
    return {"A": ac, "B": UniformNoise(*hw["B"]), "C": ac}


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
