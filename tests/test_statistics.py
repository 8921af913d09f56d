"""Monte Carlo properties of the estimator: honest covariances, efficiency, initialization.

Every trial is seeded; the bounds are family-wise 99% intervals of the statistic under the
claim (Bonferroni over the unknowns a test checks).
"""
import math

import numpy as np
import pytest
from scipy.stats import ttest_rel

import axbycz
from axbycz.engine.metrics import nees, pose_errors, tangent_error
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_axxb_problem, random_axyb_problem, random_problem
from axbycz.engine.stats import chi2_quantile

TRIALS = 200

COV_AC = np.diag([1e-6, 1e-6, 1e-6, 4e-7, 4e-7, 4e-7])          # 1 mrad, 0.63 mm
COV_B = np.diag([4e-6, 1e-6, 9e-6, 1e-6, 4e-6, 2.5e-5])         # anisotropic sensor noise


def nees_interval(trials: int, dof: int = 6, family: int = 3) -> tuple:
    """Family-wise 99% interval of the means of `trials` chi2_dof variables, one mean per
    unknown (`family` of them, Bonferroni)."""
    k = trials * dof
    q = 0.01 / 2 / family
    return chi2_quantile(q, k) / trials, chi2_quantile(1 - q, k) / trials


def run_trials(n, given: bool, trials=TRIALS, seed0=0, covs=None):
    covs = covs or {"A": COV_AC, "B": COV_B, "C": COV_AC}
    stats = {k: {"nees": [], "err": [], "cov": []} for k in "XYZ"}
    for t in range(trials):
        rng = np.random.default_rng(seed0 + t)
        p = random_problem(n, rng)
        m = p.noisy(covs, rng)
        kw = {f"cov_{k}": v for k, v in covs.items()} if given else {}
        r = axbycz.calibrate(m["A"], m["B"], m["C"], **kw)
        for k in "XYZ":
            P = r.covariance(k)
            stats[k]["nees"].append(nees(r.estimates[k], p.truth[k], P))
            stats[k]["err"].append(tangent_error(r.estimates[k], p.truth[k]))
            stats[k]["cov"].append(P)
    return stats


@pytest.fixture(scope="module")
def given_noise_trials():
    return run_trials(20, given=True)


@pytest.mark.slow
def test_mean_nees_in_99_percent_interval_with_given_noise(given_noise_trials):
    lo, hi = nees_interval(TRIALS)
    for k, s in given_noise_trials.items():
        assert lo <= np.mean(s["nees"]) <= hi, (k, np.mean(s["nees"]), lo, hi)


@pytest.mark.slow
def test_rms_error_matches_covariance_trace(given_noise_trials):
    """RMS rotation / translation errors within 10% of sqrt(mean trace) of their blocks."""
    for k, s in given_noise_trials.items():
        err = np.array(s["err"])
        cov = np.array(s["cov"])
        for sl in (slice(0, 3), slice(3, 6)):
            rms = math.sqrt(np.mean(np.sum(err[:, sl] ** 2, axis=1)))
            bound = math.sqrt(np.mean(np.trace(cov[:, sl, sl], axis1=1, axis2=2)))
            assert abs(rms / bound - 1) < 0.10, (k, sl, rms, bound)


@pytest.mark.slow
def test_mean_nees_with_estimated_noise():
    """No covariance given: the estimated noise level keeps the covariances honest.

    The sensor noise (B) dominates, as the isotropic residual model assumes."""
    covs = {"B": isotropic_covariance(2e-3, 1.5e-3)}
    stats = run_trials(30, given=False, seed0=10_000, covs=covs)
    # the noise scale is estimated from 6N-18 residual dof; its own spread widens the
    # interval slightly (F-distributed NEES): allow the 99% chi2 interval plus that bias
    lo, hi = nees_interval(TRIALS)
    k_dof = 6 * 30 - 18
    inflate = k_dof / (k_dof - 2)
    for k, s in stats.items():
        assert lo <= np.mean(s["nees"]) <= hi * inflate, (k, np.mean(s["nees"]))


@pytest.mark.slow
def test_mle_at_least_as_accurate_as_linear():
    """Anisotropic B noise: the MLE weights it; the paper's unweighted method cannot.

    Paired one-sided t-tests on the per-trial squared errors (rotation, translation of each
    unknown), family-wise 1% over the six: X and Y are significantly more accurate with the
    MLE (t ~ 4-5 measured); Z, whose error the sensor's anisotropy hardly touches (ratio
    ~0.97-0.99), must not be significantly *less* accurate."""
    covs = {"A": COV_AC, "B": COV_B, "C": COV_AC}
    err = {m: {k: [] for k in "XYZ"} for m in ("mle", "linear")}
    for t in range(60):
        rng = np.random.default_rng(20_000 + t)
        p = random_problem(20, rng)
        m = p.noisy(covs, rng)
        for method in ("mle", "linear"):
            r = axbycz.calibrate(m["A"], m["B"], m["C"], cov_A=COV_AC, cov_B=COV_B, cov_C=COV_AC,
                                 method=method)
            for k in "XYZ":
                xi = tangent_error(r.estimates[k], p.truth[k])
                err[method][k].append([xi[:3] @ xi[:3], xi[3:] @ xi[3:]])
    alpha = 0.01 / 6
    for k in "XYZ":
        mle, lin = np.array(err["mle"][k]), np.array(err["linear"][k])
        for b, block in enumerate(("rotation", "translation")):
            if k in "XY":
                p = ttest_rel(lin[:, b], mle[:, b], alternative="greater").pvalue
                assert p < alpha, (k, block, p, np.sqrt(mle[:, b].mean() / lin[:, b].mean()))
            else:
                p = ttest_rel(mle[:, b], lin[:, b], alternative="greater").pvalue
                assert p > alpha, (k, block, p, np.sqrt(mle[:, b].mean() / lin[:, b].mean()))


@pytest.mark.slow
def test_guess_free_init_reaches_the_true_guess_optimum():
    """>= 99% of 200 generic noisy trials with N >= 10 reach the optimum found from the truth
    (within 0.02 posterior sigma: twice the convergence tolerance; another minimum would be
    many sigmas away)."""
    same = 0
    for t in range(TRIALS):
        rng = np.random.default_rng(30_000 + t)
        n = int(rng.integers(10, 31))
        p = random_problem(n, rng)
        m = p.noisy({"A": COV_AC, "B": COV_B, "C": COV_AC}, rng)
        kw = dict(cov_A=COV_AC, cov_B=COV_B, cov_C=COV_AC)
        free = axbycz.calibrate(m["A"], m["B"], m["C"], **kw)
        ref = axbycz.calibrate(m["A"], m["B"], m["C"], guess=p.truth, **kw)
        d = max(max(pose_errors(free.estimates[k], ref.estimates[k])) for k in "XYZ")
        same += d < 1e-7
    assert same >= 0.99 * TRIALS, same


@pytest.mark.slow
@pytest.mark.parametrize("problem", ["AX=XB", "AX=YB"])
def test_mean_nees_of_the_special_cases_with_given_noise(problem):
    """AX=XB and AX=YB with noise given on both poses: the mean NEES of every unknown (200
    data sets of N = 20) inside the family-wise 99% interval of the mean of chi2_6 variables
    (Bonferroni over the unknowns)."""
    make, fit = ((random_axxb_problem, axbycz.calibrate_axxb) if problem == "AX=XB"
                 else (random_axyb_problem, axbycz.calibrate_axyb))
    covs = {"A": COV_AC, "B": COV_B}
    stats: dict = {}
    for t in range(TRIALS):
        rng = np.random.default_rng(30_000 + t)
        p = make(20, rng)
        m = p.noisy(covs, rng)
        r = fit(m["A"], m["B"], cov_A=COV_AC, cov_B=COV_B)
        for k in p.truth:
            stats.setdefault(k, []).append(nees(r.estimates[k], p.truth[k], r.covariance(k)))
    lo, hi = nees_interval(TRIALS, family=len(stats))
    for k, v in stats.items():
        assert lo <= np.mean(v) <= hi, (problem, k, np.mean(v), lo, hi)


def test_p_values_in_messages_never_read_zero():
    from axbycz.engine.stats import p_text

    assert p_text(0.0) == "< 1e-300" and p_text(4.8e-9) == "= 4.8e-09" and p_text(0.5) == "= 0.5"


def test_serial_correlation_test_holds_its_level_and_sees_drift():
    """The lag-1 Box-Pierce test of standardized residuals in time order: on independent N(0, I6)
    residuals (N = 300) it rejects at 5% in 2-9% of 400 draws (binomial 99.9% band); on
    residuals that follow an AR(1) with coefficient 0.5 it rejects at 0.1% every time."""
    from axbycz.engine.covariance import serial_correlation
    rng = np.random.default_rng(8)
    p = np.array([serial_correlation(rng.normal(size=(300, 6)))["p_value"] for _ in range(400)])
    assert 0.02 <= np.mean(p < 0.05) <= 0.09, np.mean(p < 0.05)
    for _ in range(20):
        e = rng.normal(size=(300, 6))
        u = np.empty_like(e)
        u[0] = e[0]
        for i in range(1, 300):
            u[i] = 0.5 * u[i - 1] + np.sqrt(1 - 0.25) * e[i]
        assert serial_correlation(u)["p_value"] < 1e-3


def test_hac_meat_is_the_long_run_covariance():
    """Newey-West with Andrews' bandwidth: for AR(1) scores (coefficient 0.8, N = 4000) the
    long-run variance of the sum, sigma^2 N / (1 - rho)^2 for unit innovations, is recovered to
    25% on average over 30 draws (Bartlett's bias at that bandwidth is ~10%) where the plain
    sum of squares is 9x too small; for independent scores the bandwidth stays small and the
    meat is the sum of squares to 15%."""
    from axbycz.engine.covariance import hac_meat
    rng = np.random.default_rng(9)
    n, rho = 4000, 0.8
    ratios, plain = [], []
    for _ in range(30):
        e = rng.normal(size=(n, 2))
        s = np.empty_like(e)
        s[0] = e[0] / np.sqrt(1 - rho ** 2)
        for i in range(1, n):
            s[i] = rho * s[i - 1] + e[i]
        meat, L = hac_meat(s)
        truth = n / (1 - rho) ** 2
        ratios.append(np.diag(meat) / truth)
        plain.append(np.sum(s ** 2, axis=0) / truth)
    assert abs(np.mean(ratios) - 1) < 0.25, np.mean(ratios)
    assert np.mean(plain) < 0.15
    meat, L = hac_meat(rng.normal(size=(n, 2)))
    assert L < 10 and np.all(np.abs(np.diag(meat) / n - 1) < 0.15), (L, np.diag(meat) / n)
