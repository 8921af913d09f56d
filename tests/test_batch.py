"""The batched loop evaluation and batch factor against the per-measurement ones and numerics."""
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import (numericalDerivative31, numericalDerivative32,
                                              numericalDerivative33)

from axbycz.factors import AXBYCZ, loop_error
from axbycz.factors.axxb import AXXB
from axbycz.factors.axyb import AXYB
from axbycz.factors.batch import loop_errors, measurement_stack, whitened_batch_factor, whitening
from axbycz.engine.graph import build_graph

POINTS = ["identity", "random", "random_large"]
N = 5


def poses(point, rng, k):
    if point == "identity":
        return [gtsam.Pose3() for _ in range(k)]
    return [gtsam.Pose3.Expmap(rng.normal(size=6) * (0.5 if point == "random" else 2.0)) for _ in range(k)]


def random_covariances(rng, n):
    L = rng.normal(size=(n, 6, 6)) * 1e-2
    return L @ np.swapaxes(L, 1, 2) + np.eye(6) * 1e-4


@pytest.mark.parametrize("model", [AXBYCZ, AXXB, AXYB], ids=lambda m: m.name)
@pytest.mark.parametrize("point", POINTS)
def test_batch_equals_per_measurement(model, point, rng):
    meas = {m: poses(point, rng, N) for m in model.measurements}
    xs = poses(point, rng, len(model.unknowns))
    stack = measurement_stack(meas)
    e, J = loop_errors(model, xs, stack, jacobians=True)
    e_only = loop_errors(model, xs, stack)
    for i in range(N):
        H = []
        ei = loop_error(model, xs, {m: meas[m][i] for m in model.measurements}, H)
        np.testing.assert_allclose(e[i], ei, atol=1e-12)
        np.testing.assert_allclose(e_only[i], ei, atol=1e-12)
        for j in range(len(xs)):
            np.testing.assert_allclose(J[j][i], H[j], atol=1e-11)


@pytest.mark.parametrize("point", POINTS)
def test_batch_jacobians_match_numerical_derivatives(point, rng):
    meas = {m: poses(point, rng, N) for m in "ABC"}
    stack = measurement_stack(meas)
    X, Y, Z = poses(point, rng, 3)
    _, J = loop_errors(AXBYCZ, (X, Y, Z), stack, jacobians=True)
    f = lambda x, y, z: loop_errors(AXBYCZ, (x, y, z), stack).reshape(-1)
    for Jj, nd in zip(J, (numericalDerivative31, numericalDerivative32, numericalDerivative33)):
        np.testing.assert_allclose(Jj.reshape(-1, 6), nd(f, X, Y, Z, 1e-6), atol=1e-7)


def test_batch_factor_equals_separate_factors(rng):
    """Same error (H-is-None path), same whitened linear system as N loop_factors."""
    meas = {m: poses("random", rng, N) for m in "ABC"}
    stack = measurement_stack(meas)
    covs = random_covariances(rng, N)
    keys = {"X": gtsam.symbol("p", 4), "Y": gtsam.symbol("q", 9), "Z": gtsam.symbol("r", 2)}
    batch = build_graph(AXBYCZ, keys, stack, covs)
    separate = build_graph(AXBYCZ, keys, stack, covs, batch=False)
    assert batch.size() == 1 and separate.size() == N
    assert list(batch.at(0).keys()) == [keys[k] for k in "XYZ"]
    assert_same_system(batch, separate, keys, rng, rtol=1e-9)


def assert_same_system(batch, separate, keys, rng, rtol):
    """Same error and same Hessian / gradient of the linearization at random poses."""
    values = gtsam.Values()
    for k, p in zip("XYZ", poses("random", rng, 3)):
        values.insert(keys[k], p)
    assert batch.error(values) == pytest.approx(separate.error(values), rel=rtol)
    order = gtsam.Ordering([keys[k] for k in "XYZ"])
    Hb, gb = batch.linearize(values).hessian(order)
    Hs, gs = separate.linearize(values).hessian(order)
    np.testing.assert_allclose(Hb, Hs, rtol=rtol, atol=1e-9 * np.abs(Hs).max())
    np.testing.assert_allclose(gb, gs, rtol=rtol, atol=1e-9 * np.abs(gs).max())


@pytest.mark.parametrize("robust", ["cauchy", "huber"])
def test_robust_batch_factor_equals_separate_robust_factors(rng, robust):
    """A robust loss inside the batch factor: the same cost (sum of rho), Hessian and gradient
    (IRLS rows) as N factors with gtsam.noiseModel.Robust, with some measurements far out."""
    meas = {m: poses("random", rng, N) for m in "ABC"}
    stack = measurement_stack(meas)
    covs = random_covariances(rng, N) * 1e-2
    keys = {"X": gtsam.symbol("x", 0), "Y": gtsam.symbol("y", 0), "Z": gtsam.symbol("z", 0)}
    batch = build_graph(AXBYCZ, keys, stack, covs, robust, 2.0)
    separate = build_graph(AXBYCZ, keys, stack, covs, robust, 2.0, batch=False)
    assert_same_system(batch, separate, keys, rng, rtol=1e-8)


def test_whitening_is_a_square_root_information(rng):
    covs = random_covariances(rng, 3)
    W = whitening(covs)
    np.testing.assert_allclose(np.swapaxes(W, 1, 2) @ W @ covs, np.broadcast_to(np.eye(6), (3, 6, 6)),
                               atol=1e-9)


def test_batch_factor_checks_its_input(rng):
    stack = measurement_stack({m: poses("random", rng, N) for m in "ABC"})
    with pytest.raises(ValueError, match="expected 3 keys"):
        whitened_batch_factor(AXBYCZ, [1, 2], stack, random_covariances(rng, N))
    with pytest.raises(ValueError, match=r"\(5, 6, 6\) covariances"):
        whitened_batch_factor(AXBYCZ, [1, 2, 3], stack, np.eye(6))
    with pytest.raises(ValueError, match="missing measured poses"):
        whitened_batch_factor(AXBYCZ, [1, 2, 3], measurement_stack({"A": [gtsam.Pose3()]}), np.eye(6)[None])
    bad = random_covariances(rng, N)
    bad[3] = np.diag([1.0, 1, 1, 1, 1, 0])
    with pytest.raises(ValueError, match="measurement 3: residual covariance is not positive definite"):
        whitened_batch_factor(AXBYCZ, [1, 2, 3], stack, bad)
    with pytest.raises(ValueError, match="robust must be"):
        build_graph(AXBYCZ, {"X": 1, "Y": 2, "Z": 3}, stack, random_covariances(rng, N), "tukey")
    with pytest.raises(ValueError, match="entries, expected"):
        measurement_stack({"A": [gtsam.Pose3()] * 2, "B": [gtsam.Pose3()] * 3})


def test_pose3_list_equals_pose3_of_each_matrix(rng):
    from axbycz.factors.batch import pose3_list
    mats = np.array([p.matrix() for p in poses("random_large", rng, 4)])
    for p, T in zip(pose3_list(mats), mats):
        np.testing.assert_array_equal(p.matrix(), gtsam.Pose3(T).matrix())
    assert pose3_list(np.empty((0, 4, 4))) == []


def test_batch_factors_of_chunks_in_isam2_match_the_batch_solve():
    """Measurements arriving in chunks: one batch factor per chunk, added to ISAM2 incrementally,
    end at the same estimate as one tight Levenberg-Marquardt solve of all of them."""
    import axbycz
    from axbycz.engine.graph import initial_values
    from axbycz.engine.optimizer import optimize
    from axbycz.sim.noise import gaussian_noise, isotropic_covariance
    from axbycz.sim.synthetic import random_problem
    rng = np.random.default_rng(7)
    p = random_problem(30, rng)
    cov = isotropic_covariance(1e-3, 1e-3)
    m = {k: gaussian_noise(v, cov, rng) for k, v in p.measurements.items()}
    keys = {"X": gtsam.symbol("x", 0), "Y": gtsam.symbol("y", 0), "Z": gtsam.symbol("z", 0)}
    # with noise on B only, the residual covariance is cov itself (B ends the left chain)
    full = build_graph(AXBYCZ, keys, measurement_stack(m), np.broadcast_to(cov, (30, 6, 6)))
    start = axbycz.calibrate(m["A"], m["B"], m["C"], cov_B=cov, method="linear").estimates
    ref = optimize(full, initial_values(keys, start), relative_tol=1e-15, absolute_tol=0.0).values
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.0)
    params.relinearizeSkip = 1          # relinearize on every update: one Gauss-Newton step each
    isam = gtsam.ISAM2(params)
    for chunk, lo in enumerate((0, 15)):
        sl = slice(lo, lo + 15)
        stack = measurement_stack({k: m[k][sl] for k in "ABC"})
        graph = gtsam.NonlinearFactorGraph()
        graph.add(whitened_batch_factor(AXBYCZ, [keys[k] for k in "XYZ"], stack,
                                    np.broadcast_to(cov, (15, 6, 6))))
        values = gtsam.Values()
        if chunk == 0:
            init = axbycz.calibrate(m["A"][sl], m["B"][sl], m["C"][sl], cov_B=cov, method="linear")
            for k in "XYZ":
                values.insert(keys[k], init.estimates[k])
        isam.update(graph, values)
    for _ in range(5):
        isam.update()
    est = isam.calculateEstimate()
    for k in "XYZ":
        xi = gtsam.Pose3.Logmap(est.atPose3(keys[k]).between(ref.atPose3(keys[k])))
        assert np.abs(xi).max() < 1e-8, (k, xi)


# ------------------------------------------------------------------ the batch factor's noise API
def _graph_pieces(rng, n):
    meas = {m: poses("random", rng, n) for m in AXBYCZ.measurements}
    xs = poses("random", rng, 3)
    keys = {k: gtsam.symbol(k.lower(), 0) for k in "XYZ"}
    values = gtsam.Values()
    for k, x in zip("XYZ", xs):
        values.insert(keys[k], x)
    return measurement_stack(meas), meas, xs, keys, values


def _per_measurement(meas, keys, models):
    from axbycz.factors import loop_factor
    g = gtsam.NonlinearFactorGraph()
    for i, m in enumerate(models):
        g.add(loop_factor(AXBYCZ, [keys[k] for k in "XYZ"], {p: meas[p][i] for p in "ABC"}, m))
    return g


@pytest.mark.parametrize("kind", ["shared_full", "per_measurement_full", "per_measurement_diagonal"])
def test_batch_factor_with_gtsam_noise_models_tells_the_truth(kind, rng):
    """unwhitenedError() is the stacked loop residuals, noiseModel() their noise; error and
    Hessian equal those of N single factors with the same models."""
    from axbycz.factors.batch import batch_loop_factor
    n = 6
    stack, meas, xs, keys, values = _graph_pieces(rng, n)
    covs = random_covariances(rng, n)
    if kind == "shared_full":
        models = [gtsam.noiseModel.Gaussian.Covariance(covs[0])] * n
        noise = models[0]
    elif kind == "per_measurement_full":
        models = noise = [gtsam.noiseModel.Gaussian.Covariance(c) for c in covs]
    else:
        models = noise = [gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(c))) for c in covs]
    f = batch_loop_factor(AXBYCZ, keys, stack, noise)
    np.testing.assert_allclose(f.unwhitenedError(values), loop_errors(AXBYCZ, xs, stack).reshape(-1), atol=1e-12)
    assert f.noiseModel().dim() == 6 * n
    if kind == "per_measurement_diagonal":
        assert isinstance(f.noiseModel(), gtsam.noiseModel.Diagonal)
        np.testing.assert_allclose(f.noiseModel().sigmas(), np.sqrt(np.concatenate([np.diag(c) for c in covs])))
    g1 = gtsam.NonlinearFactorGraph()
    g1.add(f)
    gn = _per_measurement(meas, keys, models)
    assert g1.error(values) == pytest.approx(gn.error(values), rel=1e-10)
    order = gtsam.Ordering([keys[k] for k in "XYZ"])
    H1, _ = g1.linearize(values).hessian(order)
    Hn, _ = gn.linearize(values).hessian(order)
    np.testing.assert_allclose(H1, Hn, rtol=1e-8, atol=1e-8 * np.abs(Hn).max())


def test_batch_factor_refusals_chunks_and_robust(rng):
    from axbycz.factors.batch import MAX_DENSE_MEASUREMENTS, batch_loop_factor, batch_loop_factors
    n = 5
    stack, meas, xs, keys, values = _graph_pieces(rng, n)
    base = gtsam.noiseModel.Isotropic.Sigma(6, 0.05)
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), base)
    with pytest.raises(ValueError, match="chunk=1"):
        batch_loop_factor(AXBYCZ, keys, stack, robust)
    fs = batch_loop_factors(AXBYCZ, keys, stack, robust, chunk=1)
    g = gtsam.NonlinearFactorGraph()
    for f in fs:
        g.add(f)
    assert len(fs) == n
    assert g.error(values) == pytest.approx(_per_measurement(meas, keys, [robust] * n).error(values), rel=1e-12)
    with pytest.raises(ValueError, match="3 noise models for 5"):
        batch_loop_factor(AXBYCZ, keys, stack, [base] * 3)
    with pytest.raises(TypeError, match="not a gtsam noise model"):
        batch_loop_factor(AXBYCZ, keys, stack, [np.eye(6)] * n)
    big = measurement_stack({m: poses("random", rng, MAX_DENSE_MEASUREMENTS + 1) for m in "ABC"})
    full = gtsam.noiseModel.Gaussian.Covariance(random_covariances(rng, 1)[0])
    with pytest.raises(ValueError, match="batch_loop_factors"):
        batch_loop_factor(AXBYCZ, keys, big, full)
    chunks = batch_loop_factors(AXBYCZ, keys, big, full, chunk=40)
    assert [f.noiseModel().dim() // 6 for f in chunks] == [40, 40, 21]
    with pytest.raises(TypeError, match="use whitened_batch_factor"):
        batch_loop_factor(AXBYCZ, [keys[k] for k in "XYZ"], stack, random_covariances(rng, n))


def test_propagated_noise_models(rng):
    from axbycz.factors.batch import propagated_noise_models
    from axbycz.factors.evaluation import residual_covariances
    n = 4
    stack, meas, xs, keys, values = _graph_pieces(rng, n)
    cB = random_covariances(rng, 1)[0]
    cA = np.diag([1e-6] * 3 + [1e-7] * 3)
    models = propagated_noise_models(AXBYCZ, dict(zip("XYZ", xs)), stack, {"A": cA, "B": cB, "C": None})
    S = residual_covariances(AXBYCZ, xs, stack, {"A": np.broadcast_to(cA, (n, 6, 6)), "B": np.broadcast_to(cB, (n, 6, 6))})
    for m, Si in zip(models, S):
        np.testing.assert_allclose(m.covariance(), Si, rtol=1e-9, atol=1e-18)
    robust = propagated_noise_models(AXBYCZ, xs, stack, {"B": cB}, robust="cauchy")
    assert all(isinstance(m, gtsam.noiseModel.Robust) for m in robust)
