"""Chi-square distribution functions (no SciPy dependency).

The regularized lower incomplete gamma function by its series (x < a + 1) or continued
fraction (otherwise), as in Press et al., Numerical Recipes, section 6.2.
"""
from __future__ import annotations

import functools
import math

__all__ = ["chi2_cdf", "chi2_sf", "chi2_quantile"]

_EPS = 1e-15
_MAX_TERMS = 10_000


def _gamma_p(a: float, x: float) -> float:
    if x <= 0.0:
        return 0.0
    log_prefactor = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        term = total = 1.0 / a
        ap = a
        for _ in range(_MAX_TERMS):
            ap += 1.0
            term *= x / ap
            total += term
            if abs(term) < abs(total) * _EPS:
                break
        return min(1.0, total * math.exp(log_prefactor))
    # Lentz's continued fraction for Q(a, x)
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_TERMS):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return max(0.0, 1.0 - math.exp(log_prefactor) * h)


def chi2_cdf(x: float, dof: float) -> float:
    """P(chi2_dof <= x)."""
    if dof <= 0:
        raise ValueError(f"dof must be positive, got {dof}")
    return _gamma_p(0.5 * dof, 0.5 * x)


def chi2_sf(x: float, dof: float) -> float:
    """P(chi2_dof > x)."""
    return 1.0 - chi2_cdf(x, dof)


@functools.lru_cache(maxsize=256)
def chi2_quantile(p: float, dof: float) -> float:
    """x with P(chi2_dof <= x) = p, by bisection (relative accuracy ~1e-12; memoized: the
    same few quantiles are asked on every calibration)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    lo, hi = 0.0, max(1.0, dof)
    while chi2_cdf(hi, dof) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, dof) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)
