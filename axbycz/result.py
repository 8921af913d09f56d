"""Calibration results as data: estimates, covariances, residuals, diagnostics.

Covariances are 6x6 blocks in GTSAM's Pose3 tangent at the estimate: right perturbation
``T_true = T_est Exp(xi)``, ``xi = [rotation (rad); translation (m)]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import gtsam
import numpy as np

__all__ = ["COVARIANCE_CONVENTION", "Residuals", "NoiseSummary", "CalibrationResult", "Diagnostics",
           "Initialization", "InitializationDetails", "PoseEstimates", "JointCovariance", "FRAMES", "frames_of",
           "verdict"]

COVARIANCE_CONVENTION = (
    "6x6 covariance in GTSAM's Pose3 tangent at the estimate: right perturbation "
    "T_true = T_est * Exp(xi), xi = [rotation (rad) x, y, z; translation (m) x, y, z]"
)


class PoseEstimates:
    """What every result shares (a batch calibration, one from images, an online one as it
    runs): ``estimates`` (unknown -> gtsam.Pose3) and ``X``, ``Y``, ``Z`` from them (None where
    the problem has no such unknown), ``covariance(name)`` (6x6 per unknown, GTSAM's Pose3
    tangent at the estimate, right perturbation, rotation first) and the sigmas from it."""

    if TYPE_CHECKING:                  # a dataclass field in the results, a property online
        @property
        def estimates(self) -> dict: ...

    def covariance(self, name: str) -> np.ndarray:
        raise NotImplementedError

    @property
    def X(self) -> gtsam.Pose3 | None:
        return self.estimates.get("X")

    @property
    def Y(self) -> gtsam.Pose3 | None:
        return self.estimates.get("Y")

    @property
    def Z(self) -> gtsam.Pose3 | None:
        return self.estimates.get("Z")

    def sigmas_deg_mm(self, name: str) -> tuple:
        """1-sigma of unknown ``name``: (rotation about x, y, z in deg, translation x, y, z in mm)."""
        s = np.sqrt(np.diag(self.covariance(name)))
        return np.degrees(s[:3]), 1e3 * s[3:]


class JointCovariance(PoseEstimates):
    """A result with a joint covariance ``joint_cov`` over its ``parameters`` in order (the
    unknown poses first, 6 rows each; :meth:`width` gives any other parameter's rows)."""

    problem: str
    unknowns: tuple
    joint_cov: np.ndarray | None

    @property
    def parameters(self) -> tuple:
        return tuple(self.unknowns)

    def width(self, name: str) -> int:
        """Rows of parameter ``name`` in the joint covariance (6 for an unknown pose)."""
        return 6 if name in self.unknowns else 1

    def index(self, name: str) -> slice:
        """The rows / columns of parameter ``name`` (see ``parameters``) in the joint covariance."""
        start = 0
        for p in self.parameters:
            width = self.width(p)
            if p == name:
                if self.joint_cov is not None and start + width > len(self.joint_cov):
                    # placements / robots / tools refine the poses jointly, not the scale
                    raise KeyError(f"{name!r} is not in this result's joint covariance (its "
                                   f"{len(self.joint_cov)} rows hold {', '.join(self.unknowns)})")
                return slice(start, start + width)
            start += width
        raise KeyError(f"{self.problem} has no parameter {name!r}; parameters are {self.parameters}")

    def joint_covariance(self) -> np.ndarray:
        """The joint marginal covariance of ``parameters``; ``index(name)`` gives a parameter's rows."""
        if self.joint_cov is None:
            raise ValueError(self._no_covariance())
        return self.joint_cov.copy()

    def _no_covariance(self) -> str:
        return "this result has no covariance"

    def covariance(self, name: str) -> np.ndarray:
        """Marginal covariance of parameter ``name`` (6x6 for an unknown pose: see
        COVARIANCE_CONVENTION)."""
        b = self.index(name)
        if self.joint_cov is None:
            raise ValueError(self._no_covariance())
        return self.joint_cov[b, b].copy()


@dataclass
class InitializationDetails:
    """What the initializer found on the way (None where it did not apply).

    Attributes
    ----------
    converged : bool
        The paper's rotation iteration converged (True for closed forms).
    kronecker_quality : float or None
        Quality of the Kronecker closed form (ratio of its two smallest singular values).
    kronecker_failed : str or None
        Why the Kronecker closed form failed, if it did.
    seeds : int
        Starts tried by the multi-start (0 if it did not run).
    other_minima : int
        Other minima the multi-start found that fit (nearly) as well as the best.
    consensus_subsets : int or None
        Random subsets the consensus tried (None if it did not run).
    """

    converged: bool = True
    kronecker_quality: float | None = None
    kronecker_failed: str | None = None
    seeds: int = 0
    other_minima: int = 0
    consensus_subsets: int | None = None


@dataclass
class Initialization:
    """Which initializer was used and what it gave.

    Attributes
    ----------
    method : str
        ``"guess"``, ``"kronecker"``, ``"multistart"``, ``"consensus"``, ``"closed_form"`` or
        ``"fixed"`` (method="fixed": the guess itself, its misfit from the loop's residuals).
    estimates : dict of str -> gtsam.Pose3
    rotation_rms_deg : float
        RMS rotation misfit of the loop at the estimate, degrees (from the algebraic cost).
    iterations : int
        Iterations of the paper's rotation iteration (0 for closed forms).
    details : InitializationDetails
    inliers : (N,) bool array or None
        Measurements the consensus kept (None: all were used).
    scale : float or None
        The scale of B's translations, when it is estimated (linear in the translation
        equations, solved with them).
    """

    method: str
    estimates: dict
    rotation_rms_deg: float
    iterations: int = 0
    details: InitializationDetails = field(default_factory=InitializationDetails)
    inliers: np.ndarray | None = None
    scale: float | None = None


@dataclass
class Diagnostics:
    """How a calibration ran (``CalibrationResult.diagnostics``).

    Attributes
    ----------
    condition : float
        Condition number of the information matrix (scaled, see axbycz.engine.observability).
    step_sigma : float
        The Gauss-Newton step left at the estimate, in posterior sigmas (``converged`` means
        it is below ``CalibrationParams.step_tol_sigma``).
    step_decrease : float
        The cost decrease that step would bring (0.5 step_sigma^2).
    robust : str or None
        The robust policy asked for ("auto", "cauchy", "huber" or None).
    used : (N,) bool array or None
        Measurements in the final fit.
    noise_iterations : int
        Fisher-scoring iterations of the noise estimation, all passes.
    warnings : list of str
        What to act on: each says what to do, and appears only when it changes the answer.
    notes : list of str
        Information: what the run decided on its own (outliers left out, components pooled,
        duplicate stamps dropped, weakly determined directions and their sigmas).
    covariance : str or None
        Which covariance the result reports: "model", "sandwich", "hac" or "model+sandwich" (the
        model's raised to the sandwich where that is larger; None: no covariance).
    model_covariance, sandwich_covariance : (6U, 6U) arrays or None
        Both covariances (the sandwich only when asked or when the adequacy test rejects).
    covariance_inflation, covariance_inflation_worst : float or None
        Sandwich over model covariance: mean and worst over directions.
    encoder_mode : str or None
        calibrate_joints only: "propagated" or "joint_space".
    scale_test : dict or None
        The score test of the sensor's scale (s = 1; axbycz.engine, the scale check): ``factor`` (the
        one-step estimate of B's translation scale), ``z`` (its distance from 1 in sigmas) and
        ``warned`` (whether the result warns); None when not run (scale estimated, linear method).
    camera_test : dict or None
        The score test of a camera's depth noise in B's residuals (axbycz.engine, the camera-noise
        check): ``z``, ``p`` (one-sided) and ``noted`` (whether the notes name
        ``noise_model='camera'``); None when not run (B's noise given, the camera model, a
        problem whose B is no target seen by the sensor, the linear method).
    serial_test : dict or None
        Records in time order (streams, or ``covariance="hac"``): the lag-1 autocorrelation test
        of the standardized residuals (``statistic``, ``dof``, ``p_value``, ``rho`` per component,
        and ``bandwidth``, the HAC's Bartlett bandwidth in records, when it was computed).
    hac_covariance : (6U, 6U) array or None
        The HAC (Newey-West) covariance, computed when asked or when the test above rejects
        independence (GTSAM's Pose3 tangent at the estimate, as every covariance).
    held : dict
        Components held at the user's values instead of estimated, ``{"X": {"tz": 0.12}}`` (m).
    priors : tuple
        The unknowns that had a prior.
    """

    condition: float = float("nan")
    step_sigma: float = 0.0
    step_decrease: float = 0.0
    robust: str | None = None
    used: np.ndarray | None = None
    noise_iterations: int = 0
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    covariance: str | None = None
    model_covariance: np.ndarray | None = None
    sandwich_covariance: np.ndarray | None = None
    covariance_inflation: float | None = None
    covariance_inflation_worst: float | None = None
    encoder_mode: str | None = None
    scale_test: dict | None = None
    camera_test: dict | None = None
    serial_test: dict | None = None
    hac_covariance: np.ndarray | None = None
    held: dict = field(default_factory=dict)
    priors: tuple = ()

    def with_notes(self, notes) -> "Diagnostics":
        """A copy with ``notes`` added (before the run's own)."""
        from dataclasses import replace
        return replace(self, notes=list(notes) + list(self.notes))

    def with_warnings(self, warnings_) -> "Diagnostics":
        """A copy with ``warnings_`` added (after the run's own)."""
        from dataclasses import replace
        return replace(self, warnings=list(self.warnings) + list(warnings_))


@dataclass
class Residuals:
    """Per-measurement loop residuals at the estimate.

    Attributes
    ----------
    vectors : (N, 6) array
        ``Log(R^-1 L)`` of each loop (rad, m), rotation first, in the loop's end frame.
    rotation_deg : (N,) array
        Rotation angle of each residual, degrees.
    translation_mm : (N,) array
        Translation norm of each residual, millimetres.
    whitened : (N,) array
        Mahalanobis norm ``sqrt(e^T Sigma_e^-1 e)`` under the (given or estimated) noise.
    covariances : (N, 6, 6) array or None
        The residual covariances ``Sigma_e`` of the final noise model (GTSAM Pose3 tangent of
        the loop's end frame, rotation first).
    """

    vectors: np.ndarray
    rotation_deg: np.ndarray
    translation_mm: np.ndarray
    whitened: np.ndarray
    covariances: np.ndarray | None = None

    @classmethod
    def from_vectors(cls, vectors: np.ndarray, residual_covs: np.ndarray,
                     whitened_sq: np.ndarray | None = None) -> "Residuals":
        """Residuals from (N, 6) vectors and their (N, 6, 6) covariances (``whitened_sq``: the
        squared Mahalanobis norms, if the caller has them already)."""
        w = whitened_sq if whitened_sq is not None else \
            np.einsum("ni,ni->n", vectors, np.linalg.solve(residual_covs, vectors[..., None])[..., 0])
        return cls(vectors=vectors,
                   rotation_deg=np.degrees(np.linalg.norm(vectors[:, :3], axis=1)),
                   translation_mm=1e3 * np.linalg.norm(vectors[:, 3:], axis=1),
                   whitened=np.sqrt(np.maximum(w, 0.0)), covariances=np.asarray(residual_covs))

    def summary(self) -> dict:
        """RMS and max of rotation (deg), translation (mm) and whitened norm."""
        out = {}
        for name in ("rotation_deg", "translation_mm", "whitened"):
            v = getattr(self, name)
            out[name] = {"rms": float(np.sqrt(np.mean(v ** 2))), "max": float(v.max())}
        return out


@dataclass
class NoiseSummary:
    """The measurement-noise model the estimate used.

    source is ``"given"`` (the caller's cov_*), ``"estimated"`` (nothing given: the noise of
    every measured pose estimated from the residuals by REML, the fit's degrees of freedom
    removed) or ``"given+estimated"`` (given covariances plus the estimated noise of the
    poses passed as ``"estimate"``).  ``estimated_pose`` names the estimated poses
    (comma-separated).  ``components`` lists each estimated variance component: ``name``,
    ``kind`` (rotation / translation), ``poses`` (several when the data cannot separate them:
    ``pooled``, sigma their root-sum-square), ``axis`` (None: isotropic), ``sigma`` (rad or m)
    and ``sigma_se`` (its standard error).  ``sigma_rot_rad`` / ``sigma_trans_m``: the
    isotropic components that include the sensor B.  chi2 is the sum of squared whitened
    residuals of the measurements kept over ``dof`` degrees of freedom; p_value is
    P(chi2_dof > chi2) (meaningful for given noise).  ``adequacy``: a test that the
    standardized residuals have the model's covariance (meaningful with estimated noise
    too).  ``outlier_threshold``: whitened norm above which a measurement is flagged, by
    ``outlier_rule``.
    """

    source: str
    estimated_pose: str | None
    sigma_rot_rad: float | None
    sigma_trans_m: float | None
    chi2: float
    dof: int
    p_value: float
    passes: int = 1
    components: list = field(default_factory=list)
    model: str = "isotropic"
    adequacy: dict | None = None
    outlier_threshold: float | None = None
    outlier_rule: str = ""

    def pose_covariances(self, measured) -> dict:
        """Per measured pose, the 6x6 covariance of its *estimated* noise (GTSAM Pose3 tangent,
        right perturbation, rotation first): a pooled component's variance split equally
        between its poses; None for a pose with no estimated component.  The camera model's
        components (noise growing with the distance) are summarized at the median distance."""
        out: dict = {m: None for m in measured}
        # a camera component (noise_model="camera") at the median distance, its lateral and depth
        # parts spread over the three axes (2/3 and 1/3 of the block): an isotropic summary
        share = {None: 1.0, "rot": 1.0, "lateral": 2 / 3, "depth": 1 / 3}
        for comp in self.components:
            var = comp["sigma"] ** 2 / len(comp["poses"]) * share[comp.get("shape")]
            block = slice(0, 3) if comp["kind"] == "rotation" else slice(3, 6)
            for pose in comp["poses"]:
                if pose not in out:
                    continue
                if out[pose] is None:
                    out[pose] = np.zeros((6, 6))
                idx = list(range(6))[block] if comp["axis"] is None else [block.start + comp["axis"]]
                out[pose][idx, idx] += var
        return out

    def sigma(self, pose: str, kind: str = "rotation") -> float | None:
        """The isotropic sigma (rad or m) of the component of ``kind`` that holds ``pose``."""
        for c in self.components:
            if pose in c["poses"] and c["kind"] == kind and c["axis"] is None:
                return c["sigma"]
        return None


#: The frames of each unknown, by problem (T_parent_child: points of child into parent).
FRAMES = {"AXB=YCZ": {"X": ("flange1", "sensor"), "Y": ("base1", "base2"), "Z": ("flange2", "tool")},
          "AX=XB": {"X": ("flange", "sensor")},
          "AX=YB": {"X": ("flange", "sensor"), "Y": ("base", "target")},
          "AXB=Y": {"X": ("flange", "sensor"), "Y": ("base", "target")},
          # one arm by its mount (calibrations from images; hand_eye / robot_world's mount=)
          "eye_in_hand": {"X": ("flange", "sensor"), "Y": ("base", "target")},
          "eye_to_hand": {"X": ("flange", "target"), "Y": ("base", "sensor")}}
#: one-arm results name their frames "base", "flange": the roles "base1", "flange1" that
#: ``--frames`` and the exports (axbycz.io.robot_exports) name
ROLE_OF = {"base": "base1", "flange": "flange1"}


def verdict(result) -> dict:
    """The one-line answer a robotics engineer reads first, as data: per unknown its 3-sigma
    bound in the worst direction (``rot_deg``, ``trans_mm``: 3 sqrt of the largest eigenvalue of
    the rotation or translation block of its covariance; None without a covariance) and
    ``data_ok`` (converged and no warning) with the first warning when not."""
    bounds: dict = {}
    for name in result.unknowns:
        try:
            C = np.asarray(result.covariance(name), dtype=float)
        except (KeyError, ValueError):
            bounds[name] = {"rot_deg": None, "trans_mm": None}
            continue
        worst = [3.0 * float(np.sqrt(max(np.linalg.eigvalsh(C[b, b])[-1], 0.0))) for b in (slice(0, 3), slice(3, 6))]
        bounds[name] = {"rot_deg": float(np.degrees(worst[0])), "trans_mm": 1e3 * worst[1]}
    warnings = list(result.warnings)
    ok = bool(getattr(result, "converged", True)) and not warnings      # (image fits: converged or raised)
    first = None if ok else (warnings[0] if warnings else "the optimization did not converge")
    return {"unknowns": bounds, "data_ok": ok, "warnings": len(warnings), "first_warning": first}


def frames_of(result) -> dict:
    """unknown -> (parent, child) frame names of ``result`` (its own where it names them, else
    its problem's: FRAMES)."""
    return dict(getattr(result, "frames", None) or FRAMES.get(result.problem, {}))


@dataclass
class CalibrationResult(JointCovariance):
    """Estimates of a loop calibration (AXB=YCZ, AX=XB or AX=YB) and their uncertainty.

    ``X``, ``Y``, ``Z`` are gtsam.Pose3 (None where the problem has no such unknown).
    ``information`` is the Gauss-Newton information matrix of the unknowns at the estimate
    (blocks in ``unknowns`` order, then the scale when estimated).  ``scale``: the estimated
    factor of B's translations (``calibrate(..., scale="estimate")``), else None.
    ``joint_angles`` (joint-space encoder mode only) holds the
    posterior joint angles ``q1``, ``q2`` (N, dof) and their covariances ``cov_q1``,
    ``cov_q2`` (N, dof, dof), radians; with ``kinematic_sigma`` also the arms' posterior joint
    placement errors ``placement_A`` / ``placement_C`` (6 dof: [rot; trans] per joint, rad and
    m) and their covariances ``cov_placement_A`` / ``cov_placement_C``.
    """

    problem: str
    unknowns: tuple
    estimates: dict
    method: str
    joint_cov: np.ndarray | None
    residuals: Residuals
    outliers: np.ndarray
    iterations: int
    cost: float
    converged: bool
    initialization: Initialization
    noise: NoiseSummary
    information: np.ndarray | None = None
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    joint_angles: dict | None = None
    scale: float | None = None
    #: calibrate_streams only: stream name -> {"value": s, "sigma": s} (seconds added to that
    #: stream's stamps to put them on the sensor clock) and the synchronization report
    time_offsets: dict | None = None
    sync: dict | None = None
    #: the time-shift variables of the graph (calibrate_streams' refinement): pose -> {"value", "sigma"}
    time_shifts: dict | None = None
    #: calibrate(..., placement= / robot= / tool=): the grouping, its labels and their sizes
    groups: dict | None = None
    #: calibrate(..., correspondence="unknown"): the pairing recovered (axbycz.engine.correspondence:
    #: "still" arm per group, "reassigned" records, "rows" of A and C paired with each B row)
    correspondence: dict | None = None
    #: unknown -> (parent, child): the frames each unknown maps between where the call knows
    #: them by name (robot_world / hand_eye: the mount's), else None (:func:`frames_of`)
    frames: dict | None = None

    @property
    def scale_sigma(self) -> float | None:
        """1-sigma of the estimated scale of B's translations (None if not estimated or not in
        the joint covariance); its row follows the unknowns' blocks (``index("scale")``)."""
        if self.scale is None or self.joint_cov is None:
            return None
        try:
            return float(np.sqrt(max(self.covariance("scale")[0, 0], 0.0)))
        except KeyError:          # not in the joint covariance (grouped refinement)
            return None

    @property
    def warnings(self) -> list:
        """What to act on (each says what to do)."""
        return list(self.diagnostics.warnings)

    @property
    def notes(self) -> list:
        """Information on what the run decided (no action needed)."""
        return list(self.diagnostics.notes)

    @property
    def parameters(self) -> tuple:
        """The joint covariance's parameters in order: the unknown poses (6 columns each), then
        "scale" when estimated, then a time shift "dt_<pose>" per shifted stream (1 each)."""
        return tuple(self.unknowns) + (("scale",) if self.scale is not None else ()) + \
            tuple(f"dt_{m}" for m in (self.time_shifts or {}))

    def _no_covariance(self) -> str:
        return f"method={self.method!r} gives no covariance; use method='mle'"

    def covariance(self, name: str) -> np.ndarray:
        """Marginal covariance of parameter ``name``: 6x6 for an unknown pose (see
        COVARIANCE_CONVENTION), 1x1 for "scale" or a time shift "dt_<pose>" (s^2)."""
        return super().covariance(name)
