"""Exports of a calibrated transform to the formats robots read: URDF, ROS 2, tf2, easy_handeye,
OpenCV, a MoveIt-Calibration-style launch file; and of every unknown of a result at once: a ROS 2
launch file (``ros2-launch``) publishing each as a static transform, and a xacro macro.

Each unknown is a transform ``T_parent_child`` (points of the child frame into the parent
frame, metres): X = flange1 -> sensor, Y = base1 -> base2, Z = flange2 -> tool; in robot-world
and AX=YB results (and hand-eye's default) Y = base1 -> target (:func:`frame_roles`).  Frame
names come from the result file (``frames``, set by ``axbycz calibrate --frames``) or
``DEFAULT_FRAMES``; each must be a ROS-style name (letters, digits, ``_ / . ~ -``), which a
URDF, a YAML file and a shell all read as written.  The transform is validated (finite,
orthonormal rotation with determinant +1, bottom row 0 0 0 1) before anything is written.
The URDF is a complete ``<robot>`` (the two links and the fixed joint), loadable on its own.
Numbers are written with 17 significant digits (round-trip exact).  URDF ``rpy`` is
roll-pitch-yaw about the fixed x, y, z axes (``R = Rz(yaw) Ry(pitch) Rx(roll)``, GTSAM's
``Rot3.rpy``); quaternions are (x, y, z, w) with w >= 0.
"""
from __future__ import annotations

import re

import numpy as np

__all__ = ["DEFAULT_FRAMES", "UNKNOWN_FRAMES", "FORMATS", "RESULT_FORMATS", "CAMERA_FORMAT", "frames_of", "mount_of",
           "frame_roles", "export_transform", "export_transforms",
           "parse_frames", "check_frames"]

DEFAULT_FRAMES = {"base1": "base1", "flange1": "flange1", "sensor": "sensor", "base2": "base2",
                  "flange2": "flange2", "tool": "tool", "target": "target"}
#: (parent, child) frame roles of each unknown of AXB=YCZ (and AX=XB's X)
UNKNOWN_FRAMES = {"X": ("flange1", "sensor"), "Y": ("base1", "base2"), "Z": ("flange2", "tool")}
#: problems whose Y is the base -> target transform (the target fixed in arm 1's base frame)
_TARGET_Y = ("AXB=Y", "AX=YB", "eye_in_hand")
#: a fixed camera and the target on the flange (calibration from images): X = flange1 -> target,
#: Y = base1 -> sensor
_EYE_TO_HAND = {"X": ("flange1", "target"), "Y": ("base1", "sensor")}
FORMATS = ("urdf", "ros2-static", "tf2-yaml", "easy-handeye", "opencv-yaml", "moveit-launch")
#: formats that hold every unknown of a result (one static transform / fixed joint each)
RESULT_FORMATS = ("ros2-launch", "xacro")
#: the camera's intrinsics of a calibration from images (a ROS camera_info YAML)
CAMERA_FORMAT = "camera-info"
#: a frame name every format reads as written (ROS names: letters, digits, _ / ~, plus . -)
_FRAME_NAME = re.compile(r"^[A-Za-z0-9_~/][A-Za-z0-9_~/.-]*$")


def frame_roles(unknown: str, problem: str | None = None) -> tuple:
    """(parent, child) roles of ``unknown`` ("X", "Y", "Z", or a group's "Y[label]") in a
    result of ``problem`` (None: AXB=YCZ)."""
    base = unknown.split("[", 1)[0]
    if base not in UNKNOWN_FRAMES:
        raise ValueError(f"unknown must be X, Y or Z (or a group's, e.g. Y[label]), got {unknown!r}")
    if base == "Y" and problem in _TARGET_Y:
        return ("base1", "target")
    if problem == "eye_to_hand" and base in _EYE_TO_HAND:
        return _EYE_TO_HAND[base]
    return UNKNOWN_FRAMES[base]


def check_frames(frames, where: str = "frames") -> dict:
    """The frame names ``frames`` (role -> name) merged over DEFAULT_FRAMES, each role known
    and each name one every format reads as written; ValueError naming the role otherwise."""
    if frames is None:
        return dict(DEFAULT_FRAMES)
    if not isinstance(frames, dict):
        raise ValueError(f"{where}: expected a mapping role -> frame name, got {type(frames).__name__}")
    bad = [r for r in frames if r not in DEFAULT_FRAMES]
    if bad:
        raise ValueError(f"{where}: unknown role(s) {', '.join(map(str, bad))}; roles are {', '.join(DEFAULT_FRAMES)}")
    for role, name in frames.items():
        if not isinstance(name, str) or not _FRAME_NAME.match(name):
            raise ValueError(f"{where}: the frame name of {role}, {name!r}, is not a ROS frame name (letters, "
                             f"digits, _ / ~ . -, not starting with . or -): a URDF, a YAML file or a shell "
                             f"would misread it")
    return {**DEFAULT_FRAMES, **frames}


def _f(v: float) -> str:
    return repr(float(v))            # shortest round-trip form (17 significant digits at most)


def parse_frames(text: str | None) -> dict:
    """``base1=world,flange1=tool0,...`` -> the frame names, defaults for the others."""
    out = dict(DEFAULT_FRAMES)
    for part in (text or "").split(","):
        if not part.strip():
            continue
        role, eq, name = part.partition("=")
        role = role.strip()
        if not eq or role not in DEFAULT_FRAMES or not name.strip():
            raise ValueError(f"--frames: expected ROLE=NAME with ROLE in {', '.join(DEFAULT_FRAMES)}, got {part!r}")
        out[role] = name.strip()
    return check_frames(out, "--frames")


def mount_of(data: dict) -> str | None:
    """The problem a result file's frames call for in frame_roles: "eye_to_hand" where its X is
    flange -> target (a fixed sensor, the target on the flange), else its problem."""
    x = data.get("X")
    if isinstance(x, dict) and (x.get("parent"), x.get("child")) == ("flange", "target"):
        return "eye_to_hand"
    return data.get("problem")


def frames_of(data: dict, where: str = "the result file") -> dict:
    """The frame names recorded in a result file's data (defaults where absent), checked."""
    return check_frames(data.get("frames") or {}, f"{where}: frames")


def _xyzq(T: np.ndarray) -> tuple:
    import gtsam
    q = gtsam.Rot3(T[:3, :3]).toQuaternion()
    xyzw = np.array([q.x(), q.y(), q.z(), q.w()])  # type: ignore[attr-defined]
    if xyzw[3] < 0:
        xyzw = -xyzw
    return T[:3, 3], xyzw


def export_transform(T, unknown: str, fmt: str, frames: dict | None = None, problem: str | None = None,
                     held: dict | None = None) -> str:
    """The text of transform ``T`` (4x4 or gtsam.Pose3, validated) of ``unknown`` (X, Y, Z or a
    group's Y[label]) of a ``problem`` result (frame_roles) in format ``fmt``; ``held``
    (component -> metres) the components held at the user's values instead of estimated, said
    in a comment (a ROS 2 command: a comment line before it)."""
    text = _transform_text(T, unknown, fmt, frames, problem)
    if not held:
        return text
    what = ", ".join(f"{unknown}.{c} = {v:.6g} m" for c, v in held.items())
    line = f"held at the user's values, not estimated: {what}"
    if fmt == "urdf":
        head, _, rest = text.partition("\n")
        return f"{head}\n<!-- {line} -->\n{rest}"
    if fmt == "opencv-yaml":
        head, _, rest = text.partition("---\n")
        return f"{head}---\n# {line}\n{rest}"
    if fmt == "moveit-launch":
        return _after_docstring(text, f"# {line}")
    return f"# {line}\n{text}"


def _after_docstring(text: str, line: str) -> str:
    """``line`` inserted after a launch file's leading docstring lines."""
    lines = text.split("\n")
    k = next(i for i, ln in enumerate(lines) if not ln.startswith('"""'))
    return "\n".join(lines[:k] + [line] + lines[k:])


def _transform_text(T, unknown: str, fmt: str, frames: dict | None, problem: str | None) -> str:
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    import gtsam                        # (imported here: the CLI's parser reads this module's names)

    from axbycz.engine.validation import as_pose3
    roles = frame_roles(unknown, problem)
    T = as_pose3(T, unknown).matrix()
    frames = check_frames(frames)
    parent, child = (frames[r] for r in roles)
    if parent == child:
        raise ValueError(f"{unknown}: parent and child frame are both named {parent!r}")
    t, q = _xyzq(T)
    if fmt == "urdf":
        rpy = gtsam.Rot3(T[:3, :3]).rpy()
        return (f'<?xml version="1.0"?>\n<robot name="{parent}_to_{child}">\n'
                f'  <link name="{parent}"/>\n  <link name="{child}"/>\n'
                f'  <joint name="{parent}_to_{child}" type="fixed">\n'
                f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
                f'    <origin xyz="{" ".join(_f(v) for v in t)}" rpy="{" ".join(_f(v) for v in rpy)}"/>\n'
                f'  </joint>\n</robot>\n')
    if fmt == "ros2-static":
        return ("ros2 run tf2_ros static_transform_publisher "
                f"--x {_f(t[0])} --y {_f(t[1])} --z {_f(t[2])} "
                f"--qx {_f(q[0])} --qy {_f(q[1])} --qz {_f(q[2])} --qw {_f(q[3])} "
                f"--frame-id {parent} --child-frame-id {child}\n")
    if fmt == "tf2-yaml":
        return (f"header:\n  frame_id: {parent}\nchild_frame_id: {child}\ntransform:\n"
                f"  translation: {{x: {_f(t[0])}, y: {_f(t[1])}, z: {_f(t[2])}}}\n"
                f"  rotation: {{x: {_f(q[0])}, y: {_f(q[1])}, z: {_f(q[2])}, w: {_f(q[3])}}}\n")
    if fmt == "easy-handeye":
        # easy_handeye: eye on hand = the camera on the effector (our X); eye to hand for Y, Z
        eye_on_hand = roles == UNKNOWN_FRAMES["X"]
        base = frames["base1"] if roles[0] != "flange2" else frames["base2"]
        effector = frames["flange1"] if roles[0] != "flange2" else frames["flange2"]
        # one arm (a target, not a tool on a second arm): the marker the sensor tracks is the target
        marker = frames["target"] if problem in _TARGET_Y or problem == "eye_to_hand" else frames["tool"]
        return (f"eye_on_hand: {'true' if eye_on_hand else 'false'}\n"
                f"robot_base_frame: {base}\nrobot_effector_frame: {effector}\n"
                f"tracking_base_frame: {frames['sensor']}\ntracking_marker_frame: {marker}\n"
                f"parent_frame: {parent}\nchild_frame: {child}\n"
                f"transformation: {{x: {_f(t[0])}, y: {_f(t[1])}, z: {_f(t[2])}, "
                f"qx: {_f(q[0])}, qy: {_f(q[1])}, qz: {_f(q[2])}, qw: {_f(q[3])}}}\n")
    if fmt == "moveit-launch":
        # MoveIt Calibration's header: the camera on the effector, or fixed (in the base)
        mount = ("EYE-IN-HAND" if roles[0].startswith("flange") else "EYE-TO-HAND") if roles[1] == "sensor" \
            else "TRANSFORM"
        return (f'""" Static transform publisher acquired via axbycz calibration """\n'
                f'""" {mount}: {parent} -> {child} """\n' + _launch_file([_node(unknown, t, q, parent, child)]))
    R = T[:3, :3]
    return ("%YAML:1.0\n---\n"
            f"# {parent} -> {child}: p_{parent} = R p_{child} + t (metres)\n"
            "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            f"   data: [ {', '.join(_f(v) for v in R.reshape(-1))} ]\n"
            "t: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n"
            f"   data: [ {', '.join(_f(v) for v in t)} ]\n")


def _node(unknown: str, t, q, parent: str, child: str) -> str:
    """A launch_ros Node running tf2_ros' static_transform_publisher for parent -> child."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", f"axbycz_{unknown}_{parent}_to_{child}")
    values = [("--x", t[0]), ("--y", t[1]), ("--z", t[2]), ("--qx", q[0]), ("--qy", q[1]), ("--qz", q[2]),
              ("--qw", q[3])]
    args = "".join(f'                "{k}", "{_f(v)}",\n' for k, v in values)
    return (f'        Node(\n            package="tf2_ros",\n            executable="static_transform_publisher",\n'
            f'            name="{name}",\n            output="log",\n            arguments=[\n{args}'
            f'                "--frame-id", "{parent}",\n                "--child-frame-id", "{child}",\n'
            f'            ],\n        ),\n')


def _launch_file(nodes: list) -> str:
    return ("from launch import LaunchDescription\nfrom launch_ros.actions import Node\n\n\n"
            "def generate_launch_description() -> LaunchDescription:\n    return LaunchDescription([\n"
            + "".join(nodes) + "    ])\n")


def export_transforms(transforms, fmt: str, frames: dict | None = None, problem: str | None = None) -> str:
    """Every unknown of a result in one file of ``fmt`` (RESULT_FORMATS): ``transforms`` a list of
    (unknown, 4x4 or gtsam.Pose3, held components or None).  "ros2-launch": a ROS 2 launch file
    with a static_transform_publisher node per unknown; "xacro": a macro
    ``<xacro:axbycz_calibration declare_links="true"/>`` with a fixed joint per unknown (its
    child link declared unless ``declare_links`` is false, for a description that has it).  The
    held components are said in comments."""
    if fmt not in RESULT_FORMATS:
        raise ValueError(f"format must be one of {', '.join(RESULT_FORMATS)}, got {fmt!r}")
    import gtsam

    from axbycz.engine.validation import as_pose3
    frames = check_frames(frames)
    items, held_lines = [], []
    for unknown, T, held in transforms:
        parent, child = (frames[r] for r in frame_roles(unknown, problem))
        if "[" in unknown:                  # a group's unknown (Y[left]): its own child frame
            child = f"{child}_{re.sub(r'[^A-Za-z0-9_]', '_', unknown.split('[', 1)[1].rstrip(']'))}"
        if parent == child:
            raise ValueError(f"{unknown}: parent and child frame are both named {parent!r}")
        M = as_pose3(T, unknown).matrix()
        items.append((unknown, M, parent, child))
        held_lines += [f"{unknown}.{c} = {v:.6g} m" for c, v in (held or {}).items()]
    what = [f"{u}: {p} -> {c}" for u, _, p, c in items]
    held_text = ("held at the user's values, not estimated: " + ", ".join(held_lines)) if held_lines else ""
    if fmt == "ros2-launch":
        doc = '"""Static transforms of an axbycz calibration: ' + "; ".join(what) + ".\n" + (
            f"{held_text}\n" if held_text else "") + '"""\n'
        nodes = []
        for u, M, p, c in items:
            t, q = _xyzq(M)
            nodes.append(_node(u, t, q, p, c))
        return doc + _launch_file(nodes)
    joints = []
    for u, M, p, c in items:
        rpy = gtsam.Rot3(M[:3, :3]).rpy()
        joints.append(f'    <xacro:if value="${{declare_links}}"><link name="{c}"/></xacro:if>\n'
                      f'    <joint name="{p}_to_{c}" type="fixed">\n      <parent link="{p}"/>\n'
                      f'      <child link="{c}"/>\n      <origin xyz="{" ".join(_f(v) for v in M[:3, 3])}" '
                      f'rpy="{" ".join(_f(v) for v in rpy)}"/>\n    </joint>\n')
    return ('<?xml version="1.0"?>\n<!-- axbycz calibration: ' + "; ".join(what) + " -->\n"
            + (f"<!-- {held_text} -->\n" if held_text else "")
            + '<robot xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
            '  <xacro:macro name="axbycz_calibration" params="declare_links:=true">\n'
            + "".join(joints) + "  </xacro:macro>\n</robot>\n")
