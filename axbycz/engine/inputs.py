"""The validate stage: the user's poses, covariance specs, guess and options checked and bound
into one Input (what every later stage reads), and the initialize stage on it.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from axbycz.errors import DegenerateDataError
from axbycz.factors.measurements import MeasurementStack, measurement_stack
from axbycz.factors.loop import LoopModel, parameter_names
from axbycz.factors.noise import ROBUST_LOSSES
from axbycz.engine.validation import as_covariances, as_pose3, as_pose_array, check_same_length
from axbycz.engine.residuals import residual_vectors
from axbycz.result import Initialization
from axbycz.engine.params import METHODS, MIN_NOISE_DOF, ROBUST_DEFAULT, SENSOR, CalibrationParams
from axbycz.engine.problems import ProblemSpec, loop_variant
from axbycz.engine.constraints import Constraints, constraints
from axbycz.engine.request import Request


@dataclass
class Input:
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
    #: pose -> (K (N, 6, q), Sigma (q, q), K Sigma K^T (N, 6, 6)): errors shared by all records
    #: through parameters (an arm's kinematic errors; axbycz.engine.shared_errors)
    correlated: dict = field(default_factory=dict)
    #: components held and priors (params.hold, params.prior)
    constraints: Constraints = field(default_factory=Constraints)

    def prior_information(self, estimates: dict) -> np.ndarray | None:
        """(P, P) information of the constraints at ``estimates`` (None without constraints)."""
        return self.constraints.information(estimates, self.names) if self.constraints else None

    @property
    def model(self) -> LoopModel:
        return loop_variant(self.spec.model, self.scale, self.shifted)

    @property
    def ordered(self) -> bool:
        """The records are samples in time order (streams: poses with velocities)."""
        return bool(self.shifted or self.probed)

    @property
    def names(self) -> tuple:
        """The estimated parameters in graph order: the unknown poses, then SCALE."""
        return parameter_names(self.model)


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


def _correlated(model: LoopModel, covs: dict, correlated, n: int) -> tuple:
    """(covs with each correlated pose's per-record part added, pose -> (K, Sigma, K Sigma K^T)),
    checked: errors shared through parameters need the pose's own noise given (or none)."""
    if not correlated:
        return covs, {}
    if not isinstance(correlated, dict):
        raise TypeError("correlated_errors must be a dict: pose -> (K (N, 6, q), Sigma (q, q))")
    covs, out = dict(covs), {}
    for pose, spec in correlated.items():
        where = f"correlated_errors[{pose!r}]"
        if pose not in model.measurements:
            raise ValueError(f"{where}: {model.name} measures {model.measurements}")
        try:
            K, Sigma = (np.asarray(a, dtype=float) for a in spec)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: expected (K, Sigma), numeric arrays") from None
        if K.ndim != 3 or K.shape[:2] != (n, 6) or Sigma.shape != (K.shape[2], K.shape[2]):
            raise ValueError(f"{where}: expected K of shape ({n}, 6, q) and Sigma (q, q), got "
                             f"{K.shape} and {Sigma.shape}")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(Sigma))) or not np.allclose(Sigma, Sigma.T) \
                or np.linalg.eigvalsh(0.5 * (Sigma + Sigma.T))[0] < -1e-12 * max(1.0, float(np.abs(Sigma).max())):
            raise ValueError(f"{where}: K and Sigma must be finite and Sigma symmetric positive semi-definite")
        if isinstance(covs[pose], str):
            raise ValueError(f"{where}: errors shared through parameters need cov_{pose} given (or None), "
                             f"not {covs[pose]!r}")
        KSK = K @ Sigma @ np.swapaxes(K, 1, 2)
        own = np.zeros((n, 6, 6)) if covs[pose] is None else as_covariances(covs[pose], n, f"cov_{pose}")
        covs[pose] = own + KSK
        out[pose] = (K, Sigma, KSK)
    return covs, out


def _check_fixed(model: LoopModel, guess, scale, shifts) -> None:
    """method="fixed" holds every unknown at the guess: each must be given, and nothing else
    may be estimated (a scale or a time shift has no value to hold)."""
    missing = [k for k in model.unknowns if not isinstance(guess, dict) or k not in guess]
    if missing:
        raise ValueError(f"method='fixed' holds every unknown at the guess: give guess with "
                         f"{', '.join(model.unknowns)} ({', '.join(missing)} missing)")
    if scale or shifts:
        raise ValueError("method='fixed' holds the poses at the guess, but a scale or time shift would have to be "
                         "estimated: drop scale/the streams' offsets, or use method='mle'")


def validated_input(req: Request) -> Input:
    """``req``'s poses, noise specs, guess and options checked and bound into one Input: a
    ValueError or DegenerateDataError names what is wrong and where."""
    spec, poses, covs, guess, robust, method = req.spec, req.poses, dict(req.covs), req.guess, req.robust, req.method
    params, scale, shifts, probe, correlated = req.params, req.scale, req.shifts, req.probe, req.correlated
    model = spec.model
    if scale not in (None, "estimate"):
        raise ValueError(f"scale must be None or 'estimate', got {scale!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "fixed":
        _check_fixed(model, guess, scale, shifts)
    if robust is not None and robust != ROBUST_DEFAULT and robust not in ROBUST_LOSSES:
        raise ValueError(f"robust must be None, {ROBUST_DEFAULT!r} or one of {ROBUST_LOSSES}, got {robust!r}")
    arrays = {name: as_pose_array(poses[name], name) for name in model.measurements}
    n = check_same_length(**arrays)
    if n < spec.min_measurements:
        raise DegenerateDataError(
            f"{model.name}: {n} measurement(s) cannot determine {', '.join(model.unknowns)}; "
            f"at least {spec.min_measurements} with rotations about non-parallel axes are needed")
    covs, correlated = _correlated(model, covs, correlated, n)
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
    held = constraints(params.hold, params.prior, model.unknowns)
    if held and method == "fixed":
        raise ValueError("method='fixed' holds every unknown at the guess already: drop hold and prior")
    return Input(spec, arrays, n, given, estimated, _guess(guess, model), robust, method, params,
                  stack, bool(scale), tuple(shifts), tuple(probe), correlated, held)


# ----------------------------------------------------------------------------- initialize
def initialize_problem(inp: Input) -> Initialization:
    """The initial estimate: the problem's initializer, or (method="fixed") the guess itself, with
    the RMS of its loop's rotation residuals."""
    if inp.method == "fixed":
        v = residual_vectors(inp.model, inp.guess, inp.stack)
        rms = float(np.degrees(np.sqrt(np.mean(np.sum(v[:, :3] ** 2, axis=1)))))
        return Initialization("fixed", dict(inp.guess), rms)
    init = inp.spec.initialize(inp.arrays, inp.guess, inp.params, inp.robust is not None, inp.scale)
    if inp.constraints:
        init = dataclasses.replace(init, estimates=inp.constraints.apply(init.estimates))
    return init
