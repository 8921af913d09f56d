"""The one estimation pipeline of the loop family (AXB=YCZ, AX=XB, AX=YB, AXB=Y): every entry
point (axbycz.calibration, groups, joints, streams, online) builds its problem for
:func:`solve`.

Stages, each a function, the data flowing one way (see :func:`solve`), one module each:

    validated_input (inputs) -> check_excitation (checks) -> initialize_problem (inputs)
      -> screen_plausibility (judgement) -> reweight_and_optimize (fit)
      -> finish (checks: information, convergence) -> degeneracy, plausibility, scale,
         clock-offset and camera-noise tests (checks, judgement) -> estimate_covariance (covariance)
      -> check_misspecified (judgement) -> the result (pipeline)

Several measurement blocks on shared variables (placements, robots or tools; joint readings as
variables) run each block through :func:`solve`, then the joint stage (blocks):
a :class:`JointProblem` (named variables, measurement blocks, priors, the options) and its one
solve, :func:`solve_joint`.

The modules in four groups; a module imports only modules of its own group or earlier ones:

1. foundations, importing no other engine module: ``stats`` (scipy's distributions),
   ``threads`` (BLAS threads in a public call), ``linear`` (closed forms, the seed paper's
   method), ``graph`` (keys, factors, values), ``optimizer`` (GTSAM's LM), ``residuals``,
   ``marginals``, ``shared_errors`` (errors shared between records), ``correspondence``
   (pairing recovered);
2. built on them: ``validation`` (poses and covariances checked), ``metrics`` (errors against
   a truth), ``reml``, ``noise_estimation`` (the residual noise model, its variance
   components), ``observability`` (which directions the data determine), ``bounds`` (Fisher
   information, Cramer-Rao), ``mistakes`` (the plausibility limits, the usual mistakes),
   ``initialization``;
3. options and problems: ``params`` (CalibrationParams, constants), ``constraints`` (holds,
   priors), ``problems`` (SPECS), ``request`` (one calibration as :func:`solve` takes it: the
   problem, the poses, their noise, every option);
4. the stages: ``inputs``, ``fit``, ``covariance``, ``checks``, ``judgement``, ``fit_findings``
   (the findings of the fit in words), ``pipeline`` (:func:`solve`); ``blocks`` (several blocks on shared variables, :func:`solve_joint`) and
   ``groups`` (placements, robots, tools as blocks).

A new problem is a ProblemSpec in problems; a new stage a function in its module, called from
:func:`solve`.

* **Noise.**  Given covariances of the measured poses are propagated to each measurement's
  residual at the current estimate (axbycz.factors.loop).  Poses whose noise is not given
  (all of them by default) get variance components (axbycz.engine.noise_estimation): isotropic
  rotation and translation variances per pose (or per axis for the sensor B), estimated by
  REML with the fit's degrees of freedom removed, pooled where the data cannot separate
  them.  Estimate and noise model alternate until the noise sigmas move by less than
  ``noise_tol``; the estimate returned is always the optimum under the final noise model.
* **Outliers.**  The default ``robust="auto"`` initializes by consensus when gross outliers
  are seen, fits with a Cauchy loss (scale: the current noise model) while any measurement
  is flagged, then leaves the flagged ones out: the estimate and covariance are the Gaussian
  maximum-likelihood fit of the rest.  A measurement is flagged when its squared whitened
  residual exceeds the chi2_6 quantile ``1 - outlier_alpha / N`` (family-wise: on clean data
  the chance of any false flag is about ``outlier_alpha``, whatever N).
* **Convergence** is judged at the end, under the final noise model: the remaining
  Gauss-Newton step must be below ``step_tol_sigma`` posterior standard deviations
  (Mahalanobis length), whatever the optimizer's iteration count.
* **Refusals.**  Too few measurements or degrees of freedom for the noise model, several
  exact solutions, directions not determined beyond the noise (DegenerateDataError); noise
  levels no sensor or arm has, most data outliers (ImplausibleDataError, naming the likely
  mistake).
"""
from __future__ import annotations

from axbycz.engine.params import (COVARIANCES, GROSS_ADEQUACY_P, GROSS_NOISE_FRACTION, METHODS, MIN_NOISE_DOF,
                                  ROBUST_DEFAULT, CalibrationParams, resolve_params)
from axbycz.engine.problems import SPECS, ProblemSpec, scaled_model
from axbycz.engine.request import Request, request
from axbycz.engine.judgement import loop_misfit
from axbycz.engine.pipeline import calibrate_axbycz, calibrate_shifted, solve
from axbycz.engine.blocks import Block, JointProblem, JointSolution, Variable, solve_joint
from axbycz.engine.fit import residual_scale

__all__ = ["solve", "Request", "request", "solve_joint", "JointProblem", "JointSolution", "Variable", "Block", "calibrate_axbycz",
           "calibrate_shifted", "loop_misfit", "SPECS", "ProblemSpec", "scaled_model", "CalibrationParams",
           "resolve_params", "METHODS", "ROBUST_DEFAULT", "COVARIANCES", "MIN_NOISE_DOF", "GROSS_ADEQUACY_P",
           "GROSS_NOISE_FRACTION", "residual_scale"]
