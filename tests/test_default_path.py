"""The call nearly every user makes: calibrate(A, B, C) with no noise, no loss, no guess.

Realistic data: the two-PUMA cell with the paper's Table I noise on A, B *and* C (uniform,
the estimator is not told), outliers, user mistakes, degenerate motion with noise.
Statistical checks use intervals that hold family-wise (Bonferroni over the unknowns).
"""
import numpy as np
import pytest

import axbycz
from axbycz import CalibrationParams, DegenerateDataError, ImplausibleDataError
from axbycz.engine.bounds import crlb
from axbycz.engine.metrics import nees, pose_errors, tangent_error
from axbycz.sim.noise import paper_noise
from axbycz.sim.scenario import default_scenario
from axbycz.sim.synthetic import random_pose
from axbycz.engine.stats import chi2_quantile


@pytest.fixture(scope="module")
def cell():
    return default_scenario()


def table1(cell, n, seed, level="medium"):
    """N measurements of the cell with the paper's noise on A, B and C, and the noise-free data."""
    rng = np.random.default_rng(seed)
    d = cell.sample(n, rng)
    nz = paper_noise(level)
    return {k: nz[k].apply(getattr(d, k), rng) for k in "ABC"}, d, rng


def call(m, **kw):
    return axbycz.calibrate(m["A"], m["B"], m["C"], **kw)


# ------------------------------------------------------------------ 1. convergence that means it
@pytest.mark.parametrize("n", [5, 10, 30])
def test_default_fit_converges_and_is_its_own_optimum(cell, n):
    """Every default fit says converged, and re-solving from its estimate moves nothing
    (< 0.02 posterior sigma): the false 'did not converge' of the old noise loop is gone."""
    for seed in range(12):
        m, _, _ = table1(cell, n, 1000 * n + seed)
        r = call(m)
        assert r.converged, (n, seed, r.diagnostics.step_sigma)
        assert r.diagnostics.step_sigma <= 1e-2
        again = call(m, guess=dict(r.estimates))
        for k in "XYZ":
            assert nees(again.estimates[k], r.estimates[k], r.covariance(k)) < 0.02 ** 2


def test_a_truly_early_stop_is_not_converged(cell):
    m, _, _ = table1(cell, 30, 3)
    r = call(m, max_iterations=0)
    assert not r.converged and "did not converge" in " ".join(r.warnings)


# ------------------------------------------------------------------ 2. noise on every pose
@pytest.fixture(scope="module")
def table1_trials(cell):
    """150 default fits at N = 30 with the Table I noise on A, B, C, and the bound of each."""
    nz = paper_noise("medium")
    cov = {k: nz[k].covariance() for k in "ABC"}
    out = {"nees": [], "err": [], "bound": [], "noise": [], "err_given": []}
    for t in range(150):
        m, d, _ = table1(cell, 30, 50_000 + t)
        r = call(m)
        g = call(m, **{f"cov_{k}": cov[k] for k in "ABC"})
        out["err_given"].append([tangent_error(g.estimates[k], cell.truth[k]) for k in "XYZ"])
        b = crlb(d.A, d.B, d.C, cell.X, cell.Y, cell.Z, cov_A=cov["A"], cov_B=cov["B"], cov_C=cov["C"])
        out["nees"].append([nees(r.estimates[k], cell.truth[k], r.covariance(k)) for k in "XYZ"])
        out["err"].append([tangent_error(r.estimates[k], cell.truth[k]) for k in "XYZ"])
        out["bound"].append([np.diag(b)[6 * j:6 * j + 6] for j in range(3)])
        out["noise"].append(r.noise)
    return {k: (np.array(v) if k != "noise" else v) for k, v in out.items()}


def _rms_over_bound(err, bound) -> float:
    """Root-mean over the 6 blocks (rotation, translation of X, Y, Z) of MSE / bound trace."""
    r = [np.sum(err[:, j, sl] ** 2) / np.sum(bound[:, j, sl]) for j in range(3) for sl in (slice(0, 3), slice(3, 6))]
    return float(np.sqrt(np.mean(r)))


@pytest.mark.slow
def test_table1_noise_on_all_poses_is_efficient(table1_trials):
    """The default (noise unknown) costs <= 2% RMS against the MLE that is given the true noise,
    on the same 150 data sets; and RMS / CRLB <= 1.05 within two standard errors of a
    150-trial estimate (~1.5% each: 1.08).  Measured: 1.040 vs 1.030 for the given-noise MLE."""
    e, b, g = table1_trials["err"], table1_trials["bound"], np.array(table1_trials["err_given"])
    default, given = _rms_over_bound(e, b), _rms_over_bound(g, b)
    assert default <= 1.02 * given, (default, given)
    assert default <= 1.08, default


@pytest.mark.slow
def test_table1_noise_on_all_poses_is_honest(table1_trials):
    """Mean NEES of each unknown inside the family-wise 99% interval of the mean of 150 chi2_6
    (Bonferroni over 3 unknowns), the upper end widened by the estimated noise's own spread
    (6N - 18 dof: an F-distributed NEES)."""
    v = table1_trials["nees"]
    k = 6 * len(v)
    lo, hi = chi2_quantile(0.01 / 6, k) / len(v), chi2_quantile(1 - 0.01 / 6, k) / len(v)
    dof = 6 * 30 - 18
    for j, name in enumerate("XYZ"):
        assert lo <= v[:, j].mean() <= hi * dof / (dof - 2), (name, v[:, j].mean(), lo, hi)


@pytest.mark.slow
def test_noise_of_every_pose_is_estimated_and_translation_is_pooled(table1_trials):
    for nz in table1_trials["noise"][:10]:
        assert nz.source == "estimated" and nz.estimated_pose == "A,B,C"
        trans = [c for c in nz.components if c["kind"] == "translation"]
        assert len(trans) == 1 and trans[0]["pooled"] and set(trans[0]["poses"]) == {"A", "B", "C"}
    # the sensor's rotation sigma is the paper's (0.1 deg half-width -> 0.0333 deg) on average
    sig = [nz.sigma("B", "rotation") for nz in table1_trials["noise"]]
    assert np.degrees(np.median(sig)) == pytest.approx(0.1 / 3, rel=0.25)


@pytest.mark.slow
def test_sensor_only_anisotropic_noise_no_loss_against_the_sensor_model():
    """Noise on B only (anisotropic): the default (every pose estimated) is as accurate as the
    model that knows A and C are exact (B estimated alone), within 2% RMS over 60 trials."""
    from axbycz.sim.noise import gaussian_noise
    from axbycz.sim.synthetic import random_problem
    cov_B = np.diag([4e-6, 1e-6, 9e-6, 1e-6, 4e-6, 2.5e-5])
    zero = np.zeros((6, 6))
    err = {"default": [], "sensor": []}
    for t in range(60):
        rng = np.random.default_rng(70_000 + t)
        p = random_problem(30, rng)
        m = dict(p.measurements, B=gaussian_noise(p.measurements["B"], cov_B, rng))
        for label, kw in (("default", {}), ("sensor", dict(cov_A=zero, cov_C=zero, cov_B="estimate"))):
            r = call(m, **kw)
            err[label].append(np.concatenate([tangent_error(r.estimates[k], p.truth[k]) for k in "XYZ"]))
    d, s = (np.sqrt(np.mean(np.array(err[k]) ** 2, axis=0)) for k in ("default", "sensor"))
    assert np.sqrt(np.mean(d ** 2 / s ** 2)) <= 1.02, d / s


def test_any_pose_may_be_estimated_beside_given_ones(cell):
    m, _, _ = table1(cell, 40, 5)
    nz = paper_noise("medium")
    r = call(m, cov_A=nz["A"].covariance(), cov_B="estimate", cov_C="estimate")
    assert r.noise.source == "given+estimated" and r.noise.estimated_pose == "B,C"
    assert all(set(c["poses"]) <= {"B", "C"} for c in r.noise.components)


@pytest.mark.slow
def test_per_axis_sensor_model_recovers_anisotropic_sigmas():
    from axbycz.sim.noise import gaussian_noise
    from axbycz.sim.synthetic import random_problem
    sig = np.array([1e-3, 2e-3, 4e-3, 1e-3, 2e-3, 5e-3])
    est = []
    for t in range(8):
        rng = np.random.default_rng(80_000 + t)
        p = random_problem(150, rng)
        m = dict(p.measurements, B=gaussian_noise(p.measurements["B"], np.diag(sig ** 2), rng))
        r = call(m, cov_A=np.zeros((6, 6)), cov_C=np.zeros((6, 6)), cov_B="estimate", noise_model="per_axis")
        comp = {(c["kind"], c["axis"]): c["sigma"] for c in r.noise.components}
        est.append([comp[("rotation", a)] for a in range(3)] + [comp[("translation", a)] for a in range(3)])
    np.testing.assert_allclose(np.mean(est, axis=0), sig, rtol=0.1)


# ------------------------------------------------------------------ 3. honest covariance, model wrong
@pytest.mark.slow
def test_sandwich_is_honest_when_the_given_noise_is_wrong_and_adequacy_says_so():
    """B's noise given isotropic while it is anisotropic and larger: the model covariance is
    overconfident, the sandwich honest, and the adequacy test rejects the model (it keeps its
    level when the model is right)."""
    from axbycz.sim.noise import gaussian_noise, isotropic_covariance
    from axbycz.sim.synthetic import random_problem
    cov_B = np.diag([4e-6, 1e-6, 9e-6, 1e-6, 4e-6, 2.5e-5])
    cAC = isotropic_covariance(1e-3, 5e-4)
    wrong = isotropic_covariance(2e-3, 1e-3)
    model, sandwich, p_wrong, p_right = [], [], [], []
    # the gross-misspecification diagnosis (which looks for a mistake whenever the given noise is
    # this wrong, 0.9 s a call, and finds none here) is tested elsewhere: off, the covariances are
    # the same and the test takes 4 s instead of 2 min
    quick = dict(check_plausibility=False)
    for t in range(80):
        rng = np.random.default_rng(90_000 + t)
        p = random_problem(50, rng)
        m = {k: gaussian_noise(v, cov_B if k == "B" else cAC, rng) for k, v in p.measurements.items()}
        rm = call(m, cov_A=cAC, cov_B=wrong, cov_C=cAC, covariance="model", **quick)
        rs = call(m, cov_A=cAC, cov_B=wrong, cov_C=cAC, covariance="sandwich", **quick)
        if t < 10 and rm.noise.adequacy["p_value"] < 1e-3:
            # the default reports the covariance the evidence supports: the sandwich, with a note
            ra = call(m, cov_A=cAC, cov_B=wrong, cov_C=cAC, **quick)
            assert ra.diagnostics.covariance == "model+sandwich", ra.diagnostics.covariance
            # never narrower than either in any direction
            for other in (rm, rs):
                gap = ra.joint_covariance() - other.joint_covariance()
                assert np.linalg.eigvalsh(gap)[0] > -1e-12 * np.abs(gap).max(), np.linalg.eigvalsh(gap)[0]
            assert any("the covariance reported is the model's raised to the sandwich" in n for n in ra.notes), ra.notes
        model.append(nees(rm.Y, p.truth["Y"], rm.covariance("Y")))
        sandwich.append(nees(rs.Y, p.truth["Y"], rs.covariance("Y")))
        p_wrong.append(rm.noise.adequacy["p_value"])
        p_right.append(call(m, cov_A=cAC, cov_B=cov_B, cov_C=cAC).noise.adequacy["p_value"])
    assert np.mean(model) > 12                     # the model's covariance is far too small
    lo, hi = chi2_quantile(0.005, 6 * 80) / 80, chi2_quantile(0.995, 6 * 80) / 80
    assert lo <= np.mean(sandwich) <= hi * 50 / 43, np.mean(sandwich)   # (N - p_Y - 1) small-sample
    assert np.mean(np.array(p_wrong) < 1e-3) >= 0.95
    assert np.mean(np.array(p_right) < 1e-2) <= 0.06      # binomial(80, 0.01): P(> 4) < 0.2%
    assert any("does not describe the residuals" in w for w in rm.warnings)


# ------------------------------------------------------------------ 4. plausibility
MISTAKES = {
    "invert B": lambda m: {**m, "B": np.linalg.inv(m["B"])},
    "invert A": lambda m: {**m, "A": np.linalg.inv(m["A"])},
    "invert C": lambda m: {**m, "C": np.linalg.inv(m["C"])},
    "swap A C": lambda m: {**m, "A": m["C"], "C": m["A"]},
    "mm B": lambda m: {**m, "B": np.concatenate([np.concatenate([m["B"][:, :3, :3], 1e3 * m["B"][:, :3, 3:]], 2),
                                                 m["B"][:, 3:]], 1)},
}


@pytest.mark.parametrize("mistake", sorted(MISTAKES))
def test_gross_mistakes_are_refused_and_named(cell, mistake):
    m, _, _ = table1(cell, 30, 11)
    with pytest.raises(ImplausibleDataError) as exc:
        call(MISTAKES[mistake](m))
    assert exc.value.cause == mistake, str(exc.value)
    assert exc.value.factor >= 10 and "better" in str(exc.value)


@pytest.mark.slow
def test_rows_out_of_order_no_rigid_loop(cell):
    m, _, rng = table1(cell, 30, 12)
    m["B"] = m["B"][rng.permutation(30)]
    with pytest.raises(ImplausibleDataError, match="[Nn]o rigid loop fits") as exc:
        call(m)
    assert exc.value.cause is None and exc.value.findings


@pytest.mark.slow
def test_plausibility_opt_out_and_limits(cell):
    m, _, _ = table1(cell, 30, 13)
    bad = MISTAKES["invert B"](m)
    # (at 40 deg of noise every direction is undetermined at the noise level: that test off too)
    r = call(bad, check_plausibility=False, determinacy_alpha=1.0)
    assert r.noise.sigma("B", "rotation") > np.radians(5)
    # limits are configurable: a 0.01 deg sensor limit makes the clean data implausible
    from axbycz.engine.mistakes import PlausibilityLimits
    with pytest.raises(ImplausibleDataError):
        call(m, limits=PlausibilityLimits(sensor_rot_deg=0.01))


@pytest.mark.slow
def test_wrong_arm_model_does_not_fit(cell):
    from axbycz.kinematics import Arm
    rng = np.random.default_rng(14)
    d = cell.sample(30, rng)
    wrong = Arm.from_robot_data("ur5")
    q1 = wrong.random_configurations(30, rng)       # readings of another arm, same B
    with pytest.raises(ImplausibleDataError, match="the arm model does not fit"):
        axbycz.calibrate_joints(q1, d.B, d.q2, wrong, cell.arm2, encoder_sigma=1e-4, limits="ignore")


# ------------------------------------------------------------------ 5. too little data
def test_too_few_degrees_of_freedom_for_the_noise(cell):
    m, _, _ = table1(cell, 3, 15)
    with pytest.raises(DegenerateDataError, match="degrees of freedom.*give the noise"):
        call(m)
    axbycz_axxb = axbycz.calibrate_axxb
    from axbycz.sim.synthetic import random_axxb_problem
    p = random_axxb_problem(1, np.random.default_rng(0))
    with pytest.raises(DegenerateDataError):
        axbycz_axxb(p.measurements["A"], p.measurements["B"])


# ------------------------------------------------------------------ 6. outliers by default
def _replace(B, frac, rng):
    B = B.copy()
    idx = np.sort(rng.choice(len(B), int(round(frac * len(B))), replace=False))
    for i in idx:
        B[i] = random_pose(rng)
    return B, idx


@pytest.mark.slow
@pytest.mark.parametrize("frac", [0.05, 0.1, 0.2, 0.3])
def test_gross_outliers_handled_by_default(cell, frac):
    """Up to 30% of B replaced by random poses: median Y error <= 1.5x the clean fit's, flags
    recall >= 0.95 and precision >= 0.9 (pooled over 12 data sets of N = 60)."""
    ratios, hits, flagged, bad_total = [], 0, 0, 0
    for seed in range(12):
        m, _, rng = table1(cell, 60, 20_000 + seed)
        clean = call(m)
        B, bad = _replace(m["B"], frac, rng)
        r = call({**m, "B": B})
        ratios.append(np.array(pose_errors(r.Y, cell.Y)) / np.array(pose_errors(clean.Y, cell.Y)))
        f = set(r.outliers.tolist())
        hits += len(f & set(bad.tolist()))
        flagged += len(f)
        bad_total += len(bad)
        assert not r.diagnostics.used[bad].any()
    assert np.all(np.median(ratios, axis=0) <= 1.5), np.median(ratios, axis=0)
    assert hits / bad_total >= 0.95 and hits / flagged >= 0.9, (hits, flagged, bad_total)


@pytest.mark.slow
def test_robust_none_is_a_pure_gaussian_fit(cell):
    """robust=None keeps every measurement: random-pose outliers are then either refused as
    implausible or reported (every one flagged, a warning, the adequacy test rejecting the
    model), and the Gaussian fit is far off."""
    m, _, rng = table1(cell, 60, 21)
    B, bad = _replace(m["B"], 0.1, rng)
    try:
        r0 = call({**m, "B": B}, robust=None)
    except ImplausibleDataError:
        pass
    else:
        assert set(bad.tolist()) <= set(r0.outliers.tolist())
        assert any(f"{len(r0.outliers)} of 60 measurement(s) flagged as outliers" in w for w in r0.notes)
        assert r0.noise.adequacy["p_value"] < 1e-3
    r = call({**m, "B": B}, robust=None, check_plausibility=False, determinacy_alpha=1.0)
    assert r.diagnostics.used.all()                     # every measurement in the fit
    assert set(bad.tolist()) <= set(r.outliers.tolist())   # still flagged in the report
    assert pose_errors(r.Y, cell.Y)[1] > 20 * pose_errors(call(m).Y, cell.Y)[1]


def test_robust_default_costs_nothing_on_clean_data(cell):
    """On clean data with no flag the default is the Gaussian fit (the same optimum, within
    0.01 posterior sigma: the convergence tolerance)."""
    same = 0
    for seed in range(20):
        m, _, _ = table1(cell, 30, 22_000 + seed)
        a, b = call(m), call(m, robust=None)
        if len(a.outliers) == 0:
            same += 1
            for k in "XYZ":
                assert nees(a.estimates[k], b.estimates[k], b.covariance(k)) < 0.01 ** 2
    assert same >= 18


def test_consensus_initialization_with_many_outliers(cell):
    m, _, rng = table1(cell, 200, 23)
    B, bad = _replace(m["B"], 0.3, rng)
    r = call({**m, "B": B})
    assert r.initialization.method == "consensus"
    assert set(r.outliers.tolist()) == set(bad.tolist())
    assert max(pose_errors(r.Y, cell.Y)) < 1e-3


# ------------------------------------------------------------------ 7. family-wise flags
@pytest.mark.slow
@pytest.mark.parametrize("n", [20, 200])
def test_clean_data_rarely_has_any_false_flag(cell, n):
    """At most 1 data set in 20 with any flag, at any N: with alpha = 0.01 the count over 60
    clean data sets is binomial(60, <= 0.01), P(> 3) < 0.3%."""
    with_flag = 0
    for seed in range(60):
        m, _, _ = table1(cell, n, 30_000 + seed)
        with_flag += len(call(m).outliers) > 0
    assert with_flag <= 3, with_flag


def test_outlier_threshold_grows_with_n():
    p = CalibrationParams()
    assert p.outlier_level(20) < p.outlier_level(200) < p.outlier_level(20000)
    assert p.outlier_level(200) == pytest.approx(chi2_quantile(1 - 0.01 / 200, 6))
    assert CalibrationParams(outlier_quantile=0.999).outlier_level(20000) == pytest.approx(chi2_quantile(0.999, 6))


# ------------------------------------------------------------------ 8. degenerate motion under noise
def _degenerate(cell, kind, n, rng):
    d = cell.sample(n, rng)
    q1, q2 = d.q1.copy(), d.q2.copy()
    if kind in ("arm1 one axis", "planar"):
        q1[:, 1:] = q1[0, 1:]
        if kind == "planar":
            q2[:, 1:] = q2[0, 1:]
        A, C = cell.arm1.fk(q1), cell.arm2.fk(q2)
    elif kind == "pure translations":
        A, C = np.repeat(d.A[:1], n, 0), np.repeat(d.C[:1], n, 0)
        A[:, :3, 3] += rng.normal(size=(n, 3)) * 0.2
        C[:, :3, 3] += rng.normal(size=(n, 3)) * 0.2
    else:                                                 # two poses repeated
        A, C = np.repeat(d.A[:2], n // 2, 0), np.repeat(d.C[:2], n // 2, 0)
    nz = paper_noise("medium")
    B = cell.loop_b(A, C)
    return {"A": nz["A"].apply(A, rng), "B": nz["B"].apply(B, rng), "C": nz["C"].apply(C, rng)}


@pytest.mark.parametrize("kind", ["arm1 one axis", "planar", "pure translations", "repeated poses"])
def test_degenerate_motion_refused_under_noise(cell, kind):
    for seed in range(3):
        m = _degenerate(cell, kind, 20, np.random.default_rng(40_000 + seed))
        with pytest.raises(DegenerateDataError) as exc:
            call(m)
        assert exc.value.directions and {d["unknown"] for d in exc.value.directions} <= {"X", "Y", "Z"}


def test_generic_sets_are_not_refused(cell):
    for n in (5, 8, 12, 20):
        for seed in range(10):
            m, _, _ = table1(cell, n, 41_000 + 100 * n + seed)
            call(m)


# ------------------------------------------------------------------ 10. params
def test_params_object_and_overrides(cell):
    m, _, _ = table1(cell, 20, 42)
    p = CalibrationParams(covariance="sandwich", outlier_alpha=0.05)
    r = call(m, params=p)
    assert r.diagnostics.covariance == "sandwich"
    r2 = call(m, params=p, covariance="model")
    assert r2.diagnostics.covariance == "model"
    with pytest.raises(TypeError, match="unknown option"):
        call(m, params=p, max_iter=3)
    with pytest.raises(ValueError, match="covariance must be"):
        call(m, covariance="robust")
    with pytest.raises(ValueError, match="noise_model must be"):
        call(m, noise_model="anisotropic")
