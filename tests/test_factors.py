"""Analytic Jacobians of the loop factors against numerical derivatives, and noise propagation."""
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import (numericalDerivative11, numericalDerivative21,
                                              numericalDerivative22, numericalDerivative31,
                                              numericalDerivative32, numericalDerivative33)

from axbycz.factors import (AXBYCZ, axbycz_covariance, axbycz_error, axbycz_factor,
                            axxb_covariance, axxb_error, axxb_factor, axyb_covariance,
                            axyb_error, axyb_factor, residual_noise_model)
from axbycz.sim.noise import gaussian_noise


def random_pose3(rng, scale=1.0):
    return gtsam.Pose3.Expmap(rng.normal(size=6) * scale)


POINTS = ["identity", "random", "random_large"]


def poses_at(point, rng, k):
    if point == "identity":
        return [gtsam.Pose3() for _ in range(k)]
    return [random_pose3(rng, 0.5 if point == "random" else 2.0) for _ in range(k)]


@pytest.mark.parametrize("point", POINTS)
def test_axbycz_jacobians(point, rng):
    X, Y, Z, A, B, C = poses_at(point, rng, 6)
    H = []
    e = axbycz_error(X, Y, Z, A, B, C, H)
    f = lambda x, y, z: axbycz_error(x, y, z, A, B, C)
    np.testing.assert_allclose(e, f(X, Y, Z), atol=1e-15)
    assert len(H) == 3 and all(J.shape == (6, 6) for J in H)        # zip would pass on an empty list
    for J, nd in zip(H, (numericalDerivative31, numericalDerivative32, numericalDerivative33)):
        np.testing.assert_allclose(J, nd(f, X, Y, Z, 1e-6), atol=1e-7)


@pytest.mark.parametrize("point", POINTS)
def test_axxb_jacobian(point, rng):
    X, A, B = poses_at(point, rng, 3)
    H = []
    axxb_error(X, A, B, H)
    np.testing.assert_allclose(H[0], numericalDerivative11(lambda x: axxb_error(x, A, B), X, 1e-6), atol=1e-7)


@pytest.mark.parametrize("point", POINTS)
def test_axyb_jacobians(point, rng):
    X, Y, A, B = poses_at(point, rng, 4)
    H = []
    axyb_error(X, Y, A, B, H)
    f = lambda x, y: axyb_error(x, y, A, B)
    np.testing.assert_allclose(H[0], numericalDerivative21(f, X, Y, 1e-6), atol=1e-7)
    np.testing.assert_allclose(H[1], numericalDerivative22(f, X, Y, 1e-6), atol=1e-7)


def test_residual_zero_on_closed_loop(rng):
    X, Y, Z, A, C = poses_at("random", rng, 5)
    B = X.inverse().compose(A.inverse()).compose(Y).compose(C).compose(Z)
    np.testing.assert_allclose(axbycz_error(X, Y, Z, A, B, C), 0, atol=1e-12)


def test_factor_in_a_user_graph_with_user_keys(rng):
    """The factor takes the caller's keys and linearizes to the error function's Jacobians."""
    X, Y, Z, A, B, C = poses_at("random", rng, 6)
    kx, ky, kz = gtsam.symbol("a", 7), gtsam.symbol("b", 3), gtsam.symbol("q", 1)
    sigma = 0.01
    f = axbycz_factor(kx, ky, kz, A, B, C, gtsam.noiseModel.Isotropic.Sigma(6, sigma))
    assert list(f.keys()) == [kx, ky, kz]
    v = gtsam.Values()
    for k, p in zip((kx, ky, kz), (X, Y, Z)):
        v.insert(k, p)
    e = axbycz_error(X, Y, Z, A, B, C)
    assert f.error(v) == pytest.approx(0.5 * e @ e / sigma ** 2, rel=1e-12)
    H = []
    axbycz_error(X, Y, Z, A, B, C, H)
    lin = f.linearize(v)
    Ab = lin.jacobian()
    np.testing.assert_allclose(Ab[0], np.hstack(H) / sigma, atol=1e-9)


def test_other_factors_build(rng):
    X, Y, A, B = poses_at("random", rng, 4)
    nm = gtsam.noiseModel.Unit.Create(6)
    assert axxb_factor(1, A, B, nm).keys() == [1]
    assert list(axyb_factor(1, 2, A, B, nm).keys()) == [1, 2]


def test_robust_noise_model():
    nm = residual_noise_model(np.eye(6) * 1e-4, "huber")
    assert isinstance(nm, gtsam.noiseModel.Robust)
    with pytest.raises(ValueError, match="robust"):
        residual_noise_model(np.eye(6), "tukey-ish")


@pytest.mark.slow
def test_propagated_covariance_matches_monte_carlo(rng):
    """First-order Sigma_e = Ad((XB)^-1) S_A Ad^T + S_B + Ad(Z^-1) S_C Ad^T, by sampling."""
    X, Y, Z, A, C = poses_at("random", rng, 5)
    B = X.inverse().compose(A.inverse()).compose(Y).compose(C).compose(Z)
    L = rng.normal(size=(3, 6, 6)) * 1e-4
    covs = [l @ l.T + np.eye(6) * 1e-9 for l in L]
    n = 20000
    As = gaussian_noise(np.broadcast_to(A.matrix(), (n, 4, 4)), covs[0], rng)
    Bs = gaussian_noise(np.broadcast_to(B.matrix(), (n, 4, 4)), covs[1], rng)
    Cs = gaussian_noise(np.broadcast_to(C.matrix(), (n, 4, 4)), covs[2], rng)
    e = np.stack([axbycz_error(X, Y, Z, gtsam.Pose3(a), gtsam.Pose3(b), gtsam.Pose3(c))
                  for a, b, c in zip(As, Bs, Cs)])
    sample = np.cov(e.T)
    predicted = axbycz_covariance(X, Z, B, *covs)
    # 20000 samples: relative error of a covariance entry ~ sqrt(2/n) ~ 1%
    scale = np.sqrt(np.outer(np.diag(predicted), np.diag(predicted)))
    assert np.max(np.abs(sample - predicted) / scale) < 0.05


def test_axxb_axyb_covariance_formula(rng):
    X = random_pose3(rng)
    SA, SB = np.diag(rng.uniform(1, 2, 6)) * 1e-6, np.diag(rng.uniform(1, 2, 6)) * 1e-6
    ad = X.inverse().AdjointMap()
    expected = ad @ SA @ ad.T + SB
    np.testing.assert_allclose(axxb_covariance(X, SA, SB), expected, rtol=1e-12)
    np.testing.assert_allclose(axyb_covariance(X, SA, SB), expected, rtol=1e-12)


def test_loop_model_validation():
    from axbycz.factors import LoopModel
    with pytest.raises(ValueError, match="neither unknown nor measured"):
        LoopModel("bad", ("X",), ("A",), ("A", "X"), ("X", "Q"))
    with pytest.raises(ValueError, match="exactly once"):
        LoopModel("bad", ("X",), ("A",), ("A", "X"), ("X", "A"))
    assert AXBYCZ.unknowns == ("X", "Y", "Z")


def test_per_frame_and_stack_paths_of_loop_error_agree(rng):
    """loop_error on measured poses (the per-frame evaluator) and on the caller's stack (the
    vectorized one) give the same residual and Jacobians."""
    from axbycz.factors import loop_error, measurement_stack
    X, Y, Z, A, B, C = poses_at("random_large", rng, 6)
    meas = {"A": A, "B": B, "C": C}
    H1, H2 = [], []
    e1 = loop_error(AXBYCZ, (X, Y, Z), meas, H1)
    e2 = loop_error(AXBYCZ, (X, Y, Z), meas, H2, stack=measurement_stack({k: [v] for k, v in meas.items()}))
    np.testing.assert_allclose(e1, e2, atol=1e-12)
    assert len(H1) == len(H2) == 3
    for a, b in zip(H1, H2):
        np.testing.assert_allclose(a, b, atol=1e-10)


def _linear_model(rng, n: int, p: int, k: int) -> tuple:
    """Random (n, 6, p) Jacobians and k unit components, the first two isotropic rotation and
    translation blocks (the others zero, for the caller to fill)."""
    J = rng.normal(size=(n, 6, p))
    V = np.zeros((k, n, 6, 6))
    V[0, :, :3, :3] = np.eye(3)
    V[1, :, 3:, 3:] = np.eye(3)
    return J, V


def test_reml_variance_components_are_unbiased_on_a_linear_model():
    """REML on residuals of a linear model y = J b + e, e ~ N(0, sum theta_k V_k): the mean
    estimate over 300 draws lies within 4 standard errors of the truth (the fit's degrees of
    freedom removed: plain mean squares would be 30% low here, 18 of 60 dof)."""
    from axbycz.engine.reml import variance_components
    rng = np.random.default_rng(3)
    n, p = 10, 18
    J, V = _linear_model(rng, n, p, 2)
    theta = np.array([4e-6, 1e-6])
    S = np.einsum("k,knij->nij", theta, V)
    L = np.linalg.cholesky(S)
    est = []
    for _ in range(300):
        y = (L @ rng.normal(size=(n, 6, 1)))[..., 0]
        b = np.linalg.lstsq(J.reshape(-1, p), y.reshape(-1), rcond=None)[0]
        v = y - (J @ b)
        th, cov, _ = variance_components(J, v, np.zeros((n, 6, 6)), V, theta * 2)
        est.append(th)
    est = np.array(est)
    se = est.std(axis=0) / np.sqrt(len(est))
    assert np.all(np.abs(est.mean(axis=0) - theta) < 4 * se), (est.mean(axis=0), theta, se)


def test_scoring_sums_are_the_ml_system_and_add_over_sets():
    """axbycz.engine.reml.scoring_sums against the per-measurement definition (F_kl = sum tr(W V_k W
    V_l), b_k = sum v^T W V_k W v - tr(W V_k W P)), additive over disjoint sets, and iterated
    scoring_solution reaches the ML variances of residuals drawn from them (2000 measurements:
    within 5%)."""
    from axbycz.engine.reml import scoring_solution, scoring_sums
    rng = np.random.default_rng(5)
    n, K = 40, 3
    A = rng.normal(size=(K, n, 6, 3))
    V = A @ np.swapaxes(A, -1, -2)
    P = 0.1 * np.eye(6)[None].repeat(n, 0)
    v = rng.normal(size=(n, 6))
    th = np.array([0.5, 1.0, 2.0])
    F0, b0 = np.zeros((K, K)), np.zeros(K)
    for i in range(n):
        W = np.linalg.inv(P[i] + np.einsum("k,kij->ij", th, V[:, i]))
        for k in range(K):
            b0[k] += v[i] @ W @ V[k, i] @ W @ v[i] - np.trace(W @ V[k, i] @ W @ P[i])
            for l in range(K):
                F0[k, l] += np.trace(W @ V[k, i] @ W @ V[l, i])
    F, b = scoring_sums(v, P, V, th)
    np.testing.assert_allclose(F, F0, rtol=1e-12)
    np.testing.assert_allclose(b, b0, rtol=1e-12)
    F1, b1 = scoring_sums(v[:15], P[:15], V[:, :15], th)
    F2, b2 = scoring_sums(v[15:], P[15:], V[:, 15:], th)
    np.testing.assert_allclose(F1 + F2, F, rtol=1e-12)
    np.testing.assert_allclose(b1 + b2, b, rtol=1e-12)
    m = 2000
    A = rng.normal(size=(K, m, 6, 3))
    V = A @ np.swapaxes(A, -1, -2)
    P = np.zeros((m, 6, 6))
    truth = np.array([0.3, 1.0, 3.0])
    L = np.linalg.cholesky(np.einsum("k,knij->nij", truth, V) + 1e-12 * np.eye(6))
    v = (L @ rng.normal(size=(m, 6, 1)))[..., 0]
    est = np.ones(K)
    for _ in range(6):
        est = scoring_solution(*scoring_sums(v, P, V, est))
    np.testing.assert_allclose(est, truth, rtol=0.05)


def test_component_score_has_its_null_distribution_and_power_on_a_linear_model():
    """The REML score test of a variance component at 0 (axbycz.engine.reml.component_score) on a
    linear model with rotation and translation components estimated: where the tested component
    (translation along a direction per record, growing as r^4, a camera's depth noise) is
    absent, its p-values are uniform enough that p < 0.05 comes in 5% of 400 draws (binomial
    99.9% band 2-9%) and p < 0.01 in at most 3%; where the depth variance is 5x the lateral at
    the median record (PnP's is 10-100x), p < 0.001 in at least 90%."""
    from axbycz.engine.reml import component_score, variance_components
    rng = np.random.default_rng(11)
    n, p = 40, 12
    J, V = _linear_model(rng, n, p, 3)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = rng.uniform(0.5, 1.5, n)
    V[2, :, 3:, 3:] = (r ** 4)[:, None, None] * u[:, :, None] * u[:, None, :]
    P = np.zeros((n, 6, 6))
    Jf = J.reshape(-1, p)

    def pvalues(theta_depth, draws):
        theta = np.array([4e-6, 1e-6, theta_depth])
        L = np.linalg.cholesky(np.einsum("k,knij->nij", theta, V) + 1e-18 * np.eye(6))
        out = []
        for _ in range(draws):
            y = (L @ rng.normal(size=(n, 6, 1)))[..., 0]
            v = y - (J @ np.linalg.lstsq(Jf, y.reshape(-1), rcond=None)[0])
            th, _, _ = variance_components(J, v, P, V[:2], theta[:2])
            out.append(component_score(J, v, P, V, np.r_[th, 0.0], 2)[1])
        return np.array(out)

    null = pvalues(0.0, 400)
    assert 0.02 <= np.mean(null < 0.05) <= 0.09, np.mean(null < 0.05)
    assert np.mean(null < 0.01) <= 0.03, np.mean(null < 0.01)
    assert np.mean(pvalues(4e-6, 50) < 1e-3) >= 0.9
