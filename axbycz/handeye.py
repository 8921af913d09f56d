"""Hand-eye (AX=XB) and robot-world (A X B = Y) calibration from absolute poses, in the file
conventions of every command: A_i = base -> flange, B_i = the target as the sensor measures it
(target in the sensor frame: OpenCV's target2cam, solvePnP's output).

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

Covariances are 6x6 in GTSAM's Pose3 tangent (right perturbation, rotation first).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from axbycz.engine.threads import blas_limited
from axbycz.calibration import calibrate_axby, calibrate_axxb
from axbycz.errors import DegenerateDataError
from axbycz.factors.measurements import measurement_stack
from axbycz.result import CalibrationResult
from axbycz.engine.validation import as_covariances, as_pose_array, check_same_length

__all__ = ["hand_eye", "robot_world", "PAIRS"]

#: Motions formed from the absolute poses (None: none, the robot-world loop on every pose).
PAIRS = (None, "disjoint", "consecutive", "all")


def _adjoints(T: np.ndarray) -> np.ndarray:
    """(N, 6, 6) GTSAM adjoints of poses (N, 4, 4), as the measurement stack computes them."""
    return measurement_stack({"T": T}).adjoints["T"]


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
def hand_eye(A, B, *, cov_A=None, cov_B=None, pairs: str | None = None, **kwargs) -> CalibrationResult:
    """X = flange -> sensor from absolute poses A (base -> flange) and B (target in the sensor
    frame), the target fixed; kwargs as calibrate_axxb (noise "estimate", robust, ...).

    pairs : None (default), "disjoint", "consecutive" or "all"
        None: every pose in the robot-world loop ``A_i X B_i = Y``, the target's pose Y
        (base -> target) a second unknown (in the result beside X); else the relative motions
        of those pairs of poses in ``A X = X B`` (module docstring), with the noise of A and B
        (unless given) estimated on the absolute poses and propagated to the motions.
    """
    if pairs is None:
        r = robot_world(A, B, cov_A=cov_A, cov_B=cov_B, **kwargs)
        return dataclasses.replace(r, diagnostics=r.diagnostics.with_notes(
            ["hand-eye from every pose through the robot-world loop A X B = Y: Y (base -> target) is "
             "estimated with X"]))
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
        note = (f"pairs={pairs!r}: motions sharing a pose are correlated, so the reported covariance is "
                "optimistic; the default (pairs=None: every pose in the robot-world loop) gives an honest one")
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


@blas_limited
def robot_world(A, B, *, cov_A=None, cov_B=None, **kwargs) -> CalibrationResult:
    """X = flange -> sensor and Y = base -> target from ``A_i X B_i = Y`` (A base -> flange, B
    the target in the sensor frame); kwargs as calibrate_axby."""
    return calibrate_axby(A, B, cov_A=cov_A, cov_B=cov_B, **kwargs)
