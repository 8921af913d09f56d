"""The scripts in examples/ run (at small sizes) and give sensible results."""
import importlib.util
import os

import pytest



HERE = os.path.join(os.path.dirname(__file__), "..", "examples")


def load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(HERE, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_joint_readings_example(capsys):
    results = load("joint_readings_ur5_panda").main(seed=0, n=15)
    out = capsys.readouterr().out
    assert "joint_space mode" in out and "1-sigma" in out
    assert set(results) == {"propagated", "joint_space"}
    assert all(r.converged for r in results.values())


def test_poses_example(capsys):
    runs = load("calibrate_poses").main(seed=1, n=20)
    assert "paper's linear method" in capsys.readouterr().out
    for r in runs.values():
        assert r.X is not None and r.Y is not None and r.Z is not None


def test_online_slam_example(capsys):
    """Camera poses as variables of a VO graph, X and Y in ISAM2: X within 5 sigma of the
    truth (each tangent axis) and its sigma shrinking as poses arrive."""
    import numpy as np
    from axbycz.engine.metrics import tangent_error
    out = load("online_slam").main(seed=2, n=30, every=10)
    assert "1-sigma" in capsys.readouterr().out
    xi = tangent_error(out["X"], out["truth"]["X"])
    assert np.all(np.abs(xi) < 5 * out["sigma_X"]), xi / out["sigma_X"]
    rot = [h[1] for h in out["history"]]
    assert rot == sorted(rot, reverse=True)


@pytest.mark.slow
def test_from_images_example(capsys):
    """Rendered images, detection, calibration with the intrinsics: X within 5 sigma per axis."""
    import numpy as np
    from axbycz.engine.metrics import tangent_error
    out = load("from_images").main(seed=3, n=12)
    assert "images show the whole board" in capsys.readouterr().out
    r = out["result"]
    xi = tangent_error(r.X, out["truth"]["X"])
    assert np.all(np.abs(xi) < 5 * np.sqrt(np.diag(r.covariance("X")))), xi
