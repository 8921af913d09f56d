"""Shared machinery of the loop-closure factors (AXB=YCZ, AX=XB, AX=YB).

Every problem of the family is a closed loop of poses, ``L_1 L_2 ... = R_1 R_2 ...``,
where each item of either chain is either a *measured* pose or an *unknown* pose.
The residual of one measurement is

    e = Log( R^-1 L ),     L = prod(left chain),  R = prod(right chain),

a 6-vector in GTSAM's Pose3 tangent (rotation first, then translation) of the loop's
end frame.  Its Jacobians with respect to right perturbations of the unknowns
(``T <- T Exp(xi)``) are built by the chain rule from GTSAM's Jacobian out-arguments
of ``compose``, ``between`` and ``Logmap``.

Measurement noise is a right perturbation of each measured pose, ``M <- M Exp(m)``,
``m ~ N(0, Sigma_M)``.  To first order at a closed loop (R^-1 L = I) it enters the
residual as ``+Ad(S^-1) m`` for a pose of the left chain and ``-Ad(S^-1) m`` for one of
the right chain, where ``S`` is the product of the items that follow it in its chain.
Hence the residual covariance

    Sigma_e = sum_k Ad(S_k^-1) Sigma_k Ad(S_k^-1)^T,

evaluated at reference values of the unknowns (see :func:`residual_covariance`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import gtsam
import numpy as np

__all__ = ["LoopModel", "loop_error", "noise_transfers", "residual_covariance", "residual_covariances",
           "loop_factor"]


@dataclass(frozen=True)
class LoopModel:
    """A loop equation ``prod(left) = prod(right)`` over named poses.

    Parameters
    ----------
    name : str
        Human-readable equation, e.g. ``"AXB=YCZ"``.
    unknowns : tuple of str
        Names of the unknown poses, in the order of the factor's keys.
    measurements : tuple of str
        Names of the measured poses, in the order they are passed in.
    left, right : tuple of str
        The two chains, each a sequence of names from ``unknowns`` or ``measurements``.
    """

    name: str
    unknowns: tuple
    measurements: tuple
    left: tuple
    right: tuple
    #: per chain, the items as (unknown index or -1, measured name or None); set on creation
    structure: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self):
        names = set(self.unknowns) | set(self.measurements)
        if set(self.unknowns) & set(self.measurements):
            raise ValueError(f"{self.name}: a name is both unknown and measured")
        for item in self.left + self.right:
            if item not in names:
                raise ValueError(f"{self.name}: chain item {item!r} is neither unknown nor measured")
        for m in self.measurements:
            if (self.left + self.right).count(m) != 1:
                raise ValueError(f"{self.name}: measured pose {m!r} must appear exactly once")
        # per chain, the items as (unknown index or -1, measured name or None): the hot path
        # of loop_error reads this instead of looking names up on every call
        index = {name: j for j, name in enumerate(self.unknowns)}
        structure = tuple(tuple((index[n], None) if n in index else (-1, n) for n in chain)
                          for chain in (self.left, self.right))
        object.__setattr__(self, "structure", structure)


def _chain(items, unknowns: Sequence, measured: Mapping, H: list | None, adjoints: Mapping | None):
    """Product of one chain; with H (one slot per unknown) also its Jacobians.

    ``compose(a, b, H1, H2)`` gives ``H1 = Ad(b^-1)`` and ``H2 = I`` in GTSAM, so only H1
    is needed: the Jacobian of the product w.r.t. an unknown is the product of the H1 of
    every later compose.  For a measured ``b`` that H1 is constant; ``adjoints`` (name ->
    ``Ad(b^-1)``, from GTSAM's AdjointMap) supplies it precomputed.
    """
    j0, m0 = items[0]
    acc = unknowns[j0] if j0 >= 0 else measured[m0]
    tracking = H is not None and j0 >= 0
    if H is not None and tracking:
        H[j0] = _I6
    for j, m in items[1:]:
        item = unknowns[j] if j >= 0 else measured[m]
        if H is not None and tracking:
            if j < 0 and adjoints is not None:
                h1 = adjoints[m]
                acc = acc.compose(item)
            else:
                h1 = np.empty((6, 6), order="F")
                acc = acc.compose(item, h1, None)
            for k, h in enumerate(H):
                if h is not None:
                    H[k] = h1 if h is _I6 else h1 @ h
        else:
            acc = acc.compose(item)
        if H is not None and j >= 0:
            H[j] = _I6 if H[j] is None else H[j] + _I6
            tracking = True
    return acc


_I6 = np.eye(6)
_I6.setflags(write=False)


def loop_error(model: LoopModel, unknowns: Sequence, measured: Mapping, H: list | None = None,
               adjoints: Mapping | None = None):
    """Residual ``Log(R^-1 L)`` of one measurement of ``model``.

    Parameters
    ----------
    model : LoopModel
    unknowns : sequence of gtsam.Pose3
        Values of the unknowns, in ``model.unknowns`` order.
    measured : mapping name -> gtsam.Pose3
        The measured poses of this measurement.
    H : list or None
        If a list, it is filled with one 6x6 Jacobian per unknown (right perturbation).
    adjoints : mapping name -> 6x6, optional
        ``Ad(M^-1)`` of the measured poses, precomputed (a speed-up for repeated calls).

    Returns
    -------
    numpy.ndarray, shape (6,)
        Residual, rotation (rad) first, then translation (m), in the loop's end frame.
    """
    left, right = model.structure
    if H is None:
        return gtsam.Pose3.Logmap(_chain(right, unknowns, measured, None, None).between(
            _chain(left, unknowns, measured, None, None)))
    n = len(model.unknowns)
    HL: list = [None] * n
    HR: list = [None] * n
    L = _chain(left, unknowns, measured, HL, adjoints)
    R = _chain(right, unknowns, measured, HR, adjoints)
    # between(R, L) = R^-1 L: H1 = -Ad(D^-1), H2 = I in GTSAM, so only H1 is requested
    h_r = np.empty((6, 6), order="F")
    D = R.between(L, h_r, None)
    h_log = np.empty((6, 6), order="F")
    e = gtsam.Pose3.Logmap(D, h_log)
    dl = h_log
    dr = h_log @ h_r
    H.clear()
    for hl, hr in zip(HL, HR):
        jl = None if hl is None else (dl if hl is _I6 else dl @ hl)
        jr = None if hr is None else (dr if hr is _I6 else dr @ hr)
        if jl is None:
            H.append(jr if jr is not None else np.zeros((6, 6)))
        else:
            H.append(jl if jr is None else jl + jr)
    return e


def noise_transfers(model: LoopModel, unknowns: Sequence, measured_adjoints: Mapping) -> dict:
    """How each measured pose's noise enters the residual, to first order, for N measurements.

    Returns name -> (N, 6, 6) ``T_k = Ad(S_k^-1)`` with ``S_k`` the product of the chain items
    after measured pose k (``Ad(S^-1) = Ad(s_m^-1) ... Ad(s_{k+1}^-1)`` for ``S = s_{k+1} ...
    s_m``), so that ``e ~ sum_k +-T_k m_k`` and ``Sigma_e = sum_k T_k Sigma_k T_k^T`` (the
    sign, + in the left chain and - in the right, cancels in the covariance).

    Parameters
    ----------
    unknowns : sequence of gtsam.Pose3
        Reference values of the unknowns (``model.unknowns`` order).
    measured_adjoints : mapping name -> (N, 6, 6)
        ``Ad(M_i^-1)`` of each measured pose (e.g. ``measurement_stack(...).inv_adjoints``,
        axbycz.factors.batch).
    """
    index = {name: j for j, name in enumerate(model.unknowns)}
    ad_unknown = [T.inverse().AdjointMap() for T in unknowns]
    n = len(next(iter(measured_adjoints.values())))
    out = {}
    for chain in (model.left, model.right):
        acc = None                                        # Ad(S^-1) of the suffix; None = I
        for name in reversed(chain):
            if name in model.measurements:
                out[name] = np.broadcast_to(np.eye(6), (n, 6, 6)) if acc is None else \
                    np.broadcast_to(acc, (n, 6, 6))
            ad = ad_unknown[index[name]] if name in index else measured_adjoints[name]
            acc = ad if acc is None else acc @ ad
    return out


def residual_covariances(model: LoopModel, unknowns: Sequence, measured_adjoints: Mapping,
                         covariances: Mapping) -> np.ndarray:
    """First-order residual covariances of N measurements, vectorized:
    ``Sigma_e = sum_k T_k Sigma_k T_k^T`` (see :func:`noise_transfers`).

    ``covariances``: name -> (N, 6, 6) noise of each measured pose (rotation first, right
    perturbation) or None (noise-free); other arguments as in :func:`noise_transfers`.
    """
    transfers = noise_transfers(model, unknowns, measured_adjoints)
    n = len(next(iter(measured_adjoints.values())))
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
    ads = {m: measured[m].inverse().AdjointMap()[None] for m in model.measurements}
    covs = {k: (None if v is None else np.asarray(v, dtype=float)[None]) for k, v in covariances.items()}
    return residual_covariances(model, unknowns, ads, covs)[0]


def loop_factor(model: LoopModel, keys: Sequence[int], measured: Mapping,
                noise: gtsam.noiseModel.Base, adjoints: Mapping | None = None) -> gtsam.CustomFactor:
    """A GTSAM factor of one measurement of ``model`` on the caller's ``keys``.

    ``keys`` are gtsam keys of Pose3 values, in ``model.unknowns`` order; ``measured``
    maps each measured name to a gtsam.Pose3; ``noise`` is a 6-dim noise model of the
    residual (e.g. from :func:`residual_covariance`, optionally robust); ``adjoints``
    optionally gives ``Ad(M^-1)`` of the measured poses if the caller has them already.
    """
    keys = [int(k) for k in keys]
    if len(keys) != len(model.unknowns):
        raise ValueError(f"{model.name}: expected {len(model.unknowns)} keys, got {len(keys)}")
    if noise.dim() != 6:
        raise ValueError(f"{model.name}: the noise model must be 6-dimensional, got {noise.dim()}")
    missing = [m for m in model.measurements if m not in measured]
    if missing:
        raise ValueError(f"{model.name}: missing measured poses {missing}")
    meas = {m: _as_pose3(measured[m]) for m in model.measurements}
    if adjoints is None:
        adjoints = {m: T.inverse().AdjointMap() for m, T in meas.items()}

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs = [values.atPose3(k) for k in keys]
        if jacobians is None:
            return loop_error(model, xs, meas)
        H: list = []
        e = loop_error(model, xs, meas, H, adjoints)
        for j, J in enumerate(H):
            jacobians[j] = J
        return e

    return gtsam.CustomFactor(noise, keys, error)


def _as_pose3(T) -> gtsam.Pose3:
    if isinstance(T, gtsam.Pose3):
        return T
    return gtsam.Pose3(np.asarray(T, dtype=float))

