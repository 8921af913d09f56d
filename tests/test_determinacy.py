"""The determinacy rule (issue 38): refuse only what the data cannot determine, by stated tests
(axbycz.engine.observability), and calibrate weakly excited data with their weak directions named."""
import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.engine.metrics import tangent_error
from axbycz.engine.observability import determinacy
from axbycz.presets import isotropic_covariance
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.protocols import HEAD_NOISE, humanoid_head, mismatched_stream
from axbycz.sim.scenario import default_scenario
from axbycz.sim.synthetic import random_pose
from axbycz.engine.stats import chi2_quantile


def test_determinacy_level_on_a_direction_the_noise_alone_informs():
    """One parameter whose true Jacobians are zero: its information is the noise's alone
    (J_i = sum_c D_ic z_ic).  The test must pass it as determined at the rate alpha (the
    Satterthwaite reference), and refuse it otherwise; a determined parameter passes."""
    rng = np.random.default_rng(0)
    n, C, alpha, reps = 40, 6, 0.05, 2000
    D = rng.normal(size=(n, C, 6, 1)) * rng.uniform(0.2, 2.0, size=(n, 1, 1, 1))
    W = np.broadcast_to(np.eye(6), (n, 6, 6))
    passed = 0
    for _ in range(reps):
        J = np.einsum("ncip,nc->nip", D, rng.normal(size=(n, C)))
        Lam = np.einsum("nip,niq->pq", J, J)
        out = determinacy(Lam, D, W, ["dt_A"], alpha)
        passed += out[0]["q"] > out[0]["q_crit"]
    # binomial(2000, 0.05): sd 0.0049; the Satterthwaite reference is approximate
    assert abs(passed / reps - alpha) < 0.02, passed / reps
    J = np.einsum("ncip,nc->nip", D, rng.normal(size=(n, C))) + 30.0    # true information added
    Lam = np.einsum("nip,niq->pq", J, J)
    out = determinacy(Lam, D, W, ["dt_A"], alpha)
    assert out[0]["q"] > 5 * out[0]["q_crit"]


def _nees(r, truth) -> float:
    xi = np.concatenate([tangent_error(r.estimates[k], truth[k]) for k in r.unknowns])
    return float(xi @ np.linalg.solve(r.joint_covariance()[:18, :18], xi))


def test_humanoid_head_protocol_calibrates_with_its_weak_directions_named():
    """The real dual-arm protocol of NOTES fact 6 (a head that only pans and tilts, held at three
    poses about nearly one axis; low-cost noise): determined, though weakly; the default call
    calibrates, names the weak direction with its sigma in a note, and its error is within its
    covariance (chi-square of 18 dof, at 0.1% per set)."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        p = humanoid_head(rng)
        m = p.noisy(HEAD_NOISE, rng)
        r = axbycz.calibrate(m["A"], m["B"], m["C"])
        weak = [n for n in r.notes if n.startswith("weakly excited")]
        assert weak and "the information the noise alone would give" in weak[0], r.notes
        assert _nees(r, p.truth) < chi2_quantile(0.999, 18) * 1.5, _nees(r, p.truth)


def test_one_axis_arm_with_random_translations_is_refused_by_the_determinacy_test():
    """Arm 1 rotates about its z axis only (random translations, 1 mrad / 1 mm noise): X's
    translation along z trades against Y's whatever the translations; the information there is
    the noise's (q near 1), refused naming it, with the noise given or estimated."""
    rng = np.random.default_rng(1)
    X, Y, Z = (random_pose(rng) for _ in range(3))
    A = np.array([gtsam.Pose3(gtsam.Rot3.Rz(rng.uniform(-3, 3)), rng.uniform(-0.5, 0.5, 3)).matrix()
                  for _ in range(200)])
    C = np.array([random_pose(rng) for _ in range(200)])
    cov = isotropic_covariance(1e-3, 1e-3)
    B = gaussian_noise(np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z, cov, rng)
    A = gaussian_noise(A, cov, rng)
    for kw in ({}, {"cov_A": cov, "cov_B": cov, "cov_C": cov}):
        with pytest.raises(DegenerateDataError, match="the information the noise alone would give") as exc:
            axbycz.calibrate(A, B, C, **kw)
        named = {(d["unknown"], d["kind"]) for d in exc.value.directions}
        assert ("X", "translation") in named and ("Y", "translation") in named, named
        x = next(d for d in exc.value.directions if d["unknown"] == "X" and d["kind"] == "translation")
        # along flange1's z, the rotation axis, written in X's own frame (the sensor's)
        assert abs(x["axis"] @ X[:3, :3].T @ [0.0, 0.0, 1.0]) > 0.99, x["axis"]
        assert x["q"] <= x["q_crit"]


def test_the_profile_check_refuses_where_the_likelihood_is_not_quadratic():
    """The profile check's mechanism: with the tolerance at its strictest (a factor 1: the cost must
    rise by exactly 4.5 at 3 sigma) no nonlinear fit passes it, and the refusal says so; at the
    default factor 2 the same weakly excited data calibrate; inf switches it off."""
    rng = np.random.default_rng(0)
    p = humanoid_head(rng)
    m = p.noisy(HEAD_NOISE, rng)
    with pytest.raises(DegenerateDataError, match="not the quadratic the covariance assumes"):
        axbycz.calibrate(m["A"], m["B"], m["C"], profile_factor=1.0)
    axbycz.calibrate(m["A"], m["B"], m["C"])
    axbycz.calibrate(m["A"], m["B"], m["C"], profile_factor=float("inf"))


@pytest.mark.slow
def test_an_arm_stream_not_matching_the_sensor_is_implausible_not_degenerate():
    """NOTES fact 7: arm 2's reported motion twice the true one (between two stops the arm turns
    90 deg where the target turns 45): rich motions, inconsistent data: refused as implausible."""
    rng = np.random.default_rng(0)
    p = mismatched_stream(rng)
    m = p.noisy({k: isotropic_covariance(1e-3, 1e-3) for k in "ABC"}, rng)
    with pytest.raises(ImplausibleDataError):
        axbycz.calibrate(m["A"], m["B"], m["C"])
    C = p.info["C_true"]
    r = axbycz.calibrate(m["A"], m["B"], gaussian_noise(C, isotropic_covariance(1e-3, 1e-3), rng))
    assert not r.warnings, r.warnings


def test_one_gross_record_of_a_small_set_is_left_out_and_named():
    """NOTES fact 7: 22 stops, one recorded twice, the second copy 10.4 deg / 38 mm off: the set
    calibrates, that record flagged (named by index) and left out."""
    cell = default_scenario()
    cov = {"A": isotropic_covariance(np.radians(0.2), 1e-3), "B": isotropic_covariance(np.radians(0.9), 4e-3),
           "C": isotropic_covariance(np.radians(0.2), 1e-3)}
    for seed in range(3):
        rng = np.random.default_rng(seed)
        d = cell.sample(21, rng)
        m = {k: gaussian_noise(T, cov[k], rng) for k, T in (("A", d.A), ("B", cell.loop_b(d.A, d.C)), ("C", d.C))}
        j = int(rng.integers(21))
        m = {k: np.insert(T, j + 1, T[j], axis=0) for k, T in m.items()}
        m["B"][j + 1] = m["B"][j + 1] @ gtsam.Pose3(gtsam.Rot3.Expmap(np.radians(10.4) * np.array([0.6, 0.8, 0.0])),
                                                     np.array([0.038, 0.0, 0.0])).matrix()
        r = axbycz.calibrate(m["A"], m["B"], m["C"])
        assert r.outliers.tolist() == [j + 1], (r.outliers, j + 1)
        assert any(f"1 of 22 measurement(s) flagged as outliers and left out of the fit: record(s) {j + 1} (0-based" in n
                   for n in r.notes), r.notes


def test_batched_stack_algebra_matches_gtsam():
    """The batched adjoints and the moved stack the determinacy test evaluates (numpy) equal
    GTSAM's per-pose AdjointMap / inverse to 1e-12 (identity, random, small angles, near pi);
    the first-order right perturbation agrees with T Exp(xi) to second order in xi."""
    from axbycz.factors.measurements import batch_adjoints, measurement_stack, right_perturbed
    rng = np.random.default_rng(5)
    poses = [np.eye(4), random_pose(rng), gtsam.Pose3.Expmap(np.r_[1e-9, -2e-9, 1e-9, 0.3, 0.1, -0.2]).matrix(),
             gtsam.Pose3.Expmap(np.r_[0.0, 0.0, np.pi - 1e-7, 1.0, 2.0, 3.0]).matrix()] + \
        [random_pose(rng) for _ in range(20)]
    T = np.array(poses)
    ref = measurement_stack({"B": T})
    np.testing.assert_allclose(batch_adjoints(T), ref.adjoints["B"], atol=1e-12)
    moved = ref.replaced("B", T)
    for key in ("inverses", "inv_adjoints", "adjoints"):
        np.testing.assert_allclose(getattr(moved, key)["B"], getattr(ref, key)["B"], atol=1e-12)
    xi = rng.normal(size=(len(T), 6)) * 1e-4
    exact = np.array([t @ gtsam.Pose3.Expmap(x).matrix() for t, x in zip(T, xi)])
    assert np.abs(right_perturbed(T, xi) - exact).max() < 1e-7


def test_an_offset_longer_than_any_tool_is_warned_of():
    """The unknowns' magnitudes are evidence (issue 38, item 5): a robot-world file with the A and
    B columns exchanged fits exactly with X' = Y^-1, putting the camera a metre from the flange;
    the result warns of X's length and names the likely mistakes; the right file does not."""
    from axbycz.calibration import robot_world
    from axbycz.sim.protocols import eye_in_hand
    rng = np.random.default_rng(3)
    p = eye_in_hand(rng, 20)
    c = isotropic_covariance(1e-3, 5e-4)
    Y = p.truth["Y"].copy()
    Y[:3, 3] = [1.0, 0.2, 0.3]
    A = Y @ np.linalg.inv(p.measurements["B"]) @ np.linalg.inv(p.truth["X"])
    A, B = gaussian_noise(A, c, rng), gaussian_noise(p.measurements["B"], c, rng)
    assert not [w for w in robot_world(A, B).warnings if "translation is" in w]
    r = robot_world(B, A)
    warned = [w for w in r.warnings if w.startswith("X's translation is")]
    assert warned and "columns exchanged" in warned[0] and "limits.offset_mm" in warned[0], r.warnings
    from axbycz.engine.mistakes import PlausibilityLimits
    r = robot_world(B, A, limits=PlausibilityLimits(offset_mm=2000.0))
    assert not [w for w in r.warnings if w.startswith("X's translation is")], r.warnings


@pytest.mark.slow
def test_the_scale_score_test_holds_its_level_when_the_noise_model_is_wrong():
    """Issue 38, item 6: B's noise given 3x too small (a rejected noise model) on a metric sensor:
    with the model's variance the scale's z-scores would be about 3x too large; with the larger
    of the model's and the sandwich's they keep RMS near 1 and no set warns of a scale."""
    from axbycz.sim.synthetic import random_problem
    true, given = isotropic_covariance(2e-3, 2e-3), isotropic_covariance(2e-3 / 3, 2e-3 / 3)
    z, warned = [], 0
    for seed in range(30):
        rng = np.random.default_rng(7000 + seed)
        p = random_problem(40, rng)
        m = p.noisy({"A": isotropic_covariance(1e-4, 1e-4), "B": true, "C": isotropic_covariance(1e-4, 1e-4)}, rng)
        r = axbycz.calibrate(m["A"], m["B"], m["C"], cov_A=isotropic_covariance(1e-4, 1e-4), cov_B=given,
                             cov_C=isotropic_covariance(1e-4, 1e-4), check_plausibility=True)
        st = r.diagnostics.scale_test
        z.append(st["z"])
        warned += st["warned"]
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 <= rms <= 1.5, rms
    assert warned <= 1, warned


def test_a_guess_the_data_do_not_fit_is_dropped_and_named():
    """A guess of X 180 deg off (issue 38, item 5: it was refused as implausible data): the data
    fit without it, so it is dropped with a warning naming how far it is, and the result is the
    guess-free one; a guess that fits changes nothing."""
    from axbycz.sim.synthetic import random_problem
    rng = np.random.default_rng(0)
    p = random_problem(30, rng, trans_scale=0.2)
    c = isotropic_covariance(1e-3, 1e-3)
    m = p.noisy({k: c for k in "ABC"}, rng)
    bad = {"X": p.truth["X"] @ gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.zeros(3)).matrix(), "Z": p.truth["Z"]}
    r = axbycz.calibrate(m["A"], m["B"], m["C"], guess=bad)
    warned = [w for w in r.warnings if w.startswith("the guess does not fit the data")]
    assert warned and "X 180 deg" in warned[0], r.warnings
    free = axbycz.calibrate(m["A"], m["B"], m["C"])
    good = axbycz.calibrate(m["A"], m["B"], m["C"], guess={k: p.truth[k] for k in "XZ"})
    assert not [w for w in good.warnings if "guess" in w]
    for k in "XYZ":
        assert np.abs(tangent_error(r.estimates[k], free.estimates[k])).max() < 1e-6


def test_rotations_written_transposed_are_named():
    """Issue 38, item 5: every pose's rotation block written column by column (R^T, the translation
    right): named as such (it was the generic 'no rigid loop fits')."""
    from axbycz.sim.synthetic import random_problem
    rng = np.random.default_rng(0)
    p = random_problem(30, rng, trans_scale=0.2)
    c = isotropic_covariance(1e-3, 1e-3)
    m = p.noisy({k: c for k in "ABC"}, rng)
    for v in m.values():
        v[:, :3, :3] = np.swapaxes(v[:, :3, :3], 1, 2).copy()
    with pytest.raises(ImplausibleDataError, match="looks transposed") as exc:
        axbycz.calibrate(m["A"], m["B"], m["C"])
    assert exc.value.cause == "transpose all"
