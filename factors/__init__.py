"""GTSAM factors of the AXB=YCZ family and first-order noise propagation to their residuals."""
from axbycz.factors.axbycz import AXBYCZ, axbycz_covariance, axbycz_error, axbycz_factor
from axbycz.factors.axxb import AXXB, axxb_covariance, axxb_error, axxb_factor
from axbycz.factors.axyb import AXYB, axyb_covariance, axyb_error, axyb_factor
from axbycz.factors.batch import (batch_loop_factor, batch_loop_factors, loop_errors, propagated_noise_models,
                                  whitened_batch_factor)
from axbycz.factors.measurements import MeasurementStack, measurement_stack
from axbycz.factors.loop import Loop, LoopModel, parameter_names
from axbycz.factors.evaluation import loop_residuals, noise_transfers, residual_covariance, residual_covariances
from axbycz.factors.per_frame import loop_error, loop_factor, measurement_chain
from axbycz.factors.noise import residual_noise_model, robust_threshold

__all__ = [
    "AXBYCZ", "AXXB", "AXYB", "Loop", "LoopModel", "loop_residuals", "noise_transfers", "parameter_names",
    "measurement_chain",
    "axbycz_error", "axbycz_covariance", "axbycz_factor",
    "axxb_error", "axxb_covariance", "axxb_factor",
    "axyb_error", "axyb_covariance", "axyb_factor",
    "loop_error", "loop_factor", "residual_covariance", "residual_covariances",
    "residual_noise_model", "robust_threshold",
    "MeasurementStack", "measurement_stack", "loop_errors", "batch_loop_factor", "batch_loop_factors",
    "propagated_noise_models", "whitened_batch_factor",
]
from axbycz.factors.kinematic import kinematic_loop_factor, with_kinematic_poses  # noqa: E402
from axbycz.factors.serialize import FactorDescription, build, describe, load_graph, rekey, save_graph  # noqa: E402

__all__ += ["kinematic_loop_factor", "with_kinematic_poses", "FactorDescription", "describe", "build", "rekey", "save_graph",
            "load_graph"]
from axbycz.factors.reprojection import (CHAINS, INTRINSICS, project, reprojection_error,  # noqa: E402
                                         reprojection_factor)

__all__ += ["CHAINS", "INTRINSICS", "project", "reprojection_error", "reprojection_factor"]
