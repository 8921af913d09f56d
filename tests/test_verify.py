"""Does a calibration still hold (axbycz.verify, axbycz verify): its false alarms at the stated
level on new captures of the same cell, a knocked camera found and named, the command's exit codes."""
import json

import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.io.pose_files import _csv_text, pose_columns, write_atomic, xyzq_from_matrix
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.protocols import eye_in_hand

COV_A, COV_B = isotropic_covariance(np.radians(0.02), 2e-4), isotropic_covariance(np.radians(0.05), 5e-4)
#: the camera knocked on its mount: 1 deg about its x axis, 2 mm along its y
KNOCK = gtsam.Pose3.Expmap(np.r_[np.radians(1.0), 0, 0, 0, 0.002, 0]).matrix()


def _captures(rng, n, X=None, Y=None):
    """(A, B, X, Y): n noisy captures of a camera on a flange looking at a fixed target."""
    p = eye_in_hand(rng, n)
    X = p.truth["X"] if X is None else X
    Y = p.truth["Y"] if Y is None else Y
    B = p.measurements["B"]
    A = Y @ np.linalg.inv(B) @ np.linalg.inv(X)
    return gaussian_noise(A, COV_A, rng), gaussian_noise(B, COV_B, rng), X, Y


def test_false_alarms_at_the_stated_level_and_a_knocked_camera_named():
    """60 calibrations (30 captures, noise estimated), each verified on 6 new captures of the same
    cell at alpha = 0.01: at most 4 false alarms (binomial, P(5 or more) = 3e-4 at the level);
    with the camera knocked by 1 deg / 2 mm, every one found and X named as what moved."""
    false, named = 0, 0
    for seed in range(60):
        rng = np.random.default_rng(100 + seed)
        A, B, X, Y = _captures(rng, 30)
        r = axbycz.robot_world(A, B)
        v = axbycz.verify(r, *_captures(rng, 6, X, Y)[:2], alpha=0.01)
        false += not v.holds
        if seed < 20:
            k = axbycz.verify(r, *_captures(rng, 6, X @ KNOCK, Y)[:2], alpha=0.01)
            moved = [m["unknown"] for m in k.moved if m["moved"]]
            named += (not k.holds) and moved == ["X"]
            assert abs(k.moved[0]["rot_deg"] - 1.0) < 5 * k.moved[0]["sigma_rot_deg"] + 0.05
            # the move asked for is the knock itself (new X = old X Exp(shift)), sign included
            assert np.dot(k.moved[0]["shift"][:3], [1, 0, 0]) > 0.8 * np.radians(1.0)
    assert false <= 4, false
    assert named == 20, named


def test_given_noise_is_needed_where_the_result_had_it_given():
    rng = np.random.default_rng(3)
    A, B, X, Y = _captures(rng, 20)
    r = axbycz.robot_world(A, B, cov_A=COV_A, cov_B=COV_B)
    A2, B2, _, _ = _captures(rng, 5, X, Y)
    with pytest.raises(ValueError, match="cov_A"):
        axbycz.verify(r, A2, B2)
    v = axbycz.verify(r, A2, B2, cov_A=COV_A, cov_B=COV_B)
    assert v.holds and "chi2" in str(v) and v.dof == 30
    with pytest.raises(ValueError, match="at least 3"):
        axbycz.verify(r, A2[:2], B2[:2], cov_A=COV_A, cov_B=COV_B)


def _write(path, A, B):
    write_atomic(str(path), _csv_text(pose_columns("A") + pose_columns("B"),
                                      [xyzq_from_matrix(a) + xyzq_from_matrix(b) for a, b in zip(A, B)]))


def test_the_command_says_ok_or_moved_with_its_exit_code(tmp_path, capsys):
    rng = np.random.default_rng(5)
    A, B, X, Y = _captures(rng, 30)
    _write(tmp_path / "old.csv", A, B)
    assert main(["hand-eye", str(tmp_path / "old.csv"), "--out", str(tmp_path / "x.json"), "--quiet"]) == 0
    _write(tmp_path / "same.csv", *_captures(rng, 6, X, Y)[:2])
    _write(tmp_path / "knocked.csv", *_captures(rng, 6, X @ KNOCK, Y)[:2])
    capsys.readouterr()
    assert main(["verify", str(tmp_path / "x.json"), str(tmp_path / "same.csv")]) == 0
    assert capsys.readouterr().out.startswith("ok: the calibration holds")
    assert main(["verify", str(tmp_path / "x.json"), str(tmp_path / "knocked.csv")]) == 6
    out = capsys.readouterr().out
    assert out.startswith("MOVED: ") and "X moved by" in out
    _write(tmp_path / "two.csv", *_captures(rng, 2, X, Y)[:2])
    assert main(["verify", str(tmp_path / "x.json"), str(tmp_path / "two.csv")]) == 2
    assert "at least 3" in capsys.readouterr().err
    assert json.load(open(tmp_path / "x.json"))["problem"] == "AXB=Y"


def test_an_online_calibration_says_when_it_drifts_from_its_reference():
    """OnlineCalibration(reference=...): no drift on new captures of the same cell (20 runs at
    level 0.01: at most 2 false alarms, binomial P(3 or more) = 1e-3); the camera knocked by
    1 deg / 2 mm: a drift warning naming X in every one of 5 runs."""
    from axbycz.online.online_calibration import OnlineCalibration
    false, named = 0, 0
    for seed in range(20):
        rng = np.random.default_rng(300 + seed)
        A, B, X, Y = _captures(rng, 30)
        ref = axbycz.calibrate_axyb(A, np.linalg.inv(B))          # AX=YB: A X = Y B^-1 (B: target in camera)
        for knocked in ((False, True) if seed < 5 else (False,)):
            A2, B2, _, _ = _captures(rng, 40, X @ KNOCK if knocked else X, Y)
            oc = OnlineCalibration("AX=YB", reference=ref, drift_alpha=0.01, chunk=10)
            oc.add(A2, np.linalg.inv(B2))
            oc.flush()
            d = oc.drift
            if knocked:
                named += d is not None and d.code == "drift" and "X by" in d
                if seed == 0:
                    assert any(getattr(w, "code", "") == "drift" for w in oc.result().warnings)
            else:
                false += d is not None
    assert false <= 2, false
    assert named == 5, named
    with pytest.raises(ValueError, match="another problem"):
        OnlineCalibration("AXB=YCZ", reference=ref)


def test_a_pose_whose_noise_was_given_must_be_given_again():
    rng = np.random.default_rng(6)
    A, B, X, Y = _captures(rng, 25)
    r = axbycz.robot_world(A, B, cov_A=COV_A, cov_B="estimate")         # A given, B estimated
    A2, B2, _, _ = _captures(rng, 5, X, Y)
    with pytest.raises(ValueError, match="noise of A was given"):
        axbycz.verify(r, A2, B2)
    assert axbycz.verify(r, A2, B2, cov_A=COV_A).holds
