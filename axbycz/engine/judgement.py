"""Plausibility: the screen at the initial estimate, the noise and outlier findings against
the plausible limits, the diagnosis of a likely mistake (candidate fixes compared on a
quick fit, axbycz.engine.mistakes) and the misspecification check after the covariance.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from axbycz.errors import DegenerateDataError, ImplausibleDataError
from axbycz.findings import ANYWAY, Fix, refusal
from axbycz.factors.measurements import measurement_stack
from axbycz.factors.loop import SCALE
from axbycz.engine.residuals import residual_vectors, residuals_and_jacobians
from axbycz.engine.mistakes import component_limit, diagnose, noise_fraction
from axbycz.result import Initialization
from axbycz.engine.stats import chi2_quantile, p_text
from axbycz.engine.params import (DIAGNOSIS_N, DIAGNOSIS_SEEDS, DIAGNOSIS_SUBSETS, EARLY_FACTOR, GROSS_ADEQUACY_P,
                                  GROSS_INFLATION, GROSS_NOISE_FRACTION, GROSS_OUTLIER_FRACTION, SENSOR,
                                  CalibrationParams, resolve_params)
from axbycz.engine.problems import SPECS, ProblemSpec, loop_variant
from axbycz.engine.inputs import Input
from axbycz.engine.fit import Fit, NoiseState
from axbycz.engine.covariance import CovarianceOutcome
from axbycz.engine.checks import check_arms


def _median_misfit(v: np.ndarray) -> tuple:
    """Robust rotation and translation sigmas (rad, m) of loop residuals v (N, 6): the median
    squared norm of each block over chi2_3's median (outliers up to half the data ignored)."""
    med = chi2_quantile(0.5, 3)
    return tuple(math.sqrt(float(np.median(np.sum(v[:, sl] ** 2, axis=1))) / med)
                 for sl in (slice(0, 3), slice(3, 6)))


def _quick_misfit(inp: Input, arrays: dict, robust: bool = True) -> tuple:
    """Robust (median-based) rotation and translation sigma of the loop of ``arrays`` after
    the guess-free linear initialization on at most DIAGNOSIS_N of its measurements (with
    ``robust``, by consensus where gross outliers are seen), and the length of X's translation
    there, m (for diagnose)."""
    n = len(next(iter(arrays.values())))
    pick = np.linspace(0, n - 1, min(n, DIAGNOSIS_N)).round().astype(int)
    sub = {k: v[pick] for k, v in arrays.items()}
    # a diagnosis, not a calibration: fewer multi-start seeds and consensus subsets (a candidate
    # fix that is right fits plainly; the wrong ones would spend the whole budget)
    init = inp.spec.initialize(sub, {}, dataclasses.replace(inp.params, seeds=DIAGNOSIS_SEEDS,
                                                            consensus_subsets=DIAGNOSIS_SUBSETS),
                               robust, inp.scale, quick=True)
    est = {**init.estimates, **({SCALE: init.scale} if inp.scale else {})}
    # the poses as given (a time shift needs velocities the candidate fixes do not carry; the
    # diagnosis compares fixes at zero shift)
    v, _ = residuals_and_jacobians(loop_variant(inp.spec.model, inp.scale), est, measurement_stack(sub))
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
    """What _quick_misfit reads of an Input, for loop_misfit."""

    spec: ProblemSpec
    params: CalibrationParams
    scale: bool = False


def _quick_scale(inp: Input, arrays: dict) -> float:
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


def noise_findings(inp: Input, fit: Fit) -> list:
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


def plainly_plausible(inp: Input, fit: Fit) -> bool:
    """No judgement would look for a mistake in the data at ``fit``: no noise beyond its
    plausible limit (with given noise, as audited), fewer than GROSS_OUTLIER_FRACTION flagged,
    every noise below GROSS_NOISE_FRACTION of its limit (what lets a refusal for degeneracy
    come before the fit: a mistake is named, not taken for poor excitation)."""
    if not inp.params.check_plausibility:
        return True
    audited = _audit(inp, fit) or fit
    flagged = float(np.mean(fit.flags)) if len(fit.flags) else 0.0
    return (not noise_findings(inp, audited) and flagged < GROSS_OUTLIER_FRACTION
            and _noise_fraction(inp, audited) < GROSS_NOISE_FRACTION)


def outlier_findings(inp: Input, fit: Fit) -> list:
    frac = float(np.mean(fit.flags))
    if frac > inp.params.limits.max_outlier_fraction:
        return [f"{100 * frac:.0f}% of the measurements do not fit the loop (outliers)"]
    return []


def _audit(inp: Input, fit: Fit) -> Fit | None:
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
    noise = NoiseState(audit_inp)
    comps = list(noise.model.components)
    inl = np.ones(inp.n, dtype=bool)
    theta = noise.start(fit.estimates, fit.vectors, inl)
    ne = noise.estimate(fit.estimates, fit.vectors, fit.jacobians, comps, theta, inl)
    return dataclasses.replace(fit, components=ne.components, theta=ne.theta, theta_cov=ne.theta_cov,
                               flags=np.zeros(inp.n, dtype=bool))


def check_plausible(inp: Input, fit: Fit, findings_of) -> None:
    """Raise ImplausibleDataError, naming the likely mistake, if ``findings_of(inp, fit)``
    (with given noise only: of the audited fit) finds anything."""
    if not inp.params.check_plausibility:
        return
    audited = _audit(inp, fit) if findings_of is noise_findings else None
    findings = findings_of(inp, audited or fit)
    if findings:
        _refuse_implausible(inp, findings)


def _refuse_implausible(inp: Input, findings: list, base_misfit=None) -> None:
    """Raise ImplausibleDataError for ``findings``, naming the likely mistake (or
    DegenerateDataError when the arms barely rotate: then no fit can succeed).  With the
    estimates held (method="fixed") it is they that do not fit: no mistake in the data is
    looked for."""
    if inp.method == "fixed":
        raise ImplausibleDataError(refusal(
            "{model}: the data do not fit the held estimates with plausible noise ({what}). The calibration does "
            "not hold for these data, or they hold a mistake: calibrate them ({fix0}) to tell which. To evaluate "
            "anyway pass {fix1}.", "held-estimates-misfit", Fix("method", "mle"), ANYWAY, model=inp.model.name,
            what="; ".join(findings)), findings=findings)
    # a fit of motions that do not rotate about two axes beyond the largest plausible arm noise
    # fails too: that is degeneracy, not a mistake in the data
    check_arms(inp, math.radians(inp.params.limits.arm_rot_deg), "largest plausible arm noise")
    raise _implausible(inp, findings, *_diagnosis(inp, base_misfit))


def _diagnosis(inp: Input, base_misfit=None) -> tuple:
    """(the likely mistake or None, its fit factor): axbycz.engine.mistakes.diagnose on the data."""
    scale_of = None if inp.scale else functools.partial(_quick_scale, inp)
    return diagnose(inp.arrays, functools.partial(_quick_misfit, inp), inp.params.limits, SENSOR,
                    scale_of, base_misfit=base_misfit, extra=inp.spec.mistakes,
                    plain=functools.partial(_quick_misfit, inp, robust=False))


def mistake_before_degeneracy(inp: Input, exc: DegenerateDataError) -> None:
    """Raise, for data the determinacy test or the profile check refuses (``exc``), the mistake
    whose fix makes the loop fit plainly better (the diagnosis of implausible data) if there is
    one, as an ImplausibleDataError naming it: a mistake, not poor excitation, is then what to
    fix.  Else ``exc`` stands."""
    if not inp.params.check_plausibility or inp.method != "mle":
        raise exc
    mistake, factor = _diagnosis(inp)
    if mistake is None:
        raise exc
    groups = len({d["group"] for d in exc.directions})
    raise _implausible(inp, [f"as given, the data leave {groups} direction(s) undetermined"], mistake, factor) from exc


def _implausible(inp: Input, findings: list, mistake, factor: float) -> ImplausibleDataError:
    """The ImplausibleDataError of ``findings``, naming ``mistake`` and its fix (or, None, what
    to check)."""
    what = "; ".join(findings)
    if mistake is not None:
        symptom = mistake.symptom[0].upper() + mistake.symptom[1:]
        cause = refusal("{symptom}: the loop fits {factor:.3g}x better with it undone; {advice}", "mistake",
                        symptom=symptom, factor=factor, advice=mistake.fix)
    else:
        cause = refusal("No rigid loop fits the data: check that the rows of {poses} belong together (same order, "
                        "same instants) and that each pose is in the documented frames", "no-loop",
                        poses=", ".join(inp.model.measurements))
    return ImplausibleDataError(
        refusal("{model}: implausible data ({what}). {cause}. To calibrate anyway pass {fix}.", "implausible",
                ANYWAY, model=inp.model.name, what=what, cause=cause),
        cause=None if mistake is None else mistake.key, factor=None if mistake is None else factor,
        findings=findings)


def _noise_fraction(inp: Input, fit: Fit) -> float:
    """The largest estimated noise component as a fraction of its plausible limit (0 if none)."""
    return noise_fraction(((c.poses, c.kind, math.sqrt(max(t, 0.0))) for c, t in zip(fit.components, fit.theta)),
                          inp.params.limits, SENSOR)


def check_misspecified(inp: Input, fit: Fit, cov: "CovarianceOutcome") -> None:
    """Data the noise model cannot describe at all (the adequacy test beyond GROSS_ADEQUACY_P)
    with the sandwich sigmas GROSS_INFLATION times the model's somewhere, or a noise estimate at
    GROSS_NOISE_FRACTION of its limit, or GROSS_OUTLIER_FRACTION of the measurements flagged,
    may hold a gross mistake that still fits within the noise limits (small motions, e.g. one
    arm still while the other moves a few degrees: an inverted pose then misfits by little; A
    and B exchanged in AXB=YCZ streams; a misread pose that half the records fit around): the
    diagnosis runs, and only a fix that fits FIT_FACTOR times better and plausibly refuses the
    data; without one the result stands with its warnings (genuine data whose noise is merely
    not isotropic: no fix fits better)."""
    if not inp.params.check_plausibility:
        return
    p = cov.adequacy["p_value"] if cov.adequacy else None
    flagged = float(np.mean(fit.flags)) if len(fit.flags) else 0.0
    inflated = cov.inflation_worst is not None and cov.inflation_worst >= GROSS_INFLATION
    rejected = p is not None and p < GROSS_ADEQUACY_P
    if flagged >= GROSS_OUTLIER_FRACTION:
        finding = (f"{int(np.sum(fit.flags))} of {len(fit.flags)} measurements ({flagged:.0%}) do not fit the "
                   f"others (flagged as outliers; data without a mistake flag a few percent)")
    elif rejected and (inflated or _noise_fraction(inp, fit) >= GROSS_NOISE_FRACTION):
        finding = (f"the noise model does not describe the residuals at all (adequacy p {p_text(float(p or 0.0))}, "
                   + (f"the sandwich sigma up to {cov.inflation_worst:.3g}x the model's)" if inflated else
                      f"a noise estimate at {_noise_fraction(inp, fit):.0%} of its plausible limit)"))
    else:
        return
    # a sensor scale has its own score test and policy (check_scale): not a refusal here
    mistake, factor = diagnose(inp.arrays, functools.partial(_quick_misfit, inp), inp.params.limits, SENSOR,
                               None, extra=inp.spec.mistakes, plain=functools.partial(_quick_misfit, inp, robust=False))
    if mistake is None:
        return
    raise _implausible(inp, [finding], mistake, factor)


def screen_plausibility(inp: Input, init: Initialization) -> None:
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
    v = residual_vectors(loop_variant(inp.spec.model, inp.scale), est, inp.stack)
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


def offset_warnings(inp: Input, fit: Fit) -> list:
    """A warning per offset unknown (a sensor's or a tool's from its flange: ProblemSpec.offsets)
    whose estimated translation is longer than ``limits.offset_mm``: no arm's tool is, so the
    data more likely hold a mistake that the loop fits as well (columns exchanged, a pose
    inverted, frames of another convention), which the estimate's magnitude alone shows."""
    limit = 1e-3 * inp.params.limits.offset_mm
    out = []
    for name in inp.spec.offsets:
        if name not in fit.estimates:
            continue
        length = float(np.linalg.norm(np.asarray(fit.estimates[name].translation())))
        if length > limit:
            out.append(f"{name}'s translation is {1e3 * length:.0f} mm, longer than any sensor's or tool's offset "
                       f"from its flange ({1e3 * limit:.0f} mm, limits.offset_mm): check the data for a mistake "
                       f"the loop fits as well (the pose columns exchanged, a pose inverted, another frame "
                       f"convention); if the offset is real, raise limits.offset_mm")
    return out
