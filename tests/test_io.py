"""Measurement files: column prefixes, quaternion normalization, truth files."""
import json

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.io.pose_files import QUAT_REFUSE, QUAT_WARN, DataFormatError, load_dataset, pose_columns, write_pose_csv, xyzq_from_matrix
from axbycz.io.truth_files import read_truth, write_truth
from axbycz.sim.synthetic import random_problem


@pytest.fixture
def poses():
    return random_problem(12, np.random.default_rng(5)).measurements


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")


def test_prefixes_read_renamed_columns(tmp_path, poses):
    """--prefix A=robot1: columns robot1_x ... robot1_qw are A; the result equals the plain file's."""
    plain, renamed = tmp_path / "plain.csv", tmp_path / "renamed.csv"
    write_pose_csv(str(plain), poses["A"], poses["B"], poses["C"])
    names = {"A": "robot1", "B": "cam", "C": "C"}
    header = [c for n in "ABC" for c in pose_columns(names[n])]
    rows = [xyzq_from_matrix(a) + xyzq_from_matrix(b) + xyzq_from_matrix(c)
            for a, b, c in zip(poses["A"], poses["B"], poses["C"])]
    _write(renamed, header, rows)
    ds = load_dataset(str(renamed), {"A": "robot1", "B": "cam"})
    ref = load_dataset(str(plain))
    for k in "ABC":
        np.testing.assert_allclose(ds.poses[k], ref.poses[k], atol=1e-12)
    with pytest.raises(DataFormatError, match="missing column.*A_x"):
        load_dataset(str(renamed))
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["calibrate", str(plain), "--out", str(a)]) == 0
    assert main(["calibrate", str(renamed), "--prefix", "A=robot1", "--prefix", "B=cam", "--out", str(b)]) == 0
    np.testing.assert_allclose(json.loads(b.read_text())["Y"]["matrix"], json.loads(a.read_text())["Y"]["matrix"],
                               atol=1e-9)
    assert main(["calibrate", str(renamed), "--prefix", "Q=robot1"]) == 2


@pytest.mark.parametrize("scale, outcome", [(1 + QUAT_WARN / 10, "silent"), (1 + 10 * QUAT_WARN, "warn"),
                                            (1 + 2 * QUAT_REFUSE, "refuse")])
def test_quaternion_norm_normalized_warned_or_refused(tmp_path, poses, scale, outcome):
    header = [c for n in "ABC" for c in pose_columns(n)]
    rows = [xyzq_from_matrix(a) + xyzq_from_matrix(b) + xyzq_from_matrix(c)
            for a, b, c in zip(poses["A"], poses["B"], poses["C"])]
    rows[3][7 + 3:7 + 7] = [scale * q for q in rows[3][7 + 3:7 + 7]]      # B of measurement 3 (line 5)
    path = tmp_path / "q.csv"
    _write(path, header, rows)
    if outcome == "refuse":
        with pytest.raises(DataFormatError, match=r"line 5, columns B_qx..B_qw: quaternion norm"):
            load_dataset(str(path))
        return
    ds = load_dataset(str(path))
    R = ds.poses["B"][3, :3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)          # normalized, a rotation
    np.testing.assert_allclose(ds.poses["B"][3], poses["B"][3], atol=1e-9)
    warned = [w for w in ds.notes if "line 5" in w and "normalized" in w]
    assert len(warned) == (1 if outcome == "warn" else 0)


def test_truth_file_round_trip_and_errors(tmp_path):
    X, Y, Z = (random_problem(1, np.random.default_rng(s)).truth["X"] for s in range(3))
    path = tmp_path / "t.truth.json"
    write_truth(str(path), X, Y, Z, seed=4, noise="medium")
    t = read_truth(str(path))
    for k, T in zip("XYZ", (X, Y, Z)):
        np.testing.assert_array_equal(t[k], T)
    assert json.loads(path.read_text())["seed"] == 4
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"X": np.eye(4).tolist(), "Y": [[1, 0], [0, 1]], "Z": np.eye(4).tolist()}))
    with pytest.raises(DataFormatError, match="Y must be a finite 4x4"):
        read_truth(str(bad))
    bad.write_text("{not json")
    with pytest.raises(DataFormatError, match="cannot read the truth file"):
        read_truth(str(bad))


def test_normalized_quaternions_are_one_note_per_pose(tmp_path):
    """50 rows whose quaternions are printed to 5 digits: one note per pose with the count, the
    largest deviation and the first 20 lines, no warning (normalizing changes no answer)."""
    rng = np.random.default_rng(3)
    from axbycz.io.pose_files import _csv_text, pose_columns, write_atomic, xyzq_from_matrix
    p = random_problem(50, rng)
    rows = [[round(x, 5) for x in xyzq_from_matrix(a) + xyzq_from_matrix(b) + xyzq_from_matrix(c)]
            for a, b, c in zip(*(p.measurements[k] for k in "ABC"))]
    path = tmp_path / "d.csv"
    write_atomic(str(path), _csv_text(pose_columns("A") + pose_columns("B") + pose_columns("C"), rows))
    ds = load_dataset(str(path))
    assert not ds.warnings
    assert 1 <= len(ds.notes) <= 3 and all("normalized" in n and "quaternion(s)" in n for n in ds.notes)
    assert all(n.count(",") <= 25 for n in ds.notes)


def test_units_mm_applies_to_json_files_too(tmp_path):
    """--units mm (PoseFormat(units="mm")) on a JSON file: its translations read as millimetres
    (it was ignored, and the refusal then advised the --units mm already given)."""
    from axbycz.io.pose_files import PoseFormat, load_dataset, write_pose_json
    rng = np.random.default_rng(0)
    T = np.array([np.eye(4)] * 3)
    T[:, :3, 3] = rng.uniform(-500, 500, (3, 3))
    path = str(tmp_path / "mm.json")
    write_pose_json(path, T, T, T)
    ds = load_dataset(path, fmt=PoseFormat(units="mm"))
    np.testing.assert_allclose(ds.poses["A"][:, :3, 3], T[:, :3, 3] * 1e-3)
    assert any("millimetres" in n for n in ds.notes)
    np.testing.assert_allclose(load_dataset(path).poses["A"], T)
