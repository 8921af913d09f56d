"""Chi-square and normal distribution functions (scipy.stats), in the names the package uses."""
from __future__ import annotations

import functools

from scipy import stats

__all__ = ["chi2_cdf", "chi2_sf", "chi2_quantile", "chi2_isf", "norm_sf", "norm_isf", "p_text"]


def chi2_cdf(x: float, dof: float) -> float:
    """P(chi2_dof <= x)."""
    if dof <= 0:
        raise ValueError(f"dof must be positive, got {dof}")
    return float(stats.chi2.cdf(x, dof))


def chi2_sf(x: float, dof: float) -> float:
    """P(chi2_dof > x), accurate in the far tail."""
    if dof <= 0:
        raise ValueError(f"dof must be positive, got {dof}")
    return float(stats.chi2.sf(x, dof))


@functools.lru_cache(maxsize=256)
def chi2_quantile(p: float, dof: float) -> float:
    """x with P(chi2_dof <= x) = p (memoized: the same few quantiles recur)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    return float(stats.chi2.ppf(p, dof))


@functools.lru_cache(maxsize=256)
def chi2_isf(q: float, dof: float) -> float:
    """x with P(chi2_dof > x) = q, accurate for tiny q (family-wise thresholds)."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"q must lie in (0, 1), got {q}")
    return float(stats.chi2.isf(q, dof))


def norm_sf(z: float) -> float:
    """P(N(0, 1) > z), accurate in the far tail."""
    return float(stats.norm.sf(z))


def norm_isf(q: float) -> float:
    """z with P(N(0, 1) > z) = q."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"q must lie in (0, 1), got {q}")
    return float(stats.norm.isf(q))


def p_text(p: float) -> str:
    """A p-value for a message: two digits, or '< 1e-300' where it underflows to 0 (never 'p = 0')."""
    return "< 1e-300" if p == 0 else f"= {p:.2g}"
