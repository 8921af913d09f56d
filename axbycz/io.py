"""Reading measurement files and writing / loading result files.

Pose CSV: a header row, one measurement per row, each pose as named columns
``P_x,P_y,P_z,P_qx,P_qy,P_qz,P_qw`` (metres, unit quaternion, P in A, B, C); column order is
free and other columns are ignored.  Joint CSV: ``q1_0..q1_{n-1}``, ``q2_0..q2_{m-1}``
(radians) plus the B pose columns.  JSON: ``{"measurements": [{"A": 4x4, "B": 4x4, "C": 4x4,
"cov_A": 6x6 (optional), ...}, ...]}``.  Errors name the file, the line and the column.

Result files are written atomically (temporary file, then rename), so a failed run never
overwrites or truncates an earlier output.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.result import COVARIANCE_CONVENTION, CalibrationResult

__all__ = ["DataFormatError", "Dataset", "load_dataset", "read_pose_csv", "write_pose_csv",
           "write_joint_csv", "result_to_dict", "save_result", "load_result", "StoredResult",
           "write_atomic", "pose_columns", "matrix_from_xyzq", "xyzq_from_matrix", "QUAT_WARN", "QUAT_REFUSE"]

#: Quaternions whose norm is off by more than QUAT_WARN are normalized with a warning;
#: off by more than QUAT_REFUSE, refused.
QUAT_WARN, QUAT_REFUSE = 1e-6, 1e-3
_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")


class DataFormatError(ValueError):
    """A malformed measurement file; the message names file, line and column."""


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
    sha256: str = ""
    first_line: int = 2

    def __len__(self) -> int:
        return len(self.poses["B"])


def pose_columns(prefix: str) -> list:
    return [f"{prefix}_{f}" for f in _FIELDS]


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
    xyzw = np.array([q.x(), q.y(), q.z(), q.w()])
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
    try:
        v = float(cell)
    except (TypeError, ValueError):
        raise DataFormatError(f"{path}: line {line}, column {col}: not a number ({cell!r})") from None
    if not math.isfinite(v):
        raise DataFormatError(f"{path}: line {line}, column {col}: non-finite value ({cell!r})")
    return v


def read_pose_csv(path: str, prefixes: dict | None = None) -> Dataset:
    """Read a pose CSV or a joint CSV (detected by its ``q1_0`` column).

    prefixes: optional column prefixes per pose, e.g. ``{"A": "robot1"}`` reads ``robot1_x``...
    """
    prefixes = {"A": "A", "B": "B", "C": "C", **(prefixes or {})}
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except UnicodeDecodeError:
        raise DataFormatError(f"{path}: not a text CSV file") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise DataFormatError(f"{path}: empty file (expected a header row and measurements)")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise DataFormatError(f"{path}: no measurements after the header")
    index = {h: i for i, h in enumerate(header)}
    joints = "q1_0" in index or "q2_0" in index
    names = ("B",) if joints else ("A", "B", "C")
    needed = [c for n in names for c in pose_columns(prefixes[n])]
    if joints:
        for arm in ("q1", "q2"):
            if f"{arm}_0" not in index:
                raise DataFormatError(f"{path}: missing column {arm}_0 (joint readings need q1_* and q2_*)")
    missing = [c for c in needed if c not in index]
    if missing:
        raise DataFormatError(f"{path}: missing column(s) {', '.join(missing)}")
    warnings: list = []
    poses = {n: np.empty((len(body), 4, 4)) for n in names}
    try:
        jcols = {arm: _joint_columns(index, arm) for arm in ("q1", "q2")} if joints else {}
    except ValueError as exc:
        raise DataFormatError(f"{path}: {exc}") from None
    jvals = {arm: np.empty((len(body), len(c))) for arm, c in jcols.items()}
    for r, row in enumerate(body):
        line = r + 2
        if len(row) < len(header):
            raise DataFormatError(f"{path}: line {line}: {len(row)} cells, the header has {len(header)}")
        for n in names:
            cols = pose_columns(prefixes[n])
            v = [_number(row[index[c]], path, line, c) for c in cols]
            q = np.array(v[3:])
            dev = abs(np.linalg.norm(q) - 1.0)
            if dev > QUAT_REFUSE:
                raise DataFormatError(f"{path}: line {line}, columns {cols[3]}..{cols[6]}: quaternion norm "
                                      f"{np.linalg.norm(q):.6g} is not 1 (off by more than {QUAT_REFUSE:g})")
            if dev > QUAT_WARN:
                warnings.append(f"{path}: line {line}: {n} quaternion norm {np.linalg.norm(q):.9g} normalized")
            v[3:] = q / np.linalg.norm(q)
            poses[n][r] = matrix_from_xyzq(v)
        for arm, cols in jcols.items():
            jvals[arm][r] = [_number(row[index[c]], path, line, c) for c in cols]
    return Dataset(path=path, kind="joints" if joints else "poses", poses=poses, joints=jvals,
                   warnings=warnings, sha256=_sha256(path))


def _joint_columns(index: dict, arm: str) -> list:
    cols = []
    while f"{arm}_{len(cols)}" in index:
        cols.append(f"{arm}_{len(cols)}")
    extra = [h for h in index if re.fullmatch(rf"{arm}_\d+", h) and h not in cols]
    if extra:
        raise ValueError(f"joint columns of {arm} must be numbered from 0 without gaps; found {extra}")
    return cols


def _read_json(path: str) -> Dataset:
    try:
        with open(path) as f:
            doc = json.load(f)
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    ms = doc.get("measurements") if isinstance(doc, dict) else None
    if not isinstance(ms, list) or not ms:
        raise DataFormatError(f"{path}: expected {{\"measurements\": [{{\"A\": 4x4, \"B\": 4x4, \"C\": 4x4}}, ...]}}")
    poses = {n: np.empty((len(ms), 4, 4)) for n in "ABC"}
    covs: dict = {}
    for i, m in enumerate(ms):
        for n in "ABC":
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


def load_dataset(path: str, prefixes: dict | None = None) -> Dataset:
    """Read a measurement file by its extension (.json, else CSV)."""
    if not os.path.isfile(path):
        raise DataFormatError(f"{path}: no such file")
    if path.lower().endswith(".json"):
        return _read_json(path)
    return read_pose_csv(path, prefixes)


# ------------------------------------------------------------------------------- writing
def write_atomic(path: str, text: str | bytes) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".axbycz-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(text.encode() if isinstance(text, str) else text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _csv_text(header: list, rows: list) -> str:
    lines = [",".join(header)]
    lines += [",".join(repr(float(v)) for v in r) for r in rows]
    return "\n".join(lines) + "\n"


def write_pose_csv(path: str, A, B, C) -> None:
    header = [c for n in "ABC" for c in pose_columns(n)]
    rows = [xyzq_from_matrix(a) + xyzq_from_matrix(b) + xyzq_from_matrix(c) for a, b, c in zip(A, B, C)]
    write_atomic(path, _csv_text(header, rows))


def write_joint_csv(path: str, q1, B, q2) -> None:
    header = [f"q1_{j}" for j in range(q1.shape[1])] + [f"q2_{j}" for j in range(q2.shape[1])] + pose_columns("B")
    rows = [list(a) + list(c) + xyzq_from_matrix(b) for a, b, c in zip(q1, B, q2)]
    write_atomic(path, _csv_text(header, rows))


# ------------------------------------------------------------------------------- results
def _pose_entry(pose: gtsam.Pose3, cov) -> dict:
    T = pose.matrix()
    entry = {"matrix": T.tolist(), "translation_m": T[:3, 3].tolist(),
             "quaternion_xyzw": xyzq_from_matrix(T)[3:]}
    if cov is not None:
        s = np.sqrt(np.diag(cov))
        entry.update({"covariance": np.asarray(cov).tolist(),
                      "sigma_rot_deg": np.degrees(s[:3]).tolist(),
                      "sigma_trans_mm": (1e3 * s[3:]).tolist()})
    else:
        entry.update({"covariance": None, "sigma_rot_deg": None, "sigma_trans_mm": None})
    return entry


def result_to_dict(result: CalibrationResult, *, input_sha256: str = "", n_measurements: int | None = None,
                   version: str = "", extra: dict | None = None) -> dict:
    """The result as plain data with the documented keys (JSON / YAML contract)."""
    has_cov = result.joint_cov is not None
    res = result.residuals
    flagged = set(result.outliers.tolist())
    used = result.diagnostics.get("used", np.ones(len(res.whitened), dtype=bool))
    out = {name: _pose_entry(result.estimates[name], result.covariance(name) if has_cov else None)
           for name in result.unknowns}
    out.update({
        "joint_covariance": result.joint_covariance().tolist() if has_cov else None,
        "covariance_convention": COVARIANCE_CONVENTION,
        "residuals": [{"index": i, "rotation_deg": float(r), "translation_mm": float(t), "whitened": float(w),
                       "outlier": bool(i in flagged), "used": bool(used[i])}
                      for i, (r, t, w) in enumerate(zip(res.rotation_deg, res.translation_mm, res.whitened))],
        "problem": result.problem,
        "method": result.method,
        "initialization": {"method": result.initialization.method,
                           "rotation_rms_deg": result.initialization.rotation_rms_deg},
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "cost": float(result.cost),
        "noise": {"source": result.noise.source, "estimated_pose": result.noise.estimated_pose,
                  "sigma_rot_rad": result.noise.sigma_rot_rad, "sigma_trans_m": result.noise.sigma_trans_m,
                  "chi2": result.noise.chi2, "dof": result.noise.dof, "p_value": result.noise.p_value,
                  "model": result.noise.model, "components": result.noise.components,
                  "adequacy": result.noise.adequacy, "outlier_threshold": result.noise.outlier_threshold,
                  "outlier_rule": result.noise.outlier_rule},
        "covariance_kind": result.diagnostics.get("covariance"),
        "robust": result.diagnostics.get("robust"),
        "outliers": [int(i) for i in result.outliers],
        "warnings": result.warnings,
        "n_measurements": int(n_measurements if n_measurements is not None else len(res.whitened)),
        "version": version,
        "input_sha256": input_sha256,
    })
    if extra:
        out.update(extra)
    return _plain(out)


def _plain(v):
    """numpy scalars and arrays -> Python floats, ints and lists (for JSON and YAML)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None     # JSON has no NaN / inf
    return v


def _yaml():
    try:
        import yaml
    except ImportError:
        raise ValueError("YAML needs the PyYAML package: pip install 'axbycz[yaml]'") from None
    return yaml


def dumps_result(data: dict, fmt: str = "json") -> str:
    if fmt == "json":
        return json.dumps(data, indent=2) + "\n"
    if fmt == "yaml":
        return _yaml().safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
    raise ValueError(f"format must be 'json' or 'yaml', got {fmt!r}")


def save_result(path: str, data: dict, fmt: str | None = None) -> None:
    """Write a result dict (see result_to_dict) atomically; format from ``fmt`` or the extension."""
    fmt = fmt or ("yaml" if path.lower().endswith((".yaml", ".yml")) else "json")
    write_atomic(path, dumps_result(data, fmt))


@dataclass
class StoredResult:
    """A result file loaded back: estimates as gtsam.Pose3 and covariances as arrays."""

    data: dict

    @property
    def unknowns(self) -> tuple:
        return tuple(k for k in ("X", "Y", "Z") if k in self.data)

    def pose(self, name: str) -> gtsam.Pose3:
        return gtsam.Pose3(np.array(self.data[name]["matrix"]))

    @property
    def X(self):
        return self.pose("X") if "X" in self.data else None

    @property
    def Y(self):
        return self.pose("Y") if "Y" in self.data else None

    @property
    def Z(self):
        return self.pose("Z") if "Z" in self.data else None

    def covariance(self, name: str) -> np.ndarray:
        c = self.data[name]["covariance"]
        if c is None:
            raise ValueError(f"the stored result (method {self.data.get('method')!r}) has no covariance")
        return np.array(c)

    def joint_covariance(self) -> np.ndarray:
        if self.data.get("joint_covariance") is None:
            raise ValueError("the stored result has no covariance")
        return np.array(self.data["joint_covariance"])


def load_result(path: str) -> StoredResult:
    """Load a result file written by ``axbycz calibrate`` (JSON or YAML)."""
    with open(path) as f:
        text = f.read()
    if path.lower().endswith((".yaml", ".yml")):
        data = _yaml().safe_load(text)
    else:
        data = json.loads(text)
    for k in ("covariance_convention", "method", "converged"):
        if k not in data:
            raise ValueError(f"{path}: not an axbycz result file (no {k!r})")
    return StoredResult(data)
