"""The problems of the family: each loop with its least data, initializer, arm poses and own
candidate mistakes (SPECS), and the loop's variants with B known up to scale or poses shifted
in time.

Part of the engine (axbycz.engine: the stages and their order are in its docstring).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from axbycz.factors.axbycz import AXBYCZ
from axbycz.factors.axxb import AXXB
from axbycz.factors.axyb import AXBY, AXYB
from axbycz.factors.loop import LoopModel
from axbycz.engine.initialization import initialize_axbycz, initialize_axxb, initialize_axyb
from axbycz.engine.mistakes import absolute_motion_mistake, unpaired_mistake
from axbycz.result import Initialization
from axbycz.engine.params import DIAGNOSIS_ITERATIONS, SENSOR


@dataclass(frozen=True)
class ProblemSpec:
    """A problem of the family: its loop, least data, initializer, and the arm poses whose
    rotations must span two axes: (pose, frame of its rotation axes, unknowns on its side,
    poses are absolute, i.e. compared with the first)."""

    model: LoopModel
    min_measurements: int
    initialize: Callable[..., Initialization]
    arms: tuple = ()
    mistakes: tuple = ()          # the problem's own candidate mistakes for the diagnosis
    #: the sensor pose B is a target seen in the sensor's frame (its distance is |t_B|), so a
    #: camera's noise shape applies to it (not to AX=XB's relative motions or AX=YB's B)
    sensor_sees_target: bool = False
    #: the unknowns that are offsets from a flange (a sensor's or a tool's: at most
    #: PlausibilityLimits.offset_mm long)
    offsets: tuple = ("X",)


def _robust_init(params, poses) -> dict:
    """Consensus options: the screen's family-wise rate and the largest plausible rotation noise."""
    return dict(seed=params.seed, alpha=params.outlier_alpha,
                max_rot_sigma=params.limits.loop_rotation_sigma(poses, SENSOR),
                max_subsets=params.consensus_subsets)


def _init_axbycz(arrays, guess, params, robust, scale=False, quick=False):
    # quick (the diagnosis' candidate fixes): one multi-start round of short iterations; a
    # fix that is right fits by the closed form, a wrong one would spend the whole budget
    extra = dict(max_iterations=DIAGNOSIS_ITERATIONS, multistart_rounds=1) if quick else {}
    return initialize_axbycz(arrays["A"], arrays["B"], arrays["C"], guess, seeds=params.seeds,
                             robust=robust, scale=scale, **_robust_init(params, "ABC"), **extra)


def _init_axxb(arrays, guess, params, robust, scale=False, quick=False):
    return initialize_axxb(arrays["A"], arrays["B"], guess, robust=robust, scale=scale,
                           **_robust_init(params, "AB"))


def _init_axyb(arrays, guess, params, robust, scale=False, quick=False):
    return initialize_axyb(arrays["A"], arrays["B"], guess, robust=robust, scale=scale,
                           **_robust_init(params, "AB"))


def _init_axby(arrays, guess, params, robust, scale=False, quick=False):
    # A X B = Y is A X = Y B^-1: the closed forms take the inverse (a scale of B's
    # translations scales B^-1's too)
    return initialize_axyb(arrays["A"], np.linalg.inv(arrays["B"]), guess, robust=robust, scale=scale,
                           **_robust_init(params, "AB"))


SPECS = {
    "AXB=YCZ": ProblemSpec(AXBYCZ, 3, _init_axbycz, (("A", "flange1", ("X", "Y"), True),
                                                ("C", "flange2", ("Z", "Y"), True)), (unpaired_mistake(),),
                            sensor_sees_target=True, offsets=("X", "Z")),
    "AX=XB": ProblemSpec(AXXB, 2, _init_axxb, (("A", "flange", ("X",), False),), (absolute_motion_mistake(),)),
    "AX=YB": ProblemSpec(AXYB, 3, _init_axyb, (("A", "flange", ("X", "Y"), True),)),
    "AXB=Y": ProblemSpec(AXBY, 3, _init_axby, (("A", "flange", ("X", "Y"), True),), sensor_sees_target=True),
}


_VARIANTS: dict = {}


def loop_variant(model: LoopModel, scale: bool = False, shifted: tuple = ()) -> LoopModel:
    """The loop with B known up to scale and/or measured poses shifted in time."""
    if not scale and not shifted:
        return model
    key = (model, scale, tuple(shifted))
    if key not in _VARIANTS:
        _VARIANTS[key] = dataclasses.replace(model, scaled=SENSOR if scale else None, shifted=tuple(shifted))
    return _VARIANTS[key]


def scaled_model(model: LoopModel) -> LoopModel:
    """The loop with the sensor pose B known up to scale."""
    return loop_variant(model, True)
