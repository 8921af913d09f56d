"""Fleets: axbycz batch (a result per file, a summary, bad files never stop the rest) on
processes or Dask, and the study on Dask; the same results whatever the executor."""
import csv
import json

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.fleet.executors import map_tasks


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


_INTERRUPT_SCRIPT = """
import os, signal, threading, time, sys
from axbycz.fleet.executors import TasksInterrupted, map_tasks
def slow_square(x):
    time.sleep(0.2)
    return x * x
if __name__ == "__main__":
    threading.Timer(0.7, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    t0 = time.perf_counter()
    try:
        map_tasks(slow_square, [(i,) for i in range(200)], jobs=int(sys.argv[1]))
        print("NOT INTERRUPTED")
    except TasksInterrupted as exc:
        ok = all(v == k * k for k, v in exc.done.items())
        print(len(exc.done), round(time.perf_counter() - t0, 2), ok)
"""


@pytest.mark.slow
@pytest.mark.parametrize("jobs", [1, 2])
def test_ctrl_c_in_map_tasks_stops_the_workers_and_keeps_what_finished(tmp_path, jobs):
    """In its own process (a SIGINT must not reach pytest's): Ctrl-C 0.7 s into 200 tasks of
    0.2 s raises TasksInterrupted at once with the results that finished."""
    import subprocess
    import sys
    script = tmp_path / "interrupt.py"
    script.write_text(_INTERRUPT_SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(jobs)], capture_output=True, text=True, timeout=60,
                       preexec_fn=_interactive)
    assert "Traceback" not in r.stderr, r.stderr
    done, elapsed, ok = r.stdout.split()
    assert 0 < int(done) < 200 and float(elapsed) < 2.5 and ok == "True", r.stdout


def _interactive():
    """In the child: Ctrl-C as at a terminal (a test run started in the background inherits
    SIGINT ignored, and Python keeps an ignored SIGINT ignored)."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _pgroup_alive(pgid):
    import os
    alive = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[2]) == pgid and fields[0] != "Z":
                    alive.append(int(pid))
            except (OSError, IndexError, ValueError):
                pass
    return alive


@pytest.mark.slow
@pytest.mark.parametrize("command", ["batch", "study"])
def test_ctrl_c_stops_batch_and_study_within_2_s(tmp_path, command):
    """Ctrl-C at a terminal (SIGINT to the process group): the command and every worker stop
    within 2 s, exit 130, no traceback; a batch writes the summary of what finished (the rest
    'interrupted'), a study writes nothing."""
    import os
    import signal
    import subprocess
    import sys
    import time
    if command == "batch":
        files = []
        f = tmp_path / "c0.csv"
        assert main(["simulate", "--n", "400", "--out", str(f)]) == 0
        for i in range(1, 40):                       # the same data under 40 names: a long batch
            (tmp_path / f"c{i}.csv").write_bytes(f.read_bytes())
        files = [str(tmp_path / f"c{i}.csv") for i in range(40)]
        argv = ["batch", *files, "--out-dir", str(tmp_path / "res"), "--jobs", "2"]
    else:
        argv = ["study", "--trials", "400", "--jobs", "2", "--quiet", "--out", str(tmp_path / "study.csv")]
    proc = subprocess.Popen([sys.executable, "-m", "axbycz", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_interactive)
    deadline = time.perf_counter() + 30
    while command == "batch" and not list((tmp_path / "res").glob("c*.json")) and time.perf_counter() < deadline:
        time.sleep(0.05)                             # until the first result is written
    time.sleep(0.5 if command == "batch" else 3.0)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    t0 = time.perf_counter()
    out, err = proc.communicate(timeout=10)
    assert time.perf_counter() - t0 < 2.0 and proc.returncode == 130, (out, err)
    assert "Traceback" not in err and "interrupted" in err
    deadline = time.perf_counter() + 2.0
    while _pgroup_alive(proc.pid) and time.perf_counter() < deadline:
        time.sleep(0.05)
    assert not _pgroup_alive(proc.pid)
    if command == "batch":
        rows = _summary(tmp_path / "res")
        assert len(rows) == 40 and {r["status"] for r in rows} <= {"ok", "interrupted"}
        assert any(r["status"] == "interrupted" for r in rows)
        for r in rows:
            stem = os.path.splitext(os.path.basename(r["file"]))[0]
            assert (tmp_path / "res" / f"{stem}.json").exists() == (r["status"] == "ok")
    else:
        assert not (tmp_path / "study.csv").exists()


def test_batch_refuses_its_own_options_in_calibrate_options(tmp_path, fleet, capsys):
    """--calibrate-options '--out x.json' names --out as batch's own (it failed on every file
    with 'No such file'), before any folder is made."""
    from axbycz.cli import main
    out = tmp_path / "never"
    assert main(["batch", *fleet[:1], "--out-dir", str(out), "--calibrate-options", "--out x.json"]) == 2
    assert "--out is batch's own" in capsys.readouterr().err
    assert not out.exists()


def test_batch_of_one_arm_files_summarizes_their_verdicts(tmp_path, capsys):
    """batch --command hand-eye: one-arm files (eye in hand and, with the mount, eye to hand), the
    summary with each file's verdict (data_ok, each unknown's 3-sigma bound)."""
    files = []
    for i, mount in enumerate(("eye_in_hand", "eye_in_hand")):
        f = tmp_path / f"arm{i}.csv"
        assert main(["simulate", "--arm2", "none", "--mount", mount, "--n", "20", "--seed", str(i), "--out", str(f)]) == 0
        files.append(str(f))
    out = tmp_path / "res"
    assert main(["batch", *files, "--out-dir", str(out), "--command", "hand-eye", "--jobs", "1"]) == 0
    rows = _summary(out)
    assert [r["status"] for r in rows] == ["ok", "ok"] and all(r["data_ok"] in ("yes", "no") for r in rows)
    assert all(float(r["X_3sigma_trans_mm"]) > 0 and r["Z_3sigma_trans_mm"] == "" for r in rows)
    fixed = tmp_path / "fixed.csv"
    assert main(["simulate", "--arm2", "none", "--mount", "eye_to_hand", "--n", "20", "--out", str(fixed)]) == 0
    assert main(["batch", str(fixed), "--out-dir", str(tmp_path / "res2"), "--command", "hand-eye", "--jobs", "1",
                 "--calibrate-options", "--mount eye_to_hand"]) == 0
    assert json.loads((tmp_path / "res2" / "fixed.json").read_text())["X"]["child"] == "target"
