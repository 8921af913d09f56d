"""Calibration from a camera's detections of a target: the pixels in the loop.

:func:`calibrate_from_observations` runs in two stages on one model:

1. **Poses** (the engine, every check): each image's target pose B_i by PnP (IPPE, then
   Levenberg-Marquardt refinement on its corners) through the camera's intrinsics (given, or
   OpenCV's ``calibrateCamera`` on the same images), then the pose problem of the mount on the
   one pipeline (axbycz.engine): ``eye_in_hand`` the robot-world loop ``A X B = Y`` (X =
   flange -> camera, Y = base -> target), ``eye_to_hand`` ``A X = Y B`` (X = flange -> target,
   Y = base -> camera), ``AXB=YCZ`` (camera on arm 1, target on arm 2).  Its degeneracy,
   plausibility and mistake checks apply as to poses read from a file; its outliers are
   images whose pose disagrees with the rest (left out below).
2. **Pixels** (maximum likelihood on the corners): one reprojection factor per image
   (axbycz.factors.reprojection) on the unknowns, that image's flange pose(s) as a variable
   with a prior at the reported pose (the arm's error in the model: errors in variables), and
   the intrinsics (a variable when estimated).  Three variance components, or five with arm
   2: the pixel noise (isotropic, px) and the rotation and translation noise of each arm's
   reported poses, estimated by Foerstner's variance-component iteration (each component's
   chi-square over its redundancy, from the hat matrix of the whitened Jacobian: REML to first
   order) alternating with the optimization.  Corners whose squared whitened residual exceeds
   the chi2_2 quantile ``1 - outlier_alpha / (corners)`` are left out (family-wise rate of a
   false flag ``outlier_alpha``), images left with fewer than 4 corners or more than half
   flagged too; the fit is repeated on the rest.

The covariance is the joint marginal of the unknowns and the intrinsics under the estimated
noise: 6x6 per pose in GTSAM's Pose3 tangent at the estimate (right perturbation ``T Exp(xi)``,
``xi = [rot; trans]``), 9x9 for the intrinsics in INTRINSICS order (px for fx, fy, cx, cy).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.stats import chi2

from axbycz.camera import CameraModel, calibrate_intrinsics, load_camera
from axbycz.engine import CalibrationParams, resolve_params
from axbycz.errors import DegenerateDataError
from axbycz.factors.reprojection import CHAINS, INTRINSICS, reprojection_factor
from axbycz.optimizer import optimize
from axbycz.result import CalibrationResult
from axbycz.validation import as_pose_array
from axbycz.vision import Board, Observations

__all__ = ["PROBLEMS", "ImageCalibrationResult", "calibrate_from_observations", "pnp_poses", "PnPPoses"]

#: The mounts calibrated from images (axbycz.factors.reprojection.CHAINS).
PROBLEMS = tuple(CHAINS)

#: Floors of the estimated arm noise (rad, m): far below any arm's repeatability; a component
#: that the data put at zero stays here so its prior remains a proper one.
ARM_FLOOR = (1e-7, 1e-7)
#: Floor of the pixel noise (px).
PIXEL_FLOOR = 1e-4
#: Variance-component passes at most, and their tolerance on every sigma (relative).
VCE_PASSES = 30
VCE_TOL = 1e-3
#: Rounds of flagging outlier corners at most.
OUTLIER_ROUNDS = 4
#: Pixel noise above which the detections are suspect (px): corners of a sharp board image
#: are good to a few tenths of a pixel.
PIXEL_WARN = 2.0
MIN_CORNERS = 4


@dataclass
class ImageCalibrationResult:
    """Estimates of a calibration from images and their uncertainty, indexed by name.

    ``estimates``: unknown -> gtsam.Pose3; ``camera``: the intrinsics (estimated or as given);
    ``joint_cov``: over ``parameters`` (6 rows per unknown pose, then 9 for "camera" when the
    intrinsics are estimated); ``pixel_sigma``: the estimated corner noise (px);
    ``arm_covariances``: arm pose -> 6x6 covariance of its reported poses (estimated at the pose
    stage unless given; Pose3 tangent, rotation first);
    ``image_rms``: image name -> reprojection RMS of its corners used (px); ``rms``: over all
    corners used; ``outlier_images`` (names) and ``outlier_corners`` (name -> point ids) left
    out; ``images``: the names of the images used; ``pose_result``: the pose-level fit (PnP
    poses, stage 1); ``predicted``: the fit's pixels of each used image's detected corners."""

    problem: str
    unknowns: tuple
    estimates: dict
    camera: CameraModel
    intrinsics: str
    joint_cov: np.ndarray
    pixel_sigma: float
    arm_covariances: dict
    image_rms: dict
    rms: float
    outlier_images: list
    outlier_corners: dict
    images: list
    pose_result: CalibrationResult
    iterations: int = 0
    #: image name -> (k, 2) the predicted pixels of its detected corners (in the detection's order)
    predicted: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def X(self) -> gtsam.Pose3:
        return self.estimates["X"]

    @property
    def Y(self) -> gtsam.Pose3:
        return self.estimates["Y"]

    @property
    def Z(self) -> gtsam.Pose3 | None:
        return self.estimates.get("Z")

    @property
    def parameters(self) -> tuple:
        return tuple(self.unknowns) + (("camera",) if self.intrinsics == "estimate" else ())

    def index(self, name: str) -> slice:
        start = 0
        for p in self.parameters:
            width = 9 if p == "camera" else 6
            if p == name:
                return slice(start, start + width)
            start += width
        raise KeyError(f"{self.problem} from images has no parameter {name!r}; parameters are {self.parameters}")

    def covariance(self, name: str) -> np.ndarray:
        """6x6 of an unknown pose (GTSAM Pose3 tangent, right perturbation, rotation first), or
        9x9 of "camera" (INTRINSICS order)."""
        b = self.index(name)
        return self.joint_cov[b, b].copy()

    def joint_covariance(self) -> np.ndarray:
        return self.joint_cov.copy()

    def sigmas_deg_mm(self, name: str) -> tuple:
        """1-sigma of unknown ``name``: (rotation about x, y, z in deg, translation x, y, z in mm)."""
        s = np.sqrt(np.diag(self.covariance(name)))
        return np.degrees(s[:3]), 1e3 * s[3:]

    def camera_sigmas(self) -> dict:
        """1-sigma of each intrinsic (INTRINSICS names; px for fx, fy, cx, cy)."""
        s = np.sqrt(np.diag(self.covariance("camera")))
        return dict(zip(INTRINSICS, s.tolist()))


# ----------------------------------------------------------------------------- stage 1: poses
@dataclass
class PnPPoses:
    """Per image: ``B`` (N, 4, 4) the target in the camera frame (NaN where PnP failed),
    ``unit_cov`` (N, 6, 6) its covariance per unit pixel variance, ``(J^T J)^-1`` with J the
    corners' pixel Jacobian (GTSAM Pose3 tangent of B, right perturbation, rotation first),
    ``sq`` (N,) the sum of squared pixel residuals, ``corners`` (N,) the corners used."""

    B: np.ndarray
    unit_cov: np.ndarray
    sq: np.ndarray
    corners: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return np.isfinite(self.B[:, 0, 0])

    def pixel_sigma(self, idx) -> float:
        """The corners' noise (px, per coordinate) from the PnP residuals of images ``idx``."""
        dof = float(np.sum(2 * self.corners[idx] - 6))
        return float(np.sqrt(np.sum(self.sq[idx]) / dof)) if dof > 0 else float("nan")


def pnp_poses(obs: Observations, camera: CameraModel) -> PnPPoses:
    """Each image's target pose by PnP: IPPE on the planar board, refined by
    Levenberg-Marquardt on its corners."""
    import cv2

    from axbycz.factors.reprojection import reprojection_error

    n = len(obs.images)
    out = PnPPoses(np.full((n, 4, 4), np.nan), np.full((n, 6, 6), np.nan), np.zeros(n), np.zeros(n, int))
    ident = gtsam.Pose3()
    for i, im in enumerate(obs.images):
        if len(im.ids) < MIN_CORNERS:
            continue
        P = obs.points(i).astype(np.float64)
        uv = im.uv.astype(np.float64)
        planar = np.ptp(P[:, 2]) < 1e-9
        ok, rvec, tvec = cv2.solvePnP(P, uv, camera.K, camera.dist,
                                      flags=cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(P, uv, camera.K, camera.dist, rvec, tvec)
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        if np.any(P @ T[:3, :3].T[:, 2] + T[2, 3] <= 0):
            continue
        H: list = []
        e = reprojection_error([ident], [gtsam.Pose3(T)], camera.params, P, uv, H)
        info = H[1].T @ H[1]
        if np.linalg.cond(info) > 1e12:
            continue
        out.B[i], out.unit_cov[i] = T, np.linalg.inv(info)
        out.sq[i], out.corners[i] = float(e @ e), len(P)
    return out


def _pose_fit(problem: str, A, B, C, options: dict) -> CalibrationResult:
    """The pose stage on the engine; its refusals say what they mean for images (the sensor's
    rows are the images, its scale the board's size, an inverted pose the other mount)."""
    from axbycz.calibration import calibrate, calibrate_axyb
    from axbycz.errors import ImplausibleDataError
    from axbycz.handeye import robot_world

    try:
        if problem == "eye_in_hand":
            return robot_world(A, B, **options)
        if problem == "eye_to_hand":
            return calibrate_axyb(A, B, **options)
        return calibrate(A, B, C, **options)
    except ImplausibleDataError as exc:
        hint = _image_hint(problem, exc.cause, A, B)
        if hint is None:
            raise
        raise ImplausibleDataError(f"{hint} (the pose stage, on each image's PnP pose: {exc})", cause=exc.cause,
                                   factor=exc.factor, findings=exc.findings) from None


def _image_hint(problem: str, cause: str | None, A, B) -> str | None:
    """What a pose-level mistake means for a calibration from images, or None."""
    from axbycz.engine import loop_misfit

    if cause is None:
        return None
    if cause.startswith("shift B"):
        return ("the images look shifted by one against the arm's poses (an image missing, a pose row too many "
                "or a header row read as data): match them by name (image_names=, CLI --image-column) or fix "
                "the rows")
    if cause.startswith("scale B"):
        return "the board's size looks off (the fit wants its points scaled): check the board's square size"
    if cause in ("invert A", "invert B") and problem in ("eye_in_hand", "eye_to_hand"):
        other = "eye_to_hand" if problem == "eye_in_hand" else "eye_in_hand"
        misfit = loop_misfit("AX=YB" if other == "eye_to_hand" else "AXB=Y", {"A": A, "B": B})
        if misfit <= 1.0:
            what = ("a fixed camera and the board on the flange" if other == "eye_to_hand"
                    else "the camera on the flange and a fixed board")
            return (f"the images fit {what}, not problem={problem!r}: pass problem={other!r} "
                    f"(CLI --mount {other})")
    return None


# ----------------------------------------------------------------------------- stage 2: pixels
@dataclass
class _PixelProblem:
    problem: str
    obs: Observations
    used: list                       # image indices in the fit
    arms: dict                       # "A"/"C" -> (N, 4, 4) reported
    keep: dict                       # image index -> bool mask of its corners used
    intrinsics: str
    arm_covs: dict                   # "A"/"C" -> (N, 6, 6) prior covariance of each reported pose


def _keys(problem: str, n: int) -> dict:
    unknowns = _unknowns(problem)
    keys = {u: gtsam.symbol(u.lower(), 0) for u in unknowns}
    keys["camera"] = gtsam.symbol("k", 0)
    for arm in _arms(problem):
        for i in range(n):
            keys[(arm, i)] = gtsam.symbol(arm.lower(), i)
    return keys


def _unknowns(problem: str) -> tuple:
    return ("X", "Y", "Z") if problem == "AXB=YCZ" else ("X", "Y")


def _arms(problem: str) -> tuple:
    return ("A", "C") if problem == "AXB=YCZ" else ("A",)


def _graph(pp: _PixelProblem, keys: dict, sig: dict, k_fixed: np.ndarray, loss: str | None) -> tuple:
    """(graph, row blocks: component -> list of row slices in the linearized graph's order)."""
    g = gtsam.NonlinearFactorGraph()
    blocks: dict = {"px": []}
    row = 0
    for i in pp.used:
        im = pp.obs.images[i]
        m = pp.keep[i]
        P, uv = pp.obs.points(i)[m], im.uv[m]
        base = gtsam.noiseModel.Isotropic.Sigma(2 * len(P), sig["px"])
        noise = base if loss is None else gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(1.345), base)
        var = {u: keys[u] for u in _unknowns(pp.problem)}
        var.update({arm: keys[(arm, i)] for arm in _arms(pp.problem)})
        g.add(reprojection_factor(pp.problem, var, {}, P, uv, noise,
                                  keys["camera"] if pp.intrinsics == "estimate" else k_fixed))
        blocks["px"].append(slice(row, row + 2 * len(P)))
        row += 2 * len(P)
    for arm in _arms(pp.problem):
        for i in pp.used:
            prior: gtsam.noiseModel.Base = gtsam.noiseModel.Gaussian.Covariance(pp.arm_covs[arm][i])
            if loss is not None:
                prior = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.345), prior)
            g.add(gtsam.PriorFactorPose3(keys[(arm, i)], gtsam.Pose3(pp.arms[arm][i]), prior))
    return g, blocks


def _redundancy(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, blocks: dict) -> dict:
    """Component -> (whitened chi-square, redundancy) at ``values`` (Gaussian graph)."""
    from scipy.linalg import cho_factor, solve_triangular

    A, b = graph.linearize(values).jacobian()
    L, _ = cho_factor(A.T @ A, lower=True)
    W = solve_triangular(L, A.T, lower=True)           # h_i = a_i^T (A^T A)^-1 a_i = |L^-1 a_i|^2
    h = np.einsum("ij,ij->j", W, W)
    out = {}
    for c, sls in blocks.items():
        idx = np.concatenate([np.arange(s.start, s.stop) for s in sls]) if sls else np.zeros(0, int)
        out[c] = (float(np.sum(b[idx] ** 2)), float(np.sum(1.0 - h[idx])))
    return out


def _fit(pp: _PixelProblem, keys: dict, values: gtsam.Values, sig: dict, k_fixed, loss) -> tuple:
    """Alternate optimization and variance components; (values, sig, graph, iterations)."""
    its = 0
    graph = None
    for _ in range(VCE_PASSES):
        graph, blocks = _graph(pp, keys, sig, k_fixed, loss)
        out = optimize(graph, values, max_iterations=100)
        values, its = out.values, its + out.iterations
        if loss is not None:
            return values, sig, graph, its
        red = _redundancy(graph, values, blocks)
        new = {}
        for c, (omega, r) in red.items():
            s2 = sig[c] ** 2 * omega / r if r > 1e-6 else sig[c] ** 2
            new[c] = max(float(np.sqrt(s2)), PIXEL_FLOOR)
        moved = abs(new["px"] - sig["px"]) / max(new["px"], sig["px"])
        sig = new
        if moved < VCE_TOL:
            break
    graph, _ = _graph(pp, keys, sig, k_fixed, None)
    out = optimize(graph, values, max_iterations=100)
    return out.values, sig, graph, its + out.iterations


def _corner_residuals(pp: _PixelProblem, values: gtsam.Values, keys: dict, k_fixed) -> dict:
    """Image index -> (M, 2) residuals (px) of all its corners at ``values``."""
    from axbycz.factors.reprojection import reprojection_error

    k = values.atVector(keys["camera"]) if pp.intrinsics == "estimate" else k_fixed
    left, right = CHAINS[pp.problem]
    out = {}
    for i in pp.used:
        pose = {u: values.atPose3(keys[u]) for u in _unknowns(pp.problem)}
        pose.update({arm: values.atPose3(keys[(arm, i)]) for arm in _arms(pp.problem)})
        im = pp.obs.images[i]
        e = reprojection_error([pose[n] for n in left], [pose[n] for n in right], k, pp.obs.points(i), im.uv)
        out[i] = e.reshape(-1, 2)
    return out


def _arm_residuals(pp: _PixelProblem, values: gtsam.Values, keys: dict) -> dict:
    """Image index -> the largest squared whitened residual (6 dof) of its arms' priors."""
    out = {}
    for i in pp.used:
        w = 0.0
        for arm in _arms(pp.problem):
            e = gtsam.Pose3.Logmap(gtsam.Pose3(pp.arms[arm][i]).between(values.atPose3(keys[(arm, i)])))
            w = max(w, float(e @ np.linalg.solve(pp.arm_covs[arm][i], e)))
        out[i] = w
    return out


def _arm_covariances(problem: str, options: dict, pose_r: CalibrationResult, n: int, rows: list) -> dict:
    """"A"/"C" -> (n, 6, 6) covariance of each image's reported pose: as given (cov_A / cov_C:
    one 6x6 or one per pose row), else the pose stage's estimate; ARM_FLOOR added to the
    diagonal (a component the data put at zero stays a proper prior)."""
    from axbycz.validation import as_covariances

    est = pose_r.noise.pose_covariances(_arms(problem))
    floor = np.diag([ARM_FLOOR[0] ** 2] * 3 + [ARM_FLOOR[1] ** 2] * 3)
    out = {}
    for arm in _arms(problem):
        given = options.get(f"cov_{arm}")
        if given is None or isinstance(given, str):
            S = est.get(arm)
            covs = np.broadcast_to(S if S is not None else np.zeros((6, 6)), (n, 6, 6))
        else:
            G = np.asarray(given, dtype=float)
            S_all = as_covariances(G, len(G), f"cov_{arm}") if G.shape != (6, 6) else None
            covs = np.broadcast_to(G, (n, 6, 6)) if S_all is None else S_all[np.asarray(rows)]
        out[arm] = np.array(covs) + floor
    return out


def _resolve_camera(camera, intrinsics, obs: Observations) -> tuple:
    if isinstance(camera, str):
        camera = load_camera(camera)
    if intrinsics is None:
        intrinsics = "fixed" if camera is not None else "estimate"
    if intrinsics not in ("fixed", "estimate"):
        raise ValueError(f"intrinsics must be 'fixed' or 'estimate', got {intrinsics!r}")
    notes = []
    if camera is None:
        if obs.size is None:
            raise ValueError("the intrinsics are estimated from the images, which needs their size: pass "
                             "camera= (a CameraModel or a camera_info / OpenCV YAML file) or observations with size")
        views = [i for i, im in enumerate(obs.images) if len(im.ids) >= MIN_CORNERS]
        camera, rms = calibrate_intrinsics([obs.points(i) for i in views], [obs.images[i].uv for i in views],
                                           obs.size)
        notes.append(f"intrinsics initialized by OpenCV's calibrateCamera on the {len(views)} images "
                     f"(RMS {rms:.3f} px)")
    elif not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel or a camera file path, got {type(camera).__name__}")
    return camera, intrinsics, notes


def _match(A, C, obs: Observations, image_names, problem: str) -> tuple:
    """(image index -> pose row) of the images found."""
    A = as_pose_array(A, "A")
    if problem == "AXB=YCZ":
        if C is None:
            raise ValueError("AXB=YCZ from images needs C (base2 -> flange2 per image)")
        C = as_pose_array(C, "C")
        if len(C) != len(A):
            raise ValueError(f"A has {len(A)} poses and C {len(C)}: one of each per image")
    elif C is not None:
        raise ValueError(f"problem {problem!r} has one arm: C is for AXB=YCZ")
    if image_names is not None:
        names = [str(n) for n in image_names]
        if len(names) != len(A):
            raise ValueError(f"{len(names)} image names for {len(A)} poses of A")
        row = {n: r for r, n in enumerate(names)}
        if len(row) != len(names):
            raise ValueError("image_names repeat a name")
        unmatched = [im.name for im in obs.images if im.name not in row]
        if unmatched:
            raise ValueError(f"image(s) {unmatched[:5]} have no pose (image_names lists the images the poses "
                             f"belong to)")
        return A, C, [row[im.name] for im in obs.images], "matched to the poses by image name"
    order = obs.order if obs.order else obs.names
    if len(order) != len(A):
        raise ValueError(f"{len(order)} images and {len(A)} poses of A: the poses are matched to the images in "
                         f"order (one pose per image, including images where the board was not found), or by "
                         f"name with image_names=")
    pos = {n: r for r, n in enumerate(order)}
    return A, C, [pos[im.name] for im in obs.images], "matched to the poses in image order"


def calibrate_from_observations(A, observations: Observations, board: Board | None = None, *,
                                problem: str = "eye_in_hand", C=None, camera=None,
                                intrinsics: str | None = None, image_names=None,
                                params: CalibrationParams | None = None, **options) -> ImageCalibrationResult:
    """X, Y (, Z) and the camera from the arms' poses and the target's detections.

    Parameters
    ----------
    A : (N, 4, 4) base1 -> flange1 per image (metres)
    observations : Observations (axbycz.vision.detect or read_corners)
    board : the target (default: the observations' board)
    problem : "eye_in_hand" (camera on the flange, target fixed: X = flange -> camera, Y = base ->
        target), "eye_to_hand" (camera fixed, target on the flange: X = flange -> target, Y = base
        -> camera) or "AXB=YCZ" (camera on arm 1, target on arm 2: X = flange1 -> camera,
        Y = base1 -> base2, Z = flange2 -> target)
    C : (N, 4, 4) base2 -> flange2 per image (AXB=YCZ)
    camera : CameraModel or a camera file (ROS camera_info or OpenCV YAML); None: estimated from
        the images (OpenCV's calibrateCamera, then jointly)
    intrinsics : "fixed" or "estimate" (default: fixed when ``camera`` is given, else estimated)
    image_names : names of the images of A's rows (default: the rows follow the images' order,
        one per image including those where the board was not found)
    params, options : as calibrate() (the pose stage's options; outlier_alpha also the corners')
    """
    if problem not in PROBLEMS:
        raise ValueError(f"problem must be one of {PROBLEMS}, got {problem!r}")
    if not isinstance(observations, Observations):
        raise TypeError("observations must be axbycz.vision.Observations (from detect() or read_corners())")
    obs = observations
    if board is not None and board != obs.board:
        raise ValueError(f"board {board.spec()} is not the observations' board {obs.board.spec()}")
    import dataclasses

    fields = {f.name for f in dataclasses.fields(CalibrationParams)}
    p = resolve_params(params, {k: v for k, v in options.items() if k in fields})
    A, C, rows, how = _match(A, C, obs, image_names, problem)
    camera, intrinsics, notes = _resolve_camera(camera, intrinsics, obs)
    notes = list(obs.notes) + [f"{len(obs.images)} images with the board, {how}"] + notes
    if obs.missing:
        notes.append(f"{len(obs.missing)} image(s) without the board, not used: " +
                     ", ".join(f"{n} ({why})" for n, why in obs.missing[:10]) +
                     (" ..." if len(obs.missing) > 10 else ""))
    pnp = pnp_poses(obs, camera)
    good = [i for i in range(len(obs.images)) if pnp.ok[i]]
    failed = [obs.images[i].name for i in range(len(obs.images)) if i not in good]
    if failed:
        notes.append(f"PnP found no pose in {len(failed)} image(s) (fewer than {MIN_CORNERS} corners, the "
                     f"target behind the camera or a degenerate view), not used: {', '.join(failed[:10])}")
    if len(good) < 3:
        raise DegenerateDataError(f"{len(good)} image(s) with a target pose: at least 3 are needed")
    arms = {"A": A[rows]} | ({"C": C[rows]} if C is not None else {})
    sel = np.array(good)
    sig = {"px": max(pnp.pixel_sigma(sel), PIXEL_FLOOR)}
    pose_options = dict(options, params=params)
    for arm in _arms(problem):
        cov = pose_options.setdefault(f"cov_{arm}", "estimate")
        if cov is not None and not isinstance(cov, str) and np.ndim(cov) == 3:
            if len(cov) != len(A):
                raise ValueError(f"cov_{arm} has {len(cov)} covariances for {len(A)} poses")
            pose_options[f"cov_{arm}"] = np.asarray(cov, dtype=float)[np.asarray(rows)][sel]
    pose_options["cov_B"] = sig["px"] ** 2 * pnp.unit_cov[sel]
    pose_r = _pose_fit(problem, arms["A"][sel], pnp.B[sel], arms["C"][sel] if "C" in arms else None,
                       pose_options)
    notes.append(f"pose stage: B from PnP with its covariance from the corners ({sig['px']:.3f} px from the PnP "
                 f"residuals), the arms' noise " + ("estimated" if any(
                     isinstance(pose_options[f"cov_{a}"], str) for a in _arms(problem)) else "as given"))
    pose_out = set(sel[pose_r.outliers].tolist())
    used = list(good)
    if pose_out:
        notes.append(f"{len(pose_out)} image(s) whose pose disagrees with the others at the pose level "
                     f"(PnP poses): {', '.join(obs.images[i].name for i in sorted(pose_out))}; judged again on "
                     f"their pixels")
    keys = _keys(problem, len(obs.images))
    values = gtsam.Values()
    for u in _unknowns(problem):
        values.insert(keys[u], pose_r.estimates[u])
    for arm in _arms(problem):
        for i in used:
            values.insert(keys[(arm, i)], gtsam.Pose3(arms[arm][i]))
    k_fixed = camera.params
    if intrinsics == "estimate":
        values.insert(keys["camera"], camera.params)
    arm_covs = _arm_covariances(problem, options, pose_r, len(obs.images), rows)
    pp = _PixelProblem(problem, obs, used, arms, {i: np.ones(len(obs.images[i].ids), bool) for i in used},
                       intrinsics, arm_covs)
    outlier_images: list = []
    iterations = 0
    n_corners = sum(len(obs.images[i].ids) for i in used)
    level = chi2.isf(min(p.outlier_alpha / max(n_corners, 1), 0.5), 2)
    arm_level = chi2.isf(min(p.outlier_alpha / max(len(used), 1), 0.5), 6)
    res = _corner_residuals(pp, values, keys, k_fixed)
    w2 = np.concatenate([np.sum(res[i] ** 2, axis=1) for i in used]) / sig["px"] ** 2
    if pose_out or np.any(w2 > level * max(1.0, np.median(w2) / chi2.median(2))):
        values, sig, graph, its = _fit(pp, keys, values, sig, k_fixed, "huber")
        iterations += its
    for _ in range(OUTLIER_ROUNDS):
        values, sig, graph, its = _fit(pp, keys, values, sig, k_fixed, None)
        iterations += its
        res = _corner_residuals(pp, values, keys, k_fixed)
        arm_w2 = _arm_residuals(pp, values, keys)
        changed = False
        for i in list(pp.used):
            flag = np.sum(res[i] ** 2, axis=1) / sig["px"] ** 2 > level
            new_keep = ~flag
            if new_keep.sum() < MIN_CORNERS or flag.sum() > 0.5 * len(flag) or arm_w2[i] > arm_level:
                pp.used.remove(i)
                for arm in _arms(problem):
                    values.erase(keys[(arm, i)])
                outlier_images.append(i)
                changed = True
            elif not np.array_equal(new_keep, pp.keep[i]):
                pp.keep[i] = new_keep
                changed = True
        if not changed:
            break
    if len(pp.used) < 3:
        raise DegenerateDataError(f"{len(pp.used)} images left for the pixel fit: at least 3 are needed")
    marg_keys = [keys[u] for u in _unknowns(problem)] + ([keys["camera"]] if intrinsics == "estimate" else [])
    joint = gtsam.Marginals(graph, values).jointMarginalCovariance(gtsam.KeyVector(marg_keys)).fullMatrix()
    joint = 0.5 * (joint + joint.T)
    estimates = {u: values.atPose3(keys[u]) for u in _unknowns(problem)}
    cam = CameraModel.from_params(values.atVector(keys["camera"]), obs.size, camera.name) \
        if intrinsics == "estimate" else camera
    image_rms = {obs.images[i].name: float(np.sqrt(np.mean(np.sum(res[i][pp.keep[i]] ** 2, axis=1))))
                 for i in pp.used}
    all_used = np.concatenate([res[i][pp.keep[i]] for i in pp.used])
    corner_out = {obs.images[i].name: obs.images[i].ids[~pp.keep[i]].tolist() for i in pp.used
                  if not pp.keep[i].all()}
    warnings = []
    if sig["px"] > PIXEL_WARN:
        warnings.append(f"the corners' noise is {sig['px']:.2f} px, more than a sharp board image gives "
                        f"(< {PIXEL_WARN:g} px): check focus, motion blur, the board's flatness and its size")
    if outlier_images:
        warnings.append(f"{len(outlier_images)} image(s) left out as outliers (most of their corners off the fit, "
                        f"or the arm's pose off its reading): "
                        f"{', '.join(obs.images[i].name for i in sorted(outlier_images)[:10])}; look at them (a "
                        f"wrong detection, or a pose that is not the image's)")
    if corner_out:
        notes.append(f"{sum(len(v) for v in corner_out.values())} corner(s) in {len(corner_out)} image(s) left out "
                     f"as outliers (chi2_2 quantile 1 - {p.outlier_alpha:g}/{n_corners})")
    st = pose_r.diagnostics.scale_test
    if st is not None and st["warned"]:
        warnings.append(f"the board's points fit better scaled by {st['factor']:.5g} ({st['z']:.3g} sigma from 1): "
                        f"its size looks off by {100 * (st['factor'] - 1):+.2g}% (a printer scales boards); "
                        f"measure the squares and give the board's true size (every translation scales with it)")
    notes += [f"pose-level fit (PnP poses): {w}" for w in pose_r.warnings
              if not (st is not None and st["warned"] and "translations fit better times" in w)]
    return ImageCalibrationResult(
        problem=problem, unknowns=_unknowns(problem), estimates=estimates, camera=cam, intrinsics=intrinsics,
        joint_cov=joint, pixel_sigma=sig["px"],
        arm_covariances={arm: pp.arm_covs[arm][pp.used[0]].copy() for arm in _arms(problem)},
        image_rms=image_rms, rms=float(np.sqrt(np.mean(np.sum(all_used ** 2, axis=1)))),
        outlier_images=[obs.images[i].name for i in sorted(outlier_images)], outlier_corners=corner_out,
        images=[obs.images[i].name for i in pp.used], pose_result=pose_r, iterations=iterations,
        predicted={obs.images[i].name: obs.images[i].uv + res[i] for i in pp.used},
        warnings=warnings, notes=notes)
