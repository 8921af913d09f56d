"""File and command-line hygiene, each found tried as a new user would (issue 13, part 6)."""
import json
import os
import stat

import numpy as np
import pytest

from axbycz.cli import build_parser, main
from axbycz.cli.args import joined


@pytest.fixture
def data(tmp_path):
    out = tmp_path / "data.csv"
    assert main(["simulate", "--n", "30", "--noise", "medium", "--seed", "4", "--out", str(out)]) == 0
    return out


def _lines(path):
    return path.read_text().splitlines()


def test_duplicated_column_names_are_refused(tmp_path, data, capsys):
    lines = _lines(data)
    header = lines[0].split(",")
    header[header.index("B_x")] = "A_x"                       # A_x twice: the last copy used to win
    bad = tmp_path / "dup.csv"
    bad.write_text("\n".join([",".join(header)] + lines[1:]) + "\n")
    assert main(["calibrate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "duplicated column name(s) A_x" in err and err.count(str(bad)) == 1


def test_bom_blank_lines_and_true_line_numbers(tmp_path, data, capsys):
    lines = _lines(data)
    cells = lines[7].split(",")
    cells[3] = "1_0.5"                                        # Python's float would read 10.5
    text = "\ufeff" + "\n".join(lines[:3] + ["", ""] + lines[3:7] + [",".join(cells)] + lines[8:]) + "\n"
    bad = tmp_path / "bom.csv"
    bad.write_text(text, encoding="utf-8")
    assert main(["calibrate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "line 10, column" in err and "'1_0.5'" in err     # data line 8 + 2 blank lines
    good = tmp_path / "bom_ok.csv"
    good.write_text("\ufeff" + "\n".join(lines[:3] + ["", ""] + lines[3:]) + "\n", encoding="utf-8")
    res = tmp_path / "r.json"
    assert main(["calibrate", str(good), "--out", str(res)]) == 0
    d = json.loads(res.read_text())
    assert [r["line"] for r in d["residuals"][:4]] == [2, 3, 6, 7]


def test_oversized_field_and_bad_truth_file_are_clean_errors(tmp_path, data, capsys):
    big = tmp_path / "big.csv"
    big.write_text(_lines(data)[0] + "\n" + "1" * 200_000 + "\n")
    assert main(["calibrate", str(big)]) == 2
    assert "not a CSV row" in capsys.readouterr().err
    truth = tmp_path / "t.json"
    truth.write_text(json.dumps({"X": np.eye(4).tolist()}))
    assert main(["calibrate", str(data), "--truth", str(truth)]) == 2
    assert "the truth file needs Y" in capsys.readouterr().err


def test_out_equal_to_input_and_unwritable_folder_refused_before_the_solve(tmp_path, data, capsys):
    before = data.read_bytes()
    assert main(["calibrate", str(data), "--out", str(data)]) == 2
    assert "is an input" in capsys.readouterr().err
    assert data.read_bytes() == before
    assert main(["calibrate", str(data), "--out", str(tmp_path / "no" / "such" / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "not a writable folder" in err


def test_output_files_respect_the_umask(tmp_path, data):
    old = os.umask(0o022)
    try:
        res = tmp_path / "r.json"
        assert main(["calibrate", str(data), "--out", str(res)]) == 0
        assert stat.S_IMODE(res.stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_result_to_stdout_and_quiet(data, capsys):
    assert main(["calibrate", str(data), "--out", "-"]) == 0
    cap = capsys.readouterr()
    d = json.loads(cap.out)                                   # stdout is only the JSON
    assert "X" in d and "X  flange1 -> sensor" in cap.err
    pytest.importorskip("yaml")
    assert main(["calibrate", str(data), "--format", "yaml", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.out.startswith("X:") or "\nX:" in cap.out
    assert "flange1 -> sensor" not in cap.out + cap.err
    assert main(["calibrate", str(data), "--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_lists_either_way_and_help_shows_defaults(capsys):
    p = build_parser()
    a = p.parse_args(["study", "--ns", "10", "20", "--levels", "low,high"])
    b = p.parse_args(["study", "--ns", "10,20"])
    assert joined(a.ns) == joined(b.ns) == "10,20" and joined(a.levels) == "low,high"
    with pytest.raises(SystemExit):
        main(["calibrate", "--help-all"])            # every option, each default once
    text = " ".join(capsys.readouterr().out.split())      # the help's line wraps undone
    assert "--outlier-alpha A family-wise false-flag rate on clean data (default 0.01)" in text
    assert "degrees" in text and "(default: None)" not in text


def test_simulate_never_overwrites_another_data_sets_truth(tmp_path, capsys):
    csv = tmp_path / "d.csv"
    assert main(["simulate", "--n", "10", "--out", str(csv)]) == 0
    assert main(["simulate", "--n", "10", "--out", str(tmp_path / "d.json")]) == 2
    assert "is the truth of d.csv" in capsys.readouterr().err
    assert main(["simulate", "--n", "10", "--seed", "1", "--out", str(csv)]) == 0     # its own: replaced


def test_joint_readings_result_records_arms_and_encoders(tmp_path):
    data = tmp_path / "j.csv"
    assert main(["simulate", "--arm1", "ur5", "--arm2", "ur5", "--joints", "--encoder-sigma", "0.01",
                 "--n", "20", "--out", str(data)]) == 0
    res = tmp_path / "r.json"
    assert main(["calibrate", str(data), "--arm1", "ur5", "--arm2", "ur5", "--encoder-sigma", "0.01",
                 "--limits", "warn", "--out", str(res)]) == 0
    j = json.loads(res.read_text())["joints"]
    assert j["arm1"]["name"] == "ur5" and j["arm1"]["frame"] and j["encoder_sigma_deg"] == 0.01
    assert j["encoder_mode"] == "propagated"


def test_messages_name_the_path_once_and_outliers_carry_lines(tmp_path, data, capsys):
    lines = _lines(data)
    nan = tmp_path / "nan.csv"
    cells = lines[3].split(",")
    cells[0] = "nan"
    nan.write_text("\n".join(lines[:3] + [",".join(cells)] + lines[4:]) + "\n")
    few = tmp_path / "few.csv"
    few.write_text("\n".join(lines[:3]) + "\n")
    for bad, code in ((nan, 2), (few, 3)):
        assert main(["calibrate", str(bad)]) == code
        err = capsys.readouterr().err
        assert err.count(str(bad)) == 1, err
    # a gross outlier after two blank lines: the report and the JSON give its file line and index
    from axbycz.io.pose_files import load_dataset, write_pose_csv
    ds = load_dataset(str(data))
    B = ds.poses["B"].copy()
    B[10, :3, 3] += 0.3
    out = tmp_path / "o.csv"
    write_pose_csv(str(out), ds.poses["A"], B, ds.poses["C"])
    text = out.read_text().splitlines()
    out.write_text("\n".join(text[:5] + ["", ""] + text[5:]) + "\n")        # measurement 10 is on line 14
    res = tmp_path / "o.json"
    assert main(["calibrate", str(out), "--out", str(res)]) == 0
    assert "line 14 (#10)" in capsys.readouterr().out
    d = json.loads(res.read_text())
    assert d["outliers"] == [10] and d["outlier_lines"] == [14] and d["residuals"][10]["line"] == 14
