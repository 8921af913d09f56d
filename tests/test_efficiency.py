"""Issue 23: the default call (noise estimated where it is measured) is as accurate as the
same call given the true covariances, and honest, on every problem (axbycz.sim.efficiency;
the full grid, two cells x three structures x N = 15, 30, 100, is benchmarks/bench_efficiency.py)."""
import numpy as np
import pytest

from axbycz.calibration import hand_eye
from axbycz.sim.efficiency import CELLS, efficiency_trial, summarize_efficiency
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.protocols import eye_in_hand

SETS = 30


@pytest.mark.slow
@pytest.mark.parametrize("problem,cell", [(p, c) for p, cells in CELLS.items() for c in cells])
def test_default_call_is_at_the_bound(problem, cell):
    """30 sets of 30 poses, the sensor noisier (where an isotropic component on a derived pose
    was worst): default / given RMS <= 1.1 for every unknown (measured 0.99-1.06 on 60 sets;
    the two calls' errors are nearly the same per set, so the ratio's spread is a few percent)
    and the mean NEES of every unknown inside the 99% interval of 30 consistent estimates
    (its false-alarm rate per unknown 1%)."""
    s = summarize_efficiency([efficiency_trial(problem, cell, "sensor noisier", 30, k) for k in range(SETS)])
    assert s.worst_ratio <= 1.1, s.ratio
    assert s.nees_inside("default"), (s.nees, s.band)


def test_hand_eye_pairs_estimate_the_noise_on_the_absolute_poses():
    """hand_eye(pairs=...) with the noise estimated: the components are the robot-world loop's on
    A and B as measured (never on the motions), propagated exactly; the fit then equals the call
    given those covariances, and a covariance given for one pose is kept while the other's
    "estimate" is estimated."""
    rng = np.random.default_rng(5)
    p = eye_in_hand(rng, 24)
    cA, cB = isotropic_covariance(np.radians(0.02), 1e-4), isotropic_covariance(np.radians(0.05), 3e-4)
    A, B = gaussian_noise(p.measurements["A"], cA, rng), gaussian_noise(p.measurements["B"], cB, rng)
    r = hand_eye(A, B, pairs="disjoint")
    assert r.noise.source == "estimated" and r.noise.estimated_pose == "A,B"
    assert any("estimated on the absolute poses" in note for note in r.notes)
    est = r.noise.pose_covariances(("A", "B"))
    same = hand_eye(A, B, pairs="disjoint", cov_A=est["A"], cov_B=est["B"])
    assert np.allclose(r.X.matrix(), same.X.matrix(), atol=1e-12) and np.allclose(r.covariance("X"), same.covariance("X"))
    half = hand_eye(A, B, pairs="disjoint", cov_A=cA, cov_B="estimate")
    assert half.noise.estimated_pose == "B"
    sb = half.noise.sigma("B", "rotation")
    assert sb is not None and 0.5 < np.degrees(sb) / 0.05 < 1.5
