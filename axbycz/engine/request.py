"""One calibration as the engine takes it (:class:`Request`): the problem, the measured poses,
their noise and every option, in one record; :func:`request` builds it from the public calls'
keywords and checks the options once.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from axbycz.engine.params import ROBUST_DEFAULT, CalibrationParams, resolve_params
from axbycz.engine.problems import SPECS, ProblemSpec

__all__ = ["Request", "request"]


@dataclass(frozen=True)
class Request:
    """What :func:`axbycz.engine.solve` calibrates.

    Attributes
    ----------
    spec : the problem (``SPECS[name]``: its loop, least data, initializer, arms)
    poses : measured name -> (N, 4, 4) poses as the user gave them (checked by the validate stage)
    covs : measured name -> the noise of that pose as ``cov_<name>`` of :func:`axbycz.calibrate`
        takes it (None, "estimate", a 6x6 or (N, 6, 6) covariance, or sigmas)
    guess : unknown name -> a pose to start from (4x4 or gtsam.Pose3), or None
    robust, method, scale : as :func:`axbycz.calibrate` takes them
    params : every other option (CalibrationParams, already checked)
    shifts : measured name -> (N, 6) body velocities: that pose gets a time-shift variable
        (streams read at an adjustable time)
    probe : measured name -> (N, 6) body velocities for the score test of a clock offset left
        unestimated
    correlated : measured name -> (K (N, 6, q), Sigma (q, q)): errors of that pose shared by all
        records through parameters (axbycz.engine.shared_errors)
    """

    spec: ProblemSpec
    poses: Mapping[str, Any]
    covs: Mapping[str, Any]
    guess: Mapping[str, Any] | None = None
    robust: str | None = ROBUST_DEFAULT
    method: str = "mle"
    scale: str | None = None
    params: CalibrationParams = field(default_factory=CalibrationParams)
    shifts: Mapping[str, Any] | None = None
    probe: Mapping[str, Any] | None = None
    correlated: Mapping[str, Any] | None = None


def request(problem: str, poses: Mapping[str, Any], *, guess=None, robust=ROBUST_DEFAULT, method: str = "mle",
            params: CalibrationParams | None = None, scale: str | None = None, shifts=None, probe=None,
            correlated_errors=None, **options) -> Request:
    """The Request of ``problem`` (a name of SPECS) from the public calls' keywords:
    ``cov_<name>`` for each measured pose (absent: None), the other keywords fields of
    CalibrationParams applied to ``params`` and checked here (TypeError for an unknown one,
    ValueError naming a value out of range)."""
    spec = SPECS[problem]
    covs = {m: options.pop(f"cov_{m}", None) for m in spec.model.measurements}
    missing = [m for m in spec.model.measurements if m not in poses]
    if missing:
        raise ValueError(f"{problem}: no poses for {', '.join(missing)}")
    return Request(spec, {m: poses[m] for m in spec.model.measurements}, covs, guess, robust, method, scale,
                   resolve_params(params, options), shifts, probe, correlated_errors)
