"""Correspondence-free AXB=YCZ (axbycz.engine.correspondence): the screw invariants, the runs with one
arm still, the pairing recovered on Ma et al.'s protocol, the diagnosis that offers it, the CLI
and bad input."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.engine.correspondence import recover_pairing, screw_invariants, still_runs
from axbycz.errors import ImplausibleDataError
from axbycz.sim.noise import paper_noise
from axbycz.sim.protocols import one_arm_still
from axbycz.sim.synthetic import random_pose, random_problem


def _capture(seed: int, level: str = "high"):
    rng = np.random.default_rng(seed)
    p = one_arm_still(rng, trials=6, per_trial=50)
    noise = paper_noise(level)
    m = {k: noise[k].apply(v, rng) for k, v in p.measurements.items()}
    return p, m, p.info["trial"], rng


def _scrambled(B, trial, fraction, rng):
    """B with ``fraction`` of each group's rows permuted among themselves (Ma et al.'s protocol)."""
    out = B.copy()
    for g in np.unique(trial):
        idx = np.flatnonzero(trial == g)
        sub = rng.choice(idx, int(round(fraction * len(idx))), replace=False)
        out[sub] = B[rng.permutation(sub)]
    return out


def test_screw_invariants_are_conjugation_invariant():
    rng = np.random.default_rng(0)
    T = np.array([random_pose(rng) for _ in range(20)])
    M = random_pose(rng)
    np.testing.assert_allclose(screw_invariants(np.linalg.inv(M) @ T @ M), screw_invariants(T), atol=1e-10)


def test_still_runs_are_read_from_the_data():
    p, m, trial, _ = _capture(1)
    assert np.array_equal(still_runs(m["A"], m["C"]), trial)
    q = random_problem(60, np.random.default_rng(2))
    assert still_runs(q.measurements["A"], q.measurements["C"]) is None


def test_pairing_of_data_in_order_is_kept():
    p, m, trial, _ = _capture(3)
    A2, C2, d = recover_pairing(m["A"], m["B"], m["C"], trial)
    assert d["reassigned"] == 0 and np.array_equal(A2, m["A"]) and np.array_equal(C2, m["C"])
    assert d["still"] == {0: "A", 1: "C", 2: "A", 3: "C", 4: "A", 5: "C"}


def test_scrambled_groups_are_paired_back():
    p, m, trial, rng = _capture(4)
    B = _scrambled(m["B"], trial, 1.0, rng)
    A2, C2, d = recover_pairing(m["A"], B, m["C"], trial)
    # the truth: B row i holds the record that the permutation moved there
    exact = {"A": np.linalg.inv(p.truth["X"]) @ np.linalg.inv(A2) @ p.truth["Y"] @ C2 @ p.truth["Z"]}
    ang = [np.linalg.norm(gtsam.Pose3.Logmap(gtsam.Pose3(b).between(gtsam.Pose3(e)))[:3])
           for b, e in zip(B, exact["A"])]
    assert np.max(ang) < np.radians(1.0) and d["reassigned"] > 250


@pytest.mark.slow
def test_ma_protocol_scrambled_within_2x_of_the_paired_fit():
    """Ma et al.'s protocol (6 trials of 50, one arm still in each, Table I high noise): the
    error with 0% of each group scrambled is the paired fit's, at 50% and 100% within 2x of it
    (RMS over 8 captures, every unknown's rotation and translation)."""
    errs: dict = {"paired": [], 0.0: [], 0.5: [], 1.0: []}
    for s in range(8):
        p, m, trial, rng = _capture(100 + s)

        def err(r):
            return np.concatenate([gtsam.Pose3.Logmap(gtsam.Pose3(p.truth[u]).between(r.estimates[u])) for u in "XYZ"])
        paired = axbycz.calibrate(m["A"], m["B"], m["C"])
        errs["paired"].append(err(paired))
        for frac in (0.0, 0.5, 1.0):
            B = _scrambled(m["B"], trial, frac, rng)
            r = axbycz.calibrate(m["A"], B, m["C"], correspondence="unknown", groups=trial)
            errs[frac].append(err(r))
            if frac == 0.0:
                for u in "XYZ":
                    np.testing.assert_allclose(r.estimates[u].matrix(), paired.estimates[u].matrix(), atol=1e-12)
    rms = {k: np.sqrt(np.mean(np.array(v).reshape(len(v), 6, 3) ** 2, axis=(0, 2))) for k, v in errs.items()}
    for frac in (0.5, 1.0):
        assert np.all(rms[frac] <= 2.0 * rms["paired"]), (frac, rms[frac] / rms["paired"])


@pytest.mark.slow
def test_the_diagnosis_offers_the_mode_and_the_fix_works():
    p, m, trial, rng = _capture(5, "medium")
    B = _scrambled(m["B"], trial, 1.0, rng)
    with pytest.raises(ImplausibleDataError, match="correspondence='unknown'") as exc:
        axbycz.calibrate(m["A"], B, m["C"])
    assert exc.value.cause == "correspondence unknown"
    r = axbycz.calibrate(m["A"], B, m["C"], correspondence="unknown")          # runs read from the data
    assert "read from the data" in r.notes[0] and r.correspondence["reassigned"] > 250
    assert np.linalg.norm(gtsam.Pose3.Logmap(gtsam.Pose3(p.truth["X"]).between(r.X))[3:]) < 2e-3


def test_per_record_covariances_follow_the_pairing():
    p, m, trial, rng = _capture(6, "medium")
    B = _scrambled(m["B"], trial, 1.0, rng)
    n = len(B)
    cov_C = np.array([np.eye(6) * (1e-8 * (1 + k % 3)) for k in range(n)])
    cov = dict(cov_A=np.eye(6) * 1e-8, cov_B=np.eye(6) * 4e-8, cov_C=cov_C)
    r = axbycz.calibrate(m["A"], B, m["C"], correspondence="unknown", groups=trial, **cov)
    rows = r.correspondence["rows"]
    ref = axbycz.calibrate(m["A"][rows["A"]], B, m["C"][rows["C"]], cov_A=cov["cov_A"], cov_B=cov["cov_B"],
                           cov_C=cov_C[rows["C"]])
    np.testing.assert_allclose(r.X.matrix(), ref.X.matrix(), atol=1e-12)


def test_bad_input_is_named():
    p, m, trial, _ = _capture(7, "low")
    A, B, C = m["A"], m["B"], m["C"]
    with pytest.raises(ValueError, match="correspondence must be one of"):
        axbycz.calibrate(A, B, C, correspondence="maybe")
    with pytest.raises(ValueError, match="one label per record"):
        axbycz.calibrate(A, B, C, correspondence="unknown", groups=trial[:-1])
    with pytest.raises(ValueError, match="at least 3"):
        axbycz.calibrate(A, B, C, correspondence="unknown", groups=np.r_[trial[:-2], 9, 9])
    with pytest.raises(ValueError, match="groups= labels the records"):
        axbycz.calibrate(A, B, C, groups=trial)
    q = random_problem(40, np.random.default_rng(8)).measurements
    with pytest.raises(ValueError, match="do not form runs"):
        axbycz.calibrate(q["A"], q["B"], q["C"], correspondence="unknown")


@pytest.mark.slow
def test_cli_correspondence_unknown(tmp_path, capsys):
    from axbycz.cli import main
    from axbycz.io.pose_files import xyzq_from_matrix
    from axbycz.io.result_files import load_result

    p, m, trial, rng = _capture(9, "medium")
    B = _scrambled(m["B"], trial, 1.0, rng)
    path, out = str(tmp_path / "arms.csv"), str(tmp_path / "r.json")
    cols = [f"{P}_{c}" for P in "ABC" for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    with open(path, "w") as f:
        f.write(",".join(cols + ["trial"]) + "\n")
        for i in range(len(B)):
            vals = xyzq_from_matrix(m["A"][i]) + xyzq_from_matrix(B[i]) + xyzq_from_matrix(m["C"][i])
            f.write(",".join(repr(float(v)) for v in vals) + f",t{trial[i]}\n")
    assert main(["calibrate", path, "--quiet", "--out", out]) == 5
    assert "--correspondence unknown" in capsys.readouterr().err
    assert main(["calibrate", path, "--correspondence", "unknown", "--group-column", "trial", "--quiet",
                 "--out", out]) == 0
    stored = load_result(out)
    assert stored.data["correspondence"]["reassigned"] > 250
    assert np.linalg.norm(gtsam.Pose3.Logmap(gtsam.Pose3(p.truth["X"]).between(stored.X))[3:]) < 2e-3
    assert main(["calibrate", path, "--group-column", "trial", "--out", out]) == 2
    assert "--correspondence unknown" in capsys.readouterr().err


def test_moment_estimator_is_exact_and_the_assignment_beats_it_on_ma_protocol():
    """The comparison the mode was chosen by: Ma et al.'s family of moment estimators (means
    and covariances on SE(3) per group, axbycz.sim.moments) recovers X, Y, Z exactly from
    noise-free groups without any pairing; on their protocol fully scrambled (Table I high) the
    recovered pairing with the paired fit is far more accurate (measured: rotation RMS 0.02-0.04
    deg against 0.6-1.2 deg, Y translation 0.6 mm against 23 mm)."""
    from axbycz.sim.moments import moment_axbycz

    p = one_arm_still(np.random.default_rng(0))
    m = p.measurements
    est = moment_axbycz(m["A"], m["B"], m["C"], p.info["trial"])
    for u in "XYZ":
        np.testing.assert_allclose(gtsam.Pose3.Logmap(gtsam.Pose3(p.truth[u]).between(est[u])), 0, atol=1e-9)
    err = {"moments": [], "assignment": []}
    for s in range(4):
        p, m, trial, rng = _capture(100 + s)
        B = _scrambled(m["B"], trial, 1.0, rng)
        found = {"moments": moment_axbycz(m["A"], B, m["C"], trial),
                 "assignment": axbycz.calibrate(m["A"], B, m["C"], correspondence="unknown", groups=trial).estimates}
        for k, e in found.items():
            xi = [gtsam.Pose3.Logmap(gtsam.Pose3(p.truth[u]).between(e[u])) for u in "XYZ"]
            err[k].append([[np.linalg.norm(x[:3]), np.linalg.norm(x[3:])] for x in xi])
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in err.items()}     # (unknown, rot / trans)
    assert np.all(rms["assignment"] < rms["moments"]), rms
    assert np.all(rms["assignment"][:, 0] < 0.1 * rms["moments"][:, 0]), rms      # rotations: 10x and more
    with pytest.raises(ValueError, match="groups with arm 1 still and groups with arm 2 still"):
        moment_axbycz(m["A"][:50], m["B"][:50], m["C"][:50], trial[:50])


@pytest.mark.slow
def test_records_the_invariants_cannot_place_leave_an_honest_fit():
    """Noise 20x Table I high (B 4 deg / 20 mm half-widths): the invariants no longer place
    every record; those left unplaced are outliers of the paired fit, and the covariance of what
    remains is as honest as the fit on the true pairing (mean NEES of X, Y, Z within 1.3x of it,
    over 6 captures fully scrambled), so no separate covariance of the pairing is needed there."""
    from axbycz.engine.metrics import nees
    from axbycz.presets import paper_half_widths
    from axbycz.sim.noise import UniformNoise

    hw = paper_half_widths("high")
    flagged, ne, ne_paired = [], [], []
    for s in range(6):
        rng = np.random.default_rng(200 + s)
        p = one_arm_still(rng)
        m = {k: UniformNoise(20 * hw[k][0], 20 * hw[k][1]).apply(v, rng) for k, v in p.measurements.items()}
        trial = p.info["trial"]
        r = axbycz.calibrate(m["A"], _scrambled(m["B"], trial, 1.0, rng), m["C"], correspondence="unknown",
                             groups=trial)
        paired = axbycz.calibrate(m["A"], m["B"], m["C"])
        flagged.append(len(r.outliers))
        ne.append(np.mean([nees(r.estimates[k], p.truth[k], r.covariance(k)) for k in "XYZ"]))
        ne_paired.append(np.mean([nees(paired.estimates[k], p.truth[k], paired.covariance(k)) for k in "XYZ"]))
    assert min(flagged) > 5, flagged                   # the pairing is not recovered in full
    assert np.mean(ne) <= 1.3 * np.mean(ne_paired), (np.mean(ne), np.mean(ne_paired))


@pytest.mark.slow
def test_a_pairing_that_cannot_be_recovered_is_refused_as_the_modes():
    """Noise 30x Table I high, each group fully scrambled: the invariants cannot tell the records
    apart, the fit on the pairing they give is implausible, and the refusal says so as the mode's
    (the pairing, larger motions or stamps), keeping the findings.  Nothing correspondence-free
    is determined there: Ma et al.'s moments are degrees off (measured 8-67 deg over 6 captures),
    and a bootstrap over records cannot tell (resampling B and the moving arm apart changes
    their spreads: measured sigmas of 90-140 deg against errors of 0.3-3 deg at Table I high,
    so it is not offered).  The same records in order calibrate."""
    from axbycz.presets import paper_half_widths
    from axbycz.sim.moments import moment_axbycz
    from axbycz.sim.noise import UniformNoise

    hw = paper_half_widths("high")
    rng = np.random.default_rng(200)
    p = one_arm_still(rng)
    m = {k: UniformNoise(30 * hw[k][0], 30 * hw[k][1]).apply(v, rng) for k, v in p.measurements.items()}
    trial = p.info["trial"]
    B = _scrambled(m["B"], trial, 1.0, rng)
    with pytest.raises(ImplausibleDataError, match="correspondence='unknown'") as info:
        axbycz.calibrate(m["A"], B, m["C"], correspondence="unknown", groups=trial)
    msg = str(info.value)
    assert "re-paired" in msg and "larger motions" in msg and "time stamps" in msg
    assert "No rigid loop fits" not in msg and info.value.findings
    est = moment_axbycz(m["A"], B, m["C"], trial)
    assert min(np.degrees(np.linalg.norm(gtsam.Pose3.Logmap(gtsam.Pose3(p.truth[u]).between(est[u]))[:3]))
               for u in "XYZ") > 5.0
    r = axbycz.calibrate(m["A"], m["B"], m["C"], correspondence="unknown", groups=trial)
    assert max(np.degrees(np.linalg.norm(gtsam.Pose3.Logmap(gtsam.Pose3(p.truth[u]).between(r.estimates[u]))[:3]))
               for u in "XYZ") < 3.0


@pytest.mark.slow
def test_a_named_mistake_is_kept_in_the_correspondence_free_mode():
    """B inverted as well as scrambled: the refusal names the inversion (a mistake that explains
    the data), not the pairing."""
    p, m, trial, rng = _capture(5)
    B = np.linalg.inv(_scrambled(m["B"], trial, 1.0, rng))
    with pytest.raises(ImplausibleDataError) as info:
        axbycz.calibrate(m["A"], B, m["C"], correspondence="unknown", groups=trial)
    assert info.value.cause == "invert B" and "B looks inverted" in str(info.value)
    assert "re-paired" not in str(info.value)
