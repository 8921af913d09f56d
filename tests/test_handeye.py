"""Hand-eye (AX=XB from absolute poses) and robot-world (A X B = Y) in the file conventions:
A = base -> flange, B = the target in the sensor frame."""
import json

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.calibration import hand_eye, robot_world
from axbycz.io.pose_files import _csv_text, pose_columns, write_atomic, xyzq_from_matrix
from axbycz.engine.metrics import nees, tangent_error
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.synthetic import random_pose

CA, CB = isotropic_covariance(2e-4, 2e-4), isotropic_covariance(1e-3, 1e-3)


def _cell(n, seed, noisy=True):
    rng = np.random.default_rng(seed)
    X, T = random_pose(rng), random_pose(rng)                 # flange -> camera, base -> target
    A = np.stack([random_pose(rng) for _ in range(n)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ T              # the target in the camera: A X B = T
    if noisy:
        A, B = gaussian_noise(A, CA, rng), gaussian_noise(B, CB, rng)
    return X, T, A, B


@pytest.mark.parametrize("pairs", [None, "disjoint", "consecutive", "all"])
def test_noise_free_hand_eye_and_robot_world_are_exact(pairs):
    X, T, A, B = _cell(8, 1, noisy=False)
    r = hand_eye(A, B, cov_A=CA, cov_B=CB, pairs=pairs)
    assert np.abs(tangent_error(r.X, X)).max() < 1e-9
    assert (pairs not in (None, "disjoint")) == any("optimistic" in w for w in r.warnings)
    rw = robot_world(A, B, cov_A=CA, cov_B=CB)
    assert np.abs(tangent_error(rw.X, X)).max() < 1e-9 and np.abs(tangent_error(rw.Y, T)).max() < 1e-9


@pytest.mark.slow
def test_given_noise_propagates_honestly():
    """100 data sets: mean NEES of X (hand-eye, disjoint pairs) and of X, Y (robot-world)
    with the pose covariances propagated to the relative motions / inverted B, inside the
    family-wise 99% interval of the mean of 100 chi2_6 variables (generous: 4.6-7.6)."""
    from axbycz.engine.stats import chi2_quantile
    he, rx, ry = [], [], []
    for t in range(100):
        X, T, A, B = _cell(20, 100 + t)
        r = hand_eye(A, B, cov_A=CA, cov_B=CB, pairs="disjoint")
        he.append(nees(r.X, X, r.covariance("X")))
        rw = robot_world(A, B, cov_A=CA, cov_B=CB)
        rx.append(nees(rw.X, X, rw.covariance("X")))
        ry.append(nees(rw.Y, T, rw.covariance("Y")))
    q = 0.01 / 2 / 3
    lo, hi = chi2_quantile(q, 600) / 100, chi2_quantile(1 - q, 600) / 100
    for name, v in (("hand-eye X", he), ("robot-world X", rx), ("robot-world Y", ry)):
        assert lo <= np.mean(v) <= hi, (name, np.mean(v), lo, hi)


def test_commands_round_trip(tmp_path, capsys):
    X, T, A, B = _cell(20, 2)
    data = tmp_path / "poses.csv"
    write_atomic(str(data), _csv_text(pose_columns("A") + pose_columns("B"),
                                      [xyzq_from_matrix(a) + xyzq_from_matrix(b) for a, b in zip(A, B)]))
    out = tmp_path / "x.json"
    assert main(["hand-eye", str(data), "--out", str(out)]) == 0
    assert "X  flange -> sensor" in capsys.readouterr().out          # every pose: robot-world's X
    d = json.loads(out.read_text())
    xi = tangent_error(np.array(d["X"]["matrix"]), X)
    assert np.all(np.abs(xi) < 5 * np.sqrt(np.diag(np.array(d["X"]["covariance"]))))
    out2 = tmp_path / "xy.json"
    assert main(["robot-world", str(data), "--out", str(out2)]) == 0
    assert "Y  base -> target" in capsys.readouterr().out
    d2 = json.loads(out2.read_text())
    assert d2["method"] == "mle" and "Y" in d2 and d2["residuals"][0]["line"] == 2
    with pytest.raises(SystemExit):                                    # no C in these commands
        main(["hand-eye", str(data), "--invert", "C"])
    assert main(["robot-world", str(tmp_path / "missing.csv")]) == 2


def test_too_few_motions_is_the_same_error_as_calibrate_axxb():
    """Fewer than two motions is DegenerateDataError (CLI exit 3) in hand_eye as in calibrate_axxb."""
    import axbycz
    X, T, A, B = _cell(3, 2)
    with pytest.raises(axbycz.DegenerateDataError, match="at least 2"):
        hand_eye(A, B, pairs="disjoint")                      # 3 poses: one disjoint motion
    with pytest.raises(axbycz.DegenerateDataError, match="at least 2"):
        axbycz.calibrate_axxb(A[:1], B[:1])
    assert axbycz.hand_eye is hand_eye and callable(axbycz.load_dataset)


def test_online_covariance_by_name():
    from axbycz.online.online_calibration import OnlineCalibration
    X, T, A, B = _cell(20, 3)
    oc = OnlineCalibration("AX=YB", cov_A=CA, cov_B=CB)
    oc.add(A, np.linalg.inv(B))
    C = oc.covariance("X")
    assert C.shape == (6, 6) and np.allclose(C, C.T)
    np.testing.assert_allclose(np.degrees(np.sqrt(np.diag(C))[:3]), oc.sigmas_deg_mm("X")[0])
    with pytest.raises(KeyError, match="no unknown 'Z'"):
        oc.covariance("Z")


def test_eye_to_hand_from_poses_is_a_mount_not_an_inversion(tmp_path, capsys):
    """A fixed camera and the target on the flange, B as the camera reports it (the target in its
    frame): mount="eye_to_hand" calibrates X = flange -> target and Y = base -> camera within
    their sigmas, names them so in the result, the report and the result file; the default mount
    refuses such data naming the mount as the fix (issue 35 item 3)."""
    from axbycz.calibration import robot_world
    from axbycz.errors import ImplausibleDataError
    from axbycz.findings import in_words
    from axbycz.sim.noise import gaussian_noise, isotropic_covariance
    from axbycz.sim.protocols import eye_to_hand
    rng = np.random.default_rng(8)
    p = eye_to_hand(rng, 30)
    cA, cB = isotropic_covariance(np.radians(0.02), 2e-4), isotropic_covariance(np.radians(0.05), 5e-4)
    A, B = gaussian_noise(p.measurements["A"], cA, rng), gaussian_noise(p.measurements["B"], cB, rng)
    for r in (robot_world(A, B, mount="eye_to_hand"), hand_eye(A, B, mount="eye_to_hand")):
        assert r.frames == {"X": ("flange", "target"), "Y": ("base", "sensor")}
        for k in "XY":
            xi = tangent_error(r.estimates[k], p.truth[k])
            assert xi @ np.linalg.solve(r.covariance(k), xi) < 27.9, k        # chi2_6 at 1 - 1e-4
    with pytest.raises(ImplausibleDataError) as exc:
        robot_world(A, B)
    assert "mount='eye_to_hand'" in str(exc.value)
    assert "--mount eye_to_hand" in in_words(exc.value.args[0], "cli")
    with pytest.raises(ValueError, match="pairs=None"):
        hand_eye(A, B, mount="eye_to_hand", pairs="disjoint")
    data = tmp_path / "fixed_camera.csv"
    assert main(["simulate", "--arm2", "none", "--mount", "eye_to_hand", "--n", "30", "--out", str(data)]) == 0
    capsys.readouterr()
    out = tmp_path / "fc.json"
    assert main(["hand-eye", str(data), "--mount", "eye_to_hand", "--truth", str(tmp_path / "fixed_camera.truth.json"),
                 "--out", str(out)]) == 0
    report = capsys.readouterr().out
    assert "X  flange -> target" in report and "Y  base -> sensor" in report
    d = json.loads(out.read_text())
    assert (d["X"]["parent"], d["X"]["child"], d["Y"]["parent"], d["Y"]["child"]) == ("flange", "target", "base",
                                                                                      "sensor")


def test_the_exports_of_an_eye_to_hand_result_name_its_frames(tmp_path, capsys):
    data, res = tmp_path / "fc.csv", tmp_path / "fc.json"
    assert main(["simulate", "--arm2", "none", "--mount", "eye_to_hand", "--n", "25", "--out", str(data)]) == 0
    assert main(["hand-eye", str(data), "--mount", "eye_to_hand", "--out", str(res), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["export", str(res), "--to", "easy-handeye", "--unknown", "X"]) == 0
    text = capsys.readouterr().out
    assert "eye_on_hand: false" in text and "tracking_marker_frame: target" in text
    assert "parent_frame: flange1" in text and "child_frame: target" in text
    assert main(["export", str(res), "--to", "ros2-static", "--unknown", "Y"]) == 0
    assert "--frame-id base1 --child-frame-id sensor" in capsys.readouterr().out
