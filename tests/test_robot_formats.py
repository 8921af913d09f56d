"""Robot controllers' file conventions (units, rotation vectors, Euler angles, quaternion order)
and the OpenCV-named front end."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from axbycz.cli import main
from axbycz.compat.opencv import calibrate_hand_eye, calibrate_robot_world_hand_eye
from axbycz.io.pose_files import PoseFormat, load_dataset, write_pose_csv
from axbycz.engine.metrics import tangent_error
from axbycz.sim.synthetic import random_pose, random_problem


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(x)) for x in r) for r in rows) + "\n")


@pytest.mark.parametrize("fmt, cols", [
    (PoseFormat("mm", "rotvec"), lambda T: list(1e3 * T[:3, 3]) + list(Rotation.from_matrix(T[:3, :3]).as_rotvec())),
    (PoseFormat("m", "euler:ZYX:deg"), lambda T: list(T[:3, 3]) + list(Rotation.from_matrix(T[:3, :3]).as_euler("ZYX", degrees=True))),
    (PoseFormat("mm", "quat", "wxyz"), lambda T: list(1e3 * T[:3, 3]) + list(np.roll(Rotation.from_matrix(T[:3, :3]).as_quat(), 1))),
    (PoseFormat("m", "euler:xyz"), lambda T: list(T[:3, 3]) + list(Rotation.from_matrix(T[:3, :3]).as_euler("xyz"))),
], ids=["ur_mm_rotvec", "kuka_zyx_deg", "abb_mm_wxyz", "extrinsic_xyz_rad"])
def test_robot_formats_read_the_same_poses(tmp_path, fmt, cols):
    p = random_problem(6, np.random.default_rng(1)).measurements
    header = [c for n in "ABC" for c in fmt.columns(n)]
    rows = [cols(a) + cols(b) + cols(c) for a, b, c in zip(p["A"], p["B"], p["C"])]
    path = tmp_path / "robot.csv"
    _write(path, header, rows)
    ds = load_dataset(str(path), fmt=fmt)
    for k in "ABC":
        np.testing.assert_allclose(ds.poses[k], p[k], atol=1e-12)


def test_cli_units_and_rotation_options(tmp_path, capsys):
    p = random_problem(25, np.random.default_rng(2)).measurements
    plain, ur = tmp_path / "plain.csv", tmp_path / "ur.csv"
    write_pose_csv(str(plain), p["A"], p["B"], p["C"])
    fmt = PoseFormat("mm", "rotvec")
    _write(ur, [c for n in "ABC" for c in fmt.columns(n)],
           [[v for T in (a, b, c) for v in list(1e3 * T[:3, 3]) + list(Rotation.from_matrix(T[:3, :3]).as_rotvec())]
            for a, b, c in zip(p["A"], p["B"], p["C"])])
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["calibrate", str(plain), "--quiet", "--out", str(a), "--noise", "medium"]) == 0
    assert main(["calibrate", str(ur), "--quiet", "--out", str(b), "--noise", "medium",
                 "--units", "mm", "--rotation", "rotvec"]) == 0
    import json
    np.testing.assert_allclose(json.loads(b.read_text())["Y"]["matrix"], json.loads(a.read_text())["Y"]["matrix"],
                               atol=1e-8)
    assert main(["calibrate", str(ur), "--rotation", "euler:ZZZ"]) == 2
    assert "euler:SEQ" in capsys.readouterr().err


def _hand_eye_data(n, seed):
    rng = np.random.default_rng(seed)
    X, T = random_pose(rng), random_pose(rng)                  # gripper -> cam, base -> target
    A = np.stack([random_pose(rng) for _ in range(n)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ T
    return X, T, A, B


def test_opencv_front_end_matches_the_truth_and_opencv():
    cv2 = pytest.importorskip("cv2")
    X, T, A, B = _hand_eye_data(12, 3)
    R, t, cov, r = calibrate_hand_eye(A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3],
                                      cov_gripper=np.eye(6) * 1e-8, cov_target=np.eye(6) * 1e-8)
    np.testing.assert_allclose(R, X[:3, :3], atol=1e-9)
    np.testing.assert_allclose(t.ravel(), X[:3, 3], atol=1e-9)
    Rc, tc = cv2.calibrateHandEye(list(A[:, :3, :3]), list(A[:, :3, 3]), list(B[:, :3, :3]), list(B[:, :3, 3]))
    np.testing.assert_allclose(Rc, R, atol=1e-6)
    assert cov.shape == (6, 6)
    Ai = np.linalg.inv(A)
    Rbw, tbw, Rgc, tgc, _ = calibrate_robot_world_hand_eye(B[:, :3, :3], B[:, :3, 3], Ai[:, :3, :3], Ai[:, :3, 3],
                                                           cov_gripper=np.eye(6) * 1e-8, cov_target=np.eye(6) * 1e-8)
    Rbw_cv, tbw_cv, Rgc_cv, tgc_cv = cv2.calibrateRobotWorldHandEye(
        list(B[:, :3, :3]), [t.reshape(3, 1) for t in B[:, :3, 3]], list(Ai[:, :3, :3]),
        [t.reshape(3, 1) for t in Ai[:, :3, 3]])
    np.testing.assert_allclose(Rbw, Rbw_cv, atol=1e-6)
    np.testing.assert_allclose(Rgc, Rgc_cv, atol=1e-6)
    np.testing.assert_allclose(tgc.ravel(), tgc_cv.ravel(), atol=1e-6)
    assert np.abs(tangent_error(np.linalg.inv(np.block([[Rbw, tbw], [np.zeros((1, 3)), np.ones((1, 1))]])), T)).max() < 1e-9


@pytest.mark.parametrize("written, read", [("euler:ZYX:deg", "euler:ZYX"), ("rotvec:deg", "rotvec")])
def test_degrees_read_as_radians_are_refused_with_the_fix(tmp_path, written, read):
    """Angles read as radians beyond 2 pi cannot be radians: refused, the message naming the
    pose, the columns and the format that reads them (which then reads the true poses)."""
    from axbycz.io.pose_files import DataFormatError
    p = random_problem(12, np.random.default_rng(3)).measurements
    deg = PoseFormat("m", written)

    def angles(T):
        R = Rotation.from_matrix(T[:3, :3])
        return list(R.as_euler("ZYX", degrees=True) if written.startswith("euler") else R.as_rotvec(degrees=True))
    path = tmp_path / "deg.csv"
    _write(path, [c for n in "ABC" for c in deg.columns(n)],
           [[v for T in (a, b, c) for v in list(T[:3, 3]) + angles(T)] for a, b, c in zip(p["A"], p["B"], p["C"])])
    with pytest.raises(DataFormatError, match=r"look like degrees.*" + written.replace(":", ":")) as exc:
        load_dataset(str(path), fmt=PoseFormat("m", read))
    assert "A's angles" in str(exc.value) and "beyond 2 pi" in str(exc.value)
    ds = load_dataset(str(path), fmt=deg)
    for k in "ABC":
        np.testing.assert_allclose(ds.poses[k], p[k], atol=1e-12)
    assert not ds.warnings
    # radians read as degrees: every angle within +-pi, a warning naming the radian format
    rad = tmp_path / "rad.csv"
    _write(rad, [c for n in "ABC" for c in deg.columns(n)],
           [[v for T in (a, b, c) for v in list(T[:3, 3]) + [x * np.pi / 180 for x in angles(T)]]
            for a, b, c in zip(p["A"], p["B"], p["C"])])
    ds = load_dataset(str(rad), fmt=deg)
    assert len(ds.warnings) == 3 and all("look like radians" in w and read in w for w in ds.warnings), ds.warnings


def test_rotvec_in_degrees_is_read():
    T = random_pose(np.random.default_rng(4))
    v = list(T[:3, 3]) + list(Rotation.from_matrix(T[:3, :3]).as_rotvec(degrees=True))
    np.testing.assert_allclose(PoseFormat("m", "rotvec:deg").matrix(v, "x", [], "A"), T, atol=1e-12)
    with pytest.raises(ValueError, match="rotvec or rotvec:deg"):
        PoseFormat("m", "rotvec:rad")


@pytest.mark.slow
@pytest.mark.parametrize("written, read", [("ZYX", "XYZ"), ("zyx", "ZYX")])
def test_a_wrong_euler_sequence_is_named_and_the_named_one_calibrates(tmp_path, capsys, written, read):
    """Euler angles written in one sequence and read in another: refused as implausible (exit
    5), the message naming the sequence that fits; with it the file calibrates."""
    from axbycz.sim.noise import gaussian_noise, isotropic_covariance
    rng = np.random.default_rng(6)
    p = random_problem(30, rng).measurements
    p = {k: gaussian_noise(v, isotropic_covariance(np.radians(0.02), 1e-4), rng) for k, v in p.items()}
    fmt = PoseFormat("m", f"euler:{written}:deg")
    path = tmp_path / "kuka.csv"
    _write(path, [c for n in "ABC" for c in fmt.columns(n)],
           [[v for T in (a, b, c) for v in list(T[:3, 3]) + list(Rotation.from_matrix(T[:3, :3]).as_euler(written, degrees=True))]
            for a, b, c in zip(p["A"], p["B"], p["C"])])
    assert main(["calibrate", str(path), "--rotation", f"euler:{read}:deg"]) == 5
    err = capsys.readouterr().err
    assert f"The angles fit as Euler sequence '{written}'" in err and f"--rotation euler:{written}:deg" in err, err
    assert main(["calibrate", str(path), "--rotation", f"euler:{written}:deg", "--quiet"]) == 0
