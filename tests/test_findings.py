"""Findings as data (axbycz.findings): the kind, the quantities and the fix as option -> value,
rendered in Python's words (keyword arguments) by the library and in flags by the command line,
from one place."""
import pickle

import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.findings import Finding, Fix, in_words
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.synthetic import random_axyb_problem


def test_a_fix_in_each_audiences_words():
    assert Fix("covariance", "sandwich").words() == "covariance='sandwich'"
    assert Fix("covariance", "sandwich").words("cli") == "--covariance sandwich"
    assert Fix("noise_model", "camera").words("cli") == "--noise-model camera"
    assert Fix("max_iterations", ...).words() == "max_iterations"
    assert Fix("max_iterations", ...).words("cli") == "--max-iterations"
    assert Fix("check_plausibility", False).words("cli") == "--no-plausibility"
    assert "cov_<pose>='estimate'" in Fix("noise", "estimate").words()
    assert "leave out --noise" in Fix("noise", "estimate").words("cli")
    assert Fix("hold", {"X": {"tz": 0.1}}, python="P", cli="C").words("cli") == "C"
    with pytest.raises(ValueError):
        Fix("scale", "estimate").words("matlab")


def test_a_finding_is_its_python_text_with_its_data():
    f = Finding("{pose} looks off by {ms:+.3g} ms; use {fix}", kind="warning", code="clock-offset",
                fixes=(Fix("time_offset", "estimate"),), pose="A", ms=12.345)
    assert f == "A looks off by +12.3 ms; use time_offset='estimate'" and isinstance(f, str)
    assert f.words("cli") == "A looks off by +12.3 ms; use --time-offset estimate"
    assert (f.kind, f.code, f.quantities["ms"]) == ("warning", "clock-offset", 12.345)
    g = pickle.loads(pickle.dumps(f))                      # process pools and Dask carry results
    assert isinstance(g, Finding) and g.words("cli") == f.words("cli") and g.fixes == f.fixes
    assert in_words("plain text", "cli") == "plain text" and in_words(f, "cli") == f.words("cli")
    with pytest.raises(ValueError):
        Finding("x", kind="hint", code="x")


def _too_noisy_given(tmp_path):
    """Data with 10x less noise than the noise given: the warning names the fix."""
    rng = np.random.default_rng(2)
    p = random_axyb_problem(40, rng)
    c = isotropic_covariance(np.radians(0.01), 5e-5)
    return {m: gaussian_noise(p.measurements[m], c, rng) for m in ("A", "B")}


def test_the_library_says_the_keyword_the_command_line_the_flag(tmp_path, capsys):
    m = _too_noisy_given(tmp_path)
    big = isotropic_covariance(np.radians(0.5), 3e-3)
    r = axbycz.robot_world(m["A"], np.linalg.inv(m["B"]), cov_A=big, cov_B=big)
    w = next(w for w in r.warnings if "far smaller than the given noise" in w)
    assert isinstance(w, Finding) and w.code == "given-noise-too-large"
    assert "cov_<pose>='estimate'" in w and "--noise" not in w
    # the same finding through the command line: in flags, not keywords
    from axbycz.io.pose_files import _csv_text, pose_columns, write_atomic, xyzq_from_matrix
    path = str(tmp_path / "rw.csv")
    write_atomic(path, _csv_text(pose_columns("A") + pose_columns("B"),
                                 [xyzq_from_matrix(a) + xyzq_from_matrix(np.linalg.inv(b)) for a, b in zip(m["A"], m["B"])]))
    capsys.readouterr()
    assert main(["robot-world", path, "--noise", "A=0.5,3;B=0.5,3"]) == 0
    out = capsys.readouterr()
    text = out.out + out.err
    assert "far smaller than the given noise" in text
    assert "leave out --noise" in text and "cov_<pose>" not in text


def test_the_verdict_comes_first_in_the_report_and_the_result_file(tmp_path, capsys):
    """Issue 35 item 4: one line first, each unknown's 3-sigma bound in its worst direction and
    'data OK', or 'check:' with the first warning in the reader's words."""
    from axbycz.report.text_report import format_report
    from axbycz.result import verdict
    m = _too_noisy_given(tmp_path)
    good = axbycz.robot_world(m["A"], np.linalg.inv(m["B"]))
    v = verdict(good)
    C = good.covariance("X")
    assert abs(v["unknowns"]["X"]["trans_mm"] - 3e3 * np.sqrt(np.linalg.eigvalsh(C[3:, 3:])[-1])) < 1e-9
    assert v["data_ok"] and format_report(good).splitlines()[1].startswith("Verdict: X known to ")
    assert format_report(good).splitlines()[1].endswith("data OK")
    big = isotropic_covariance(np.radians(0.5), 3e-3)
    bad = axbycz.robot_world(m["A"], np.linalg.inv(m["B"]), cov_A=big, cov_B=big)
    line = format_report(bad, audience="cli").splitlines()[1]
    assert "check: residuals are far smaller" in line and "--noise" in line
    assert not verdict(bad)["data_ok"]


def test_three_poses_for_two_unknowns_are_warned_with_what_more_would_give():
    """Issue 35 item 8: 3 poses for X and Y (12 parameters, 6 residual dof) with 1 mm / 0.05 deg
    noise given were accepted silently; now a warning says a bad pose cannot be told from noise
    and how many poses would let the checks see one; 10 poses are not warned."""
    from axbycz.sim.protocols import eye_in_hand
    rng = np.random.default_rng(1)
    c = isotropic_covariance(np.radians(0.05), 1e-3)
    for n, warned in ((3, True), (10, False)):
        p = eye_in_hand(rng, n)
        r = axbycz.robot_world(gaussian_noise(p.measurements["A"], c, rng), gaussian_noise(p.measurements["B"], c, rng),
                               cov_A=c, cov_B=c)
        few = [w for w in r.warnings if getattr(w, "code", "") == "few-measurements"]
        assert bool(few) == warned, r.warnings
        if warned:
            assert "capture at least 4 (1 more)" in few[0]


def test_a_result_with_findings_is_written_as_plain_text_in_yaml_and_json(tmp_path):
    """Findings are str subclasses: the result file holds their text (YAML's safe dumper takes no
    subclass of str)."""
    pytest.importorskip("yaml")
    import json
    from axbycz.io.result_files import load_result, result_to_dict, save_result
    m = _too_noisy_given(tmp_path)
    big = isotropic_covariance(np.radians(0.5), 3e-3)
    r = axbycz.robot_world(m["A"], np.linalg.inv(m["B"]), cov_A=big, cov_B=big)
    assert any(isinstance(w, Finding) for w in r.warnings)
    for ext in ("yaml", "json"):
        path = str(tmp_path / f"r.{ext}")
        save_result(path, result_to_dict(r))
        stored = load_result(path)
        assert any("far smaller than the given noise" in w for w in stored.data["warnings"])
        assert type(stored.data["verdict"]["first_warning"]) is str
    assert json.loads(open(tmp_path / "r.json").read())["verdict"]["data_ok"] is False
