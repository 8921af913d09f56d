"""Does a calibration still hold?  :func:`verify` tests a result (its estimate and covariance)
against new captures.

At the old estimate the new captures' loop residuals are, to first order,
``e = J delta + eps``: ``delta ~ N(0, P)`` the old estimate's own error (P its joint covariance
of the unknowns) and ``eps_i ~ N(0, S_i)`` the new captures' noise (S_i their residual
covariances from the poses' noise: the result's estimated noise, or the one given here).  So
with the calibration still right, ``e ~ N(0, Sigma)``, ``Sigma = blockdiag(S) + J P J^T``, and

    T = e^T Sigma^-1 e ~ chi2_{6n}

(``Sigma^-1`` by Woodbury: ``W - W J P (I + Lambda P)^-1 J^T W``, W = blockdiag(S)^-1,
``Lambda = J^T W J``).  Where the noise is the result's estimate (from nu residual degrees of
freedom), ``T / 6n`` is referred to F(6n, nu) instead (the noise's own uncertainty: a
prediction test, Chow's), where it is given to chi2_6n.  The calibration holds unless the
p-value is below ``alpha``.  Which unknown moved: for each, the generalized least-squares shift
of it alone that the new captures ask for, ``d = -(J_u^T Sigma^-1 J_u)^-1 J_u^T Sigma^-1 e``
(the unknown's new value ``old Exp(d)``: GTSAM's Pose3 tangent, right perturbation, rotation
first), and its likelihood-ratio statistic ``L_u = b^T (J_u^T Sigma^-1 J_u)^-1 b``,
``b = J_u^T Sigma^-1 e`` (chi2_6, or 6 F(6, nu), with the calibration right).  The
unknown of the largest L_u is named; if the rest, ``T - L_u``, still fails the test (over 6n - 6
dof), the others whose own test rejects at ``alpha / U`` are named too (Bonferroni over the U
unknowns).  A few captures do: three give 18 residuals.

The noise of the new captures is the old result's estimated noise unless given (``cov_A``, ...):
a result whose noise was given needs it given again.  Results with a scale or clock offsets are
not verified (their extra parameters are not in the test).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.stats import f as f_dist

from axbycz.engine import SPECS
from axbycz.engine.residuals import residuals_and_jacobians
from axbycz.engine.stats import chi2_sf, p_text
from axbycz.engine.threads import blas_limited
from axbycz.engine.validation import as_covariances, as_pose_array, check_same_length
from axbycz.factors.evaluation import residual_covariances
from axbycz.factors.measurements import measurement_stack
from axbycz.findings import Finding, Fix, refusal
from axbycz.result import NoiseSummary

__all__ = ["Verification", "verify", "drift", "MIN_CAPTURES"]

#: The fewest new captures verify takes.
MIN_CAPTURES = 3


@dataclass(frozen=True)
class Verification:
    """The outcome of :func:`verify`.

    Attributes
    ----------
    holds : the calibration is consistent with the new captures at level ``alpha``
    statistic, dof, p_value : T, 6n and P(chi2_dof > T)
    alpha : the level of the test
    n : new captures used
    moved : one entry per unknown, the likeliest move first: ``unknown``, ``statistic`` and
        ``p_value`` (of the test that it alone moved),
        ``shift`` (6,) the shift the new captures ask for (GTSAM Pose3 tangent, right
        perturbation, rotation rad then translation m), ``rot_deg`` / ``trans_mm`` its sizes and
        ``sigma_rot_deg`` / ``sigma_trans_mm`` their 1-sigma, ``moved`` (named), and for the
        first, ``explains`` (its move alone leaves the rest consistent)
    findings : the verdict as a Finding (a note where it holds, a warning where it does not)
    """

    holds: bool
    statistic: float
    dof: int
    p_value: float
    alpha: float
    n: int
    moved: list = field(default_factory=list)
    findings: list = field(default_factory=list)

    def __str__(self) -> str:
        return str(self.findings[0]) if self.findings else ""


def _noise(result, measured: tuple, given: dict, n: int) -> tuple:
    """(per measured pose the (n, 6, 6) noise of the new captures: given, else the result's
    estimated noise; the residual dof that estimate came from, None where every pose's noise is
    given); ValueError where neither is known."""
    raw = result.noise if hasattr(result, "noise") else (result.data.get("noise") or {})
    if isinstance(raw, NoiseSummary):
        noise = raw
    else:
        known = set(NoiseSummary.__dataclass_fields__)
        noise = NoiseSummary(**{"source": "given", "estimated_pose": None, "sigma_rot_rad": None,
                                "sigma_trans_m": None, "chi2": float("nan"), "dof": 0, "p_value": float("nan"),
                                **{k: v for k, v in raw.items() if k in known}})
    estimated = noise.pose_covariances(measured) if noise.source != "given" else {m: None for m in measured}
    out, from_estimate = {}, False
    for m in measured:
        cov = as_covariances(given.get(m), n, f"cov_{m}")
        own = estimated[m]
        if cov is None and own is not None:
            cov, from_estimate = np.broadcast_to(own, (n, 6, 6)), True
        out[m] = cov
    # a pose the calibration had no estimated noise of: its noise was given there (the result
    # does not keep it), so it must be given here too
    missing = [m for m in measured if out[m] is None]
    if missing and (noise.source != "estimated" or len(missing) == len(measured)):
        raise ValueError(refusal(
            "the result's noise of {poses} was given, not estimated (noise source {source!r}): give the new "
            "captures' {fix}", "noise-needed",
            Fix("noise", None, python=" and ".join(f"cov_{m}" for m in missing) + ", as calibrate takes it",
                cli=" ".join(f"--noise {m}=ROT_DEG,TRANS_MM" for m in missing)),
            poses=", ".join(missing), source=noise.source))
    return out, (max(int(noise.dof), 1) if from_estimate else None)


@blas_limited
def verify(result, A, B, C=None, *, cov_A=None, cov_B=None, cov_C=None, alpha: float = 1e-3) -> Verification:
    """Test ``result`` (a CalibrationResult, or a result file loaded by :func:`axbycz.load_result`)
    against new captures A, B (and C for AXB=YCZ), in the conventions of the calibration that
    made it; ``cov_*``: their noise as calibrate takes it (default: the result's estimated
    noise).  Returns a :class:`Verification` (the module docstring states the test)."""
    problem = result.problem if hasattr(result, "problem") else result.data.get("problem")
    if problem not in SPECS:
        raise ValueError(f"the result's problem {problem!r} is not one verify knows ({', '.join(SPECS)})")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    if problem == "AX=XB":
        raise ValueError("verify tests absolute poses: a result of relative motions (AX=XB, hand_eye with pairs) "
                         "cannot be held against them; calibrate with pairs=None (the robot-world loop) to verify")
    if any("[" in k for k in (result.estimates if hasattr(result, "estimates") else {})):
        raise ValueError("verify tests one set of unknowns: a grouped result (placements, robots, tools) is not "
                         "verified; verify each group's own calibration")
    model = SPECS[problem].model
    given = {"A": A, "B": B, "C": C}
    missing = [m for m in model.measurements if given[m] is None]
    if missing:
        raise ValueError(f"{problem}: verify needs the new captures' {', '.join(missing)} too")
    arrays = {m: as_pose_array(given[m], m) for m in model.measurements}
    n = check_same_length(**arrays)
    if n < MIN_CAPTURES:
        raise ValueError(f"verify needs at least {MIN_CAPTURES} new captures, got {n}")
    data = getattr(result, "data", None)
    extra = (data.get("scale") is not None or data.get("time_offset_s")) if data is not None else \
        (result.scale is not None or bool(result.time_shifts))
    if extra:
        raise ValueError("verify takes results without a scale or clock offsets (their parameters are not in "
                         "the test); calibrate the new captures instead")
    names = model.unknowns
    est = {k: result.estimates[k] for k in names}
    P = np.asarray(result.joint_covariance(), dtype=float)[:6 * len(names), :6 * len(names)]
    stack = measurement_stack(arrays)
    e, J = residuals_and_jacobians(model, est, stack)
    covs, nu = _noise(result, model.measurements, {"A": cov_A, "B": cov_B, "C": cov_C}, n)
    S = residual_covariances(model, [est[k] for k in names], stack, covs) + 1e-24 * np.eye(6)
    statistic, moved = _test(e, J, S, P, names, nu)
    dof = 6 * n
    p = _sf(statistic, dof, nu)
    holds = bool(p >= alpha)
    _name_moved(moved, statistic, dof, nu, alpha, holds)
    return Verification(holds, statistic, dof, p, alpha, n, moved,
                        [_verdict(holds, statistic, dof, p, alpha, n, moved, nu)])


def _sf(statistic: float, dof: int, nu: int | None) -> float:
    """P(chi2_dof > statistic), or with the noise estimated from nu dof P(F(dof, nu) > statistic / dof)."""
    if nu is None:
        return chi2_sf(statistic, dof)
    return float(f_dist.sf(statistic / dof, dof, nu))


def _name_moved(moved: list, T: float, dof: int, nu: int | None, alpha: float, holds: bool) -> None:
    """Mark the unknowns named as moved (the module docstring's rule)."""
    if holds:
        return
    moved.sort(key=lambda m: -m["statistic"])
    moved[0]["moved"] = True
    rest = _sf(max(T - moved[0]["statistic"], 0.0), dof - 6, nu) if dof > 6 else 1.0
    moved[0]["explains"] = bool(rest >= alpha)
    if rest < alpha:
        for m in moved[1:]:
            m["moved"] = bool(m["p_value"] < alpha / len(moved))


def _test(e: np.ndarray, J: np.ndarray, S: np.ndarray, P: np.ndarray, names: tuple, nu: int | None) -> tuple:
    """(T, per-unknown entries) of the module docstring, Sigma^-1 by Woodbury."""
    p = J.shape[-1]
    W = np.linalg.inv(S)
    We = (W @ e[..., None])[..., 0]                       # (n, 6)
    WJ = W @ J                                            # (n, 6, p)
    Lam = np.einsum("nia,nib->ab", J, WJ)
    g = np.einsum("nia,ni->a", J, We)
    M = P @ np.linalg.inv(np.eye(p) + Lam @ P)            # (P^-1 + Lambda)^-1, P may be near singular
    statistic = float(np.sum(e * We) - g @ M @ g)

    def sigma_inv(X: np.ndarray) -> np.ndarray:           # Sigma^-1 applied to X (n, 6, k)
        WX = W @ X
        return WX - WJ @ (M @ np.einsum("nia,nik->ak", J, WX))[None]

    Se = sigma_inv(e[..., None])[..., 0]
    moved = []
    for u, name in enumerate(names):
        Ju = J[:, :, 6 * u:6 * u + 6]
        F = np.einsum("nia,nib->ab", Ju, sigma_inv(Ju))
        b = np.einsum("nia,ni->a", Ju, Se)
        cov = np.linalg.inv(F)
        d = -(cov @ b)                                    # the move: new = old Exp(d), to first order
        lr = float(b @ cov @ b)
        s = np.sqrt(np.maximum(np.diag(cov), 0.0))
        moved.append({"unknown": name, "statistic": lr, "p_value": _sf(lr, 6, nu), "shift": d,
                      "rot_deg": float(np.degrees(np.linalg.norm(d[:3]))), "trans_mm": float(1e3 * np.linalg.norm(d[3:])),
                      "sigma_rot_deg": float(np.degrees(np.linalg.norm(s[:3]))),
                      "sigma_trans_mm": float(1e3 * np.linalg.norm(s[3:])), "moved": False})
    return statistic, moved


def _verdict(holds: bool, T: float, dof: int, p: float, alpha: float, n: int, moved: list,
             nu: int | None) -> Finding:
    test = "chi2" if nu is None else f"F({dof}, {nu}) of T / {dof}: the noise estimated"
    if holds:
        return Finding("the calibration holds on the {n} new captures (T {T:.4g} over {dof} dof, {test}, p {p}, "
                       "level {alpha:g})", kind="note", code="holds", n=n, T=T, dof=dof, test=test, p=p_text(p),
                       alpha=alpha)
    named = [m for m in moved if m["moved"]]
    which = "; ".join(f"{m['unknown']} moved by {m['rot_deg']:.3g} deg / {m['trans_mm']:.3g} mm (1-sigma "
                      f"{m['sigma_rot_deg']:.2g} deg / {m['sigma_trans_mm']:.2g} mm, p {p_text(m['p_value'])})"
                      for m in named)
    which += (" (that move alone explains the new captures)" if named[0].get("explains") else
              " (no one unknown's move explains the new captures: several moved, or their noise is larger "
              "than the calibration's)")
    return Finding("the calibration does not hold on the {n} new captures (T {T:.4g} over {dof} dof, {test}, p {p}, "
                   "level {alpha:g}): {which}; calibrate again on new captures", kind="warning", code="moved",
                   n=n, T=T, dof=dof, test=test, p=p_text(p), alpha=alpha, which=which)


def drift(reference, estimates: dict, covariance, alpha: float = 1e-3) -> tuple:
    """Has a calibration drifted from ``reference`` (a result: estimates and covariances)?
    ``estimates``: unknown -> gtsam.Pose3 of a calibration on other data, ``covariance(name)``
    its 6x6 covariance.  Per unknown u, ``xi = Log(ref_u^-1 est_u)`` (the reference's tangent,
    right perturbation) against ``P_ref + P_est`` (two independent estimates; the transport of
    P_est between the tangents is of second order): ``d^2 = xi' (P_ref + P_est)^-1 xi ~ chi2_6``
    where nothing moved, named at ``alpha / U`` (Bonferroni over the U unknowns).  Returns
    (entries: ``unknown``, ``d2``, ``p_value``, ``rot_deg``, ``trans_mm``, ``drifted``; the
    Finding, a warning naming what drifted, or None)."""
    entries = []
    ref = reference.estimates                        # a result file's: read and checked once
    names = [k for k in ref if k in estimates]
    for name in names:
        xi = gtsam.Pose3.Logmap(ref[name].between(estimates[name]))
        C = np.asarray(reference.covariance(name), dtype=float) + np.asarray(covariance(name), dtype=float)
        d2 = float(xi @ np.linalg.solve(C, xi))
        p = chi2_sf(d2, 6)
        entries.append({"unknown": name, "d2": d2, "p_value": p, "rot_deg": float(np.degrees(np.linalg.norm(xi[:3]))),
                        "trans_mm": float(1e3 * np.linalg.norm(xi[3:])), "drifted": bool(p < alpha / len(names))})
    moved = [e for e in entries if e["drifted"]]
    if not moved:
        return entries, None
    which = "; ".join(f"{e['unknown']} by {e['rot_deg']:.3g} deg / {e['trans_mm']:.3g} mm (p {p_text(e['p_value'])})"
                      for e in moved)
    return entries, Finding("the estimate has left the reference calibration's confidence region: {which} (level "
                            "{alpha:g} over the unknowns); the cell changed since the reference was taken, or the "
                            "new data hold a mistake", kind="warning", code="drift", which=which, alpha=alpha)
