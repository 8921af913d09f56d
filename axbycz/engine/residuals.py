"""Loop residuals (and their Jacobians) of all measurements at named estimates."""
from __future__ import annotations

from typing import Mapping

import numpy as np

from axbycz.factors.batch import loop_errors
from axbycz.factors.loop import SCALE, LoopModel, shift_name
from axbycz.factors.measurements import MeasurementStack

__all__ = ["residuals_and_jacobians", "residual_vectors"]


def residuals_and_jacobians(model: LoopModel, estimates: Mapping, stack: MeasurementStack) -> tuple:
    """(N, 6) loop residuals and (N, 6, 6U[+1]) Jacobians (unknowns in ``model.unknowns``
    order, then the scale of a scaled loop: ``estimates[SCALE]``, a float)."""
    v, J = loop_errors(model, [estimates[name] for name in model.unknowns], stack, jacobians=True,
                       scale=estimates.get(SCALE), shifts=_shifts(model, estimates))
    return v, np.concatenate(J, axis=2)


def residual_vectors(model: LoopModel, estimates: Mapping, stack: MeasurementStack) -> np.ndarray:
    """(N, 6) loop residuals of all measurements at ``estimates``."""
    return loop_errors(model, [estimates[name] for name in model.unknowns], stack, scale=estimates.get(SCALE),
                       shifts=_shifts(model, estimates))


def _shifts(model: LoopModel, estimates: Mapping) -> dict:
    return {m: float(estimates.get(shift_name(m), 0.0)) for m in model.shifted}
