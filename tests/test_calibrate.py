"""calibrate(), calibrate_axxb(), calibrate_axyb(): recovery, result contract, robust loss."""
import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.engine.metrics import pose_errors
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_axxb_problem, random_axyb_problem, random_problem

TOL = 1e-9


def assert_recovers(result, truth, tol=TOL):
    for name, T in truth.items():
        rot, trans = pose_errors(result.estimates[name], T)
        assert rot < tol and trans < tol, (name, rot, trans)


@pytest.mark.parametrize("method", ["linear", "mle"])
@pytest.mark.parametrize("n", [4, 8, 25])
def test_noise_free_recovery_axbycz(method, n, rng):
    p = random_problem(n, rng)
    m = p.measurements
    r = axbycz.calibrate(m["A"], m["B"], m["C"], method=method)
    assert_recovers(r, p.truth)
    assert r.initialization.method == ("kronecker" if n >= 10 else "multistart")


def test_three_measurements_are_refused_without_noise_or_guess():
    """N=3 gives 9 rotation equations for 9 unknowns: several exact solutions can exist (the
    paper's 'at least 3 sets' is a local count) and no residual is left to estimate noise.
    Without the noise: refused for lack of degrees of freedom; with it but without a guess:
    refused as ambiguous (not one solution picked); with a guess: solved."""
    rng = np.random.default_rng(0)
    p = random_problem(3, rng)
    m = p.measurements
    with pytest.raises(axbycz.DegenerateDataError, match="degrees of freedom"):
        axbycz.calibrate(m["A"], m["B"], m["C"])
    cov = np.eye(6) * 1e-8
    with pytest.raises(axbycz.DegenerateDataError, match="solutions that fit equally well"):
        axbycz.calibrate(m["A"], m["B"], m["C"], cov_B=cov)
    g = axbycz.calibrate(m["A"], m["B"], m["C"], cov_B=cov, guess={k: p.truth[k] for k in "XZ"})
    assert_recovers(g, p.truth)


@pytest.mark.parametrize("method", ["linear", "mle"])
def test_noise_free_recovery_from_guess_and_pose3_input(method, rng):
    p = random_problem(6, rng)
    m = p.measurements
    perturb = lambda T, s: T @ gtsam.Pose3.Expmap(np.full(6, s)).matrix()
    guess = {"X": gtsam.Pose3(perturb(p.truth["X"], 0.1)), "Z": perturb(p.truth["Z"], -0.1)}
    A = [gtsam.Pose3(T) for T in m["A"]]
    B = list(m["B"])
    r = axbycz.calibrate(A, B, m["C"], guess=guess, method=method)
    assert r.initialization.method == "guess"
    assert_recovers(r, p.truth)


@pytest.mark.parametrize("method", ["linear", "mle"])
def test_noise_free_recovery_axxb(method, rng):
    p = random_axxb_problem(5, rng)
    r = axbycz.calibrate_axxb(p.measurements["A"], p.measurements["B"], method=method)
    assert r.unknowns == ("X",) and r.Y is None
    assert_recovers(r, p.truth)


@pytest.mark.parametrize("method", ["linear", "mle"])
def test_noise_free_recovery_axyb(method, rng):
    p = random_axyb_problem(5, rng)
    r = axbycz.calibrate_axyb(p.measurements["A"], p.measurements["B"], method=method)
    assert r.unknowns == ("X", "Y")
    assert_recovers(r, p.truth)


def small_noise_problem(rng, n=30, given=True):
    p = random_problem(n, rng)
    cA = isotropic_covariance(1e-3, 1e-3)
    cB = np.diag([4e-6, 1e-6, 9e-6, 4e-6, 1e-6, 2.5e-5])
    covs = {"A": cA, "B": cB, "C": cA}
    m = p.noisy(covs, rng)
    kw = {"cov_A": cA, "cov_B": cB, "cov_C": cA} if given else {}
    return p, m, kw


def test_result_contract(rng):
    p, m, kw = small_noise_problem(rng)
    r = axbycz.calibrate(m["A"], m["B"], m["C"], **kw)
    assert isinstance(r.X, gtsam.Pose3) and isinstance(r.Y, gtsam.Pose3) and isinstance(r.Z, gtsam.Pose3)
    J = r.joint_covariance()
    assert J.shape == (18, 18)
    np.testing.assert_allclose(J, J.T)
    assert np.all(np.linalg.eigvalsh(J) > 0)
    for k, name in enumerate("XYZ"):
        np.testing.assert_array_equal(r.covariance(name), J[6 * k:6 * k + 6, 6 * k:6 * k + 6])
    # the joint covariance is the inverse of the information at the estimate
    np.testing.assert_allclose(np.linalg.inv(r.information), J, rtol=1e-6, atol=1e-14)
    res = r.residuals
    assert res.rotation_deg.shape == res.translation_mm.shape == res.whitened.shape == (30,)
    np.testing.assert_allclose(res.rotation_deg, np.degrees(np.linalg.norm(res.vectors[:, :3], axis=1)))
    assert r.converged and r.iterations >= 1 and r.cost > 0
    assert r.noise.source == "given" and r.noise.dof == 6 * 30 - 18
    assert r.initialization.method == "kronecker"
    assert r.outliers.dtype.kind == "i"
    rot_deg, trans_mm = r.sigmas_deg_mm("Y")
    np.testing.assert_allclose(rot_deg, np.degrees(np.sqrt(np.diag(r.covariance("Y"))[:3])))
    with pytest.raises(KeyError):
        r.covariance("W")


def test_linear_method_has_no_covariance(rng):
    p, m, kw = small_noise_problem(rng)
    r = axbycz.calibrate(m["A"], m["B"], m["C"], method="linear", **kw)
    assert r.method == "linear"
    with pytest.raises(ValueError, match="no covariance"):
        r.covariance("X")


def test_estimated_noise_is_reported(rng):
    p = random_problem(40, rng)
    s_rot, s_trans = 2e-3, 1e-3
    m = p.noisy({"B": isotropic_covariance(s_rot, s_trans)}, rng)
    r = axbycz.calibrate(m["A"], m["B"], m["C"])
    assert r.noise.source == "estimated"
    assert r.noise.sigma_rot_rad == pytest.approx(s_rot, rel=0.15)
    assert r.noise.sigma_trans_m == pytest.approx(s_trans, rel=0.15)


@pytest.mark.slow
def test_outliers_robust_loss_keeps_y_and_flags_them():
    """10% of measurements corrupted by large errors: Y stays within 3x of its clean error."""
    ratios, hits = [], []
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        p = random_problem(40, rng)
        cov = isotropic_covariance(1e-3, 1e-3)
        m = p.noisy({"A": cov, "B": cov, "C": cov}, rng)
        kw = {"cov_A": cov, "cov_B": cov, "cov_C": cov}
        clean = axbycz.calibrate(m["A"], m["B"], m["C"], **kw)
        bad = rng.choice(40, size=4, replace=False)
        B = m["B"].copy()
        for i in bad:
            B[i] = B[i] @ gtsam.Pose3.Expmap(np.r_[rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.1]).matrix()
        for robust in ("huber", "cauchy"):
            r = axbycz.calibrate(m["A"], B, m["C"], robust=robust, **kw)
            e_clean = np.array(pose_errors(clean.Y, p.truth["Y"]))
            e_rob = np.array(pose_errors(r.Y, p.truth["Y"]))
            ratios.append(e_rob / np.maximum(e_clean, 1e-12))
            hits.append(set(bad) <= set(r.outliers.tolist()))
            assert len(r.outliers) <= 4 + 2
    ratios = np.array(ratios)
    # per trial the error may fluctuate; over trials the robust fit must stay within 3x
    assert np.sqrt(np.mean(ratios ** 2, axis=0)).max() < 3.0, ratios
    assert all(hits)


def test_robust_with_estimated_noise_flags_outliers(rng):
    p = random_problem(40, rng)
    cov = isotropic_covariance(1e-3, 1e-3)
    m = p.noisy({"B": cov}, rng)
    B = m["B"].copy()
    bad = [3, 17, 29, 35]
    for i in bad:
        B[i] = B[i] @ gtsam.Pose3.Expmap(np.r_[0.2, -0.1, 0.1, 0.05, 0.02, -0.03]).matrix()
    r = axbycz.calibrate(m["A"], B, m["C"], robust="cauchy")
    assert set(bad) <= set(r.outliers.tolist())
    assert r.noise.sigma_rot_rad == pytest.approx(1e-3, rel=0.3)
    assert pose_errors(r.Y, p.truth["Y"])[0] < 5e-3


def test_options_are_checked(rng):
    p = random_problem(5, rng)
    m = p.measurements
    with pytest.raises(TypeError, match="unknown option"):
        axbycz.calibrate(m["A"], m["B"], m["C"], max_iter=3)
    with pytest.raises(ValueError, match="method"):
        axbycz.calibrate(m["A"], m["B"], m["C"], method="fast")
    with pytest.raises(ValueError, match="robust"):
        axbycz.calibrate(m["A"], m["B"], m["C"], robust="tukey")
    with pytest.raises(ValueError, match="guess has keys"):
        axbycz.calibrate(m["A"], m["B"], m["C"], guess={"W": np.eye(4)})


def test_given_plus_estimated_noise_recovers_sensor_sigma():
    """Known arm noise (A, C) plus an unknown sensor noise level (cov_B='estimate').

    20 data sets: the mean's standard error is ~2% of sigma (one data set: ~8%), so the 10%
    tolerance is > 3 standard errors beyond the small downward bias (~4% in translation,
    where B's noise is confounded with the arms' propagated noise)."""
    sr, st = [], []
    for seed in range(20):
        rng = np.random.default_rng(500 + seed)
        p = random_problem(60, rng)
        cAC = isotropic_covariance(1e-3, 1e-3)
        m = p.noisy({"A": cAC, "B": isotropic_covariance(3e-3, 2e-3), "C": cAC}, rng)
        r = axbycz.calibrate(m["A"], m["B"], m["C"], cov_A=cAC, cov_C=cAC, cov_B="estimate")
        assert r.noise.source == "given+estimated" and r.noise.estimated_pose == "B"
        sr.append(r.noise.sigma_rot_rad)
        st.append(r.noise.sigma_trans_m)
    assert np.mean(sr) == pytest.approx(3e-3, rel=0.1)
    assert np.mean(st) == pytest.approx(2e-3, rel=0.1)


def test_estimate_keyword_is_checked(rng):
    p = random_problem(6, rng)
    m = p.measurements
    with pytest.raises(ValueError, match="'estimate'"):
        axbycz.calibrate(m["A"], m["B"], m["C"], cov_B="guess")
    # any subset of the poses may be estimated beside given ones
    p = random_problem(30, rng)
    cov = np.eye(6) * 1e-6
    m = p.noisy({"A": cov, "B": cov, "C": cov}, rng)
    r = axbycz.calibrate(m["A"], m["B"], m["C"], cov_A="estimate", cov_B="estimate", cov_C=cov)
    assert r.noise.source == "given+estimated" and r.noise.estimated_pose == "A,B"
    assert {p for c in r.noise.components for p in c["poses"]} == {"A", "B"}
