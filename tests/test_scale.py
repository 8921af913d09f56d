"""A sensor known up to scale: scale='estimate' recovers it; without it such data are refused."""
import json
import re

import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.io.pose_files import write_pose_csv
from axbycz.engine.metrics import tangent_error
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_axxb_problem, random_axyb_problem, random_problem
from axbycz.engine.stats import chi2_quantile

PROBLEMS = {"AXB=YCZ": (random_problem, axbycz.calibrate),
            "AX=XB": (random_axxb_problem, axbycz.calibrate_axxb),
            "AX=YB": (random_axyb_problem, axbycz.calibrate_axyb)}
COV = isotropic_covariance(1e-3, 1e-3)


def _scaled_data(problem, n, seed, s_true, noisy=True):
    make, fit = PROBLEMS[problem]
    rng = np.random.default_rng(seed)
    p = make(n, rng)
    m = p.noisy({k: COV for k in p.measurements}, rng) if noisy else dict(p.measurements)
    m["B"] = np.array(m["B"])
    m["B"][:, :3, 3] /= s_true                      # what an up-to-scale sensor reports
    return p, m, fit


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_noise_free_scale_and_unknowns_exact(problem):
    p, m, fit = _scaled_data(problem, 12, 1, 0.37, noisy=False)
    r = fit(*(m[k] for k in p.measurements), cov_B=COV, scale="estimate")
    assert r.scale == pytest.approx(0.37, rel=1e-9)
    for k in p.truth:
        assert np.abs(tangent_error(r.estimates[k], p.truth[k])).max() < 1e-9
    n = 6 * len(p.truth) + 1
    assert r.joint_covariance().shape == (n, n) and r.information.shape == (n, n)


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_scale_estimated_with_noise_within_its_sigma(problem):
    """The default call with scale='estimate' on noisy data: s and X within 4 sigma (family-wise
    over the three problems and 7 quantities each, a margin that is not a coin flip)."""
    p, m, fit = _scaled_data(problem, 30, 2, 2.5)
    r = fit(*(m[k] for k in p.measurements), scale="estimate")
    assert abs(r.scale - 2.5) < 4 * r.scale_sigma, (r.scale, r.scale_sigma)
    for k in p.truth:
        xi = tangent_error(r.estimates[k], p.truth[k])
        assert np.all(np.abs(xi) < 4 * np.sqrt(np.diag(r.covariance(k)))), (k, xi)
    from axbycz.report.text_report import format_report
    assert "scale of B's translations (estimated)" in format_report(r)


@pytest.mark.parametrize("s_true", [0.37, pytest.param(3.0, marks=pytest.mark.slow)])
@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_scaled_data_without_scale_are_refused_naming_it(problem, s_true):
    p, m, fit = _scaled_data(problem, 25, 3, s_true)
    with pytest.raises(ImplausibleDataError, match="scale='estimate'") as exc:
        fit(*(m[k] for k in p.measurements))
    assert exc.value.cause == "scale B"
    named = float(re.search(r"times ([0-9.]+)", str(exc.value)).group(1))
    assert named == pytest.approx(s_true, rel=0.05), str(exc.value)


@pytest.mark.parametrize("s_true", [0.9, 0.99])
@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_a_scale_near_one_is_warned_of_naming_the_option(problem, s_true):
    """A 10% or 1% scale (a camera's intrinsics, not a unit mistake): calibrated, with a
    warning naming the scale found and scale='estimate'; that option removes the warning and
    recovers the scale."""
    p, m, fit = _scaled_data(problem, 60, 3, s_true)
    r = fit(*(m[k] for k in p.measurements), cov_A=COV, cov_B=COV, **({"cov_C": COV} if "C" in m else {}))
    warned = [w for w in r.warnings if "scale='estimate'" in w]
    assert warned, r.warnings
    named = float(re.search(r"times ([0-9.]+)", warned[0]).group(1))
    assert named == pytest.approx(s_true, rel=0.01)
    rs = fit(*(m[k] for k in p.measurements), scale="estimate")
    assert not [w for w in rs.warnings if "scale" in w] and abs(rs.scale - s_true) < 4 * rs.scale_sigma


@pytest.mark.slow
def test_score_test_false_alarm_rate_on_metric_data():
    """Metric data, noise given: the scale warning's false-alarm rate is its level (0.001):
    none in 100 sets per problem (binomial: P(>= 1) = 0.1 at that rate; a rate of 5% would
    pass with probability 0.6%)."""
    for problem in sorted(PROBLEMS):
        for seed in range(100):
            p, m, fit = _scaled_data(problem, 30, 500 + seed, 1.0)
            covs = {f"cov_{k}": COV for k in m}
            r = fit(*(m[k] for k in p.measurements), **covs)
            assert not [w for w in r.warnings if "scale" in w], (problem, seed, r.warnings)


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_metric_data_pass_and_their_scale_is_one(problem):
    p, m, fit = _scaled_data(problem, 25, 4, 1.0)
    fit(*(m[k] for k in p.measurements))                      # not refused
    r = fit(*(m[k] for k in p.measurements), scale="estimate")
    assert abs(r.scale - 1.0) < 4 * r.scale_sigma


def test_scale_bad_input():
    p, m, fit = _scaled_data("AXB=YCZ", 12, 5, 1.0)
    with pytest.raises(ValueError, match="scale must be None or 'estimate'"):
        axbycz.calibrate(m["A"], m["B"], m["C"], scale="yes")
    B = np.array(m["B"])
    B[:, :3, 3] = 0
    with pytest.raises(DegenerateDataError, match="scale"):
        axbycz.calibrate(m["A"], B, m["C"], scale="estimate")


@pytest.mark.slow
def test_cli_scale_estimate_round_trip(tmp_path, capsys):
    p, m, _ = _scaled_data("AXB=YCZ", 30, 6, 0.5)
    data, out = tmp_path / "mono.csv", tmp_path / "r.json"
    write_pose_csv(str(data), m["A"], m["B"], m["C"])
    assert main(["calibrate", str(data)]) == 5
    assert "--scale estimate" in capsys.readouterr().err
    assert main(["calibrate", str(data), "--scale", "estimate", "--out", str(out)]) == 0
    assert "scale of B's translations" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert abs(d["scale"]["value"] - 0.5) < 4 * d["scale"]["sigma"]
    assert np.array(d["joint_covariance"]).shape == (19, 19)


@pytest.mark.slow
def test_scale_sigma_is_honest():
    """200 data sets: the mean squared z-score of the estimated scale inside the 99% interval
    of the mean of chi2_1 variables."""
    z2 = []
    for t in range(200):
        p, m, fit = _scaled_data("AXB=YCZ", 20, 1000 + t, 0.8)
        r = fit(m["A"], m["B"], m["C"], cov_A=COV, cov_B=COV, cov_C=COV, scale="estimate")
        z2.append(((r.scale - 0.8) / r.scale_sigma) ** 2)
    lo, hi = chi2_quantile(0.005, 200) / 200, chi2_quantile(0.995, 200) / 200
    assert lo <= np.mean(z2) <= hi, np.mean(z2)
