"""The findings of a fit in words: what the noise, the covariance, the convergence, the units,
the outliers and the pooled components say once the fit is done (:func:`fit_findings`), as
Findings (axbycz.findings: a warning says what to do and is given only when it changes the
answer; a note is information on what the run decided).

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import numpy as np

from axbycz.engine.covariance import CovarianceOutcome, parameter_label, sigma_ratios
from axbycz.engine.fit import Fit
from axbycz.engine.inputs import Input
from axbycz.engine.mistakes import unit_mistakes
from axbycz.engine.params import SANDWICH_MATTERS, SENSOR, WARN_P
from axbycz.engine.stats import chi2_cdf, p_text
from axbycz.findings import Finding, Fix
from axbycz.result import NoiseSummary

__all__ = ["fit_findings", "ESTIMATE_NOISE"]

#: The fix "estimate the noise" (Python: cov_<pose>='estimate'; the CLI: no --noise).
ESTIMATE_NOISE = Fix("noise", "estimate")


def fit_findings(inp: Input, noise: NoiseSummary, converged: bool, fit: Fit, cov: CovarianceOutcome) -> tuple:
    """(warnings, notes) of the fit."""
    ad = cov.adequacy or {}
    # the adequacy test rejects the noise model (its p-value is NaN with too few measurements)
    model_rejected = ad.get("p_value") is not None and ad["p_value"] == ad["p_value"] and ad["p_value"] < WARN_P
    w = given_noise_warnings(noise)
    hac_w, notes, hac_chosen = hac_findings(inp, cov)
    w += hac_w
    if model_rejected and not hac_chosen:
        sw, sn = sandwich_findings(inp, cov, ad["p_value"])
        w, notes = w + sw, notes + sn
    w += redundancy_warnings(fit)
    if inp.method == "mle" and not converged:
        w.append(Finding("the optimization did not converge: raise {fix} or give a guess", kind="warning",
                         code="not-converged", fixes=(Fix("max_iterations", ...),)))
    units = unit_mistakes(inp.arrays, inp.model.measurements, SENSOR)
    if units:
        # a scaled world closes the loop as well: only the arms' reach tells the units
        w.append(Finding("{symptom}: {advice}", kind="warning", code="units", symptom=units[0].symptom,
                         advice=units[0].fix))
    notes += outlier_notes(inp, fit, noise, ad.get("p_value") if model_rejected else None)
    pooled = [c["name"] for c in noise.components if c["pooled"] and c["kind"] == "rotation"]
    if pooled:
        notes.append(f"the data cannot separate the noise of {', '.join(pooled)}: each pooled (its sigma is "
                     f"the root-sum-square of its poses')")
    return w, notes


def redundancy_warnings(fit: Fit) -> list:
    """Fewer residual degrees of freedom than parameters (6 per used measurement less the p
    parameters): one bad measurement then cannot be told from noise (no flag can be raised, the
    residual checks have little power); what more measurements would give."""
    used = int(np.sum(fit.used & ~fit.flags))
    p = fit.jacobians.shape[-1]
    dof = 6 * used - p
    if dof >= p or used == 0:
        return []
    need = int(np.ceil(2 * p / 6))
    return [Finding("{n} measurements leave {dof} residual degrees of freedom for {p} parameters: a mistake in one "
                    "of them cannot be told from noise (no outlier can be flagged, the checks of the residuals have "
                    "little power); capture at least {need} ({more} more), each doubling of them shrinking the "
                    "sigmas by about 1/sqrt(2)", kind="warning", code="few-measurements", n=used, dof=dof, p=p,
                    need=need, more=need - used)]


def given_noise_warnings(noise: NoiseSummary) -> list:
    """Residuals far beyond or far below the given noise (each tail at WARN_P)."""
    if noise.source != "given" or noise.dof <= 0:
        return []
    if noise.p_value < WARN_P:
        return [Finding("residuals are inconsistent with the given noise (chi2/dof = {ratio:.3g}, p = {p:.2g}): "
                        "the covariances are likely too optimistic or the data hold outliers; {fix} or "
                        "check the data", kind="warning", code="given-noise-too-small",
                        fixes=(ESTIMATE_NOISE,), ratio=noise.chi2 / noise.dof, p=noise.p_value)]
    below = chi2_cdf(noise.chi2, noise.dof)
    if below < WARN_P:
        return [Finding("residuals are far smaller than the given noise implies (chi2/dof = {ratio:.3g}, "
                        "P(chi2 below) = {p:.2g}): the covariances are too pessimistic (sigmas about {wide:.2g}x "
                        "too wide); {fix} or check its units", kind="warning", code="given-noise-too-large",
                        fixes=(ESTIMATE_NOISE,), ratio=noise.chi2 / noise.dof, p=below,
                        wide=float(np.sqrt(noise.dof / max(noise.chi2, 1e-300))))]
    return []


def hac_findings(inp: Input, cov: CovarianceOutcome) -> tuple:
    """(warnings, notes, the HAC covariance reported or advised) of residuals correlated in time:
    the HAC covariance counts what the model and the sandwich (samples independent) leave out;
    advised as the sandwich is."""
    chosen = inp.params.covariance
    if cov.hac is None or cov.model is None or cov.serial is None or chosen not in ("auto", "model"):
        return [], [], False
    ratios = sigma_ratios(cov.model, cov.hac)
    k = int(np.argmax(ratios))
    rho = max(cov.serial["rho"], key=abs)
    what = (f"the residuals are correlated in time (lag-1 autocorrelation up to {rho:.2g}, "
            f"{cov.serial['test']} p {p_text(cov.serial['p_value'])}: a drifting trajectory or smooth tracking "
            f"errors)")
    where = parameter_label(inp.names, k)
    if ratios[k] >= SANDWICH_MATTERS and chosen == "auto":
        return [], [Finding("{what}: the covariance reported is the HAC (Newey-West, Bartlett bandwidth "
                            "{bandwidth:.3g} samples), which counts that; it puts the sigma of {where} {ratio:.2g}x "
                            "the model's, which takes the samples as independent ({fix} reports that one)",
                            kind="note", code="hac-reported", fixes=(Fix("covariance", "model"),), what=what,
                            bandwidth=cov.serial["bandwidth"], where=where, ratio=float(ratios[k]))], True
    if ratios[k] >= SANDWICH_MATTERS:
        return [Finding("{what}, so the covariance, which takes the samples as independent, is optimistic: the "
                        "HAC (Newey-West) covariance puts the sigma of {where} {ratio:.2g}x higher; use {fix}",
                        kind="warning", code="hac-advised", fixes=(Fix("covariance", "hac"),), what=what,
                        where=where, ratio=float(ratios[k]))], [], True
    return [], [f"{what}, but the HAC (Newey-West) covariance raises no sigma by {SANDWICH_MATTERS:g}x or more "
                f"(at most {ratios[k]:.2g}x, {where}): the model covariance stands"], False


def sandwich_findings(inp: Input, cov: CovarianceOutcome, p_adequacy: float) -> tuple:
    """(warnings, notes) where the adequacy test rejects the noise model: the sandwich advised
    (or reported, covariance="auto") only where the model is overconfident (a sandwich that is
    smaller is no more trustworthy than the model it would replace: both 0.5-1.8x of a jackknife)."""
    chosen = inp.params.covariance
    if cov.sandwich is None or cov.model is None or chosen not in ("auto", "model"):
        return [], []
    ratios = sigma_ratios(cov.model, cov.sandwich)
    k = int(np.argmax(ratios))
    worst = float(ratios[k])
    where = parameter_label(inp.names, k)
    if chosen == "auto" and worst >= SANDWICH_MATTERS:
        return [], [Finding("the noise model does not describe the residuals (adequacy p {p}): the covariance "
                            "reported is the model's raised to the sandwich (Huber-White) in every direction where "
                            "that is larger, which puts the sigma of {where} {ratio:.2g}x the model's ({fix0} or "
                            "{fix1} reports either alone)", kind="note", code="envelope-reported",
                            fixes=(Fix("covariance", "model"), Fix("covariance", "sandwich")),
                            p=p_text(p_adequacy), where=where, ratio=worst)]
    if worst >= SANDWICH_MATTERS:
        return [Finding("the noise model does not describe the residuals (adequacy p {p}) and the sandwich "
                        "covariance puts the sigma of {where} {ratio:.2g}x higher: use {fix}", kind="warning",
                        code="sandwich-advised", fixes=(Fix("covariance", "sandwich"),), p=p_text(p_adequacy),
                        where=where, ratio=worst)], []
    return [], [f"the adequacy test rejects the noise model's structure (p {p_text(p_adequacy)}), but the sandwich "
                f"covariance raises no sigma by {SANDWICH_MATTERS:g}x or more (at most {worst:.2g}x, {where}): "
                f"the model covariance stands"]


def outlier_notes(inp: Input, fit: Fit, noise: NoiseSummary, p_rejected: float | None) -> list:
    """The measurements flagged as outliers, by record; ``p_rejected``: the adequacy p-value
    where the test rejects the noise model (the flags' false-alarm rate holds where the noise
    model does: PnP noise under the isotropic model flags 2-8% of good records), else None."""
    k = int(fit.flags.sum())
    if not k:
        return []
    left = " and left out of the fit" if not fit.used[fit.flags].any() else ""
    caveat = ("; the noise model does not describe the residuals (adequacy p "
              f"{p_text(p_rejected)}), so some may be good records with more noise than the model's"
              if p_rejected is not None else "")
    idx = np.flatnonzero(fit.flags)
    which = ", ".join(str(int(i)) for i in idx[:12]) + (f" and {k - 12} more" if k > 12 else "")
    return [f"{k} of {inp.n} measurement(s) flagged as outliers{left}: record(s) {which} (0-based; "
            f"{noise.outlier_rule}){caveat}"]
