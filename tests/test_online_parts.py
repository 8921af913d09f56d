"""The parts of OnlineCalibration, each alone: the measurement buffer and the readiness schedule,
the running noise statistics, the incremental solver (ISAM2 over chunk factors and a summary)."""
import math

import gtsam
import numpy as np
import pytest

from axbycz.engine.graph import default_keys, initial_values
from axbycz.engine.reml import scoring_solution, scoring_sums
from axbycz.errors import DegenerateDataError
from axbycz.factors.axyb import AXYB
from axbycz.factors.batch import whitened_batch_factor
from axbycz.factors.loop import parameter_names
from axbycz.online.buffer import READY_GROWTH, MeasurementBuffer, Readiness
from axbycz.online.incremental import IncrementalSolver
from axbycz.online.noise_statistics import NoiseStatistics
from axbycz.sim.synthetic import random_axyb_problem


def _pieces(rng, sizes):
    p = random_axyb_problem(sum(sizes), rng)
    cuts = np.cumsum([0] + list(sizes))
    return p, [{m: p.measurements[m][a:b] for m in ("A", "B")} for a, b in zip(cuts[:-1], cuts[1:])]


def test_buffer_joins_pieces_once_and_cuts_chunks():
    p, pieces = _pieces(np.random.default_rng(0), [1, 3, 7, 2])
    buf = MeasurementBuffer(("A", "B"), chunk=5)
    for piece in pieces:
        buf.append(piece)
    assert buf.n == 13
    a = buf.arrays()
    np.testing.assert_array_equal(a["A"], p.measurements["A"])
    assert buf.arrays()["A"] is a["A"] and not a["A"].flags.writeable       # joined once, shared
    assert buf.grid(0, 13) == [(0, 5), (5, 10), (10, 13)]
    assert buf.grid(5, 12) == [(5, 10), (10, 12)]
    full, part = buf.stack(0, 5), buf.stack(10, 13)
    assert buf.stack(0, 5) is full and buf.stack(10, 13) is not part       # full chunks kept
    np.testing.assert_array_equal(full.matrices["B"], p.measurements["B"][:5])
    s = buf.sample(4)
    np.testing.assert_array_equal(s["A"][[0, -1]], p.measurements["A"][[0, -1]])    # evenly, ends in
    assert len(s["A"]) == 4 and len(buf.sample(50)["A"]) == 13
    with pytest.raises(ValueError):
        buf.append({"A": pieces[0]["A"], "B": pieces[1]["B"]})


def test_readiness_tries_again_after_growth():
    r = Readiness(6)
    assert not r.due(5) and r.due(6)
    err = DegenerateDataError("Y undetermined", [])
    r.failed(8, err)
    assert r.error is err and r.next_try == math.ceil(READY_GROWTH * 8)
    assert not r.due(9) and r.due(10)
    r.failed(1, err)
    assert r.next_try == 2                                  # at least one more measurement
    r.passed()
    assert r.error is None


def _scoring_data(rng, n: int, K: int = 2):
    v = rng.normal(size=(n, 6)) * 0.01
    P = np.tile(np.eye(6) * 1e-6, (n, 1, 1))
    V = np.stack([np.tile(np.diag(np.r_[np.ones(3), np.zeros(3)] if k == 0 else np.r_[np.zeros(3), np.ones(3)]),
                          (n, 1, 1)) for k in range(K)])
    return v, P, V, np.array([1e-4, 2e-4])


def test_noise_statistics_add_up_to_the_whole():
    rng = np.random.default_rng(1)
    v, P, V, theta = _scoring_data(rng, 30)
    stats = NoiseStatistics()
    with pytest.raises(ValueError):
        stats.solution()
    stats.restart([(0, 10), (10, 20)])
    stats.queue([(20, 30)])
    order = []
    while stats.pending:
        first, last = stats.next_span()
        order.append((first, last))
        stats.add(v[first:last], P[first:last], V[:, first:last], theta)
    assert order == [(0, 10), (10, 20), (20, 30)] and stats.count == 30
    F, b = scoring_sums(v, P, V, theta)
    np.testing.assert_allclose(stats.F, F, rtol=1e-12)
    np.testing.assert_allclose(stats.b, b, rtol=1e-12)
    np.testing.assert_allclose(stats.solution(), scoring_solution(F, b), rtol=1e-12)
    stats.stop()
    assert stats.count == 0 and not stats.pending


def _chunks(model, keys, names, stack_of, spans, sigma=1e-3):
    graph = gtsam.NonlinearFactorGraph()
    for first, last in spans:
        S = np.tile(np.eye(6) * sigma ** 2, (last - first, 1, 1))
        graph.add(whitened_batch_factor(model, [keys[k] for k in names], stack_of(first, last), S))
    return graph


def test_incremental_solver_keeps_its_estimate_through_adds_reweights_and_compaction():
    rng = np.random.default_rng(2)
    p = random_axyb_problem(40, rng)
    buf = MeasurementBuffer(("A", "B"), chunk=10)
    buf.append(p.measurements)
    model = AXYB
    keys, names = default_keys(model), parameter_names(model)
    truth = {k: gtsam.Pose3(v) for k, v in p.truth.items()}
    start = {k: v.compose(gtsam.Pose3.Expmap(np.full(6, 1e-3))) for k, v in truth.items()}
    solver = IncrementalSolver(model, keys, _chunks(model, keys, names, buf.stack, buf.grid(0, 20)),
                               initial_values(keys, start), buf.grid(0, 20))
    assert solver.n_in == 20 and len(solver.factors) == 2 and not solver.summaries
    solver.add(_chunks(model, keys, names, buf.stack, buf.grid(20, 40)), buf.grid(20, 40))
    assert solver.n_in == 40 and [f[1:] for f in solver.factors] == buf.grid(0, 40)

    def close(est):
        for k in truth:
            assert np.abs(gtsam.Pose3.Logmap(est[k].between(truth[k]))).max() < 1e-6

    close(solver.estimate())
    cov = solver.marginal_covariance("X")
    solver.replace_chunks(_chunks(model, keys, names, buf.stack, buf.grid(0, 40)))
    close(solver.estimate())
    # ISAM2 relinearizes lazily: the covariance moves by first-order terms of the estimate's
    # step (1e-3 of its scale here), not more
    tol = 1e-3 * float(np.abs(cov).max())
    np.testing.assert_allclose(solver.marginal_covariance("X"), cov, rtol=0, atol=tol)
    solver.compact(solver.factors[:-1])
    assert len(solver.summaries) == 1 and solver.summaries[0][1:] == (0, 30) and len(solver.factors) == 1
    close(solver.estimate())
    np.testing.assert_allclose(solver.marginal_covariance("X"), cov, rtol=0, atol=tol)
    info = solver.joint_information(names)
    assert info.shape == (12, 12)
    np.testing.assert_allclose(np.linalg.inv(info)[:6, :6], solver.marginal_covariance("X"), rtol=0, atol=tol)
