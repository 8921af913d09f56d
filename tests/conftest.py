import numpy as np
import pytest

from axbycz.sim.noise import gaussian_noise
from axbycz.sim.synthetic import random_problem


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def noisy(problem, covs: dict, rng):
    """Measurements of ``problem`` with Gaussian noise of the given covariances (name -> 6x6)."""
    return {k: (gaussian_noise(v, covs[k], rng) if covs.get(k) is not None else v)
            for k, v in problem.measurements.items()}


def make_problem(n, rng, **kw):
    return random_problem(n, rng, **kw)
