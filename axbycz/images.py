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

import dataclasses
import os
from dataclasses import dataclass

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
from axbycz.image_result import ImageCalibrationResult
from axbycz.pnp import MIN_CORNERS, PnPPoses, pnp_poses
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


# ----------------------------------------------------------------------------- stage 1: poses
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
    held: dict                       # intrinsics held (name -> value) while the others are estimated

    @property
    def free(self) -> np.ndarray:
        """Indices (INTRINSICS order) of the intrinsics in the camera variable."""
        return np.array([j for j, n in enumerate(INTRINSICS) if n not in self.held])

    def intrinsics_of(self, values: gtsam.Values, keys: dict, k_fixed: np.ndarray) -> np.ndarray:
        """The (9,) intrinsics at ``values``."""
        if self.intrinsics != "estimate":
            return k_fixed
        k = k_fixed.copy()
        k[self.free] = np.asarray(values.atVector(keys["camera"]))
        return k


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
                                  keys["camera"] if pp.intrinsics == "estimate" else k_fixed,
                                  pp.held if pp.intrinsics == "estimate" else None))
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

    k = pp.intrinsics_of(values, keys, k_fixed)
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


def _resolve_camera(camera, intrinsics, obs: Observations, fix_k3: bool = False) -> tuple:
    if isinstance(camera, str):
        camera = load_camera(camera)
    if intrinsics is None:
        intrinsics = "estimate"
    if intrinsics not in ("fixed", "estimate"):
        raise ValueError(f"intrinsics must be 'fixed' or 'estimate', got {intrinsics!r}")
    notes = []
    if camera is None:
        if obs.size is None:
            raise ValueError("the intrinsics are estimated from the images, which needs their size: pass "
                             "camera= (a CameraModel or a camera_info / OpenCV YAML file) or observations with size")
        views = [i for i, im in enumerate(obs.images) if len(im.ids) >= MIN_CORNERS]
        camera, rms = calibrate_intrinsics([obs.points(i) for i in views], [obs.images[i].uv for i in views],
                                           obs.size, fix_k3=fix_k3)
        notes.append(f"intrinsics initialized by OpenCV's calibrateCamera on the {len(views)} images "
                     f"(RMS {rms:.3f} px)")
    elif not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel or a camera file path, got {type(camera).__name__}")
    if camera.size is not None and obs.size is not None and tuple(camera.size) != tuple(obs.size):
        raise ValueError(f"the camera's intrinsics are for {camera.size[0]}x{camera.size[1]} px images, these are "
                         f"{obs.size[0]}x{obs.size[1]}: intrinsics scale with the resolution (give the camera "
                         f"file of this resolution)")
    if intrinsics == "fixed":
        notes.append("intrinsics held fixed as given: their uncertainty is not in the covariance (intrinsics="
                     "'estimate' refines them with the poses)")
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
        if len(set(names)) != len(names):
            raise ValueError("image_names repeat a name")
        # the names as given, else their file names, else without extension ("shots/img3.png",
        # "img3.png" and "img3" name one image): the first reading under which every image has a pose
        for how, key in (("name", str), ("file name", os.path.basename),
                         ("file name without extension", lambda n: os.path.splitext(os.path.basename(n))[0])):
            row = {key(n): r for r, n in enumerate(names)}
            if len(row) == len(names) and all(key(im.name) in row for im in obs.images):
                return A, C, [row[key(im.name)] for im in obs.images], f"matched to the poses by image {how}"
        unmatched = [im.name for im in obs.images if im.name not in set(names)]
        raise ValueError(f"image(s) {unmatched[:5]} have no pose (image_names lists the images the poses belong "
                         f"to; matched by name, file name or file name without extension)")
    order = obs.order if obs.order else obs.names
    if len(order) != len(A):
        raise ValueError(f"{len(order)} images and {len(A)} poses of A: the poses are matched to the images in "
                         f"order (one pose per image, including images where the board was not found), or by "
                         f"name with image_names=")
    pos = {n: r for r, n in enumerate(order)}
    return A, C, [pos[im.name] for im in obs.images], "matched to the poses in image order"


def calibrate_from_observations(A, observations: Observations, board: Board | None = None, *,
                                problem: str = "eye_in_hand", C=None, camera=None,
                                intrinsics: str | None = None, hold=(), image_names=None,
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
    camera : CameraModel or a camera file (ROS camera_info or OpenCV YAML): the intrinsics' start
        (or their values when fixed); None: OpenCV's calibrateCamera on the same images
    hold : intrinsics held at their values while the others are estimated (INTRINSICS names,
        e.g. ``("k3",)``: OpenCV's CALIB_FIX_K3; with calibrateCamera's start, k3 then 0); their
        rows and columns of the camera's covariance are zero
    intrinsics : "estimate" (default: refined jointly, from ``camera`` or calibrateCamera's values)
        or "fixed" (held at ``camera``'s: their uncertainty is then left out of the covariance,
        which is far too small when they come from calibrateCamera: NEES in the hundreds on
        rendered images; fixed is for intrinsics known much better than these images tell)
    image_names : names of the images of A's rows (default: the rows follow the images' order,
        one per image including those where the board was not found)
    params, options : as calibrate() (the pose stage's options; outlier_alpha also the corners')
    """
    if problem not in PROBLEMS:
        raise ValueError(f"problem must be one of {PROBLEMS}, got {problem!r}")
    if not isinstance(observations, Observations):
        raise TypeError("observations must be axbycz.vision.Observations (from detect() or read_corners())")
    obs = observations
    given_camera = camera is not None
    if board is not None and board != obs.board:
        raise ValueError(f"board {board.spec()} is not the observations' board {obs.board.spec()}")
    fields = {f.name for f in dataclasses.fields(CalibrationParams)}
    p = resolve_params(params, {k: v for k, v in options.items() if k in fields})
    A, C, rows, how = _match(A, C, obs, image_names, problem)
    hold = tuple(hold)
    bad = [h for h in hold if h not in INTRINSICS]
    if bad:
        raise ValueError(f"hold: {bad} are not intrinsics; they are {INTRINSICS}")
    camera, intrinsics, notes = _resolve_camera(camera, intrinsics, obs, "k3" in hold)
    if hold and intrinsics == "estimate":
        notes.append(f"intrinsics {', '.join(hold)} held at {'their given' if given_camera else 'calibrateCamera'}"
                     f" values, the others estimated")
    notes = list(obs.notes) + [f"{len(obs.images)} images with the board, {how}"] + notes + _missing_notes(obs)
    stage = _pose_stage(problem, obs, camera, A, C, rows, options, params, notes)
    pix = _pixel_stage(stage, obs, camera, intrinsics, options, rows, p.outlier_alpha, hold)
    return _result(stage, pix, obs, camera, intrinsics, p.outlier_alpha, notes)


def _missing_notes(obs: Observations) -> list:
    if not obs.missing:
        return []
    return [f"{len(obs.missing)} image(s) without the board, not used: " +
            ", ".join(f"{n} ({why})" for n, why in obs.missing[:10]) + (" ..." if len(obs.missing) > 10 else "")]


@dataclass
class _PoseStage:
    problem: str
    pnp: PnPPoses
    good: list                       # images with a PnP pose
    arms: dict                       # "A"/"C" -> (images, 4, 4) reported, in image order
    pixel_sigma: float               # from the PnP residuals
    result: CalibrationResult
    outliers: set                    # images the pose stage flagged


def _pose_stage(problem: str, obs: Observations, camera: CameraModel, A, C, rows: list, options: dict, params,
                notes: list) -> _PoseStage:
    """PnP per image, then the pose problem on the engine with B's covariance from the corners."""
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
    px = max(pnp.pixel_sigma(sel), PIXEL_FLOOR)
    pose_options = dict(options, params=params)
    for arm in _arms(problem):
        cov = pose_options.setdefault(f"cov_{arm}", "estimate")
        if cov is not None and not isinstance(cov, str) and np.ndim(cov) == 3:
            if len(cov) != len(A):
                raise ValueError(f"cov_{arm} has {len(cov)} covariances for {len(A)} poses")
            pose_options[f"cov_{arm}"] = np.asarray(cov, dtype=float)[np.asarray(rows)][sel]
    pose_options["cov_B"] = px ** 2 * pnp.unit_cov[sel]
    r = _pose_fit(problem, arms["A"][sel], pnp.B[sel], arms["C"][sel] if "C" in arms else None, pose_options)
    estimated = any(isinstance(pose_options[f"cov_{a}"], str) for a in _arms(problem))
    notes.append(f"pose stage: B from PnP with its covariance from the corners ({px:.3f} px from the PnP "
                 f"residuals), the arms' noise {'estimated' if estimated else 'as given'}")
    out = set(sel[r.outliers].tolist())
    if out:
        notes.append(f"{len(out)} image(s) whose pose disagrees with the others at the pose level "
                     f"(PnP poses): {', '.join(obs.images[i].name for i in sorted(out))}; judged again on "
                     f"their pixels")
    return _PoseStage(problem, pnp, good, arms, px, r, out)


@dataclass
class _PixelFit:
    pp: _PixelProblem
    keys: dict
    values: gtsam.Values
    graph: gtsam.NonlinearFactorGraph
    sigma: float                     # the corners' noise, px
    residuals: dict                  # image index -> (M, 2) px at the estimate
    outlier_images: list
    n_corners: int
    iterations: int


def _pixel_stage(stage: _PoseStage, obs: Observations, camera: CameraModel, intrinsics: str, options: dict,
                 rows: list, alpha: float, hold: tuple = ()) -> _PixelFit:
    """The pixel-level ML fit from the pose stage's estimate: a robust start when anything looks
    off, then Gaussian fits leaving out the corners and images flagged, until none changes."""
    problem, used = stage.problem, list(stage.good)
    keys = _keys(problem, len(obs.images))
    values = gtsam.Values()
    for u in _unknowns(problem):
        values.insert(keys[u], stage.result.estimates[u])
    for arm in _arms(problem):
        for i in used:
            values.insert(keys[(arm, i)], gtsam.Pose3(stage.arms[arm][i]))
    k_fixed = camera.params
    held = {n: float(k_fixed[INTRINSICS.index(n)]) for n in hold}
    arm_covs = _arm_covariances(problem, options, stage.result, len(obs.images), rows)
    pp = _PixelProblem(problem, obs, used, stage.arms, {i: np.ones(len(obs.images[i].ids), bool) for i in used},
                       intrinsics, arm_covs, held)
    if intrinsics == "estimate":
        values.insert(keys["camera"], k_fixed[pp.free])
    sig = {"px": stage.pixel_sigma}
    n_corners = sum(len(obs.images[i].ids) for i in used)
    level = chi2.isf(min(alpha / max(n_corners, 1), 0.5), 2)
    arm_level = chi2.isf(min(alpha / max(len(used), 1), 0.5), 6)
    res = _corner_residuals(pp, values, keys, k_fixed)
    w2 = np.concatenate([np.sum(res[i] ** 2, axis=1) for i in used]) / sig["px"] ** 2
    iterations = 0
    if stage.outliers or np.any(w2 > level * max(1.0, np.median(w2) / chi2.median(2))):
        values, sig, graph, iterations = _fit(pp, keys, values, sig, k_fixed, "huber")
    outlier_images: list = []
    for _ in range(OUTLIER_ROUNDS):
        values, sig, graph, its = _fit(pp, keys, values, sig, k_fixed, None)
        iterations += its
        res = _corner_residuals(pp, values, keys, k_fixed)
        arm_w2 = _arm_residuals(pp, values, keys)
        changed = False
        for i in list(pp.used):
            flag = np.sum(res[i] ** 2, axis=1) / sig["px"] ** 2 > level
            if (~flag).sum() < MIN_CORNERS or flag.sum() > 0.5 * len(flag) or arm_w2[i] > arm_level:
                pp.used.remove(i)
                for arm in _arms(problem):
                    values.erase(keys[(arm, i)])
                outlier_images.append(i)
                changed = True
            elif not np.array_equal(~flag, pp.keep[i]):
                pp.keep[i] = ~flag
                changed = True
        if not changed:
            break
    if len(pp.used) < 3:
        raise DegenerateDataError(f"{len(pp.used)} images left for the pixel fit: at least 3 are needed")
    return _PixelFit(pp, keys, values, graph, sig["px"], res, outlier_images, n_corners, iterations)


def _result(stage: _PoseStage, pix: _PixelFit, obs: Observations, camera: CameraModel, intrinsics: str,
            alpha: float, notes: list) -> ImageCalibrationResult:
    problem, pp, keys, values, res = stage.problem, pix.pp, pix.keys, pix.values, pix.residuals
    marg_keys = [keys[u] for u in _unknowns(problem)] + ([keys["camera"]] if intrinsics == "estimate" else [])
    joint = gtsam.Marginals(pix.graph, values).jointMarginalCovariance(gtsam.KeyVector(marg_keys)).fullMatrix()
    if intrinsics == "estimate":              # the camera's block over all 9, zero for those held
        u6 = 6 * len(_unknowns(problem))
        idx = np.r_[np.arange(u6), u6 + pp.free]
        full = np.zeros((u6 + 9, u6 + 9))
        full[np.ix_(idx, idx)] = joint
        joint = full
    cam = CameraModel.from_params(pp.intrinsics_of(values, keys, camera.params), obs.size, camera.name) \
        if intrinsics == "estimate" else camera
    used_res = {i: res[i][pp.keep[i]] for i in pp.used}
    corner_out = {obs.images[i].name: obs.images[i].ids[~pp.keep[i]].tolist() for i in pp.used
                  if not pp.keep[i].all()}
    warnings = []
    if pix.sigma > PIXEL_WARN:
        warnings.append(f"the corners' noise is {pix.sigma:.2f} px, more than a sharp board image gives "
                        f"(< {PIXEL_WARN:g} px): check focus, motion blur, the board's flatness and its size")
    if pix.outlier_images:
        warnings.append(f"{len(pix.outlier_images)} image(s) left out as outliers (most of their corners off the "
                        f"fit, or the arm's pose off its reading): "
                        f"{', '.join(obs.images[i].name for i in sorted(pix.outlier_images)[:10])}; look at them "
                        f"(a wrong detection, or a pose that is not the image's)")
    if corner_out:
        notes.append(f"{sum(len(v) for v in corner_out.values())} corner(s) in {len(corner_out)} image(s) left out "
                     f"as outliers (chi2_2 quantile 1 - {alpha:g}/{pix.n_corners})")
    st = stage.result.diagnostics.scale_test or {}
    scaled = bool(st.get("warned"))
    if scaled:
        warnings.append(f"the board's points fit better scaled by {st['factor']:.5g} ({st['z']:.3g} sigma from 1): "
                        f"its size looks off by {100 * (st['factor'] - 1):+.2g}% (a printer scales boards); "
                        f"measure the squares and give the board's true size (every translation scales with it)")
    notes += [f"pose-level fit (PnP poses): {w}" for w in stage.result.warnings
              if not (scaled and "translations fit better times" in w)]
    return ImageCalibrationResult(
        problem=problem, unknowns=_unknowns(problem), estimates={u: values.atPose3(keys[u]) for u in _unknowns(problem)},
        camera=cam, intrinsics=intrinsics, joint_cov=0.5 * (joint + joint.T), pixel_sigma=pix.sigma,
        arm_covariances={arm: pp.arm_covs[arm][pp.used[0]].copy() for arm in _arms(problem)},
        image_rms={obs.images[i].name: float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))) for i, r in used_res.items()},
        rms=float(np.sqrt(np.mean(np.sum(np.concatenate(list(used_res.values())) ** 2, axis=1)))),
        outlier_images=[obs.images[i].name for i in sorted(pix.outlier_images)], outlier_corners=corner_out,
        images=[obs.images[i].name for i in pp.used], pose_result=stage.result, iterations=pix.iterations,
        predicted={obs.images[i].name: obs.images[i].uv + res[i] for i in pp.used},
        warnings=warnings, notes=notes)
