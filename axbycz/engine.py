"""The one estimation pipeline of the loop family (AXB=YCZ, AX=XB, AX=YB, AXB=Y): every entry
point (axbycz.calibration, groups, joints, streams, online) builds its problem for
:func:`solve`.

Stages, each a function, the data flowing one way (see :func:`solve`):

    _validate -> _check_excitation -> _initialize -> _screen_plausibility
              -> _reweight_and_optimize -> _finish (information, convergence) -> degeneracy,
                 plausibility, scale and clock-offset tests -> _covariance -> the result

* **Noise.**  Given covariances of the measured poses are propagated to each measurement's
  residual at the current estimate (axbycz.factors.loop).  Poses whose noise is not given
  (all of them by default) get variance components (axbycz.noise_estimation): isotropic
  rotation and translation variances per pose (or per axis for the sensor B), estimated by
  REML with the fit's degrees of freedom removed, pooled where the data cannot separate
  them.  Estimate and noise model alternate until the noise sigmas move by less than
  ``noise_tol``; the estimate returned is always the optimum under the final noise model.
* **Outliers.**  The default ``robust="auto"`` initializes by consensus when gross outliers
  are seen, fits with a Cauchy loss (scale: the current noise model) while any measurement
  is flagged, then leaves the flagged ones out: the estimate and covariance are the Gaussian
  maximum-likelihood fit of the rest.  A measurement is flagged when its squared whitened
  residual exceeds the chi2_6 quantile ``1 - outlier_alpha / N`` (family-wise: on clean data
  the chance of any false flag is about ``outlier_alpha``, whatever N).
* **Convergence** is judged at the end, under the final noise model: the remaining
  Gauss-Newton step must be below ``step_tol_sigma`` posterior standard deviations
  (Mahalanobis length), whatever the optimizer's iteration count.
* **Refusals.**  Too few measurements or degrees of freedom for the noise model, several
  exact solutions, directions not determined beyond the noise (DegenerateDataError); noise
  levels no sensor or arm has, most data outliers (ImplausibleDataError, naming the likely
  mistake).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import gtsam
import numpy as np

from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.axxb import AXXB
from axbycz.factors.axyb import AXBY, AXYB
from axbycz.factors.batch import whitening
from axbycz.factors.measurements import MeasurementStack, measurement_stack
from axbycz.factors.loop import SCALE, LoopModel, noise_transfers, parameter_names, shift_name
from axbycz.factors.noise import ROBUST_LOSSES, m_estimator
from axbycz.graph import build_graph, default_keys, initial_values, read_estimates
from axbycz.marginals import information, joint_marginal_covariance
from axbycz.optimizer import optimize
from axbycz.residuals import residual_vectors, residuals_and_jacobians
from axbycz.initialization import CONSENSUS_MAX_SUBSETS, initialize_axbycz, initialize_axxb, initialize_axyb
from axbycz.noise_estimation import (NOISE_MODELS, THETA_FLOOR, ResidualNoise,
                                     candidate_components, component_floors, component_sigmas,
                                     pool_step, pool_to_budget, variance_components)
from axbycz.observability import check_motion_excitation, check_observability, describe_weak, weak_directions
from axbycz.plausibility import (PlausibilityLimits, absolute_motion_mistake, component_limit, diagnose, noise_fraction,
                                 scale_mistake, unit_mistakes, unpaired_mistake)
from axbycz.shared_errors import repeated_readings, shared_error_information
from axbycz.validation import as_covariances, as_pose3, as_pose_array, check_same_length
from axbycz.result import CalibrationResult, Diagnostics, Initialization, NoiseSummary, Residuals
from axbycz.stats import chi2_isf, chi2_quantile, chi2_sf, norm_isf

__all__ = ["solve", "calibrate_axbycz", "calibrate_shifted", "loop_misfit", "SPECS", "ProblemSpec", "scaled_model", "CalibrationParams",
           "resolve_params", "METHODS", "ROBUST_DEFAULT", "COVARIANCES", "MIN_NOISE_DOF"]

METHODS = ("mle", "linear")
ROBUST_DEFAULT = "auto"
COVARIANCES = ("model", "sandwich")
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
#: ... and only when the scale is at least this far from 1 (see _check_scale).
SCALE_WARN_REL = 1e-3
#: Data whose misfit at the initial estimate exceeds this many times the plausibility limits are refused
#: before the full fit (see _screen_plausibility).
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
#: The sandwich covariance is advised only when it raises some parameter's sigma by this factor: on real sets the model covariance is within 0.3-1.8x of a jackknife and the
#: sandwich within 0.5-1.4x, so smaller differences change nothing a user would do.
SANDWICH_MATTERS = 1.5
#: The adequacy p-value and the sandwich inflation beyond which the residuals are no noise the
#: model knows (a rejection at 1e-12 with sigmas 10x off): the diagnosis looks for a mistake.
GROSS_ADEQUACY_P, GROSS_INFLATION = 1e-12, 10.0
#: ... or an estimated noise component at this fraction of its plausible limit or more (arms
#: and sensors are far better: the real sets' noise sits at a few percent of the limits).
GROSS_NOISE_FRACTION = 0.25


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
    covariance : "model" or "sandwich"
        Reported covariance: the inverse information under the noise model, or the
        Huber-White sandwich (per-measurement scores, leverage-corrected), honest when the
        noise model is wrong.
    robust_threshold : float or None
        Threshold of the Cauchy/Huber loss on the whitened residual norm (default
        sqrt of the 95% chi2_6 quantile, 3.55).
    outlier_alpha : float
        Family-wise rate of false outlier flags on clean data (0.01).
    outlier_quantile : float or None
        If set, flags by this per-measurement chi2_6 quantile instead (no family-wise control).
    max_sigma_rot, max_sigma_trans : float
        Posterior sigmas (rad, m) above which a direction counts as undetermined.
    degeneracy_ratio : float
        A direction whose scaled information is below this times the relative noise level
        squared is not determined beyond the noise, and refused (axbycz.observability: on
        exactly degenerate sets the noise alone makes 0.05-0.13 of it, so 1 leaves a margin
        of 8 above them).
    weak_ratio : float
        A direction below this times the relative noise level squared (but above the
        refusal) is weakly determined: the result says so in a note, with its sigma.
    seeds, seed : int
        Multi-start seeds and the seed of every random draw of the initializer.
    consensus_subsets : int
        At most this many random subsets are tried by the consensus initialization.
    check_plausibility : bool
        Refuse noise levels no sensor or arm has (ImplausibleDataError).
    limits : PlausibilityLimits
        Those levels, and the largest plausible fraction of outliers.
    """

    max_iterations: int = 100
    noise_passes: int = 10
    noise_tol: float = 0.1
    step_tol_sigma: float = 1e-2
    noise_model: str = "isotropic"
    covariance: str = "model"
    robust_threshold: float | None = None
    outlier_alpha: float = 0.01
    outlier_quantile: float | None = None
    max_sigma_rot: float = 0.5
    max_sigma_trans: float = 1.0
    degeneracy_ratio: float = 1.0
    weak_ratio: float = 10.0
    seeds: int = 48
    seed: int = 0
    consensus_subsets: int = CONSENSUS_MAX_SUBSETS
    check_plausibility: bool = True
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)

    def outlier_level(self, n: int) -> float:
        """Squared whitened residual norm above which one of n measurements is flagged."""
        if self.outlier_quantile is not None:
            return chi2_quantile(self.outlier_quantile, 6)
        return chi2_isf(min(self.outlier_alpha / max(n, 1), 0.5), 6)

    def outlier_rule(self, n: int) -> str:
        if self.outlier_quantile is not None:
            return f"per-measurement chi2_6 quantile {self.outlier_quantile}"
        return f"chi2_6 quantile 1 - {self.outlier_alpha:g}/{n} (family-wise {self.outlier_alpha:g})"


@dataclass(frozen=True)
class ProblemSpec:
    """A problem of the family: its loop, least data, initializer, and the arm poses whose
    rotations must span two axes: (pose, frame of its rotation axes, unknowns on its side,
    poses are absolute, i.e. compared with the first)."""

    model: LoopModel
    min_measurements: int
    initialize: Callable[..., Initialization]
    arms: tuple = ()
    mistakes: tuple = ()          # the problem's own candidate mistakes for the diagnosis


def _robust_init(params, poses) -> dict:
    """Consensus options: the screen's family-wise rate and the largest plausible rotation noise."""
    return dict(seed=params.seed, alpha=params.outlier_alpha,
                max_rot_sigma=params.limits.loop_rotation_sigma(poses, SENSOR),
                max_subsets=params.consensus_subsets)


def _init_axbycz(arrays, guess, params, robust, scale=False, quick=False):
    # quick (the diagnosis' candidate fixes): one multi-start round of short iterations; a
    # fix that is right fits by the closed form, a wrong one would spend the whole budget
    extra = dict(max_iterations=DIAGNOSIS_ITERATIONS, multistart_rounds=1) if quick else {}
    return initialize_axbycz(arrays["A"], arrays["B"], arrays["C"], guess, seeds=params.seeds,
                             robust=robust, scale=scale, **_robust_init(params, "ABC"), **extra)


def _init_axxb(arrays, guess, params, robust, scale=False, quick=False):
    return initialize_axxb(arrays["A"], arrays["B"], guess, robust=robust, scale=scale,
                           **_robust_init(params, "AB"))


def _init_axyb(arrays, guess, params, robust, scale=False, quick=False):
    return initialize_axyb(arrays["A"], arrays["B"], guess, robust=robust, scale=scale,
                           **_robust_init(params, "AB"))


def _init_axby(arrays, guess, params, robust, scale=False, quick=False):
    # A X B = Y is A X = Y B^-1: the closed forms take the inverse (a scale of B's
    # translations scales B^-1's too)
    return initialize_axyb(arrays["A"], np.linalg.inv(arrays["B"]), guess, robust=robust, scale=scale,
                           **_robust_init(params, "AB"))


SPECS = {
    "AXB=YCZ": ProblemSpec(AXBYCZ, 3, _init_axbycz, (("A", "flange1", ("X", "Y"), True),
                                                ("C", "flange2", ("Z", "Y"), True)), (unpaired_mistake(),)),
    "AX=XB": ProblemSpec(AXXB, 2, _init_axxb, (("A", "flange", ("X",), False),), (absolute_motion_mistake(),)),
    "AX=YB": ProblemSpec(AXYB, 3, _init_axyb, (("A", "flange", ("X", "Y"), True),)),
    "AXB=Y": ProblemSpec(AXBY, 3, _init_axby, (("A", "flange", ("X", "Y"), True),)),
}

def calibrate_axbycz(A, B, C, *, cov_A=None, cov_B=None, cov_C=None, guess=None, robust=ROBUST_DEFAULT,
                     method: str = "mle", params: CalibrationParams | None = None, scale: str | None = None,
                     **options) -> CalibrationResult:
    """AXB=YCZ on one set of unknowns: :func:`axbycz.calibrate` without groups (its arguments)."""
    return solve(SPECS["AXB=YCZ"], {"A": A, "B": B, "C": C}, {"A": cov_A, "B": cov_B, "C": cov_C},
                 guess, robust, method, params, options, scale)


def calibrate_shifted(problem: str, arrays: dict, velocities: dict, *, estimate: bool = True, guess=None,
                       robust=ROBUST_DEFAULT, method: str = "mle", params: CalibrationParams | None = None,
                       scale: str | None = None, **options) -> CalibrationResult:
    """calibrate() (or calibrate_axby()) with the poses in ``velocities`` (name -> (N, 6) body
    velocities) read from streams: with ``estimate`` each gets a time-shift variable in the
    graph (axbycz.factors.loop.LoopModel.shifted), in ``r.time_shifts`` with its sigma and last
    in the joint covariance; else the velocities only serve the score test of a clock offset
    left unestimated (for axbycz.stream_calibration)."""
    spec = SPECS[problem]
    covs = {m: options.pop(f"cov_{m}", None) for m in spec.model.measurements}
    return solve(spec, {m: arrays[m] for m in spec.model.measurements}, covs, guess, robust, method, params,
                      options, scale, velocities if estimate else None, None if estimate else velocities)




# ----------------------------------------------------------------------------- validate
@dataclass
class _Input:
    """Validated input of one calibration."""

    spec: ProblemSpec
    arrays: dict
    n: int
    given: dict                 # pose -> (N, 6, 6) or None
    estimated: tuple            # poses whose noise is estimated
    guess: dict
    robust: str | None
    method: str
    params: CalibrationParams
    stack: MeasurementStack
    scale: bool = False         # B's translations up to a scale, estimated
    shifted: tuple = ()         # poses read from streams at an adjustable time (calibrate_streams)
    probed: tuple = ()          # poses from streams at fixed offsets: velocities for the score test only

    @property
    def model(self) -> LoopModel:
        return _variant(self.spec.model, self.scale, self.shifted)

    @property
    def names(self) -> tuple:
        """The estimated parameters in graph order: the unknown poses, then SCALE."""
        return parameter_names(self.model)


_VARIANTS: dict = {}


def _variant(model: LoopModel, scale: bool = False, shifted: tuple = ()) -> LoopModel:
    """The loop with B known up to scale and/or measured poses shifted in time."""
    if not scale and not shifted:
        return model
    key = (model, scale, tuple(shifted))
    if key not in _VARIANTS:
        _VARIANTS[key] = dataclasses.replace(model, scaled=SENSOR if scale else None, shifted=tuple(shifted))
    return _VARIANTS[key]


def scaled_model(model: LoopModel) -> LoopModel:
    """The loop with the sensor pose B known up to scale."""
    return _variant(model, True)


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
    ("max_sigma_rot", _is_pos, "a positive number of radians"),
    ("max_sigma_trans", _is_pos, "a positive number of metres"),
    ("degeneracy_ratio", lambda v: math.isfinite(v) and v >= 0, "a number >= 0"),
    ("weak_ratio", lambda v: math.isfinite(v) and v >= 0, "a number >= 0"),
    ("seeds", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    ("seed", _is_int, "an integer"),
    ("consensus_subsets", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    ("check_plausibility", lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
)
_OPTIONAL_PARAMS = ("robust_threshold", "outlier_quantile")


def _guess(guess, model: LoopModel) -> dict:
    if guess is None:
        return {}
    if not isinstance(guess, dict):
        raise ValueError(f"guess must be a dict with keys among {model.unknowns}")
    bad = set(guess) - set(model.unknowns)
    if bad:
        raise ValueError(f"guess has keys {sorted(bad)}; {model.name} unknowns are {model.unknowns}")
    return {k: as_pose3(v, f"guess[{k!r}]") for k, v in guess.items()}


def _noise_spec(model: LoopModel, covs: dict, n: int) -> tuple:
    """(given: name -> (N,6,6) or None, poses whose noise is estimated)."""
    for m in model.measurements:
        if isinstance(covs[m], str) and covs[m] != "estimate":
            raise ValueError(f"cov_{m}: expected a covariance, sigmas, None or 'estimate', got {covs[m]!r}")
    estimated = tuple(m for m in model.measurements if isinstance(covs[m], str))
    given = {m: (None if m in estimated else as_covariances(covs[m], n, f"cov_{m}"))
             for m in model.measurements}
    if not estimated and all(c is None for c in given.values()):
        estimated = tuple(model.measurements)          # nothing known: estimate every pose
    return given, estimated


def _validate(spec: ProblemSpec, poses: dict, covs: dict, guess, robust, method,
              params: CalibrationParams, scale=None, shifts: dict | None = None,
              probe: dict | None = None) -> _Input:
    model = spec.model
    if scale not in (None, "estimate"):
        raise ValueError(f"scale must be None or 'estimate', got {scale!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if robust is not None and robust != ROBUST_DEFAULT and robust not in ROBUST_LOSSES:
        raise ValueError(f"robust must be None, {ROBUST_DEFAULT!r} or one of {ROBUST_LOSSES}, got {robust!r}")
    arrays = {name: as_pose_array(poses[name], name) for name in model.measurements}
    n = check_same_length(**arrays)
    if n < spec.min_measurements:
        raise DegenerateDataError(
            f"{model.name}: {n} measurement(s) cannot determine {', '.join(model.unknowns)}; "
            f"at least {spec.min_measurements} with rotations about non-parallel axes are needed")
    given, estimated = _noise_spec(model, covs, n)
    shifts = shifts or {}
    p = 6 * len(model.unknowns) + (1 if scale else 0) + len(shifts)
    dof = 6 * n - p
    if estimated and dof < MIN_NOISE_DOF:
        need = math.ceil((MIN_NOISE_DOF + p) / 6)
        raise DegenerateDataError(
            f"{model.name}: {n} measurements leave {dof} residual degrees of freedom, too few to "
            f"estimate the noise of {', '.join(estimated)} (at least {MIN_NOISE_DOF} needed); give the "
            f"noise (cov_* or --noise) or use at least {need} measurements")
    if scale and np.max(np.linalg.norm(arrays[SENSOR][:, :3, 3], axis=1)) == 0:
        raise DegenerateDataError(f"{model.name}: every {SENSOR} translation is zero, so its scale is "
                                  f"undetermined; drop scale='estimate'", [])
    stack = measurement_stack(arrays)
    probe = probe or {}
    for name, v in {**shifts, **probe}.items():
        v = np.asarray(v, dtype=float)
        if name not in model.measurements or name == SENSOR or v.shape != (n, 6) or not np.all(np.isfinite(v)):
            raise ValueError(f"time shift of {name!r}: expected finite ({n}, 6) velocities of a robot pose")
    if shifts or probe:
        stack = stack.with_velocities({**probe, **shifts})
    return _Input(spec, arrays, n, given, estimated, _guess(guess, model), robust, method, params,
                  stack, bool(scale), tuple(shifts), tuple(probe))


# ----------------------------------------------------------------------------- initialize
def _initialize(inp: _Input) -> Initialization:
    return inp.spec.initialize(inp.arrays, inp.guess, inp.params, inp.robust is not None, inp.scale)


# ----------------------------------------------------------------------------- reweight and optimize
@dataclass
class _Fit:
    """State of the alternation between optimization and noise estimation."""

    estimates: dict
    values: gtsam.Values
    theta: np.ndarray                # variance components (empty if none estimated)
    components: list
    theta_cov: np.ndarray
    flags: np.ndarray                # (N,) bool: flagged as outliers
    used: np.ndarray                 # (N,) bool: in the final graph
    loss: str | None                 # robust loss of the final graph
    covs: np.ndarray                 # (N, 6, 6) residual covariances at the estimate
    vectors: np.ndarray              # (N, 6) residuals
    jacobians: np.ndarray            # (N, 6, 6U)
    iterations: int = 0
    passes: int = 0
    noise_iterations: int = 0
    cost: float = float("nan")      # the final graph's error (half the robust chi-square)
    V: np.ndarray | None = None      # (K, N, 6, 6) unit components at the estimate
    _w2: tuple = (None, None, None)  # memo of whitened(): (vectors, covs, values)

    def whitened(self) -> np.ndarray:
        """(N,) squared whitened residuals of the current vectors under the current covs."""
        v, S, w2 = self._w2
        if v is not self.vectors or S is not self.covs:
            w2 = _whitened_sq(self.vectors, self.covs)
            self._w2 = (self.vectors, self.covs, w2)
        return w2


class _Noise:
    """Residual noise model of one calibration: given part and estimated components."""

    def __init__(self, inp: _Input):
        self.inp = inp
        self.model = ResidualNoise(inp.model, inp.stack, inp.given,
                                   candidate_components(inp.estimated, inp.params.noise_model, SENSOR))

    def matrices(self, estimates, components):
        return self.model.propagated(estimates), self.model.component_matrices(estimates, components)

    def estimate(self, estimates, v, J, components, theta, inliers, tol: float = REML_TOL,
                 matrices=None) -> tuple:
        """REML components at ``estimates`` on ``inliers``, pooling what is not separable
        (``tol``: of the scoring iteration, relative to the largest sigma of a block).

        ``matrices``: ``self.matrices(estimates, components)`` if already at hand.  Returns
        (components, theta, cov(theta), iterations, (P, V) of the returned components)."""
        if not components:
            return components, theta, np.zeros((0, 0)), 0, matrices or self.matrices(estimates, components)
        dof = 6 * int(np.sum(inliers)) - J.shape[-1]
        pooled_comps, theta = pool_to_budget(components, theta, dof, SENSOR)
        if len(pooled_comps) != len(components):
            matrices = None
        components = pooled_comps
        iterations = 0
        while True:
            P, V = matrices or self.matrices(estimates, components)
            theta, cov, it = variance_components(J, v, P, V, theta, inliers=inliers, tol=tol,
                                                 floors=component_floors(components, SENSOR))
            iterations += it
            pooled = pool_step(components, theta, cov)
            if pooled is None:
                return components, theta, cov, iterations, (P, V)
            components, theta = pooled
            matrices = None

    def start(self, estimates, v, inliers) -> np.ndarray:
        """Starting variances: the median-based residual variance of each block, shared equally
        between the components of that block."""
        comps = self.model.components
        theta = np.empty(len(comps))
        for kind, sl in (("rotation", slice(0, 3)), ("translation", slice(3, 6))):
            idx = [k for k, c in enumerate(comps) if c.kind == kind]
            if not idx:
                continue
            w = v[inliers][:, sl]
            s2 = float(np.median(np.sum(w ** 2, axis=1))) / chi2_quantile(0.5, 3)
            theta[idx] = max(s2, THETA_FLOOR) / len(idx)
        return theta


def _whitened_sq(v: np.ndarray, S: np.ndarray) -> np.ndarray:
    return np.einsum("ni,ni->n", v, np.linalg.solve(S, v[..., None])[..., 0])


_MED6 = chi2_quantile(0.5, 6)


def _flag(w2: np.ndarray, level: float) -> np.ndarray:
    """Outlier flags of squared whitened residuals: above ``level`` times the residuals' own
    scale when that exceeds the model's (median over chi2_6's median; a given noise that is too
    optimistic must not turn good measurements into outliers)."""
    return w2 > level * _residual_scale(w2)


def _residual_scale(w2: np.ndarray) -> float:
    return max(1.0, float(np.median(w2)) / _MED6)


def _stages(inp: _Input, flags: np.ndarray) -> list:
    """(loss, drop flagged) per stage of the fit; ``flags``: outliers seen at the start
    (left out by the consensus, or flagged at the initial estimate)."""
    if inp.robust is None:
        return [(None, False)]
    if inp.robust != ROBUST_DEFAULT:
        return [(inp.robust, False)]
    return [("cauchy", False), (None, True)] if flags.any() else [(None, True)]


def _graph(inp: _Input, keys: dict, covs: np.ndarray, used: np.ndarray, loss: str | None):
    """The batch loop factor of the ``used`` measurements with ``loss``."""
    idx = np.flatnonzero(used)
    stack = inp.stack if len(idx) == inp.n else inp.stack.subset(idx)
    return build_graph(inp.model, keys, stack, covs[idx], loss, inp.params.robust_threshold)


def _reweight_and_optimize(inp: _Input, init: Initialization, keys: dict) -> _Fit:
    """Alternate optimization and noise estimation through the stages of the robust policy."""
    p = inp.params
    noise = _Noise(inp)
    est = dict(init.estimates)
    if inp.scale:
        est[SCALE] = init.scale
    for m in inp.shifted:
        est[shift_name(m)] = 0.0
    values = initial_values(keys, est)
    all_in = np.ones(inp.n, dtype=bool)
    start_in = init.inliers if init.inliers is not None else all_in
    comps = list(noise.model.components)
    if comps:                   # REML needs the Jacobians; the flags only the residuals
        v, J = residuals_and_jacobians(inp.model, est, inp.stack)
    else:
        v = residual_vectors(inp.model, est, inp.stack)
        J = np.zeros(v.shape + (len(inp.model.unknowns) * 6 + len(inp.names) - len(inp.model.unknowns),))
    theta = noise.start(est, v, start_in) if comps else np.zeros(0)
    # REML at the initial estimate: its residuals are near the optimum's (the linear start is
    # within a few sigma), so the first optimization already runs under nearly final weights
    # (a rough estimate: the pass after the first optimization refines it)
    comps, theta, theta_cov, noise_it, (P, V) = noise.estimate(
        est, v, J, comps, theta, start_in, tol=REML_TOL_START if inp.method == "mle" else REML_TOL)
    S = ResidualNoise.total(P, V, theta)
    if not comps:
        _check_regular(S)
    level = p.outlier_level(inp.n)
    flags = ~start_in | _flag(_whitened_sq(v, S), level)
    fit = _Fit(est, values, theta, comps, theta_cov, flags, all_in, None, S, v, J,
               noise_iterations=noise_it, V=V)
    if inp.method == "linear":
        return fit
    stages = _stages(inp, flags)
    for loss, drop in stages:
        _run_stage(inp, noise, keys, fit, loss, drop, level)
    if len(stages) == 1 and inp.robust == ROBUST_DEFAULT and fit.flags.any():
        # the Gaussian fit flags outliers the initial screen did not see: fit robustly first
        for loss, drop in (("cauchy", False), (None, True)):
            _run_stage(inp, noise, keys, fit, loss, drop, level)
    return fit


def _run_stage(inp: _Input, noise: _Noise, keys: dict, fit: _Fit, loss, drop: bool, level: float) -> None:
    """Optimize with ``loss`` on the measurements not flagged (``drop``) or all, re-estimating
    the noise and the flags after each optimization until neither moves."""
    p = inp.params
    names = inp.model.unknowns
    for _ in range(p.noise_passes):
        used = ~fit.flags if drop else np.ones(inp.n, dtype=bool)
        budget = p.max_iterations - fit.iterations
        if used.sum() * 6 <= 6 * len(names) or budget <= 0:
            break
        graph = _graph(inp, keys, fit.covs, used, loss)
        out = optimize(graph, fit.values, max_iterations=budget)
        fit.values, fit.iterations, fit.passes = out.values, fit.iterations + out.iterations, fit.passes + 1
        fit.estimates = read_estimates(fit.values, keys, inp.model)
        fit.used, fit.loss = used, loss
        fit.vectors, fit.jacobians = residuals_and_jacobians(inp.model, fit.estimates, inp.stack)
        old_theta, old_flags, old_covs = fit.theta, fit.flags, fit.covs
        P, V = noise.matrices(fit.estimates, fit.components)
        flags = _flag(_whitened_sq(fit.vectors, ResidualNoise.total(P, V, fit.theta)), level)
        comps, theta, cov, it, (P, V) = noise.estimate(fit.estimates, fit.vectors, fit.jacobians,
                                                       fit.components, fit.theta, ~flags, matrices=(P, V))
        fit.noise_iterations += it
        same_structure = len(comps) == len(fit.components)
        fit.components, fit.theta, fit.theta_cov, fit.V = comps, theta, cov, V
        fit.covs = ResidualNoise.total(P, V, theta)
        fit.flags = _flag(fit.whitened(), level)
        if not same_structure:
            continue
        if not _noise_moved(old_theta, theta, old_covs, ResidualNoise.total(P, V, old_theta),
                            p.noise_tol) and np.array_equal(fit.flags, old_flags):
            break


def _noise_moved(old_theta, theta, old_covs, covs_at_old_theta, tol: float) -> bool:
    """The noise model moved: a sigma by more than ``tol`` of its size, or, at the same sigmas,
    the propagated residual covariances (they follow the estimate) by more than COV_SETTLED."""
    if len(theta):
        s_old, s_new = np.sqrt(old_theta), np.sqrt(theta)
        if np.max(np.abs(s_new - s_old) / np.maximum(np.maximum(s_new, s_old), 1e-300)) > tol:
            return True
    change = np.abs(covs_at_old_theta - old_covs).max(axis=(1, 2)) / np.abs(covs_at_old_theta).max(axis=(1, 2))
    return bool(np.max(change) > COV_SETTLED)


def _check_regular(covs: np.ndarray) -> None:
    w = np.linalg.eigvalsh(covs)
    singular = w[:, 0] <= SINGULAR_RATIO * np.maximum(w[:, -1], 1e-300)
    if singular.any():
        i = int(np.flatnonzero(singular)[0])
        raise ValueError(f"measurement {i}: the given covariances leave its residual covariance "
                         f"singular; give a positive definite noise for at least one pose")


# ----------------------------------------------------------------------------- plausibility
def _median_misfit(v: np.ndarray) -> tuple:
    """Robust rotation and translation sigmas (rad, m) of loop residuals v (N, 6): the median
    squared norm of each block over chi2_3's median (outliers up to half the data ignored)."""
    med = chi2_quantile(0.5, 3)
    return tuple(math.sqrt(float(np.median(np.sum(v[:, sl] ** 2, axis=1))) / med)
                 for sl in (slice(0, 3), slice(3, 6)))


def _quick_misfit(inp: _Input, arrays: dict) -> tuple:
    """Robust (median-based) rotation and translation sigma of the loop of ``arrays`` after
    the guess-free linear initialization on at most DIAGNOSIS_N of its measurements, and the
    length of X's translation there, m (for diagnose)."""
    n = len(next(iter(arrays.values())))
    pick = np.linspace(0, n - 1, min(n, DIAGNOSIS_N)).round().astype(int)
    sub = {k: v[pick] for k, v in arrays.items()}
    # a diagnosis, not a calibration: fewer multi-start seeds and consensus subsets (a candidate
    # fix that is right fits plainly; the wrong ones would spend the whole budget)
    init = inp.spec.initialize(sub, {}, dataclasses.replace(inp.params, seeds=DIAGNOSIS_SEEDS,
                                                            consensus_subsets=DIAGNOSIS_SUBSETS),
                               True, inp.scale, quick=True)
    est = {**init.estimates, **({SCALE: init.scale} if inp.scale else {})}
    # the poses as given (a time shift needs velocities the candidate fixes do not carry; the
    # diagnosis compares fixes at zero shift)
    v, _ = residuals_and_jacobians(_variant(inp.spec.model, inp.scale), est, measurement_stack(sub))
    r, t = _median_misfit(v)
    # the hand-eye offset: how far the fit puts the sensor from the flange (for ranking fixes)
    return r, t, float(np.linalg.norm(est["X"].translation()))


def loop_misfit(problem: str, arrays: dict, params: CalibrationParams | None = None) -> float:
    """How badly the loop ``problem`` fits ``arrays`` (name -> (N, 4, 4) measured poses) after
    the diagnosis' quick guess-free initialization: the median-based rotation and translation
    misfits over the largest plausible noise (``params.limits``), the larger of the two; <= 1
    fits plausibly, inf when no initialization is possible.  For comparing readings of the
    same file (e.g. Euler sequences) without a full calibration each."""
    spec = SPECS[problem]
    p = resolve_params(params, {})
    inp = _QuickInput(spec, p)
    try:
        r, t, _ = _quick_misfit(inp, {m: np.asarray(arrays[m], dtype=float) for m in spec.model.measurements})  # type: ignore[arg-type]
    except (ValueError, np.linalg.LinAlgError, RuntimeError):
        return float("inf")
    poses = spec.model.measurements
    return max(r / p.limits.loop_limit(poses, "rotation", SENSOR), t / p.limits.loop_limit(poses, "translation", SENSOR))


@dataclass
class _QuickInput:
    """What _quick_misfit reads of an _Input, for loop_misfit."""

    spec: ProblemSpec
    params: CalibrationParams
    scale: bool = False


def _quick_scale(inp: _Input, arrays: dict) -> float:
    """The factor of B's translations that fits best: the linear initialization with a scale
    on at most DIAGNOSIS_N of the measurements (for diagnose; plain, not robust, few multi-start
    seeds: cheap on data that fit no loop)."""
    n = len(next(iter(arrays.values())))
    pick = np.linspace(0, n - 1, min(n, DIAGNOSIS_N)).round().astype(int)
    sub = {k: v[pick] for k, v in arrays.items()}
    # no consensus and few seeds: a scale is only worth naming when the rotations fit plainly
    init = inp.spec.initialize(sub, {}, dataclasses.replace(inp.params, seeds=DIAGNOSIS_SEEDS), False, True,
                               quick=True)
    return float("nan") if init.scale is None else float(init.scale)


def _noise_findings(inp: _Input, fit: _Fit) -> list:
    """Estimated noise components above the plausibility limits."""
    out = []
    for k, comp in enumerate(fit.components):
        sigma = math.sqrt(max(fit.theta[k], 0.0))
        limit = component_limit(comp, inp.params.limits, SENSOR)
        if sigma > limit:
            val, unit = (math.degrees(sigma), "deg") if comp.kind == "rotation" else (1e3 * sigma, "mm")
            lv = math.degrees(limit) if comp.kind == "rotation" else 1e3 * limit
            out.append(f"{comp.name} noise sigma {val:.3g} {unit} (plausible: at most {lv:.3g} {unit})")
    return out


def _outlier_findings(inp: _Input, fit: _Fit) -> list:
    frac = float(np.mean(fit.flags))
    if frac > inp.params.limits.max_outlier_fraction:
        return [f"{100 * frac:.0f}% of the measurements do not fit the loop (outliers)"]
    return []


def _audit(inp: _Input, fit: _Fit) -> _Fit | None:
    """With given noise only: if the residuals are far beyond it, estimate every pose's noise
    at the fit (for the plausibility check only)."""
    if fit.components:
        return None
    used = fit.used & ~fit.flags
    w2 = fit.whitened()
    dof = 6 * int(used.sum()) - fit.jacobians.shape[-1]
    if dof <= 0 or float(np.median(w2[used])) < 10 * chi2_quantile(0.5, 6):
        return None
    audit_inp = dataclasses.replace(inp, given={m: None for m in inp.given},
                                    estimated=tuple(inp.model.measurements))
    noise = _Noise(audit_inp)
    comps = list(noise.model.components)
    inl = np.ones(inp.n, dtype=bool)
    theta = noise.start(fit.estimates, fit.vectors, inl)
    comps, theta, cov, _, _ = noise.estimate(fit.estimates, fit.vectors, fit.jacobians, comps, theta, inl)
    return dataclasses.replace(fit, components=comps, theta=theta, theta_cov=cov,
                               flags=np.zeros(inp.n, dtype=bool))


def _check_plausibility(inp: _Input, fit: _Fit, findings_of) -> None:
    """Raise ImplausibleDataError, naming the likely mistake, if ``findings_of(inp, fit)``
    (with given noise only: of the audited fit) finds anything."""
    if not inp.params.check_plausibility:
        return
    audited = _audit(inp, fit) if findings_of is _noise_findings else None
    findings = findings_of(inp, audited or fit)
    if findings:
        _refuse_implausible(inp, findings)


def _refuse_implausible(inp: _Input, findings: list, base_misfit=None) -> None:
    """Raise ImplausibleDataError for ``findings``, naming the likely mistake (or
    DegenerateDataError when the arms barely rotate: then no fit can succeed)."""
    # a fit of motions that do not rotate about two axes beyond the largest plausible arm noise
    # fails too: that is degeneracy, not a mistake in the data
    _check_arms(inp, math.radians(inp.params.limits.arm_rot_deg), "largest plausible arm noise")
    scale_of = None if inp.scale else functools.partial(_quick_scale, inp)
    mistake, factor = diagnose(inp.arrays, functools.partial(_quick_misfit, inp), inp.params.limits, SENSOR,
                               scale_of, base_misfit=base_misfit, extra=inp.spec.mistakes)
    raise _implausible(inp, findings, mistake, factor)


def _implausible(inp: _Input, findings: list, mistake, factor: float) -> ImplausibleDataError:
    """The ImplausibleDataError of ``findings``, naming ``mistake`` and its fix (or, None, what
    to check)."""
    what = "; ".join(findings)
    if mistake is not None:
        cause = f"{mistake.symptom}: the loop fits {factor:.3g}x better with it undone; {mistake.fix}"
    else:
        cause = (f"no rigid loop fits the data: check that the rows of {', '.join(inp.model.measurements)} "
                 f"belong together (same order, same instants) and that each pose is in the documented frames")
    cause = cause[0].upper() + cause[1:]
    return ImplausibleDataError(
        f"{inp.model.name}: implausible data ({what}). {cause}. To calibrate anyway pass "
        f"check_plausibility=False (--no-plausibility).",
        cause=None if mistake is None else mistake.key, factor=None if mistake is None else factor,
        findings=findings)


def _noise_fraction(inp: _Input, fit: _Fit) -> float:
    """The largest estimated noise component as a fraction of its plausible limit (0 if none)."""
    return noise_fraction(((c.poses, c.kind, math.sqrt(max(t, 0.0))) for c, t in zip(fit.components, fit.theta)),
                          inp.params.limits, SENSOR)


def _check_misspecified(inp: _Input, fit: _Fit, cov: "_CovarianceOutcome") -> None:
    """Data the noise model cannot describe at all (the adequacy test beyond GROSS_ADEQUACY_P)
    with the sandwich sigmas GROSS_INFLATION times the model's somewhere, or a noise estimate at
    GROSS_NOISE_FRACTION of its limit, may hold a gross mistake that still fits within the noise
    limits (small motions, e.g. one arm still while the other moves a few degrees: an inverted
    pose then misfits by little; A and B exchanged in AXB=YCZ streams): the diagnosis runs, and
    only a fix that fits FIT_FACTOR times better and plausibly refuses the data; without one the
    result stands with its warnings (genuine data whose noise is merely not isotropic: no fix
    fits better)."""
    p = cov.adequacy["p_value"] if cov.adequacy else None
    if not inp.params.check_plausibility or p is None or not p < GROSS_ADEQUACY_P:
        return
    inflated = cov.inflation_worst is not None and cov.inflation_worst >= GROSS_INFLATION
    if not inflated and _noise_fraction(inp, fit) < GROSS_NOISE_FRACTION:
        return
    # a sensor scale has its own score test and policy (_check_scale): not a refusal here
    mistake, factor = diagnose(inp.arrays, functools.partial(_quick_misfit, inp), inp.params.limits, SENSOR,
                               None, extra=inp.spec.mistakes)
    if mistake is None:
        return
    finding = (f"the noise model does not describe the residuals at all (adequacy p = {p:.2g}, "
               + (f"the sandwich sigma up to {cov.inflation_worst:.3g}x the model's)" if inflated else
                  f"a noise estimate at {_noise_fraction(inp, fit):.0%} of its plausible limit)"))
    raise _implausible(inp, [finding], mistake, factor)


def _screen_plausibility(inp: _Input, init: Initialization) -> None:
    """Refuse at once data no fit can make plausible: the robust (median-based) misfit of the
    loop at the initialization (closed forms, the paper's iteration, consensus when outliers
    are seen) beyond EARLY_FACTOR times the plausibility limits.  The start is within a few
    sigma of the optimum on data that fit, and the median ignores outliers up to half the
    data, so genuine data sit far below; a full fit would only take longer to the same
    refusal."""
    p = inp.params
    if not p.check_plausibility or inp.method != "mle":
        return
    est = {**init.estimates, **({SCALE: init.scale} if inp.scale else {})}
    v = residual_vectors(_variant(inp.spec.model, inp.scale), est, inp.stack)
    r, t = _median_misfit(v)
    poses = inp.model.measurements
    rot_lim = p.limits.loop_limit(poses, "rotation", SENSOR)
    trans_lim = p.limits.loop_limit(poses, "translation", SENSOR)
    if max(r / rot_lim, t / trans_lim) <= EARLY_FACTOR:
        return
    finding = (f"at the initial estimate the loop misfits by {math.degrees(r):.3g} deg and {1e3 * t:.3g} mm "
               f"(median-based), beyond {EARLY_FACTOR:g}x the largest plausible noise "
               f"({math.degrees(rot_lim):.3g} deg, {1e3 * trans_lim:.3g} mm)")
    _refuse_implausible(inp, [finding])


# ----------------------------------------------------------------------------- information
def _relative_noise_sq(inp: _Input, fit: _Fit) -> float:
    """sigma_eff^2: the residual rotation variance (rad^2) plus the translation variance over
    the data's squared length scale (mean squared translation of the measured poses)."""
    used = fit.used & ~fit.flags
    S = fit.covs[used]
    rot = float(np.mean(np.trace(S[:, :3, :3], axis1=1, axis2=2))) / 3
    trans = float(np.mean(np.trace(S[:, 3:, 3:], axis1=1, axis2=2))) / 3
    L2 = float(np.mean([np.mean(np.sum(T[:, :3, 3] ** 2, axis=1)) for T in inp.arrays.values()]))
    return rot + (trans / L2 if L2 > 0 else 0.0)


def _information(inp: _Input, fit: _Fit, keys: dict) -> tuple:
    """(linearized graph, Lambda, remaining Gauss-Newton step in posterior sigmas)."""
    graph = _graph(inp, keys, fit.covs, fit.used, fit.loss)
    # the graph's error: from the residuals at hand for a Gaussian loss (fit.vectors are at
    # fit.values), else GTSAM's robust cost
    fit.cost = (0.5 * float(np.sum(fit.whitened()[fit.used]))
                if fit.loss is None else float(graph.error(fit.values)))
    lin = graph.linearize(fit.values)
    Lam, eta = information(lin, keys, inp.names)
    try:
        step = float(np.sqrt(max(eta @ np.linalg.solve(Lam, eta), 0.0)))
    except np.linalg.LinAlgError:
        step = float("inf")
    return lin, Lam, step


def _finish(inp: _Input, fit: _Fit, keys: dict) -> tuple:
    """Information at the final estimate; one more optimization under the final noise model if
    the remaining step is not negligible (the estimate must be its optimum): a Gauss-Newton
    step within a sigma of it (quadratic convergence), else Levenberg-Marquardt."""
    if fit.passes == 0 and inp.method == "mle":     # no optimization ran: Jacobians still needed
        fit.vectors, fit.jacobians = residuals_and_jacobians(inp.model, fit.estimates, inp.stack)
    lin, Lam, step = _information(inp, fit, keys)
    budget = inp.params.max_iterations - fit.iterations
    if inp.method == "mle" and step > inp.params.step_tol_sigma and budget > 0:
        if step <= 1.0:     # within a sigma of the optimum: one Gauss-Newton step converges
            fit.values = fit.values.retract(lin.optimize())
            fit.iterations += 1
        else:
            out = optimize(_graph(inp, keys, fit.covs, fit.used, fit.loss), fit.values,
                           max_iterations=budget)
            fit.values, fit.iterations = out.values, fit.iterations + out.iterations
        fit.estimates = read_estimates(fit.values, keys, inp.model)
        fit.vectors, fit.jacobians = residuals_and_jacobians(inp.model, fit.estimates, inp.stack)
        lin, Lam, step = _information(inp, fit, keys)
    return lin, Lam, step


def _check_excitation(inp: _Input) -> None:
    """Refuse, before any fit, arms whose rotations span fewer than two axes exactly (below
    EXACT_EXCITATION_RAD: rotations about one axis to the digits given, no rotation, one pose
    repeated): the unknowns on that arm's side are undetermined whatever the noise, and the
    optimizer would only meet a singular system.  Degeneracy under noise is judged after the
    fit, on the information matrix (check_observability)."""
    _check_arms(inp, EXACT_EXCITATION_RAD, "numerical precision")


def _check_arms(inp: _Input, limit_rad: float, limit_name: str) -> None:
    """check_motion_excitation on the spec's arm poses (their rotations must span two axes by
    more than ``limit_rad``)."""
    check_motion_excitation([(pose, frame, unknowns, inp.arrays[pose][:, :3, :3], relative)
                             for pose, frame, unknowns, relative in inp.spec.arms],
                            inp.model.name, limit_rad, limit_name)


def _weak_note(inp: _Input, fit: _Fit, Lam: np.ndarray) -> list:
    """A note naming the directions determined, but weakly (scaled information between the
    refusal floor and ``weak_ratio`` times the relative noise squared), with their sigmas."""
    p = inp.params
    if p.weak_ratio <= p.degeneracy_ratio:
        return []
    dirs = weak_directions(Lam, inp.names, p.weak_ratio * _relative_noise_sq(inp, fit))
    if not dirs:
        return []
    return [f"weakly excited: {describe_weak(dirs)}; motions with larger rotations about other axes "
            f"would sharpen them (the sigmas reported account for it)"]


def _check_degeneracy(inp: _Input, fit: _Fit, Lam: np.ndarray, relative: bool = True) -> float:
    """Refuse directions not determined by the data: exactly (singular information) or,
    with ``relative``, not beyond what the noise alone gives."""
    p = inp.params
    if not relative:
        return check_observability(Lam, inp.names, inp.model.name, max_sigma_rot=np.inf,
                                   max_sigma_trans=np.inf)
    return check_observability(Lam, inp.names, inp.model.name, max_sigma_rot=p.max_sigma_rot,
                               max_sigma_trans=p.max_sigma_trans,
                               noise_floor=p.degeneracy_ratio * _relative_noise_sq(inp, fit))


def _joint_step(inp: _Input, fit: _Fit, columns: np.ndarray) -> tuple:
    """The Gauss-Newton step of k extra parameters from 0 jointly with the unknowns, to first
    order, under the fit's noise model (weights of the final graph): columns (N, 6, k) are the
    residuals' derivatives by them.  Returns (steps (k,), posterior sigmas (k,), how many times
    smaller the translation residuals' RMS is after the step); sigmas inf where the data
    cannot tell."""
    k = columns.shape[-1]
    used = np.flatnonzero(fit.used & ~fit.flags) if fit.loss is None else np.flatnonzero(fit.used)
    J = np.concatenate([fit.jacobians[used], columns[used]], axis=2)
    none = (np.zeros(k), np.full(k, np.inf), 1.0)
    if 6 * len(used) - J.shape[-1] < MIN_NOISE_DOF:     # too few residuals to tell
        return none
    e = fit.vectors[used]
    w = np.ones(len(used)) if fit.loss is None else \
        _robust_weights(inp, fit)[np.searchsorted(np.flatnonzero(fit.used), used)]
    WJ = (np.linalg.inv(fit.covs[used]) * w[:, None, None]) @ J
    H = np.einsum("nip,niq->pq", J, WJ)
    b = -np.einsum("nip,ni->p", WJ, e)
    try:
        step = np.linalg.solve(H, b)
        var = np.diag(np.linalg.inv(H))[-k:]
    except np.linalg.LinAlgError:
        return none
    after = e + (J @ step)
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x[:, 3:] ** 2, axis=1))))
    return step[-k:], np.sqrt(np.maximum(var, 1e-300)), rms(e) / max(rms(after), 1e-300)


def _transfers(inp: _Input, fit: _Fit) -> dict:
    """The measured poses' noise transfers at the estimate (the residual's Jacobian by a right
    perturbation of each, axbycz.factors.loop.noise_transfers)."""
    return noise_transfers(inp.model, [fit.estimates[k] for k in inp.model.unknowns], inp.stack)


def _scale_step(inp: _Input, fit: _Fit) -> tuple:
    """(ds, sigma of s, fit ratio): the joint step of a scale of B's translations from s = 1
    (``de/ds = T_B [0; R_B^T t_B]`` with T_B B's noise transfer), its posterior sigma and how
    many times smaller the translation residuals' RMS is after it."""
    T = _transfers(inp, fit)[SENSOR]
    M = inp.arrays[SENSOR]
    v = np.einsum("nji,nj->ni", M[:, :3, :3], M[:, :3, 3])
    step, sigma, ratio = _joint_step(inp, fit, T[:, :, 3:] @ v[..., None])
    return float(step[0]), float(sigma[0]), ratio


def _check_time_offsets(inp: _Input, fit: _Fit) -> list:
    """Streams synchronized at given offsets (velocities probed, not estimated): the score test
    of a further time shift of each robot stream (``de/dd = -T_M v_M``, the joint step from 0
    and its sigma; chi2_1 under the model).  Warned when z > SCALE_WARN_Z (level
    SCALE_WARN_ALPHA): the residuals follow the arm's velocity, a clock offset not estimated."""
    if not inp.probed or inp.method != "mle":
        return []
    T = _transfers(inp, fit)
    cols = np.concatenate([-(T[m] @ inp.stack.velocities[m][..., None]) for m in inp.probed], axis=2)
    step, sigma, _ = _joint_step(inp, fit, cols)
    out = []
    for m, d, sg in zip(inp.probed, step, sigma):
        z = abs(d) / sg
        if z > SCALE_WARN_Z:
            out.append(f"the residuals follow {m}'s velocity: its clock looks offset by a further "
                       f"{1e3 * d:+.3g} ms ({z:.3g} sigma, score test at level {SCALE_WARN_ALPHA:g}); estimate "
                       f"the offsets with time_offset='estimate' (CLI: --time-offset estimate)")
    return out


def _check_scale(inp: _Input, fit: _Fit) -> tuple:
    """The score test of B's scale s = 1 (unless the scale is estimated): the one-step joint
    estimate ds of a scale of B's translations and its posterior sigma under the fit's noise
    model (chi2_1 under the model: z = |ds| / sigma).

    * Refused: a sensor known only up to scale or in other units: |ds| >= SCALE_GROSS_REL (no
      metric sensor is off that much) and either z > SCALE_Z or the translation residuals
      SCALE_FIT times smaller (the noise estimate absorbs a scale error, so z alone saturates).
      Without it the result would be meaningless; a smaller scale is a calibration error of
      the sensor, which the warning below names.
    * Warned (returned): z > SCALE_WARN_Z (two-sided level SCALE_WARN_ALPHA: on data the model
      describes, one run in a thousand) and |ds| >= SCALE_WARN_REL, a sensor whose scale is
      off (a camera's intrinsics, a depth bias): estimating it changes the answer.  Below
      SCALE_WARN_REL no camera's scale is known better, and unmodelled arm errors alone make
      significant scales of 0.01-0.03% on long captures (axbycz.sim.realistic): nothing to act on.

    Returns (warnings, the test: {"factor", "z", "warned"} or None when not run)."""
    if inp.scale or not inp.params.check_plausibility or inp.method != "mle":
        return [], None
    ds, sigma, ratio = _scale_step(inp, fit)
    z = abs(ds) / sigma
    warned = bool(z > SCALE_WARN_Z and abs(ds) >= SCALE_WARN_REL)
    test = {"factor": float(1 + ds), "z": float(z), "warned": warned}
    if abs(ds) >= SCALE_GROSS_REL and (z > SCALE_Z or ratio >= SCALE_FIT):
        mistake = scale_mistake(SENSOR, 1 + ds)
        finding = (f"the loop fits far better with {SENSOR}'s translations times {1 + ds:.4g}: translation "
                   f"residuals {ratio:.3g}x smaller, {z:.3g} sigma from 1")
        raise ImplausibleDataError(
            f"{inp.model.name}: implausible data ({finding}). {mistake.fix[0].upper() + mistake.fix[1:]}. "
            f"To calibrate anyway pass check_plausibility=False (--no-plausibility).",
            cause=mistake.key, factor=ratio, findings=[finding])
    if warned:
        return [f"{SENSOR}'s translations fit better times {1 + ds:.5g} ({z:.3g} sigma from 1, score test at "
                f"level {SCALE_WARN_ALPHA:g}): the sensor's scale looks off (a camera's intrinsics, a depth "
                f"bias, units); estimate it with scale='estimate' (CLI: --scale estimate)"], test
    return [], test


def _check_unique(inp: _Input, init: Initialization) -> None:
    other = init.details.other_minima
    if other and not inp.guess:
        raise DegenerateDataError(
            f"{inp.model.name}: {inp.n} measurements have {other + 1} or more solutions that fit "
            f"equally well (the rotation equations are square at 3 measurements); add measurements "
            f"or give a guess of X and Z", [])


# ----------------------------------------------------------------------------- covariance
def _robust_weights(inp: _Input, fit: _Fit) -> np.ndarray:
    """Weights of the used measurements in the final graph (1 for a Gaussian loss)."""
    used = np.flatnonzero(fit.used)
    if fit.loss is None:
        return np.ones(len(used))
    est = m_estimator(fit.loss, inp.params.robust_threshold)
    r = np.sqrt(fit.whitened()[used])
    return np.array([est.weight(x) for x in r])


def _standardized(inp: _Input, fit: _Fit, Lam: np.ndarray) -> tuple:
    """Leverage-corrected whitened residuals of the used measurements: u_i = (I - H_ii)^-1/2 W_i e_i
    (~ N(0, I6) under the model), the HC3 form (I - H_ii)^-1 W_i e_i, and the whitened
    Jacobians; H_ii = W_i J_i Lam^-1 J_i^T W_i^T."""
    used = np.flatnonzero(fit.used)
    w = _robust_weights(inp, fit)
    Wc = whitening(fit.covs[used]) * np.sqrt(w)[:, None, None]
    WJ = Wc @ fit.jacobians[used]
    We = (Wc @ fit.vectors[used][..., None])[..., 0]
    H = WJ @ np.linalg.solve(Lam, np.swapaxes(WJ, 1, 2))
    d, U = np.linalg.eigh(np.eye(6) - 0.5 * (H + np.swapaxes(H, 1, 2)))
    d = np.clip(d, LEVERAGE_FLOOR, None)
    Ut = np.swapaxes(U, 1, 2)
    u = ((U / np.sqrt(d)[:, None, :]) @ Ut @ We[..., None])[..., 0]       # HC2: ~ N(0, I)
    u3 = ((U / d[:, None, :]) @ Ut @ We[..., None])[..., 0]              # HC3: (I - H)^-1 W e
    return u, u3, WJ


def _estimated_noise_correction(inp: _Input, fit: _Fit, noise_V: np.ndarray, Phi: np.ndarray) -> np.ndarray:
    """Kackar-Harville / Kenward-Roger correction of the covariance for estimated variance
    components: ``2 Phi [sum_kl C_kl (Q_kl - G_k Phi G_l)] Phi`` with Phi the model covariance,
    ``G_k = J^T W V_k W J``, ``Q_kl = J^T W V_k W V_l W J`` and C = cov(theta) from REML (the
    residual covariance is linear in theta, so no second-derivative term).  Without it the
    covariance ignores that the weights are themselves estimated (NEES ~10% high at N = 30)."""
    if not len(fit.theta) or not np.all(np.isfinite(fit.theta_cov)):
        return np.zeros_like(Phi)
    used = fit.used & ~fit.flags if fit.loss is None else fit.used
    J, V = fit.jacobians[used], noise_V[:, used]
    K, p = len(V), J.shape[-1]
    W = np.linalg.inv(fit.covs[used])
    WJ = W @ J
    VWJ = (V @ WJ[None]).reshape(K, -1, p)                         # V_k W J, rows stacked
    WVWJ = (W[None] @ VWJ.reshape(V.shape[:3] + (p,))).reshape(K, -1, p)
    G = np.tensordot(WJ.reshape(-1, p), VWJ, axes=([0], [1])).transpose(1, 0, 2)   # J^T W V_k W J
    Q = np.tensordot(VWJ, WVWJ, axes=([1], [1])).transpose(0, 2, 1, 3)             # (k, l, p, q)
    C = fit.theta_cov
    GP = G @ Phi                                                   # (K, p, p)
    inner = np.tensordot(C, Q, axes=([0, 1], [0, 1])) - np.einsum("kl,kpr,lrq->pq", C, GP, G)
    corr = 2 * Phi @ inner @ Phi
    return 0.5 * (corr + corr.T)


@dataclass
class _CovarianceOutcome:
    """What the covariance stage found: the kind reported, both covariances, the adequacy test."""

    kind: str | None = None
    model: np.ndarray | None = None
    adequacy: dict | None = None
    sandwich: np.ndarray | None = None
    inflation: float | None = None
    inflation_worst: float | None = None
    note: str | None = None          # measured poses whose error is shared (an arm held still)


def _shared_errors(inp: _Input, fit: _Fit, bread: np.ndarray) -> tuple:
    """(p, p) covariance the independent noise model leaves out where a measured pose's reading
    repeats (an arm held still: one error shared by its records; axbycz.shared_errors), and a
    note saying which poses and how much it raises the sigmas (None when no reading repeats)."""
    used = np.flatnonzero(fit.used)
    p = bread.shape[0]
    middle = np.zeros((p, p))
    held = []
    W = None
    for pose in inp.model.measurements:
        labels = repeated_readings(inp.arrays[pose])[used]
        counts = np.bincount(labels[labels >= 0])
        labels = np.where((labels >= 0) & (counts[np.maximum(labels, 0)] >= 2), labels, -1) if counts.size else labels
        reps = labels[labels >= 0]              # records of the fit whose reading another of them repeats
        if not reps.size:
            continue
        if W is None:
            W = np.linalg.inv(fit.covs[used]) * _robust_weights(inp, fit)[:, None, None]
            noise = _Noise(inp).model
            T = noise.transfers(fit.estimates)
        D = noise.pose_covariances(pose, fit.components, fit.theta)[used]
        middle += shared_error_information(fit.jacobians[used], W, T[pose][used], D, labels)
        held.append(f"{pose} ({len(np.unique(reps))} reading(s) repeated by {len(reps)} records)")
    if not held:
        return np.zeros((p, p)), None
    shared = bread @ middle @ bread
    shared = 0.5 * (shared + shared.T)
    ratio = np.sqrt(np.clip(np.diag(bread + shared), 0, None) / np.maximum(np.diag(bread), 1e-300))
    k = int(np.argmax(ratio))
    note = (f"readings repeated exactly (an arm held still): {', '.join(held)}; a repeated reading's error "
            f"is one error shared by its records, and the covariance counts it so (sigma of "
            f"{_parameter_label(inp.names, k)} {ratio[k]:.2g}x that of independent errors)")
    return shared, note


def _covariance(inp: _Input, fit: _Fit, lin, Lam: np.ndarray, keys: dict) -> tuple:
    """(joint covariance, diagnostics): the model's (GTSAM marginals, corrected for estimated
    noise components) or the sandwich."""
    bread = joint_marginal_covariance(gtsam.Marginals(lin, fit.values), keys, inp.names)   # Lambda^-1
    model_cov = bread
    if fit.components:
        assert fit.V is not None            # the component matrices of fit.components
        corrected = bread + _estimated_noise_correction(inp, fit, fit.V, bread)
        # the correction is a first-order term: where it would make the covariance indefinite
        # (components the data barely determine) it is not applied
        if np.linalg.eigvalsh(corrected)[0] > 0:
            model_cov = corrected
    shared, out_note = _shared_errors(inp, fit, bread)
    model_cov = model_cov + shared
    u, u3, WJ = _standardized(inp, fit, Lam)
    adequacy = _adequacy(u, len(fit.components))
    out = _CovarianceOutcome(inp.params.covariance, model_cov, adequacy, note=out_note)
    rejected = adequacy["p_value"] is not None and adequacy["p_value"] < WARN_P
    if inp.params.covariance != "sandwich" and not rejected:
        return model_cov, out
    # per-measurement scores with the HC3 leverage correction (the small-sample form that
    # stays closest to honest with few measurements per parameter)
    scores = np.einsum("nip,ni->np", WJ, u3)
    sandwich = bread @ (scores.T @ scores) @ bread + shared
    sandwich = 0.5 * (sandwich + sandwich.T)
    L = np.linalg.cholesky(model_cov)
    ratios = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, sandwich).T))
    # the mean over directions is the stable summary; the worst direction's ratio is biased
    # upward with few measurements (the largest eigenvalue of a noisy estimate)
    out.sandwich, out.inflation, out.inflation_worst = sandwich, float(np.mean(ratios)), float(ratios[-1])
    return (sandwich if inp.params.covariance == "sandwich" else model_cov), out


def _adequacy(u: np.ndarray, n_components: int) -> dict:
    """Does the noise model describe the residuals?  Likelihood-ratio test that the standardized
    residuals have covariance I6 (Bartlett-corrected), its dof reduced by the estimated
    components (each fixes one weighted moment); meaningful with estimated noise too, since
    it tests the structure (anisotropy, rotation-translation coupling), not only the scale."""
    n = len(u)
    dof = 21 - n_components
    if n < ADEQUACY_MIN_N or dof <= 0:
        return {"test": "residual covariance = model (LR)", "statistic": float("nan"), "dof": dof,
                "p_value": float("nan")}
    S = u.T @ u / n
    sign, logdet = np.linalg.slogdet(S)
    stat = n * (np.trace(S) - logdet - 6) if sign > 0 else float("inf")
    stat *= 1 - (2 * 6 + 1 - 2 / 7) / (6 * (n - 1))
    return {"test": "residual covariance = model (LR, Bartlett)", "statistic": float(stat), "dof": dof,
            "p_value": chi2_sf(stat, dof)}


# ----------------------------------------------------------------------------- assemble
def _noise_summary(inp: _Input, fit: _Fit, adequacy: dict) -> NoiseSummary:
    used = fit.used & ~fit.flags
    w2 = fit.whitened()
    chi2 = float(np.sum(w2[used]))
    dof = 6 * int(used.sum()) - fit.jacobians.shape[-1]
    has_given = any(c is not None for c in inp.given.values())
    source = "given" if not inp.estimated else ("given+estimated" if has_given else "estimated")
    sig, se = component_sigmas(fit.theta, fit.theta_cov)
    comps = [{"name": c.name, "kind": c.kind, "poses": list(c.poses), "axis": c.axis, "shape": c.shape,
              "pooled": c.pooled,
              "sigma": float(sig[k]), "sigma_se": float(se[k])} for k, c in enumerate(fit.components)]
    sensor = [c for c in comps if SENSOR in c["poses"] and c["axis"] is None]
    rot = next((c["sigma"] for c in sensor if c["kind"] == "rotation"), None)
    trans = next((c["sigma"] for c in sensor if c["kind"] == "translation"), None)
    return NoiseSummary(
        source=source, estimated_pose=",".join(inp.estimated) or None,
        sigma_rot_rad=rot, sigma_trans_m=trans, chi2=chi2, dof=dof,
        p_value=chi2_sf(chi2, dof) if dof > 0 else float("nan"), passes=max(fit.passes, 1),
        components=comps, model=inp.params.noise_model if inp.estimated else "given",
        adequacy=adequacy,
        outlier_threshold=math.sqrt(inp.params.outlier_level(inp.n) * _residual_scale(w2)),
        outlier_rule=inp.params.outlier_rule(inp.n) + (
            f", times the residuals' own scale {_residual_scale(w2):.3g}" if _residual_scale(w2) > 1 else ""))


def _sigma_ratios(model: np.ndarray, sandwich: np.ndarray) -> np.ndarray:
    """Sandwich over model marginal sigma of every parameter."""
    return np.sqrt(np.clip(np.diag(sandwich), 0.0, None) / np.maximum(np.diag(model), 1e-300))


def _warnings(inp: _Input, noise: NoiseSummary, converged: bool, fit: _Fit,
              cov: _CovarianceOutcome) -> tuple:
    """(warnings, notes): a warning says what to do and is given only when it changes the
    answer; a note is information on what the run decided."""
    w: list = []
    notes: list = []
    n = inp.n
    if noise.source == "given" and noise.dof > 0 and noise.p_value < WARN_P:
        w.append(f"residuals are inconsistent with the given noise (chi2/dof = "
                 f"{noise.chi2 / noise.dof:.3g}, p = {noise.p_value:.2g}): the covariances are "
                 f"likely too optimistic or the data hold outliers; give the noise as 'estimate' "
                 f"or check the data")
    ad = cov.adequacy or {}
    if ad.get("p_value") is not None and ad["p_value"] == ad["p_value"] and ad["p_value"] < WARN_P \
            and cov.sandwich is not None and cov.model is not None:
        # advised only where the model is overconfident: a sandwich that is smaller is no
        # more trustworthy than the model it would replace (both 0.5-1.8x of a jackknife)
        ratios = _sigma_ratios(cov.model, cov.sandwich)
        k = int(np.argmax(ratios))
        worst = float(ratios[k])
        where = _parameter_label(inp.names, k)
        if inp.params.covariance == "model" and worst >= SANDWICH_MATTERS:
            w.append(f"the noise model does not describe the residuals (adequacy p = {ad['p_value']:.2g}) and "
                     f"the sandwich covariance puts the sigma of {where} {worst:.2g}x higher: use "
                     f"covariance='sandwich' (CLI: --covariance sandwich)")
        elif inp.params.covariance == "model":
            notes.append(f"the adequacy test rejects the noise model's structure (p = {ad['p_value']:.2g}), but "
                         f"the sandwich covariance raises no sigma by {SANDWICH_MATTERS:g}x or more (at most "
                         f"{worst:.2g}x, {where}): the model covariance stands")
    if inp.method == "mle" and not converged:
        w.append("the optimization did not converge: raise max_iterations or give a guess")
    units = unit_mistakes(inp.arrays, inp.model.measurements, SENSOR)
    if units:
        # a scaled world closes the loop as well: only the arms' reach tells the units
        w.append(f"{units[0].symptom}: {units[0].fix}")
    k = int(fit.flags.sum())
    if k:
        left = " and left out of the fit" if not fit.used[fit.flags].any() else ""
        notes.append(f"{k} of {n} measurement(s) flagged as outliers{left} ({noise.outlier_rule})")
    pooled = [c["name"] for c in noise.components if c["pooled"] and c["kind"] == "rotation"]
    if pooled:
        notes.append(f"the data cannot separate the noise of {', '.join(pooled)}: each pooled (its sigma is "
                     f"the root-sum-square of its poses')")
    return w, notes


def _parameter_label(names, k: int) -> str:
    """The name of parameter column ``k`` (e.g. 'X translation y', 'scale')."""
    start = 0
    for name in names:
        width = 1 if name == SCALE or name.startswith("dt_") else 6
        if k < start + width:
            if width == 1:
                return name
            r = k - start
            return f"{name} {'rotation' if r < 3 else 'translation'} {'xyz'[r % 3]}"
        start += width
    return f"parameter {k}"


def solve(spec: "ProblemSpec", poses: dict, covs: dict, guess, robust, method, params,
          options, scale=None, shifts=None, probe=None) -> CalibrationResult:
    """The pipeline on one problem of the family: ``spec`` (SPECS[name]), the measured poses
    and their covariance specs (name -> as cov_* of calibrate), the guess, loss, method and
    options (CalibrationParams fields) as calibrate() takes them; ``shifts`` (name -> (N, 6)
    body velocities): those poses get a time-shift variable; ``probe``: velocities for the
    score test of an unestimated clock offset."""
    params = resolve_params(params, options)
    inp = _validate(spec, poses, covs, guess, robust, method, params, scale, shifts, probe)
    _check_excitation(inp)
    init = _initialize(inp)
    _screen_plausibility(inp, init)
    keys = default_keys(inp.model)
    fit = _reweight_and_optimize(inp, init, keys)
    lin, Lam, step = _finish(inp, fit, keys)
    _check_degeneracy(inp, fit, Lam, relative=False)      # singular whatever the noise
    _check_plausibility(inp, fit, _noise_findings)
    condition = _check_degeneracy(inp, fit, Lam)
    scale_warnings, scale_test = _check_scale(inp, fit)
    scale_warnings = scale_warnings + _check_time_offsets(inp, fit)
    _check_unique(inp, init)
    _check_plausibility(inp, fit, _outlier_findings)
    names = inp.model.unknowns
    if method == "mle":
        joint, cov = _covariance(inp, fit, lin, Lam, keys)
        _check_misspecified(inp, fit, cov)
        converged = step <= params.step_tol_sigma
    else:
        joint, cov = None, _CovarianceOutcome()
        converged = init.details.converged
    residuals = Residuals.from_vectors(fit.vectors, fit.covs, fit.whitened())
    outliers = np.flatnonzero(fit.flags)
    summary = _noise_summary(inp, fit, cov.adequacy)
    warns, notes = _warnings(inp, summary, converged, fit, cov)
    diagnostics = Diagnostics(
        condition=condition, step_sigma=step, step_decrease=0.5 * step ** 2, robust=robust,
        used=fit.used.copy(), noise_iterations=fit.noise_iterations,
        warnings=warns + scale_warnings, notes=_weak_note(inp, fit, Lam) + notes + ([cov.note] if cov.note else []), covariance=cov.kind,
        model_covariance=cov.model, sandwich_covariance=cov.sandwich, covariance_inflation=cov.inflation,
        covariance_inflation_worst=cov.inflation_worst, scale_test=scale_test)
    poses_est = {k: v for k, v in fit.estimates.items() if k in names}
    shift_est = None
    if inp.shifted:
        off = 6 * len(names) + (1 if inp.scale else 0)
        shift_est = {m: {"value": fit.estimates[shift_name(m)],
                         "sigma": None if joint is None else float(np.sqrt(max(joint[off + j, off + j], 0.0)))}
                     for j, m in enumerate(inp.shifted)}
    return CalibrationResult(problem=inp.model.name, unknowns=names, estimates=poses_est,
                             scale=fit.estimates.get(SCALE), time_shifts=shift_est,
                             method=method, joint_cov=joint, residuals=residuals, outliers=outliers,
                             iterations=fit.iterations + (init.iterations if method == "linear" else 0),
                             cost=fit.cost, converged=converged, initialization=init, noise=summary,
                             information=Lam, diagnostics=diagnostics)
