"""Low-DOF motion is a calibration, not a refusal (issue 38, item 2): a SCARA's or a planar base's
rotations are all about one axis, which leaves the sensor's translation along it undetermined;
held at a value the user gives, the rest is calibrated with an honest covariance."""
import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.errors import DegenerateDataError
from axbycz.calibration import robot_world
from axbycz.io.pose_files import pose_columns, write_atomic, xyzq_from_matrix
from axbycz.engine.metrics import tangent_error
from axbycz.presets import isotropic_covariance
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.protocols import scara
from axbycz.sim.synthetic import random_pose
from axbycz.engine.stats import chi2_quantile

COV = isotropic_covariance(1e-3, 5e-4)


def _eye_in_hand(rng, n: int = 30):
    """AX = YB: a camera on the SCARA's flange (X, 8 cm) looking at a fixed board (Y): B the camera
    in the board frame (the inverse of what the camera reports)."""
    p = scara(rng, n, mount="eye_in_hand")
    return p.measurements["A"], np.linalg.inv(p.measurements["B"]), p.truth


def _eye_to_hand(rng, n: int = 30):
    """AX = YB: a board on the SCARA's flange (X) seen by a fixed camera above (Y, base -> camera):
    B the board in the camera frame."""
    p = scara(rng, n, mount="eye_to_hand")
    return p.measurements["A"], p.measurements["B"], p.truth


def _nees(r, truth) -> float:
    xi = np.concatenate([tangent_error(r.estimates[k], truth[k]) for k in r.unknowns])
    return float(xi @ np.linalg.solve(r.joint_covariance()[:6 * len(r.unknowns), :6 * len(r.unknowns)], xi))


@pytest.mark.parametrize("cell", [_eye_in_hand, _eye_to_hand])
def test_scara_with_the_sensor_offset_along_its_axis_held_is_exact_on_exact_data(cell):
    rng = np.random.default_rng(0)
    A, B, truth = cell(rng)
    with pytest.raises(DegenerateDataError, match=r"hold=\{'X': \{'tz': METRES\}\}") as exc:
        axbycz.calibrate_axyb(A, B)
    finding = exc.value.args[0]                   # the fix as data, in the CLI's words too
    assert finding.kind == "refusal" and finding.fixes[0].option == "hold"
    assert "--hold X.tz=METRES" in finding.words("cli") and "hold={" not in finding.words("cli")
    r = axbycz.calibrate_axyb(A, B, hold={"X": {"tz": truth["X"][2, 3]}}, cov_A=np.eye(6) * 1e-12,
                              cov_B=np.eye(6) * 1e-12)
    for k in "XY":
        assert np.abs(tangent_error(r.estimates[k], truth[k])).max() < 1e-6, k
    assert any("X.tz held at" in n for n in r.notes), r.notes


@pytest.mark.slow
@pytest.mark.parametrize("cell", [_eye_in_hand, _eye_to_hand])
def test_scara_calibration_is_honest_and_keeps_the_held_value(cell):
    """20 noisy sets, the noise estimated: X.tz stays at the hold; the error of the rest is within
    its covariance (the held direction, error 0 and sigma 10 micrometres, adds nothing: 11 dof per
    set, the mean NEES within the 99% interval of chi2_{11T}/T)."""
    T, e = 20, []
    for seed in range(T):
        rng = np.random.default_rng(100 + seed)
        A, B, truth = cell(rng)
        A, B = gaussian_noise(A, COV, rng), gaussian_noise(B, COV, rng)
        r = axbycz.calibrate_axyb(A, B, hold={"X": {"tz": truth["X"][2, 3]}})
        assert abs(np.asarray(r.estimates["X"].translation())[2] - truth["X"][2, 3]) < 1e-5
        e.append(_nees(r, truth))
    lo, hi = chi2_quantile(0.005, 11 * T) / T, chi2_quantile(0.995, 11 * T) / T
    assert lo <= np.mean(e) <= hi, np.mean(e)


def test_planar_base_hand_eye_with_the_height_held():
    """AX = XB of a mobile base (motions in the plane, rotations about z): X's height is
    undetermined; held, the rest is recovered and the refusal without it says what to give."""
    rng = np.random.default_rng(1)
    X = random_pose(rng, trans_scale=0.2)
    A = np.array([gtsam.Pose3(gtsam.Rot3.Rz(rng.uniform(-2, 2)), np.r_[rng.uniform(-1, 1, 2), 0.0]).matrix()
                  for _ in range(30)])
    B = np.linalg.inv(X) @ A @ X
    A, B = gaussian_noise(A, COV, rng), gaussian_noise(B, COV, rng)
    with pytest.raises(DegenerateDataError, match=r"hold=\{'X': \{'tz'"):
        axbycz.calibrate_axxb(A, B)
    r = axbycz.calibrate_axxb(A, B, hold={"X": {"tz": X[2, 3]}})
    err = tangent_error(r.estimates["X"], X)
    assert np.degrees(np.linalg.norm(err[:3])) < 0.1 and np.linalg.norm(err[3:]) < 2e-3, err


def test_a_prior_determines_what_the_motion_leaves_open():
    """A prior on Y (an earlier calibration of the board, 1 mm / 0.1 deg) in place of the hold:
    the SCARA calibrates, X's height follows from the prior, Y stays within it."""
    rng = np.random.default_rng(2)
    A, B, truth = _eye_in_hand(rng)
    A, B = gaussian_noise(A, COV, rng), gaussian_noise(B, COV, rng)
    cov = isotropic_covariance(np.radians(0.1), 1e-3)
    r = axbycz.calibrate_axyb(A, B, prior={"Y": (truth["Y"], cov)})
    assert np.linalg.norm(tangent_error(r.estimates["X"], truth["X"])[3:]) < 5e-3
    assert any("Y with a prior" in n for n in r.notes), r.notes


def test_holds_and_priors_are_checked_and_refused_where_they_do_not_apply():
    rng = np.random.default_rng(3)
    A, B, truth = _eye_in_hand(rng)
    for hold, match in (({"W": {"tz": 0.1}}, "'W' is not an unknown"), ({"X": {"rz": 0.1}}, "component 'rz' cannot"),
                        ({"X": {"tz": float("nan")}}, "finite number of metres"), ({"X": 0.1}, "expected a dict")):
        with pytest.raises(ValueError, match=match):
            axbycz.calibrate_axyb(A, B, hold=hold)
    with pytest.raises(ValueError, match="symmetric positive definite"):
        axbycz.calibrate_axyb(A, B, prior={"Y": (truth["Y"], np.zeros((6, 6)))})
    from axbycz.online.online_calibration import OnlineCalibration
    with pytest.raises(ValueError, match="not to an online calibration"):
        OnlineCalibration("AX=YB", hold={"X": {"tz": 0.1}})


def _scara_file(tmp_path, seed: int) -> tuple:
    """(path, truth) of a noisy SCARA eye-in-hand CSV for robot-world: A X B' = Y, B' the board in
    the camera frame (the inverse of _eye_in_hand's B, the camera in the board's frame)."""
    rng = np.random.default_rng(seed)
    A, B, truth = _eye_in_hand(rng)
    A, B = gaussian_noise(A, COV, rng), gaussian_noise(B, COV, rng)
    path = tmp_path / "scara.csv"
    rows = [",".join(repr(float(v)) for v in xyzq_from_matrix(a) + xyzq_from_matrix(np.linalg.inv(b)))
            for a, b in zip(A, B)]
    write_atomic(str(path), ",".join(pose_columns("A") + pose_columns("B")) + "\n" + "\n".join(rows) + "\n")
    return path, truth


def test_cli_hold(tmp_path, capsys):
    """robot-world --hold X.tz=METRES on a SCARA's file: calibrates, the report says it is held;
    a malformed spec exits 2."""
    from axbycz.cli import main
    path, truth = _scara_file(tmp_path, 4)
    out = tmp_path / "r.json"
    assert main(["robot-world", str(path), "--hold", f"X.tz={float(truth['X'][2, 3])!r}", "--out", str(out)]) == 0
    assert "X.tz held at" in capsys.readouterr().out
    assert main(["robot-world", str(path), "--hold", "X.tz"]) == 2
    assert "expected UNKNOWN.COMPONENT=METRES" in capsys.readouterr().err


def test_the_result_file_and_every_export_say_what_was_held(tmp_path, capsys):
    import json

    from axbycz.cli import main
    from axbycz.io.robot_exports import FORMATS
    path, _ = _scara_file(tmp_path, 5)
    out = tmp_path / "r.json"
    assert main(["robot-world", str(path), "--hold", "X.tz=0.05", "--quiet", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["held"] == {"X": {"tz": 0.05}} and d["priors"] == []
    assert abs(d["X"]["matrix"][2][3] - 0.05) < 1e-4
    for fmt in FORMATS:
        capsys.readouterr()
        assert main(["export", str(out), "--unknown", "X", "--to", fmt]) == 0
        assert "held at the user's values, not estimated: X.tz = 0.05 m" in capsys.readouterr().out, fmt
    capsys.readouterr()
    assert main(["export", str(out), "--unknown", "Y", "--to", "tf2-yaml"]) == 0
    assert "held" not in capsys.readouterr().out


def test_a_noisy_scara_is_refused_naming_the_component_to_hold(tmp_path, capsys):
    """With pose noise the arm's axes are not exactly parallel, so the exact excitation check
    passes and the determinacy test refuses: it names the one-axis arm and the hold (within
    3 noise sigmas of one axis), and the hold it names calibrates; a cell whose arm turns about
    two axes is not called one-axis."""
    from axbycz.cli import main
    from axbycz.engine.observability import one_axis_arm
    from axbycz.io.truth_files import read_truth
    data = tmp_path / "scara.csv"
    assert main(["simulate", "--arm1", "scara", "--arm2", "none", "--n", "30", "--out", str(data)]) == 0
    capsys.readouterr()
    assert main(["robot-world", str(data)]) == 3
    err = capsys.readouterr().err
    assert "rotations are all about one axis [-0.000, -0.000, +1.000] up to their noise" in err
    assert "--hold X.tz=METRES" in err
    tz = float(read_truth(str(tmp_path / "scara.truth.json"))["X"][2, 3])
    assert main(["robot-world", str(data), "--hold", f"X.tz={tz!r}", "--quiet"]) == 0
    rng = np.random.default_rng(1)
    R = np.array([gtsam.Rot3.Expmap(rng.normal(size=3) * 0.5).matrix() for _ in range(30)])
    assert one_axis_arm([("A", "flange", ("X",), R, False)], {"A": 1e-3}) is None
    Rz = np.array([gtsam.Rot3.Rz(a).compose(gtsam.Rot3.Expmap(rng.normal(size=3) * 1e-3)).matrix()
                   for a in rng.uniform(-1.5, 1.5, 30)])
    axis, frame, unknown = one_axis_arm([("A", "flange", ("X",), Rz, False)], {"A": 1e-3})
    assert abs(axis[2]) > 0.999 and (frame, unknown) == ("flange", "X")
