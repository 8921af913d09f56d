"""Measurement files: reading (CSV, JSON) and writing them (a simulation's truth file: axbycz.io.truth_files).

Pose CSV: a header row, one measurement per row, each pose as named columns
``P_x,P_y,P_z,P_qx,P_qy,P_qz,P_qw`` (metres, unit quaternion, P in A, B, C); column order is
free and other columns are ignored.  Joint CSV: ``q1_0..q1_{n-1}``, ``q2_0..q2_{m-1}``
(radians) plus the B pose columns.  JSON: ``{"measurements": [{"A": 4x4, "B": 4x4, "C": 4x4,
"cov_A": 6x6 (optional), ...}, ...]}``.  Errors name the file, the line and the column.

Every file is written atomically (temporary file, then rename), so a failed run never
overwrites or truncates an earlier output.  Result files (the schema of a CalibrationResult
on disk) live in :mod:`axbycz.io.result_files`.
"""
from __future__ import annotations

import dataclasses

import hashlib
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.io.csv_dialect import csv_rows
from axbycz.errors import DataFormatError
from axbycz.findings import Finding, Fix, refusal

__all__ = ["DataFormatError", "Dataset", "PoseFormat", "load_dataset", "read_pose_csv", "write_pose_csv",
           "write_joint_csv", "write_pose_json", "write_atomic", "pose_columns", "matrix_from_xyzq", "xyzq_from_matrix",
           "QUAT_WARN", "QUAT_REFUSE"]


#: Quaternions whose norm is off by more than QUAT_WARN are normalized with a warning;
#: off by more than QUAT_REFUSE, refused.
QUAT_WARN, QUAT_REFUSE = 1e-6, 1e-3
_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass
class Dataset:
    """Measurements read from a file.

    kind is "poses" (A, B, C: (N, 4, 4)) or "joints" (q1, q2: (N, dof), B: (N, 4, 4)).
    covariances: name -> (N, 6, 6) from a JSON file, else empty.  first_line: file line of
    measurement 0 (to map an index back to the file).
    """

    path: str
    kind: str
    poses: dict
    joints: dict = field(default_factory=dict)
    covariances: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    #: what reading decided (quaternions normalized, one line per pose): information, not warnings
    notes: list = field(default_factory=list)
    sha256: str = ""
    first_line: int = 2
    #: file line of each measurement (CSV; blank lines and comments keep the true numbers)
    lines: np.ndarray | None = None
    #: label columns asked for (e.g. a placement column): name -> (N,) strings
    labels: dict = field(default_factory=dict)

    def line_of(self, i: int) -> int | None:
        """File line of measurement i (None for a JSON file)."""
        if self.lines is not None:
            return int(self.lines[i])
        return self.first_line + i if self.first_line else None

    def __len__(self) -> int:
        return len(self.poses["B"] if "B" in self.poses else next(iter(self.poses.values())))


def pose_columns(prefix: str) -> list:
    """The column names of one pose: PREFIX_x, _y, _z, _qx, _qy, _qz, _qw."""
    return [f"{prefix}_{f}" for f in _FIELDS]


@dataclass(frozen=True)
class PoseFormat:
    """How a pose file writes each pose (robot controllers' own conventions).

    units : "m" or "mm" (translations)
    rotation : "quat" (columns P_qx, P_qy, P_qz, P_qw), "rotvec[:deg]" (P_rx, P_ry, P_rz,
        radians: Universal Robots; ":deg" degrees), or "euler:SEQ[:deg]" (P_e1, P_e2, P_e3 in
        scipy's sequence SEQ, e.g. "euler:ZYX:deg" for KUKA's A, B, C: intrinsic z, y', x'';
        lower case = extrinsic).  Angles read as radians beyond 2 pi are refused as degrees
        (no controller writes them); angles read as degrees all within +-pi get a warning (they
        look like radians: every pose within a few degrees of the base's axes)
    quat_order : None (named columns), or "xyzw" / "wxyz" for positional columns P_q1..P_q4
        (ABB writes w first)
    """

    units: str = "m"
    rotation: str = "quat"
    quat_order: str | None = None

    def __post_init__(self):
        if self.units not in ("m", "mm"):
            raise ValueError(f"units must be 'm' or 'mm', got {self.units!r}")
        if self.quat_order not in (None, "xyzw", "wxyz"):
            raise ValueError(f"quat_order must be 'xyzw' or 'wxyz', got {self.quat_order!r}")
        kind = self.rotation.split(":")[0]
        if kind not in ("quat", "rotvec", "euler"):
            raise ValueError(f"rotation must be quat, rotvec[:deg] or euler:SEQ[:deg], got {self.rotation!r}")
        if kind == "rotvec" and self.rotation not in ("rotvec", "rotvec:deg"):
            raise ValueError(f"rotation {self.rotation!r}: expected rotvec or rotvec:deg")
        if kind == "euler":
            parts = self.rotation.split(":")
            seq = parts[1] if len(parts) > 1 else ""
            if not (len(seq) == 3 and (seq.isupper() or seq.islower()) and set(seq.lower()) <= set("xyz")
                    and seq[0] != seq[1] and seq[1] != seq[2]) or \
                    (len(parts) > 2 and parts[2] != "deg") or len(parts) > 3:
                raise ValueError(f"rotation {self.rotation!r}: expected euler:SEQ[:deg] with SEQ as scipy names it "
                                 f"(e.g. ZYX intrinsic, xyz extrinsic)")

    @property
    def degrees(self) -> bool:
        """Angles (rotvec, euler) in degrees."""
        return self.rotation.endswith(":deg")

    def angle_check(self, path: str, name: str, cols: list, angles: np.ndarray, warnings: list) -> None:
        """Refuse angles read as radians beyond 2 pi (degrees: no controller writes a radian
        angle or rotation vector beyond a turn), warn when angles read as degrees are all
        within +-pi (radians read as degrees).  ``angles``: (N, 3) as written."""
        if self.rotation.split(":")[0] == "quat" or len(angles) == 0:
            return
        size = (np.linalg.norm(angles, axis=1) if self.rotation.startswith("rotvec")
                else np.abs(angles).max(axis=1))
        worst = int(np.argmax(size))
        deg_form = self.rotation + ":deg"
        if not self.degrees and size[worst] > 2 * np.pi:
            raise DataFormatError(refusal(
                "{path}: {name}'s angles (columns {first}..{last}) reach {size:.4g}, beyond 2 pi: they look like "
                "degrees; read them as degrees ({fix})", "angles-in-degrees",
                Fix("rotation", deg_form, python=f"PoseFormat(rotation={deg_form!r})"), path=path, name=name,
                first=cols[3], last=cols[-1], size=float(size[worst])))
        if self.degrees and len(angles) >= 3 and size.max() <= np.pi:
            rad_form = self.rotation[:-len(":deg")]
            warnings.append(Finding(
                "{path}: {name}'s angles read as degrees (columns {first}..{last}) are all within +-{size:.3g}: they "
                "look like radians (every pose within a few degrees of the base's axes); if so read them as "
                "radians ({fix})", kind="warning", code="angles-in-radians",
                fixes=(Fix("rotation", rad_form, python=f"PoseFormat(rotation={rad_form!r})"),), path=path,
                name=name, first=cols[3], last=cols[-1], size=float(size.max())))

    def columns(self, prefix: str) -> list:
        kind = self.rotation.split(":")[0]
        rot = {"quat": ["q1", "q2", "q3", "q4"] if self.quat_order else ["qx", "qy", "qz", "qw"],
               "rotvec": ["rx", "ry", "rz"], "euler": ["e1", "e2", "e3"]}[kind]
        return [f"{prefix}_{f}" for f in ["x", "y", "z"] + rot]

    def matrix(self, v: list, where: str, warnings: list, name: str) -> np.ndarray:
        """4x4 pose (metres) from the columns' values ``v``; a quaternion slightly off unit
        norm is normalized with a warning, far off refused."""
        t = np.array(v[:3]) * (1e-3 if self.units == "mm" else 1.0)
        kind = self.rotation.split(":")[0]
        T = np.eye(4)
        T[:3, 3] = t
        if kind == "rotvec":
            T[:3, :3] = gtsam.Rot3.Expmap(np.array(v[3:6]) * (np.pi / 180 if self.degrees else 1.0)).matrix()
            return T
        if kind == "euler":
            from scipy.spatial.transform import Rotation
            parts = self.rotation.split(":")
            T[:3, :3] = Rotation.from_euler(parts[1], v[3:6], degrees=len(parts) > 2).as_matrix()
            return T
        q = np.array(v[3:7])
        if self.quat_order == "wxyz":
            q = np.r_[q[1:], q[0]]
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUAT_REFUSE:
            raise DataFormatError(f"{where}: quaternion norm {norm:.6g} is not 1 (off by more than {QUAT_REFUSE:g})")
        if abs(norm - 1.0) > QUAT_WARN:
            warnings.append(f"{where}: {name} quaternion norm {norm:.9g} normalized")
        T[:3, :3] = matrix_from_xyzq([0.0, 0.0, 0.0] + list(q / norm))[:3, :3]
        return T


def matrix_from_xyzq(v) -> np.ndarray:
    """4x4 pose from (x, y, z, qx, qy, qz, qw) with a unit quaternion."""
    x, y, z, qx, qy, qz, qw = v
    T = np.eye(4)
    T[:3, :3] = gtsam.Rot3.Quaternion(qw, qx, qy, qz).matrix()
    T[:3, 3] = (x, y, z)
    return T


def xyzq_from_matrix(T) -> list:
    """(x, y, z, qx, qy, qz, qw) of a 4x4 pose (qw >= 0)."""
    q = gtsam.Rot3(np.asarray(T)[:3, :3]).toQuaternion()
    xyzw = np.array([q.x(), q.y(), q.z(), q.w()])  # type: ignore[attr-defined]
    if xyzw[3] < 0:
        xyzw = -xyzw
    return list(np.asarray(T)[:3, 3]) + list(xyzw)


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _number(cell: str, path: str, line: int, col: str) -> float:
    if "_" in cell:                  # Python's float reads 1_0.5 as 10.5; a data file must not
        raise DataFormatError(f"{path}: line {line}, column {col}: not a number ({cell!r})")
    try:
        v = float(cell)
    except (TypeError, ValueError):
        raise DataFormatError(f"{path}: line {line}, column {col}: not a number ({cell!r})") from None
    if not math.isfinite(v):
        raise DataFormatError(f"{path}: line {line}, column {col}: non-finite value ({cell!r})")
    return v


def read_pose_csv(path: str, prefixes: dict | None = None, poses: tuple = ("A", "B", "C"),
                  fmt: PoseFormat | None = None, label_columns: tuple = ()) -> Dataset:
    """Read a pose CSV or a joint CSV (detected by its ``q1_0`` column).

    prefixes: optional column prefixes per pose, e.g. ``{"A": "robot1"}`` reads ``robot1_x``...;
    poses: the measured poses a pose file must have (A, B for hand-eye and robot-world);
    fmt: the robot's units and rotation convention (:class:`PoseFormat`; joint files: B only).
    """
    fmt = fmt or PoseFormat()
    prefixes = {"A": "A", "B": "B", "C": "C", **(prefixes or {})}
    numbered, read_notes = csv_rows(path)          # encoding, delimiter and decimal mark
    rows = [r for _, r in numbered]
    line_of = [k for k, _ in numbered]
    if not rows:
        raise DataFormatError(f"{path}: empty file (expected a header row and measurements)")
    if all(_numeric(r) for r in rows):
        if label_columns:
            raise DataFormatError(f"{path}: a file of 4x4 matrices has no columns, so no {', '.join(label_columns)} "
                                  f"column: its rows are matched in order (leave out the column option)")
        return _matrix_file(path, rows, line_of, tuple(poses), fmt, read_notes)
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise DataFormatError(f"{path}: no measurements after the header")
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise DataFormatError(f"{path}: line {line_of[0]}: duplicated column name(s) {', '.join(dup)}")
    index = {h: i for i, h in enumerate(header)}
    joints = "q1_0" in index or "q2_0" in index
    names = ("B",) if joints else tuple(poses)
    needed = [c for n in names for c in fmt.columns(prefixes[n])]
    if joints:
        for arm in ("q1", "q2"):
            if f"{arm}_0" not in index:
                raise DataFormatError(f"{path}: missing column {arm}_0 (joint readings need q1_* and q2_*)")
    missing = [c for c in needed + list(label_columns) if c not in index]
    if missing:
        raise DataFormatError(f"{path}: missing column(s) {', '.join(missing)}")
    warnings: list = []
    arrays = {n: np.empty((len(body), 4, 4)) for n in names}
    try:
        jcols = {arm: _joint_columns(index, arm) for arm in ("q1", "q2")} if joints else {}
    except ValueError as exc:
        raise DataFormatError(f"{path}: {exc}") from None
    jvals = {arm: np.empty((len(body), len(c))) for arm, c in jcols.items()}
    angles = {n: np.empty((len(body), 3)) for n in names}
    for r, row in enumerate(body):
        line = line_of[r + 1]
        if len(row) < len(header):
            raise DataFormatError(f"{path}: line {line}: {len(row)} cells, the header has {len(header)}")
        for n in names:
            cols = fmt.columns(prefixes[n])
            v = [_number(row[index[c]], path, line, c) for c in cols]
            arrays[n][r] = fmt.matrix(v, f"{path}: line {line}, columns {cols[3]}..{cols[-1]}", warnings, n)
            angles[n][r] = v[3:6]
        for arm, cols in jcols.items():
            jvals[arm][r] = [_number(row[index[c]], path, line, c) for c in cols]
    unit_warnings: list = []
    for n in names:
        fmt.angle_check(path, n, fmt.columns(prefixes[n]), angles[n], unit_warnings)
    labels = {c: np.array([row[index[c]].strip() for row in body]) for c in label_columns}
    lines = np.array(line_of[1:])
    keep = _first_of_repeats(path, [*arrays.values(), *jvals.values()], lines, unit_warnings)
    return Dataset(path=path, kind="joints" if joints else "poses", poses={k: v[keep] for k, v in arrays.items()},
                   joints={k: v[keep] for k, v in jvals.items()},
                   notes=read_notes + _normalized_notes(path, warnings), warnings=unit_warnings, sha256=_sha256(path),
                   first_line=int(lines[keep][0]), lines=lines[keep], labels={k: v[keep] for k, v in labels.items()})


def _numbers(row: list) -> list:
    """The cells of ``row``, each split at white space (numbers separated by spaces)."""
    return [x for c in row for x in c.split()]


def _numeric(row: list) -> bool:
    """Every cell of ``row`` a number (a headerless file of matrices has no other rows)."""
    try:
        cells = _numbers(row)
        return bool(cells) and all(math.isfinite(float(c)) for c in cells)
    except ValueError:
        return False


def _matrix_file(path: str, rows: list, line_of: list, poses: tuple, fmt: PoseFormat, notes: list) -> Dataset:
    """A headerless file of row-major 4x4 matrices (16 numbers a line, or 4 lines of 4 a matrix:
    MATLAB's and many robots' exports) as the one pose it holds (metres, or ``fmt.units``)."""
    if len(poses) != 1:
        raise DataFormatError(f"{path}: a file of 4x4 matrices (no header) holds one pose per row; "
                              f"{' and '.join(poses)} need a pose CSV with named columns ({', '.join(pose_columns('A')[:3])}, ...)")
    values = [[float(c) for c in _numbers(r)] for r in rows]
    widths = {len(v) for v in values}
    if widths == {16}:
        M, lines = np.array(values).reshape(-1, 4, 4), np.array(line_of)
    elif widths == {4} and len(values) % 4 == 0:
        M, lines = np.array(values).reshape(-1, 4, 4), np.array(line_of[::4])
    else:
        raise DataFormatError(f"{path}: numbers without a header, {sorted(widths)} per line: a file of 4x4 "
                              f"matrices has 16 a line (row-major) or 4 lines of 4 per matrix; a pose CSV starts "
                              f"with a header row")
    for T, line in zip(M, lines):
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
            raise DataFormatError(f"{path}: line {line}: the matrix's last row is {T[3].tolist()}, not 0 0 0 1 "
                                  f"(a row-major 4x4 pose; a column-major or 3x4 export needs converting)")
        if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4):
            raise DataFormatError(f"{path}: line {line}: the matrix's rotation block is not orthonormal (to 1e-4)")
    if fmt.units == "mm":
        M[:, :3, 3] *= 1e-3
    unit = " (translations in millimetres, --units mm)" if fmt.units == "mm" else ""
    return Dataset(path=path, kind="poses", poses={poses[0]: M}, sha256=_sha256(path), first_line=int(lines[0]),
                   lines=lines, notes=notes + [f"{path}: {len(M)} row-major 4x4 matrices read as {poses[0]}{unit}"])


def _first_of_repeats(path: str, columns: list, lines: np.ndarray, warnings: list) -> np.ndarray:
    """(N,) bool: rows that repeat no earlier row exactly (every value equal).  Measured poses
    never repeat to the last digit (sensor noise), so a repeat is a row pasted twice: counted
    once it would be weighted twice and shrink the sigmas; the repeats are dropped with a
    warning naming their lines."""
    n = len(lines)
    flat = np.concatenate([np.asarray(c).reshape(n, -1) for c in columns], axis=1)
    _, first = np.unique(flat, axis=0, return_index=True)
    keep = np.zeros(n, dtype=bool)
    keep[first] = True
    if not keep.all():
        rep = [str(int(k)) for k in lines[~keep]]
        shown = ", ".join(rep[:MAX_LISTED]) + (f" and {len(rep) - MAX_LISTED} more" if len(rep) > MAX_LISTED else "")
        warnings.append(f"{path}: {len(rep)} row(s) repeat an earlier row exactly (lines {shown}): a row pasted "
                        f"twice? kept once; measured poses never repeat to the last digit (if these are "
                        f"distinct captures, check how the file was written)")
    return keep


#: A note lists at most this many lines, then a count.
MAX_LISTED = 20


def _normalized_notes(path: str, events: list) -> list:
    """One note per pose for the quaternions normalized (``events``: PoseFormat.matrix's
    messages '...: line L, columns ...: NAME quaternion norm X normalized'), with their lines
    (the first MAX_LISTED and a count) and the largest deviation from unit norm."""
    by_pose: dict = {}
    for e in events:
        m = re.search(r"line (\d+), columns \S+: (\w+) quaternion norm ([0-9.eE+-]+)", e)
        if m:
            by_pose.setdefault(m.group(2), []).append((int(m.group(1)), float(m.group(3))))
    out = []
    for name, items in by_pose.items():
        lines = [str(k) for k, _ in items]
        shown = ", ".join(lines[:MAX_LISTED]) + (f" and {len(lines) - MAX_LISTED} more" if len(lines) > MAX_LISTED else "")
        worst = max(abs(v - 1.0) for _, v in items)
        out.append(f"{path}: {len(items)} {name} quaternion(s) off unit norm by up to {worst:.2g}, normalized "
                   f"(line{'s' if len(lines) > 1 else ''} {shown})")
    return out


def _joint_columns(index: dict, arm: str) -> list:
    cols: list[str] = []
    while f"{arm}_{len(cols)}" in index:
        cols.append(f"{arm}_{len(cols)}")
    extra = [h for h in index if re.fullmatch(rf"{arm}_\d+", h) and h not in cols]
    if extra:
        raise ValueError(f"joint columns of {arm} must be numbered from 0 without gaps; found {extra}")
    return cols


def _read_json(path: str, names: tuple = ("A", "B", "C")) -> Dataset:
    try:
        with open(path) as f:
            doc = json.load(f)
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    ms = doc.get("measurements") if isinstance(doc, dict) else None
    if not isinstance(ms, list) or not ms:
        raise DataFormatError(f"{path}: expected {{\"measurements\": [{{\"A\": 4x4, \"B\": 4x4, \"C\": 4x4}}, ...]}}")
    poses = {n: np.empty((len(ms), 4, 4)) for n in names}
    covs: dict = {}
    for i, m in enumerate(ms):
        for n in names:
            if not isinstance(m, dict) or n not in m:
                raise DataFormatError(f"{path}: measurements[{i}]: missing pose {n!r}")
            try:
                poses[n][i] = np.asarray(m[n], dtype=float).reshape(4, 4)
            except (TypeError, ValueError):
                raise DataFormatError(f"{path}: measurements[{i}].{n}: expected a numeric 4x4 matrix") from None
            c = m.get(f"cov_{n}")
            if c is not None:
                try:
                    covs.setdefault(n, np.full((len(ms), 6, 6), np.nan))[i] = np.asarray(c, dtype=float).reshape(6, 6)
                except (TypeError, ValueError):
                    raise DataFormatError(f"{path}: measurements[{i}].cov_{n}: expected a numeric 6x6 matrix") from None
    for n, c in covs.items():
        missing = np.flatnonzero(np.isnan(c).all(axis=(1, 2)))
        if len(missing):
            raise DataFormatError(f"{path}: measurements[{missing[0]}]: cov_{n} given for some measurements, not this one")
    return Dataset(path=path, kind="poses", poses=poses, covariances=covs, sha256=_sha256(path), first_line=0)


def load_dataset(path: str, prefixes: dict | None = None, poses: tuple = ("A", "B", "C"),
                 fmt: PoseFormat | None = None, label_columns: tuple = ()) -> Dataset:
    """Read a measurement file by its extension (.json, else CSV); ``poses``: the measured poses
    it must hold."""
    if os.path.isdir(path):
        raise DataFormatError(f"{path}: is a folder, not a measurement file")
    if not os.path.isfile(path):
        raise DataFormatError(f"{path}: no such file")
    if path.lower().endswith(".json"):
        if label_columns:
            raise DataFormatError(f"{path}: label columns ({', '.join(label_columns)}) need a CSV file")
        ds = _read_json(path, tuple(poses))
        return _in_metres(ds) if fmt is not None and fmt.units == "mm" else ds
    return read_pose_csv(path, prefixes, tuple(poses), fmt, tuple(label_columns))


def _in_metres(ds: Dataset) -> Dataset:
    """A JSON data set whose translations are millimetres (``units="mm"``) in metres: the poses'
    translations times 1e-3, the covariances' translation rows and columns too."""
    poses = {k: np.array(T, dtype=float) for k, T in ds.poses.items()}
    for T in poses.values():
        T[:, :3, 3] *= 1e-3
    unit = np.r_[np.ones(3), np.full(3, 1e-3)]
    covs = {k: c * np.outer(unit, unit) for k, c in ds.covariances.items()}
    return dataclasses.replace(ds, poses=poses, covariances=covs,
                               notes=list(ds.notes) + ["translations read as millimetres (--units mm)"])


# ------------------------------------------------------------------------------- writing
def write_atomic(path: str, text: str | bytes) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".axbycz-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(text.encode() if isinstance(text, str) else text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)        # as open() would make it (mkstemp makes 0600)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _csv_text(header: list, rows: list) -> str:
    lines = [",".join(header)]
    lines += [",".join(repr(float(v)) for v in r) for r in rows]
    return "\n".join(lines) + "\n"


def write_pose_csv(path: str, A, B, C=None) -> None:
    """Write poses A, B and C ((N, 4, 4), metres; without C a one-arm file: A and B) as a pose
    CSV (named columns P_x..P_qw, unit quaternions, w >= 0), atomically."""
    poses = {"A": A, "B": B, **({"C": C} if C is not None else {})}
    header = [c for n in poses for c in pose_columns(n)]
    rows = [sum((xyzq_from_matrix(T) for T in row), []) for row in zip(*poses.values())]
    write_atomic(path, _csv_text(header, rows))


def write_pose_json(path: str, A, B, C=None) -> None:
    """``{"measurements": [{"A": 4x4, "B": 4x4, "C": 4x4}, ...]}`` (the JSON read_dataset reads;
    without C, A and B only)."""
    poses = {"A": A, "B": B, **({"C": C} if C is not None else {})}
    doc = {"measurements": [{k: np.asarray(T, dtype=float).tolist() for k, T in zip(poses, row)}
                            for row in zip(*poses.values())]}
    write_atomic(path, json.dumps(doc) + "\n")


def write_joint_csv(path: str, q1, B, q2) -> None:
    """Write joint readings q1, q2 ((N, dof), radians) and sensor poses B as a joint CSV
    (columns q1_0.., q2_0.., B_x..B_qw), atomically."""
    header = [f"q1_{j}" for j in range(q1.shape[1])] + [f"q2_{j}" for j in range(q2.shape[1])] + pose_columns("B")
    rows = [list(a) + list(c) + xyzq_from_matrix(b) for a, b, c in zip(q1, B, q2)]
    write_atomic(path, _csv_text(header, rows))
