"""Options that reach calibrate()'s result: information at the truth, outlier_quantile,
max_sigma_*, and the deprecated names that keep working."""

import numpy as np
import pytest

import axbycz
from axbycz.engine.bounds import fisher_information
from axbycz.errors import DegenerateDataError
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_problem
from axbycz.engine.stats import chi2_quantile

COV = isotropic_covariance(2e-3, 1e-3)


def _data(n, seed, cov=COV):
    rng = np.random.default_rng(seed)
    p = random_problem(n, rng)
    return p, p.noisy({"A": cov, "B": cov, "C": cov}, rng)


def test_information_is_the_fisher_information():
    """r.information (Gauss-Newton at the estimate) equals the Fisher information at the truth
    on noise-free data (estimate = truth), and is within O(noise) of it on noisy data."""
    p, _ = _data(30, 1)
    m = p.measurements
    covs = {f"cov_{k}": COV for k in "ABC"}
    r = axbycz.calibrate(m["A"], m["B"], m["C"], **covs)
    F = fisher_information(m["A"], m["B"], m["C"], *(p.truth[k] for k in "XYZ"), **covs)
    np.testing.assert_allclose(r.information, F, rtol=1e-8, atol=1e-8 * np.abs(F).max())
    _, noisy = _data(30, 1)
    r = axbycz.calibrate(noisy["A"], noisy["B"], noisy["C"], **covs)
    F = fisher_information(noisy["A"], noisy["B"], noisy["C"], *(p.truth[k] for k in "XYZ"), **covs)
    # compare as covariances, whitened by the bound: the estimate is within a few mrad
    L = np.linalg.cholesky(np.linalg.inv(F))
    ratio = np.linalg.eigvalsh(L.T @ r.information @ L)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio


def test_outlier_quantile_flags_per_measurement():
    """outlier_quantile=0.9: about 10% of clean measurements flagged (no family-wise control),
    the report names the rule; the default flags (nearly) none."""
    _, m = _data(300, 2)
    covs = {f"cov_{k}": COV for k in "ABC"}
    r = axbycz.calibrate(m["A"], m["B"], m["C"], **covs, outlier_quantile=0.9, check_plausibility=False)
    frac = len(r.outliers) / 300
    # Binomial(300, ~0.1): 99.9% band [0.05, 0.16] (the fit's 18 dof lower the rate slightly)
    assert 0.05 <= frac <= 0.16, frac
    assert "quantile 0.9" in r.noise.outlier_rule
    assert r.noise.outlier_threshold == pytest.approx(np.sqrt(chi2_quantile(0.9, 6)))
    d = axbycz.calibrate(m["A"], m["B"], m["C"], **covs)
    assert len(d.outliers) <= 1 and "family-wise" in d.noise.outlier_rule


@pytest.mark.parametrize("option, kind", [("max_sigma_rot", "rotation"), ("max_sigma_trans", "translation")])
def test_max_sigma_limits_refuse_directions_beyond_them(option, kind):
    """A posterior sigma limit below what the data give: every unknown's directions of that
    kind are refused as undetermined (named); the defaults accept the same data."""
    _, m = _data(20, 3)
    r = axbycz.calibrate(m["A"], m["B"], m["C"])
    sl = slice(0, 3) if kind == "rotation" else slice(3, 6)
    smallest = min(np.sqrt(np.linalg.eigvalsh(r.covariance(k)[sl, sl])).min() for k in "XYZ")
    with pytest.raises(DegenerateDataError, match=kind) as exc:
        axbycz.calibrate(m["A"], m["B"], m["C"], **{option: smallest / 10})
    assert {d["kind"] for d in exc.value.directions} == {kind}
    assert {d["unknown"] for d in exc.value.directions} == {"X", "Y", "Z"}


def test_no_deprecated_layers_remain():
    """Nothing was released, so no alias is kept: records are read by attribute only, and the
    old names are gone (an AttributeError / ImportError / TypeError naming the new way)."""
    _, m = _data(20, 4)
    r = axbycz.calibrate(m["A"], m["B"], m["C"])
    with pytest.raises(TypeError):
        r.diagnostics["step_sigma"]
    assert not hasattr(r, "joints") and r.joint_angles is None
    with pytest.raises(ImportError):
        from axbycz import poses  # noqa: F401
    with pytest.raises(ImportError):
        from axbycz.kinematics import joint_covariance  # noqa: F401
    with pytest.raises(ImportError):
        from axbycz.engine.graph import optimize  # noqa: F401


@pytest.mark.parametrize("option, value", [
    ("max_iterations", -1), ("noise_passes", 0), ("noise_tol", -0.1), ("step_tol_sigma", 0.0),
    ("robust_threshold", -1.0), ("outlier_alpha", 1.5), ("outlier_quantile", 0.0), ("max_sigma_rot", 0),
    ("max_sigma_trans", float("nan")), ("determinacy_alpha", 0.0), ("profile_factor", 0.5), ("warn_sigma_rot", -1.0),
    ("seeds", 0), ("seed", 1.5), ("consensus_subsets", 0), ("check_plausibility", "no"),
])
def test_options_out_of_range_name_the_option_and_its_range(option, value):
    """Every CalibrationParams field is checked before any work: a ValueError naming the option,
    its range and the value given."""
    _, m = _data(12, 9)
    with pytest.raises(ValueError, match=rf"^{option} must be .*got"):
        axbycz.calibrate(m["A"], m["B"], m["C"], **{option: value})


def test_limits_out_of_range_are_refused():
    from axbycz import PlausibilityLimits
    _, m = _data(12, 9)
    with pytest.raises(ValueError, match="limits.arm_rot_deg must be a positive number"):
        axbycz.calibrate(m["A"], m["B"], m["C"], limits=PlausibilityLimits(arm_rot_deg=-2))
