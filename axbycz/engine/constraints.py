"""What the user knows of the unknowns: components held at given values and Gaussian priors.

Low-DOF motion leaves known components undetermined (a SCARA's or a planar base's rotations all
about one axis: the sensor's offset along that axis trades against the target's or the
world's); those are calibrated by holding the component at a value the user gives (measured on
the tool, read off a drawing) or by a prior on the unknown (an earlier calibration).

* **Holds**: ``hold={"X": {"tz": 0.12}}``: the translation component x, y or z of unknown
  ``T_a_b`` (its origin in frame a, metres: the 4x4's last column) held at the value.  In the
  graph a held component is a one-dimensional factor of sigma HOLD_SIGMA on ``t_k(T)`` (its
  Jacobian, for a right perturbation ``T Exp(xi)``, is row k of ``[0, R]``).
* **Priors**: ``prior={"X": (pose, cov)}``: a GTSAM PriorFactorPose3 with that 6x6 covariance
  (Pose3 tangent at ``pose``, rotation first, rad and m).

Part of the engine (axbycz.engine): the graph, the noise estimation and the information take
their factors and their information from here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.engine.observability import SCALAR_KIND, block_layout
from axbycz.engine.validation import as_pose3

__all__ = ["HOLD_COMPONENTS", "HOLD_SIGMA", "Constraints", "constraints"]

#: The components a hold may name: the translation of ``T_a_b`` along a, b's parent frame's axes.
HOLD_COMPONENTS = ("tx", "ty", "tz")
#: The sigma of a held component in the graph (m): 10 micrometres, far below what any calibration
#: resolves, so the component stays at its value to that and the others' covariance is the one
#: conditional on it; and not so far below that GTSAM's Cholesky takes the system for
#: indeterminate (at 1 micrometre it did, in Levenberg-Marquardt from the closed forms' start, on
#: 16 of 40 simulated SCARA sets; at 10 on none).
HOLD_SIGMA = 1e-5


@dataclass(frozen=True)
class Constraints:
    """The holds ((unknown, axis 0-2, value in m), ...) and priors (unknown -> (gtsam.Pose3,
    6x6 covariance)) of one calibration."""

    holds: tuple = ()
    priors: dict = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.holds or self.priors)

    def factors(self, keys) -> list:
        """The GTSAM factors on the unknowns' ``keys`` (name -> key)."""
        out: list = [gtsam.PriorFactorPose3(keys[name], pose, gtsam.noiseModel.Gaussian.Covariance(cov))
                     for name, (pose, cov) in self.priors.items()]
        noise = gtsam.noiseModel.Isotropic.Sigma(1, HOLD_SIGMA)
        for name, axis, value in self.holds:
            out.append(gtsam.CustomFactor(noise, [keys[name]], _held(keys[name], axis, value)))
        return out

    def information(self, estimates, names) -> np.ndarray:
        """(P, P) information of the factors at ``estimates`` (name -> gtsam.Pose3), parameters in
        ``names`` order (6 columns per pose, 1 per scalar: the engine's joint order)."""
        layout = block_layout(names)
        size = sum(1 if kinds[0][0] == SCALAR_KIND else 6 for _, _, kinds in layout)
        out = np.zeros((size, size))
        starts = {name: start for name, start, _ in layout}
        keys = {name: k for k, name in enumerate(names)}
        values = gtsam.Values()
        for name in self.names:
            values.insert(keys[name], estimates[name])
        for f in self.factors(keys):
            start = starts[names[f.keys()[0]]]
            A = np.asarray(f.linearize(values).jacobian()[0])
            out[start:start + 6, start:start + 6] += A.T @ A
        return out

    def held(self) -> dict:
        """``{unknown: {component: metres}}`` of the holds (the result's record of them)."""
        out: dict = {}
        for name, axis, value in self.holds:
            out.setdefault(name, {})[HOLD_COMPONENTS[axis]] = value
        return out

    @property
    def names(self) -> tuple:
        """The unknowns the constraints touch."""
        return tuple(dict.fromkeys([h[0] for h in self.holds] + list(self.priors)))

    def apply(self, estimates: dict) -> dict:
        """``estimates`` with each held component set to its value (the initial estimate)."""
        out = dict(estimates)
        for name, axis, value in self.holds:
            T = out[name]
            t = np.asarray(T.translation(), dtype=float).copy()
            t[axis] = value
            out[name] = gtsam.Pose3(T.rotation(), t)
        return out

    def describe(self) -> list:
        """One phrase per constraint, e.g. ``X.tz held at 0.12 m``."""
        return ([f"{name}.{HOLD_COMPONENTS[axis]} held at {value:.6g} m" for name, axis, value in self.holds]
                + [f"{name} with a prior (sigmas {_sigmas(cov)})" for name, (_, cov) in self.priors.items()])


def _sigmas(cov: np.ndarray) -> str:
    s = np.sqrt(np.diag(cov))
    return f"{np.degrees(s[:3].max()):.3g} deg, {1e3 * s[3:].max():.3g} mm"


def _held(key: int, axis: int, value: float):
    def error(this, values, H):
        T = values.atPose3(key)
        if H is not None:
            row = np.zeros((1, 6))
            row[0, 3:] = T.rotation().matrix()[axis]
            H[0] = row
        return np.array([float(np.asarray(T.translation())[axis]) - value])
    return error


def constraints(hold, prior, unknowns) -> Constraints:
    """The Constraints of ``hold`` (None or {unknown: {"tx"|"ty"|"tz": metres}}) and ``prior``
    (None or {unknown: (4x4 or gtsam.Pose3, 6x6 covariance)}), checked against ``unknowns``:
    ValueError naming the entry that is wrong."""
    holds = []
    for name, comps in _mapping(hold, "hold").items():
        _unknown(name, unknowns, "hold")
        for comp, value in _mapping(comps, f"hold[{name!r}]").items():
            if comp not in HOLD_COMPONENTS:
                raise ValueError(f"hold[{name!r}]: component {comp!r} cannot be held; components are "
                                 f"{HOLD_COMPONENTS} (the translation of {name} along its parent frame's axes, m)")
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"hold[{name!r}][{comp!r}]: expected a number of metres, got {value!r}") from None
            if not np.isfinite(v):
                raise ValueError(f"hold[{name!r}][{comp!r}]: expected a finite number of metres, got {value!r}")
            holds.append((name, HOLD_COMPONENTS.index(comp), v))
    priors = {}
    for name, entry in _mapping(prior, "prior").items():
        _unknown(name, unknowns, "prior")
        if not isinstance(entry, (tuple, list)) or len(entry) != 2:
            raise ValueError(f"prior[{name!r}]: expected (pose, covariance), got {type(entry).__name__}")
        cov = np.asarray(entry[1], dtype=float)
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T) \
                or np.linalg.eigvalsh(0.5 * (cov + cov.T))[0] <= 0:
            raise ValueError(f"prior[{name!r}]: the covariance must be a symmetric positive definite 6x6 (Pose3 "
                             f"tangent at the pose, rotation rad first, then translation m)")
        try:
            pose = as_pose3(entry[0])
        except (TypeError, ValueError, RuntimeError):
            raise ValueError(f"prior[{name!r}]: the pose must be a 4x4 rigid transform or a gtsam.Pose3") from None
        priors[name] = (pose, 0.5 * (cov + cov.T))
    return Constraints(tuple(holds), priors)


def _mapping(value, what: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"{what}: expected a dict, got {type(value).__name__}")
    return value


def _unknown(name, unknowns, what: str) -> None:
    if name not in unknowns:
        raise ValueError(f"{what}: {name!r} is not an unknown of this problem; unknowns are {tuple(unknowns)}")
