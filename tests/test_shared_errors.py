"""Poses whose reading repeats (an arm held still): the labels, and the covariance term they add
against the brute-force covariance of the estimator under the correlated errors."""
import numpy as np

from axbycz.engine.shared_errors import repeated_readings, shared_error_information
from axbycz.sim.synthetic import random_pose


def test_repeated_readings_label_equal_readings_in_order_of_first_appearance():
    rng = np.random.default_rng(0)
    P, Q, R = (random_pose(rng) for _ in range(3))
    M = np.stack([R, P, P, Q, P, R + 1e-14, random_pose(rng)])     # R again after a decimal round trip
    assert repeated_readings(M).tolist() == [0, 1, 1, -1, 1, 0, -1]
    assert (repeated_readings(np.stack([random_pose(rng) for _ in range(5)])) == -1).all()
    assert repeated_readings(P[None]).tolist() == [-1]
    # readings a 20-bit encoder apart are different readings
    M2 = np.stack([P, P.copy()])
    M2[1, 0, 3] += 1e-7
    assert repeated_readings(M2).tolist() == [-1, -1]


def test_shared_term_equals_the_estimators_covariance_under_correlated_errors():
    """Phi + Phi M Phi is Cov = Phi J^T W Sigma W J Phi of the independent-model estimator, with
    Sigma the residual covariance where records of one reading share that pose's error."""
    rng = np.random.default_rng(1)
    n, p = 9, 4
    J = rng.standard_normal((n, 6, p))
    T = rng.standard_normal((n, 6, 6))
    L = rng.standard_normal((6, 6))
    D = np.broadcast_to(0.1 * L @ L.T, (n, 6, 6))
    S = np.stack([T[i] @ D[i] @ T[i].T + np.eye(6) for i in range(n)])  # the pose's noise and another
    W = np.linalg.inv(S)
    labels = np.array([0, 0, 0, -1, 1, 1, -1, 0, 2])                   # label 2: a single record
    Phi = np.linalg.inv(np.einsum("nip,nij,njq->pq", J, W, J))
    Sigma = np.zeros((6 * n, 6 * n))
    for i in range(n):
        for j in range(n):
            if i == j:
                Sigma[6 * i:6 * i + 6, 6 * j:6 * j + 6] = S[i]
            elif labels[i] >= 0 and labels[i] == labels[j]:
                Sigma[6 * i:6 * i + 6, 6 * j:6 * j + 6] = T[i] @ D[i] @ T[j].T
    WJ = (W @ J).reshape(6 * n, p)
    brute = Phi @ WJ.T @ Sigma @ WJ @ Phi
    got = Phi + Phi @ shared_error_information(J, W, T, D, labels) @ Phi
    np.testing.assert_allclose(got, brute, rtol=1e-10, atol=1e-12)
    # no repeated reading: nothing added
    np.testing.assert_array_equal(shared_error_information(J, W, T, D, np.full(n, -1)), np.zeros((p, p)))


def test_correlated_term_equals_the_estimators_covariance_under_errors_through_shared_parameters():
    """Errors K_i delta with delta ~ N(0, P) shared by every record: Phi + Phi M Phi is the
    brute-force Cov = Phi J^T W Sigma W J Phi, Sigma_ij = T_i K_i P K_j^T T_j^T (+ the rest on i = j)."""
    from axbycz.engine.shared_errors import correlated_error_information

    rng = np.random.default_rng(2)
    n, p, q = 11, 5, 7
    J = rng.standard_normal((n, 6, p))
    T = rng.standard_normal((n, 6, 6))
    K = rng.standard_normal((n, 6, q))
    L = rng.standard_normal((q, q))
    P = 0.05 * L @ L.T
    S = np.stack([T[i] @ K[i] @ P @ K[i].T @ T[i].T + np.eye(6) for i in range(n)])
    W = np.linalg.inv(S)
    Phi = np.linalg.inv(np.einsum("nip,nij,njq->pq", J, W, J))
    Sigma = np.zeros((6 * n, 6 * n))
    for i in range(n):
        for j in range(n):
            Sigma[6 * i:6 * i + 6, 6 * j:6 * j + 6] = S[i] if i == j else T[i] @ K[i] @ P @ K[j].T @ T[j].T
    WJ = (W @ J).reshape(6 * n, p)
    brute = Phi @ WJ.T @ Sigma @ WJ @ Phi
    got = Phi + Phi @ correlated_error_information(J, W, T, K, P) @ Phi
    np.testing.assert_allclose(got, brute, rtol=1e-10, atol=1e-12)
    # a single record shares with nobody: nothing added
    np.testing.assert_allclose(correlated_error_information(J[:1], W[:1], T[:1], K[:1], P), np.zeros((p, p)),
                               atol=1e-12)
