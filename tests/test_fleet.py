"""Fleets: axbycz batch (a result per file, a summary, bad files never stop the rest) on
processes or Dask, and the study on Dask; the same results whatever the executor."""
import csv
import json

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.executors import map_tasks


def _square(x):
    return x * x


def test_map_tasks_keeps_order_and_refuses_unknown_executors():
    assert map_tasks(_square, [(i,) for i in range(7)], jobs=2) == [i * i for i in range(7)]
    assert map_tasks(_square, [(3,)], jobs=1) == [9]
    with pytest.raises(ValueError, match="executor"):
        map_tasks(_square, [(1,)], executor="threads")


@pytest.fixture
def fleet(tmp_path):
    files = []
    for i in range(3):
        f = tmp_path / f"cell{i}.csv"
        assert main(["simulate", "--n", "20", "--seed", str(i), "--out", str(f)]) == 0
        files.append(str(f))
    bad = tmp_path / "broken.csv"
    bad.write_text("A_x,A_y\n1,2\n")
    return files + [str(bad)]


def _summary(d):
    with open(d / "summary.csv") as f:
        return list(csv.DictReader(f))


def test_batch_on_processes(tmp_path, fleet, capsys):
    out = tmp_path / "res"
    assert main(["batch", *fleet, "--out-dir", str(out), "--jobs", "2", "--calibrate-options", "--noise medium"]) == 1
    rows = _summary(out)
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "error"]
    assert rows[3]["exit_code"] == "2" and "missing column" in rows[3]["message"]
    assert all(float(r["Y_sigma_trans_mm"]) > 0 for r in rows[:3])
    assert (out / "cell0.json").exists() and not (out / "broken.json").exists()
    assert "3 of 4 calibrated" in capsys.readouterr().out


@pytest.mark.slow
def test_batch_and_study_identical_on_dask(tmp_path, fleet):
    pytest.importorskip("distributed")
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["batch", *fleet[:2], "--out-dir", str(a), "--jobs", "2"]) == 0
    assert main(["batch", *fleet[:2], "--out-dir", str(b), "--jobs", "2", "--executor", "dask"]) == 0
    for stem in ("cell0", "cell1"):
        x = json.loads((a / f"{stem}.json").read_text())["X"]["matrix"]
        y = json.loads((b / f"{stem}.json").read_text())["X"]["matrix"]
        np.testing.assert_array_equal(x, y)
    from axbycz.sim.study import StudyConfig, run_study
    cfg = dict(trials=2, ns=(10,), levels=("low",), methods=("mle", "linear"), seed=3, jobs=2)
    rows_p = run_study(StudyConfig(**cfg))
    rows_d = run_study(StudyConfig(**cfg, executor="dask"))
    assert [(r["method"], r["trial"], r["unknown"], r["rot_err_deg"]) for r in rows_p] == \
        [(r["method"], r["trial"], r["unknown"], r["rot_err_deg"]) for r in rows_d]
