"""Judgement on data like users': no false refusals on real capture protocols, the right
diagnosis when two fixes fit alike, notes instead of warnings for information."""
import numpy as np
import pytest

import axbycz
from axbycz.errors import ImplausibleDataError
from axbycz.calibration import robot_world
from axbycz.engine.metrics import nees, tangent_error
from axbycz.report.text_report import format_report
from axbycz.sim.noise import gaussian_noise, isotropic_covariance, shared_gaussian_noise
from axbycz.sim.protocols import one_arm_still
from axbycz.sim.synthetic import random_pose
from axbycz.engine.stats import chi2_quantile

COV_ARM = isotropic_covariance(np.radians(0.05), 0.2e-3)
COV_SENSOR = isotropic_covariance(np.radians(0.1), 1e-3)


def _noisy(problem, rng):
    return problem.noisy({"A": COV_ARM, "B": COV_SENSOR, "C": COV_ARM}, rng)


@pytest.mark.parametrize("rot_deg", [25.0, 10.0])
def test_one_arm_still_protocol_is_calibrated_not_refused(rot_deg):
    """Six trials of 50, one arm still in each (the published dual-arm protocol), motions of
    up to 25 or 10 deg: the bare default call never refuses (0 of 6 sets; a false-refusal rate
    of 1% would refuse none with probability 0.94), warns of nothing, and the estimates are
    honest (mean NEES of X, Y, Z within the family-wise 99% interval of chi2_{6T}/T)."""
    T = 6
    e = {k: [] for k in "XYZ"}
    for seed in range(T):
        rng = np.random.default_rng(7_000 + seed)
        p = one_arm_still(rng, rot_deg=rot_deg)
        m = _noisy(p, rng)
        r = axbycz.calibrate(m["A"], m["B"], m["C"])
        assert not r.warnings, r.warnings
        for k in "XYZ":
            e[k].append(nees(r.estimates[k], p.truth[k], r.covariance(k)))
    lo, hi = chi2_quantile(0.01 / 6, 6 * T) / T, chi2_quantile(1 - 0.01 / 6, 6 * T) / T
    for k in "XYZ":
        assert lo <= np.mean(e[k]) <= hi, (k, np.mean(e[k]))


@pytest.mark.slow
def test_held_arm_error_shared_by_its_records_is_in_the_covariance():
    """One arm still per trial reporting one reading, so one error for the trial's 50 records
    (what a held arm's controller gives; unmodelled kinematic errors behave so): the
    independent noise model alone is optimistic (mean NEES of Y far above 6); the default
    call counts each repeated reading's error once, the mean NEES of X, Y and Z is within the
    family-wise 99% interval of chi2_{6T}/T, and a note says which poses repeat."""
    T = 12
    e = {k: [] for k in "XYZ"}
    raised = []
    for seed in range(T):
        rng = np.random.default_rng(7_100 + seed)
        p = one_arm_still(rng)
        A = shared_gaussian_noise(p.measurements["A"], COV_ARM, rng)
        C = shared_gaussian_noise(p.measurements["C"], COV_ARM, rng)
        B = gaussian_noise(p.measurements["B"], COV_SENSOR, rng)
        r = axbycz.calibrate(A, B, C)
        assert not r.warnings, r.warnings
        note = [n for n in r.notes if n.startswith("readings repeated exactly")]
        assert note and "A (3 reading(s) repeated by 150 records)" in note[0], r.notes
        for k in "XYZ":
            e[k].append(nees(r.estimates[k], p.truth[k], r.covariance(k)))
        raised.append(float(note[0].split("x that of independent")[0].rsplit(" ", 1)[1]))
    lo, hi = chi2_quantile(0.01 / 6, 6 * T) / T, chi2_quantile(1 - 0.01 / 6, 6 * T) / T
    for k in "XYZ":
        assert lo <= np.mean(e[k]) <= hi, (k, np.mean(e[k]))
    assert min(raised) > 2, raised          # the shared errors matter: some sigma at least doubled


def test_weakly_excited_direction_is_a_note_with_its_sigma():
    """Motions of at most 2 deg: determined, but weakly relative to the noise; the result is
    given, the note names the direction, its sigma and its information against the noise's;
    a warning only for a sigma beyond what a user accepts (warn_sigma_*), none once the limit
    is above it."""
    rng = np.random.default_rng(11)
    p = one_arm_still(rng, rot_deg=2.0, trans_m=0.02)
    m = _noisy(p, rng)
    r = axbycz.calibrate(m["A"], m["B"], m["C"])
    weak = [n for n in r.notes if n.startswith("weakly excited")]
    assert weak and "sigma" in weak[0] and ("deg" in weak[0] or "mm" in weak[0]), r.notes
    assert "the information the noise alone would give" in weak[0]
    worst = max(np.linalg.eigvalsh(r.covariance(k)[3:, 3:])[-1] ** 0.5 for k in "XYZ")
    warned = [w for w in r.warnings if w.startswith("weakly determined")]
    assert (worst > 5e-3) == bool(warned), (worst, r.warnings)
    r = axbycz.calibrate(m["A"], m["B"], m["C"], warn_sigma_trans=2 * worst, warn_sigma_rot=1.0)
    assert not [w for w in r.warnings if w.startswith("weakly determined")], r.warnings


def test_inverted_target_in_robot_world_is_named_not_the_arm():
    """robot-world with B given as the sensor in the target frame (inverted): inverting A
    fits as well, with X and Y exchanged, but puts the sensor metres from the flange; the
    diagnosis names B, mentions the alternative, and the named fix calibrates."""
    rng = np.random.default_rng(3)
    X = random_pose(rng, trans_scale=0.08)
    Y = random_pose(rng, trans_scale=1.5)
    Y[:3, 3] += [1.0, 0.0, 0.0]
    A = np.stack([random_pose(rng) for _ in range(30)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y                  # target in the sensor frame
    B = gaussian_noise(B, COV_SENSOR, rng)
    A = gaussian_noise(A, COV_ARM, rng)
    with pytest.raises(ImplausibleDataError) as exc:
        robot_world(A, np.linalg.inv(B))
    assert exc.value.cause == "invert B", str(exc.value)
    assert "B looks inverted" in str(exc.value) and "'invert A' fits as well" in str(exc.value)
    r = robot_world(A, B)
    assert np.linalg.norm(r.X.translation() - X[:3, 3]) < 0.01


def test_report_shows_unresolved_components_and_cuts_long_lists():
    """A component at its floor is 'not resolved', never 1e-12 +- 1e7; outliers beyond 20 are
    counted, and information is under Notes."""
    rng = np.random.default_rng(5)
    p = one_arm_still(rng, trials=6, per_trial=50)
    m = _noisy(p, rng)
    B = m["B"].copy()
    bad = rng.choice(len(B), 30, replace=False)
    B[bad] = np.stack([random_pose(rng) for _ in bad])
    r = axbycz.calibrate(m["A"], B, m["C"])
    text = format_report(r, details=True)
    assert "e-1" not in text.split("noise model adequacy")[0].split("1-sigma:")[1] or "not resolved" in text
    assert len(r.outliers) >= 25 and "more (all in the result file)" in text
    assert "Notes:" in text and any("flagged as outliers" in n for n in r.notes)
    assert not any("outliers" in w for w in r.warnings)
    # the noise model describes these residuals: the flags' note has no caveat
    assert r.noise.adequacy["p_value"] >= 1e-3
    assert not any("some may be good records" in n for n in r.notes), r.notes


def test_flags_under_a_rejected_noise_model_say_they_may_be_good_records():
    """PnP noise under the isotropic model (realistic cell, nothing wrong): a few good records are
    flagged; the adequacy test rejects the model, and the note says the flags may be noise the
    model does not describe rather than outliers."""
    from axbycz.sim.realistic import realistic_cell

    d = realistic_cell(60, np.random.default_rng(0))
    r = axbycz.calibrate(*(d.measured[k] for k in "ABC"))
    assert len(r.outliers) and r.noise.adequacy["p_value"] < 1e-3
    note = next(n for n in r.notes if "flagged as outliers" in n)
    assert "some may be good records with more noise than the model's" in note, note


def _realistic_cells():
    from axbycz.sim.realistic import realistic_cell, realistic_eye_in_hand
    from axbycz.sim.scenario import default_scenario
    ur5_panda = default_scenario("ur5", "panda")
    return {"two PUMAs": lambda rng, **k: realistic_cell(60, rng, **k),
            "two PUMAs, one arm still": lambda rng, **k: realistic_cell(300, rng, protocol="one_arm_still", **k),
            "UR5 + Panda": lambda rng, **k: realistic_cell(60, rng, scenario=ur5_panda, **k),
            "UR5 eye-in-hand": lambda rng, **k: realistic_eye_in_hand(30, rng, **k)}


def _default_call(d):
    if d.problem == "AXB=YCZ":
        return axbycz.calibrate(*(d.measured[k] for k in "ABC"))
    return robot_world(d.measured["A"], d.measured["B"])


@pytest.mark.slow
@pytest.mark.parametrize("cell", ["two PUMAs", "two PUMAs, one arm still", "UR5 + Panda", "UR5 eye-in-hand"])
def test_realistic_data_are_not_refused_and_a_one_percent_scale_is_named(cell):
    """B from PnP of a chessboard (anisotropic, depth-heavy, pose-dependent noise), arm
    kinematic errors the model lacks (0.1 mm / 0.1 mrad per joint), 17-bit encoders: the bare
    default call refuses none of 5 sets and warns of no scale; the same sets with B's
    translations 1% long are calibrated with a warning naming the factor that fixes them
    (1 / 1.01, to 0.2%) and the option (the score test's power at 1%: every set)."""
    make = _realistic_cells()[cell]
    for s in range(5):
        d = make(np.random.default_rng(500 + s))
        r = _default_call(d)
        assert not [w for w in r.warnings if "scale" in w], r.warnings
        d = make(np.random.default_rng(500 + s), scale=1.01)
        r = _default_call(d)
        warned = [w for w in r.warnings if "scale='estimate'" in w]
        assert warned, r.warnings
        assert abs(float(warned[0].split("times ")[1].split(" ")[0]) - 1 / 1.01) < 2e-3, warned[0]


@pytest.mark.slow
def test_camera_noise_model_is_nearer_the_bound_on_pnp_data():
    """B from PnP (noise growing with the distance, depth as its square): noise_model="camera"
    estimates B's noise in that shape; X's RMS error over 20 eye-in-hand sets is at most 0.85x
    the isotropic model's (measured 0.71x / 0.59x in rotation / translation on 30 sets, where the
    isotropic model is 1.7x / 2.0x the call given the true PnP covariances and the camera model
    1.2x), with fewer false outlier flags."""
    from axbycz.sim.realistic import realistic_eye_in_hand
    sq = {"isotropic": [], "camera": []}
    flags = {"isotropic": 0, "camera": 0}
    for s in range(20):
        rng = np.random.default_rng(700 + s)
        d = realistic_eye_in_hand(30, rng, kinematic_error=(0, 0), encoder_bits=None,
                                  arm_cov=np.diag([1e-8] * 6))
        for k in sq:
            r = robot_world(d.measured["A"], d.measured["B"], noise_model=k)
            e = tangent_error(r.X, d.truth["X"])
            sq[k].append((np.sum(e[:3] ** 2), np.sum(e[3:] ** 2)))
            flags[k] += len(r.outliers)
    ratio = np.sqrt(np.mean(sq["camera"], axis=0) / np.mean(sq["isotropic"], axis=0))
    assert np.all(ratio <= 0.85), ratio
    assert flags["camera"] <= flags["isotropic"], flags


def test_pnp_noise_is_noted_with_the_camera_model_and_isotropic_noise_is_not():
    """B from PnP (depth noise growing with the distance): the score test of a camera's depth
    component notes it and names noise_model='camera', for AXB=YCZ and robot-world alike; with
    that model the test does not run; isotropic sensor noise on the same cell is not noted
    (level 0.001: measured 0.3% of 2400 sets where the model holds, 0.7% of 300 realistic sets
    with the arms' kinematic errors)."""
    from axbycz.sim.realistic import realistic_cell, realistic_eye_in_hand

    noted = lambda r: [n for n in r.notes if "noise_model='camera'" in n and "score test" in n]
    d = realistic_cell(60, np.random.default_rng(0))
    r = axbycz.calibrate(*(d.measured[k] for k in "ABC"))
    assert noted(r), r.notes
    test = r.diagnostics.camera_test
    assert test["noted"] and test["p"] < 1e-3 and test["z"] > 3.09, test
    r = axbycz.calibrate(*(d.measured[k] for k in "ABC"), noise_model="camera")
    assert not noted(r) and r.diagnostics.camera_test is None, r.notes
    d = realistic_eye_in_hand(30, np.random.default_rng(1))
    assert noted(robot_world(d.measured["A"], d.measured["B"]))
    for seed in range(3):
        rng = np.random.default_rng(40 + seed)
        d = realistic_cell(60, rng)
        A, C = d.measured["A"], d.measured["C"]
        X, Y, Z = (d.truth[k] for k in "XYZ")
        B = gaussian_noise(np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z, COV_SENSOR, rng)
        r = axbycz.calibrate(A, B, C)
        assert not noted(r) and not r.diagnostics.camera_test["noted"], r.notes


def test_given_noise_far_above_the_residuals_is_warned_of():
    """Given noise 50x the true one (units mixed up): the covariances would be 50x too wide; the
    lower tail of the given-noise test (same level, 0.1%) warns with the factor; the true noise
    given does not warn."""
    from axbycz.sim.synthetic import random_problem
    rng = np.random.default_rng(2)
    p = random_problem(30, rng)
    m = p.noisy({k: COV_ARM for k in "ABC"}, rng)
    r = axbycz.calibrate(m["A"], m["B"], m["C"], cov_A=COV_ARM, cov_B=COV_ARM, cov_C=COV_ARM)
    assert not [w for w in r.warnings if "given noise" in w], r.warnings
    big = COV_ARM * 50 ** 2
    r = axbycz.calibrate(m["A"], m["B"], m["C"], cov_A=big, cov_B=big, cov_C=big)
    warned = [w for w in r.warnings if w.startswith("residuals are far smaller than the given noise")]
    assert warned and "too pessimistic" in warned[0], r.warnings
