"""The covariance stage: the model covariance from the information at the optimum, the
sandwich and the estimated-noise correction, the errors shared by repeated readings, the
adequacy test of the residuals (CovarianceOutcome).

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from axbycz.factors.batch import whitening
from axbycz.factors.loop import SCALE
from axbycz.factors.noise import m_estimator
from axbycz.engine.marginals import joint_marginal_covariance
from axbycz.engine.shared_errors import correlated_error_information, repeated_readings, shared_error_information
from axbycz.engine.stats import chi2_sf
from axbycz.engine.params import ADEQUACY_MIN_N, LEVERAGE_FLOOR, SANDWICH_MATTERS, WARN_P
from axbycz.engine.inputs import Input
from axbycz.engine.fit import Fit, NoiseState


def robust_weights(inp: Input, fit: Fit) -> np.ndarray:
    """Weights of the used measurements in the final graph (1 for a Gaussian loss)."""
    used = np.flatnonzero(fit.used)
    if fit.loss is None:
        return np.ones(len(used))
    est = m_estimator(fit.loss, inp.params.robust_threshold)
    r = np.sqrt(fit.whitened()[used])
    return np.array([est.weight(x) for x in r])


def _standardized(inp: Input, fit: Fit, Lam: np.ndarray) -> tuple:
    """Leverage-corrected whitened residuals of the used measurements: u_i = (I - H_ii)^-1/2 W_i e_i
    (~ N(0, I6) under the model), the HC3 form (I - H_ii)^-1 W_i e_i, and the whitened
    Jacobians; H_ii = W_i J_i Lam^-1 J_i^T W_i^T."""
    used = np.flatnonzero(fit.used)
    w = robust_weights(inp, fit)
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


def _estimated_noise_correction(inp: Input, fit: Fit, noise_V: np.ndarray, Phi: np.ndarray) -> np.ndarray:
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
class CovarianceOutcome:
    """What the covariance stage found: the kind reported, both covariances, the adequacy test."""

    kind: str | None = None
    model: np.ndarray | None = None
    adequacy: dict | None = None
    sandwich: np.ndarray | None = None
    inflation: float | None = None
    inflation_worst: float | None = None
    note: str | None = None          # measured poses whose error is shared (an arm held still)
    #: records in time order (streams, or covariance="hac"): the lag-1 autocorrelation test of
    #: the standardized residuals, and the HAC (Newey-West) covariance with its bandwidth
    serial: dict | None = None
    hac: np.ndarray | None = None


def _shared_errors(inp: Input, fit: Fit, bread: np.ndarray) -> tuple:
    """(p, p) covariance the independent noise model leaves out where measurements share an
    error (axbycz.engine.shared_errors): a measured pose's reading repeats (an arm held still), or the
    poses' errors go through parameters shared by all records (``inp.correlated``: an arm's
    kinematic errors); and a note saying which and how much it raises the sigmas (None when
    nothing is shared)."""
    used = np.flatnonzero(fit.used)
    p = bread.shape[0]
    middle = np.zeros((p, p))
    held, through = [], []
    W = T = noise = None
    for pose in inp.model.measurements:
        labels = repeated_readings(inp.arrays[pose])[used]
        counts = np.bincount(labels[labels >= 0])
        labels = np.where((labels >= 0) & (counts[np.maximum(labels, 0)] >= 2), labels, -1) if counts.size else labels
        reps = labels[labels >= 0]              # records of the fit whose reading another of them repeats
        if not reps.size and pose not in inp.correlated:
            continue
        if W is None:
            W = np.linalg.inv(fit.covs[used]) * robust_weights(inp, fit)[:, None, None]
            noise = NoiseState(inp).model
            T = noise.transfers(fit.estimates)
        assert T is not None and noise is not None
        if pose in inp.correlated:
            K, Sigma, KSK = inp.correlated[pose]
            middle += correlated_error_information(fit.jacobians[used], W, T[pose][used], K[used], Sigma)
            through.append(pose)
        if reps.size:
            D = noise.pose_covariances(pose, fit.components, fit.theta)[used]
            if pose in inp.correlated:          # that part is counted through the parameters
                D = D - inp.correlated[pose][2][used]
            middle += shared_error_information(fit.jacobians[used], W, T[pose][used], D, labels)
            held.append(f"{pose} ({len(np.unique(reps))} reading(s) repeated by {len(reps)} records)")
    if not held and not through:
        return np.zeros((p, p)), None
    shared = bread @ middle @ bread
    shared = 0.5 * (shared + shared.T)
    ratio = np.sqrt(np.clip(np.diag(bread + shared), 0, None) / np.maximum(np.diag(bread), 1e-300))
    k = int(np.argmax(ratio))
    what = []
    if held:
        what.append(f"readings repeated exactly (an arm held still): {', '.join(held)}; a repeated reading's "
                    f"error is one error shared by its records")
    if through:
        what.append(f"the errors of {', '.join(through)} go through parameters shared by all records (the "
                    f"arms' kinematic errors)")
    note = (f"{'; '.join(what)}; the covariance counts them so (sigma of "
            f"{parameter_label(inp.names, k)} {ratio[k]:.2g}x that of independent errors)")
    return shared, note


def estimate_covariance(inp: Input, fit: Fit, lin, Lam: np.ndarray, keys: dict) -> tuple:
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
    out = CovarianceOutcome(inp.params.covariance, model_cov, adequacy, note=out_note)
    # per-measurement scores with the HC3 leverage correction (the small-sample form that
    # stays closest to honest with few measurements per parameter)
    scores = np.einsum("nip,ni->np", WJ, u3)
    kind = inp.params.covariance
    if inp.ordered or kind == "hac":
        out.serial = serial_correlation(u)
        if kind == "hac" or (out.serial["p_value"] == out.serial["p_value"] and out.serial["p_value"] < WARN_P):
            meat, out.serial["bandwidth"] = hac_meat(scores)
            hac = bread @ meat @ bread
            out.hac = 0.5 * (hac + hac.T) + shared
            # "auto": the HAC where it changes the answer (a sigma SANDWICH_MATTERS x the model's)
            if kind == "hac" or (kind == "auto" and np.max(sigma_ratios(model_cov, out.hac)) >= SANDWICH_MATTERS):
                out.kind = "hac"
                return out.hac, out
    out.kind = "model" if kind == "auto" else kind
    rejected = adequacy["p_value"] is not None and adequacy["p_value"] < WARN_P
    if kind != "sandwich" and not rejected:
        return model_cov, out
    sandwich = bread @ (scores.T @ scores) @ bread + shared
    sandwich = 0.5 * (sandwich + sandwich.T)
    L = np.linalg.cholesky(model_cov)
    ratios, U = np.linalg.eigh(np.linalg.solve(L, np.linalg.solve(L, sandwich).T))
    # the mean over directions is the stable summary; the worst direction's ratio is biased
    # upward with few measurements (the largest eigenvalue of a noisy estimate)
    out.sandwich, out.inflation, out.inflation_worst = sandwich, float(np.mean(ratios)), float(ratios[-1])
    # "auto": where the adequacy test rejects the noise model and the sandwich changes the answer
    # (raises a sigma SANDWICH_MATTERS x the model's), the model raised to the sandwich in every
    # direction where that is larger: a smaller sandwich is no more trustworthy than the model
    # (both 0.5-1.8x a jackknife on real sets), so no direction is narrowed
    if kind == "auto" and rejected and np.max(sigma_ratios(model_cov, sandwich)) >= SANDWICH_MATTERS:
        LU = L @ U
        out.kind = "model+sandwich"
        envelope = (LU * np.maximum(ratios, 1.0)) @ LU.T
        return 0.5 * (envelope + envelope.T), out
    return (sandwich if kind == "sandwich" else model_cov), out


def sigma_ratios(model: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Another covariance's marginal sigma over the model's, per parameter."""
    return np.sqrt(np.clip(np.diag(other), 0.0, None) / np.maximum(np.diag(model), 1e-300))


def serial_correlation(u: np.ndarray) -> dict:
    """Are the residuals of records in time order independent?  The lag-1 autocorrelation
    rho_k of each standardized residual component (u: (N, 6), ~ N(0, I6) under the model) and
    the Box-Pierce statistic ``N sum_k rho_k^2`` (chi2_6 where the samples are independent);
    drift or smooth tracking errors (a visual-inertial trajectory, an interpolated stream) make
    neighbouring residuals alike."""
    n = len(u)
    if n < ADEQUACY_MIN_N:
        return {"test": "lag-1 autocorrelation (Box-Pierce)", "statistic": float("nan"), "dof": 6,
                "p_value": float("nan"), "rho": [float("nan")] * 6}
    rho = np.sum(u[1:] * u[:-1], axis=0) / np.maximum(np.sum(u * u, axis=0), 1e-300)
    stat = float(n * np.sum(rho ** 2))
    return {"test": "lag-1 autocorrelation (Box-Pierce)", "statistic": stat, "dof": 6, "p_value": chi2_sf(stat, 6),
            "rho": [float(r) for r in rho]}


def hac_meat(scores: np.ndarray) -> tuple:
    """(meat, bandwidth): the Newey-West (Bartlett kernel) long-run covariance of the records'
    scores (N, p) in time order, ``sum_|l|<=L (1 - |l| / (L + 1)) sum_i s_i s_{i+l}^T``, with
    Andrews' (1991) AR(1) plug-in bandwidth ``L = 1.1447 (alpha N)^(1/3)``, ``alpha = sum_a
    4 rho_a^2 s_a^4 / ((1 - rho_a)^6 (1 + rho_a)^2) / sum_a s_a^4 / (1 - rho_a)^4`` (each score
    component an AR(1) with coefficient rho_a and innovation variance s_a^2; rho_a at most
    0.97, Andrews' truncation), at most N - 1.  The lags' cross sums by FFT."""
    n, p = scores.shape
    x0, x1 = scores[:-1], scores[1:]
    rho = np.clip(np.sum(x0 * x1, axis=0) / np.maximum(np.sum(x0 * x0, axis=0), 1e-300), -0.97, 0.97)
    s2 = np.mean((x1 - rho * x0) ** 2, axis=0)
    num = np.sum(4 * rho ** 2 * s2 ** 2 / ((1 - rho) ** 6 * (1 + rho) ** 2))
    den = np.sum(s2 ** 2 / (1 - rho) ** 4)
    alpha = num / den if den > 0 else 0.0
    L = float(min(1.1447 * (alpha * n) ** (1 / 3), n - 1))
    m = int(np.floor(L))
    size = 1 << int(np.ceil(np.log2(2 * n)))
    F = np.fft.rfft(scores, size, axis=0)
    # G_l[a, b] = sum_i s_{i+l, a} s_{i, b}, lags 0..m
    G = np.fft.irfft(F[:, :, None] * np.conj(F[:, None, :]), size, axis=0)[:m + 1]
    w = 1.0 - np.arange(m + 1) / (L + 1.0)
    meat = w[0] * G[0] + np.einsum("l,lab->ab", w[1:], G[1:] + np.swapaxes(G[1:], 1, 2))
    return 0.5 * (meat + meat.T), L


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



def parameter_label(names, k: int) -> str:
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
