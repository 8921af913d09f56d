"""calibrate_joints(): joint readings through kinematics, both encoder-noise modes."""
import numpy as np
import pytest
from scipy.stats import ttest_rel

from axbycz.findings import in_words
import axbycz
from axbycz.engine.metrics import nees, pose_errors, tangent_error
from axbycz.sim.noise import encoder_noise, gaussian_noise, isotropic_covariance
from axbycz.sim.scenario import default_scenario
from axbycz.engine.stats import chi2_quantile


@pytest.fixture(scope="module")
def cell():
    return default_scenario("ur5", "panda")


@pytest.mark.parametrize("mode", ["propagated", "joint_space"])
def test_noise_free_recovery(cell, mode):
    rng = np.random.default_rng(1)
    d = cell.sample(12, rng)
    r = axbycz.calibrate_joints(d.q1, d.B, d.q2, cell.arm1, cell.arm2, encoder_sigma=1e-4,
                                cov_B=np.eye(6) * 1e-8, mode=mode)
    for k in "XYZ":
        rot, trans = pose_errors(r.estimates[k], cell.truth[k])
        assert rot < 1e-9 and trans < 1e-9, (k, rot, trans)
    if mode == "joint_space":
        assert r.joint_angles["q1"].shape == (12, 6) and r.joint_angles["cov_q2"].shape == (12, 7, 7)
        np.testing.assert_allclose(r.joint_angles["q1"], d.q1, atol=1e-9)
    else:
        assert r.joint_angles is None
    assert r.diagnostics.encoder_mode == mode


def test_covariance_reflects_encoder_noise(cell):
    rng = np.random.default_rng(2)
    d = cell.sample(30, rng)
    cB = isotropic_covariance(1e-3, 5e-4)
    small = axbycz.calibrate_joints(d.q1, d.B, d.q2, cell.arm1, cell.arm2, encoder_sigma=1e-5, cov_B=cB)
    large = axbycz.calibrate_joints(d.q1, d.B, d.q2, cell.arm1, cell.arm2, encoder_sigma=2e-3, cov_B=cB)
    for k in "XYZ":
        assert np.trace(large.covariance(k)) > 2 * np.trace(small.covariance(k))


def test_sensor_noise_estimated_on_top_of_encoder_noise(cell):
    rng = np.random.default_rng(3)
    d = cell.sample(80, rng)
    sig = 2e-4
    q1, q2 = encoder_noise(d.q1, sig, rng), encoder_noise(d.q2, sig, rng)
    B = gaussian_noise(d.B, isotropic_covariance(2e-3, 1e-3), rng)
    r = axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=sig, limits="warn")
    assert r.noise.source == "given+estimated"
    assert r.noise.sigma_rot_rad == pytest.approx(2e-3, rel=0.15)
    assert r.noise.sigma_trans_m == pytest.approx(1e-3, rel=0.15)


@pytest.mark.slow
def test_joint_space_not_less_accurate_at_large_encoder_noise():
    """At 1.7 deg encoder noise the first-order propagation is at its limit; the joint-space
    MLE must not be significantly less accurate (paired one-sided t-test at 1% on the squared
    errors of X, Y, Z whitened by the joint-space covariance, 16 data sets).  Measured: the
    two are indistinguishable (t ~ 0.9 in joint space's favour), so no advantage is claimed."""
    cell = default_scenario("ur5", "ur5")
    rng = np.random.default_rng(1)
    sig = 0.03
    cB = isotropic_covariance(1e-3, 5e-4)
    err = {"propagated": [], "joint_space": []}
    for _ in range(16):
        d = cell.sample(30, rng)
        q1, q2 = encoder_noise(d.q1, sig, rng), encoder_noise(d.q2, sig, rng)
        B = gaussian_noise(d.B, cB, rng)
        fits = {mode: axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=sig, cov_B=cB,
                                              mode=mode, limits="ignore") for mode in err}
        P = {k: fits["joint_space"].covariance(k) for k in "XYZ"}
        for mode, r in fits.items():
            xi = {k: tangent_error(r.estimates[k], cell.truth[k]) for k in "XYZ"}
            err[mode].append(sum(float(xi[k] @ np.linalg.solve(P[k], xi[k])) for k in "XYZ"))
    p = ttest_rel(err["joint_space"], err["propagated"], alternative="greater").pvalue
    assert p > 0.01, (p, np.mean(err["joint_space"]), np.mean(err["propagated"]))


def test_bad_joint_input(cell):
    rng = np.random.default_rng(4)
    d = cell.sample(6, rng)
    call = lambda q1=d.q1, B=d.B, q2=d.q2, **kw: axbycz.calibrate_joints(
        q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=1e-4, cov_B=np.eye(6) * 1e-8, **kw)
    with pytest.raises(ValueError, match=r"q2: expected shape \(N, 7\) for panda"):
        call(q2=d.q2[:, :6])
    q1 = d.q1.copy()
    q1[2, 4] = np.nan
    with pytest.raises(ValueError, match=r"q1\[2\]: non-finite reading of joint 4 \(wrist_2_joint\)"):
        call(q1=q1)
    q2 = d.q2.copy()
    q2[3, 1] = 3.0
    with pytest.raises(ValueError, match=r"q2\[3\]: joint 1 \(panda_joint2\) = 3 rad is outside its limits"):
        call(q2=q2)
    # a reading outside the limits that the sensor saw (B consistent with it) is kept with a warning
    B = d.B.copy()
    B[3] = cell.loop_b(cell.arm1.fk(d.q1[3:4]), cell.arm2.fk(q2[3:4]))[0]
    r = call(q2=q2, B=B, limits="warn")
    assert any("q2[3]" in w for w in r.warnings)
    # readings in degrees: named as such, whatever the limits policy (not "outside its limits")
    for policy in ("refuse", "ignore"):
        with pytest.raises(ValueError, match=r"q1\[\d+\]: joint \d .* beyond a turn .* look like degrees.*np.radians"):
            call(q1=np.degrees(d.q1), limits=policy)
    with pytest.raises(ValueError, match="mismatched numbers of measurements"):
        call(B=d.B[:5])
    with pytest.raises(ValueError, match="mode must be"):
        call(mode="exact")
    with pytest.raises(ValueError, match="encoder_sigma: expected a scalar or 6"):
        axbycz.calibrate_joints(d.q1, d.B, d.q2, cell.arm1, cell.arm2, encoder_sigma=[1e-4, 1e-4])
    for bad in (1e-4, (1e-4, -1e-4), (1e-4, np.nan), "0.1mm"):
        with pytest.raises(ValueError, match=r"kinematic_sigma: expected \(metres, radians\)"):
            call(kinematic_sigma=bad)
    with pytest.raises(ValueError, match=r"kinematic_sigma2: expected \(metres, radians\)"):
        call(kinematic_sigma=(1e-4, 1e-4), kinematic_sigma2=(1, 2, 3))
    with pytest.raises(ValueError, match="kinematic_sigma: mode='joint_space' .* both sigmas must be > 0"):
        call(kinematic_sigma=(1e-4, 0.0), mode="joint_space")


def _vector_derivative(factor, values, key, x, h: float = 1e-6) -> np.ndarray:
    """(6, len(x)) central differences of the factor's unwhitened error by the vector variable ``key``."""
    import gtsam

    num = np.empty((6, len(x)))
    for j in range(len(x)):
        dx = np.zeros(len(x))
        dx[j] = h
        vp, vm = gtsam.Values(values), gtsam.Values(values)
        vp.update(key, x + dx)
        vm.update(key, x - dx)
        num[:, j] = (factor.unwhitenedError(vp) - factor.unwhitenedError(vm)) / (2 * h)
    return num


def test_kinematic_factor_jacobians_match_numerical():
    """The joint-space factor: poses by GTSAM's numerical derivative, joints by central differences."""
    import gtsam
    from gtsam.utils.numerical_derivative import numericalDerivative11
    from axbycz.factors import AXBYCZ, kinematic_loop_factor
    from axbycz.kinematics import Arm
    rng = np.random.default_rng(7)
    a1, a2 = Arm.puma560(), Arm.from_robot_data("panda")
    q1, q2 = a1.random_configurations(1, rng)[0], a2.random_configurations(1, rng)[0]
    X, Y, Z, B = (gtsam.Pose3.Expmap(rng.normal(size=6)) for _ in range(4))
    keys = [gtsam.symbol("x", 0), gtsam.symbol("y", 0), gtsam.symbol("z", 0)]
    ka, kc = gtsam.symbol("a", 0), gtsam.symbol("c", 0)
    f = kinematic_loop_factor(AXBYCZ, keys, {"A": a1, "C": a2}, {"A": ka, "C": kc}, {"B": B},
                              gtsam.noiseModel.Unit.Create(6))
    v = gtsam.Values()
    for k, p in zip(keys, (X, Y, Z)):
        v.insert(k, p)
    v.insert(ka, q1)
    v.insert(kc, q2)
    ordering = gtsam.Ordering(keys + [ka, kc])
    lin = gtsam.GaussianFactorGraph()
    lin.push_back(f.linearize(v))
    J, _ = lin.jacobian(ordering)

    def err(vv):
        return f.unwhitenedError(vv)

    col = 0
    for k, p in zip(keys, (X, Y, Z)):
        def at(pose, k=k):
            vv = gtsam.Values(v)
            vv.update(k, pose)
            return err(vv)
        np.testing.assert_allclose(J[:, col:col + 6], numericalDerivative11(at, p, 1e-6), atol=1e-7)
        col += 6
    for k, q in ((ka, q1), (kc, q2)):
        np.testing.assert_allclose(J[:, col:col + len(q)], _vector_derivative(f, v, k, q), atol=1e-7)
        col += len(q)
    # the H-is-None path is the AXB=YCZ residual of the forward-kinematics poses
    from axbycz.factors import axbycz_error
    direct = axbycz_error(X, Y, Z, gtsam.Pose3(a1.fk(q1)), B, gtsam.Pose3(a2.fk(q2)))
    np.testing.assert_allclose(f.unwhitenedError(v), direct, atol=1e-14)


def test_kinematic_factor_with_placement_errors_matches_numerical():
    """The joint-space factor with the arms' joint placement errors as vector variables: every
    Jacobian (poses, joints, placements) against central differences, at zero placement errors
    and at random ones; the H-is-None path is the loop of the perturbed arms' flange poses."""
    import gtsam
    import pinocchio as pin
    from gtsam.utils.numerical_derivative import numericalDerivative11

    from axbycz.factors import AXBYCZ, axbycz_error, kinematic_loop_factor
    from axbycz.kinematics import Arm
    rng = np.random.default_rng(11)
    a1, a2 = Arm.puma560(), Arm.from_robot_data("ur5")
    q1, q2 = a1.random_configurations(1, rng)[0], a2.random_configurations(1, rng)[0]
    X, Y, Z, B = (gtsam.Pose3.Expmap(rng.normal(size=6)) for _ in range(4))
    keys = [gtsam.symbol("x", 0), gtsam.symbol("y", 0), gtsam.symbol("z", 0)]
    ka, kc, k1, k2 = (gtsam.symbol(c, 0) for c in "ackm")
    f = kinematic_loop_factor(AXBYCZ, keys, {"A": a1, "C": a2}, {"A": ka, "C": kc}, {"B": B},
                              gtsam.noiseModel.Unit.Create(6), {"A": k1, "C": k2})
    assert list(f.keys()) == keys + [ka, kc, k1, k2]
    for scale in (0.0, 0.02):
        d1, d2 = rng.normal(scale=scale, size=36), rng.normal(scale=scale, size=36)
        v = gtsam.Values()
        for k, p in zip(keys, (X, Y, Z)):
            v.insert(k, p)
        for k, x in ((ka, q1), (kc, q2), (k1, d1), (k2, d2)):
            v.insert(k, x)
        lin = gtsam.GaussianFactorGraph()
        lin.push_back(f.linearize(v))
        J, _ = lin.jacobian(gtsam.Ordering(keys + [ka, kc, k1, k2]))
        col = 18
        for k, x in ((ka, q1), (kc, q2), (k1, d1), (k2, d2)):
            np.testing.assert_allclose(J[:, col:col + len(x)], _vector_derivative(f, v, k, x), atol=1e-7)
            col += len(x)
        for i, (k, p) in enumerate(zip(keys, (X, Y, Z))):
            def at(pose, k=k):
                vv = gtsam.Values(v)
                vv.update(k, pose)
                return f.unwhitenedError(vv)
            np.testing.assert_allclose(J[:, 6 * i:6 * i + 6], numericalDerivative11(at, p, 1e-6), atol=1e-7)

        def perturbed_fk(arm, q, d):           # the arm with placements M_j Exp(d_j), built here
            model = pin.Model(arm.model)
            for j in range(1, model.njoints):
                model.jointPlacements[j] = model.jointPlacements[j] * pin.SE3(gtsam.Pose3.Expmap(d[6 * j - 6:6 * j]).matrix())
            data = model.createData()
            pin.framesForwardKinematics(model, data, q)
            return gtsam.Pose3(data.oMf[arm.frame_id].homogeneous)
        direct = axbycz_error(X, Y, Z, perturbed_fk(a1, q1, d1), B, perturbed_fk(a2, q2, d2))
        np.testing.assert_allclose(f.unwhitenedError(v), direct, atol=1e-12)


def test_joint_space_with_a_flagged_measurement(cell):
    """A gross outlier in B, joint-space mode (the README's own call): flagged, left out of the
    loop, its joint angles keep their readings (prior only), and the rest calibrates."""
    rng = np.random.default_rng(8)
    d = cell.sample(30, rng)
    q1 = encoder_noise(d.q1, 1e-4, rng)
    q2 = encoder_noise(d.q2, 1e-4, rng)
    B = gaussian_noise(d.B, isotropic_covariance(1e-3, 5e-4), rng)
    B[7] = B[7] @ gaussian_noise(np.eye(4)[None], np.eye(6) * 0.05, rng)[0]
    r = axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=1e-4, mode="joint_space")
    assert 7 in r.outliers
    np.testing.assert_allclose(r.joint_angles["q1"][7], q1[7], atol=1e-12)
    for k in "XYZ":
        xi = tangent_error(r.estimates[k], cell.truth[k])
        assert np.all(np.abs(xi) < 5 * np.sqrt(np.diag(r.covariance(k)))), (k, xi)


def test_joint_space_reads_its_options_from_params_too(cell):
    """mode='joint_space' takes max_iterations from params= as from a keyword (it read the
    keywords only): the joint-space optimization is held to the same iteration budget."""
    from axbycz.engine import CalibrationParams

    rng = np.random.default_rng(9)
    d = cell.sample(20, rng)
    q1, q2 = encoder_noise(d.q1, 1e-3, rng), encoder_noise(d.q2, 1e-3, rng)
    B = gaussian_noise(d.B, isotropic_covariance(1e-3, 5e-4), rng)
    call = lambda **kw: axbycz.calibrate_joints(q1, B, q2, cell.arm1, cell.arm2, encoder_sigma=1e-3,
                                                mode="joint_space", **kw)
    free = call()
    by_kw, by_params = call(max_iterations=2), call(params=CalibrationParams(max_iterations=2))
    assert by_params.iterations == by_kw.iterations
    for k in "XYZ":
        np.testing.assert_allclose(by_params.estimates[k].matrix(), by_kw.estimates[k].matrix(), atol=1e-12)
    assert free.iterations >= by_kw.iterations


@pytest.mark.slow
def test_the_wrong_arm_model_is_named():
    """Joint readings of a UR10 given as a UR5's: refused, the UR10 named (its kinematics close the
    loop); the same readings with the right model calibrate."""
    import axbycz
    from axbycz.errors import ImplausibleDataError
    from axbycz.kinematics import Arm
    from axbycz.sim.noise import encoder_noise
    from axbycz.sim.scenario import default_scenario

    ur10, panda = Arm.by_name("ur10"), Arm.by_name("panda")
    rng = np.random.default_rng(5)
    d = default_scenario(ur10, panda).sample(40, rng)
    q1, q2 = encoder_noise(d.q1, 1e-4, rng), encoder_noise(d.q2, 1e-4, rng)
    with pytest.raises(ImplausibleDataError, match="arm 1 looks like a 'ur10', not a 'ur5'") as exc:
        axbycz.calibrate_joints(q1, d.B, q2, Arm.by_name("ur5"), panda, encoder_sigma=1e-4)
    # the fix in each audience's words: Python's keyword, the CLI's flag
    assert exc.value.cause == "arm ur10" and "arm1='ur10'" in str(exc.value)
    assert "--arm1 ur10" in in_words(exc.value.args[0], "cli")
    axbycz.calibrate_joints(q1, d.B, q2, ur10, panda, encoder_sigma=1e-4)


@pytest.mark.slow
def test_stated_kinematic_errors_make_the_covariance_honest():
    """Joint placements of both arms off their models by 0.1 mm / 0.1 mrad per axis (one draw per
    set, not in the models), B from PnP, 17-bit encoders, 60 random visible captures and the
    one-arm-still protocol: with the models taken as exact the covariance is optimistic (mean
    NEES of Y far above 6); stating the arms' accuracy (kinematic_sigma) puts the mean NEES of X,
    Y and Z within the family-wise 99% interval of chi2_{6T}/T, and a note says so."""
    from axbycz.sim.realistic import quantized, realistic_cell
    from axbycz.sim.scenario import default_scenario

    sc = default_scenario()
    enc = 2 * np.pi / 2 ** 17 / np.sqrt(12)
    for protocol, T in (("random", 10), ("one_arm_still", 8)):
        e = {None: {k: [] for k in "XYZ"}, "stated": {k: [] for k in "XYZ"}}
        warned = 0
        for seed in range(T):
            d = realistic_cell(60, np.random.default_rng(300 + seed), protocol=protocol)
            q1, q2 = quantized(d.q1, 17), quantized(d.q2, 17)
            for which, ks in ((None, None), ("stated", (1e-4, 1e-4))):
                r = axbycz.calibrate_joints(q1, d.measured["B"], q2, sc.arm1, sc.arm2, encoder_sigma=enc,
                                            kinematic_sigma=ks)
                if ks is not None:
                    warned += bool(r.warnings)
                    assert any("kinematic errors" in n for n in r.notes), r.notes
                for k in "XYZ":
                    e[which][k].append(nees(r.estimates[k], d.truth[k], r.covariance(k)))
        lo, hi = chi2_quantile(0.01 / 6, 6 * T) / T, chi2_quantile(1 - 0.01 / 6, 6 * T) / T
        for k in "XYZ":
            assert lo <= np.mean(e["stated"][k]) <= hi, (protocol, k, np.mean(e["stated"][k]))
        assert np.mean(e[None]["Y"]) > hi, (protocol, np.mean(e[None]["Y"]))
        assert warned <= 1, (protocol, warned)     # the sandwich advice, in 1-2% of realistic sets


@pytest.mark.slow
def test_joint_space_with_placement_errors_as_variables_is_honest():
    """mode='joint_space' with kinematic_sigma: each arm's joint placement errors one vector
    variable with that prior, shared by all measurements; on the realistic cell (placements
    off by 0.1 mm / 0.1 mrad, B from PnP, 17-bit encoders) the mean NEES of X, Y and Z is within
    the family-wise 99% interval of chi2_{6T}/T, where without them Y's is far above it; the
    posterior placement errors come back with their covariances."""
    from axbycz.sim.realistic import quantized, realistic_cell
    from axbycz.sim.scenario import default_scenario

    sc = default_scenario()
    enc = 2 * np.pi / 2 ** 17 / np.sqrt(12)
    T = 10
    e = {"stated": {k: [] for k in "XYZ"}, None: {k: [] for k in "XYZ"}}
    for seed in range(T):
        d = realistic_cell(60, np.random.default_rng(300 + seed))
        q1, q2 = quantized(d.q1, 17), quantized(d.q2, 17)
        for which, ks in (("stated", (1e-4, 1e-4)), (None, None)):
            r = axbycz.calibrate_joints(q1, d.measured["B"], q2, sc.arm1, sc.arm2, encoder_sigma=enc,
                                        kinematic_sigma=ks, mode="joint_space")
            for k in "XYZ":
                e[which][k].append(nees(r.estimates[k], d.truth[k], r.covariance(k)))
            if ks is not None:
                assert r.joint_angles["placement_A"].shape == (36,)
                assert r.joint_angles["cov_placement_C"].shape == (36, 36)
            else:
                assert "placement_A" not in r.joint_angles
    lo, hi = chi2_quantile(0.01 / 6, 6 * T) / T, chi2_quantile(1 - 0.01 / 6, 6 * T) / T
    for k in "XYZ":
        assert lo <= np.mean(e["stated"][k]) <= hi, (k, np.mean(e["stated"][k]))
    assert np.mean(e[None]["Y"]) > hi, np.mean(e[None]["Y"])


@pytest.mark.slow
def test_stated_kinematic_errors_and_pnp_noise_use_the_camera_model():
    """Joint readings with the arms' accuracy stated (kinematic_sigma) and B from PnP: the score
    test of a camera's depth noise fires, so B's noise is estimated in a camera's shape, a note
    says so and how to keep the isotropic model; over 12 sets X is at least 10% more accurate
    in rotation and translation than with noise_model='isotropic' (measured 0.78x / 0.70x on
    30 sets) and the covariance stays honest (mean NEES of X, Y, Z within the family-wise 99%
    interval of chi2_{6T}/T)."""
    from axbycz.sim.realistic import quantized, realistic_cell
    from axbycz.sim.scenario import default_scenario

    sc = default_scenario()
    enc = 2 * np.pi / 2 ** 17 / np.sqrt(12)
    T = 12
    sq = {"auto": [], "isotropic": []}
    e = {k: [] for k in "XYZ"}
    for seed in range(T):
        d = realistic_cell(60, np.random.default_rng(91_000 + seed))
        q1, q2 = quantized(d.q1, 17), quantized(d.q2, 17)
        for which, kw in (("auto", {}), ("isotropic", {"noise_model": "isotropic"})):
            r = axbycz.calibrate_joints(q1, d.measured["B"], q2, sc.arm1, sc.arm2, encoder_sigma=enc,
                                        kinematic_sigma=(1e-4, 1e-4), **kw)
            x = tangent_error(r.estimates["X"], d.truth["X"])
            sq[which].append((np.sum(x[:3] ** 2), np.sum(x[3:] ** 2)))
            if which == "auto":
                assert r.noise.model == "camera", r.noise.model
                assert any("noise_model='camera'" in n and "noise_model='isotropic'" in n for n in r.notes), r.notes
                for k in "XYZ":
                    e[k].append(nees(r.estimates[k], d.truth[k], r.covariance(k)))
            else:
                assert r.noise.model == "isotropic"
    ratio = np.sqrt(np.mean(sq["auto"], axis=0) / np.mean(sq["isotropic"], axis=0))
    assert np.all(ratio <= 0.9), ratio
    lo, hi = chi2_quantile(0.01 / 6, 6 * T) / T, chi2_quantile(1 - 0.01 / 6, 6 * T) / T
    for k in "XYZ":
        assert lo <= np.mean(e[k]) <= hi, (k, np.mean(e[k]))


def test_an_encoder_sigma_no_encoder_has_is_a_unit_mistake():
    """encoder_sigma=57.3 (degrees where radians belong) is named as a unit mistake, in Python and
    (--encoder-sigma in degrees) in the CLI, not taken for degenerate data."""
    cell = default_scenario("ur5", "ur5")
    d = cell.sample(8, np.random.default_rng(0))
    with pytest.raises(ValueError, match="no encoder's noise.*np.radians"):
        axbycz.calibrate_joints(d.q1, d.B, d.q2, cell.arm1, cell.arm2, encoder_sigma=57.3)


def test_cli_encoder_sigma_beyond_any_encoder_exits_2(tmp_path, capsys):
    from axbycz.cli import main
    path = str(tmp_path / "joints.csv")
    assert main(["simulate", "--arm1", "ur5", "--arm2", "panda", "--joints", "--encoder-sigma", "0.01", "--n", "10",
                 "--out", path]) == 0
    capsys.readouterr()
    assert main(["calibrate", path, "--arm1", "ur5", "--arm2", "panda", "--encoder-sigma", "57.3"]) == 2
    assert "--encoder-sigma 57.3 (degrees per joint) is no encoder's noise" in capsys.readouterr().err
