"""Several placements, robots or tools: per-group unknowns, one joint refinement."""
import json

import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.errors import DegenerateDataError
from axbycz.io.pose_files import pose_columns, write_atomic, xyzq_from_matrix
from axbycz.engine.metrics import tangent_error
from axbycz.sim.noise import paper_noise
from axbycz.sim.scenario import default_scenario


def _moved(T, rz, t):
    return T @ gtsam.Pose3(gtsam.Rot3.Rz(rz), np.asarray(t, float)).matrix()


@pytest.fixture(scope="module")
def cell():
    return default_scenario()


def _data(cell, grouping, n_per=15, seed=0, noisy=True):
    rng = np.random.default_rng(seed)
    noise = paper_noise("medium")
    moves = [(0.0, [0, 0, 0]), (0.3, [0.2, -0.1, 0.0]), (-0.4, [-0.15, 0.2, 0.05])]
    A, B, C, labels, truth = [], [], [], [], {"X": cell.X}
    for k, (rz, t) in enumerate(moves):
        Y = _moved(cell.Y, rz, t) if grouping in ("placement", "robot") else cell.Y
        Z = _moved(cell.Z, -rz, [0.01 * k, 0, 0.02]) if grouping in ("robot", "tool") else cell.Z
        d = cell.sample(n_per, rng)
        Bk = np.linalg.inv(cell.X) @ np.linalg.inv(d.A) @ Y @ d.C @ Z
        if noisy:
            A.append(noise["A"].apply(d.A, rng)), B.append(noise["B"].apply(Bk, rng)), C.append(noise["C"].apply(d.C, rng))
        else:
            A.append(d.A), B.append(Bk), C.append(d.C)
        labels += [f"g{k}"] * n_per
        truth["Y" if grouping == "tool" else f"Y[g{k}]"] = Y
        truth["Z" if grouping == "placement" else f"Z[g{k}]"] = Z
    return tuple(map(np.concatenate, (A, B, C))), labels, truth


@pytest.mark.parametrize("grouping, unknowns", [
    ("placement", ("X", "Z", "Y[g0]", "Y[g1]", "Y[g2]")),
    ("robot", ("X", "Y[g0]", "Z[g0]", "Y[g1]", "Z[g1]", "Y[g2]", "Z[g2]")),
    ("tool", ("X", "Y", "Z[g0]", "Z[g1]", "Z[g2]")),
])
def test_noise_free_groups_exact(cell, grouping, unknowns):
    (A, B, C), labels, truth = _data(cell, grouping, noisy=False)
    r = axbycz.calibrate(A, B, C, **{grouping: labels}, cov_A=np.eye(6) * 1e-10, cov_B=np.eye(6) * 1e-10,
                         cov_C=np.eye(6) * 1e-10)
    assert r.unknowns == unknowns and r.joint_covariance().shape == (6 * len(unknowns),) * 2
    for k, T in truth.items():
        assert np.abs(tangent_error(r.estimates[k], T)).max() < 1e-8, k


def test_information_adds_up_across_placements(cell):
    """3 placements x 15 measurements: X has a smaller sigma than from any single placement, and
    every estimate is within 4 sigma of the truth."""
    (A, B, C), labels, truth = _data(cell, "placement", seed=1)
    r = axbycz.calibrate(A, B, C, placement=labels)
    joint = np.sqrt(np.diag(r.covariance("X")))
    for k in range(3):
        single = axbycz.calibrate(A[15 * k:15 * k + 15], B[15 * k:15 * k + 15], C[15 * k:15 * k + 15])
        assert np.all(joint < np.sqrt(np.diag(single.covariance("X"))))
    for k, T in truth.items():
        xi = tangent_error(r.estimates[k], T)
        assert np.all(np.abs(xi) < 4 * np.sqrt(np.diag(r.covariance(k)))), k
    assert r.groups["measurements"] == {"g0": 15, "g1": 15, "g2": 15}


def test_groups_bad_input(cell):
    (A, B, C), labels, _ = _data(cell, "placement", n_per=6, seed=2)
    with pytest.raises(ValueError, match="exactly one of"):
        axbycz.calibrate(A, B, C, placement=labels, robot=labels)
    with pytest.raises(ValueError, match="18 labels"):
        axbycz.calibrate(A, B, C, placement=labels[:-1])
    short = labels[:16] + ["tiny", "tiny"]
    with pytest.raises(DegenerateDataError, match="placement 'tiny'"):
        axbycz.calibrate(A, B, C, placement=short)


def test_cli_placement_column(tmp_path, cell, capsys):
    (A, B, C), labels, truth = _data(cell, "placement", seed=3)
    header = [c for n in "ABC" for c in pose_columns(n)] + ["station"]
    rows = [",".join(repr(float(v)) for v in xyzq_from_matrix(a) + xyzq_from_matrix(b) + xyzq_from_matrix(c)) + f",{lab}"
            for a, b, c, lab in zip(A, B, C, labels)]
    data, out = tmp_path / "p.csv", tmp_path / "r.json"
    write_atomic(str(data), ",".join(header) + "\n" + "\n".join(rows) + "\n")
    assert main(["calibrate", str(data), "--placement-column", "station", "--quiet", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert {"X", "Z", "Y[g0]", "Y[g1]", "Y[g2]"} <= set(d) and np.array(d["joint_covariance"]).shape == (30, 30)
    assert main(["calibrate", str(data), "--placement-column", "nope"]) == 2
    assert "missing column(s) nope" in capsys.readouterr().err


def test_scale_with_groups_is_refined_jointly():
    """Tools with scale='estimate' and B's translations off by 2%: the sensor's scale is one
    shared variable of the joint refinement (it was left out: X off by 0.1 m), last in the joint
    covariance; the estimates are as good as calibrate() with the truth's grouping can be, and
    the scale within 4 sigma of the truth."""
    from axbycz.engine.metrics import tangent_error
    from axbycz.sim.noise import gaussian_noise, isotropic_covariance
    from axbycz.sim.synthetic import random_problem
    rng = np.random.default_rng(1)
    p = random_problem(60, rng)
    m = {k: gaussian_noise(v, isotropic_covariance(1e-3, 1e-3), rng) for k, v in p.measurements.items()}
    m["B"] = m["B"].copy()
    m["B"][:, :3, 3] /= 1.02                                  # the metric B is [R, 1.02 t]
    r = axbycz.calibrate(m["A"], m["B"], m["C"], tool=np.repeat(["a", "b"], 30), scale="estimate")
    assert r.scale is not None and r.scale_sigma is not None and abs(r.scale - 1.02) < 4 * r.scale_sigma
    assert r.parameters[-1] == "scale" and r.covariance("scale").shape == (1, 1)
    e = tangent_error(r.X, p.truth["X"])
    assert np.all(np.abs(e) < 5 * np.sqrt(np.diag(r.covariance("X")))), e


def test_a_single_label_is_the_plain_calibration_keyed_by_it():
    """A file of one placement (e.g. in a fleet): calibrate()'s result as it is, Y named Y[label]."""
    import numpy as np

    import axbycz
    from axbycz.sim.noise import isotropic_covariance
    from axbycz.sim.synthetic import random_problem

    p = random_problem(30, np.random.default_rng(0))
    c = isotropic_covariance(1e-3, 1e-3)
    m = p.noisy({k: c for k in "ABC"}, np.random.default_rng(1))
    r = axbycz.calibrate(m["A"], m["B"], m["C"], placement=["left"] * 30)
    r0 = axbycz.calibrate(m["A"], m["B"], m["C"])
    assert r.unknowns == ("X", "Y[left]", "Z") and r.groups["labels"] == ["left"]
    np.testing.assert_array_equal(r.covariance("Y[left]"), r0.covariance("Y"))
    np.testing.assert_array_equal(r.estimates["Y[left]"].matrix(), r0.Y.matrix())


def test_joint_stage_is_exact_on_gaussian_blocks_and_refuses_what_nothing_determines():
    """The engine's joint stage (solve_joint) on a linear-Gaussian problem: a vector variable
    with a prior N(m1, P1) and a block measuring it as N(m2, P2) has the information-weighted
    mean and the covariance (P1^-1 + P2^-1)^-1 exactly; a Pose3 variable no block touches is
    refused naming it; repeated names are refused, and so is a degeneracy check of a vector
    variable (it reads Pose3 unknowns and scalar parameters)."""
    import gtsam

    from axbycz.engine import Block, CalibrationParams, JointProblem, Variable, solve_joint
    from axbycz.errors import DegenerateDataError

    rng = np.random.default_rng(0)
    m1, m2 = rng.normal(size=3), rng.normal(size=3)
    L1, L2 = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    P1, P2 = L1 @ L1.T + np.eye(3), L2 @ L2.T + np.eye(3)
    block = Block("measured", lambda keys: [gtsam.PriorFactorVector(keys["v"], m2,
                                                                    gtsam.noiseModel.Gaussian.Covariance(P2))])
    sol = solve_joint(JointProblem("test", [Variable("v", m1, P1)], [block], CalibrationParams(), ("v",), ("v",),
                                   check_degeneracy=False))
    cov = np.linalg.inv(np.linalg.inv(P1) + np.linalg.inv(P2))
    np.testing.assert_allclose(sol.estimates["v"], cov @ (np.linalg.solve(P1, m1) + np.linalg.solve(P2, m2)),
                               atol=1e-9)
    np.testing.assert_allclose(sol.joint_cov, cov, atol=1e-9)
    np.testing.assert_allclose(sol.marginal["v"], cov, atol=1e-9)
    pose = Block("Y measured", lambda keys: [gtsam.PriorFactorPose3(keys["Y"], gtsam.Pose3(),
                                                                    gtsam.noiseModel.Isotropic.Sigma(6, 1e-3))])
    free = [Variable("Y", gtsam.Pose3()), Variable("X", gtsam.Pose3())]
    with pytest.raises(DegenerateDataError, match="X"):
        solve_joint(JointProblem("test", free, [pose], CalibrationParams(), ("Y", "X")))
    with pytest.raises(ValueError, match="repeat"):
        solve_joint(JointProblem("test", [Variable("v", m1, P1)] * 2, [block], CalibrationParams(), ("v",)))
    with pytest.raises(ValueError, match="check_degeneracy=False"):
        solve_joint(JointProblem("test", [Variable("v", m1, P1)], [block], CalibrationParams(), ("v",)))
