"""Exports: URDF (loaded by Pinocchio), ROS 2 static transform, tf2 YAML, easy_handeye, OpenCV."""
import json

import gtsam
import numpy as np
import pytest

from axbycz.cli import main
from axbycz.io.robot_exports import FORMATS, export_transform, parse_frames

T = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, -1.1, 2.6), np.array([0.12, -0.034, 0.5678])).matrix()
FRAMES = parse_frames("flange1=tool0,sensor=camera_link")


def test_urdf_loaded_by_pinocchio_on_its_own_equals_the_transform():
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(export_transform(T, "X", "urdf", FRAMES))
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
    assert set(FORMATS) == {"urdf", "ros2-static", "tf2-yaml", "easy-handeye", "opencv-yaml", "moveit-launch"}


def _result(tmp_path, edit):
    data, res = tmp_path / "d.csv", tmp_path / "r.json"
    assert main(["simulate", "--n", "20", "--out", str(data)]) == 0
    assert main(["calibrate", str(data), "--quiet", "--out", str(res), "--noise", "medium"]) == 0
    d = json.loads(res.read_text())
    edit(d)
    res.write_text(json.dumps(d))
    return res


def _set(entry, i, j, v):
    entry["matrix"][i][j] = v


@pytest.mark.parametrize("edit, message", [
    (lambda d: _set(d["X"], 0, 0, d["X"]["matrix"][0][0] * 1.1), "X: rotation is not orthonormal"),
    (lambda d: _set(d["X"], 1, 2, float("nan")), "X: non-finite entry at row 1, column 2"),
    (lambda d: _set(d["X"], 3, 0, 0.5), "X: bottom row must be"),
    (lambda d: d["X"].update(matrix=[r[:3] for r in d["X"]["matrix"][:3]]), r"X: expected shape \(4, 4\)"),
    (lambda d: d["X"].update(matrix=[[-v if j == 0 and i < 3 else v for j, v in enumerate(r)]
                                     for i, r in enumerate(d["X"]["matrix"])]), "determinant -1"),
    (lambda d: d["X"].update(translation_m=[0.1, 0.2, 0.3]), "translation_m .* disagrees with its matrix"),
    (lambda d: d.update(frames=["a", "b"]), "frames: expected a mapping"),
    (lambda d: d.update(frames={"camera": "cam"}), "unknown role"),
    (lambda d: d.update(frames={"sensor": 'cam">x'}), "not a ROS frame name"),
    (lambda d: d.update(X2=d.pop("X")), "no unknown X"),
], ids=["not-orthonormal", "nan", "bottom-row", "3x3", "reflection", "edited-translation", "frames-list",
        "unknown-role", "unsafe-name", "renamed"])
def test_export_refuses_what_it_cannot_write_faithfully(tmp_path, capsys, edit, message):
    import re
    res = _result(tmp_path, edit)
    out = tmp_path / "x.urdf"
    capsys.readouterr()
    assert main(["export", str(res), "--to", "urdf", "--out", str(out)]) == 2
    assert re.search(message, capsys.readouterr().err) and not out.exists()


def test_truncated_results_and_unsafe_frame_options_are_named(tmp_path, capsys):
    res = _result(tmp_path, lambda d: None)
    cut = tmp_path / "cut.json"
    cut.write_text(res.read_text()[:400])
    assert main(["export", str(cut), "--to", "urdf"]) == 2
    assert "cut.json: line" in capsys.readouterr().err
    assert main(["export", str(res), "--to", "ros2-static", "--frames", "sensor=cam;rm -rf x"]) == 2
    assert "not a ROS frame name" in capsys.readouterr().err


def test_a_truncated_yaml_result_is_named(tmp_path, capsys):
    pytest.importorskip("yaml")                  # the optional extra 'yaml'
    bad = tmp_path / "bad.yaml"
    bad.write_text("X: [1, 2\nmethod: mle\n")
    assert main(["export", str(bad), "--to", "urdf"]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml: line" in err and "not valid YAML" in err


def test_robot_world_y_is_exported_as_base_to_target(tmp_path, capsys):
    from axbycz.calibration import robot_world
    from axbycz.io.result_files import result_to_dict, save_result
    from axbycz.sim.protocols import eye_in_hand
    p = eye_in_hand(np.random.default_rng(3), 12)
    res = tmp_path / "rw.json"
    save_result(str(res), result_to_dict(robot_world(p.measurements["A"], p.measurements["B"],
                                                     cov_A=np.eye(6) * 1e-8, cov_B=np.eye(6) * 1e-8)))
    capsys.readouterr()
    assert main(["export", str(res), "--to", "ros2-static", "--unknown", "Y", "--frames", "target=board"]) == 0
    out = capsys.readouterr().out
    assert "--frame-id base1 --child-frame-id board" in out


def _launched(text: str) -> list:
    """The Nodes a ROS 2 launch file builds, run with stand-ins for launch / launch_ros (the
    file is executed as ROS would import it): a list of their keyword arguments."""
    import sys
    import types
    nodes: list = []
    launch, actions = types.ModuleType("launch"), types.ModuleType("launch_ros.actions")
    launch.LaunchDescription = lambda items: list(items)
    actions.Node = lambda **kw: nodes.append(kw) or kw
    saved = {k: sys.modules.get(k) for k in ("launch", "launch_ros", "launch_ros.actions")}
    sys.modules.update({"launch": launch, "launch_ros": types.ModuleType("launch_ros"), "launch_ros.actions": actions})
    try:
        space: dict = {}
        exec(compile(text, "calibration.launch.py", "exec"), space)
        assert len(space["generate_launch_description"]()) == len(nodes)
    finally:
        for k, v in saved.items():
            sys.modules.pop(k) if v is None else sys.modules.__setitem__(k, v)
    return nodes


def _node_transform(node: dict) -> tuple:
    a = node["arguments"]
    kv = dict(zip(a[::2], a[1::2]))
    q = gtsam.Rot3.Quaternion(*(float(kv[k]) for k in ("--qw", "--qx", "--qy", "--qz")))
    return kv["--frame-id"], kv["--child-frame-id"], gtsam.Pose3(q, np.array([float(kv[k]) for k in
                                                                               ("--x", "--y", "--z")])).matrix()


def test_ros2_launch_publishes_every_unknown_with_the_frames_given(tmp_path, capsys):
    """Issue 35 item 7: a launch.py with a static transform per unknown, the frames from
    --frames, the result's transforms exactly; a MoveIt-Calibration-style file for one."""
    data, res = tmp_path / "d.csv", tmp_path / "r.json"
    assert main(["simulate", "--n", "20", "--out", str(data)]) == 0
    assert main(["calibrate", str(data), "--quiet", "--out", str(res), "--frames", "sensor=camera_link"]) == 0
    stored = json.loads(res.read_text())
    capsys.readouterr()
    assert main(["export", str(res), "--to", "ros2-launch", "--frames", "flange2=tool0"]) == 0
    nodes = _launched(capsys.readouterr().out)
    got = {(p, c): M for p, c, M in map(_node_transform, nodes)}
    assert set(got) == {("flange1", "camera_link"), ("base1", "base2"), ("tool0", "tool")}
    for k, key in (("X", ("flange1", "camera_link")), ("Y", ("base1", "base2")), ("Z", ("tool0", "tool"))):
        np.testing.assert_allclose(got[key], stored[k]["matrix"], atol=1e-14)
    assert all(n["package"] == "tf2_ros" and n["executable"] == "static_transform_publisher" for n in nodes)
    assert len({n["name"] for n in nodes}) == 3
    assert main(["export", str(res), "--to", "moveit-launch", "--unknown", "X"]) == 0
    text = capsys.readouterr().out
    assert '""" EYE-IN-HAND: flange1 -> camera_link """' in text
    (node,) = _launched(text)
    np.testing.assert_allclose(_node_transform(node)[2], stored["X"]["matrix"], atol=1e-14)


def test_xacro_macro_holds_every_unknown(tmp_path, capsys):
    import xml.etree.ElementTree as ET
    from axbycz.io.robot_exports import export_transforms
    text = export_transforms([("X", T, {"tz": 0.5678}), ("Y", np.eye(4), None)], "xacro", FRAMES, "AX=YB")
    assert "held at the user's values, not estimated: X.tz = 0.5678 m" in text
    root = ET.fromstring(text)
    ns = {"xacro": "http://www.ros.org/wiki/xacro"}
    macro = root.find("xacro:macro", ns)
    assert macro.get("name") == "axbycz_calibration" and macro.get("params") == "declare_links:=true"
    joints = {j.find("child").get("link"): j for j in macro.findall("joint")}
    assert set(joints) == {"camera_link", "target"} and joints["target"].find("parent").get("link") == "base1"
    o = joints["camera_link"].find("origin")
    r, p, y = (float(v) for v in o.get("rpy").split())
    back = gtsam.Pose3(gtsam.Rot3.RzRyRx(r, p, y), np.array([float(v) for v in o.get("xyz").split()])).matrix()
    np.testing.assert_allclose(back, T, atol=1e-14)
    assert len(macro.findall("xacro:if", ns)) == 2
    with pytest.raises(ValueError, match="format must be one of"):
        export_transforms([("X", T, None)], "urdf")


def test_frames_reach_the_report_the_result_file_and_the_page(tmp_path, capsys):
    """Issue 35 items 3-4: --frames names shown beside the roles in the report, written as
    parent_frame / child_frame in the result and on the HTML page; the statistics under
    "Details:" only with --details."""
    from axbycz.io.samples import sample_path
    out, page = tmp_path / "x.json", tmp_path / "x.html"
    assert main(["hand-eye", sample_path("eye_in_hand"), "--frames", "flange1=tool0,sensor=camera_link",
                 "--out", str(out), "--report", str(page)]) == 0
    text = capsys.readouterr().out
    assert "X  flange -> sensor  (tool0 -> camera_link)" in text and "Y  base -> target\n" in text
    assert "Details:" not in text and "noise model adequacy" not in text and "(the statistics: --details)" in text
    d = json.loads(out.read_text())
    assert (d["X"]["parent"], d["X"]["child"], d["X"]["parent_frame"], d["X"]["child_frame"]) == \
        ("flange", "sensor", "tool0", "camera_link")
    assert "tool0 &rarr; camera_link" in page.read_text()
    assert main(["hand-eye", sample_path("eye_in_hand"), "--details"]) == 0
    detailed = capsys.readouterr().out
    assert detailed.index("Details:") > detailed.index("Residuals per measurement:")
    assert "noise model adequacy" in detailed and "outlier threshold" in detailed


def test_whole_result_exports_of_groups_and_mounts_stay_valid():
    """Review: a group's unknowns get their own child frame (no two joints or static transforms
    with one child); MoveIt's header says eye-to-hand only for a fixed camera, and names any
    other transform as such."""
    import xml.etree.ElementTree as ET
    from axbycz.io.robot_exports import export_transforms
    text = export_transforms([("X", T, None), ("Y[left]", T, None), ("Y[right]", np.eye(4), None)], "xacro")
    joints = ET.fromstring(text).find("{http://www.ros.org/wiki/xacro}macro").findall("joint")
    children = [j.find("child").get("link") for j in joints]
    assert children == ["sensor", "base2_left", "base2_right"] and len({j.get("name") for j in joints}) == 3
    nodes = _launched(export_transforms([("Y[left]", T, None), ("Y[right]", T, None)], "ros2-launch"))
    assert len({n["arguments"][-1] for n in nodes}) == 2
    assert '""" EYE-TO-HAND: base1 -> sensor """' in export_transform(T, "Y", "moveit-launch", problem="eye_to_hand")
    assert '""" TRANSFORM: flange1 -> target """' in export_transform(T, "X", "moveit-launch", problem="eye_to_hand")
