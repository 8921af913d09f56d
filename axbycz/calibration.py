"""The public calibration calls on poses: calibrate() (AXB=YCZ, with groups of unknowns),
calibrate_axxb(), calibrate_axyb(), calibrate_axby() on the measured poses as the loop takes
them, and hand_eye(), robot_world() on absolute poses in the file conventions; each builds its
problem for the one pipeline, :func:`axbycz.engine.solve` (groups: :mod:`axbycz.engine.groups`,
on the same engine).

Hand-eye and robot-world from absolute poses: A_i = base -> flange, B_i = the target as the
sensor measures it (target in the sensor frame: OpenCV's target2cam, solvePnP's output).

* **Hand-eye**: the sensor X = flange -> sensor on the arm, the target fixed in the base frame,
  so ``A_i X B_i`` is the same for every i, and each pair (i, j) gives the relative motions
  ``A_ij = A_j^-1 A_i``, ``B_ij = B_j B_i^-1`` with ``A_ij X = X B_ij`` (calibrate_axxb).  The
  default (``pairs=None``) forms no pairs: it solves the robot-world loop ``A_i X B_i = Y`` on
  every absolute pose with the fixed target's pose Y as a second unknown, so every pose is used
  once, its noise is estimated where it is measured and the covariance is honest.  First
  order, ``Sigma(A_ij) = Sigma_Ai + Ad(A_ij^-1) Sigma_Aj Ad(A_ij^-1)^T`` and
  ``Sigma(B_ij) = Ad(B_i)(Sigma_Bi + Sigma_Bj)Ad(B_i)^T`` (GTSAM adjoints; right perturbations).
  With pairs, the noise to estimate is estimated on the absolute poses (by the robot-world
  loop on the same data) and propagated exactly to the motions, never as a component of a
  motion (which would misread B's rotation noise acting through the target's distance).
  ``pairs="disjoint"`` uses (0, 1), (2, 3), ...: motions that share no pose are
  independent, so the covariance is honest; ``"consecutive"`` (i, i+1) and ``"all"`` use more
  motions, but motions sharing a pose are correlated and the reported covariance is then
  optimistic (the result warns; measured mean NEES 8.5 for consecutive pairs).  The same data
  calibrated as robot-world (the target pose as a second unknown) use every pose with an honest
  covariance.
* **Robot-world**: ``A_i X B_i = Y`` with Y = base -> target (calibrate_axby): B enters the
  loop as measured, so its noise (given or estimated) is B's own; the closed forms run on
  ``B^-1`` (the AX=YB form ``A X = Y B^-1``).

Covariances are 6x6 in GTSAM's Pose3 tangent at the estimate (right perturbation
``T * Exp(xi)``, ``xi = [rot; trans]``).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.engine import (COVARIANCES, METHODS, MIN_NOISE_DOF, ROBUST_DEFAULT, CalibrationParams, calibrate_axbycz,
                           request, resolve_params, solve)
from axbycz.engine.correspondence import CORRESPONDENCE
from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.findings import Finding, Fix, refusal
from axbycz.engine.groups import calibrate_groups
from axbycz.factors.measurements import batch_adjoints
from axbycz.result import FRAMES, CalibrationResult
from axbycz.engine.validation import as_covariances, as_pose_array, check_same_length

__all__ = ["calibrate", "calibrate_axxb", "calibrate_axyb", "calibrate_axby", "hand_eye", "robot_world", "PAIRS",
           "MOUNTS", "MOUNT_FRAMES",
           "CalibrationParams", "resolve_params", "METHODS", "ROBUST_DEFAULT", "COVARIANCES", "MIN_NOISE_DOF"]

_OPTIONS_DOC = """robust : "auto" (default), "cauchy", "huber" or None
        "auto": consensus initialization when gross outliers are seen, a Cauchy fit while
        any measurement is flagged, then the Gaussian fit of the measurements not flagged;
        "cauchy"/"huber": that m-estimator on every measurement; None: a pure Gaussian fit.
    method : "mle", "linear" or "fixed"
        Maximum-likelihood factor graph (Levenberg-Marquardt), the linear method, or "fixed":
        the estimates held at ``guess`` (every unknown given), for how a calibration fits new
        data: the noise estimated at it (REML), outliers flagged (and left out of the noise
        unless ``robust`` is None) and the residuals; no covariance (as "linear").  A held
        estimate that is off shows as more noise than the ML fit's (compare with method="mle");
        where no plausible noise fits, an ImplausibleDataError names the held estimates.
    params : CalibrationParams, optional
        All other options; keyword options (e.g. ``covariance="sandwich"``) override its fields."""


@blas_limited
def calibrate(A, B, C, *, cov_A=None, cov_B=None, cov_C=None, guess=None, robust=ROBUST_DEFAULT,
              method: str = "mle", params: CalibrationParams | None = None, scale: str | None = None,
              placement=None, robot=None, tool=None, correspondence: str = "known", groups=None,
              **options) -> CalibrationResult:
    """Solve ``A_i X B_i = Y C_i Z`` for X (flange1->sensor), Y (base1->base2), Z (flange2->tool).

    Parameters
    ----------
    A, B, C : sequences of 4x4 arrays or gtsam.Pose3, or (N, 4, 4) arrays
        A_i = base1->flange1, B_i = sensor->tool (the target in the sensor frame),
        C_i = base2->flange2 (metres).
    cov_A, cov_B, cov_C : optional
        Noise of that pose: one 6x6 covariance, (N, 6, 6), 6 sigmas or (N, 6) sigmas, in
        GTSAM's Pose3 tangent (rotation rad first, then translation m; right perturbation
        ``T Exp(xi)``), or ``"estimate"``.  If none is given, the noise of every pose is
        estimated; if some are given, the others are noise-free unless ``"estimate"``.
    guess : dict, optional
        Any of "X", "Y", "Z" (4x4 or gtsam.Pose3); rotations of X and Z seed the paper's
        iteration.  Without them a guess-free initializer is used (see axbycz.engine.initialization).
    scale : None or "estimate"
        "estimate": B's translations are known up to a factor s (a monocular camera, a
        visual-odometry trajectory): the metric B is ``[R_B, s t_B]``; s is estimated with
        X, Y, Z (``r.scale``, ``r.scale_sigma``, last row/column of the joint covariance).
    placement, robot, tool : optional, a label per measurement
        Several placements of robot 2's base (one Y per label), several robots with robot 1's
        sensor (one Y and one Z per label) or several tools (one Z per label): estimates keyed
        ``"Y[label]"``, ``"Z[label]"`` (axbycz.engine.groups).
    correspondence : "known" (default) or "unknown"
        "unknown": which B row belongs with which A and C rows is not known within each group of
        ``groups`` (a label per record; in each group one arm holds still while the other
        moves; None: the runs of consecutive records with one arm still, read from the data);
        the pairing is recovered from the screw invariants of the motions
        (axbycz.engine.correspondence), then the paired fit runs on it; ``r.correspondence`` holds it.
    {options}

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ValueError
        Invalid input, naming the argument and measurement index.
    DegenerateDataError
        Too few measurements or degrees of freedom, several exact solutions, or motions that
        leave a direction undetermined beyond the noise (names the unknown and the direction).
    ImplausibleDataError
        The data fit only with a noise level no sensor or arm has; names the likely mistake.
    """
    if correspondence not in CORRESPONDENCE:
        raise ValueError(f"correspondence must be one of {CORRESPONDENCE}, got {correspondence!r}")
    if correspondence == "unknown":
        if placement is not None or robot is not None or tool is not None:
            raise ValueError("correspondence='unknown' with placement, robot or tool groups is not supported")
        return _unpaired(A, B, C, groups, dict(cov_A=cov_A, cov_B=cov_B, cov_C=cov_C, guess=guess, robust=robust,
                                               method=method, params=params, scale=scale, **options))
    if groups is not None:
        raise ValueError("groups= labels the records that share a still arm, for correspondence='unknown'; for "
                         "several placements, robots or tools use placement=, robot= or tool=")
    if placement is not None or robot is not None or tool is not None:
        return calibrate_groups(A, B, C, placement=placement, robot=robot, tool=tool, cov_A=cov_A, cov_B=cov_B,
                                cov_C=cov_C, guess=guess, robust=robust, method=method, params=params, scale=scale,
                                **options)
    return calibrate_axbycz(A, B, C, cov_A=cov_A, cov_B=cov_B, cov_C=cov_C, guess=guess, robust=robust,
                            method=method, params=params, scale=scale, **options)


@blas_limited
def calibrate_axxb(A, B, *, cov_A=None, cov_B=None, guess=None, robust=ROBUST_DEFAULT,
                   method: str = "mle", params: CalibrationParams | None = None, scale: str | None = None,
                   **options) -> CalibrationResult:
    """Hand-eye calibration ``A_i X = X B_i`` from N relative motions (same options as calibrate).

    A_i: relative flange motions, B_i: the matching relative sensor motions.  method="linear"
    is the Park-Martin closed form.
    """
    return solve(request("AX=XB", {"A": A, "B": B}, cov_A=cov_A, cov_B=cov_B, guess=guess, robust=robust,
                         method=method, params=params, scale=scale, **options))


@blas_limited
def calibrate_axyb(A, B, *, cov_A=None, cov_B=None, guess=None, robust=ROBUST_DEFAULT,
                   method: str = "mle", params: CalibrationParams | None = None, scale: str | None = None,
                   **options) -> CalibrationResult:
    """Robot-world / hand-eye calibration ``A_i X = Y B_i`` from N absolute poses (same options).

    method="linear" is the Kronecker closed form.
    """
    return solve(request("AX=YB", {"A": A, "B": B}, cov_A=cov_A, cov_B=cov_B, guess=guess, robust=robust,
                         method=method, params=params, scale=scale, **options))


@blas_limited
def calibrate_axby(A, B, *, cov_A=None, cov_B=None, guess=None, robust=ROBUST_DEFAULT,
                   method: str = "mle", params: CalibrationParams | None = None, scale: str | None = None,
                   **options) -> CalibrationResult:
    """Robot-world calibration ``A_i X B_i = Y`` from N absolute poses (same options):
    A_i = base -> flange, B_i = the target in the sensor frame (as the sensor reports it),
    X = flange -> sensor, Y = base -> target.  The noise of B is estimated (or given) on B
    itself.  method="linear" is the Kronecker closed form (on B^-1)."""
    return solve(request("AXB=Y", {"A": A, "B": B}, cov_A=cov_A, cov_B=cov_B, guess=guess, robust=robust,
                         method=method, params=params, scale=scale, **options))


#: Motions formed from the absolute poses (None: none, the robot-world loop on every pose).
PAIRS = (None, "disjoint", "consecutive", "all")


def _adjoints(T: np.ndarray) -> np.ndarray:
    """(N, 6, 6) GTSAM adjoints of poses (N, 4, 4), batched."""
    return batch_adjoints(np.asarray(T, dtype=float))


def _pair_index(n: int, pairs: str) -> tuple:
    if pairs == "disjoint":
        i = np.arange(0, n - 1, 2)
        return i, i + 1
    if pairs == "consecutive":
        i = np.arange(n - 1)
        return i, i + 1
    if pairs == "all":
        i, j = np.triu_indices(n, 1)
        return i, j
    raise ValueError(f"pairs must be one of {PAIRS}, got {pairs!r}")


@blas_limited
def hand_eye(A, B, *, cov_A=None, cov_B=None, pairs: str | None = None, mount: str = "eye_in_hand",
             **kwargs) -> CalibrationResult:
    """X from absolute poses A (base -> flange) and B (the target in the sensor frame, as the
    sensor reports it); kwargs as calibrate_axxb (noise "estimate", robust, ...).

    mount : "eye_in_hand" (default) or "eye_to_hand"
        eye_in_hand: the sensor on the flange, the target fixed (X = flange -> sensor);
        eye_to_hand: the sensor fixed, the target on the flange (X = flange -> target), B as
        the sensor reports it all the same (:func:`robot_world`).
    pairs : None (default), "disjoint", "consecutive" or "all"
        None: every pose in the robot-world loop, the fixed frame's pose Y (base -> target, or
        base -> sensor eye to hand) a second unknown (in the result beside X); else the relative
        motions of those pairs of poses in ``A X = X B`` (module docstring), with the noise of A
        and B (unless given) estimated on the absolute poses and propagated to the motions
        (eye in hand only).
    """
    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    if pairs is None:
        r = robot_world(A, B, cov_A=cov_A, cov_B=cov_B, mount=mount, **kwargs)
        fixed = "Y (base -> target)" if mount == "eye_in_hand" else "Y (base -> sensor)"
        return dataclasses.replace(r, diagnostics=r.diagnostics.with_notes(
            [f"hand-eye from every pose through the robot-world loop: {fixed} is estimated with X"]))
    if mount != "eye_in_hand":
        raise ValueError(refusal("{fix0} forms eye-in-hand motions; with {fix1} use {fix2} (every pose in the "
                                 "robot-world loop, an honest covariance)", "pairs-eye-to-hand",
                                 Fix("pairs", pairs), Fix("mount", mount),
                                 Fix("pairs", None, python="pairs=None", cli="--pairs none")))
    return _hand_eye_pairs(A, B, cov_A, cov_B, pairs, kwargs)


def _hand_eye_pairs(A, B, cov_A, cov_B, pairs: str, kwargs: dict) -> CalibrationResult:
    """hand_eye with ``pairs``: the motions of those pairs in ``A X = X B``, their noise
    propagated exactly from the absolute poses' (estimated there where not given)."""
    A, B = as_pose_array(A, "A"), as_pose_array(B, "B")
    n = check_same_length(A=A, B=B)
    i, j = _pair_index(n, pairs)
    if len(i) < 2:           # as calibrate_axxb says of fewer than 2 motions
        raise DegenerateDataError(f"AX=XB: {n} poses give {len(i)} motion(s) with pairs={pairs!r}, which cannot "
                                  f"determine X; at least 2 with rotations about non-parallel axes are needed")
    Ar = np.linalg.inv(A[j]) @ A[i]
    Br = B[j] @ np.linalg.inv(B[i])
    cov_A, cov_B, absolute = _noise_on_absolute_poses(A, B, cov_A, cov_B, kwargs)
    covs = {}
    for name, cov, rel, T in (("A", cov_A, Ar, A), ("B", cov_B, Br, B)):
        if cov is None or isinstance(cov, str):
            covs[name] = cov
            continue
        S = as_covariances(cov, n, f"cov_{name}")
        assert S is not None
        if name == "A":
            Ad = _adjoints(np.linalg.inv(rel))
            covs[name] = S[i] + Ad @ S[j] @ np.swapaxes(Ad, 1, 2)
        else:
            Ad = _adjoints(T[i])
            covs[name] = Ad @ (S[i] + S[j]) @ np.swapaxes(Ad, 1, 2)
    r = calibrate_axxb(Ar, Br, cov_A=covs["A"], cov_B=covs["B"], **kwargs)
    if absolute is not None:
        r = dataclasses.replace(r, noise=dataclasses.replace(
            absolute.noise, chi2=r.noise.chi2, dof=r.noise.dof, p_value=r.noise.p_value,
            adequacy=r.noise.adequacy, outlier_threshold=r.noise.outlier_threshold,
            outlier_rule=r.noise.outlier_rule), diagnostics=r.diagnostics.with_notes(
            [f"the noise of {absolute.noise.estimated_pose} estimated on the absolute poses (robot-world loop "
             "A X B = Y) and propagated exactly to the motions"]))
    if pairs != "disjoint":
        note = Finding("{fix0}: motions sharing a pose are correlated, so the reported covariance is optimistic; "
                       "the default ({fix1}: every pose in the robot-world loop) gives an honest one",
                       kind="warning", code="correlated-pairs",
                       fixes=(Fix("pairs", pairs), Fix("pairs", None, python="pairs=None", cli="--pairs none")))
        r = dataclasses.replace(r, diagnostics=dataclasses.replace(
            r.diagnostics, warnings=r.diagnostics.warnings + [note]))
    return r


def _noise_on_absolute_poses(A, B, cov_A, cov_B, options: dict) -> tuple:
    """The noise to estimate (cov None or "estimate"; both when neither is given) estimated
    where it is measured, on the absolute poses, by the robot-world loop on the same data and
    options; returns (cov_A, cov_B, that result or None).  A relative motion's noise is then
    the exact propagation of its two poses' (never a component of its own: an isotropic
    component on ``B_j B_i^-1`` would misread B's rotation noise, which acts on the motion
    through the target's distance, and weight the motions wrongly)."""
    none_given = cov_A is None and cov_B is None
    wanted = [name for name, cov in (("A", cov_A), ("B", cov_B))
              if (isinstance(cov, str) and cov == "estimate") or (cov is None and none_given)]
    if not wanted:
        return cov_A, cov_B, None
    r = robot_world(A, B, cov_A=cov_A, cov_B=cov_B, **options)
    est = r.noise.pose_covariances(("A", "B"))
    filled = {name: (est[name] if est[name] is not None else np.zeros((6, 6))) for name in wanted}
    return filled.get("A", cov_A), filled.get("B", cov_B), r


#: Where the sensor is: on the flange looking at a fixed target, or fixed looking at a target on the flange.
MOUNTS = ("eye_in_hand", "eye_to_hand")
#: The frames of X and Y per mount (T_parent_child).
MOUNT_FRAMES = {m: FRAMES[m] for m in MOUNTS}


@blas_limited
def robot_world(A, B, *, cov_A=None, cov_B=None, mount: str = "eye_in_hand", **kwargs) -> CalibrationResult:
    """X and Y from absolute poses A (base -> flange) and B (the target in the sensor frame, as
    the sensor reports it); kwargs as calibrate_axby.

    mount="eye_in_hand" (default): the sensor on the flange, the target fixed:
    ``A_i X B_i = Y``, X = flange -> sensor, Y = base -> target (calibrate_axby).
    mount="eye_to_hand": the sensor fixed, the target on the flange: ``A_i X B_i^-1 = Y``, i.e.
    ``A_i X = Y B_i`` (calibrate_axyb), X = flange -> target, Y = base -> sensor; B's noise is
    B's own either way (it enters the loop as measured).  ``r.frames`` names them.
    """
    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    try:
        r = (calibrate_axby if mount == "eye_in_hand" else calibrate_axyb)(A, B, cov_A=cov_A, cov_B=cov_B, **kwargs)
    except ImplausibleDataError as exc:
        if exc.cause != "invert B" or mount != "eye_in_hand":
            raise
        raise ImplausibleDataError(refusal(
            "{refusal} If the sensor is fixed and the target on the flange (eye to hand), pass {fix}: with B as "
            "given, that is the loop the data fit.", "eye-to-hand", Fix("mount", "eye_to_hand"),
            refusal=exc.args[0] if exc.args else str(exc)), cause=exc.cause, factor=exc.factor,
            findings=exc.findings) from exc
    return dataclasses.replace(r, frames=MOUNT_FRAMES[mount])


def _unpaired(A, B, C, groups, kwargs: dict) -> CalibrationResult:
    """calibrate() with the pairing within groups unknown: recover it, then the paired fit."""
    from axbycz.engine.correspondence import MIN_RUN, recover_pairing, still_runs

    A, B, C = as_pose_array(A, "A"), as_pose_array(B, "B"), as_pose_array(C, "C")
    check_same_length(A=A, B=B, C=C)
    found = groups is None
    if found:
        groups = still_runs(A, C)
        if groups is None:
            raise ValueError(f"correspondence='unknown': the records do not form runs of at least {MIN_RUN} with one "
                             f"arm still (its pose the same while the other moves); give groups= (a label per "
                             f"record, the records of one label taken with one arm still)")
    A2, C2, details = recover_pairing(A, B, C, groups)
    for arm in ("A", "C"):
        cov = kwargs.get(f"cov_{arm}")
        if cov is not None and not isinstance(cov, str) and np.ndim(cov) >= 2 and len(cov) == len(B) \
                and np.shape(cov) != (6, 6):
            kwargs[f"cov_{arm}"] = np.asarray(cov)[details["rows"][arm]]
    try:
        r = calibrate_axbycz(A2, B, C2, **kwargs)
    except (ImplausibleDataError, DegenerateDataError) as err:
        if isinstance(err, ImplausibleDataError) and err.cause is not None:
            raise                       # a named mistake (B inverted, ...) explains the data, not the pairing
        raise _unpaired_refusal(err, details, len(B)) from err
    n_groups = len(details["still"])
    read = " (runs of records with one arm still, read from the data)" if found else ""
    note = (f"correspondence unknown: each of the {n_groups} groups{read} paired by the screw invariants of its "
            f"motions (arm held still: {', '.join(f'{g}: {s}' for g, s in list(details['still'].items())[:8])}"
            f"{' ...' if n_groups > 8 else ''}); {details['reassigned']} of {len(B)} B rows paired with another "
            f"arm pose than their row's; the fit is the paired maximum likelihood on that pairing "
            f"(a record the invariants could not place is an outlier there)")
    return dataclasses.replace(r, correspondence=details, diagnostics=r.diagnostics.with_notes([note]))


def _unpaired_refusal(err: ValueError, details: dict, n: int) -> ValueError:
    """The paired fit's refusal on a recovered pairing where no mistake in the data explains it,
    said as the mode's: the same error type (its findings or directions kept), the message
    naming the pairing as the likely cause."""
    if isinstance(err, ImplausibleDataError):
        what = f"AXB=YCZ: implausible data ({'; '.join(err.findings)})"
    else:
        what = str(err).rstrip(".")
    if not details["reassigned"]:
        hint = ("no record was re-paired (the rows were in order), so the data themselves are at fault, "
                "not their order")
    else:
        # measured (tests/test_correspondence.py): where the invariants cannot tell the records
        # apart, Ma et al.'s moments give errors of degrees to tens of degrees, and a bootstrap
        # over records cannot say so (it resamples B and the moving arm apart): nothing
        # correspondence-free is determined there
        hint = (f"{details['reassigned']} of {n} records were re-paired by the screw invariants of the moving arm's "
                f"motions, and the fit on that pairing is refused: within a group the motions differ by "
                f"too little against the noise to tell the records apart, and no correspondence-free estimate is "
                f"determined then. Capture larger motions (rotations of tens of degrees about varied axes) within "
                f"each group, or record time stamps so the rows pair by time.")
    msg = f"correspondence='unknown': {what}. {hint}"
    if isinstance(err, ImplausibleDataError):
        return ImplausibleDataError(msg, cause=err.cause, factor=err.factor, findings=err.findings)
    return DegenerateDataError(msg, getattr(err, "directions", None))


calibrate.__doc__ = (calibrate.__doc__ or "").replace("{options}", _OPTIONS_DOC)
