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

The pixel stage is in axbycz.vision.pixel_stage; this module the entry point, the pose stage and the result.
"""
from __future__ import annotations

import dataclasses
import os

import gtsam
import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.vision.camera import CameraModel, calibrate_intrinsics, load_camera
from axbycz.engine import CalibrationParams, resolve_params
from axbycz.engine.params import refuse_constraints
from axbycz.errors import DegenerateDataError
from axbycz.findings import Finding, Fix
from axbycz.factors.reprojection import CHAINS, INTRINSICS
from axbycz.result import CalibrationResult
from axbycz.engine.validation import as_pose_array
from axbycz.vision.image_result import ImageCalibrationResult
from axbycz.engine.option_contract import IMAGE_REFUSALS
from axbycz.vision.pnp import MIN_CORNERS, PnPPoses, pnp_poses
from axbycz.vision.targets import Board, Observations
from axbycz.vision.pixel_stage import PIXEL_FLOOR, PixelFit, PoseStage, arms_of, pixel_stage, unknowns_of

__all__ = ["PROBLEMS", "ImageCalibrationResult", "calibrate_from_observations", "pnp_poses", "PnPPoses"]

#: The mounts calibrated from images (axbycz.factors.reprojection.CHAINS).
PROBLEMS = tuple(CHAINS)


#: Pixel noise above which the detections are suspect (px): corners of a sharp board image
#: are good to a few tenths of a pixel.
PIXEL_WARN = 2.0


def _pose_fit(problem: str, A, B, C, options: dict) -> CalibrationResult:
    """The pose stage on the engine; its refusals say what they mean for images (the sensor's
    rows are the images, its scale the board's size, an inverted pose the other mount)."""
    from axbycz.calibration import calibrate, calibrate_axyb
    from axbycz.errors import ImplausibleDataError
    from axbycz.calibration import robot_world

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
                "or a header row read as data): match them by name (Python image_names=, the command line "
                "--image-column) or fix the rows")
    if cause.startswith("scale B"):
        return "the board's size looks off (the fit wants its points scaled): check the board's square size"
    if cause in ("invert A", "invert B") and problem in ("eye_in_hand", "eye_to_hand"):
        return _mount_or_inverted_hint(problem, A, B)
    return None


#: what X is in each mount (its translation is the offset a hint states)
_X_MEANS = {"eye_in_hand": "the camera", "eye_to_hand": "the board"}


def _mount_or_inverted_hint(problem: str, A, B) -> str | None:
    """Where the arm's poses fit inverted or under the other mount: the two fit the images alike
    (the other mount's loop is this one's with A inverted and X, Y exchanged), so only the set-up
    tells.  The hint names both readings with the offset of X each gives, the one that keeps the
    mount given first (an inverted A: ``--invert A``, Python ``np.linalg.inv(A)``), so that no
    result is returned with X and Y exchanged in meaning unless the user says the mount."""
    from axbycz.calibration import calibrate_axyb, robot_world
    from axbycz.engine import loop_misfit

    other = "eye_to_hand" if problem == "eye_in_hand" else "eye_in_hand"
    fits = {}
    for mount, arm in ((problem, np.linalg.inv(A)), (other, A)):
        loop = "AXB=Y" if mount == "eye_in_hand" else "AX=YB"
        if loop_misfit(loop, {"A": arm, "B": B}) <= 1.0:
            call = robot_world if mount == "eye_in_hand" else calibrate_axyb
            r = call(arm, B, method="linear", check_plausibility=False, robust=None)
            fits[mount] = 1e3 * float(np.linalg.norm(r.estimates["X"].translation()))
    if not fits:
        return None
    said = {problem: f"A inverted (the flange's poses in the base given as the base in the flange): pass "
                     f"np.linalg.inv(A) (CLI --invert A); X, {_X_MEANS[problem]}, is then {{mm:.0f}} mm from "
                     f"the flange",
            other: f"the other mount, {_X_MEANS[other]} on the flange: problem={other!r} (CLI --mount {other}); "
                   f"X, {_X_MEANS[other]}, is then {{mm:.0f}} mm from the flange"}
    readings = [said[m].format(mm=mm) for m, mm in fits.items()]
    if len(readings) == 1:
        return f"the images fit {readings[0]}"
    return (f"the images fit either {readings[0]}, or {readings[1]}: the two fit alike, only the set-up tells "
            f"which (you gave problem={problem!r})")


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
        from axbycz.findings import Finding, Fix
        raise ValueError(Finding(
            "{images} images and {poses} poses of A: the poses are matched to the images in order (one pose per "
            "image, including images where the board was not found), or by name: {fix}", kind="refusal",
            code="images-and-poses", images=len(order), poses=len(A),
            fixes=(Fix("image_names", ..., python="image_names=[the image of each pose row]",
                       cli="--image-column COLUMN (the poses file's column of image names)"),)))
    pos = {n: r for r, n in enumerate(order)}
    return A, C, [pos[im.name] for im in obs.images], "matched to the poses in image order"


@blas_limited
def calibrate_from_observations(A, observations: Observations, board: Board | None = None, *,
                                problem: str = "eye_in_hand", C=None, camera=None,
                                intrinsics: str | None = None, hold=(), image_names=None,
                                params: CalibrationParams | None = None, **options) -> ImageCalibrationResult:
    """X, Y (, Z) and the camera from the arms' poses and the target's detections.

    Parameters
    ----------
    A : (N, 4, 4) base1 -> flange1 per image (metres)
    observations : Observations (axbycz.vision.targets.detect or read_corners)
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
        raise TypeError("observations must be axbycz.vision.targets.Observations (from detect() or read_corners())")
    obs = observations
    given_camera = camera is not None
    if board is not None and board != obs.board:
        raise ValueError(f"board {board.spec()} is not the observations' board {obs.board.spec()}")
    _refuse_pose_only(options)
    fields = {f.name for f in dataclasses.fields(CalibrationParams)}
    p = resolve_params(params, {k: v for k, v in options.items() if k in fields})
    refuse_constraints(p, "a calibration from images")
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
    pix = pixel_stage(stage, obs, camera, intrinsics, options, rows, p.outlier_alpha, hold, p.max_iterations)
    return _result(stage, pix, obs, camera, intrinsics, p.outlier_alpha, notes)


def pose_stage_notes(warnings: list, scaled: bool = False) -> list:
    """The pose stage's warnings as notes of a calibration from images, but none whose fix the
    pixel fit does not take (IMAGE_REFUSALS: a sandwich covariance, a noise model, a scale;
    there they would change nothing) and, where the board's size is warned of (``scaled``),
    not the pose stage's own scale warning."""
    return [f"pose-level fit (PnP poses): {w}" for w in warnings
            if not (scaled and "translations fit better times" in w)
            and not any(f.option in IMAGE_REFUSALS for f in getattr(w, "fixes", ()))]


def _refuse_pose_only(options: dict) -> None:
    """ValueError naming an option of IMAGE_REFUSALS given with a value other than its one."""
    for name, (allowed, why) in IMAGE_REFUSALS.items():
        value = options.get(name)
        if value is None:
            continue
        if allowed is None or not isinstance(value, str) or value not in (allowed, "model" if name == "covariance"
                                                                         else allowed):
            shown = f"{value!r}" if isinstance(value, str) else "given"
            raise ValueError(f"{name}={shown}: a calibration from images takes no {name}: {why}")


def _missing_notes(obs: Observations) -> list:
    if not obs.missing:
        return []
    return [f"{len(obs.missing)} image(s) without the board, not used: " +
            ", ".join(f"{n} ({why})" for n, why in obs.missing[:10]) + (" ..." if len(obs.missing) > 10 else "")]


def _pose_stage(problem: str, obs: Observations, camera: CameraModel, A, C, rows: list, options: dict, params,
                notes: list) -> PoseStage:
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
    for arm in arms_of(problem):
        cov = pose_options.setdefault(f"cov_{arm}", "estimate")
        if cov is not None and not isinstance(cov, str) and np.ndim(cov) == 3:
            if len(cov) != len(A):
                raise ValueError(f"cov_{arm} has {len(cov)} covariances for {len(A)} poses")
            pose_options[f"cov_{arm}"] = np.asarray(cov, dtype=float)[np.asarray(rows)][sel]
    pose_options["cov_B"] = px ** 2 * pnp.unit_cov[sel]
    r = _pose_fit(problem, arms["A"][sel], pnp.B[sel], arms["C"][sel] if "C" in arms else None, pose_options)
    estimated = any(isinstance(pose_options[f"cov_{a}"], str) for a in arms_of(problem))
    notes.append(f"pose stage: B from PnP with its covariance from the corners ({px:.3f} px from the PnP "
                 f"residuals), the arms' noise {'estimated' if estimated else 'as given'}")
    out = set(sel[r.outliers].tolist())
    if out:
        notes.append(f"{len(out)} image(s) whose pose disagrees with the others at the pose level "
                     f"(PnP poses): {', '.join(obs.images[i].name for i in sorted(out))}; judged again on "
                     f"their pixels")
    return PoseStage(problem, pnp, good, arms, px, r, out)


def _result(stage: PoseStage, pix: PixelFit, obs: Observations, camera: CameraModel, intrinsics: str,
            alpha: float, notes: list) -> ImageCalibrationResult:
    problem, pp, keys, values, res = stage.problem, pix.pp, pix.keys, pix.values, pix.residuals
    marg_keys = [keys[u] for u in unknowns_of(problem)] + ([keys["camera"]] if intrinsics == "estimate" else [])
    joint = gtsam.Marginals(pix.graph, values).jointMarginalCovariance(gtsam.KeyVector(marg_keys)).fullMatrix()
    if intrinsics == "estimate":              # the camera's block over all 9, zero for those held
        u6 = 6 * len(unknowns_of(problem))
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
    if not pix.converged:
        warnings.append(Finding("the pixel-level optimization did not converge (an optimization stopped at "
                                "max_iterations): raise {fix}", kind="warning", code="not-converged",
                                fixes=(Fix("max_iterations", ...),)))
    if corner_out:
        notes.append(f"{sum(len(v) for v in corner_out.values())} corner(s) in {len(corner_out)} image(s) left out "
                     f"as outliers (chi2_2 quantile 1 - {alpha:g}/{pix.n_corners})")
    st = stage.result.diagnostics.scale_test or {}
    scaled = bool(st.get("warned"))
    if scaled:
        warnings.append(f"the board's points fit better scaled by {st['factor']:.5g} ({st['z']:.3g} sigma from 1): "
                        f"its size looks off by {100 * (st['factor'] - 1):+.2g}% (a printer scales boards); "
                        f"measure the squares and give the board's true size (every translation scales with it)")
    notes += pose_stage_notes(stage.result.warnings, scaled)
    return ImageCalibrationResult(
        problem=problem, unknowns=unknowns_of(problem), estimates={u: values.atPose3(keys[u]) for u in unknowns_of(problem)},
        camera=cam, intrinsics=intrinsics, joint_cov=0.5 * (joint + joint.T), pixel_sigma=pix.sigma,
        arm_covariances={arm: pp.arm_covs[arm][pp.used[0]].copy() for arm in arms_of(problem)},
        image_rms={obs.images[i].name: float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))) for i, r in used_res.items()},
        rms=float(np.sqrt(np.mean(np.sum(np.concatenate(list(used_res.values())) ** 2, axis=1)))),
        outlier_images=[obs.images[i].name for i in sorted(pix.outlier_images)], outlier_corners=corner_out,
        images=[obs.images[i].name for i in pp.used], pose_result=stage.result, iterations=pix.iterations,
        predicted={obs.images[i].name: obs.images[i].uv + res[i] for i in pp.used},
        warnings=warnings, notes=notes)
