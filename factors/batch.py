"""N measurements of one loop at once: vectorized residuals, Jacobians and a batch factor.

The math is that of :mod:`axbycz.factors.loop` (``e_i = Log(R_i^-1 L_i)``, right
perturbations), evaluated for all N measurements with numpy products of 4x4 poses and 6x6
adjoints instead of one Python call per measurement.  Only ``Logmap`` and its Jacobian
remain per measurement, and they come from GTSAM; every adjoint comes from GTSAM's
``AdjointMap`` (measured poses once per dataset, unknowns once per evaluation).

Jacobians (derivation in axbycz.factors.loop): with ``S_k`` the product of the chain items
after item k and ``D_i = R_i^-1 L_i``,

    de_i/dU = H_log(D_i) [ sum_{k in left, item k = U} Ad(S_k^-1)
                           - Ad(D_i^-1) sum_{k in right, item k = U} Ad(S_k^-1) ],

``Ad(D^-1) = Ad(L^-1) Ad(R)``, each a product of GTSAM adjoints.

:func:`batch_loop_factor` wraps this in one gtsam.CustomFactor of dimension 6N on the
unknowns' keys: the same cost, linearization, Hessian and marginals as N separate
:func:`axbycz.factors.loop.loop_factor` s with Gaussian noise, at a fraction of the Python
overhead.  A robust loss acts per measurement, so robust graphs keep one factor each.
"""
from __future__ import annotations

from typing import Sequence

import gtsam
import numpy as np

from axbycz.factors.loop import LoopModel, loop_residuals
from axbycz.factors.measurements import MeasurementStack, measurement_stack, pose3_list

# MeasurementStack, measurement_stack and pose3_list live in axbycz.factors.measurements (a leaf
# module every layer may import); they stay importable from here
__all__ = ["MeasurementStack", "measurement_stack", "loop_errors", "whitening",
           "batch_loop_factor", "pose3_list"]


def loop_errors(model: LoopModel, unknowns: Sequence, stack: MeasurementStack,
                jacobians: bool = False):
    """Residuals ``Log(R_i^-1 L_i)`` of all N measurements, optionally with their Jacobians
    (axbycz.factors.loop.loop_residuals, the one chain evaluator).

    Returns
    -------
    e : (N, 6) array, rotation (rad) then translation (m), in the loop's end frame.
    J : list of (N, 6, 6) arrays, one per unknown in ``model.unknowns`` order (only if
        ``jacobians``).
    """
    if not jacobians:
        return loop_residuals(model, unknowns, stack)[0]
    e, J = loop_residuals(model, unknowns, stack, wrt=model.unknowns)
    return e, [J[name] for name in model.unknowns]


def whitening(covariances: np.ndarray) -> np.ndarray:
    """(N, 6, 6) square-root informations W_i with ``W_i^T W_i = Sigma_i^-1`` (W = chol^-1).

    Raises ValueError naming the first measurement whose covariance is not positive definite.
    """
    covariances = np.asarray(covariances, dtype=float)
    try:
        return np.linalg.inv(np.linalg.cholesky(covariances))
    except np.linalg.LinAlgError:
        for i, S in enumerate(covariances.reshape(-1, 6, 6)):
            try:
                np.linalg.cholesky(S)
            except np.linalg.LinAlgError:
                raise ValueError(f"measurement {i}: residual covariance is not positive definite") from None
        raise


def batch_loop_factor(model: LoopModel, keys: Sequence[int], stack: MeasurementStack,
                      covariances: np.ndarray, robust=None) -> gtsam.CustomFactor:
    """One GTSAM factor for all N measurements of ``model`` on the caller's ``keys``.

    ``keys``: gtsam keys of Pose3 values in ``model.unknowns`` order; ``covariances``:
    (N, 6, 6) residual covariances (see :func:`axbycz.factors.loop.residual_covariances`).
    The factor's 6N residual is the stack of the whitened residuals ``W_i e_i``; its noise
    model is unit, so its error is ``0.5 sum_i e_i^T Sigma_i^-1 e_i``.

    ``robust``: optionally a GTSAM m-estimator (``gtsam.noiseModel.mEstimator.*``) acting on
    each measurement's whitened norm ``r_i = |W_i e_i|``, as ``gtsam.noiseModel.Robust``
    does per factor: the error is ``sum_i rho(r_i)`` (the estimator's ``loss``) and the
    linearization weights each measurement's rows by ``sqrt(w(r_i))`` (its ``weight``), so
    the cost, the Gauss-Newton steps and the marginals equal those of N robust factors.
    """
    keys = [int(k) for k in keys]
    if len(keys) != len(model.unknowns):
        raise ValueError(f"{model.name}: expected {len(model.unknowns)} keys, got {len(keys)}")
    missing = [m for m in model.measurements if m not in stack.matrices]
    if missing:
        raise ValueError(f"{model.name}: missing measured poses {missing}")
    covariances = np.asarray(covariances, dtype=float)
    if covariances.shape != (stack.n, 6, 6):
        raise ValueError(f"{model.name}: expected ({stack.n}, 6, 6) covariances, got {covariances.shape}")
    W = whitening(covariances)
    noise = gtsam.noiseModel.Unit.Create(6 * stack.n)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs = [values.atPose3(k) for k in keys]
        if jacobians is None:
            e = loop_errors(model, xs, stack)
        else:
            e, J = loop_errors(model, xs, stack, jacobians=True)
        we = (W @ e[..., None])[..., 0]
        scale = None
        if robust is not None:
            r = np.linalg.norm(we, axis=1)
            if jacobians is None:       # 0.5 |scale r|^2 = rho(r)
                rho = np.array([robust.loss(x) for x in r])
                scale = np.where(r > 0, np.sqrt(2.0 * rho) / np.maximum(r, 1e-300), 1.0)
            else:                       # IRLS rows, as gtsam.noiseModel.Robust linearizes
                scale = np.sqrt(np.array([robust.weight(x) for x in r]))
            we = we * scale[:, None]
        if jacobians is not None:
            for j, Jj in enumerate(J):
                WJ = W @ Jj
                if scale is not None:
                    WJ = WJ * scale[:, None, None]
                jacobians[j] = WJ.reshape(-1, 6)
        return we.reshape(-1)

    return gtsam.CustomFactor(noise, keys, error)
