"""The axbycz command: round trip, report, exit codes, untouched outputs on failure."""
import json
import subprocess
import sys

import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.io.result_files import load_result
from axbycz.engine.metrics import tangent_error


def run(*argv, capsys=None):
    code = main([str(a) for a in argv])
    return code


@pytest.fixture
def dataset(tmp_path):
    out = tmp_path / "data.csv"
    assert run("simulate", "--n", 40, "--noise", "medium", "--seed", 3, "--out", out) == 0
    return out


def test_round_trip_within_three_sigma(tmp_path, dataset, capsys):
    res = tmp_path / "result.json"
    assert run("calibrate", dataset, "--out", res, "--noise", "medium") == 0
    text = capsys.readouterr().out
    assert "X  flange1 -> sensor" in text and "3-sigma" in text and "Residuals per measurement" in text
    stored = load_result(str(res))
    truth = json.loads((tmp_path / "data.truth.json").read_text())
    for k in "XYZ":
        xi = tangent_error(stored.pose(k), np.array(truth[k]))
        sig = np.sqrt(np.diag(stored.covariance(k)))
        assert np.all(np.abs(xi) < 3 * sig + 1e-12), (k, xi / sig)
    d = stored.data
    for key in ("X", "Y", "Z", "joint_covariance", "covariance_convention", "residuals", "method",
                "initialization", "iterations", "converged", "n_measurements", "version", "input_sha256"):
        assert key in d, key
    for key in ("matrix", "translation_m", "quaternion_xyzw", "covariance", "sigma_rot_deg", "sigma_trans_mm"):
        assert key in d["X"], key
    assert np.array(d["joint_covariance"]).shape == (18, 18)
    assert d["n_measurements"] == 40 and d["version"] == axbycz.__version__
    assert "right perturbation" in d["covariance_convention"]
    assert len(d["input_sha256"]) == 64


def test_yaml_mirrors_json(tmp_path, dataset):
    pytest.importorskip("yaml")          # the optional extra 'yaml'
    yml = tmp_path / "result.yaml"
    js = tmp_path / "result.json"
    assert run("calibrate", dataset, "--out", yml) == 0
    assert run("calibrate", dataset, "--out", js) == 0
    a, b = load_result(str(yml)).data, load_result(str(js)).data
    assert set(a) == set(b)
    np.testing.assert_allclose(a["Y"]["matrix"], b["Y"]["matrix"])


def test_joint_readings_round_trip(tmp_path):
    data = tmp_path / "joints.csv"
    assert run("simulate", "--arm1", "ur5", "--arm2", "panda", "--joints", "--encoder-sigma", 0.005,
               "--n", 30, "--noise", "low", "--seed", 1, "--out", data) == 0
    res = tmp_path / "r.json"
    assert run("calibrate", data, "--arm1", "ur5", "--arm2", "panda", "--encoder-sigma", 0.005,
               "--limits", "warn", "--out", res) == 0
    assert load_result(str(res)).data["converged"]
    # the arms' stated accuracy (mm, deg) widens the covariance, and the file records it
    res2 = tmp_path / "r2.json"
    assert run("calibrate", data, "--arm1", "ur5", "--arm2", "panda", "--encoder-sigma", 0.005,
               "--kinematic-sigma", "0.5,0.02", "--limits", "warn", "--out", res2) == 0
    a, b = load_result(str(res)), load_result(str(res2))
    assert b.data["joints"]["kinematic_sigma_mm_deg"] == [0.5, 0.02]
    assert np.trace(b.data["Y"]["covariance"]) > np.trace(a.data["Y"]["covariance"])
    # wrong arm for the column count
    assert run("calibrate", data, "--arm1", "panda", "--arm2", "panda", "--encoder-sigma", 0.005) == 2


def test_json_input_and_linear_method(tmp_path, capsys):
    data = tmp_path / "data.json"
    assert run("simulate", "--n", 20, "--out", data) == 0
    res = tmp_path / "r.json"
    assert run("calibrate", data, "--method", "linear", "--out", res) == 0
    assert load_result(str(res)).data["X"]["covariance"] is None


MALFORMED = {
    "missing_column": ("drop", "B_qw", r"missing column\(s\) B_qw"),
    "non_numeric": ("cell", (3, "A_y", "abc"), r"line 4, column A_y: not a number \('abc'\)"),
    "nan": ("cell", (5, "C_z", "nan"), r"line 6, column C_z: non-finite value"),
    "bad_quaternion": ("cell", (2, "B_qw", "3.0"), r"line 3, columns B_qx..B_qw: quaternion norm"),
    "empty": ("empty", None, r"empty file"),
    "header_only": ("header", None, r"no measurements after the header"),
}


def _corrupt(src, dst, how, arg):
    lines = src.read_text().splitlines()
    header = lines[0].split(",")
    if how == "drop":
        j = header.index(arg)
        lines = [",".join(c for i, c in enumerate(l.split(",")) if i != j) for l in lines]
    elif how == "cell":
        row, col, val = arg
        cells = lines[row].split(",")
        cells[header.index(col)] = val
        lines[row] = ",".join(cells)
    elif how == "empty":
        lines = []
    elif how == "header":
        lines = lines[:1]
    dst.write_text("\n".join(lines) + ("\n" if lines else ""))


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_input_exit_2_and_prior_output_untouched(tmp_path, dataset, case, capsys):
    how, arg, msg = MALFORMED[case]
    bad = tmp_path / "bad.csv"
    _corrupt(dataset, bad, how, arg)
    out = tmp_path / "result.json"
    out.write_text("PRIOR")
    assert run("calibrate", bad, "--out", out) == 2
    err = capsys.readouterr().err
    assert str(bad) in err
    import re
    assert re.search(msg, err), err
    assert out.read_text() == "PRIOR"


def test_too_few_rows_exit_3(tmp_path, dataset, capsys):
    few = tmp_path / "few.csv"
    few.write_text("\n".join(dataset.read_text().splitlines()[:3]) + "\n")
    out = tmp_path / "result.json"
    out.write_text("PRIOR")
    assert run("calibrate", few, "--out", out) == 3
    assert "2 measurement(s) cannot determine" in capsys.readouterr().err
    assert out.read_text() == "PRIOR"


def test_wrong_joint_count_and_missing_options(tmp_path, capsys):
    data = tmp_path / "j.csv"
    assert run("simulate", "--arm1", "ur5", "--arm2", "ur5", "--joints", "--n", 10, "--out", data) == 0
    out = tmp_path / "result.json"
    out.write_text("PRIOR")
    assert run("calibrate", data, "--arm1", "ur5", "--arm2", "panda", "--encoder-sigma", 0.01, "--out", out) == 2
    assert "but panda has 7 joints" in capsys.readouterr().err
    assert out.read_text() == "PRIOR"
    assert run("calibrate", data, "--arm1", "ur5", "--arm2", "ur5") == 2
    assert "--encoder-sigma" in capsys.readouterr().err


def test_degenerate_exit_3(tmp_path, capsys):
    import gtsam
    from axbycz.io.pose_files import write_pose_csv
    from axbycz.sim.synthetic import random_pose
    rng = np.random.default_rng(0)
    X, Y, Z = (random_pose(rng) for _ in range(3))
    def rz(a):
        T = random_pose(rng)
        T[:3, :3] = gtsam.Rot3.Rz(a).matrix()
        return T
    A = np.stack([rz(a) for a in rng.uniform(-3, 3, 10)])
    C = np.stack([rz(a) for a in rng.uniform(-3, 3, 10)])
    B = np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ C @ Z
    path = tmp_path / "deg.csv"
    write_pose_csv(str(path), A, B, C)
    assert run("calibrate", path, "--noise", "B=0.01,0.1") == 3
    err = capsys.readouterr().err
    assert "degenerate data" in err and ("X rotation" in err or "X translation" in err)


def test_measurement_errors_name_the_file_line(tmp_path, capsys):
    """Errors raised by the library for measurement i name the CSV line (i + 2)."""
    data = tmp_path / "j.csv"
    assert run("simulate", "--arm1", "ur5", "--arm2", "panda", "--joints", "--n", 10, "--out", data) == 0
    lines = data.read_text().splitlines()
    cells = lines[4].split(",")
    cells[lines[0].split(",").index("q2_1")] = "3.0"          # beyond panda_joint2's limit
    lines[4] = ",".join(cells)
    data.write_text("\n".join(lines) + "\n")
    assert run("calibrate", data, "--arm1", "ur5", "--arm2", "panda", "--encoder-sigma", 0.01) == 2
    assert "q2[3] (line 5): joint 1 (panda_joint2) = 3 rad is outside" in capsys.readouterr().err


def test_json_non_orthonormal(tmp_path, capsys):
    data = tmp_path / "d.json"
    assert run("simulate", "--n", 8, "--out", data) == 0
    doc = json.loads(data.read_text())
    doc["measurements"][3]["B"][0][0] *= 1.1
    data.write_text(json.dumps(doc))
    assert run("calibrate", data) == 2
    assert "B[3]: rotation is not orthonormal" in capsys.readouterr().err


def test_no_convergence_exit_4_and_prior_output_untouched(tmp_path, dataset, capsys):
    out = tmp_path / "result.json"
    out.write_text("PRIOR")
    # no iteration allowed: the linear start is not the optimum (a truly early stop)
    assert run("calibrate", dataset, "--noise", "high", "--max-iterations", 0, "--out", out) == 4
    assert "did not converge" in capsys.readouterr().err
    assert out.read_text() == "PRIOR"


@pytest.mark.slow
def test_help_everywhere():
    for cmd in ("calibrate", "simulate", "demo", "study"):
        proc = subprocess.run([sys.executable, "-m", "axbycz.cli", cmd, "--help"], capture_output=True, text=True)
        assert proc.returncode == 0 and "example" in proc.stdout


def test_demo_runs(capsys):
    assert run("demo") == 0
    out = capsys.readouterr().out
    assert "Errors against the truth" in out and "NEES" in out


def test_the_hand_eye_demo_runs_on_its_bundled_sample(capsys):
    """``axbycz demo --hand-eye``: one arm, a camera on its flange; X and the target's pose Y
    against the bundled truth, each within 4 of its sigmas (NEES of 6 dof below chi2_6's 99.99%)."""
    assert run("demo", "--hand-eye") == 0
    out = capsys.readouterr().out
    assert "X  flange -> sensor" in out and "Y  base -> target" in out and "Z " not in out
    nees = [float(line.split("NEES")[1].split()[0]) for line in out.splitlines() if "NEES" in line]
    assert len(nees) == 2 and max(nees) < 27.9, out


def test_json_per_measurement_covariances(tmp_path):
    data = tmp_path / "d.json"
    assert run("simulate", "--n", 15, "--noise", "low", "--out", data) == 0
    doc = json.loads(data.read_text())
    for m in doc["measurements"]:
        m["cov_B"] = (np.eye(6) * 1e-8).tolist()
    data.write_text(json.dumps(doc))
    res = tmp_path / "r.json"
    assert run("calibrate", data, "--out", res) == 0
    assert load_result(str(res)).data["noise"]["source"] == "given"
    doc["measurements"][4].pop("cov_B")
    data.write_text(json.dumps(doc))
    assert run("calibrate", data) == 2


def _write(tmp_path, name, m):
    from axbycz.io.pose_files import write_pose_csv
    path = tmp_path / name
    write_pose_csv(str(path), m["A"], m["B"], m["C"])
    return path


@pytest.fixture
def table1_data():
    from axbycz.sim.noise import paper_noise
    from axbycz.sim.scenario import default_scenario
    cell = default_scenario()
    rng = np.random.default_rng(8)
    d = cell.sample(30, rng)
    nz = paper_noise("medium")
    return {k: nz[k].apply(getattr(d, k), rng) for k in "ABC"}


@pytest.mark.slow
def test_bare_cli_on_an_inverted_pose_exits_5_names_it_and_invert_fixes_it(tmp_path, table1_data, capsys):
    m = dict(table1_data, B=np.linalg.inv(table1_data["B"]))
    path = _write(tmp_path, "inv.csv", m)
    out = tmp_path / "r.json"
    out.write_text("PRIOR")
    assert run("calibrate", path, "--out", out) == 5
    err = capsys.readouterr().err
    error = "\n".join(ln for ln in err.splitlines() if ln.startswith("error"))   # not the progress line of a slow run
    assert "B looks inverted" in error and "--invert B" in error and error.count(str(path)) == 1
    assert out.read_text() == "PRIOR"
    assert run("calibrate", path, "--invert", "B", "--out", out) == 0
    assert "B inverted as asked" in capsys.readouterr().out          # a note of the report
    assert "B inverted as asked" in " ".join(load_result(str(out)).data["notes"])
    assert run("calibrate", path, "--invert", "B", "--invert", "B", "--out", out) == 2
    assert "given twice" in capsys.readouterr().err
    assert load_result(str(out)).data["converged"] is True
    assert run("calibrate", path, "--no-plausibility") != 5


def test_bare_cli_too_few_measurements_for_the_noise_exits_3(tmp_path, table1_data, capsys):
    path = _write(tmp_path, "three.csv", {k: v[:3] for k, v in table1_data.items()})
    assert run("calibrate", path) == 3
    assert "degrees of freedom" in capsys.readouterr().err


def test_cli_options_reach_the_result(tmp_path, table1_data, capsys):
    path = _write(tmp_path, "ok.csv", table1_data)
    out = tmp_path / "r.json"
    assert run("calibrate", path, "--covariance", "sandwich", "--robust", "none", "--out", out, "--details") == 0
    d = load_result(str(out)).data
    assert d["covariance_kind"] == "sandwich" and d["robust"] is None
    assert {c["name"] for c in d["noise"]["components"]} >= {"A rot", "A+B+C tra"}
    text = capsys.readouterr().out
    assert "outlier threshold" in text and "noise model adequacy" in text
    assert run("calibrate", path, "--noise-model", "per_axis", "--outlier-alpha", "0.05") == 0
    with pytest.raises(SystemExit) as exc:                         # argparse refuses the choice
        run("calibrate", path, "--invert", "Q")
    assert exc.value.code == 2


@pytest.mark.slow
def test_a_wrong_invert_is_named_as_such(tmp_path, table1_data, capsys):
    """--invert B on correct data: exit 5, the message says B was right and to drop the
    option (not 'pass --invert B'), no output written."""
    path = _write(tmp_path, "ok.csv", table1_data)
    out = tmp_path / "r.json"
    assert run("calibrate", path, "--invert", "B", "--out", out) == 5
    err = capsys.readouterr().err
    assert "drop --invert B" in err and "right as given" in err and "pass --invert" not in err
    assert not out.exists()


def test_every_translation_in_millimetres_is_named(tmp_path, table1_data, capsys):
    """A controller file entirely in millimetres (the flanges metres beyond any reach): the
    units are named, with --units mm, which then calibrates."""
    mm = {k: v.copy() for k, v in table1_data.items()}
    for v in mm.values():
        v[:, :3, 3] *= 1e3
    path = _write(tmp_path, "mm.csv", mm)
    assert run("calibrate", path) == 5
    err = capsys.readouterr().err
    assert "millimetres" in err and "--units mm" in err, err
    assert run("calibrate", path, "--units", "mm") == 0


def test_progress_on_stderr_and_ctrl_c_exits_130(monkeypatch, capsys, tmp_path, dataset):
    """A long call says what runs on stderr (not with --quiet); Ctrl-C is exit 130 with no
    traceback and no output."""
    import time as _time
    import axbycz.cli.common as common
    monkeypatch.setattr(common, "PROGRESS_AFTER", 0.05)
    with common.progress("working", quiet=False):
        _time.sleep(0.2)
    with common.progress("silent", quiet=True):
        _time.sleep(0.2)
    err = capsys.readouterr().err
    assert "axbycz: working: 0 s" in err and "silent" not in err

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(axbycz, "calibrate", interrupted)
    out = tmp_path / "r.json"
    assert run("calibrate", dataset, "--out", out) == 130
    assert "interrupted: no output written" in capsys.readouterr().err and not out.exists()


def test_a_two_arm_file_given_to_hand_eye_is_named(tmp_path, table1_data, capsys):
    """An AXB=YCZ file (arm 2 moving) given to hand-eye: refused as implausible, and the message
    says the file has a second arm's columns and which command takes it."""
    path = _write(tmp_path, "two.csv", table1_data)
    assert run("hand-eye", path) == 5
    err = capsys.readouterr().err
    assert "C columns (a second arm)" in err and "axbycz calibrate" in err, err


@pytest.mark.parametrize("argv, message", [
    (["batch", "x.csv", "--out-dir", "o", "--jobs", "0"], "--jobs: must be >= 1, got 0"),
    (["batch", "x.csv", "--out-dir", "o", "--jobs", "-2"], "--jobs: must be >= 1"),
    (["study", "--jobs", "0"], "--jobs: must be >= 1"),
    (["study", "--trials", "0"], "--trials: must be >= 1"),
    (["plan", "--fov", "400"], "--fov: must be > 0 and < 180, got 400"),
    (["plan", "--max-incidence", "95"], "--max-incidence: must be > 0 and <= 90"),
    (["plan", "--n", "0"], "--n: must be >= 1"),
    (["plan", "--candidates", "-5"], "--candidates: must be >= 1"),
    (["simulate", "--out", "s.csv", "--outliers", "1.5"], "--outliers: must be >= 0 and < 1"),
    (["simulate", "--out", "s.csv", "--seed", "-1"], "--seed: must be >= 0"),
    (["simulate", "--out", "s.csv", "--encoder-sigma", "-1"], "--encoder-sigma: must be > 0"),
    (["calibrate", "x.csv", "--encoder-sigma", "nan"], "--encoder-sigma: must be > 0"),
    (["calibrate", "x.csv", "--kinematic-sigma", "0.1"], "--kinematic-sigma: expected MM,DEG"),
    (["calibrate", "x.csv", "--kinematic-sigma", "0.1,-1"], "--kinematic-sigma: expected MM,DEG"),
    (["calibrate", "x.csv", "--outlier-alpha", "1"], "--outlier-alpha: must be > 0 and < 1"),
    (["calibrate", "x.csv", "--max-iterations", "-1"], "--max-iterations: must be >= 0"),
    (["calibrate", "x.csv", "--stream", "B=b.csv", "--max-gap-periods", "0"], "--max-gap-periods: must be > 0"),
    (["plan", "--n", "abc"], "--n: expected an integer, got 'abc'"),
])
def test_numeric_options_are_checked_with_their_range_at_parse_time(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_options_that_would_be_ignored_are_refused(tmp_path, dataset, capsys):
    assert main(["simulate", "--n", "10", "--encoder-sigma", "0.1", "--out", str(tmp_path / "s.csv")]) == 2
    assert "add --joints" in capsys.readouterr().err and not (tmp_path / "s.csv").exists()
    assert main(["calibrate", str(dataset), "--encoder-sigma", "0.1", "--arm1", "ur5"]) == 2
    assert "--encoder-sigma, --arm1 apply to joint readings" in capsys.readouterr().err
    assert main(["calibrate", str(dataset), "--kinematic-sigma", "0.1,0.01"]) == 2
    assert "--kinematic-sigma applies to joint readings" in capsys.readouterr().err
    assert main(["plan", "--n", "5", "--mount", "eye_to_hand"]) == 2
    assert "--mount is for a fixed target" in capsys.readouterr().err
    assert main(["plan", "--n", "5", "--range", "1.6,0.2"]) == 2
    assert "0 < MIN < MAX" in capsys.readouterr().err


def test_kinematic_sigma_on_pnp_data_uses_the_camera_model_unless_a_model_is_given(tmp_path):
    """calibrate from joint readings with --kinematic-sigma on B from PnP: without --noise-model
    the library chooses (the camera model, noted); --noise-model isotropic keeps the isotropic
    model: the CLI passes the option only when given."""
    from axbycz.io.pose_files import write_joint_csv
    from axbycz.sim.realistic import quantized, realistic_cell

    d = realistic_cell(60, np.random.default_rng(91_000))
    data = tmp_path / "joints.csv"
    write_joint_csv(str(data), quantized(d.q1, 17), d.measured["B"], quantized(d.q2, 17))
    notes = {}
    for which, extra in (("auto", []), ("isotropic", ["--noise-model", "isotropic"])):
        res = tmp_path / f"{which}.json"
        assert run("calibrate", data, "--arm1", "puma560", "--arm2", "puma560", "--encoder-sigma", 0.0008,
                   "--kinematic-sigma", "0.1,0.0057", "--out", res, *extra) == 0
        notes[which] = load_result(str(res)).data["notes"]
    assert any("noise_model='camera'" in n and "estimated in a camera's shape" in n for n in notes["auto"])
    assert not any("estimated in a camera's shape" in n for n in notes["isotropic"])


def test_every_quaternion_written_w_first_is_named_and_the_fix_calibrates(tmp_path, capsys):
    """A file whose exporter wrote every pose's quaternion w first under qx..qw headers: named as
    such (it was the generic 'no rigid loop fits'), and the advised fix (columns P_q1..P_q4,
    --quat-order wxyz) calibrates."""
    import csv as csvmod
    from axbycz.cli import main
    src = tmp_path / "d.csv"
    assert main(["simulate", "--n", "20", "--seed", "3", "--out", str(src)]) == 0
    rows = list(csvmod.reader(open(src)))
    h = rows[0]
    for r in rows[1:]:
        for P in "ABC":
            ix = [h.index(f"{P}_q{c}") for c in "xyzw"]
            vals = [r[i] for i in ix]
            for i, v in zip(ix, [vals[3], vals[0], vals[1], vals[2]]):
                r[i] = v
    bad = tmp_path / "wfirst.csv"
    with open(bad, "w", newline="") as f:
        csvmod.writer(f).writerows(rows)
    capsys.readouterr()
    assert main(["calibrate", str(bad), "--quiet"]) == 5
    assert "Every pose's quaternions (A, B, C) look written w, x, y, z" in capsys.readouterr().err
    fixed = tmp_path / "fixed.csv"
    text = bad.read_text()
    for a, b in (("_qx", "_q1"), ("_qy", "_q2"), ("_qz", "_q3"), ("_qw", "_q4")):
        text = text.replace(a, b)
    fixed.write_text(text)
    assert main(["calibrate", str(fixed), "--quat-order", "wxyz", "--quiet"]) == 0


def test_an_inversion_with_an_equivalent_fix_says_what_the_other_would_mean(tmp_path, capsys):
    """--invert B on a two-arm file: B inverted fits exactly as A and C exchanged would, with X
    and Z exchanged in meaning; the note says so (the wrong one of the two was silent)."""
    from axbycz.cli import main
    from axbycz.io.pose_files import load_dataset, write_pose_csv
    src = tmp_path / "d.csv"
    assert main(["simulate", "--n", "20", "--seed", "3", "--out", str(src)]) == 0
    ds = load_dataset(str(src))
    bad = tmp_path / "binv.csv"
    write_pose_csv(str(bad), ds.poses["A"], np.linalg.inv(ds.poses["B"]), ds.poses["C"])
    out = tmp_path / "r.json"
    capsys.readouterr()
    assert main(["calibrate", str(bad), "--invert", "B", "--quiet", "--out", str(out)]) == 0
    notes = json.loads(out.read_text())["notes"]
    assert any("A and C exchanged instead" in n and "X and Z exchange their meaning" in n for n in notes), notes


def test_a_one_arm_hand_eye_set_from_simulate_calibrates_within_its_sigmas(tmp_path, capsys):
    """The first hand-eye job needs no simulator of one's own: simulate --arm2 none writes a
    camera-on-flange file (A, B) and its truth (X, Y); hand-eye recovers X within its sigmas."""
    data, res = str(tmp_path / "he.csv"), str(tmp_path / "he.json")
    assert run("simulate", "--arm2", "none", "--n", 30, "--seed", 4, "--out", data) == 0
    header = open(data).readline()
    assert "A_x" in header and "B_qw" in header and "C_x" not in header
    truth = json.load(open(tmp_path / "he.truth.json"))
    assert "Z" not in truth and truth["mount"] == "eye_in_hand"
    capsys.readouterr()
    assert run("hand-eye", data, "--truth", str(tmp_path / "he.truth.json"), "--out", res) == 0
    assert "Errors against the truth" in capsys.readouterr().out
    r = load_result(res)
    for k in ("X", "Y"):
        xi = tangent_error(r.estimates[k], np.array(truth[k]))
        assert np.all(np.abs(xi) < 4 * np.sqrt(np.diag(r.covariance(k)))), (k, xi)
    assert run("simulate", "--arm2", "none", "--joints", "--out", str(tmp_path / "j.csv")) == 2


@pytest.mark.parametrize("cmd", ["calibrate", "hand-eye", "robot-world", "simulate", "plan", "export", "study",
                                 "verify", "demo", "batch"])
def test_help_is_a_screen_and_help_all_has_every_option(cmd, capsys):
    """Issue 35 item 8: each command's --help within 60 lines, each default said once (never
    '(default: None)'); --help-all, where a command hides options, lists them all."""
    with pytest.raises(SystemExit):
        main([cmd, "--help"])
    brief = capsys.readouterr().out
    assert len(brief.splitlines()) <= 60, len(brief.splitlines())
    assert "(default: None)" not in brief and "(default: False)" not in brief
    if "--help-all" in brief:
        with pytest.raises(SystemExit):
            main([cmd, "--help-all"])
        full = capsys.readouterr().out
        assert len(full.splitlines()) > len(brief.splitlines())
        for flag in ("--robust", "--max-iterations", "--method"):
            assert flag in full, flag
        assert "--robust {" not in brief and "--max-iterations K" not in brief
