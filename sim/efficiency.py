"""Efficiency of the default call (issue 23): on every problem, the default call (noise
estimated) against the same call given the true covariances, on the same data.

Problems and what their measured pose B is (noise is drawn on the poses *as measured*):

* ``"AXB=YCZ"``: calibrate(A, B, C), B the target in the sensor frame; cells ``"two PUMAs"``
  (random configurations of the default two-PUMA-560 cell) and ``"one arm still"``
  (axbycz.sim.protocols.one_arm_still: trials in which one arm holds a pose).
* ``"AX=YB"``: calibrate_axyb(A, B), B = the sensor's pose in the target (or tracker) frame as a
  tracker reports it; cells ``"random poses"`` (sim.synthetic.random_axyb_problem) and
  ``"eye in hand"`` (an eye-in-hand camera 0.5-1.5 m from the target, its pose inverted).
* ``"AX=XB"``: hand_eye(A, B, pairs="disjoint") from absolute poses (relative motions of
  disjoint pairs), B the target in the camera frame; cells ``"eye in hand"`` and ``"far"``
  (the target 1.5-3 m away, 0.3 m off the axis, tilted up to 20 deg).
* ``"robot-world"``: robot_world(A, B) (what ``hand_eye(A, B)`` does by default), same cells.

Noise structures: ``STRUCTURES`` (arm = A and C, sensor = B; Gaussian, per-axis sigmas in
degrees and millimetres).  A trial depends only on (problem, cell, structure, n, seed).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from axbycz.engine.metrics import nees, tangent_error
from axbycz.sim.noise import isotropic_covariance

__all__ = ["STRUCTURES", "CELLS", "PROBLEMS", "efficiency_trial", "EfficiencySummary", "summarize_efficiency"]

#: name -> (arm rotation deg, arm translation mm, sensor rotation deg, sensor translation mm)
STRUCTURES = {
    "sensor noisier": (0.02, 0.1, 0.05, 0.3),
    "arm noisier": (0.05, 0.5, 0.02, 0.1),
    "translation dominated": (0.01, 0.5, 0.01, 1.0),
}
CELLS = {
    "AXB=YCZ": ("two PUMAs", "one arm still"),
    "AX=YB": ("random poses", "eye in hand"),
    "AX=XB": ("eye in hand", "far"),
    "robot-world": ("eye in hand", "far"),
}
PROBLEMS = tuple(CELLS)
#: Resamples of the data sets for the ratio's standard error.
BOOTSTRAP = 400


def _problem(problem: str, cell: str, n: int, rng: np.random.Generator):
    from axbycz.sim.protocols import eye_in_hand, one_arm_still
    if problem == "AXB=YCZ":
        if cell == "two PUMAs":
            from axbycz.sim.scenario import default_scenario
            from axbycz.sim.synthetic import Problem
            sc = default_scenario()
            d = sc.sample(n, rng)
            return Problem(truth=sc.truth, measurements={"A": d.A, "B": d.B, "C": d.C})
        trials = 2 if n < 30 else 4                # at least two trials per arm from N = 30
        per = -(-n // trials)
        p = one_arm_still(rng, trials=trials, per_trial=per)
        p.measurements = {k: v[:n] for k, v in p.measurements.items()}
        return p
    if problem == "AX=YB" and cell == "random poses":
        from axbycz.sim.synthetic import random_axyb_problem
        return random_axyb_problem(n, rng)
    if cell == "far":
        p = eye_in_hand(rng, n, distance_m=(1.5, 3.0), lateral_m=0.3, tilt_deg=20.0)
    else:
        p = eye_in_hand(rng, n)
    if problem == "AX=YB":                         # the camera's pose in the target frame, as measured
        p.measurements["B"] = np.linalg.inv(p.measurements["B"])
    return p


def _fit(problem: str, m: dict, covs: dict | None):
    from axbycz.calibration import calibrate, calibrate_axyb
    from axbycz.calibration import hand_eye, robot_world
    kw = {} if covs is None else {f"cov_{k}": v for k, v in covs.items()}
    if problem == "AXB=YCZ":
        return calibrate(m["A"], m["B"], m["C"], **kw)
    if problem == "AX=YB":
        return calibrate_axyb(m["A"], m["B"], **kw)
    if problem == "AX=XB":
        return hand_eye(m["A"], m["B"], pairs="disjoint", **kw)
    return robot_world(m["A"], m["B"], **kw)


def efficiency_trial(problem: str, cell: str, structure: str, n: int, seed: int, opencv: bool = False) -> dict:
    """One data set, fitted by the default call and given the true covariances.

    Returns {"default" | "given": {"errors": {unknown: (6,) tangent error (rad, m)}, "nees":
    {unknown: NEES}}}: X, Y (and Z) for the loop problems, X only for AX=XB.  ``opencv``
    (AX=XB and robot-world, extra ``baselines``): also {"opencv": {method: X's (6,) error}}
    of OpenCV's hand-eye methods on the same absolute poses."""
    if cell not in CELLS[problem] or structure not in STRUCTURES:
        raise ValueError(f"unknown cell {cell!r} of {problem!r} or structure {structure!r}")
    ar, at, sr, st = STRUCTURES[structure]
    arm = isotropic_covariance(np.radians(ar), at * 1e-3)
    sensor = isotropic_covariance(np.radians(sr), st * 1e-3)
    rng = np.random.default_rng([23, PROBLEMS.index(problem), CELLS[problem].index(cell),
                                 list(STRUCTURES).index(structure), n, seed])
    p = _problem(problem, cell, n, rng)
    covs = {k: (sensor if k == "B" else arm) for k in p.measurements}
    m = p.noisy(covs, rng)
    out = {}
    unknowns = ("X",) if problem == "AX=XB" else tuple(p.truth)
    for label, given in (("default", None), ("given", covs)):
        r = _fit(problem, m, given)
        out[label] = {"errors": {u: tangent_error(r.estimates[u], p.truth[u]) for u in unknowns},
                      "nees": {u: nees(r.estimates[u], p.truth[u], r.covariance(u)) for u in unknowns}}
    if opencv and problem in ("AX=XB", "robot-world"):
        from axbycz.sim.baselines import HAND_EYE_METHODS, BaselineFailed, opencv_hand_eye
        out["opencv"] = {}
        for k in HAND_EYE_METHODS:
            try:
                out["opencv"][k] = tangent_error(opencv_hand_eye(m["A"], m["B"], k), p.truth["X"])
            except BaselineFailed:                 # Tsai's rotation window: recorded as a failure
                out["opencv"][k] = None
    return out


@dataclass
class EfficiencySummary:
    """Over the trials of one (problem, cell, structure, n): per call ("default", "given") and
    unknown, the RMS rotation (deg) and translation (mm) errors and the mean NEES; ``ratio``:
    per unknown, default / given RMS (rotation, translation), ``ratio_se`` its bootstrap
    standard error over the data sets (the two calls' errors are strongly correlated per set,
    so it is small); ``band``: the 99% interval of the mean NEES of ``trials`` consistent 6-dof
    estimates."""

    trials: int
    rms: dict
    nees: dict
    ratio: dict
    band: tuple
    ratio_se: dict

    @property
    def worst_ratio(self) -> float:
        return max(max(v) for v in self.ratio.values())

    def nees_inside(self, call: str = "default") -> bool:
        return all(self.band[0] <= v <= self.band[1] for v in self.nees[call].values())


def summarize_efficiency(trials: list) -> EfficiencySummary:
    """Summary of ``efficiency_trial`` results of one configuration."""
    from axbycz.engine.stats import chi2_quantile
    k = len(trials)
    unknowns = tuple(trials[0]["default"]["errors"])
    rms: dict = {}
    mean_nees: dict = {}
    for call in ("default", "given"):
        rms[call], mean_nees[call] = {}, {}
        for u in unknowns:
            e = np.array([t[call]["errors"][u] for t in trials])
            rms[call][u] = (float(np.degrees(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1))))),
                            float(1e3 * np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, 1)))))
            mean_nees[call][u] = float(np.mean([t[call]["nees"][u] for t in trials]))
    sq = {call: {u: np.array([[np.sum(t[call]["errors"][u][:3] ** 2), np.sum(t[call]["errors"][u][3:] ** 2)]
                              for t in trials]) for u in unknowns} for call in ("default", "given")}
    ratio = {u: tuple(np.sqrt(sq["default"][u].mean(0) / sq["given"][u].mean(0))) for u in unknowns}
    pick = np.random.default_rng(0).integers(0, k, (BOOTSTRAP, k))        # resampled data sets
    ratio_se = {u: tuple(np.std(np.sqrt(sq["default"][u][pick].mean(1) / sq["given"][u][pick].mean(1)), axis=0))
                for u in unknowns}
    band = (chi2_quantile(0.005, 6 * k) / k, chi2_quantile(0.995, 6 * k) / k)
    return EfficiencySummary(k, rms, mean_nees, ratio, band, ratio_se)
