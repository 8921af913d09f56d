"""factors/lie: the batched SE(3) logarithm and its Jacobian against GTSAM's Pose3.Logmap, to
1e-12, at identity, random poses, small angles and near pi; against the exact logarithm where
GTSAM's near-pi branch loses digits."""
import gtsam
from gtsam.utils.numerical_derivative import numericalDerivative11
import numpy as np
import pytest

from axbycz.factors.lie import SERIES_BELOW, se3_log, se3_log_jacobian

TOL = 1e-12


def _tangents(rng, n: int, angle: float | None = None, trans: float = 1.0) -> np.ndarray:
    xi = rng.normal(size=(n, 6))
    xi[:, 3:] *= trans
    if angle is not None:
        xi[:, :3] *= angle / np.linalg.norm(xi[:, :3], axis=1, keepdims=True)
    return xi


def _gtsam(T: np.ndarray) -> tuple:
    logs, jacs = np.empty((len(T), 6)), np.empty((len(T), 6, 6))
    for i, t in enumerate(T):
        H = np.zeros((6, 6), order="F")
        logs[i] = gtsam.Pose3.Logmap(gtsam.Pose3(t), H)
        jacs[i] = H
    return logs, jacs


def _poses(xi: np.ndarray) -> np.ndarray:
    return np.stack([gtsam.Pose3.Expmap(x).matrix() for x in xi])


CASES = {
    "identity": (None, 0),
    "random": (None, 1),
    **{f"angle {a:g}": (a, 1) for a in (1e-12, 1e-8, 1e-6, 1e-4, 1e-3, 0.5 * SERIES_BELOW, 0.999 * SERIES_BELOW,
                                           1.001 * SERIES_BELOW, 0.05, 0.3, 2.0)},
    **{f"pi - {e:g}": (np.pi - e, 1) for e in (0.05, 1e-6, 1e-8, 1e-10)},
    "long translations": (None, 10),
}


@pytest.mark.parametrize("case", CASES)
def test_log_and_jacobian_match_gtsam(case):
    angle, trans = CASES[case]
    rng = np.random.default_rng(abs(hash(case)) % 2 ** 32)
    xi = np.zeros((3, 6)) if case == "identity" else _tangents(rng, 40, angle, trans)
    T = _poses(xi)
    logs, jacs = _gtsam(T)
    np.testing.assert_allclose(se3_log(T), logs, rtol=0, atol=TOL * max(1.0, trans))
    np.testing.assert_allclose(se3_log_jacobian(logs), jacs, rtol=0, atol=TOL * max(1.0, trans))


@pytest.mark.parametrize("eps", [0.04, 1e-3, 1e-4])
def test_exact_near_pi_where_gtsam_loses_digits(eps):
    """Within 0.045 rad of pi GTSAM's Logmap takes a first-order branch (its translation off by
    up to 1e-7 at pi - 1e-3); ours returns the tangent the pose was made from, to 1e-12."""
    rng = np.random.default_rng(7)
    xi = _tangents(rng, 40, np.pi - eps)
    np.testing.assert_allclose(se3_log(_poses(xi)), xi, rtol=0, atol=TOL)


def test_jacobian_is_the_derivative_under_right_perturbation():
    rng = np.random.default_rng(3)
    for xi in _tangents(rng, 5):
        T = gtsam.Pose3.Expmap(xi)
        num = numericalDerivative11(lambda p: gtsam.Pose3.Logmap(p), T)
        at = se3_log(T.matrix()[None])             # xi itself where |w| < pi
        np.testing.assert_allclose(se3_log_jacobian(at)[0], num, rtol=0, atol=1e-7)


def test_measurement_stack_inverses_and_adjoints_match_gtsam():
    from axbycz.factors.measurements import measurement_stack
    rng = np.random.default_rng(5)
    T = _poses(_tangents(rng, 30, trans=3.0))
    stack = measurement_stack({"A": T})
    for i, t in enumerate(T):
        p = gtsam.Pose3(t)
        np.testing.assert_allclose(stack.inverses["A"][i], p.inverse().matrix(), rtol=0, atol=TOL)
        np.testing.assert_allclose(stack.adjoints["A"][i], p.AdjointMap(), rtol=0, atol=TOL)
        np.testing.assert_allclose(stack.inv_adjoints["A"][i], p.inverse().AdjointMap(), rtol=0, atol=TOL)


def test_rotation_by_pi_comes_back():
    """At exactly pi the axis's sign is free: either log is the rotation's (Exp of it is R)."""
    from axbycz.factors.lie import so3_log
    rng = np.random.default_rng(9)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    axes[:3] = np.eye(3)                                  # about the frame's own axes too
    R = np.stack([gtsam.Rot3.Expmap(np.pi * a).matrix() for a in axes])
    w = so3_log(R)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.pi, atol=1e-12)
    back = np.stack([gtsam.Rot3.Expmap(x).matrix() for x in w])
    np.testing.assert_allclose(back, R, atol=1e-12)
