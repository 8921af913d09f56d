"""The options of a calibration (CalibrationParams), their ranges, and the engine's constants:
each decision rule's level or tolerance, with the reason for its value.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from axbycz.engine.initialization import CONSENSUS_MAX_SUBSETS
from axbycz.engine.noise_estimation import NOISE_MODELS
from axbycz.engine.mistakes import PlausibilityLimits
from axbycz.engine.stats import chi2_isf, chi2_quantile, norm_isf


#: How the estimates are obtained: maximum likelihood, the linear method, or held at the guess
#: ("fixed": every unknown given; the noise, outliers and residuals are those of the data at it).
METHODS = ("mle", "linear", "fixed")
ROBUST_DEFAULT = "auto"
COVARIANCES = ("auto", "model", "sandwich", "hac")
#: Residual degrees of freedom needed to estimate noise levels (a variance from 6 dof has a
#: relative standard error of 58%; fewer is guessing).
MIN_NOISE_DOF = 6
#: The pose that is the sensor's measurement in every problem of the family.
SENSOR = "B"
#: Relative change of the propagated residual covariances (at fixed sigmas) below which the
#: given-noise reference has settled: 0.1% changes the weights, hence the estimate, negligibly.
COV_SETTLED = 1e-3
#: A residual covariance whose smallest eigenvalue is below this fraction of its largest is
#: singular (about 100 times double precision: the whitening would lose every digit).
SINGULAR_RATIO = 1e-14
#: Tolerance of the REML scoring at the initial estimate (rough: the first pass refines it) and
#: after each optimization, relative to the largest sigma of a block.
REML_TOL_START, REML_TOL = 0.05, 1e-2
#: Leverages above 1 - LEVERAGE_FLOOR are clipped in the standardized residuals (a measurement
#: the fit reproduces exactly carries no residual information).
LEVERAGE_FLOOR = 1e-6
#: The adequacy test needs this many measurements (its statistic is chi-square for large N).
ADEQUACY_MIN_N = 8
#: p-value below which a test (given noise, model adequacy) raises a warning.
WARN_P = 1e-3
#: Without scale="estimate", data whose one-step scale estimate of B's translations is
#: SCALE_GROSS_REL or more from 1 and more than SCALE_Z posterior sigmas from it (10 sigma is
#: never noise) ...
SCALE_Z = 10.0
#: A scale this far from 1 is no metric sensor's calibration error (a camera's focal length or
#: a depth bias err by a few percent): refused when significant; nearer 1 it is warned of.
SCALE_GROSS_REL = 0.2
#: Two-sided level of the score test of B's scale s = 1 that warns (z beyond its quantile).
SCALE_WARN_ALPHA = 1e-3
SCALE_WARN_Z = float(norm_isf(SCALE_WARN_ALPHA / 2))
#: One-sided level of the score test of a camera's depth noise in B's residuals that notes it
#: (checks.camera_noise_note).
CAMERA_NOTE_ALPHA = 1e-3
#: ... and only when the scale is at least this far from 1 (see check_scale).
SCALE_WARN_REL = 1e-3
#: Data whose misfit at the initial estimate exceeds this many times the plausibility limits are refused
#: before the full fit (see screen_plausibility).
EARLY_FACTOR = 3.0
#: The diagnosis compares candidate fixes on at most this many measurements (evenly spread: a
#: median misfit from 100 residuals is good to about 10%, far finer than the factor 10 it judges).
DIAGNOSIS_N = 100
#: Multi-start seeds per candidate fix in the diagnosis (the right fix fits plainly: its closed
#: form needs no search; the wrong ones would spend the whole budget).
DIAGNOSIS_SEEDS = 4
#: Iterations of the paper's rotation iteration per start in the diagnosis (one round).
DIAGNOSIS_ITERATIONS = 30
#: Consensus subsets per candidate fix in the diagnosis of implausible data.
DIAGNOSIS_SUBSETS = 60
#: ... or whose translation residuals become this many times smaller with B scaled.
SCALE_FIT = 2.0
#: Arm rotations spanning a second axis by less than this (rad RMS; 0.2 arcsec, finer than any
#: arm reports) rotate about one axis exactly: refused before any fit.
EXACT_EXCITATION_RAD = 1e-6
#: The determinacy test (axbycz.engine.observability, test 3) runs only where the smallest eigenvalue of
#: the scaled information is below this many times the relative noise level squared (rotation
#: variance plus translation variance over the data's squared length scale).  The noise-made
#: information's largest scaled eigenvalue is kappa times that level, kappa 0.5-5.8 measured on
#: every simulated cell (two PUMAs, UR5 + Panda, eye-in-hand UR5, one arm still, AX=XB, AX=YB,
#: the humanoid twin, degenerate sets), so where the test is skipped every direction holds at
#: least 1000 / kappa >= 170 times the noise's information, far above any critical value (at most
#: chi2_isf(alpha, 1) = 10.8 at alpha = 1e-3): skipping it changes no decision unless kappa
#: exceeded 90.  Only a shortcut: the test costs one Jacobian evaluation per noise coordinate.
DETERMINACY_GATE = 1e3
#: The determinacy test takes each estimated noise level (variance component) at its estimate plus
#: this many standard errors (a one-sided 97.7% bound): the noise's information grows with the
#: noise, and a level estimated low would pass directions the noise alone informs (measured: arm
#: 1 about one axis, 200 records, A's rotation sigma estimated 0.79 mrad for 1.0, q 1.63 against
#: 1.03 with the noise given).  Given noise is taken as given.
DETERMINACY_NOISE_Z = 2.0
#: The profile check moves this many posterior sigmas along each weak direction ...
PROFILE_K = 3.0
#: ... the weakest this many directions the determinacy test examined.
PROFILE_DIRECTIONS = 3
#: The sandwich covariance is advised only when it raises some parameter's sigma by this factor: on real sets the model covariance is within 0.3-1.8x of a jackknife and the
#: sandwich within 0.5-1.4x, so smaller differences change nothing a user would do.
SANDWICH_MATTERS = 1.5
#: The adequacy p-value and the sandwich inflation beyond which the residuals are no noise the
#: model knows (a rejection at 1e-12 with sigmas 10x off): the diagnosis looks for a mistake.
GROSS_ADEQUACY_P, GROSS_INFLATION = 1e-12, 10.0
#: ... or an estimated noise component at this fraction of its plausible limit or more (arms
#: and sensors are far better: the real sets' noise sits at a few percent of the limits).
GROSS_NOISE_FRACTION = 0.25
#: ... or this fraction of the measurements flagged as outliers (half the plausible limit,
#: ``limits.max_outlier_fraction``; data without a mistake flag 2-8% on realistic PnP sets,
#: benchmarks/results_judgement.md): the diagnosis costs time only, it refuses on a fix alone.
GROSS_OUTLIER_FRACTION = 0.25


@dataclass
class CalibrationParams:
    """Options of calibrate(), calibrate_axxb(), calibrate_axyb() (as gtsam.LevenbergMarquardtParams).

    Attributes
    ----------
    max_iterations : int
        Levenberg-Marquardt iterations in all (over every optimization of the alternation).
    noise_passes : int
        Most alternations of optimization and noise estimation (per stage).
    noise_tol : float
        The alternation ends once every estimated noise sigma moves by less than this
        fraction (0.1).  The estimate returned is always re-optimized under the final noise
        model (the step test below); after that step the residuals move by a small fraction
        of a sigma, so re-estimating the noise would move it far less than this tolerance.
    step_tol_sigma : float
        Converged when the remaining Gauss-Newton step is below this many posterior standard
        deviations (Mahalanobis length; 0.01 sigma is far below what the data resolve).
    noise_model : "isotropic", "per_axis" or "camera"
        Estimated noise per pose: isotropic rotation and translation variances, or, for the
        sensor pose B, one variance per axis of its own tangent (the target frame), or, for B
        the target seen by a camera (PnP), noise in the camera frame shaped as PnP's: rotation
        and lateral translation growing as the distance, depth as its square (not for AX=XB,
        whose B are motions).
    covariance : "auto", "model", "sandwich" or "hac"
        Reported covariance ("auto", the default: the model's, except where the evidence
        rejects it and another raises some sigma by SANDWICH_MATTERS or more, with a note: for
        records in time order whose residuals are correlated (the lag-1 test at WARN_P) the HAC,
        else where the adequacy test rejects the noise model (at WARN_P) the model's raised to
        the sandwich in every direction where that is larger, "model+sandwich"): the inverse
        information under the noise model, or the
        Huber-White sandwich (per-measurement scores, leverage-corrected), honest when the
        noise model is wrong, or the HAC (Newey-West) sandwich, honest also when the errors of
        records in time order are correlated (drifting trajectories; the records' order taken
        as time: streams are).
    robust_threshold : float or None
        Threshold of the Cauchy/Huber loss on the whitened residual norm (default
        sqrt of the 95% chi2_6 quantile, 3.55).
    outlier_alpha : float
        Family-wise rate of false outlier flags on clean data (0.01).
    outlier_quantile : float or None
        If set, flags by this per-measurement chi2_6 quantile instead (no family-wise control).
    max_sigma_rot, max_sigma_trans : float
        Posterior sigmas (rad, m) above which a direction counts as undetermined (0.25 rad, 14
        deg, and 0.25 m, half the longest plausible hand-eye or tool offset: a 3-sigma range
        wider than the unknown itself).
    determinacy_alpha : float
        Level of the determinacy test (axbycz.engine.observability, test 3): the probability that a
        direction the data do not determine, whose information is the noise's alone, passes as
        determined (1e-3); 1 switches the test off.
    profile_factor : float
        The profile check: moving 3 posterior sigmas along a weak direction (one the determinacy
        test examined) must change the cost by 4.5 (3^2 / 2) within this factor (2), else the
        likelihood there is not the quadratic the covariance assumes and the direction is
        refused; inf switches it off.
    warn_sigma_rot, warn_sigma_trans : float
        A result is warned of where an unknown's largest rotation (translation) sigma exceeds
        these (1 deg, 5 mm: what a user of a calibration accepts).
    seeds, seed : int
        Multi-start seeds and the seed of every random draw of the initializer.
    consensus_subsets : int
        At most this many random subsets are tried by the consensus initialization.
    check_plausibility : bool
        Refuse noise levels no sensor or arm has (ImplausibleDataError).
    hold : dict or None
        Components held at given values instead of estimated, ``{"X": {"tz": 0.12}}``: the
        translation of an unknown ``T_a_b`` along frame a's x, y or z (metres); for motion that
        leaves them undetermined (a SCARA, a planar base: rotations about one axis).  The result's
        notes say which were held (axbycz.engine.constraints).
    prior : dict or None
        Gaussian priors on unknowns, ``{"X": (pose, cov)}`` (4x4 or gtsam.Pose3; 6x6 covariance in
        the Pose3 tangent at the pose, rotation rad first, then translation m).
    limits : PlausibilityLimits
        Those levels, and the largest plausible fraction of outliers.
    """

    max_iterations: int = 100
    noise_passes: int = 10
    noise_tol: float = 0.1
    step_tol_sigma: float = 1e-2
    noise_model: str = "isotropic"
    covariance: str = "auto"
    robust_threshold: float | None = None
    outlier_alpha: float = 0.01
    outlier_quantile: float | None = None
    max_sigma_rot: float = 0.25
    max_sigma_trans: float = 0.25
    determinacy_alpha: float = 1e-3
    profile_factor: float = 2.0
    warn_sigma_rot: float = float(np.radians(1.0))
    warn_sigma_trans: float = 5e-3
    seeds: int = 48
    seed: int = 0
    consensus_subsets: int = CONSENSUS_MAX_SUBSETS
    check_plausibility: bool = True
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)
    hold: dict | None = None
    prior: dict | None = None

    def outlier_level(self, n: int) -> float:
        """Squared whitened residual norm above which one of n measurements is flagged."""
        if self.outlier_quantile is not None:
            return chi2_quantile(self.outlier_quantile, 6)
        return chi2_isf(min(self.outlier_alpha / max(n, 1), 0.5), 6)

    def outlier_rule(self, n: int) -> str:
        if self.outlier_quantile is not None:
            return f"per-measurement chi2_6 quantile {self.outlier_quantile}"
        return f"chi2_6 quantile 1 - {self.outlier_alpha:g}/{n} (family-wise {self.outlier_alpha:g})"



def refuse_constraints(params: CalibrationParams, where: str) -> None:
    """ValueError for ``hold`` / ``prior`` given to an entry point that does not apply them."""
    given = [k for k in ("hold", "prior") if getattr(params, k)]
    if given:
        raise ValueError(f"{' and '.join(given)} {'apply' if len(given) > 1 else 'applies'} to one set of unknowns "
                         f"(calibrate, calibrate_axxb, calibrate_axyb, calibrate_axby, hand_eye, robot_world, "
                         f"calibrate_streams, calibrate_joints in its default mode), not to {where}")


def resolve_params(params: CalibrationParams | None, options: dict) -> CalibrationParams:
    """``params`` (default CalibrationParams()) with the keyword ``options`` applied, every field
    checked against its range: TypeError for an unknown option, ValueError naming the option
    and its range."""
    params = CalibrationParams() if params is None else params
    if not isinstance(params, CalibrationParams):
        raise TypeError(f"params must be a CalibrationParams, got {type(params).__name__}")
    known = {f.name for f in dataclasses.fields(CalibrationParams)}
    unknown = set(options) - known
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)}; known: {sorted(known)}")
    params = dataclasses.replace(params, **options)
    if params.noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model must be one of {NOISE_MODELS}, got {params.noise_model!r}")
    if params.covariance not in COVARIANCES:
        raise ValueError(f"covariance must be one of {COVARIANCES}, got {params.covariance!r}")
    for name, ok, what in _PARAM_RANGES:
        value = getattr(params, name)
        if value is None and name in _OPTIONAL_PARAMS:
            continue
        try:
            good = bool(ok(value))
        except TypeError:
            good = False
        if not good:
            raise ValueError(f"{name} must be {what}, got {value!r}")
    if not isinstance(params.limits, PlausibilityLimits):
        raise TypeError(f"limits must be a PlausibilityLimits, got {type(params.limits).__name__}")
    for f in dataclasses.fields(PlausibilityLimits):
        v = getattr(params.limits, f.name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0) or \
                (f.name == "max_outlier_fraction" and v >= 1):
            raise ValueError(f"limits.{f.name} must be {'in (0, 1)' if f.name == 'max_outlier_fraction' else 'a positive number'}, "
                             f"got {v!r}")
    return params


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_pos(v) -> bool:
    return bool(isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) and
                math.isfinite(v) and v > 0)


#: CalibrationParams' ranges: (field, test, the range in words); refused with a ValueError naming both.
_PARAM_RANGES = (
    ("max_iterations", lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    ("noise_passes", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    ("noise_tol", _is_pos, "a positive number"),
    ("step_tol_sigma", _is_pos, "a positive number"),
    ("robust_threshold", _is_pos, "a positive number (or None: the default 3.55)"),
    ("outlier_alpha", lambda v: 0 < v < 1, "in (0, 1)"),
    ("outlier_quantile", lambda v: 0 < v < 1, "in (0, 1) (or None)"),
    ("max_sigma_rot", lambda v: v > 0, "a positive number of radians (inf: no limit)"),
    ("max_sigma_trans", lambda v: v > 0, "a positive number of metres (inf: no limit)"),
    ("determinacy_alpha", lambda v: 0 < v <= 1, "in (0, 1] (1: the test off)"),
    ("profile_factor", lambda v: v >= 1, "a number >= 1 (inf: the check off)"),
    ("warn_sigma_rot", _is_pos, "a positive number of radians"),
    ("warn_sigma_trans", _is_pos, "a positive number of metres"),
    ("seeds", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    ("seed", _is_int, "an integer"),
    ("consensus_subsets", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    ("check_plausibility", lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
)
_OPTIONAL_PARAMS = ("robust_threshold", "outlier_quantile")
