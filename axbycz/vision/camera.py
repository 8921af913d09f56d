"""The camera's intrinsics: OpenCV's pinhole model with 5 distortion coefficients, read from and
written to the files users have (ROS ``camera_info`` YAML, OpenCV FileStorage YAML/XML, JSON).

``CameraModel(fx, fy, cx, cy, distortion=(k1, k2, p1, p2, k3), size=(width, height))``: pixels;
``params`` is the (9,) vector ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)`` the reprojection factor
estimates (axbycz.factors.reprojection.INTRINSICS); a covariance of the intrinsics is 9x9 in
that order (px^2 for the first four, unitless for the distortion).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from axbycz.errors import DataFormatError
from axbycz.factors.reprojection import INTRINSICS, project

__all__ = ["CameraModel", "load_camera", "camera_info_yaml", "export_camera", "save_camera_info", "calibrate_intrinsics", "INTRINSICS"]


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with OpenCV's radial-tangential distortion (pixels; ``size`` =
    (width, height) of its images, px, or None when unknown)."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    size: tuple | None = None
    name: str = field(default="camera", compare=False)

    def __post_init__(self):
        d = tuple(float(v) for v in self.distortion)
        if len(d) < 5:
            d = d + (0.0,) * (5 - len(d))
        if len(d) != 5:
            raise ValueError(f"distortion must have 5 coefficients (k1, k2, p1, p2, k3), got {len(d)}")
        object.__setattr__(self, "distortion", d)
        vals = (self.fx, self.fy, self.cx, self.cy) + d
        if not all(np.isfinite(vals)):
            raise ValueError(f"camera intrinsics must be finite, got {vals}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive pixels, got fx={self.fx}, fy={self.fy}")
        if self.size is not None:
            w, h = (int(v) for v in self.size)
            if w <= 0 or h <= 0:
                raise ValueError(f"image size must be positive (width, height), got {self.size}")
            object.__setattr__(self, "size", (w, h))

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        """OpenCV's distortion vector (5,): k1, k2, p1, p2, k3."""
        return np.array(self.distortion)

    @property
    def params(self) -> np.ndarray:
        """(9,) fx, fy, cx, cy, k1, k2, p1, p2, k3 (INTRINSICS order)."""
        return np.array([self.fx, self.fy, self.cx, self.cy, *self.distortion])

    @classmethod
    def from_params(cls, params, size=None, name: str = "camera") -> "CameraModel":
        p = np.asarray(params, dtype=float).ravel()
        if p.shape != (9,):
            raise ValueError(f"intrinsics must be the 9 values {INTRINSICS}, got shape {p.shape}")
        return cls(float(p[0]), float(p[1]), float(p[2]), float(p[3]), distortion=tuple(p[4:]), size=size, name=name)

    @classmethod
    def from_matrix(cls, K, dist=(), size=None, name: str = "camera") -> "CameraModel":
        """From a 3x3 camera matrix and OpenCV distortion coefficients (up to 5; more only if
        the extra ones are zero)."""
        K = np.asarray(K, dtype=float).reshape(3, 3)
        d = np.asarray(dist, dtype=float).ravel()
        if len(d) > 5:
            if np.any(d[5:] != 0):
                raise ValueError(f"{len(d)} distortion coefficients: only OpenCV's 5-coefficient model "
                                 f"(k1, k2, p1, p2, k3; ROS 'plumb_bob') is supported, and k4.. are not zero")
            d = d[:5]
        if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]):
            raise ValueError(f"the camera matrix has a skew K[0, 1] = {K[0, 1]}: not OpenCV's model")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], distortion=tuple(d), size=size, name=name)

    def project(self, points) -> np.ndarray:
        """Pixels (M, 2) of camera-frame points (M, 3), metres."""
        return project(np.atleast_2d(np.asarray(points, dtype=float)), self.params)


# ----------------------------------------------------------------------------- files
def _matrix_node(node) -> np.ndarray:
    if isinstance(node, dict):
        return np.asarray(node.get("data"), dtype=float)
    return np.asarray(node, dtype=float)


def _from_mapping(d: dict, path: str) -> CameraModel:
    """ROS camera_info (ROS 1 YAML: camera_matrix / distortion_coefficients; ROS 2: k / d) or a
    plain JSON/YAML with K and dist."""
    keys = {k.lower(): k for k in d}

    def get(*names):
        for n in names:
            if n.lower() in keys:
                return d[keys[n.lower()]]
        return None

    K = get("camera_matrix", "k", "K", "cameraMatrix")
    if K is None:
        raise DataFormatError(f"{path}: no camera matrix (expected 'camera_matrix' as in a ROS camera_info "
                              f"file, or 'k' / 'K')")
    D = get("distortion_coefficients", "d", "D", "dist", "distCoeffs", "dist_coeffs")
    model = get("distortion_model")
    if model is not None and str(model) not in ("plumb_bob", "rational_polynomial"):
        raise DataFormatError(f"{path}: distortion_model {model!r} is not OpenCV's radial-tangential model "
                              f"('plumb_bob')")
    w, h = get("image_width", "width"), get("image_height", "height")
    try:
        Km = _matrix_node(K)
        if Km.size != 9:
            raise DataFormatError(f"{path}: the camera matrix has {Km.size} values, not 9")
        Dm = _matrix_node(D) if D is not None else np.zeros(5)
        size = (int(w), int(h)) if w and h else None
        name = str(get("camera_name") or "camera")
        return CameraModel.from_matrix(Km, Dm, size, name)
    except (TypeError, ValueError) as e:
        if isinstance(e, DataFormatError):
            raise
        raise DataFormatError(f"{path}: {e}") from None


def _from_filestorage(path: str) -> CameraModel:
    import cv2

    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    try:
        def node(*names):
            for n in names:
                nd = fs.getNode(n)
                if not nd.empty():
                    return nd
            return None

        K = node("camera_matrix", "cameraMatrix", "K", "intrinsics")
        if K is None:
            raise DataFormatError(f"{path}: no 'camera_matrix' node in this OpenCV FileStorage file")
        D = node("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")
        w, h = node("image_width", "imageWidth"), node("image_height", "imageHeight")
        size = (int(w.real()), int(h.real())) if w is not None and h is not None else None
        try:
            dist = D.mat().ravel() if D is not None else np.zeros(5)
            return CameraModel.from_matrix(K.mat(), dist, size)
        except ValueError as e:
            raise DataFormatError(f"{path}: {e}") from None
    finally:
        fs.release()


def load_camera(path: str) -> CameraModel:
    """The intrinsics in ``path``: a ROS ``camera_info`` YAML (ROS 1 or 2), an OpenCV
    FileStorage YAML/XML (``%YAML:1.0`` or ``!!opencv-matrix`` / ``<opencv_storage>``, nodes camera_matrix and
    distortion_coefficients, as OpenCV's calibration sample writes) or JSON with the same keys."""
    if not os.path.isfile(path):
        raise DataFormatError(f"{path}: no such camera file")
    with open(path, "rb") as f:
        head = f.read(200).lstrip()
    text = open(path, encoding="utf-8", errors="replace").read()
    if head.startswith((b"%YAML:", b"<?xml", b"<opencv_storage")) or "!!opencv-matrix" in text:
        return _from_filestorage(path)
    if head.startswith(b"{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise DataFormatError(f"{path}: not valid JSON ({e})") from None
    else:
        from axbycz.io.result_files import yaml_module

        try:
            data = yaml_module().safe_load(text)
        except Exception as e:          # yaml.YAMLError without importing yaml at module level
            raise DataFormatError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise DataFormatError(f"{path}: a camera file holds a mapping (camera_matrix, distortion_coefficients, ...)")
    return _from_mapping(data, path)


def camera_info_yaml(camera: CameraModel, cov: np.ndarray | None = None) -> str:
    """A ROS camera_info YAML of ``camera`` (distortion_model plumb_bob); ``cov``: the 9x9
    covariance of ``params`` written as a comment block (camera_info has no field for it)."""
    w, h = camera.size or (0, 0)
    K = camera.K.ravel()
    P = np.hstack([camera.K, np.zeros((3, 1))]).ravel()

    def row(v):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"

    lines = [f"image_width: {w}", f"image_height: {h}", f"camera_name: {camera.name}",
             "camera_matrix:", "  rows: 3", "  cols: 3", f"  data: {row(K)}",
             "distortion_model: plumb_bob", "distortion_coefficients:", "  rows: 1", "  cols: 5",
             f"  data: {row(camera.distortion)}",
             "rectification_matrix:", "  rows: 3", "  cols: 3", f"  data: {row(np.eye(3).ravel())}",
             "projection_matrix:", "  rows: 3", "  cols: 4", f"  data: {row(P)}"]
    if cov is not None:
        s = np.sqrt(np.maximum(np.diag(cov), 0.0))
        lines.insert(0, "# 1-sigma of " + ", ".join(f"{n} {v:.4g}" for n, v in zip(INTRINSICS, s)) +
                     " (px for fx..cy; estimated by axbycz)")
    return "\n".join(lines) + "\n"


def export_camera(data: dict, where: str = "the result file") -> str:
    """The ROS camera_info YAML of a calibration-from-images result's ``camera`` entry (its
    9x9 covariance, when estimated, as a comment)."""
    cam = data.get("camera")
    if not isinstance(cam, dict):
        raise ValueError(f"{where}: no camera (only a calibration from images has intrinsics)")
    try:
        model = CameraModel.from_params(cam["params"], cam.get("size"))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: camera: {exc}") from None
    cov = cam.get("covariance")
    return camera_info_yaml(model, None if cov is None else np.array(cov, dtype=float))


def save_camera_info(path: str, camera: CameraModel, cov: np.ndarray | None = None) -> None:
    """Write ``camera`` as a ROS camera_info YAML, atomically."""
    from axbycz.io.pose_files import write_atomic

    write_atomic(path, camera_info_yaml(camera, cov))


def calibrate_intrinsics(object_points: list, image_points: list, size: tuple,
                         fix_k3: bool = False) -> tuple:
    """OpenCV's ``calibrateCamera`` on the views' target points (list of (M, 3)) and their
    pixels (list of (M, 2)): (CameraModel, RMS reprojection error px)."""
    import cv2

    if len(object_points) < 3:
        raise ValueError(f"estimating the intrinsics needs at least 3 views of the target, got {len(object_points)}")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    obj = [np.asarray(p, dtype=np.float32).reshape(-1, 1, 3) for p in object_points]
    img = [np.asarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in image_points]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, tuple(int(v) for v in size), None, None, flags=flags)
    return CameraModel.from_matrix(K, dist.ravel()[:5], size), float(rms)
