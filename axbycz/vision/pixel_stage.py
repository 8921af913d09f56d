"""The pixel stage of a calibration from images: the maximum-likelihood graph on the detected
corners (the arms' poses as variables with priors, the intrinsics a Vector variable or fixed),
the pixel noise from the fit's redundancy, outlier corners and images (PixelFit), from the
pose stage's result (PoseStage).

Part of axbycz.vision.image_calibration (its docstring has the method).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.stats import chi2

from axbycz.vision.camera import CameraModel
from axbycz.errors import DegenerateDataError
from axbycz.factors.reprojection import CHAINS, INTRINSICS, reprojection_factor
from axbycz.engine.optimizer import optimize
from axbycz.result import CalibrationResult
from axbycz.vision.pnp import MIN_CORNERS, PnPPoses
from axbycz.vision.targets import Observations

__all__ = ["PoseStage", "PixelFit", "pixel_stage"]

#: Floors of the estimated arm noise (rad, m): far below any arm's repeatability; a component
#: that the data put at zero stays here so its prior remains a proper one.
ARM_FLOOR = (1e-7, 1e-7)


#: Floor of the pixel noise (px).
PIXEL_FLOOR = 1e-4


#: Variance-component passes at most, and their tolerance on every sigma (relative).
VCE_PASSES = 30


VCE_TOL = 1e-3


#: Rounds of flagging outlier corners at most.
OUTLIER_ROUNDS = 4


@dataclass
class PoseStage:
    problem: str
    pnp: PnPPoses
    good: list                       # images with a PnP pose
    arms: dict                       # "A"/"C" -> (images, 4, 4) reported, in image order
    pixel_sigma: float               # from the PnP residuals
    result: CalibrationResult
    outliers: set                    # images the pose stage flagged


@dataclass
class _PixelProblem:
    problem: str
    obs: Observations
    used: list                       # image indices in the fit
    arms: dict                       # "A"/"C" -> (N, 4, 4) reported
    keep: dict                       # image index -> bool mask of its corners used
    intrinsics: str
    arm_covs: dict                   # "A"/"C" -> (N, 6, 6) prior covariance of each reported pose
    held: dict                       # intrinsics held (name -> value) while the others are estimated

    @property
    def free(self) -> np.ndarray:
        """Indices (INTRINSICS order) of the intrinsics in the camera variable."""
        return np.array([j for j, n in enumerate(INTRINSICS) if n not in self.held])

    def intrinsics_of(self, values: gtsam.Values, keys: dict, k_fixed: np.ndarray) -> np.ndarray:
        """The (9,) intrinsics at ``values``."""
        if self.intrinsics != "estimate":
            return k_fixed
        k = k_fixed.copy()
        k[self.free] = np.asarray(values.atVector(keys["camera"]))
        return k


def _keys(problem: str, n: int) -> dict:
    unknowns = unknowns_of(problem)
    keys = {u: gtsam.symbol(u.lower(), 0) for u in unknowns}
    keys["camera"] = gtsam.symbol("k", 0)
    for arm in arms_of(problem):
        for i in range(n):
            keys[(arm, i)] = gtsam.symbol(arm.lower(), i)
    return keys


def unknowns_of(problem: str) -> tuple:
    return ("X", "Y", "Z") if problem == "AXB=YCZ" else ("X", "Y")


def arms_of(problem: str) -> tuple:
    return ("A", "C") if problem == "AXB=YCZ" else ("A",)


def _graph(pp: _PixelProblem, keys: dict, sig: dict, k_fixed: np.ndarray, loss: str | None) -> tuple:
    """(graph, row blocks: component -> list of row slices in the linearized graph's order)."""
    g = gtsam.NonlinearFactorGraph()
    blocks: dict = {"px": []}
    row = 0
    for i in pp.used:
        im = pp.obs.images[i]
        m = pp.keep[i]
        P, uv = pp.obs.points(i)[m], im.uv[m]
        base = gtsam.noiseModel.Isotropic.Sigma(2 * len(P), sig["px"])
        noise = base if loss is None else gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(1.345), base)
        var = {u: keys[u] for u in unknowns_of(pp.problem)}
        var.update({arm: keys[(arm, i)] for arm in arms_of(pp.problem)})
        g.add(reprojection_factor(pp.problem, var, {}, P, uv, noise,
                                  keys["camera"] if pp.intrinsics == "estimate" else k_fixed,
                                  pp.held if pp.intrinsics == "estimate" else None))
        blocks["px"].append(slice(row, row + 2 * len(P)))
        row += 2 * len(P)
    for arm in arms_of(pp.problem):
        for i in pp.used:
            prior: gtsam.noiseModel.Base = gtsam.noiseModel.Gaussian.Covariance(pp.arm_covs[arm][i])
            if loss is not None:
                prior = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.345), prior)
            g.add(gtsam.PriorFactorPose3(keys[(arm, i)], gtsam.Pose3(pp.arms[arm][i]), prior))
    return g, blocks


def _redundancy(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, blocks: dict) -> dict:
    """Component -> (whitened chi-square, redundancy) at ``values`` (Gaussian graph)."""
    from scipy.linalg import cho_factor, solve_triangular

    A, b = graph.linearize(values).jacobian()
    L, _ = cho_factor(A.T @ A, lower=True)
    W = solve_triangular(L, A.T, lower=True)           # h_i = a_i^T (A^T A)^-1 a_i = |L^-1 a_i|^2
    h = np.einsum("ij,ij->j", W, W)
    out = {}
    for c, sls in blocks.items():
        idx = np.concatenate([np.arange(s.start, s.stop) for s in sls]) if sls else np.zeros(0, int)
        out[c] = (float(np.sum(b[idx] ** 2)), float(np.sum(1.0 - h[idx])))
    return out


def _fit(pp: _PixelProblem, keys: dict, values: gtsam.Values, sig: dict, k_fixed, loss,
         max_iterations: int) -> tuple:
    """Alternate optimization and variance components (each optimization at most
    ``max_iterations``); (values, sig, graph, iterations, the last one hit the limit)."""
    its = 0
    graph = None
    for _ in range(VCE_PASSES):
        graph, blocks = _graph(pp, keys, sig, k_fixed, loss)
        out = optimize(graph, values, max_iterations=max_iterations)
        values, its = out.values, its + out.iterations
        if loss is not None:
            return values, sig, graph, its, out.hit_max_iterations
        red = _redundancy(graph, values, blocks)
        new = {}
        for c, (omega, r) in red.items():
            s2 = sig[c] ** 2 * omega / r if r > 1e-6 else sig[c] ** 2
            new[c] = max(float(np.sqrt(s2)), PIXEL_FLOOR)
        moved = abs(new["px"] - sig["px"]) / max(new["px"], sig["px"])
        sig = new
        if moved < VCE_TOL:
            break
    graph, _ = _graph(pp, keys, sig, k_fixed, None)
    out = optimize(graph, values, max_iterations=max_iterations)
    return out.values, sig, graph, its + out.iterations, out.hit_max_iterations


def _corner_residuals(pp: _PixelProblem, values: gtsam.Values, keys: dict, k_fixed) -> dict:
    """Image index -> (M, 2) residuals (px) of all its corners at ``values``."""
    from axbycz.factors.reprojection import reprojection_error

    k = pp.intrinsics_of(values, keys, k_fixed)
    left, right = CHAINS[pp.problem]
    out = {}
    for i in pp.used:
        pose = {u: values.atPose3(keys[u]) for u in unknowns_of(pp.problem)}
        pose.update({arm: values.atPose3(keys[(arm, i)]) for arm in arms_of(pp.problem)})
        im = pp.obs.images[i]
        e = reprojection_error([pose[n] for n in left], [pose[n] for n in right], k, pp.obs.points(i), im.uv)
        out[i] = e.reshape(-1, 2)
    return out


def _arm_residuals(pp: _PixelProblem, values: gtsam.Values, keys: dict) -> dict:
    """Image index -> the largest squared whitened residual (6 dof) of its arms' priors."""
    out = {}
    for i in pp.used:
        w = 0.0
        for arm in arms_of(pp.problem):
            e = gtsam.Pose3.Logmap(gtsam.Pose3(pp.arms[arm][i]).between(values.atPose3(keys[(arm, i)])))
            w = max(w, float(e @ np.linalg.solve(pp.arm_covs[arm][i], e)))
        out[i] = w
    return out


def arm_covariances(problem: str, options: dict, pose_r: CalibrationResult, n: int, rows: list) -> dict:
    """"A"/"C" -> (n, 6, 6) covariance of each image's reported pose: as given (cov_A / cov_C:
    one 6x6 or one per pose row), else the pose stage's estimate; ARM_FLOOR added to the
    diagonal (a component the data put at zero stays a proper prior)."""
    from axbycz.engine.validation import as_covariances

    est = pose_r.noise.pose_covariances(arms_of(problem))
    floor = np.diag([ARM_FLOOR[0] ** 2] * 3 + [ARM_FLOOR[1] ** 2] * 3)
    out = {}
    for arm in arms_of(problem):
        given = options.get(f"cov_{arm}")
        if given is None or isinstance(given, str):
            S = est.get(arm)
            covs = np.broadcast_to(S if S is not None else np.zeros((6, 6)), (n, 6, 6))
        else:
            G = np.asarray(given, dtype=float)
            S_all = as_covariances(G, len(G), f"cov_{arm}") if G.shape != (6, 6) else None
            covs = np.broadcast_to(G, (n, 6, 6)) if S_all is None else S_all[np.asarray(rows)]
        out[arm] = np.array(covs) + floor
    return out


@dataclass
class PixelFit:
    pp: _PixelProblem
    keys: dict
    values: gtsam.Values
    graph: gtsam.NonlinearFactorGraph
    sigma: float                     # the corners' noise, px
    residuals: dict                  # image index -> (M, 2) px at the estimate
    outlier_images: list
    n_corners: int
    iterations: int
    converged: bool = True           # the final optimization stopped before max_iterations


def pixel_stage(stage: PoseStage, obs: Observations, camera: CameraModel, intrinsics: str, options: dict,
                 rows: list, alpha: float, hold: tuple = (), max_iterations: int = 100) -> PixelFit:
    """The pixel-level ML fit from the pose stage's estimate: a robust start when anything looks
    off, then Gaussian fits leaving out the corners and images flagged, until none changes
    (each optimization at most ``max_iterations``, the options' ``max_iterations``)."""
    problem, used = stage.problem, list(stage.good)
    keys = _keys(problem, len(obs.images))
    values = gtsam.Values()
    for u in unknowns_of(problem):
        values.insert(keys[u], stage.result.estimates[u])
    for arm in arms_of(problem):
        for i in used:
            values.insert(keys[(arm, i)], gtsam.Pose3(stage.arms[arm][i]))
    k_fixed = camera.params
    held = {n: float(k_fixed[INTRINSICS.index(n)]) for n in hold}
    arm_covs = arm_covariances(problem, options, stage.result, len(obs.images), rows)
    pp = _PixelProblem(problem, obs, used, stage.arms, {i: np.ones(len(obs.images[i].ids), bool) for i in used},
                       intrinsics, arm_covs, held)
    if intrinsics == "estimate":
        values.insert(keys["camera"], k_fixed[pp.free])
    sig = {"px": stage.pixel_sigma}
    n_corners = sum(len(obs.images[i].ids) for i in used)
    level = chi2.isf(min(alpha / max(n_corners, 1), 0.5), 2)
    arm_level = chi2.isf(min(alpha / max(len(used), 1), 0.5), 6)
    res = _corner_residuals(pp, values, keys, k_fixed)
    w2 = np.concatenate([np.sum(res[i] ** 2, axis=1) for i in used]) / sig["px"] ** 2
    iterations = 0
    if stage.outliers or np.any(w2 > level * max(1.0, np.median(w2) / chi2.median(2))):
        values, sig, graph, iterations, _ = _fit(pp, keys, values, sig, k_fixed, "huber", max_iterations)
    outlier_images: list = []
    for _ in range(OUTLIER_ROUNDS):
        values, sig, graph, its, hit = _fit(pp, keys, values, sig, k_fixed, None, max_iterations)
        iterations += its
        res = _corner_residuals(pp, values, keys, k_fixed)
        arm_w2 = _arm_residuals(pp, values, keys)
        changed = False
        for i in list(pp.used):
            flag = np.sum(res[i] ** 2, axis=1) / sig["px"] ** 2 > level
            if (~flag).sum() < MIN_CORNERS or flag.sum() > 0.5 * len(flag) or arm_w2[i] > arm_level:
                pp.used.remove(i)
                for arm in arms_of(problem):
                    values.erase(keys[(arm, i)])
                outlier_images.append(i)
                changed = True
            elif not np.array_equal(~flag, pp.keep[i]):
                pp.keep[i] = ~flag
                changed = True
        if not changed:
            break
    if len(pp.used) < 3:
        raise DegenerateDataError(f"{len(pp.used)} images left for the pixel fit: at least 3 are needed")
    return PixelFit(pp, keys, values, graph, sig["px"], res, outlier_images, n_corners, iterations, not hit)
