"""CSV files as spreadsheets and controllers write them: encodings, delimiters, decimal commas,
and rows pasted twice; each read as meant (with a note) or refused naming line and byte."""
import csv

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.errors import DataFormatError
from axbycz.io.pose_files import load_dataset, write_pose_csv
from axbycz.sim.synthetic import random_problem
from axbycz.streams.pose_streams import read_stream


@pytest.fixture
def plain(tmp_path):
    p = random_problem(12, np.random.default_rng(8)).measurements
    path = tmp_path / "plain.csv"
    write_pose_csv(str(path), p["A"], p["B"], p["C"])
    return path


def _rewrite(src, dst, delim=",", decimal=".", encoding="utf-8"):
    rows = list(csv.reader(open(src)))
    dst.write_text("\n".join(delim.join(c.replace(".", decimal) for c in r) for r in rows) + "\n", encoding=encoding)
    return dst


@pytest.mark.parametrize("delim, decimal, encoding, note", [
    ("\t", ".", "utf-8", "separated by tabs"),
    (";", ",", "utf-8", "separated by semicolons, decimal commas"),
    (";", ".", "utf-8", "separated by semicolons"),
    ("|", ".", "utf-8", "separated by bars"),
    (",", ".", "utf-16", "read as UTF-16"),
    (",", ".", "utf-8-sig", None),
])
def test_dialects_read_the_same_poses(tmp_path, plain, delim, decimal, encoding, note):
    ref = load_dataset(str(plain))
    ds = load_dataset(str(_rewrite(plain, tmp_path / "d.csv", delim, decimal, encoding)))
    for k in "ABC":
        np.testing.assert_array_equal(ds.poses[k], ref.poses[k])
    assert (note is None and not ds.notes) or any(note in n for n in ds.notes), ds.notes
    assert ds.lines.tolist() == ref.lines.tolist()


def test_other_encodings_and_folders_are_named(tmp_path, plain):
    bad = tmp_path / "latin.csv"
    bad.write_bytes(plain.read_bytes() + "# mesur\u00e9\n".encode("latin-1"))
    with pytest.raises(DataFormatError, match=r"latin.csv: line 14: byte 0xe9 is not UTF-8.*save the file as UTF-8"):
        load_dataset(str(bad))
    nobom = tmp_path / "u16.csv"
    nobom.write_bytes(plain.read_text().encode("utf-16-le"))
    with pytest.raises(DataFormatError, match="UTF-16 without a byte-order mark"):
        load_dataset(str(nobom))
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    with pytest.raises(DataFormatError, match="is a folder"):
        load_dataset(str(folder))
    assert main(["calibrate", str(folder)]) == 2


def test_rows_pasted_twice_are_kept_once_with_a_warning(tmp_path, plain, capsys):
    lines = plain.read_text().splitlines()
    dup = tmp_path / "dup.csv"
    dup.write_text("\n".join(lines + lines[3:6]) + "\n")          # rows of lines 4-6 again at 14-16
    ds = load_dataset(str(dup))
    ref = load_dataset(str(plain))
    assert len(ds) == len(ref) == 12 and ds.lines.tolist() == ref.lines.tolist()
    assert len(ds.warnings) == 1 and "3 row(s) repeat an earlier row exactly (lines 14, 15, 16)" in ds.warnings[0]
    out = tmp_path / "r.json"
    assert main(["calibrate", str(dup), "--quiet", "--out", str(out), "--noise", "medium"]) == 0
    assert "repeat an earlier row" in capsys.readouterr().err


def test_stamped_streams_with_semicolons(tmp_path):
    src = tmp_path / "s.csv"
    src.write_text("t;x;y;z;qx;qy;qz;qw\n0,0;0;0;0;0;0;0;1\n0,1;0,5;0;0;0;0;0;1\n")
    s = read_stream(str(src))
    np.testing.assert_allclose(s.stamps, [0.0, 0.1])
    assert s.poses[1][0, 3] == 0.5 and any("semicolons" in n for n in s.notes)
