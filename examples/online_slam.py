"""Hand-eye calibration inside a visual-odometry graph, online on gtsam.ISAM2.

A robot moves a camera; the robot's flange poses A_i (base -> flange, from kinematics) are
known, the camera's poses P_i (VO world -> camera) are *graph variables* tied together by
noisy visual-odometry steps (BetweenFactorPose3), and the loop ``A X = Y P`` links the two:
X = flange -> camera (hand-eye), Y = base -> VO world.  Each step adds one camera variable,
its odometry factor and its loop factor (axbycz.factors.loop_factor with the camera pose as
a variable) to ISAM2, and prints the 1-sigma of X as it converges.  The VO world is fixed by
a prior on P_0 (a VO trajectory starts at its own origin).

    python examples/online_slam.py [--n 60] [--seed 0]
"""
from __future__ import annotations

import argparse

import gtsam
import numpy as np

from axbycz.factors import Loop, loop_factor
from axbycz.engine.metrics import pose_errors
from axbycz.sim.synthetic import random_pose

LOOP = Loop("A X = Y P")


def main(seed: int = 0, n: int = 60, every: int = 10) -> dict:
    rng = np.random.default_rng(seed)
    X, Y = random_pose(rng), random_pose(rng)
    A = np.stack([random_pose(rng, rot_scale=np.pi / 2) for _ in range(n)])
    P = np.linalg.inv(Y) @ A @ X                                  # true camera poses
    vo_sigma = np.array([2e-3] * 3 + [2e-3] * 3)                  # per VO step (rad, m)
    loop_sigma = np.array([1e-3] * 3 + [1e-3] * 3)                # the kinematics' A (rad, m)
    vo_noise = gtsam.noiseModel.Diagonal.Sigmas(vo_sigma)
    loop_noise = gtsam.noiseModel.Diagonal.Sigmas(loop_sigma)
    kx, ky = gtsam.symbol("x", 0), gtsam.symbol("y", 0)
    kp = [gtsam.symbol("p", i) for i in range(n)]

    params = gtsam.ISAM2Params()
    params.relinearizeSkip = 1                                   # relinearize at every update
    params.setRelinearizeThreshold(1e-3)
    isam = gtsam.ISAM2(params)
    history = []
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    # gauge: the VO world is the first camera pose; X and Y start from identity-free guesses
    graph.add(gtsam.PriorFactorPose3(kp[0], gtsam.Pose3(P[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    values.insert(kx, gtsam.Pose3(X).retract(rng.normal(size=6) * 0.05))
    values.insert(ky, gtsam.Pose3(Y).retract(rng.normal(size=6) * 0.05))
    est_p = gtsam.Pose3(P[0])
    for i in range(n):
        if i > 0:
            step = gtsam.Pose3(np.linalg.inv(P[i - 1]) @ P[i]).retract(rng.normal(size=6) * vo_sigma)
            graph.add(gtsam.BetweenFactorPose3(kp[i - 1], kp[i], step, vo_noise))
            est_p = est_p.compose(step)
        values.insert(kp[i], est_p)
        graph.add(loop_factor(LOOP, {"X": kx, "Y": ky, "P": kp[i]}, {"A": A[i]}, loop_noise))
        if i < 3:           # X is determined only from three poses on: batch them
            continue
        isam.update(graph, values)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if (i + 1) % every == 0 or i == n - 1:
            est = isam.calculateEstimate()
            s = np.sqrt(np.diag(isam.marginalCovariance(kx)))
            rot, trans = pose_errors(est.atPose3(kx), X)
            history.append((i + 1, np.degrees(s[:3]).max(), 1e3 * s[3:].max()))
            print(f"{i + 1:4d} poses: X error {np.degrees(rot):.4f} deg, {1e3 * trans:.3f} mm; "
                  f"1-sigma <= {history[-1][1]:.4f} deg, {history[-1][2]:.3f} mm")
    est = isam.calculateEstimate()
    return {"X": est.atPose3(kx), "Y": est.atPose3(ky), "truth": {"X": X, "Y": Y},
            "sigma_X": np.sqrt(np.diag(isam.marginalCovariance(kx))), "history": history}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    main(seed=a.seed, n=a.n)
