"""Exports of a calibrated transform to the formats robots read: URDF, ROS 2, tf2, easy_handeye,
OpenCV.

Each unknown is a transform ``T_parent_child`` (points of the child frame into the parent
frame, metres): X = flange1 -> sensor, Y = base1 -> base2, Z = flange2 -> tool.  Frame names
come from the result file (``frames``, set by ``axbycz calibrate --frames``) or ``DEFAULT_FRAMES``.
Numbers are written with 17 significant digits (round-trip exact).  URDF ``rpy`` is
roll-pitch-yaw about the fixed x, y, z axes (``R = Rz(yaw) Ry(pitch) Rx(roll)``, GTSAM's
``Rot3.rpy``); quaternions are (x, y, z, w) with w >= 0.
"""
from __future__ import annotations

import gtsam
import numpy as np

__all__ = ["DEFAULT_FRAMES", "UNKNOWN_FRAMES", "FORMATS", "frames_of", "export_transform", "parse_frames"]

DEFAULT_FRAMES = {"base1": "base1", "flange1": "flange1", "sensor": "sensor", "base2": "base2",
                  "flange2": "flange2", "tool": "tool"}
#: (parent, child) frame roles of each unknown
UNKNOWN_FRAMES = {"X": ("flange1", "sensor"), "Y": ("base1", "base2"), "Z": ("flange2", "tool")}
FORMATS = ("urdf", "ros2-static", "tf2-yaml", "easy-handeye", "opencv-yaml")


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
    return out


def frames_of(data: dict) -> dict:
    """The frame names recorded in a result file's data (defaults where absent)."""
    return {**DEFAULT_FRAMES, **(data.get("frames") or {})}


def _xyzq(T: np.ndarray) -> tuple:
    q = gtsam.Rot3(T[:3, :3]).toQuaternion()
    xyzw = np.array([q.x(), q.y(), q.z(), q.w()])  # type: ignore[attr-defined]
    if xyzw[3] < 0:
        xyzw = -xyzw
    return T[:3, 3], xyzw


def export_transform(T, unknown: str, fmt: str, frames: dict | None = None) -> str:
    """The text of transform ``T`` (4x4 or gtsam.Pose3) of ``unknown`` in format ``fmt``."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if unknown not in UNKNOWN_FRAMES:
        raise ValueError(f"unknown must be one of X, Y, Z, got {unknown!r}")
    T = T.matrix() if isinstance(T, gtsam.Pose3) else np.asarray(T, dtype=float)
    frames = {**DEFAULT_FRAMES, **(frames or {})}
    parent, child = (frames[r] for r in UNKNOWN_FRAMES[unknown])
    t, q = _xyzq(T)
    if fmt == "urdf":
        rpy = gtsam.Rot3(T[:3, :3]).rpy()
        return (f'<joint name="{parent}_to_{child}" type="fixed">\n'
                f'  <parent link="{parent}"/>\n  <child link="{child}"/>\n'
                f'  <origin xyz="{" ".join(_f(v) for v in t)}" rpy="{" ".join(_f(v) for v in rpy)}"/>\n'
                f'</joint>\n')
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
        eye_on_hand = unknown == "X"
        base = frames["base1"] if unknown != "Z" else frames["base2"]
        effector = frames["flange1"] if unknown != "Z" else frames["flange2"]
        return (f"eye_on_hand: {'true' if eye_on_hand else 'false'}\n"
                f"robot_base_frame: {base}\nrobot_effector_frame: {effector}\n"
                f"tracking_base_frame: {frames['sensor']}\ntracking_marker_frame: {frames['tool']}\n"
                f"parent_frame: {parent}\nchild_frame: {child}\n"
                f"transformation: {{x: {_f(t[0])}, y: {_f(t[1])}, z: {_f(t[2])}, "
                f"qx: {_f(q[0])}, qy: {_f(q[1])}, qz: {_f(q[2])}, qw: {_f(q[3])}}}\n")
    R = T[:3, :3]
    return ("%YAML:1.0\n---\n"
            f"# {parent} -> {child}: p_{parent} = R p_{child} + t (metres)\n"
            "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            f"   data: [ {', '.join(_f(v) for v in R.reshape(-1))} ]\n"
            "t: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n"
            f"   data: [ {', '.join(_f(v) for v in t)} ]\n")
