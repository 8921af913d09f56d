"""Bad input and degenerate data get clear errors naming what and where."""
import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.sim.synthetic import random_pose, random_problem


@pytest.fixture
def data(rng):
    p = random_problem(7, rng)
    return {k: v.copy() for k, v in p.measurements.items()}


def call(d, **kw):
    return axbycz.calibrate(d["A"], d["B"], d["C"], **kw)


@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_nan_names_measurement(data, name):
    data[name][4, 1, 3] = np.nan
    with pytest.raises(ValueError, match=rf"{name}\[4\]: non-finite entry at row 1, column 3"):
        call(data)


def test_inf(data):
    data["C"][2, 0, 0] = np.inf
    with pytest.raises(ValueError, match=r"C\[2\]: non-finite"):
        call(data)


def test_non_orthonormal_rotation(data):
    data["B"][3, :3, :3] *= 1.01
    with pytest.raises(ValueError, match=r"B\[3\]: rotation is not orthonormal"):
        call(data)


def test_reflection(data):
    data["A"][1, :3, 0] *= -1
    with pytest.raises(ValueError, match=r"A\[1\]: rotation has determinant -1"):
        call(data)


def test_bottom_row(data):
    data["A"][5, 3, 0] = 0.5
    with pytest.raises(ValueError, match=r"A\[5\]: bottom row must be \[0 0 0 1\]"):
        call(data)


def test_wrong_shape(data):
    with pytest.raises(ValueError, match=r"A: expected shape \(N, 4, 4\)"):
        axbycz.calibrate(data["A"][:, :3, :], data["B"], data["C"])
    with pytest.raises(ValueError, match=r"B\[1\]: expected shape \(4, 4\)"):
        axbycz.calibrate(data["A"], [np.eye(4), np.eye(3)] + list(data["B"][2:]), data["C"])
    with pytest.raises(ValueError, match=r"C\[0\]: not a numeric 4x4 matrix"):
        axbycz.calibrate(data["A"], data["B"], [[["a"] * 4] * 4] + list(data["C"][1:]))


def test_mismatched_lengths(data):
    with pytest.raises(ValueError, match=r"mismatched numbers of measurements \(A: 7, B: 5, C: 7\)"):
        axbycz.calibrate(data["A"], data["B"][:5], data["C"])


def test_small_projection_is_accepted(data):
    data["B"][0, :3, :3] += 1e-7
    call(data)


def test_near_orthonormal_rotations_are_projected_and_exact_ones_kept(data):
    from axbycz.engine.validation import as_pose_array
    B = data["B"].copy()
    B[0, :3, :3] += 1e-7
    out = as_pose_array(B, "B")
    R = out[0, :3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) > 0 and np.abs(R - B[0, :3, :3]).max() < 1e-6
    np.testing.assert_array_equal(out[1:], data["B"][1:])


@pytest.mark.parametrize("cov, msg", [
    (np.full((6, 6), np.nan), r"cov_B\[0\]: non-finite"),
    (np.diag([1, 1, 1, 1, 1, -1.0]) * 1e-6, r"cov_B\[0\]: covariance is not positive semi-definite"),
    (np.triu(np.ones((6, 6))) * 1e-6, r"cov_B\[0\]: covariance is not symmetric"),
    (np.ones((5, 5)), r"cov_B: expected"),
    (np.array([1e-3] * 5 + [-1.0]), r"cov_B: sigmas must be finite and non-negative"),
])
def test_bad_covariances(data, cov, msg):
    with pytest.raises(ValueError, match=msg):
        call(data, cov_B=cov)


def test_singular_residual_covariance(data):
    with pytest.raises(ValueError, match="measurement 0: the given covariances leave its residual covariance singular"):
        call(data, cov_A=np.zeros((6, 6)))


def test_sigmas_and_per_measurement_covariances_accepted(data):
    r1 = call(data, cov_B=[1e-3] * 3 + [1e-3] * 3)
    r2 = call(data, cov_B=np.tile(np.array([1e-3] * 6), (7, 1)))
    r3 = call(data, cov_B=np.broadcast_to(np.eye(6) * 1e-6, (7, 6, 6)))
    np.testing.assert_allclose(r1.joint_covariance(), r2.joint_covariance(), rtol=1e-9, atol=1e-30)
    np.testing.assert_allclose(r1.joint_covariance(), r3.joint_covariance(), rtol=1e-9, atol=1e-30)


def test_too_few_measurements(data):
    with pytest.raises(axbycz.DegenerateDataError, match="2 measurement"):
        axbycz.calibrate(data["A"][:2], data["B"][:2], data["C"][:2])
    with pytest.raises(axbycz.DegenerateDataError, match="at least 2"):
        axbycz.calibrate_axxb(data["A"][:1], data["B"][:1])


def _rz(rng, th):
    T = random_pose(rng)
    T[:3, :3] = gtsam.Rot3.Rz(th).matrix()
    return T


@pytest.mark.parametrize("method", ["mle", "linear"])
def test_parallel_rotation_axes_are_refused(rng, method):
    X, Y, Z = (random_pose(rng) for _ in range(3))
    A = np.stack([_rz(rng, a) for a in rng.uniform(-3, 3, 12)])
    C = np.stack([_rz(rng, a) for a in rng.uniform(-3, 3, 12)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    with pytest.raises(axbycz.DegenerateDataError, match=r"X (rotation|translation)") as exc:
        axbycz.calibrate(A, B, C, method=method)
    dirs = exc.value.directions
    assert dirs and {"X", "Y", "Z"} >= {d["unknown"] for d in dirs}
    # refused before any fit (the arms' rotations span one axis): the undetermined X directions
    # lie along the common rotation axis of A, z of base1, which is z of flange1 too (every A
    # rotation is about z), named in that frame
    for d in dirs:
        if d["unknown"] == "X":
            assert d["frame"] == "flange1" and abs(abs(d["axis"] @ np.array([0, 0, 1.0])) - 1) < 1e-6


def test_axxb_parallel_axes_refused(rng):
    X = random_pose(rng)
    A = np.stack([_rz(rng, a) for a in rng.uniform(-3, 3, 8)])
    B = np.linalg.inv(X) @ A @ X
    with pytest.raises(axbycz.DegenerateDataError, match=r"X (rotation|translation)"):
        axbycz.calibrate_axxb(A, B)


def test_weak_excitation_posterior_sigma_refused(rng):
    """Nearly parallel axes with noise: determined on paper, with a meaningless sigma."""
    X, Y, Z = (random_pose(rng) for _ in range(3))
    def near_z(a):
        T = random_pose(rng)
        T[:3, :3] = gtsam.Rot3.Expmap(np.r_[rng.normal(size=2) * 1e-4, a]).matrix()
        return T
    A = np.stack([near_z(a) for a in rng.uniform(-3, 3, 12)])
    C = np.stack([near_z(a) for a in rng.uniform(-3, 3, 12)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    from axbycz.sim.noise import gaussian_noise
    B = gaussian_noise(B, np.eye(6) * 1e-6, rng)
    with pytest.raises(axbycz.DegenerateDataError,
                       match="sigma|beyond what the noise|span a second axis by 0.005.* deg RMS, less than the largest"):
        axbycz.calibrate(A, B, C, cov_B=np.eye(6) * 1e-6)


def test_plan_with_fewer_candidates_than_captures_is_a_clear_error(capsys):
    from axbycz.cli import main
    assert main(["plan", "--n", "15", "--candidates", "5"]) == 2
    assert "candidates must be at least n (15)" in capsys.readouterr().err


def test_api_misuse_gets_errors_naming_the_argument_not_internal_ones(data):
    """Values of the wrong kind name the argument (no AttributeError from inside)."""
    import axbycz

    with pytest.raises(TypeError, match=r"streams\['A'\]: expected a Stream or a file spec"):
        axbycz.calibrate_streams({"A": 5, "B": 6})
    with pytest.raises(TypeError, match="streams must be a dict"):
        axbycz.calibrate_streams([1])
    q = np.zeros((10, 6))
    B = np.stack([np.eye(4)] * 10)
    with pytest.raises(TypeError, match="arm1: expected an axbycz.kinematics.Arm or an arm name"):
        axbycz.calibrate_joints(q, B, q, 3, "ur5", encoder_sigma=1e-3)
    with pytest.raises(ValueError, match="unknown arm 'nope'"):
        axbycz.calibrate_joints(q, B, q, "nope", "ur5", encoder_sigma=1e-3)
    with pytest.raises(ValueError, match=r"q1: expected shape \(N, 6\) for ur5"):
        axbycz.calibrate_joints(np.zeros((10, 5)), B, q, "ur5", "ur5", encoder_sigma=1e-3)


def _one_axis_arm(n):
    """n records whose arm 1 rotates about one axis but for its 1 mrad noise (B and A noisy, C
    exact), and that noise's covariance."""
    from axbycz.sim.noise import gaussian_noise, isotropic_covariance
    cov = isotropic_covariance(1e-3, 1e-3)
    rng = np.random.default_rng(1)
    X, Y, Z = (random_pose(rng) for _ in range(3))
    A, B, C = [], [], []
    for _ in range(n):
        a = gtsam.Pose3(gtsam.Rot3.Rz(rng.uniform(-3, 3)), rng.uniform(-0.5, 0.5, 3)).matrix()
        c = random_pose(rng)
        B.append(gaussian_noise((np.linalg.inv(X) @ np.linalg.inv(a) @ Y @ c @ Z)[None], cov, rng)[0])
        A.append(gaussian_noise(a[None], cov, rng)[0])
        C.append(c)
    return np.array(A), np.array(B), np.array(C), cov


def test_three_records_of_one_axis_up_to_noise_are_refused_not_crashed():
    """Three records whose arm 1 rotates about one axis but for its noise (1 mrad), the noise
    given: past the exact excitation check, GTSAM finds the Gauss-Newton system indeterminate;
    the call refuses with a DegenerateDataError naming the direction, not GTSAM's RuntimeError
    (an online calibration's first readiness try met it)."""
    A, B, C, cov = _one_axis_arm(3)
    with pytest.raises(axbycz.DegenerateDataError, match="not determined by the data"):
        axbycz.calibrate(A, B, C, cov_A=cov, cov_B=cov, cov_C=cov)


def test_data_no_optimization_can_determine_are_refused_before_any(monkeypatch):
    """Arm 1 about one axis up to its 1 mrad noise, 150 records, the noise estimated: the
    information at the initial estimate is far below the degeneracy floor, so the refusal
    (naming the direction) comes before any optimization, not after every noise pass."""
    import axbycz.engine.fit as engine_fit
    A, B, C, _ = _one_axis_arm(150)
    runs = []
    real = engine_fit.optimize
    monkeypatch.setattr(engine_fit, "optimize", lambda *a, **k: runs.append(1) or real(*a, **k))
    with pytest.raises(axbycz.DegenerateDataError, match="not determined by the data"):
        axbycz.calibrate(A, B, C)
    assert runs == []
