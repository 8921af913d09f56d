"""Calibration targets and their detection in images (the ``vision`` extra: OpenCV).

A :class:`Board` holds its points in the target frame (metres, the z = 0 plane), in OpenCV's
conventions: a chessboard's origin is its first inner corner, x along the ``cols`` corners of
a row, y along the ``rows``; the square diagonally outside the origin is black (the usual
printed board, whose corner squares are black).  Pixels are OpenCV's: the centre of the top-left
pixel is (0, 0).  :func:`detect` finds a board in each image (sub-pixel corners, ids); images
where it is not found are listed, not fatal.  Detections made by other tools are read from a
CSV with columns ``image, point_id, u, v`` (:func:`read_corners`).
"""
from __future__ import annotations

import os
import re
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from axbycz.errors import DataFormatError

__all__ = ["Board", "ImageCorners", "Observations", "detect", "read_corners", "write_corners", "parse_board",
           "image_files", "neighbour_boards", "shows", "DICTIONARIES"]

KINDS = ("chessboard", "charuco", "circles", "aprilgrid", "marker")
#: an AprilGrid's tags (Kalibr's: AprilTag 36h11 with a black border two bits wide)
APRILGRID_DICTIONARY = "DICT_APRILTAG_36h11"
#: an AprilGrid tag's black border over its side (2 of 10 bits)
TAG_BORDER = 0.2
#: the saddle refinement's half-window over the nearest other edge's distance from a tag corner
SADDLE_WINDOW = 0.8
#: OpenCV's corners of a tag (top-left, top-right, bottom-right, bottom-left as printed) as
#: offsets (row, column) in Kalibr's grid of corners ((2 rows) x (2 cols), row 0 at the bottom)
_APRILGRID_CORNER = ((1, 0), (1, 1), (0, 1), (0, 0))
#: OpenCV's predefined ArUco dictionaries (cv2.aruco.DICT_*), the names a ChArUco board takes
DICTIONARIES = tuple(f"DICT_{b}X{b}_{n}" for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)) + (
    "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10", "DICT_APRILTAG_36h11",
    "DICT_ARUCO_MIP_36h12")
#: a square or spacing this long (m) is no calibration board's: a size in millimetres
MAX_SQUARE_M = 1.0
#: images :func:`detect` checks first: a board none of them shows is compared with its neighbours
PROBE_IMAGES = 5
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


@dataclass(frozen=True)
class Board:
    """A calibration target.  ``cols`` x ``rows``: inner corners (chessboard), squares
    (ChArUco), circles or tags (AprilGrid); ``square_m``: square side, circle spacing or tag
    side (edge to edge), metres; ``spacing``: an AprilGrid's gap between tags over the tag side
    (Kalibr's tagSpacing)."""

    kind: str
    cols: int
    rows: int
    square_m: float
    marker_m: float | None = None
    dictionary: str | None = None
    asymmetric: bool = False
    spacing: float = 0.0
    #: a single marker's id in its dictionary
    marker_id: int = 0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"board kind must be one of {KINDS}, got {self.kind!r}")
        if int(self.cols) != self.cols or int(self.rows) != self.rows or self.cols < 2 or self.rows < 2:
            raise ValueError(f"a board has at least 2 x 2 points, got {self.cols} x {self.rows}")
        if not (np.isfinite(self.square_m) and self.square_m > 0):
            raise ValueError(f"the board's square / spacing must be positive metres, got {self.square_m}")
        if self.square_m >= MAX_SQUARE_M:
            raise ValueError(f"a square / spacing of {self.square_m:g} m is no calibration board's: the size is in "
                             f"metres ({self.square_m:g} mm is {self.square_m / 1000:g})")
        if self.kind == "aprilgrid" and not 0.0 < self.spacing < 1.0:
            raise ValueError(f"an AprilGrid's tagSpacing is the gap between tags over the tag side, in (0, 1), got "
                             f"{self.spacing}")
        if self.kind == "marker" and (self.dictionary not in DICTIONARIES or not 0 <= int(self.marker_id) < 100000):
            raise ValueError(f"a marker needs one of OpenCV's dictionaries ({', '.join(DICTIONARIES)}) and an id >= 0, "
                             f"got {self.dictionary!r}, {self.marker_id!r}")
        if self.kind == "charuco" and self.dictionary not in DICTIONARIES:
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}; OpenCV's are {', '.join(DICTIONARIES)}")
        if self.kind == "charuco":
            if self.marker_m is None or not 0 < self.marker_m < self.square_m:
                raise ValueError(f"a ChArUco board's marker side must be between 0 and the square side "
                                 f"({self.square_m} m), got {self.marker_m}")

    @classmethod
    def chessboard(cls, cols: int, rows: int, square_m: float) -> "Board":
        """A chessboard of ``cols`` x ``rows`` inner corners (OpenCV's pattern size)."""
        return cls("chessboard", cols, rows, square_m)

    @classmethod
    def charuco(cls, cols: int, rows: int, square_m: float, marker_m: float,
                dictionary: str = "DICT_4X4_50") -> "Board":
        """A ChArUco board of ``cols`` x ``rows`` squares (its inner corners are the points)."""
        return cls("charuco", cols, rows, square_m, marker_m, dictionary)

    @classmethod
    def aprilgrid(cls, cols: int, rows: int, tag_m: float, spacing: float) -> "Board":
        """Kalibr's AprilGrid: ``cols`` x ``rows`` AprilTag 36h11 tags (ids 0.. along x, then
        rows upwards) of side ``tag_m``, ``spacing`` x ``tag_m`` apart.  Its points are the tags'
        corners numbered as Kalibr numbers them: row-major over the (2 rows) x (2 cols) grid of
        corners (tag id's bottom-left corner is ``(id // cols) 4 cols + (id % cols) 2``, its
        bottom-right that + 1, its top-left that + 2 cols); frame: origin at tag 0's bottom-left
        corner, x along the rows, y up, z out of the printed side."""
        return cls("aprilgrid", cols, rows, tag_m, dictionary=APRILGRID_DICTIONARY, spacing=spacing)

    @classmethod
    def marker(cls, size_m: float, marker_id: int = 0, dictionary: str = "DICT_4X4_50") -> "Board":
        """One ArUco or AprilTag marker of side ``size_m`` (edge to edge of its black border), its
        points the four corners in OpenCV's order and frame (top-left, top-right, bottom-right,
        bottom-left; origin at the centre, x right, y up, z out of the printed side)."""
        return cls("marker", 2, 2, size_m, dictionary=dictionary, marker_id=int(marker_id))

    @classmethod
    def circles(cls, cols: int, rows: int, spacing_m: float, asymmetric: bool = False) -> "Board":
        """A grid of ``cols`` x ``rows`` circles (OpenCV's pattern size), ``spacing_m`` apart."""
        return cls("circles", cols, rows, spacing_m, asymmetric=asymmetric)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def points(self) -> np.ndarray:
        """(M, 3) the board's points in the target frame, metres, in OpenCV's order (ids 0..M-1)."""
        if self.kind == "charuco":
            return np.asarray(self.cv_board().getChessboardCorners(), dtype=float).reshape(-1, 3)
        if self.kind == "marker":
            h = 0.5 * self.square_m
            return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        if self.kind == "aprilgrid":
            s, pitch = self.square_m, self.square_m * (1.0 + self.spacing)
            r, c = np.divmod(np.arange(4 * self.rows * self.cols), 2 * self.cols)
            xy = np.stack([(c // 2) * pitch + (c % 2) * s, (r // 2) * pitch + (r % 2) * s], axis=1)
            return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        i, j = i.ravel().astype(float), j.ravel().astype(float)
        if self.kind == "circles" and self.asymmetric:
            i = 2 * i + (j % 2)
        return np.stack([i * self.square_m, j * self.square_m, np.zeros(i.size)], axis=1)

    @property
    def half_turn_ambiguous(self) -> bool:
        """A half turn of the board maps it onto itself, so detections cannot tell its origin from
        the opposite corner (chessboards with cols + rows even, symmetric circle grids)."""
        if self.kind == "chessboard":
            return (self.cols + self.rows) % 2 == 0
        return self.kind == "circles" and not self.asymmetric

    def centre_pose(self) -> np.ndarray:
        """4x4 pose of the board frame in the target frame of planning and simulation (see
        :meth:`_centre_pose`); an AprilGrid's and a marker's own z already point out of the printed
        side."""
        if self.kind in ("aprilgrid", "marker"):
            T = np.eye(4)
            T[:3, 3] = -self.points.mean(axis=0)
            return T
        return self._centre_pose()

    def _centre_pose(self) -> np.ndarray:
        """4x4 pose of the board frame in the *target frame* of planning and simulation
        (axbycz.planning.planner.Camera, axbycz.sim): that frame's origin at the board's centre and its z
        axis towards a camera that sees the printed side (the board's own z points away):
        ``P_target = Rx(pi) (P_board - centre)``."""
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = -T[:3, :3] @ self.points.mean(axis=0)
        return T

    def cv_board(self):
        """The OpenCV ChArUco board (ChArUco only)."""
        import cv2

        if self.kind != "charuco":
            raise ValueError("cv_board() is for ChArUco boards")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(self.dictionary)))
        return cv2.aruco.CharucoBoard((int(self.cols), int(self.rows)), float(self.square_m), float(self.marker_m or 0.0), d)

    def spec(self) -> str:
        """The board as :func:`parse_board` reads it."""
        if self.kind == "charuco":
            return f"charuco:{self.cols}x{self.rows}:{self.square_m}:{self.marker_m}:{self.dictionary}"
        if self.kind == "circles":
            return f"circles:{self.cols}x{self.rows}:{self.square_m}" + (":asymmetric" if self.asymmetric else "")
        if self.kind == "aprilgrid":
            return f"aprilgrid:{self.cols}x{self.rows}:{self.square_m}:{self.spacing}"
        if self.kind == "marker":
            return f"marker:{self.square_m}:{self.marker_id}:{self.dictionary}"
        return f"chessboard:{self.cols}x{self.rows}:{self.square_m}"


def parse_board(text: str) -> Board:
    """A board from ``chessboard:9x6:0.025``, ``charuco:5x7:0.04:0.03[:DICT_4X4_50]``,
    ``circles:4x11:0.02[:asymmetric]``, ``aprilgrid:6x6:0.088:0.3`` (metres; tagSpacing a
    ratio) or a Kalibr target YAML file (``target_type: aprilgrid``, ``checkerboard`` or
    ``circlegrid``)."""
    if str(text).lower().endswith((".yaml", ".yml")):
        return read_kalibr_target(str(text))
    parts = str(text).split(":")
    if parts[0] == "marker":
        try:
            if len(parts) < 2:
                raise ValueError("expected marker:SIZE_M[:ID[:DICT]]")
            return Board.marker(float(parts[1]), int(parts[2]) if len(parts) > 2 else 0,
                                _dictionary_name(parts[3]) if len(parts) > 3 else "DICT_4X4_50")
        except ValueError as e:
            raise ValueError(f"board {text!r}: {e}") from None
    m = re.fullmatch(r"(\d+)x(\d+)", parts[1]) if len(parts) >= 3 else None
    if not m or parts[0] not in KINDS:
        raise ValueError(f"board {text!r}: expected KIND:COLSxROWS:SIZE_M (e.g. chessboard:9x6:0.025, "
                         f"charuco:5x7:0.04:0.03, circles:4x11:0.02:asymmetric)")
    cols, rows = int(m.group(1)), int(m.group(2))
    try:
        size = float(parts[2])
        if parts[0] == "charuco":
            if len(parts) < 4:
                raise ValueError("a ChArUco board needs the marker side: charuco:COLSxROWS:SQUARE_M:MARKER_M")
            return Board.charuco(cols, rows, size, float(parts[3]),
                                 *([_dictionary_name(d) for d in parts[4:5]] or ["DICT_4X4_50"]))
        if parts[0] == "circles":
            return Board.circles(cols, rows, size, asymmetric=parts[3:4] == ["asymmetric"])
        if parts[0] == "aprilgrid":
            if len(parts) < 4:
                raise ValueError("an AprilGrid needs its tagSpacing: aprilgrid:COLSxROWS:TAG_M:SPACING")
            return Board.aprilgrid(cols, rows, size, float(parts[3]))
        return Board.chessboard(cols, rows, size)
    except ValueError as e:
        raise ValueError(f"board {text!r}: {e}") from None


def _dictionary_name(text: str) -> str:
    """A dictionary as written in a board spec: OpenCV's name, any case, DICT_ optional."""
    name = text.strip().upper()
    name = name if name.startswith("DICT_") else "DICT_" + name
    for known in DICTIONARIES:
        if known.upper() == name:
            return known
    return text


def read_kalibr_target(path: str) -> Board:
    """A Kalibr target YAML file as a Board: ``aprilgrid`` (tagCols, tagRows, tagSize,
    tagSpacing), ``checkerboard`` (targetCols, targetRows: inner corners; rowSpacingMeters) or
    ``circlegrid`` (targetCols, targetRows, spacingMeters, asymmetricGrid)."""
    from axbycz.io.result_files import yaml_module
    if not os.path.isfile(path):
        raise DataFormatError(f"{path}: no such target file")
    with open(path, encoding="utf-8") as f:
        doc = yaml_module().safe_load(f)
    if not isinstance(doc, dict) or "target_type" not in doc:
        raise DataFormatError(f"{path}: not a Kalibr target file (no target_type)")
    kind = str(doc["target_type"]).strip("'\"")
    need = {"aprilgrid": ("tagCols", "tagRows", "tagSize", "tagSpacing"),
            "checkerboard": ("targetCols", "targetRows", "rowSpacingMeters"),
            "circlegrid": ("targetCols", "targetRows", "spacingMeters")}.get(kind)
    if need is None:
        raise DataFormatError(f"{path}: target_type {kind!r}: expected aprilgrid, checkerboard or circlegrid")
    missing = [k for k in need if k not in doc]
    if missing:
        raise DataFormatError(f"{path}: a {kind} target needs {', '.join(missing)}")
    try:
        if kind == "aprilgrid":
            return Board.aprilgrid(int(doc["tagCols"]), int(doc["tagRows"]), float(doc["tagSize"]),
                                   float(doc["tagSpacing"]))
        if kind == "checkerboard":
            return Board.chessboard(int(doc["targetCols"]), int(doc["targetRows"]), float(doc["rowSpacingMeters"]))
        return Board.circles(int(doc["targetCols"]), int(doc["targetRows"]), float(doc["spacingMeters"]),
                             asymmetric=bool(doc.get("asymmetricGrid", False)))
    except (TypeError, ValueError) as exc:
        raise DataFormatError(f"{path}: {exc}") from None


@dataclass(frozen=True)
class ImageCorners:
    """The board points found in one image: ``ids`` (k,) into ``Board.points``, ``uv`` (k, 2) px."""

    name: str
    ids: np.ndarray
    uv: np.ndarray


@dataclass
class Observations:
    """Detections of ``board`` in a sequence of images, in image order.

    ``images``: the images where the board was found; ``missing``: the names of those where it
    was not (with the reason); ``size``: (width, height) px of the images (None if unknown);
    ``notes``: what the detection decided; ``order``: the names of all images in order, found or
    not (the order the arms' poses follow)."""

    board: Board
    images: list
    missing: list = field(default_factory=list)
    size: tuple | None = None
    notes: list = field(default_factory=list)
    order: list = field(default_factory=list)

    @property
    def names(self) -> list:
        return [im.name for im in self.images]

    def points(self, i: int) -> np.ndarray:
        """(k, 3) target points of image ``i``."""
        return self.board.points[self.images[i].ids]

    def __len__(self) -> int:
        return len(self.images)


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def image_files(folder: str) -> list:
    """The image files of ``folder`` in natural order (img2 before img10)."""
    if not os.path.isdir(folder):
        raise DataFormatError(f"{folder}: not a folder of images")
    names = [f for f in os.listdir(folder) if f.lower().endswith(IMAGE_EXTENSIONS)]
    if not names:
        raise DataFormatError(f"{folder}: no image files ({', '.join(IMAGE_EXTENSIONS)})")
    return [os.path.join(folder, f) for f in sorted(names, key=_natural_key)]


def _gray(image, name: str) -> np.ndarray:
    import cv2

    if isinstance(image, (str, os.PathLike)):
        img = cv2.imread(os.fspath(image), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise DataFormatError(f"{image}: not an image OpenCV can read")
        return img
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image {name}: expected a gray or colour image array, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = cv2.normalize(img.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def _sample(gray: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Mean intensity in a 3x3 neighbourhood of each pixel position (nan outside the image)."""
    h, w = gray.shape
    out = np.full(len(uv), np.nan)
    for n, (u, v) in enumerate(np.rint(uv).astype(int)):
        if 1 <= u < w - 1 and 1 <= v < h - 1:
            out[n] = gray[v - 1:v + 2, u - 1:u + 2].mean()
    return out


def _handedness(P: np.ndarray, uv: np.ndarray) -> float:
    """Sign of the board -> image map at the board's centre: positive when the board's z axis
    points away from the camera (its printed side seen from the front)."""
    import cv2

    H, _ = cv2.findHomography(P, uv)
    if H is None:
        return 0.0
    c = P.mean(axis=0)
    d = 1e-3 * max(np.ptp(P[:, 0]), np.ptp(P[:, 1]))
    q = cv2.perspectiveTransform(np.array([c, c + [d, 0], c + [0, d]]).reshape(-1, 1, 2), H).reshape(-1, 2)
    a, b = q[1] - q[0], q[2] - q[0]
    return float(a[0] * b[1] - a[1] * b[0])


def _grid_orders(uv: np.ndarray, cols: int, rows: int) -> list:
    """The four row-major orders of a cols x rows grid of detections: as found, a half turn,
    rows reversed, columns reversed (OpenCV returns any of them)."""
    g = uv.reshape(rows, cols, 2)
    return [g, g[::-1, ::-1], g[::-1, :], g[:, ::-1]]


def _oriented(gray: np.ndarray, board: Board, uv: np.ndarray) -> tuple:
    """(the grid's points in the board's order or None, why not).  Of the orders OpenCV may
    return, the board seen from its printed side (z away from the camera: right-handed in the
    image) leaves two, a half turn apart; of those, the one whose inner squares are dark where
    i + j is even (the square diagonally outside corner 0 black) is the board's order
    (chessboards; boards that look the same after a half turn keep OpenCV's choice)."""
    P = board.points[:, :2]
    cands = [g.reshape(-1, 2) for g in _grid_orders(uv, int(board.cols), int(board.rows))]
    cands = [c for c in cands if _handedness(P, c) > 0]
    if not cands:
        return None, "the board's corners could not be ordered"
    if board.kind != "chessboard" or board.half_turn_ambiguous:
        return cands[0], ""
    # the inner squares' colours: square (i, j) between corners (i, j) and (i+1, j+1) is black
    # when i + j is even; a half turn of the order flips that pattern (cols + rows odd)
    cols, rows = int(board.cols), int(board.rows)
    best = None
    for cand in cands:
        g = cand.reshape(rows, cols, 2)
        centres = 0.25 * (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:])
        level = _sample(gray, centres.reshape(-1, 2)).reshape(rows - 1, cols - 1)
        j, i = np.mgrid[0:rows - 1, 0:cols - 1]
        even = (i + j) % 2 == 0
        contrast = float(np.nanmean(level[~even]) - np.nanmean(level[even]))
        if np.isfinite(contrast) and (best is None or contrast > best[0]):
            best = (contrast, cand)
    if best is None or best[0] <= 0:
        return None, "the board's origin (the corner next to a black corner square) could not be told"
    return best[1], ""


def _detect_one(gray: np.ndarray, board: Board):
    import cv2

    if board.kind == "chessboard":
        size = (int(board.cols), int(board.rows))
        found, c = cv2.findChessboardCorners(gray, size, None,
                                             cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            found, c = cv2.findChessboardCornersSB(gray, size, None,
                                                   cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                return None, "the chessboard was not found"
            uv = c.reshape(-1, 2).astype(float)
        else:
            uv = c.reshape(-1, 2).astype(float)
            spacing = np.min(np.linalg.norm(np.diff(uv.reshape(size[1], size[0], 2), axis=1), axis=-1))
            win = int(np.clip(0.4 * spacing, 2, 11))
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            uv = cv2.cornerSubPix(gray, uv.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1),
                                  crit).reshape(-1, 2).astype(float)
        uv, why = _oriented(gray, board, uv)
        return ((np.arange(len(uv)), uv), "") if uv is not None else (None, why)
    if board.kind == "circles":
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
        found, c = cv2.findCirclesGrid(gray, (int(board.cols), int(board.rows)), flags=flags)
        if not found:
            return None, "the circle grid was not found"
        uv = c.reshape(-1, 2).astype(float)
        if board.asymmetric:          # OpenCV's order is the board's; it must be seen from the front
            ok = _handedness(board.points[:, :2], uv) > 0
            return ((np.arange(len(uv)), uv), "") if ok else (None, "the circle grid is seen mirrored")
        uv, why = _oriented(gray, board, uv)
        return ((np.arange(len(uv)), uv), "") if uv is not None else (None, why)
    if board.kind == "aprilgrid":
        return _detect_aprilgrid(gray, board)
    if board.kind == "marker":
        return _detect_marker(gray, board)
    det = cv2.aruco.CharucoDetector(board.cv_board())
    corners, ids, _, _ = det.detectBoard(gray)
    if ids is None or len(ids) < 4:
        return None, f"{0 if ids is None else len(ids)} ChArUco corners found (at least 4 needed)"
    return (ids.ravel().astype(int), corners.reshape(-1, 2).astype(float)), ""


def _aprilgrid_tags(gray: np.ndarray, spacing: float = 0.3, refine: bool = True) -> tuple:
    """(ids (k,), corners (k, 4, 2) px in OpenCV's order) of the AprilTag 36h11 tags with a
    two-bit black border (Kalibr's) in ``gray``.  ``refine``: each corner moved to the saddle
    where the tag meets the grid's corner square (cv2.cornerSubPix; its half-window SADDLE_WINDOW
    of the distance to the nearest other edge, the tag's border or the gap, so that no other
    corner is in reach): the marker detector's own corners, fitted to a contour that the corner
    squares join, are off by 1-2 px on rendered grids, the saddles by 0.06 px RMS at Kalibr's
    spacing 0.3 (at 0.2, where the gap is as narrow as the border, some converge elsewhere: the
    pixel fit's corner outlier rule leaves those out)."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.markerBorderBits = 2
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    corners, ids, _ = det.detectMarkers(gray)
    if ids is None:
        return np.zeros(0, dtype=int), np.zeros((0, 4, 2))
    quads = np.asarray(corners, dtype=float).reshape(-1, 4, 2)
    if refine:
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        for q in quads:
            side = float(np.min(np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1)))
            win = int(np.clip(round(SADDLE_WINDOW * min(TAG_BORDER, spacing) * side), 2, 11))
            q[:] = cv2.cornerSubPix(gray, q.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1),
                                    crit).reshape(4, 2)
    return ids.ravel().astype(int), quads


def _markers(gray: np.ndarray, dictionary: str) -> tuple:
    """(ids (k,), corners (k, 4, 2) px, OpenCV's order) of ``dictionary``'s markers in ``gray``
    (one-bit borders, corners refined to sub-pixel)."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)
    corners, ids, _ = det.detectMarkers(gray)
    if ids is None:
        return np.zeros(0, dtype=int), np.zeros((0, 4, 2))
    return ids.ravel().astype(int), np.asarray(corners, dtype=float).reshape(-1, 4, 2)


def _detect_marker(gray: np.ndarray, board: Board):
    """The one marker's four corners (points 0..3); not found where its id is absent or seen twice."""
    ids, corners = _markers(gray, str(board.dictionary))
    mine = np.flatnonzero(ids == board.marker_id)
    if len(mine) != 1:
        return None, (f"marker {board.marker_id} of {board.dictionary} " +
                      ("not found" + (f" (ids seen: {sorted(set(ids.tolist()))[:10]})" if len(ids) else "")
                       if not len(mine) else f"seen {len(mine)} times"))
    return (np.arange(4), corners[mine[0]]), ""


def _detect_aprilgrid(gray: np.ndarray, board: Board):
    """An AprilGrid's tag corners as board points (4 id + Kalibr's corner index); at least two
    tags; a tag id beyond cols x rows means the grid is larger than the board says."""
    ids, corners = _aprilgrid_tags(gray, board.spacing)
    n_tags = board.cols * board.rows
    if len(ids) and ids.max() >= n_tags:
        raise DataFormatError(f"tag id {int(ids.max())} seen, but {board.spec()} has tags 0..{n_tags - 1}: the grid "
                              f"has more tags (check tagCols and tagRows)")
    once = np.array([np.sum(ids == t) == 1 for t in ids], dtype=bool)   # a tag seen twice: neither is used
    ids, corners = ids[once], corners[once]
    if len(ids) < 2:
        return None, f"{len(ids)} AprilGrid tag(s) found once (at least 2 needed)"
    offset = np.array([dr * 2 * board.cols + dc for dr, dc in _APRILGRID_CORNER])
    base = (ids // board.cols) * 4 * board.cols + (ids % board.cols) * 2
    point = (base[:, None] + offset[None, :]).ravel()
    uv = corners.reshape(-1, 2)
    by_point = np.argsort(point)
    return (point[by_point], uv[by_point]), ""


def detect(images, board: Board, names=None, progress=None) -> Observations:
    """Find ``board`` in each image: a folder (its image files in natural order), a list of
    files, or a list of arrays (gray or BGR); ``names`` for arrays (default ``image_<i>``);
    ``progress(done, total)`` called after each image.

    First a quick look (:func:`shows`) at the first PROBE_IMAGES images: where none shows the
    board but one of its neighbours (:func:`neighbour_boards`: the next sizes, a ChArUco board's
    other dictionaries) that is not a part of it is in them, DataFormatError names that board
    before any detection (the detector needs every corner, so a board larger than the one given
    is never found on it; a smaller one may be a partial view, and is not taken as evidence)."""
    if isinstance(images, (str, os.PathLike)):
        images = image_files(os.fspath(images))
    images = list(images)
    if names is None:
        names = [os.path.basename(os.fspath(im)) if isinstance(im, (str, os.PathLike)) else f"image_{i}"
                 for i, im in enumerate(images)]
    if len(names) != len(images):
        raise ValueError(f"{len(names)} names for {len(images)} images")
    first = [_gray(im, name) for im, name in zip(images[:PROBE_IMAGES], names[:PROBE_IMAGES])]
    if first and not any(shows(g, board) for g in first):
        _name_the_board(board, first, len(images))
    found, missing, size = [], [], None
    for k, (im, name) in enumerate(zip(images, names)):
        gray = first[k] if k < len(first) else _gray(im, name)
        s = (gray.shape[1], gray.shape[0])
        if size is None:
            size = s
        elif s != size:
            raise DataFormatError(f"image {name} is {s[0]}x{s[1]} px, the first image {size[0]}x{size[1]}: "
                                  f"one camera's images have one size")
        out, why = _detect_one(gray, board)
        if out is None:
            missing.append((name, why))
        else:
            found.append(ImageCorners(name, *out))
        if progress is not None:
            progress(k + 1, len(images))
    notes = []
    if board.half_turn_ambiguous:
        notes.append(f"the board {board.spec()} looks the same after a half turn: its origin may be taken at "
                     f"the opposite corner in some images (a chessboard with cols + rows odd, e.g. 9x6, or an "
                     f"asymmetric circle grid avoids it)")
    return Observations(board, found, missing, size, notes, list(names))


def neighbour_boards(board: Board) -> list:
    """Boards a user may have meant: the sizes one row or column off (and transposed, for a
    ChArUco board or a circle grid: a chessboard is found either way round), and for ChArUco the
    same board with each other dictionary."""
    out = []
    for dc in (-1, 0, 1):
        for dr in (-1, 0, 1):
            for c, r in ((board.cols + dc, board.rows + dr), (board.rows + dr, board.cols + dc)):
                if c < 2 or r < 2 or (c, r) == (board.cols, board.rows):
                    continue
                if board.kind == "chessboard" and (r, c) == (board.cols, board.rows):
                    continue
                b = dataclasses.replace(board, cols=c, rows=r)
                if b not in out:
                    out.append(b)
    if board.kind == "charuco":
        out += [dataclasses.replace(board, dictionary=d) for d in DICTIONARIES if d != board.dictionary]
    if board.kind == "aprilgrid":
        return []                       # its tags are found whatever their number: any size shows them
    if board.kind == "marker":          # the same side with another dictionary (its id as given)
        return [dataclasses.replace(board, dictionary=d) for d in DICTIONARIES if d != board.dictionary]
    return out


def shows(gray: np.ndarray, board: Board) -> bool:
    """``board`` is in the image (a quick look: at most 1000 px wide, no sub-pixel refinement)."""
    import cv2

    scale = min(1.0, 1000.0 / max(gray.shape))
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else gray
    if board.kind == "chessboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        return bool(cv2.findChessboardCorners(small, (int(board.cols), int(board.rows)), None, flags)[0])
    if board.kind == "circles":
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
        return bool(cv2.findCirclesGrid(small, (int(board.cols), int(board.rows)), flags=flags)[0])
    if board.kind == "aprilgrid":
        return len(_aprilgrid_tags(small, refine=False)[0]) >= 2
    if board.kind == "marker":
        return bool(np.any(_markers(small, str(board.dictionary))[0] == board.marker_id))
    _, ids, _, _ = cv2.aruco.CharucoDetector(board.cv_board()).detectBoard(small)
    return ids is not None and len(ids) >= 4


def _part_of(small: Board, board: Board) -> bool:
    """``small``'s grid fits inside ``board``'s (either way round): an image showing only part of
    ``board`` may show all of ``small``, so finding it is no evidence of a wrong board."""
    return small.kind == board.kind and ((small.cols <= board.cols and small.rows <= board.rows)
                                         or (small.cols <= board.rows and small.rows <= board.cols))


def _name_the_board(board: Board, grays: list, total: int) -> None:
    """Raise DataFormatError naming the neighbour of ``board`` that ``grays`` (the first images,
    none showing ``board``) show in the most of them, if any does."""
    best, count = None, 0
    for b in neighbour_boards(board):
        if _part_of(b, board):              # a part of the board given may be all an image shows
            continue
        n = sum(shows(g, b) for g in grays)
        if n > count:
            best, count = b, n
            if n == len(grays):
                break
    if best is None:
        return
    from axbycz.findings import Finding, Fix
    raise DataFormatError(Finding(
        "the board {given} is in none of the first {k} of {total} images, but {found} is (in {count} of them): "
        "{fix}", kind="refusal", code="wrong-board", given=board.spec(), k=len(grays), total=total,
        found=best.spec(), count=count,
        fixes=(Fix("board", best.spec(), python=f"board=parse_board({best.spec()!r})",
                   cli=f"--board {best.spec()}"),)))


def read_corners(path: str, board: Board, size: tuple | None = None) -> Observations:
    """Detections from a CSV with a header ``image, point_id, u, v`` (pixels, OpenCV's
    convention; one row per point found; images in order of first appearance)."""
    from axbycz.io.csv_dialect import csv_rows

    if not os.path.isfile(path):
        raise DataFormatError(f"{path}: no such corners file")
    table, notes = csv_rows(path)
    if not table:
        raise DataFormatError(f"{path}: empty (a corners file has a header image, point_id, u, v)")
    header = table[0][1]
    rows, lines = [r for _, r in table[1:]], [ln for ln, _ in table[1:]]
    need = ("image", "point_id", "u", "v")
    col = {h.strip().lower(): k for k, h in enumerate(header)}
    miss = [c for c in need if c not in col]
    if miss:
        raise DataFormatError(f"{path}: missing column(s) {', '.join(miss)} (a corners file has image, point_id, u, v)")
    order: list = []
    by_image: dict = {}
    M = board.n_points
    for r, line in zip(rows, lines):
        if len(r) != len(header):
            raise DataFormatError(f"{path}, line {line}: {len(r)} fields, the header has {len(header)}")
        name = r[col["image"]].strip()
        try:
            pid = int(r[col["point_id"]])
            u, v = float(r[col["u"]]), float(r[col["v"]])
        except ValueError:
            raise DataFormatError(f"{path}, line {line}: point_id must be an integer and u, v numbers") from None
        if not 0 <= pid < M:
            raise DataFormatError(f"{path}, line {line}: point_id {pid} is not a point of {board.spec()} (0..{M - 1})")
        if not (np.isfinite(u) and np.isfinite(v)):
            raise DataFormatError(f"{path}, line {line}: u, v must be finite")
        if name not in by_image:
            order.append(name)
            by_image[name] = {}
        if pid in by_image[name]:
            raise DataFormatError(f"{path}, line {line}: point {pid} of image {name!r} given twice")
        by_image[name][pid] = (u, v)
    if not order:
        raise DataFormatError(f"{path}: no corners")
    ims = []
    for name in order:
        ids = np.array(sorted(by_image[name]))
        ims.append(ImageCorners(name, ids, np.array([by_image[name][i] for i in ids], dtype=float)))
    return Observations(board, ims, [], size, notes, list(order))


def write_corners(path: str, obs: Observations) -> None:
    """Write detections as the CSV :func:`read_corners` reads, atomically."""
    from axbycz.io.pose_files import write_atomic

    lines = ["image,point_id,u,v"]
    for im in obs.images:
        lines += [f"{im.name},{int(i)},{u!r},{v!r}" for i, (u, v) in zip(im.ids, im.uv.tolist())]
    write_atomic(path, "\n".join(lines) + "\n")
