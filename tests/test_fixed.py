"""method="fixed": the estimates held at the guess; the noise, outliers and residuals of the
data at it (how a calibration fits new data; the online epochs' noise at ISAM2's estimate)."""
import json

import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.errors import ImplausibleDataError
from axbycz.online.online_calibration import OnlineCalibration
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_axxb_problem, random_axyb_problem, random_problem

S_ROT, S_TRANS = 1e-3, 1e-3


def _noisy(make, n, rng):
    p = make(n, rng)
    cov = isotropic_covariance(S_ROT, S_TRANS)
    return p, p.noisy({k: cov for k in p.measurements}, rng)


CASES = {
    "AXB=YCZ": (random_problem, axbycz.calibrate),
    "AX=XB": (random_axxb_problem, axbycz.calibrate_axxb),
    "AX=YB": (random_axyb_problem, axbycz.calibrate_axyb),
}


@pytest.mark.parametrize("problem", sorted(CASES))
def test_estimates_held_exactly_and_noise_estimated_at_them(problem, rng):
    make, fit = CASES[problem]
    p, m = _noisy(make, 80, rng)
    truth = {k: gtsam.Pose3(T) for k, T in p.truth.items()}
    r = fit(*(m[k] for k in p.measurements), guess=truth, method="fixed")
    assert r.method == "fixed" and r.initialization.method == "fixed" and r.iterations == 0
    for k, T in truth.items():
        assert np.array_equal(r.estimates[k].matrix(), T.matrix()), k
    with pytest.raises(ValueError, match="no covariance"):
        r.covariance(next(iter(truth)))
    # the noise estimated at the truth: each component's sigma as the ML fit's (both consistent;
    # the estimates differ by a fraction of a sigma), and near the simulated one
    ml = fit(*(m[k] for k in p.measurements))
    held = {c["name"]: c["sigma"] for c in r.noise.components}
    assert held.keys() == {c["name"] for c in ml.noise.components}
    for c in ml.noise.components:
        assert held[c["name"]] == pytest.approx(c["sigma"], rel=0.05), c["name"]
        if "rot" in c["name"] and "+" not in c["name"]:
            assert held[c["name"]] == pytest.approx(S_ROT, rel=0.7), c["name"]
    assert len(r.residuals.vectors) == 80


def test_noise_at_the_ml_estimate_is_the_ml_fits_and_outliers_are_left_out(rng):
    p, m = _noisy(random_problem, 150, rng)
    B = m["B"].copy()
    bad = np.arange(0, 150, 15)                     # 10 gross outliers
    for i in bad:
        B[i] = B[i] @ gtsam.Pose3.Expmap(np.r_[0.2, 0.0, 0.0, 0.05, 0.0, 0.0]).matrix()
    ml = axbycz.calibrate(m["A"], B, m["C"])
    held = axbycz.calibrate(m["A"], B, m["C"], guess=ml.estimates, method="fixed")
    assert set(held.outliers) == set(ml.outliers) >= set(bad)
    assert not held.diagnostics.used[bad].any()
    for pose in "ABC":
        a = ml.noise.pose_covariances(("A", "B", "C"))[pose]
        b = held.noise.pose_covariances(("A", "B", "C"))[pose]
        np.testing.assert_allclose(np.sqrt(np.diag(b)), np.sqrt(np.diag(a)), rtol=0.02)
    # robust=None keeps them: the noise then holds the outliers (far above the simulated)
    kept = axbycz.calibrate(m["A"], B, m["C"], guess=ml.estimates, method="fixed", robust=None)
    assert kept.diagnostics.used.all()
    assert np.sqrt(kept.noise.pose_covariances(("B",))["B"][0, 0]) > 5 * S_ROT


def test_a_held_calibration_that_is_off_shows_as_noise_and_beyond_plausible_is_refused(rng):
    p = random_problem(60, rng)
    cov = isotropic_covariance(1e-4, 1e-4)
    m = p.noisy({k: cov for k in "ABC"}, rng)
    ml = axbycz.calibrate(m["A"], m["B"], m["C"])
    sigma = lambda r: {c["name"]: c["sigma"] for c in r.noise.components}

    def moved(rad, metres):
        g = {k: gtsam.Pose3(T) for k, T in p.truth.items()}
        g["Y"] = g["Y"].compose(gtsam.Pose3.Expmap(np.r_[0.0, rad, 0.0, metres, 0.0, 0.0]))
        return g
    # Y off by 5.7 deg / 30 mm: within plausible sensor noise, so it shows as noise (compare)
    off = axbycz.calibrate(m["A"], m["B"], m["C"], guess=moved(0.1, 0.03), method="fixed")
    assert sigma(off)["B rot"] > 20 * sigma(ml)["B rot"]
    assert sigma(off)["A+B+C tra"] > 20 * sigma(ml)["A+B+C tra"]
    # Y off by 57 deg / 0.3 m: no plausible noise fits; the held estimates are named, no mistake
    # in the data is looked for
    with pytest.raises(ImplausibleDataError, match="do not fit the held estimates") as exc:
        axbycz.calibrate(m["A"], m["B"], m["C"], guess=moved(1.0, 0.3), method="fixed")
    assert exc.value.findings and exc.value.cause is None
    assert ml.converged                                   # the data themselves are fine


@pytest.mark.parametrize("kw, message", [
    ({"guess": None}, r"give guess with X, Y, Z \(X, Y, Z missing\)"),
    ({"guess": "XY"}, r"\(Z missing\)"),
    ({"scale": "estimate"}, "a scale or time shift would have to be estimated"),
    ({"placement": "labels"}, "placement= groups it is not supported"),
])
def test_fixed_refuses_what_it_cannot_hold(kw, message, rng):
    p, m = _noisy(random_problem, 30, rng)
    kw = dict(kw)
    truth = {k: gtsam.Pose3(T) for k, T in p.truth.items()}
    if kw.get("guess") == "XY":
        kw["guess"] = {k: truth[k] for k in "XY"}
    elif "guess" not in kw:
        kw["guess"] = truth
    if kw.get("placement") == "labels":
        kw["placement"] = np.repeat([0, 1], 15)
    with pytest.raises(ValueError, match=message):
        axbycz.calibrate(m["A"], m["B"], m["C"], method="fixed", **kw)


def test_cli_fixed_holds_the_given_poses(tmp_path, capsys):
    data = tmp_path / "data.csv"
    assert main(["simulate", "--n", "40", "--noise", "medium", "--seed", "3", "--out", str(data)]) == 0
    truth = json.loads((tmp_path / "data.truth.json").read_text())
    args = []
    for k in "XYZ":
        T = gtsam.Pose3(np.array(truth[k]))
        q = T.rotation().toQuaternion()
        args.append(f"--guess-{k}=" + ",".join(f"{v:.12g}" for v in (*T.translation(), q.x(), q.y(), q.z(), q.w())))
    out = tmp_path / "r.json"
    assert main(["calibrate", str(data), "--method", "fixed", "--out", str(out), *args]) == 0
    stored = json.loads(out.read_text())
    assert stored["method"] == "fixed" and stored["X"]["covariance"] is None
    np.testing.assert_allclose(np.array(stored["Y"]["matrix"]), np.array(truth["Y"]), atol=1e-9)
    capsys.readouterr()
    assert main(["calibrate", str(data), "--method", "fixed", "--out", str(tmp_path / "r2.json")]) == 2
    assert "give guess with X, Y, Z" in capsys.readouterr().err
    assert not (tmp_path / "r2.json").exists()


def test_online_epochs_estimate_the_noise_at_isam2s_estimate(rng):
    p, m = _noisy(random_problem, 200, rng)
    oc = OnlineCalibration()
    for i in range(200):
        oc.add(m["A"][i], m["B"][i], m["C"][i])
    assert oc.last_result is not None and oc.last_result.method == "fixed"
    assert oc.last_result.noise.sigma_rot_rad == pytest.approx(S_ROT, rel=0.2)
