"""Images and pixel detections of a calibration target, for testing the calibration from images.

* :func:`projected_corners`: the board's points projected through a camera (OpenCV's model with
  distortion) at the target poses B (target in the camera frame), with Gaussian pixel noise;
  points behind the camera or outside the image are left out.
* :class:`Renderer`: draws the board as a camera sees it: the board's texture (black and white
  squares, a white margin) sampled along each pixel's ray (distortion included), supersampled
  and averaged (anti-aliased), then blurred and with sensor noise; the detector of
  axbycz.vision.targets then finds it as it would in a real image.
* :func:`image_scenario`: arm poses and truth of the three problems (camera on the flange and a
  fixed board; a fixed camera and the board on the flange; AXB=YCZ), visible configurations of
  the simulated cells, the board's centre where the cells put their target.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.vision.camera import CameraModel
from axbycz.planning.planner import Camera, candidate_pool
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.scenario import default_scenario
from axbycz.vision.targets import Board, ImageCorners, Observations

__all__ = ["DEFAULT_CAMERA", "projected_corners", "Renderer", "ImageScenario", "image_scenario", "write_capture"]

#: A 640 x 480 camera with moderate barrel distortion.
DEFAULT_CAMERA = CameraModel(620.0, 615.0, 322.0, 238.0, (-0.12, 0.08, 4e-4, -3e-4, -0.01), size=(640, 480))

#: What the camera sees in the simulated cells: the board within 0.45-0.8 m, its centre within
#: 12 deg of the optical axis (most views show the whole board).
VIEW = Camera(fov_deg=24.0, range_m=(0.45, 0.8), max_incidence_deg=50.0)


def projected_corners(board: Board, camera: CameraModel, B: np.ndarray, rng: np.random.Generator | None = None,
                      sigma_px: float = 0.0, names=None, margin_px: float = 2.0) -> Observations:
    """Detections of ``board`` at target poses ``B`` (N, 4, 4) with pixel noise ``sigma_px``."""
    assert camera.size is not None
    w, h = camera.size
    P = board.points
    ims = []
    for i, T in enumerate(np.asarray(B, dtype=float)):
        p = P @ T[:3, :3].T + T[:3, 3]
        ok = p[:, 2] > 1e-3
        uv = np.full((len(P), 2), np.nan)
        uv[ok] = camera.project(p[ok])
        if sigma_px > 0:
            assert rng is not None
            uv = uv + sigma_px * rng.standard_normal(uv.shape)
        ok &= (uv[:, 0] > -0.5 + margin_px) & (uv[:, 0] < w - 0.5 - margin_px) & \
            (uv[:, 1] > -0.5 + margin_px) & (uv[:, 1] < h - 0.5 - margin_px)
        ims.append(ImageCorners(names[i] if names else f"image_{i}", np.flatnonzero(ok), uv[ok]))
    return Observations(board, ims, [], camera.size, [], [im.name for im in ims])


def board_texture(board: Board, px_per_square: int = 32) -> tuple:
    """(texture uint8, metres per texture pixel, board coordinates (m) of the texture's pixel
    (0, 0) centre): black and white squares with a one-square white margin (chessboard), the
    circles on white (circles), OpenCV's drawing (ChArUco)."""
    import cv2

    s = board.square_m
    m_px = s / px_per_square
    if board.kind == "aprilgrid":
        return _aprilgrid_texture(board, px_per_square)
    if board.kind == "marker":
        return _marker_texture(board, px_per_square)
    if board.kind == "charuco":
        cols, rows = board.cols, board.rows
        img = board.cv_board().generateImage((cols * px_per_square, rows * px_per_square), marginSize=0)
        img = cv2.copyMakeBorder(img, px_per_square, px_per_square, px_per_square, px_per_square,
                                 cv2.BORDER_CONSTANT, value=255)
        # ChArUco's frame: the origin at the board's top-left corner (its points: the inner corners,
        # the first at (s, s)); the texture has a one-square margin
        origin = np.array([-s, -s]) + 0.5 * m_px
        return img, m_px, origin
    if board.kind == "chessboard":
        nx, ny = board.cols + 1, board.rows + 1           # squares
        img = np.full(((ny + 2) * px_per_square, (nx + 2) * px_per_square), 255, np.uint8)
        for j in range(ny):
            for i in range(nx):
                if (i + j) % 2 == 0:                       # square (i-1, j-1): black when i + j even
                    img[(j + 1) * px_per_square:(j + 2) * px_per_square,
                        (i + 1) * px_per_square:(i + 2) * px_per_square] = 0
        origin = np.array([-2 * s, -2 * s]) + 0.5 * m_px
        return img, m_px, origin
    P = board.points[:, :2]
    lo, hi = P.min(axis=0) - 1.5 * s, P.max(axis=0) + 1.5 * s
    W, H = (np.ceil((hi - lo) / m_px)).astype(int)
    img = np.full((H, W), 255, np.uint8)
    for x, y in P:
        c = ((x - lo[0]) / m_px, (y - lo[1]) / m_px)
        cv2.circle(img, (int(round(c[0] * 16)), int(round(c[1] * 16))), int(round(0.3 * s / m_px * 16)), 0, -1,
                   lineType=cv2.LINE_AA, shift=4)
    return img, m_px, lo               # circles drawn with their centres on pixel centres


def _marker_texture(board: Board, px: int) -> tuple:
    """One marker (one-bit border) in its y-up frame, centred, with a white margin of half its side."""
    import cv2

    px = max(px, 120)
    m_px = board.square_m / px
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(board.dictionary)))
    tag = np.flipud(cv2.aruco.generateImageMarker(d, int(board.marker_id), px, borderBits=1))
    img = cv2.copyMakeBorder(tag, px // 2, px // 2, px // 2, px // 2, cv2.BORDER_CONSTANT, value=255)
    origin = np.array([-board.square_m, -board.square_m]) + 0.5 * m_px
    return img, m_px, origin


def _aprilgrid_texture(board: Board, px: int) -> tuple:
    """Kalibr's AprilGrid drawn in its y-up frame (texture row r at y = origin + r m_px, so each
    tag is placed upside down in the array and comes out upright on the board): AprilTag 36h11
    tags with a two-bit black border, a black square of the gap's size at every tag corner, a
    one-tag white margin."""
    import cv2

    px = max(px, 100)                  # texture pixels per tag: the gap's rounding below 0.5 / px of a tag
    s, gap = board.square_m, board.square_m * board.spacing
    m_px = s / px
    g = int(round(gap / m_px))
    pitch = px + g
    W, H = board.cols * pitch - g + 2 * px, board.rows * pitch - g + 2 * px
    img = np.full((H, W), 255, np.uint8)
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    for t in range(board.cols * board.rows):
        c0, r0 = px + (t % board.cols) * pitch, px + (t // board.cols) * pitch
        img[r0:r0 + px, c0:c0 + px] = np.flipud(cv2.aruco.generateImageMarker(d, t, px, borderBits=2))
        for dr in (-g, px):
            for dc in (-g, px):
                r, c = r0 + dr, c0 + dc
                if 0 <= r and r + g <= H and 0 <= c and c + g <= W:
                    img[r:r + g, c:c + g] = 0
    origin = np.array([-s, -s]) + 0.5 * m_px
    return img, m_px, origin


class Renderer:
    """Draws a board through ``camera`` (distortion included), ``supersample`` x ``supersample``
    rays a pixel averaged."""

    def __init__(self, camera: CameraModel, supersample: int = 3):
        import cv2

        assert camera.size is not None
        self.camera = camera
        self.s = int(supersample)
        w, h = camera.size
        s = self.s
        u = (np.arange(w * s) + 0.5) / s - 0.5                # sub-pixel centres, OpenCV pixels
        v = (np.arange(h * s) + 0.5) / s - 0.5
        uu, vv = np.meshgrid(u, v)
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        xy = cv2.undistortPoints(pts, camera.K, camera.dist, None, None, None, crit).reshape(-1, 2)
        self.rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)          # (HW, 3) normalized rays
        self.shape = (h * s, w * s)

    def render(self, board: Board, B: np.ndarray, rng: np.random.Generator | None = None,
               blur_px: float = 0.6, noise: float = 2.0, background: int = 110, texture=None) -> np.ndarray:
        """The uint8 gray image of ``board`` at target pose ``B`` (4, 4)."""
        import cv2

        tex, m_px, origin = texture or board_texture(board)
        R, t = B[:3, :3], B[:3, 3]
        # the ray lambda * r meets the board plane z = 0 at P: R P + t = lambda r, P = (X, Y, 0)
        G = np.column_stack([R[:, 0], R[:, 1], t])                 # (X, Y, 1) -> lambda r
        q = self.rays @ np.linalg.inv(G).T                         # (X, Y, 1) / lambda
        wgt = q[:, 2]
        front = wgt > 1e-9
        X = np.where(front, q[:, 0] / np.where(front, wgt, 1.0), -1e9)
        Y = np.where(front, q[:, 1] / np.where(front, wgt, 1.0), -1e9)
        mx = ((X - origin[0]) / m_px).reshape(self.shape).astype(np.float32)
        my = ((Y - origin[1]) / m_px).reshape(self.shape).astype(np.float32)
        hi = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=background)
        assert self.camera.size is not None
        w, h = self.camera.size
        img = cv2.resize(hi.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        img = 30.0 + img * (200.0 / 255.0)                          # ink is not black, paper not white
        if blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_px)
        if noise > 0:
            assert rng is not None
            img = img + noise * rng.standard_normal(img.shape)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@dataclass
class ImageScenario:
    """One simulated capture: the arms' poses as reported (``A``, and ``C`` for AXB=YCZ), the true
    target poses in the camera frame ``B`` (N, 4, 4), the truth (X, Y, Z: 4x4 by name)."""

    problem: str
    A: np.ndarray
    B: np.ndarray
    truth: dict
    C: np.ndarray | None = None
    info: dict = field(default_factory=dict)


def image_scenario(n: int, rng: np.random.Generator, *, problem: str = "eye_in_hand",
                   board: Board | None = None, arm_sigma: tuple = (0.0, 0.0), view: Camera = VIEW,
                   arm: str = "ur5") -> ImageScenario:
    """n visible captures of ``board`` for ``problem`` ("eye_in_hand", "eye_to_hand", "AXB=YCZ")
    with isotropic pose noise ``arm_sigma`` = (rad, m) 1-sigma on the reported flange poses."""
    from axbycz.kinematics import Arm

    board = board or Board.chessboard(9, 6, 0.025)
    Tc = board.centre_pose()        # the cells' target frame -> the board frame
    cov = np.diag([arm_sigma[0] ** 2] * 3 + [arm_sigma[1] ** 2] * 3) if max(arm_sigma) > 0 else None

    def noisy(T):
        return gaussian_noise(T, cov, rng) if cov is not None else T.copy()

    if problem == "AXB=YCZ":
        sc = default_scenario()
        nominal = {k: gtsam.Pose3(v) for k, v in sc.truth.items()}
        q1, q2, _ = candidate_pool(sc.arm1, sc.arm2, nominal, view, max(n, 50), rng)
        A_true, C_true = sc.arm1.fk(q1[:n]), sc.arm2.fk(q2[:n])
        Z = sc.Z @ Tc
        B = np.linalg.inv(sc.X) @ np.linalg.inv(A_true) @ sc.Y @ C_true @ Z
        return ImageScenario(problem, noisy(A_true), B, {"X": sc.X, "Y": sc.Y, "Z": Z}, noisy(C_true))
    a = Arm.by_name(arm)
    if problem == "eye_in_hand":
        X = gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([0.0, 0.05, 0.06])).matrix()
        Y = gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Rz(0.4)), np.array([0.5, 0.1, 0.0])).matrix()
        # candidate_pool's AX=YB form: X' = flange -> camera, Y' = base -> target, view B'^-1
        q, _, _ = candidate_pool(a, None, {"X": gtsam.Pose3(X), "Y": gtsam.Pose3(Y)}, view, max(n, 50), rng)
        A_true = a.fk(q[:n])
        Yb = Y @ Tc
        B = np.linalg.inv(X) @ np.linalg.inv(A_true) @ Yb
        return ImageScenario(problem, noisy(A_true), B, {"X": X, "Y": Yb})
    if problem == "eye_to_hand":
        # X = flange -> target (the board on the flange, facing along the flange's z),
        # Y = base -> camera (0.7 m in front of the base, looking back and down)
        X = gtsam.Pose3(gtsam.Rot3.Rz(0.2), np.array([0.02, -0.01, 0.03])).matrix()
        Y = gtsam.Pose3(gtsam.Rot3.Ypr(0.0, 0.0, 0.0), np.array([0.45, 0.0, 0.75])).matrix()
        Y = Y @ gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.zeros(3)).matrix()      # looking down at the arm
        q, _, _ = candidate_pool(a, None, {"X": gtsam.Pose3(X), "Y": gtsam.Pose3(Y)}, view, max(n, 50), rng,
                                 mount="eye_to_hand")
        A_true = a.fk(q[:n])
        Xb = X @ Tc
        B = np.linalg.inv(Y) @ A_true @ Xb
        return ImageScenario(problem, noisy(A_true), B, {"X": Xb, "Y": Y})
    raise ValueError(f"problem must be 'eye_in_hand', 'eye_to_hand' or 'AXB=YCZ', got {problem!r}")


def write_capture(folder: str, seed: int = 0, n: int = 20, *, problem: str = "eye_in_hand", ext: str = ".png",
                  board: Board | None = None, noise: float = 2.0) -> tuple:
    """A simulated capture as a user has one: the images (``shot<i><ext>``, ".png" or ".jpg" at
    quality 90), ``robot.csv`` (columns image, A_x..A_qw: the flange pose reported with each
    image, 0.1 mrad / 0.1 mm noise) and ``truth.json`` (X, Y as 4x4, the board, the camera) in
    ``folder``; ``noise``: the sensor's noise (gray levels, 1-sigma; PNG files of noisy images
    are large).  Boards partly outside an image are drawn as the camera sees them (not found by
    a detector).  Returns (board, truth)."""
    import os

    import cv2

    from axbycz.io.pose_files import write_atomic, xyzq_from_matrix
    from axbycz.io.truth_files import write_truth

    rng = np.random.default_rng(seed)
    board = board or Board.chessboard(9, 6, 0.025)
    sc = image_scenario(n, rng, problem=problem, board=board, arm_sigma=(1e-4, 1e-4))
    renderer = Renderer(DEFAULT_CAMERA, supersample=2)
    lines = ["image,A_x,A_y,A_z,A_qx,A_qy,A_qz,A_qw"]
    params = [cv2.IMWRITE_JPEG_QUALITY, 90] if ext == ".jpg" else []
    for i, (A, B) in enumerate(zip(sc.A, sc.B)):
        name = f"shot{i:02d}{ext}"
        cv2.imwrite(os.path.join(folder, name), renderer.render(board, B, rng, noise=noise), params)
        lines.append(name + "," + ",".join(repr(float(v)) for v in xyzq_from_matrix(A)))
    write_atomic(os.path.join(folder, "robot.csv"), "\n".join(lines) + "\n")
    write_truth(os.path.join(folder, "truth.json"), sc.truth["X"], sc.truth["Y"], data="robot.csv",
                problem=problem, board=board.spec(), camera=DEFAULT_CAMERA.params.tolist(), seed=seed, n=n)
    return board, sc.truth
