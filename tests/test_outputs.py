"""No output ever destroys an input or another output: every command compares its outputs with
its inputs and each other (links resolved) and checks their extensions before any work."""
import os

import pytest

from axbycz.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("outs")
    data = d / "data.csv"
    assert main(["simulate", "--n", "20", "--seed", "3", "--out", str(data)]) == 0
    res = d / "r.json"
    assert main(["calibrate", str(data), "--out", str(res), "--quiet"]) == 0
    return d, data, res


def _unchanged(path, run):
    before = path.read_bytes()
    code = run()
    assert path.read_bytes() == before
    return code


@pytest.mark.parametrize("argv, needle", [
    (lambda d, data, res: ["export", str(res), "--to", "urdf", "--unknown", "X", "--out", str(res)], "is an input"),
    (lambda d, data, res: ["plan", "--nominal", str(res), "--n", "4", "--out", str(res)], "is an input"),
    (lambda d, data, res: ["calibrate", str(data), "--out", str(d / "x.png"), "--plot", str(d / "x.png")],
     "ends with"),
    (lambda d, data, res: ["calibrate", str(data), "--out", str(d / "y.json"), "--format", "yaml"],
     "the extension says json"),
    (lambda d, data, res: ["simulate", "--n", "5", "--out", str(d / "sim.yaml")], "a data file ends with"),
    (lambda d, data, res: ["simulate", "--n", "5", "--out", str(d / "data.truth.json")], "truth"),
    (lambda d, data, res: ["calibrate", str(data), "--out", str(d / "a.json"), "--plot", str(d / "a.json")],
     "the same file as --out"),
])
def test_outputs_that_would_destroy_are_refused(files, argv, needle, capsys):
    d, data, res = files
    before = {f: f.read_bytes() for f in d.iterdir() if f.is_file()}
    assert main(argv(d, data, res)) == 2
    assert needle in capsys.readouterr().err
    assert {f: f.read_bytes() for f in d.iterdir() if f.is_file()} == before      # nothing written


def test_batch_never_overwrites_its_input_summary(files, capsys):
    d, data, res = files
    out = d / "fleet"
    out.mkdir(exist_ok=True)
    summary = out / "summary.csv"
    summary.write_text("file,status\n")
    assert _unchanged(summary, lambda: main(["batch", str(summary), "--out-dir", str(out)])) == 2
    assert "is an input" in capsys.readouterr().err
    link = d / "link.json"
    if not link.exists():
        os.link(res, link)                 # a hard link to the result is the result
    assert _unchanged(res, lambda: main(["export", str(res), "--to", "urdf", "--unknown", "X",
                                         "--out", str(link)])) == 2
