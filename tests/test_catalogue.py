"""The hostile catalogue (issue 18): bad inputs and dangerous outputs over every command, each
case asserting the exit code, the message's key words, no traceback, and that no file changed.

Every case gets a work folder with a good data set (``data.csv``), its truth, a good result
(``res.json``), a hand-eye data set (``he.csv``) and a marker file (``out.json``, holding
``PRIOR``) that any ``--out`` of the case names unless the case says otherwise.
"""
import json
import os

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.io.pose_files import pose_columns, write_atomic, xyzq_from_matrix

MARK = "PRIOR"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("cat")
    assert main(["simulate", "--n", "30", "--seed", "3", "--out", str(d / "data.csv")]) == 0
    assert main(["calibrate", str(d / "data.csv"), "--quiet", "--noise", "medium", "--out", str(d / "res.json")]) == 0
    from axbycz.sim.protocols import eye_in_hand
    p = eye_in_hand(np.random.default_rng(2), 20)
    rows = [xyzq_from_matrix(a) + xyzq_from_matrix(b) for a, b in zip(p.measurements["A"], p.measurements["B"])]
    write_atomic(str(d / "he.csv"), ",".join(pose_columns("A") + pose_columns("B")) + "\n"
                 + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return d


def _copy(base, tmp):
    for f in os.listdir(base):
        if os.path.isfile(base / f):
            (tmp / f).write_bytes((base / f).read_bytes())
    (tmp / "out.json").write_text(MARK)


def _edit_lines(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def _result(path, fn):
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


def _cell(lines, row, col, value):
    head = lines[0].split(",")
    cells = lines[row].split(",")
    cells[head.index(col)] = value
    lines[row] = ",".join(cells)
    return lines


def _invert_b(lines):
    from axbycz.io.pose_files import matrix_from_xyzq
    head = lines[0].split(",")
    cols = [head.index(c) for c in pose_columns("B")]
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        T = np.linalg.inv(matrix_from_xyzq([float(cells[c]) for c in cols]))
        for c, v in zip(cols, xyzq_from_matrix(T)):
            cells[c] = repr(float(v))
        out.append(",".join(cells))
    return out


# name: (setup(work) or None, argv (with {w} the work folder), exit code, key words in stderr)
CASES = {
    # --- files that are not what they should be
    "missing file": (None, ["calibrate", "{w}/nope.csv", "--out", "{w}/out.json"], 2, ["no such file"]),
    "a folder": (lambda w: (w / "dir.csv").mkdir(), ["calibrate", "{w}/dir.csv", "--out", "{w}/out.json"], 2,
                 ["is a folder"]),
    "nan cell": (lambda w: _edit_lines(w / "data.csv", lambda ls: _cell(ls, 3, "A_x", "nan")),
                 ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 2, ["line 4", "non-finite"]),
    "row too short": (lambda w: _edit_lines(w / "data.csv", lambda ls: ls[:5] + [ls[5][:40]] + ls[6:]),
                      ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 2, ["line 6", "cells, the header has"]),
    "duplicated column": (lambda w: _edit_lines(w / "data.csv", lambda ls: [ls[0].replace("C_x", "A_x")] + ls[1:]),
                          ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 2, ["duplicated column", "A_x"]),
    "latin-1 byte": (lambda w: (w / "data.csv").write_bytes((w / "data.csv").read_bytes() + b"# \xe9\n"),
                     ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 2, ["byte 0xe9", "UTF-8"]),
    "utf-16 without BOM": (lambda w: (w / "data.csv").write_bytes((w / "data.csv").read_text().encode("utf-16-le")),
                           ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 2, ["UTF-16"]),
    "degrees read as radians": (
        lambda w: (w / "deg.csv").write_text(
            "A_x,A_y,A_z,A_rx,A_ry,A_rz,B_x,B_y,B_z,B_rx,B_ry,B_rz,C_x,C_y,C_z,C_rx,C_ry,C_rz\n"
            + "\n".join(",".join(["0.1", "0.2", "0.3", "45", "30", "120"] * 3) for _ in range(5)) + "\n"),
        ["calibrate", "{w}/deg.csv", "--rotation", "rotvec", "--out", "{w}/out.json"], 2,
        ["look like degrees", "--rotation rotvec:deg"]),
    "too few rows": (lambda w: _edit_lines(w / "data.csv", lambda ls: ls[:3]),
                     ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 3, ["cannot determine"]),
    # --- gross mistakes in the data: named
    "B inverted": (lambda w: _edit_lines(w / "data.csv", _invert_b),
                   ["calibrate", "{w}/data.csv", "--out", "{w}/out.json"], 5, ["B looks inverted", "--invert B"]),
    # a scaled world closes the loop as well: calibrated, with the warning naming the units
    "metres read as mm": (None, ["calibrate", "{w}/data.csv", "--units", "mm", "--quiet", "--out", "{w}/mm.json"],
                          0, ["metres read as millimetres", "drop --units mm"]),
    "two-arm file to hand-eye": (None, ["hand-eye", "{w}/data.csv", "--out", "{w}/out.json"], 5,
                                 ["for two arms use", "axbycz calibrate"]),
    # --- options
    "invert twice": (None, ["calibrate", "{w}/data.csv", "--invert", "B", "--invert", "B", "--out", "{w}/out.json"],
                     2, ["--invert"]),
    "bad noise spec": (None, ["calibrate", "{w}/data.csv", "--noise", "B=abc", "--out", "{w}/out.json"], 2,
                       ["--noise"]),
    "bad guess": (None, ["calibrate", "{w}/data.csv", "--guess-X", "1,2,3", "--out", "{w}/out.json"], 2,
                  ["--guess-X"]),
    "bad frame name": (None, ["calibrate", "{w}/data.csv", "--frames", "sensor=cam;rm", "--out", "{w}/out.json"], 2,
                       ["not a ROS frame name"]),
    "encoder sigma on poses": (None, ["calibrate", "{w}/data.csv", "--encoder-sigma", "0.1", "--out", "{w}/out.json"],
                               2, ["applies to joint readings"]),
    "negative encoder sigma": (None, ["calibrate", "{w}/data.csv", "--encoder-sigma", "-1"], 2, ["must be > 0"]),
    "stream file missing": (None, ["calibrate", "--stream", "A={w}/a.tum", "--stream", "B={w}/b.tum",
                                   "--out", "{w}/out.json"], 2, ["no such file"]),
    # --- outputs that would destroy something
    "out is the input": (None, ["calibrate", "{w}/data.csv", "--out", "{w}/data.csv"], 2, ["data.csv"]),
    "plot over the result": (None, ["calibrate", "{w}/data.csv", "--out", "{w}/r.png", "--plot", "{w}/r.png"], 2,
                             ["r.png"]),
    "yaml into json": (None, ["calibrate", "{w}/data.csv", "--format", "yaml", "--out", "{w}/out.json"], 2,
                       [".json"]),
    "export over its result": (None, ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/res.json"], 2,
                               ["res.json"]),
    "plan over its nominal": (None, ["plan", "--nominal", "{w}/res.json", "--n", "4", "--out", "{w}/res.json"], 2,
                              ["res.json"]),
    "batch summary over an input": (
        lambda w: (w / "res").mkdir(),
        ["batch", "{w}/data.csv", "{w}/res/summary.csv", "--out-dir", "{w}/res"], 2, ["summary.csv"]),
    "simulate over another truth": (
        lambda w: (w / "other.truth.json").write_text(json.dumps({"data": "else.csv", "X": []})),
        ["simulate", "--out", "{w}/other.csv"], 2, ["truth of else.csv"]),
    "batch out-dir is a file": (None, ["batch", "{w}/data.csv", "--out-dir", "{w}/out.json"], 2, ["not a folder"]),
    # --- result files
    "export non-orthonormal X": (
        lambda w: _result(w / "res.json", lambda d: d["X"]["matrix"][0].__setitem__(0, 1.5)),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["not orthonormal"]),
    "export edited translation": (
        lambda w: _result(w / "res.json", lambda d: d["X"].update(translation_m=[9, 9, 9])),
        ["export", "{w}/res.json", "--to", "ros2-static", "--out", "{w}/out.json"], 2, ["disagrees"]),
    "export truncated result": (
        lambda w: (w / "res.json").write_text((w / "res.json").read_text()[:300]),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["line", "truncated"]),
    "export unknown unknown": (None, ["export", "{w}/res.json", "--to", "urdf", "--unknown", "W",
                                      "--out", "{w}/out.json"], 2, ["no unknown W"]),
    "export frames as a list": (
        lambda w: _result(w / "res.json", lambda d: d.update(frames=["a"])),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["expected a mapping"]),
    "plan from a hand-eye result with two arms": (
        lambda w: main(["hand-eye", str(w / "he.csv"), "--quiet", "--noise", "A=0.01,0.1;B=0.01,0.1",
                        "--out", str(w / "he.json")]),
        ["plan", "--nominal", "{w}/he.json", "--n", "4", "--out", "{w}/plan.csv"], 2, ["no unknown Z"]),
    # --- numbers out of range
    "plan fov 400": (None, ["plan", "--fov", "400"], 2, ["--fov: must be"]),
    "plan fewer candidates than captures": (None, ["plan", "--n", "15", "--candidates", "5"], 2, ["candidates"]),
    "plan range reversed": (None, ["plan", "--range", "1.6,0.2"], 2, ["0 < MIN < MAX"]),
    "batch jobs 0": (None, ["batch", "{w}/data.csv", "--out-dir", "{w}/r2", "--jobs", "0"], 2, ["--jobs: must be"]),
    "study trials 0": (None, ["study", "--trials", "0"], 2, ["--trials: must be"]),
    "simulate outliers 2": (None, ["simulate", "--out", "{w}/s.csv", "--outliers", "2"], 2, ["--outliers: must be"]),
    "batch jobs -2": (None, ["batch", "{w}/data.csv", "--out-dir", "{w}/r2", "--jobs", "-2"], 2, ["--jobs: must be"]),
    "max gap periods 0": (None, ["calibrate", "--stream", "A={w}/a.tum", "--stream", "B={w}/b.tum",
                                 "--max-gap-periods", "0"], 2, ["--max-gap-periods: must be > 0"]),
    "time offset start without names": (None, ["calibrate", "--stream", "A={w}/a.tum", "--stream", "B={w}/b.tum",
                                               "--time-offset", "estimate:1.5"], 2, ["estimate:A=SECONDS"]),
    "all-zero noise": (None, ["calibrate", "{w}/data.csv", "--noise", "A=0,0;B=0,0;C=0,0", "--out", "{w}/out.json"],
                       2, ["singular", "positive definite"]),
    "simulate csv into yaml": (None, ["simulate", "--n", "10", "--out", "{w}/sim.yaml"], 2, ["not .yaml"]),
    "frame name with a quote": (None, ["calibrate", "{w}/data.csv", "--frames", 'sensor=a">b', "--out",
                                       "{w}/out.json"], 2, ["not a ROS frame name"]),
    # rows pasted twice: kept once, named (exit 0; no file but the new result written)
    "rows pasted twice": (lambda w: _edit_lines(w / "data.csv", lambda ls: ls + ls[5:8]),
                          ["calibrate", "{w}/data.csv", "--quiet", "--out", "{w}/dup.json"], 0,
                          ["3 row(s) repeat an earlier row exactly", "kept once"]),
    # --- result files that are not what they say
    "export reflected X": (
        lambda w: _result(w / "res.json", lambda d: d["X"]["matrix"].__setitem__(0, [-v for v in d["X"]["matrix"][0]])),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["determinant -1"]),
    "export NaN X": (
        lambda w: _result(w / "res.json", lambda d: d["X"]["matrix"][0].__setitem__(0, float("nan"))),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["non-finite", "row 0"]),
    "export bad bottom row": (
        lambda w: _result(w / "res.json", lambda d: d["X"]["matrix"].__setitem__(3, [0, 0, 1, 1])),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["bottom row"]),
    "export 3x3 X": (
        lambda w: _result(w / "res.json", lambda d: d["X"].update(matrix=[r[:3] for r in d["X"]["matrix"][:3]])),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["expected shape (4, 4)"]),
    "export X under another key": (
        lambda w: _result(w / "res.json", lambda d: d.update(W=d.pop("X"))),
        ["export", "{w}/res.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["no unknown X"]),
    "export truncated YAML": (
        lambda w: (w / "res.yaml").write_text("X:\n  matrix: [[1,0\n"),
        ["export", "{w}/res.yaml", "--to", "urdf", "--out", "{w}/out.json"], 2, ["line 3", "not valid YAML"]),
    "export empty result": (
        lambda w: (w / "empty.json").write_text(""),
        ["export", "{w}/empty.json", "--to", "urdf", "--out", "{w}/out.json"], 2, ["line 1", "not valid JSON"]),
}


#: cases that need an optional extra (skipped where it is not installed)
NEEDS = {"export truncated YAML": "yaml"}


@pytest.mark.parametrize("name", sorted(CASES))
def test_catalogue(base, tmp_path, capsys, name):
    if name in NEEDS:
        pytest.importorskip(NEEDS[name])
    setup, argv, code, words = CASES[name]
    _copy(base, tmp_path)
    if setup is not None:
        setup(tmp_path)
    before = {f: (tmp_path / f).read_bytes() for f in os.listdir(tmp_path) if (tmp_path / f).is_file()}
    capsys.readouterr()
    try:
        got = main([a.replace("{w}", str(tmp_path)) for a in argv])
    except SystemExit as exc:                       # argparse's own usage errors
        got = exc.code
    err = capsys.readouterr().err
    assert got == code, (got, err)
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    for f, content in before.items():                # no file changed, none destroyed
        assert (tmp_path / f).read_bytes() == content, f
