"""Result files: the on-disk schema of a CalibrationResult (JSON or YAML) and reading it back.

Covariances are 6x6 in GTSAM's Pose3 tangent at the estimate (right perturbation
``T * Exp(xi)``, ``xi = [rot; trans]``); the file says so in ``covariance_convention``.
Written atomically: a failed run never overwrites or truncates an earlier output.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from axbycz.io.pose_files import write_atomic, xyzq_from_matrix
from axbycz.result import COVARIANCE_CONVENTION, ROLE_OF, CalibrationResult, PoseEstimates, frames_of, verdict
from axbycz.engine.validation import as_pose3

__all__ = ["result_to_dict", "image_result_to_dict", "dumps_result", "save_result", "load_result", "StoredResult", "yaml_module"]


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


def _frame_entry(result, name: str, names: dict | None) -> dict:
    """An unknown's frames: ``parent`` and ``child`` (their roles, axbycz.result.FRAMES) and
    ``parent_frame`` / ``child_frame`` (the names given with ``--frames``, else the roles)."""
    roles = frames_of(result).get(name)
    if roles is None:
        return {}
    named = [(names or {}).get(ROLE_OF.get(r, r), r) for r in roles]
    return {"parent": roles[0], "child": roles[1], "parent_frame": named[0], "child_frame": named[1]}


def result_to_dict(result: CalibrationResult, *, input_sha256: str = "", n_measurements: int | None = None,
                   version: str = "", extra: dict | None = None, lines=None) -> dict:
    """The result as plain data with the documented keys (JSON / YAML contract)."""
    has_cov = result.joint_cov is not None
    res = result.residuals
    flagged = set(result.outliers.tolist())
    used = result.diagnostics.used if result.diagnostics.used is not None else np.ones(len(res.whitened), dtype=bool)
    out: dict[str, Any] = {name: {**_pose_entry(result.estimates[name], result.covariance(name) if has_cov else None),
                                  **_frame_entry(result, name, (extra or {}).get("frames"))}
                           for name in result.unknowns}
    out.update({
        "joint_covariance": result.joint_covariance().tolist() if has_cov else None,
        "covariance_convention": COVARIANCE_CONVENTION,
        "residuals": [{"index": i, **({"line": int(lines[i])} if lines is not None else {}),
                       "rotation_deg": float(r), "translation_mm": float(t), "whitened": float(w),
                       "outlier": bool(i in flagged), "used": bool(used[i])}
                      for i, (r, t, w) in enumerate(zip(res.rotation_deg, res.translation_mm, res.whitened))],
        "outlier_lines": None if lines is None else [int(lines[i]) for i in result.outliers],
        "problem": result.problem,
        # the answer first: each unknown's 3-sigma bound in its worst direction, and whether the data are OK
        "verdict": verdict(result),
        "method": result.method,
        "initialization": {"method": result.initialization.method,
                           "rotation_rms_deg": result.initialization.rotation_rms_deg},
        "scale": (None if result.scale is None else
                  {"value": float(result.scale), "sigma": result.scale_sigma,
                   "meaning": "the metric B is [R_B, scale * t_B]; last row/column of joint_covariance"}),
        "time_offset_s": result.time_offsets,
        "sync": result.sync,
        "correspondence": (None if result.correspondence is None else
                           {"still": {str(k): v for k, v in result.correspondence["still"].items()},
                            "reassigned": result.correspondence["reassigned"],
                            "rows_A": result.correspondence["rows"]["A"], "rows_C": result.correspondence["rows"]["C"],
                            "meaning": "row k of B is paired with rows_A[k] of A and rows_C[k] of C (0-based)"}),
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "cost": float(result.cost),
        "noise": {"source": result.noise.source, "estimated_pose": result.noise.estimated_pose,
                  "sigma_rot_rad": result.noise.sigma_rot_rad, "sigma_trans_m": result.noise.sigma_trans_m,
                  "chi2": result.noise.chi2, "dof": result.noise.dof, "p_value": result.noise.p_value,
                  "model": result.noise.model, "components": result.noise.components,
                  "adequacy": result.noise.adequacy, "outlier_threshold": result.noise.outlier_threshold,
                  "outlier_rule": result.noise.outlier_rule},
        "covariance_kind": result.diagnostics.covariance,
        "robust": result.diagnostics.robust,
        "outliers": [int(i) for i in result.outliers],          # 0-based measurement indices
        "warnings": result.warnings,
        "notes": result.notes,
        # components held at the user's values, not estimated (m), and unknowns with a prior
        "held": result.diagnostics.held,
        "priors": list(result.diagnostics.priors),
        "n_measurements": int(n_measurements if n_measurements is not None else len(res.whitened)),
        "version": version,
        "input_sha256": input_sha256,
    })
    if extra:
        out.update(extra)
    return _plain(out)


def image_result_to_dict(result, *, input_sha256: str = "", version: str = "", extra: dict | None = None) -> dict:
    """A calibration from images (axbycz.vision.image_calibration.ImageCalibrationResult) as plain data: the poses
    as result_to_dict writes them, the camera (params in INTRINSICS order, 9x9 covariance when
    estimated), the pixel statistics and the pose stage's noise."""
    from axbycz.factors.reprojection import INTRINSICS

    out: dict[str, Any] = {name: {**_pose_entry(result.estimates[name], result.covariance(name)),
                                  **_frame_entry(result, name, (extra or {}).get("frames"))}
                           for name in result.unknowns}
    cam = result.camera
    out.update({
        "joint_covariance": result.joint_covariance().tolist(),
        "parameters": list(result.parameters),
        "covariance_convention": COVARIANCE_CONVENTION + "; camera: 9x9 over " + ", ".join(INTRINSICS),
        "problem": result.problem,
        "verdict": verdict(result),
        "method": "mle-pixels",
        "converged": True,
        "camera": {"params": cam.params.tolist(), "names": list(INTRINSICS), "size": cam.size,
                   "intrinsics": result.intrinsics,
                   "covariance": result.covariance("camera").tolist() if result.intrinsics == "estimate" else None},
        "pixels": {"sigma_px": result.pixel_sigma, "rms_px": result.rms, "image_rms_px": result.image_rms,
                   "outlier_images": result.outlier_images, "outlier_corners": result.outlier_corners,
                   "images": result.images},
        "arm_noise_covariance": {k: v.tolist() for k, v in result.arm_covariances.items()},
        "iterations": int(result.iterations),
        "warnings": result.warnings,
        "notes": result.notes,
        "version": version,
        "input_sha256": input_sha256,
    })
    if extra:
        out.update(extra)
    return _plain(out)


def _plain(v):
    """numpy scalars and arrays -> Python floats, ints and lists, findings (str subclasses,
    axbycz.findings) -> their text (for JSON and YAML: YAML's safe dumper takes no subclass)."""
    if isinstance(v, str):
        return str(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.ndarray,)) and v.ndim == 0:
        return _plain(v.item())
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None     # JSON has no NaN / inf
    return v


def yaml_module():
    """PyYAML (the ``yaml`` extra), or ValueError saying how to install it."""
    try:
        import yaml
    except ImportError:
        raise ValueError("YAML needs the PyYAML package: pip install 'axbycz[yaml]'") from None
    return yaml


def dumps_result(data: dict, fmt: str = "json") -> str:
    """The text of a result dict (see result_to_dict) as JSON or YAML (``fmt``)."""
    if fmt == "json":
        return json.dumps(data, indent=2) + "\n"
    if fmt == "yaml":
        return yaml_module().safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
    raise ValueError(f"format must be 'json' or 'yaml', got {fmt!r}")


def save_result(path: str, data: dict, fmt: str | None = None) -> None:
    """Write a result dict (see result_to_dict) atomically; format from ``fmt`` or the extension."""
    fmt = fmt or ("yaml" if path.lower().endswith((".yaml", ".yml")) else "json")
    write_atomic(path, dumps_result(data, fmt))


@dataclass
class StoredResult(PoseEstimates):
    """A result file loaded back: estimates as gtsam.Pose3 and covariances as arrays (the result
    protocol of axbycz.result.PoseEstimates: ``estimates``, X, Y, Z, ``covariance(name)``,
    ``sigmas_deg_mm``)."""

    data: dict
    where: str = "the result file"       # the file's path, for messages

    @property
    def unknowns(self) -> tuple:
        """The stored unknowns: X, Y, Z and groups' (e.g. Y[left])."""
        return tuple(k for k, v in self.data.items()
                     if k.split("[", 1)[0] in ("X", "Y", "Z") and isinstance(v, dict) and "matrix" in v)

    def pose(self, name: str) -> gtsam.Pose3:
        """The stored ``name`` (its "matrix", validated), refused when its ``translation_m`` or
        ``quaternion_xyzw`` disagree with the matrix (an edited file: which one is meant?)."""
        entry = self.data.get(name)
        if not isinstance(entry, dict) or "matrix" not in entry:
            raise ValueError(f"{self.where}: no unknown {name} with a 'matrix' (unknowns: {', '.join(self.unknowns)})")
        try:
            T = as_pose3(np.array(entry["matrix"], dtype=float), f"{self.where}: {name}").matrix()
        except (TypeError, ValueError) as exc:
            raise ValueError(str(exc) if "matrix" in str(exc) or ":" in str(exc) else
                             f"{self.where}: {name}: 'matrix' is not a 4x4 numeric matrix") from None
        for key, value in (("translation_m", T[:3, 3]), ("quaternion_xyzw", np.array(xyzq_from_matrix(T)[3:]))):
            if key in entry and entry[key] is not None:
                try:
                    stored = np.array(entry[key], dtype=float).reshape(value.shape)
                except (TypeError, ValueError):
                    raise ValueError(f"{self.where}: {name}: {key} is not {len(value)} numbers") from None
                if not (np.allclose(stored, value, rtol=0, atol=1e-9)
                        or (key == "quaternion_xyzw" and np.allclose(stored, -value, rtol=0, atol=1e-9))):
                    raise ValueError(f"{self.where}: {name}: {key} {stored.tolist()} disagrees with its matrix "
                                     f"({value.tolist()}): the file was edited; make the two agree (the matrix "
                                     f"is what is read)")
        return gtsam.Pose3(T)

    @property
    def estimates(self) -> dict:
        """name -> gtsam.Pose3 of every stored unknown (each validated: :meth:`pose`)."""
        return {k: self.pose(k) for k in self.unknowns}

    def covariance(self, name: str) -> np.ndarray:
        """The stored 6x6 covariance of ``name`` (GTSAM Pose3 tangent at the estimate, right
        perturbation, rotation first); ValueError when the file has none."""
        self.pose(name)                               # the unknown exists and is sound
        c = self.data[name].get("covariance")
        if c is None:
            raise ValueError(f"the stored result (method {self.data.get('method')!r}) has no covariance")
        return np.array(c)

    def joint_covariance(self) -> np.ndarray:
        if self.data.get("joint_covariance") is None:
            raise ValueError("the stored result has no covariance")
        return np.array(self.data["joint_covariance"])


def load_result(path: str) -> StoredResult:
    """Load a result file written by ``axbycz calibrate`` (JSON or YAML)."""
    if os.path.isdir(path):
        raise ValueError(f"{path}: is a folder, not a result file")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (an axbycz result is JSON or YAML)") from None
    if path.lower().endswith((".yaml", ".yml")):
        yaml = yaml_module()
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            at = f"line {mark.line + 1}: " if mark is not None else ""
            raise ValueError(f"{path}: {at}not valid YAML ({getattr(exc, 'problem', None) or exc})") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg}); truncated?") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not an axbycz result file (expected a mapping at the top)")
    for k in ("covariance_convention", "method", "converged"):
        if k not in data:
            raise ValueError(f"{path}: not an axbycz result file (no {k!r})")
    return StoredResult(data, path)
