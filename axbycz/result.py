"""Calibration results as data: estimates, covariances, residuals, diagnostics.

Covariances are 6x6 blocks in GTSAM's Pose3 tangent at the estimate: right perturbation
``T_true = T_est Exp(xi)``, ``xi = [rotation (rad); translation (m)]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from axbycz.initialization import Initialization

__all__ = ["COVARIANCE_CONVENTION", "Residuals", "NoiseSummary", "CalibrationResult"]

COVARIANCE_CONVENTION = (
    "6x6 covariance in GTSAM's Pose3 tangent at the estimate: right perturbation "
    "T_true = T_est * Exp(xi), xi = [rotation (rad) x, y, z; translation (m) x, y, z]"
)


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
    """

    vectors: np.ndarray
    rotation_deg: np.ndarray
    translation_mm: np.ndarray
    whitened: np.ndarray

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
                   whitened=np.sqrt(np.maximum(w, 0.0)))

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

    def sigma(self, pose: str, kind: str = "rotation") -> float | None:
        """The isotropic sigma (rad or m) of the component of ``kind`` that holds ``pose``."""
        for c in self.components:
            if pose in c["poses"] and c["kind"] == kind and c["axis"] is None:
                return c["sigma"]
        return None


@dataclass
class CalibrationResult:
    """Estimates of a loop calibration (AXB=YCZ, AX=XB or AX=YB) and their uncertainty.

    ``X``, ``Y``, ``Z`` are gtsam.Pose3 (None where the problem has no such unknown).
    ``information`` is the Gauss-Newton information matrix of the unknowns at the estimate
    (blocks in ``unknowns`` order).  ``joints`` (joint-space encoder mode only) holds the
    posterior joint angles ``q1``, ``q2`` (N, dof) and their covariances ``cov_q1``,
    ``cov_q2`` (N, dof, dof), radians.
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
    diagnostics: dict = field(default_factory=dict)
    joints: dict | None = None

    @property
    def X(self) -> gtsam.Pose3 | None:
        return self.estimates.get("X")

    @property
    def Y(self) -> gtsam.Pose3 | None:
        return self.estimates.get("Y")

    @property
    def Z(self) -> gtsam.Pose3 | None:
        return self.estimates.get("Z")

    @property
    def warnings(self) -> list:
        return list(self.diagnostics.get("warnings", []))

    def _block(self, name: str) -> slice:
        if name not in self.unknowns:
            raise KeyError(f"{self.problem} has no unknown {name!r}; unknowns are {self.unknowns}")
        j = self.unknowns.index(name)
        return slice(6 * j, 6 * j + 6)

    def joint_covariance(self) -> np.ndarray:
        """(6U, 6U) joint marginal covariance, blocks in ``unknowns`` order (X, Y, Z)."""
        if self.joint_cov is None:
            raise ValueError(f"method={self.method!r} gives no covariance; use method='mle'")
        return self.joint_cov.copy()

    def covariance(self, name: str) -> np.ndarray:
        """6x6 marginal covariance of unknown ``name`` (see COVARIANCE_CONVENTION)."""
        b = self._block(name)
        return self.joint_covariance()[b, b]

    def sigmas(self, name: str) -> tuple:
        """1-sigma of unknown ``name``: (rotation about x, y, z in deg, translation x, y, z in mm)."""
        s = np.sqrt(np.diag(self.covariance(name)))
        return np.degrees(s[:3]), 1e3 * s[3:]
