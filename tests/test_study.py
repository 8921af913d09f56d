"""Baselines (OpenCV Tsai / Li), noise presets, the study runner on a tiny grid."""
import csv
import io

import numpy as np
import pytest

from axbycz.engine.metrics import pose_errors
from axbycz.sim.baselines import BaselineFailed, three_step, tsai_axxb, two_step, usable_tsai_pairs
from axbycz.sim.noise import PAPER_LEVELS, UniformNoise, inject_outliers, paper_noise
from axbycz.sim.scenario import default_scenario, motion_spread_deg
from axbycz.sim.study import (COLUMNS, DEFAULT_METHODS, METHODS, StudyConfig, format_summary, plot_study,
                              rows_to_csv, run_study, summarize)

cv2 = pytest.importorskip("cv2")


@pytest.fixture(scope="module")
def cell():
    return default_scenario()


def protocols(cell, n, rng):
    dx, dz = cell.sample_fixed(n, rng, "arm1"), cell.sample_fixed(n, rng, "arm2")
    return {k: getattr(dx, k) for k in "ABC"}, {k: getattr(dz, k) for k in "ABC"}


@pytest.mark.parametrize("method", [three_step, two_step])
def test_baselines_recover_noise_free_truth(cell, method):
    rng = np.random.default_rng(0)
    est = method(*protocols(cell, 8, rng))
    for k in "XYZ":
        rot, trans = pose_errors(est[k], cell.truth[k])
        assert rot < 1e-9 and trans < 1e-9, (method.__name__, k, rot, trans)


def test_protocols_hold_one_arm_still(cell):
    rng = np.random.default_rng(1)
    dx, dz = protocols(cell, 5, rng)
    assert np.allclose(dx["C"], dx["C"][0]) and not np.allclose(dx["A"], dx["A"][0])
    assert np.allclose(dz["A"], dz["A"][0]) and not np.allclose(dz["C"], dz["C"][0])


def test_tsai_failure_is_detected_not_silent(cell):
    """Motions whose pairwise rotations all fall outside Tsai's window: refused, not identity."""
    rng = np.random.default_rng(2)
    q = cell.arm1.random_configurations(1, rng, 0.3)
    qs = q + np.outer(np.arange(5), np.full(cell.arm1.dof, 0.01))      # tiny motions (< 17 deg)
    A = cell.arm1.fk(qs)
    B = np.linalg.inv(cell.X) @ np.linalg.inv(A) @ (A[0] @ cell.X)     # target fixed in base1
    assert usable_tsai_pairs(A) < 2
    with pytest.raises(BaselineFailed, match="Tsai"):
        tsai_axxb(A, B)
    with pytest.raises(BaselineFailed, match="at least 3"):
        tsai_axxb(A[:2], B[:2])


def test_paper_noise_presets_and_equivalent_covariance():
    assert set(PAPER_LEVELS) == {"low", "medium", "high"}
    n = paper_noise("medium")
    np.testing.assert_allclose(np.sqrt(np.diag(n["B"].covariance())[:3]), np.radians(0.1) / 3)
    np.testing.assert_allclose(np.sqrt(np.diag(n["A"].covariance())[3:]), 0.25e-3 / 3)
    assert n["A"] is n["C"]
    rng = np.random.default_rng(3)
    xi = UniformNoise(0.02, 0.004).sample_tangent(200_000, rng)
    assert np.abs(np.linalg.norm(xi[:, :3], axis=1)).max() <= 0.02
    expected = UniformNoise(0.02, 0.004).covariance()
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    assert np.max(np.abs(np.cov(xi.T) - expected) / scale) < 0.02
    with pytest.raises(ValueError, match="unknown noise level"):
        paper_noise("extreme")


def test_outlier_injection(cell):
    rng = np.random.default_rng(4)
    d = cell.sample(20, rng)
    B, idx = inject_outliers(d.B, 0.1, rng)
    assert len(idx) == 2
    changed = np.flatnonzero(np.abs(B - d.B).max(axis=(1, 2)) > 1e-6)
    np.testing.assert_array_equal(changed, idx)


def test_sampled_motions_are_spread(cell):
    d = cell.sample(15, np.random.default_rng(5))
    assert motion_spread_deg(d.A) >= 30 and motion_spread_deg(d.C) >= 30
    assert np.all(cell.arm1.within_limits(d.q1)) and np.all(cell.arm2.within_limits(d.q2))


@pytest.fixture(scope="module")
def tiny():
    cfg = StudyConfig(trials=3, ns=(5, 12), levels=("low", "high"), seed=11, jobs=1, methods=METHODS)
    return cfg, run_study(cfg)


def test_study_rows_and_csv(tiny):
    cfg, rows = tiny
    assert len(rows) == 3 * 2 * 2 * 5 * 3
    text = rows_to_csv(rows)
    reader = csv.DictReader(io.StringIO(text))
    assert tuple(reader.fieldnames) == COLUMNS
    got = list(reader)
    assert {r["method"] for r in got} == {"mle", "mle_estimated", "linear", "two_step", "three_step"}
    # N = 5 splits 3 + 2: the non-simultaneous methods cannot run and say so
    assert all(int(r["failed"]) == 1 for r in got if r["n"] == "5" and r["method"] in ("two_step", "three_step"))
    assert all(int(r["failed"]) == 0 for r in got if r["method"] in ("mle", "mle_estimated", "linear"))
    ok = [r for r in rows if not r["failed"]]
    assert all(r["crlb_rot_deg"] > 0 and r["rot_err_deg"] >= 0 for r in ok)


def test_study_is_reproducible_and_independent_of_jobs(tiny):
    cfg, rows = tiny
    cfg2 = StudyConfig(trials=3, ns=(5, 12), levels=("low", "high"), seed=11, jobs=2, methods=METHODS)
    rows2 = run_study(cfg2)
    key = lambda r: (r["method"], r["level"], r["n"], r["trial"], r["unknown"])
    a = {key(r): (r["rot_err_deg"], r["trans_err_mm"]) for r in rows}
    b = {key(r): (r["rot_err_deg"], r["trans_err_mm"]) for r in rows2}
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(a[k], b[k], equal_nan=True)


@pytest.mark.slow
def test_summary_and_plot(tiny, tmp_path):
    _, rows = tiny
    s = summarize(rows)
    # every cell is the RMS over its rows (failed trials out of the errors, in the count)
    for c in s:
        rs = [r for r in rows if (r["method"], r["level"], r["n"], r["unknown"]) ==
              (c["method"], c["level"], c["n"], c["unknown"])]
        ok = [r for r in rs if not r["failed"]]
        assert c["trials"] == len(rs) and c["failed"] == len(rs) - len(ok)
        if ok:
            rms = np.sqrt(np.mean([r["rot_err_deg"] ** 2 for r in ok]))
            bound = np.sqrt(np.mean([r["crlb_rot_deg"] ** 2 for r in rs]))
            assert c["ratio_rot"] == pytest.approx(rms / bound, rel=1e-12)
    assert "RMS" in format_summary(s)
    png = tmp_path / "fig.png"
    plot_study(rows, str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_config():
    with pytest.raises(ValueError, match="unknown method"):
        StudyConfig(methods=("mle", "magic"))
    assert StudyConfig().methods == DEFAULT_METHODS and "mle_estimated" in METHODS
    with pytest.raises(ValueError, match="unknown level"):
        StudyConfig(levels=("loud",))
