"""OnlineCalibration on ISAM2: not-ready behaviour, chunks against the batch result, noise."""
import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.errors import DegenerateDataError
from axbycz.engine.metrics import tangent_error
from axbycz.online.online_calibration import OnlineCalibration
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_axxb_problem, random_axyb_problem, random_pose, random_problem

COV = isotropic_covariance(1e-3, 1e-3)


def _data(n, seed, make=random_problem):
    rng = np.random.default_rng(seed)
    p = make(n, rng)
    return p, p.noisy({k: COV for k in p.measurements}, rng)


def _sigma_distance(est, ref, cov):
    d = tangent_error(est, ref.matrix())
    return float(np.sqrt(d @ np.linalg.solve(cov, d)))


def test_not_ready_on_poorly_excited_data_then_ready():
    """Arm 1 rotating about one axis only: no ISAM2 crash, ready False, result() and the
    estimates raise DegenerateDataError naming the direction; generic data make it ready."""
    rng = np.random.default_rng(1)
    X, Y, Z = (random_pose(rng) for _ in range(3))
    oc = OnlineCalibration(cov_A=COV, cov_B=COV, cov_C=COV)
    for _ in range(15):
        A = gtsam.Pose3(gtsam.Rot3.Rz(rng.uniform(-3, 3)), rng.uniform(-0.5, 0.5, 3)).matrix()
        C = random_pose(rng)
        B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
        oc.add(A, B, C)
    assert not oc.ready
    with pytest.raises(DegenerateDataError, match="not ready after 15") as exc:
        oc.result()
    assert exc.value.directions or "rotat" in str(exc.value)
    with pytest.raises(DegenerateDataError):
        oc.estimates
    p, m = _data(20, 2)
    oc2 = OnlineCalibration(cov_A=COV, cov_B=COV, cov_C=COV)
    oc2.add(m["A"][:2], m["B"][:2], m["C"][:2])
    assert not oc2.ready
    with pytest.raises(DegenerateDataError, match="at least 3"):
        oc2.result()
    oc2.add(m["A"][2:], m["B"][2:], m["C"][2:])
    assert oc2.ready


@pytest.mark.parametrize("given", [True, False], ids=["given_noise", "estimated_noise"])
def test_online_follows_the_batch_result(given):
    """300 measurements added one by one (chunks of 50): ISAM2's estimate within 0.05 sigma
    of calibrate() on the same data, result() equal to it within its convergence tolerance,
    ISAM2's sigmas within 5% of the batch ones."""
    p, m = _data(300, 3)
    kw = {f"cov_{k}": COV for k in "ABC"} if given else {}
    oc = OnlineCalibration(**kw)
    for i in range(300):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
    batch = axbycz.calibrate(m["A"], m["B"], m["C"], **kw)
    oc.flush()                                               # the partial chunk in, then compare
    est = oc.estimates
    r = oc.result()
    for k in "XYZ":
        P = batch.covariance(k)
        assert _sigma_distance(est[k], batch.estimates[k], P) < 0.05
        assert _sigma_distance(r.estimates[k], batch.estimates[k], P) < 0.02
        np.testing.assert_allclose(np.concatenate(oc.sigmas_deg_mm(k)), np.concatenate(batch.sigmas_deg_mm(k)), rtol=0.05)
    assert r.noise.source == batch.noise.source


def test_epoch_noise_from_the_running_statistics_of_every_measurement():
    """Past EPOCH_SAMPLE measurements an epoch's noise is one Fisher-scoring step of statistics
    taken chunk by chunk (never more than one chunk per add): at N = 512 it matches the REML
    noise of all 512 held at ISAM2's estimate within 3% (2.4% at most here: one scoring step,
    no projection), where the 192-measurement sample's varies by 4-8%."""
    p, m = _data(700, 4)
    oc = OnlineCalibration()
    for i in range(512):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
    oc.flush()                                               # the epoch's rebuild at 512 finished
    est = oc.estimates
    held = axbycz.calibrate(m["A"][:512], m["B"][:512], m["C"][:512], guess=est, method="fixed")
    ref = {c["name"]: c["sigma"] for c in held.noise.components}
    got = {c["name"]: c["sigma"] for c in oc.noise.components}
    assert got.keys() == ref.keys()
    for name in ref:
        assert got[name] == pytest.approx(ref[name], rel=0.03), name
    assert all(np.isnan(c["sigma_se"]) for c in oc.noise.components)     # the statistics' epoch at 512


def test_an_epochs_rebuild_spread_over_adds_serves_meanwhile_and_survives_a_bulk_add():
    """The epoch at 512 rebuilds ISAM2 a chunk per add: right after it the old ISAM2 still
    answers (estimates, covariance); a bulk add that reaches the next epoch first finishes it;
    after flush() the estimate is within 0.1 sigma of calibrate() on the same data."""
    p, m = _data(1200, 6)
    oc = OnlineCalibration()
    for i in range(512):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
    est = oc.estimates
    assert set(est) == {"X", "Y", "Z"} and oc.covariance("X").shape == (6, 6)
    oc.add(m["A"][512:1100], m["B"][512:1100], m["C"][512:1100])      # past 1024 at once
    for i in range(1100, 1200):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
    oc.flush()
    batch = axbycz.calibrate(m["A"], m["B"], m["C"])
    est = oc.estimates
    assert max(_sigma_distance(est[k], batch.estimates[k], batch.covariance(k)) for k in "XYZ") < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_estimated_noise_online_stays_near_the_batch_result(seed):
    """1000 measurements, the noise estimated: ISAM2's estimate within 0.1 sigma of calibrate()
    on the same data for every seed (the 192-measurement epochs gave up to 0.17)."""
    p, m = _data(1000, seed)
    oc = OnlineCalibration()
    for i in range(1000):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
    oc.flush()
    batch = axbycz.calibrate(m["A"], m["B"], m["C"])
    est = oc.estimates
    worst = max(_sigma_distance(est[k], batch.estimates[k], batch.covariance(k)) for k in "XYZ")
    assert worst < 0.1


@pytest.mark.parametrize("problem, make", [("AX=XB", random_axxb_problem), ("AX=YB", random_axyb_problem)])
def test_special_cases_online_in_chunks(problem, make):
    p, m = _data(120, 4, make)
    oc = OnlineCalibration(problem, chunk=16)
    for i in range(0, 120, 7):                      # chunks of 7 measurements per add
        oc.add(m["A"][i:i + 7], m["B"][i:i + 7])
    fit = axbycz.calibrate_axxb if problem == "AX=XB" else axbycz.calibrate_axyb
    batch = fit(m["A"], m["B"])
    oc.flush()
    for k in p.truth:
        assert _sigma_distance(oc.estimates[k], batch.estimates[k], batch.covariance(k)) < 0.05


def test_online_bad_input():
    with pytest.raises(ValueError, match="problem must be one of"):
        OnlineCalibration("AX=ZB")
    oc = OnlineCalibration()
    with pytest.raises(ValueError, match="takes 3 poses"):
        oc.add(np.eye(4), np.eye(4))
    with pytest.raises(ValueError, match="B\\[0\\]"):
        oc.add(np.eye(4), np.full((4, 4), np.nan), np.eye(4))
    with pytest.raises(ValueError, match="chunk"):
        OnlineCalibration(chunk=0)


@pytest.mark.parametrize("kw, error, message", [
    (dict(max_iter=3), TypeError, r"unknown option\(s\) \['max_iter'\]"),
    (dict(max_iterations=-1), ValueError, "max_iterations must be an integer >= 0"),
    (dict(chunk=0), ValueError, "chunk must be an integer >= 1"),
    (dict(reweight_tol=-1.0), ValueError, "reweight_tol must be a number > 0"),
])
def test_online_options_are_checked_when_made(kw, error, message):
    from axbycz.online.online_calibration import OnlineCalibration
    with pytest.raises(error, match=message):
        OnlineCalibration(**kw)


def test_estimates_cover_every_measurement_added_and_pending_is_public():
    """Issue 36 item 4: measurements waiting for a full chunk (``pending``, at most chunk - 1)
    are counted in ``.estimates`` and ``.covariance`` by one Gauss-Newton step: within 0.1 sigma
    of the batch of all N after any add, the sigmas within 2%; reading them changes nothing in
    ISAM2; flush() puts the pending ones in."""
    p, m = _data(150, 5)
    kw = dict(cov_A=COV, cov_B=COV, cov_C=COV)
    oc = OnlineCalibration(**kw, chunk=50)
    oc.add(m["A"][:100], m["B"][:100], m["C"][:100])
    assert oc.pending == 0
    for i in range(100, 149):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
        assert oc.pending == i + 1 - 100
        if i in (100, 117, 148):
            n_in = oc._solver.n_in
            est = oc.estimates
            batch = axbycz.calibrate(m["A"][:i + 1], m["B"][:i + 1], m["C"][:i + 1], **kw)
            for k in "XYZ":
                assert _sigma_distance(est[k], batch.estimates[k], batch.covariance(k)) < 0.1, (i, k)
                np.testing.assert_allclose(np.sqrt(np.diag(oc.covariance(k))),
                                           np.sqrt(np.diag(batch.covariance(k))), rtol=0.02)
            assert oc._solver.n_in == n_in
    before = oc.estimates
    oc.flush()
    assert oc.pending == 0
    for k in "XYZ":
        assert _sigma_distance(oc.estimates[k], before[k], oc.covariance(k)) < 0.05


def test_online_with_b_inverted_names_it_and_keeps_saying_so():
    """Issue 38 item 5: B inverted, added one by one: every readiness try names B inverted (or its
    exact equivalent, A and C swapped), never a shift of B's rows (no shift is a candidate below
    10 rows, where the closed forms fit nearly any pairs), and result() says the same."""
    from axbycz.sim.dataset import simulate
    s = simulate(40, seed=1, noise="medium")
    B = np.linalg.inv(s.B)
    oc = OnlineCalibration("AXB=YCZ")
    said = []
    for i in range(40):
        try:
            oc.add(s.A[i], B[i], s.C[i])
        except axbycz.ImplausibleDataError as exc:
            said.append(str(exc))
    assert said and all("B looks inverted" in m and "shifted" not in m for m in said)
    with pytest.raises(axbycz.ImplausibleDataError, match="not ready after 40 measurement.*B looks inverted"):
        oc.result()
