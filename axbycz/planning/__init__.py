"""Which poses to capture: calibration planning from the Fisher information of the loop.

* ``planner``: :func:`plan_poses`, :func:`next_best`, :func:`poses_needed` (the public calls).
* ``candidates``: candidate captures (the sensor's field of view, range, incidence; reachable
  joint configurations).
* ``design``: each candidate's information and the selection (D-, A- or E-optimal).
* ``joint_refine``: planned captures moved off the candidate pool by a local search in joint space.
"""
