"""Exports: URDF (loaded by Pinocchio), ROS 2 static transform, tf2 YAML, easy_handeye, OpenCV."""
import json

import gtsam
import numpy as np
import pytest

from axbycz.cli import main
from axbycz.export import FORMATS, export_transform, parse_frames

T = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, -1.1, 2.6), np.array([0.12, -0.034, 0.5678])).matrix()
FRAMES = parse_frames("flange1=tool0,sensor=camera_link")


def test_urdf_joint_loaded_by_pinocchio_equals_the_transform():
    pin = pytest.importorskip("pinocchio")
    joint = export_transform(T, "X", "urdf", FRAMES)
    xml = f'<robot name="r"><link name="tool0"/><link name="camera_link"/>{joint}</robot>'
    model = pin.buildModelFromXML(xml)
    frame = model.frames[model.getFrameId("camera_link")]
    np.testing.assert_allclose(frame.placement.homogeneous, T, atol=1e-14)


def test_yaml_exports_parse_back():
    yaml = pytest.importorskip("yaml")
    d = yaml.safe_load(export_transform(T, "X", "tf2-yaml", FRAMES))
    assert d["header"]["frame_id"] == "tool0" and d["child_frame_id"] == "camera_link"
    tr, rot = d["transform"]["translation"], d["transform"]["rotation"]
    back = gtsam.Pose3(gtsam.Rot3.Quaternion(rot["w"], rot["x"], rot["y"], rot["z"]),
                       np.array([tr["x"], tr["y"], tr["z"]])).matrix()
    np.testing.assert_allclose(back, T, atol=1e-15)
    e = yaml.safe_load(export_transform(T, "X", "easy-handeye", FRAMES))
    assert e["eye_on_hand"] is True and e["robot_effector_frame"] == "tool0"
    assert e["tracking_base_frame"] == "camera_link" and e["transformation"]["x"] == T[0, 3]


def test_opencv_yaml_read_by_opencv():
    cv2 = pytest.importorskip("cv2")
    import os
    import tempfile
    path = os.path.join(tempfile.mkdtemp(), "x.yaml")
    with open(path, "w") as f:
        f.write(export_transform(T, "X", "opencv-yaml", FRAMES))
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("R").mat(), T[:3, :3], atol=1e-15)
    np.testing.assert_allclose(fs.getNode("t").mat().reshape(3), T[:3, 3], atol=1e-15)


def test_ros2_static_command():
    words = export_transform(T, "Y", "ros2-static").split()
    args = dict(zip(words[4::2], words[5::2]))
    assert words[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    assert args["--frame-id"] == "base1" and args["--child-frame-id"] == "base2"
    q = gtsam.Rot3.Quaternion(*(float(args[k]) for k in ("--qw", "--qx", "--qy", "--qz")))
    np.testing.assert_allclose(q.matrix(), T[:3, :3], atol=1e-15)
    assert float(args["--z"]) == T[2, 3]


def test_export_cli(tmp_path, capsys):
    data, res = tmp_path / "d.csv", tmp_path / "r.json"
    assert main(["simulate", "--n", "25", "--out", str(data)]) == 0
    assert main(["calibrate", str(data), "--quiet", "--out", str(res), "--frames", "base2=robot2_base"]) == 0
    capsys.readouterr()
    assert main(["export", str(res), "--to", "ros2-static", "--unknown", "Y"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ros2 run") and out.count("\n") == 1 and "--child-frame-id robot2_base" in out
    stored = json.loads(res.read_text())
    assert stored["frames"]["base2"] == "robot2_base"
    f = tmp_path / "y.urdf"
    assert main(["export", str(res), "--to", "urdf", "--unknown", "Y", "--out", str(f)]) == 0
    assert capsys.readouterr().out == "" and 'child link="robot2_base"' in f.read_text()
    assert main(["calibrate", str(data), "--quiet", "--frames", "elbow=x"]) == 2
    assert set(FORMATS) == {"urdf", "ros2-static", "tf2-yaml", "easy-handeye", "opencv-yaml"}
