"""The vectorized chain evaluator of a loop (N measurements at once) and the first-order
propagation of the measured poses' noise to the residuals.

One chain evaluator (:func:`loop_residuals`) gives it for N measurements at
once with the Jacobians with respect to right perturbations ``T <- T Exp(xi)`` of any
symbol, variable or measured: with ``S_k`` the product of the chain items after item k and
``D = R^-1 L``, an item contributes

    +H_log(D) t_k              (left chain)      -H_log(D) Ad(D^-1) t_k   (right chain),

``t_k = Ad(S_k^-1)`` for an item T and ``t_k = -Ad(S_k^-1) Ad(T)`` for an item T^-1 (since
``(T Exp(xi))^-1 = T^-1 Exp(-Ad(T) xi)``); a symbol that occurs several times sums its
items.  Every adjoint is GTSAM's ``AdjointMap``; ``Logmap`` and its Jacobian are GTSAM's, batched
over the N measurements (axbycz.factors.lie, tested against GTSAM to 1e-12).

Measurement noise is a right perturbation of each measured pose, ``M <- M Exp(m)``,
``m ~ N(0, Sigma_M)``.  To first order at a closed loop (``D = I``, so ``H_log = I`` and
``Ad(D^-1) = I``) it enters the residual as ``T_M m`` with ``T_M = sum_left t_k -
sum_right t_k`` (:func:`noise_transfers`), hence the residual covariance

    Sigma_e = sum_M T_M Sigma_M T_M^T,

evaluated at reference values of the variables (see :func:`residual_covariances`).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.lie import se3_log
from axbycz.factors.measurements import MeasurementStack, as_pose3, measurement_stack
from axbycz.factors.loop import SCALE, SHIFT, LoopModel, shift_name

__all__ = ["loop_residuals", "noise_transfers", "residual_covariances", "residual_covariance"]


_I6 = np.eye(6)
_I6.setflags(write=False)


def _scaled_translation(M: np.ndarray, s: float, block: bool = False) -> np.ndarray:
    """A pose (N,4,4) with its translation times s, or (``block``) an adjoint (N,6,6) of a
    pose or its inverse with its lower-left block (``[t]x R``, linear in t) times s."""
    M = np.array(M, dtype=float)
    if block:
        M[..., 3:, :3] *= s
    else:
        M[..., :3, 3] *= s
    return M


def _symbol_data(model: LoopModel, unknowns: Sequence, stack: MeasurementStack,
                 scale: float | None = None, shifts: Mapping | None = None) -> tuple:
    """Per symbol: matrix, inverse matrix, Ad(T), Ad(T^-1); variables (4,4)/(6,6), measured
    (N,4,4)/(N,6,6), all from GTSAM (the scaled pose's from its measured ones: its inverse's
    translation and both adjoints' lower-left blocks are linear in the translation)."""
    mats, invs, ads, ads_inv = {}, {}, {}, {}
    for name, T in zip(model.unknowns, unknowns):
        Ti = T.inverse()
        mats[name], invs[name] = T.matrix(), Ti.matrix()
        ads[name], ads_inv[name] = T.AdjointMap(), Ti.AdjointMap()
    for name in model.measurements:
        mats[name], invs[name] = stack.matrices[name], stack.inverses[name]
        ads[name], ads_inv[name] = stack.adjoints[name], stack.inv_adjoints[name]
    if model.scaled is not None:
        if scale is None:
            raise ValueError(f"{model.name}: {model.scaled} is scaled: give the value of {SCALE}")
        m = model.scaled
        mats[m], invs[m] = _scaled_translation(mats[m], scale), _scaled_translation(invs[m], scale)
        ads[m], ads_inv[m] = _scaled_translation(ads[m], scale, True), _scaled_translation(ads_inv[m], scale, True)
    for m in model.shifted:                  # T E_i, E_i = Exp(-d v_i): measured or variable T
        d = float((shifts or {}).get(m, 0.0))
        if d != 0.0:
            E, Ei, adE, adEi = stack.shift_factors(m, d)
            mats[m], invs[m] = mats[m] @ E, Ei @ invs[m]
            ads[m], ads_inv[m] = ads[m] @ adE, adEi @ ads_inv[m]
    return mats, invs, ads, ads_inv


def _chain_terms(chain, ads: Mapping, ads_inv: Mapping, wrt) -> tuple:
    """Sum over the items of ``chain`` of t_k (module docstring) per symbol in ``wrt``, and
    Ad(chain^-1) (the adjoint of the whole chain's inverse; None = identity)."""
    sums: dict = {}
    acc = None                                   # Ad(S^-1) of the items after the current one
    for _, name, inv in reversed(chain):
        if name in wrt:
            term = _I6 if acc is None else acc
            if inv:
                term = -(term @ ads[name])
            sums[name] = term if name not in sums else sums[name] + term
        ad = ads[name] if inv else ads_inv[name]     # Ad(item^-1)
        acc = ad if acc is None else acc @ ad
    return sums, acc


def _chain_product(chain, mats: Mapping, invs: Mapping, inverse: bool = False):
    """Product of the chain's items (or, with ``inverse``, of their inverses in reverse order)."""
    out = None
    items = reversed(chain) if inverse else chain
    for _, name, inv in items:
        m = (mats[name] if inv else invs[name]) if inverse else (invs[name] if inv else mats[name])
        out = m if out is None else out @ m
    return out


def loop_residuals(model: LoopModel, unknowns: Sequence, stack: MeasurementStack,
                   wrt: Sequence[str] | None = None, scale: float | None = None,
                   shifts: Mapping | None = None) -> tuple:
    """Residuals ``Log(R_i^-1 L_i)`` of N measurements and their Jacobians: the one chain
    evaluator of the package.

    Parameters
    ----------
    model : LoopModel
    unknowns : sequence of gtsam.Pose3, in ``model.unknowns`` order
    stack : MeasurementStack of the measured poses (axbycz.factors.measurements)
    wrt : symbols (variables or measured, or :data:`SCALE`) to differentiate by; None: no
        Jacobians
    scale : value of the scale variable (a model with a ``scaled`` pose only)
    shifts : measured pose -> value of its time-shift variable (``shifted`` poses; 0 if absent)

    Returns
    -------
    e : (N, 6) residuals, rotation (rad) then translation (m), in the loop's end frame
    J : dict symbol -> (N, 6, 6) Jacobian w.r.t. a right perturbation of that symbol, and
        SCALE -> (N, 6, 1) w.r.t. the scale (only the names in ``wrt``; empty when ``wrt``
        is None).  ``s -> s + ds`` moves the scaled pose ``M_s = [R, s t]`` by
        ``M_s Exp([0; R^T t ds])``, so ``de/ds = J_M [0; R^T t]``.
    """
    left, right = model.structure
    n = stack.n
    mats, invs, ads, ads_inv = _symbol_data(model, unknowns, stack, scale, shifts)
    L = _chain_product(left, mats, invs)
    Rinv = _chain_product(right, mats, invs, inverse=True)
    D_mats = Rinv @ L
    D_mats = D_mats if D_mats.ndim == 3 else D_mats[None].repeat(n, axis=0)
    if wrt is None:
        return se3_log(D_mats), {}
    e, h_log = se3_log(D_mats, jacobian=True)   # GTSAM's Logmap and its Jacobian, batched (factors.lie)
    wrt = list(wrt)
    want_scale = SCALE in wrt
    if want_scale:
        if model.scaled is None:
            raise ValueError(f"{model.name}: no scaled pose, so no {SCALE} to differentiate by")
        wrt = [w for w in wrt if w != SCALE] + ([model.scaled] if model.scaled not in wrt else [])
    want_shift = [m for m in model.shifted if shift_name(m) in wrt]
    wrt = [w for w in wrt if not w.startswith(SHIFT)] + [m for m in want_shift if m not in wrt]
    targets = set(wrt)
    sum_l, ad_l_inv = _chain_terms(left, ads, ads_inv, targets)
    sum_r, _ = _chain_terms(right, ads, ads_inv, targets)
    J = {}
    m_r = None
    for name in wrt:
        jl = h_log @ sum_l[name] if name in sum_l else None
        jr = None
        if name in sum_r:
            if m_r is None:
                ad_r = _chain_product(right, ads, ads_inv)                                 # Ad(R)
                m_r = h_log @ (ad_r if ad_l_inv is None else ad_l_inv @ ad_r)              # H_log Ad(D^-1)
            jr = m_r @ sum_r[name]
        if jl is None:
            j = np.zeros((n, 6, 6)) if jr is None else -jr
        else:
            j = jl if jr is None else jl - jr
        J[name] = j if j.shape == (n, 6, 6) else np.broadcast_to(j, (n, 6, 6))
    scaled_variable = model.scaled is not None and model.scaled in model.unknowns
    if want_scale and model.scaled is not None:
        M = (unknowns[model.unknowns.index(model.scaled)].matrix()[None] if scaled_variable
             else stack.matrices[model.scaled])
        v = np.einsum("nji,nj->ni", M[:, :3, :3], M[:, :3, 3])        # R^T t (unscaled t)
        J[SCALE] = J[model.scaled][:, :, 3:] @ v[..., None]
    if scaled_variable and model.scaled in J:
        # P Exp(xi) scaled is P_s Exp([w; s rho]) to first order: dP_s/dP = diag(I, s I)
        J[model.scaled] = J[model.scaled] * np.r_[1.0, 1.0, 1.0, scale, scale, scale]
    for m in want_shift:                     # d/dd of M Exp(-d v): the tangent -v, exactly
        J[shift_name(m)] = -(J[m] @ stack.velocities[m][..., None])
    for m in model.shifted:                  # a variable T: (T Exp(xi)) E = T E Exp(Ad(E^-1) xi)
        d = float((shifts or {}).get(m, 0.0))
        if m in model.unknowns and m in J and d != 0.0:
            J[m] = J[m] @ stack.shift_factors(m, d)[3]
    return e, J


def _stack_of(measured: Mapping) -> MeasurementStack:
    """A MeasurementStack of one measurement (name -> gtsam.Pose3 or 4x4)."""
    return measurement_stack({m: [as_pose3(T)] for m, T in measured.items()})


def _forward_adjoints(stack_or_adjoints) -> tuple:
    """(Ad(M), Ad(M^-1)) per measured name from a MeasurementStack or a dict of Ad(M^-1)."""
    if isinstance(stack_or_adjoints, MeasurementStack):
        return stack_or_adjoints.adjoints, stack_or_adjoints.inv_adjoints
    inv = {k: np.asarray(v, dtype=float) for k, v in stack_or_adjoints.items()}
    return _LazyInverse(inv), inv


class _LazyInverse(dict):
    """Ad(M) = Ad(M^-1)^-1 computed only for the names asked (inverted measured items)."""

    def __init__(self, inv: dict):
        super().__init__()
        self._inv = inv

    def __missing__(self, key):
        self[key] = np.linalg.inv(self._inv[key])
        return self[key]


def noise_transfers(model: LoopModel, unknowns: Sequence, measured, scale: float | None = None) -> dict:
    """How each measured pose's noise enters the residual, to first order, for N measurements.

    Returns name -> (N, 6, 6) ``T_M = sum_left t_k - sum_right t_k`` over the items of
    measured pose M (module docstring; ``t_k = Ad(S_k^-1)``, times ``-Ad(M)`` for an item
    ``M^-1``), so that ``e ~ sum_M T_M m_M`` and ``Sigma_e = sum_M T_M Sigma_M T_M^T``.

    Parameters
    ----------
    unknowns : sequence, in ``model.unknowns`` order, of gtsam.Pose3 (one value for all N
        measurements) or of N gtsam.Pose3 (a variable with a value per measurement, e.g. the
        camera poses of a visual-odometry graph, one per frame): reference values
    measured : MeasurementStack, or mapping name -> (N, 6, 6) ``Ad(M_i^-1)``
    scale : value of the scale variable (a model with a ``scaled`` pose: the transfers are
        those of the metric pose ``[R, s t]``)
    """
    fwd, inv = _forward_adjoints(measured)
    n = len(next(iter(inv.values())))
    ads, ads_inv = dict(fwd) if not isinstance(fwd, _LazyInverse) else fwd, dict(inv)
    for name, T in zip(model.unknowns, unknowns):
        ads[name], ads_inv[name] = _variable_adjoints(T, n, name)
    if model.scaled is not None:
        if scale is None:
            raise ValueError(f"{model.name}: {model.scaled} is scaled: give the value of {SCALE}")
        m = model.scaled
        ads[m], ads_inv[m] = _scaled_translation(ads[m], scale, True), _scaled_translation(ads_inv[m], scale, True)
    wrt = set(model.measurements)
    left, right = model.structure
    sum_l, _ = _chain_terms(left, ads, ads_inv, wrt)
    sum_r, _ = _chain_terms(right, ads, ads_inv, wrt)
    out = {}
    for name in model.measurements:
        t = sum_l[name] if name in sum_l else -sum_r[name]
        out[name] = np.broadcast_to(t, (n, 6, 6))
    return out


def _variable_adjoints(T, n: int, name: str) -> tuple:
    """(Ad(T), Ad(T^-1)) of a variable's reference value: (6, 6) for one gtsam.Pose3, (n, 6, 6)
    for a sequence of n of them (GTSAM's AdjointMap)."""
    if isinstance(T, gtsam.Pose3):
        return T.AdjointMap(), T.inverse().AdjointMap()
    poses = list(T)
    if len(poses) != n or not all(isinstance(p, gtsam.Pose3) for p in poses):
        raise ValueError(f"the reference value of {name!r} must be a gtsam.Pose3 or {n} of them (one per measurement)")
    return np.array([p.AdjointMap() for p in poses]), np.array([p.inverse().AdjointMap() for p in poses])


def residual_covariances(model: LoopModel, unknowns: Sequence, measured,
                         covariances: Mapping, scale: float | None = None) -> np.ndarray:
    """First-order residual covariances of N measurements, vectorized:
    ``Sigma_e = sum_M T_M Sigma_M T_M^T`` (see :func:`noise_transfers`).

    ``covariances``: name -> (N, 6, 6) noise of each measured pose (rotation first, right
    perturbation) or None (noise-free); ``measured`` as in :func:`noise_transfers`.
    """
    transfers = noise_transfers(model, unknowns, measured, scale)
    n = len(next(iter(transfers.values())))
    total = np.zeros((n, 6, 6))
    for name, T in transfers.items():
        cov = covariances.get(name)
        if cov is not None:
            total += T @ cov @ np.swapaxes(T, -1, -2)
    return 0.5 * (total + np.swapaxes(total, -1, -2))


def residual_covariance(model: LoopModel, unknowns: Sequence, measured: Mapping,
                        covariances: Mapping) -> np.ndarray:
    """6x6 first-order residual covariance of one measurement (see residual_covariances).

    ``measured`` maps each measured name to its gtsam.Pose3; ``covariances`` maps a measured
    name to its 6x6 covariance (missing or None: noise-free); unknowns at reference values.
    """
    stack = _stack_of({m: measured[m] for m in model.measurements})
    covs = {k: (None if v is None else np.asarray(v, dtype=float)[None]) for k, v in covariances.items()}
    return residual_covariances(model, unknowns, stack, covs)[0]
