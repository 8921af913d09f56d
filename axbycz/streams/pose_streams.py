"""Timestamped pose streams: reading them, synchronizing them on the sensor clock, time offsets.

A stream is a sequence of stamped poses ``T_a_b`` (metres, seconds) of one measured pose (A, B
or C).  The sensor stream B is the reference clock: every other stream is interpolated at the
sensor's stamps on SE(3) along the geodesic between its two neighbouring samples
(``T0 Exp(alpha Log(T0^-1 T1))``, GTSAM's Expmap/Logmap), never across a gap longer than
``max_gap_periods`` of that stream's median period; sensor samples that cannot be matched are
dropped and counted.

Convention: ``time_offset_s[S]`` is what is added to stream S's own stamps to put them on the
sensor clock (``t_sensor = t_S + offset``).  :func:`correlation_offset` initializes it by
cross-correlating angular speeds (as ethz-asl's hand_eye_calibration does);
:func:`axbycz.calibrate_streams` refines it jointly with the unknowns through the
interpolated pose's velocity (``dA/d offset = -A v``, v the body velocity of the geodesic).

Readers: TUM trajectory files (``timestamp tx ty tz qx qy qz qw``, spaces, ``#`` comments),
CSV files with a ``t``/``timestamp``/``time`` column and the pose columns ``x,y,z,qx,qy,qz,qw``
(also ``tx..``, ``p_x..``, ``q_x..``), and ROS 1 / ROS 2 bags through the ``rosbags`` library
(geometry_msgs PoseStamped or TransformStamped, or tf2_msgs TFMessage filtered by child frame;
no ROS installation).  Errors name the file and the line (or the message index).
"""
from __future__ import annotations

import dataclasses

import math
import os
import re
from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.io.csv_dialect import csv_rows
from axbycz.io.pose_files import DataFormatError, PoseFormat

__all__ = ["Stream", "read_tum", "read_stamped_csv", "read_bag", "read_stream", "Synchronized",
           "synchronize", "interpolate", "correlation_offset", "wide_correlation_offset", "overlap_seconds",
           "MAX_GAP_PERIODS"]

#: Interpolation never bridges a gap longer than this many periods (median) of the stream.
MAX_GAP_PERIODS = 3.0
#: A note lists at most this many places (then a count).
MAX_LISTED = 20
#: The column order of a CSV without a header (ethz-asl's hand_eye_calibration, TUM).
HEADERLESS_ORDER = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass
class Stream:
    """Stamped poses of one measured pose: ``stamps`` (M,) seconds, strictly increasing,
    ``poses`` (M, 4, 4); ``source``: file (and topic); ``lines``: file line of each sample."""

    stamps: np.ndarray
    poses: np.ndarray
    source: str = ""
    lines: np.ndarray | None = None
    #: what reading the stream decided (duplicate stamps dropped, the column order assumed)
    notes: list = field(default_factory=list)

    def __post_init__(self):
        self.stamps = np.asarray(self.stamps, dtype=float)
        self.poses = np.asarray(self.poses, dtype=float)
        where = lambda i: (f"{self.source}: line {int(self.lines[i])}" if self.lines is not None
                           else f"{self.source or 'stream'}: sample {i}")
        if self.stamps.ndim != 1 or self.poses.shape != (len(self.stamps), 4, 4):
            raise DataFormatError(f"{self.source or 'stream'}: expected (M,) stamps and (M, 4, 4) poses, got "
                                  f"{self.stamps.shape} and {self.poses.shape}")
        if len(self.stamps) < 2:
            raise DataFormatError(f"{self.source or 'stream'}: {len(self.stamps)} sample(s), at least 2 needed")
        bad = np.flatnonzero(~np.isfinite(self.stamps))
        if len(bad):
            raise DataFormatError(f"{where(bad[0])}: non-finite time stamp")
        d = np.diff(self.stamps) if self.stamps.ndim == 1 else np.zeros(0)
        if np.any(d == 0):
            # real logs repeat a stamp now and then (a driver re-publishing): keep the first
            # sample of each stamp, say which were dropped
            dup = np.flatnonzero(d == 0) + 1
            places = [where(int(i)).split(": ", 1)[-1] if self.source else f"sample {int(i)}" for i in dup]
            shown = ", ".join(places[:MAX_LISTED]) + (f" and {len(places) - MAX_LISTED} more"
                                                      if len(places) > MAX_LISTED else "")
            self.notes.append(f"{self.source or 'stream'}: {len(dup)} duplicate time stamp(s) dropped, "
                              f"the first sample of each stamp kept ({shown})")
            keep = np.ones(len(self.stamps), dtype=bool)
            keep[dup] = False
            self.stamps, self.poses = self.stamps[keep], self.poses[keep]
            if self.lines is not None:
                self.lines = np.asarray(self.lines)[keep]
            d = np.diff(self.stamps)
            if len(self.stamps) < 2:
                raise DataFormatError(f"{self.source or 'stream'}: {len(self.stamps)} sample(s) after dropping "
                                      f"duplicate stamps, at least 2 needed")
        if np.any(d < 0):
            i = int(np.flatnonzero(d < 0)[0]) + 1
            raise DataFormatError(f"{where(i)}: time stamps not increasing ({self.stamps[i]!r} after "
                                  f"{self.stamps[i - 1]!r}); sort the file by time")

    @property
    def period(self) -> float:
        """Median sampling period (s)."""
        return float(np.median(np.diff(self.stamps)))


def _pose_of(v, where: str) -> np.ndarray:
    """4x4 pose of (x, y, z, qx, qy, qz, qw): the quaternion check and normalization of the pose
    files (axbycz.io.pose_files.PoseFormat; a stream keeps no warnings of its own)."""
    if not all(math.isfinite(x) for x in v):
        raise DataFormatError(f"{where}: non-finite value")
    return PoseFormat().matrix(list(v), where, [], "pose")


def read_tum(path: str) -> Stream:
    """A TUM trajectory file: ``timestamp tx ty tz qx qy qz qw`` per line (spaces or tabs),
    ``#`` comments and blank lines ignored."""
    samples: tuple = ([], [], [])
    try:
        with open(path) as f:
            for k, line in enumerate(f, start=1):
                text = line.split("#", 1)[0].strip()
                if not text:
                    continue
                cells = text.replace(",", " ").split()
                if len(cells) != 8:
                    raise DataFormatError(f"{path}: line {k}: expected 8 numbers (timestamp tx ty tz qx qy qz qw), "
                                          f"got {len(cells)}")
                try:
                    v = [float(c) for c in cells]
                except ValueError:
                    raise DataFormatError(f"{path}: line {k}: not a number in {text!r}") from None
                _append(samples, v, f"{path}: line {k}", k)
    except UnicodeDecodeError:
        raise DataFormatError(f"{path}: not a text file") from None
    if not samples[0]:
        raise DataFormatError(f"{path}: no samples (expected lines 'timestamp tx ty tz qx qy qz qw')")
    return _stream(samples, path)


def _append(samples: tuple, v: list, where: str, line: int) -> None:
    """Check one sample (stamp, x, y, z, qx, qy, qz, qw) and append it to (stamps, poses, lines)."""
    if not all(math.isfinite(x) for x in v):
        raise DataFormatError(f"{where}: non-finite value")
    samples[0].append(v[0])
    samples[1].append(_pose_of(v[1:], where))
    samples[2].append(line)


def _stream(samples: tuple, path: str) -> Stream:
    stamps, poses, lines = samples
    return Stream(np.array(stamps), np.array(poses), path, np.array(lines))


_TIME = ("t", "timestamp", "time", "stamp")
_POSE_NAMES = [("x", "y", "z", "qx", "qy", "qz", "qw"), ("tx", "ty", "tz", "qx", "qy", "qz", "qw"),
               ("p_x", "p_y", "p_z", "q_x", "q_y", "q_z", "q_w"), ("x", "y", "z", "q_x", "q_y", "q_z", "q_w")]


def _numeric(row) -> bool:
    try:
        [float(c) for c in row]
    except ValueError:
        return False
    return True


def read_stamped_csv(path: str) -> Stream:
    """A CSV with a header: a time column (``t``, ``timestamp``, ``time`` or ``stamp``, seconds)
    and the pose columns ``x,y,z,qx,qy,qz,qw`` (or ``tx,ty,tz``, ``p_x..``, ``q_x..``); or
    without a header, eight numbers a line in the order ``t, x, y, z, qx, qy, qz, qw`` (the
    format of ethz-asl's hand_eye_calibration; the stream's notes say it was assumed).
    Errors and notes give the file's own line numbers (blank lines counted)."""
    rows, notes = csv_rows(path)          # encoding, delimiter and decimal mark
    if rows and len(rows[0][1]) == len(HEADERLESS_ORDER) and _numeric(rows[0][1]):
        header, body = list(HEADERLESS_ORDER), rows
        notes.append(f"{path}: no header; columns read as {', '.join(HEADERLESS_ORDER)} "
                     f"(seconds, metres, Hamilton quaternion scalar last)")
    elif len(rows) >= 2:
        header, body = [re.sub(r"\s+", "", h).lower().lstrip("#") for h in rows[0][1]], rows[1:]
    else:
        raise DataFormatError(f"{path}: expected a header row and samples (or, without a header, lines "
                              f"{', '.join(HEADERLESS_ORDER)})")
    index = {h: i for i, h in enumerate(header)}
    tcol = next((index[t] for t in _TIME if t in index), None)
    if tcol is None:
        raise DataFormatError(f"{path}: no time column (one of {', '.join(_TIME)}; or no header and the "
                              f"columns {', '.join(HEADERLESS_ORDER)})")
    names = next((n for n in _POSE_NAMES if all(c in index for c in n)), None)
    if names is None:
        raise DataFormatError(f"{path}: missing pose columns (x,y,z,qx,qy,qz,qw)")
    samples: tuple = ([], [], [])
    for k, row in body:
        try:
            v = [float(row[tcol])] + [float(row[index[c]]) for c in names]
        except (ValueError, IndexError):
            raise DataFormatError(f"{path}: line {k}: missing or non-numeric cell") from None
        _append(samples, v, f"{path}: line {k}", k)
    stamps, poses, lines = samples
    return Stream(np.array(stamps), np.array(poses), path, np.array(lines), notes)


def read_bag(path: str, topic: str, child_frame: str | None = None) -> Stream:
    """Stamped poses of ``topic`` in a ROS 1 (.bag) or ROS 2 (folder, .db3, .mcap) bag, read
    with ``rosbags`` (optional extra ``ros``): geometry_msgs/PoseStamped,
    geometry_msgs/TransformStamped, or tf2_msgs/TFMessage (the transforms whose child frame is
    ``child_frame``).  Stamps are the messages' header stamps."""
    try:
        from pathlib import Path

        from rosbags.highlevel import AnyReader
    except ImportError:
        raise DataFormatError(f"{path}: reading bags needs the rosbags package: pip install 'axbycz[ros]'") from None
    p = Path(path)
    bag = p.parent if p.suffix in (".db3", ".mcap") else p
    stamps, poses = [], []
    try:
        with AnyReader([bag]) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                topics = sorted({c.topic for c in reader.connections})
                raise DataFormatError(f"{path}: no topic {topic!r} (topics: {', '.join(topics) or 'none'})")
            for k, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                msg = reader.deserialize(raw, conn.msgtype)
                for header, tr, rot in _bag_poses(msg, conn.msgtype, child_frame, f"{path}: {topic} message {k}"):
                    stamps.append(header.stamp.sec + 1e-9 * header.stamp.nanosec)
                    poses.append(_pose_of([tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w],
                                          f"{path}: {topic} message {k}"))
    except DataFormatError:
        raise
    except Exception as exc:        # rosbags' own errors: not a bag, unknown storage, ...
        raise DataFormatError(f"{path}: cannot read the bag: {exc}") from None
    if not stamps:
        what = f" with child frame {child_frame!r}" if child_frame else ""
        raise DataFormatError(f"{path}: topic {topic!r} has no poses{what}")
    order = np.argsort(stamps, kind="stable")
    return Stream(np.array(stamps)[order], np.array(poses)[order], f"{path}:{topic}")


def _bag_poses(msg, msgtype: str, child_frame, where: str):
    if msgtype.endswith("PoseStamped"):
        return [(msg.header, msg.pose.position, msg.pose.orientation)]
    if msgtype.endswith("TransformStamped"):
        return [(msg.header, msg.transform.translation, msg.transform.rotation)]
    if msgtype.endswith("TFMessage"):
        if child_frame is None:
            raise DataFormatError(f"{where}: a tf topic needs the child frame (TOPIC#CHILD_FRAME)")
        return [(t.header, t.transform.translation, t.transform.rotation) for t in msg.transforms
                if t.child_frame_id == child_frame]
    raise DataFormatError(f"{where}: message type {msgtype} is not PoseStamped, TransformStamped or TFMessage")


def read_stream(spec: str) -> Stream:
    """A stream from ``FILE`` (TUM .tum/.txt, stamped .csv) or ``BAG:TOPIC[#CHILD_FRAME]``."""
    path, _, topic = spec.partition(":") if not os.path.exists(spec) else (spec, "", "")
    ext = os.path.splitext(path)[1].lower()
    is_bag = ext in (".bag", ".db3", ".mcap") or (os.path.isdir(path) and
                                                  os.path.exists(os.path.join(path, "metadata.yaml")))
    if is_bag:
        if not topic:
            raise DataFormatError(f"{path}: a bag needs a topic: {path}:/TOPIC")
        topic, _, child = topic.partition("#")
        return read_bag(path, topic, child or None)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    if ext == ".csv":
        return read_stamped_csv(path)
    return read_tum(path)


# ----------------------------------------------------------------------------- synchronization
def interpolate(stream: Stream, t: np.ndarray, max_gap: float) -> tuple:
    """Poses of ``stream`` at times ``t`` (on its own clock) on the SE(3) geodesic between the
    neighbouring samples.  Returns (poses (K, 4, 4), body velocities (K, 6) rad/s and m/s in
    GTSAM's tangent order, valid (K,) bool: inside the stream and no gap above ``max_gap``)."""
    t = np.asarray(t, dtype=float)
    j = np.searchsorted(stream.stamps, t, side="right")
    valid = (j > 0) & (j < len(stream.stamps))
    j = np.clip(j, 1, len(stream.stamps) - 1)
    t0, t1 = stream.stamps[j - 1], stream.stamps[j]
    valid &= (t1 - t0) <= max_gap
    exact = np.isclose(t, stream.stamps[-1], rtol=0, atol=1e-12)      # the last sample itself
    valid |= exact
    alpha = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    poses = np.empty((len(t), 4, 4))
    vel = np.zeros((len(t), 6))
    for k in range(len(t)):
        T0 = gtsam.Pose3(stream.poses[j[k] - 1])
        xi = gtsam.Pose3.Logmap(T0.between(gtsam.Pose3(stream.poses[j[k]])))
        poses[k] = T0.compose(gtsam.Pose3.Expmap(alpha[k] * xi)).matrix()
        vel[k] = xi / (t1[k] - t0[k])
    return poses, vel, valid


#: samples each side of the time a velocity is taken at (body_velocities)
VELOCITY_HALF_WINDOW = 3


def body_velocities(stream: Stream, t: np.ndarray, poses: np.ndarray | None = None,
                    half_window: int = VELOCITY_HALF_WINDOW) -> np.ndarray:
    """(K, 6) body velocities of ``stream`` at times ``t`` (its own clock; rotation rad/s, then
    translation m/s, GTSAM's tangent order), for the time-shifted factors (``M Exp(-d v)``).

    A smoothing derivative: the ``2 half_window`` samples nearest each time, as tangents at the
    pose there (``poses``, default the stream interpolated at ``t``: ``xi_j = Log(T^-1 T_j)``),
    fitted by least squares with ``v dt + a dt^2 / 2`` (dt = t_j - t).  Its error: for pose
    noise sigma per sample (white) and sample period h, each component's sigma is about
    ``sigma / h * sqrt(12 / m^3)`` with m = 2 half_window samples (0.2 sigma / h at m = 6, where a
    one-sample difference has sqrt(2) sigma / h), and its bias is the trajectory's third
    derivative times (m h)^2 / 40 or so, far below the noise for a robot's smooth motion at its
    controller rate; a one-sample difference's noise in v attenuates a fitted time offset
    (errors in the regressor), which the smoothing removes."""
    from axbycz.factors.lie import se3_log
    from axbycz.factors.measurements import rigid_inverses

    t = np.asarray(t, dtype=float)
    n = len(stream.stamps)
    m = min(2 * int(half_window), n)
    if poses is None:
        poses = interpolate(stream, t, np.inf)[0]
    first = np.clip(np.searchsorted(stream.stamps, t) - m // 2, 0, n - m)
    idx = first[:, None] + np.arange(m)[None, :]                         # (K, m) samples around each t
    dt = stream.stamps[idx] - t[:, None]
    # samples beyond a gap are left out: a window is m periods wide at most
    period = float(np.median(np.diff(stream.stamps))) if n > 1 else 1.0
    w = (np.abs(dt) <= (0.5 * m + 0.5) * period).astype(float)
    rel = np.einsum("kij,kmjl->kmil", rigid_inverses(poses), stream.poses[idx])
    xi = se3_log(rel.reshape(-1, 4, 4)).reshape(len(t), m, 6)
    design = (np.stack([dt, 0.5 * dt ** 2], axis=2) if m >= 3 else dt[:, :, None]) * w[:, :, None]
    # the normal equations of every time at once: (D^T D) c = D^T xi, D (m, 2) or (m, 1)
    DtD = np.einsum("kmi,kmj->kij", design, design)
    Dtx = np.einsum("kmi,kmc->kic", design, xi)
    few = w.sum(axis=1) < 3                                             # next to a gap: the secant
    DtD[few] = np.eye(DtD.shape[1])
    out = np.linalg.solve(DtD, Dtx)[:, 0, :]
    if few.any():
        out[few] = interpolate(stream, t[few], np.inf)[1]
    return out


@dataclass
class Synchronized:
    """Measurements on the sensor clock: ``arrays`` name -> (N, 4, 4), ``stamps`` (N,) sensor
    times, ``velocities`` name -> (N, 6) body velocity of each interpolated stream, and the
    report: ``dropped`` (sensor samples without a match, per stream), ``offsets`` used."""

    arrays: dict
    stamps: np.ndarray
    velocities: dict
    dropped: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)
    n_reference: int = 0

    def report(self) -> dict:
        return {"reference_samples": self.n_reference, "measurements": int(len(self.stamps)),
                "dropped": dict(self.dropped), "offsets_s": dict(self.offsets)}


def synchronize(streams: dict, reference: str = "B", offsets: dict | None = None,
                max_gap_periods: float = MAX_GAP_PERIODS) -> Synchronized:
    """Measurements at the reference stream's stamps: every other stream S interpolated at
    ``t - offsets[S]`` of its own clock (``t_sensor = t_S + offset``)."""
    if reference not in streams:
        raise ValueError(f"the reference stream {reference!r} is missing (streams: {', '.join(streams)})")
    offsets = {k: float(v) for k, v in (offsets or {}).items()}
    ref = streams[reference]
    keep = np.ones(len(ref.stamps), dtype=bool)
    arrays, vels, dropped = {reference: ref.poses}, {}, {}
    for name, s in streams.items():
        if name == reference:
            continue
        t = ref.stamps - offsets.get(name, 0.0)
        poses, _, valid = interpolate(s, t, max_gap_periods * s.period)
        arrays[name], vels[name] = poses, body_velocities(s, t, poses)
        dropped[name] = int(np.sum(~valid))
        keep &= valid
    if not keep.any():
        raise DataFormatError("no sensor sample falls inside every other stream (check the clocks and offsets)")
    return Synchronized({k: v[keep] for k, v in arrays.items()}, ref.stamps[keep],
                        {k: v[keep] for k, v in vels.items()}, dropped, offsets, len(ref.stamps))


def _angular_speed(s: Stream) -> tuple:
    """(midpoint times, angular speed |omega| rad/s) between consecutive samples."""
    R = s.poses[:, :3, :3]
    w = np.array([np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R[i].T @ R[i + 1]))) for i in range(len(R) - 1)])
    return 0.5 * (s.stamps[1:] + s.stamps[:-1]), w / np.diff(s.stamps)


def overlap_seconds(reference: Stream, other: Stream) -> float:
    """How long the two streams' stamps overlap (s; negative: the gap between them)."""
    return float(min(reference.stamps[-1], other.stamps[-1]) - max(reference.stamps[0], other.stamps[0]))


def wide_correlation_offset(reference: Stream, other: Stream, min_overlap: float = 0.5) -> tuple:
    """(offset s added to ``other``'s stamps, peak correlation): the shift that best aligns the
    two streams' angular speeds among every shift leaving at least ``min_overlap`` of the
    shorter recording overlapping, for clocks that differ by more than the recordings overlap
    (devices that each keep their own time).  The normalized (Pearson) cross-correlation over
    the overlap at every shift of a common uniform grid (FFT for the cross sums, cumulative sums
    for the overlap's means and spreads); :func:`correlation_offset` refines the peak.  Rigidly
    joined bodies turn at the same speed, so the right shift correlates near 1."""
    from scipy.signal import correlate

    tr, wr = _angular_speed(reference)
    to, wo = _angular_speed(other)
    dt = min(reference.period, other.period)
    ga, gb = np.arange(tr[0], tr[-1], dt), np.arange(to[0], to[-1], dt)
    a, b = np.interp(ga, tr, wr), np.interp(gb, to, wo)
    na, nb = len(a), len(b)
    shift = np.arange(-(nb - 1), na)                     # b[j] against a[j + shift]
    i0, i1 = np.maximum(0, shift), np.minimum(na, nb + shift)
    n = (i1 - i0).astype(float)
    cum = lambda x: np.r_[0.0, np.cumsum(x)]
    ca, caa, cb, cbb = cum(a), cum(a * a), cum(b), cum(b * b)
    sa, saa = ca[i1] - ca[i0], caa[i1] - caa[i0]
    sb, sbb = cb[i1 - shift] - cb[i0 - shift], cbb[i1 - shift] - cbb[i0 - shift]
    sab = correlate(a, b, mode="full", method="fft")
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (n * sab - sa * sb) / np.sqrt(np.maximum((n * saa - sa ** 2) * (n * sbb - sb ** 2), 0.0))
    r[(n < min_overlap * min(na, nb)) | ~np.isfinite(r)] = -np.inf
    k = int(np.argmax(r))
    if not np.isfinite(r[k]):
        raise ValueError(f"the streams are too short to align their clocks: {reference.source or 'the sensor'} "
                         f"has {na} and {other.source or 'the robot stream'} {nb} samples of angular speed")
    coarse = float(ga[0] - gb[0] + shift[k] * dt)
    moved = dataclasses.replace(other, stamps=other.stamps + coarse)
    window = min(0.5, 2 * dt)
    if overlap_seconds(reference, moved) <= 2 * window:
        return coarse, float(r[k])                 # too short to refine: the grid's step it is
    return coarse + correlation_offset(reference, moved, window), float(r[k])


def correlation_offset(reference: Stream, other: Stream, max_offset: float = 0.5) -> float:
    """The offset (s, added to ``other``'s stamps) that best aligns the angular speeds of the
    two streams: the peak of their normalized cross-correlation on a common uniform grid
    (sub-sample by a parabola through the peak), searched within +-``max_offset``."""
    tr, wr = _angular_speed(reference)
    to, wo = _angular_speed(other)
    dt = min(reference.period, other.period) / 2
    lo, hi = max(tr[0], to[0]), min(tr[-1], to[-1])
    if hi - lo <= 2 * max_offset:
        raise ValueError(
            f"the streams overlap too little in time to estimate their offset: {reference.source or 'the sensor'} "
            f"covers {tr[0]:.3f}-{tr[-1]:.3f} s, {other.source or 'the robot stream'} {to[0]:.3f}-{to[-1]:.3f} s "
            f"(offsets are searched within +-{max_offset:g} s); if the clocks differ by more, give the offset "
            f"(time_offset={{NAME: seconds}}, CLI --time-offset NAME=SECONDS)")
    grid = np.arange(lo, hi, dt)
    a = np.interp(grid, tr, wr)
    a = (a - a.mean()) / max(a.std(), 1e-12)
    lags = np.arange(-int(max_offset / dt), int(max_offset / dt) + 1)
    scores = np.empty(len(lags))
    for k, L in enumerate(lags):         # other at its own time tau matches the reference at tau + offset
        b = np.interp(grid - L * dt, to, wo)
        b = (b - b.mean()) / max(b.std(), 1e-12)
        scores[k] = float(np.mean(a * b))
    k = int(np.argmax(scores))
    frac = 0.0
    if 0 < k < len(lags) - 1:
        y0, y1, y2 = scores[k - 1], scores[k], scores[k + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    return float((lags[k] + frac) * dt)
