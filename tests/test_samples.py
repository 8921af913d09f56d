"""The bundled samples (axbycz.io.samples): each made as its docstring says, each calibrated by
``axbycz demo --sample NAME`` to its truth within its stated uncertainty."""
import filecmp
import json

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from axbycz import sample_path
from axbycz.cli import main
from axbycz.cli.main import DEMO_COMMANDS
from axbycz.io.samples import SAMPLES, truth_path_of
from axbycz.io.truth_files import read_truth


@pytest.mark.parametrize("name,args", [("eye_in_hand", []), ("eye_to_hand", ["--mount", "eye_to_hand"])])
def test_pose_samples_are_what_simulate_writes(name, args, tmp_path):
    out = tmp_path / f"{name}.csv"
    assert main(["simulate", "--arm2", "none", "--n", "30", "--seed", "1", *args, "--out", str(out)]) == 0
    assert filecmp.cmp(out, sample_path(name), shallow=False)


def test_the_later_captures_are_of_the_same_cell(tmp_path):
    out = tmp_path / "s.csv"
    assert main(["simulate", "--arm2", "none", "--n", "36", "--seed", "1", "--out", str(out)]) == 0
    rows = out.read_text().splitlines()
    assert open(sample_path("later")).read().splitlines() == rows[:1] + rows[-6:]
    assert main(["hand-eye", sample_path("eye_in_hand"), "--quiet", "--out", str(tmp_path / "x.json")]) == 0
    assert main(["verify", str(tmp_path / "x.json"), sample_path("later")]) == 0


@pytest.mark.parametrize("name", list(DEMO_COMMANDS))
def test_every_sample_calibrates_to_its_truth(name, tmp_path, capsys):
    """The demo of each sample: exit 0, data OK, every unknown within the 0.999 chi-square
    region of its covariance around the truth."""
    res = tmp_path / "r.json"
    assert main(["demo", "--sample", name, "--out", str(res)]) == 0
    assert "data OK" in capsys.readouterr().out
    d, truth = json.loads(res.read_text()), read_truth(truth_path_of(name))
    for k in truth:
        est = gtsam.Pose3(np.array(d[k]["matrix"]))
        xi = gtsam.Pose3.Logmap(est.between(gtsam.Pose3(truth[k])))
        nees = float(xi @ np.linalg.solve(np.array(d[k]["covariance"]), xi))
        assert nees < chi2.ppf(0.999, 6), (k, nees)


def test_sample_names_and_demo_commands_agree():
    assert set(DEMO_COMMANDS) == set(SAMPLES) - {"later"}
    with pytest.raises(ValueError, match="no bundled sample 'nope'; samples: default"):
        sample_path("nope")
