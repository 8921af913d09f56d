"""Pose planning from the bound: constraints, data efficiency, honesty, next_best, the CLI."""
import numpy as np
import pytest

import axbycz
from axbycz.cli import main
from axbycz.engine.metrics import tangent_error
from axbycz.planning.planner import Camera, next_best, plan_poses, poses_needed
from axbycz.planning.planner import random_visible_sigmas
from axbycz.presets import paper_covariances
from axbycz.sim.noise import gaussian_noise
from axbycz.sim.scenario import default_scenario


@pytest.fixture(scope="module")
def cell():
    return default_scenario()


def test_camera_visibility():
    cam = Camera(fov_deg=60, range_m=(0.2, 1.0), max_incidence_deg=45)
    def target(p, normal):
        T = np.eye(4)
        z = np.asarray(normal, float) / np.linalg.norm(normal)
        x = np.cross([0, 1, 0], z) if abs(z[1]) < 0.9 else np.cross([1, 0, 0], z)
        x /= np.linalg.norm(x)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = p
        return T
    B = np.stack([target([0, 0, 0.5], [0, 0, -1]),        # straight ahead, facing: seen
                  target([0, 0, 1.5], [0, 0, -1]),        # too far
                  target([0.5, 0, 0.5], [0, 0, -1]),      # 45 deg off axis > 30
                  target([0, 0, 0.5], [0, 0, 1]),         # facing away
                  target([0, 0, 0.5], [0.6, 0, -1])])     # 31 deg incidence: seen
    assert cam.visible(B).tolist() == [True, False, False, False, True]


@pytest.mark.slow
def test_plan_respects_constraints_and_is_deterministic(cell):
    plan = plan_poses(cell.arm1, cell.arm2, cell.truth, 8, "medium", seed=3, candidates=800)
    for arm, q in ((cell.arm1, plan.q1), (cell.arm2, plan.q2)):
        lo = np.maximum(arm.limits[:, 0], -np.pi) + 0.05
        hi = np.minimum(arm.limits[:, 1], np.pi) - 0.05
        assert np.all((q >= lo - 1e-12) & (q <= hi + 1e-12))
    A, C = cell.arm1.fk(plan.q1), cell.arm2.fk(plan.q2)
    np.testing.assert_allclose(A, plan.poses["A"], atol=1e-12)
    assert Camera().visible(cell.loop_b(A, C)).all()
    again = plan_poses(cell.arm1, cell.arm2, cell.truth, 8, "medium", seed=3, candidates=800)
    np.testing.assert_array_equal(plan.q1, again.q1)
    steps = [s["Y"]["rot_deg"] for s in plan.predicted_by_step]
    finite = [v for v in steps if np.isfinite(v)]
    assert finite == sorted(finite, reverse=True) and np.isinf(steps[0])


@pytest.mark.slow
def test_fifteen_planned_poses_beat_thirty_random_visible_ones(cell):
    """Criterion Y on the two-PUMA cell with medium noise: 15 planned captures give Y bounds
    (rotation and translation) no larger than the median of 20 random visible sets of 30."""
    plan = plan_poses(cell.arm1, cell.arm2, cell.truth, 15, "medium", criterion="Y", seed=0)
    base = random_visible_sigmas(cell.arm1, cell.arm2, cell.truth, "medium", Camera(), [30], seed=0)[30]["Y"]
    assert plan.predicted["Y"]["rot_deg"] <= base["rot_deg"], (plan.predicted["Y"], base)
    assert plan.predicted["Y"]["trans_mm"] <= base["trans_mm"], (plan.predicted["Y"], base)


def _assert_predictions_honest(err: dict, plan, tol: float = 0.25) -> None:
    """The RMS rotation and translation errors (tangent errors per unknown) within ``tol`` of the
    plan's predicted sigmas."""
    for k, v in err.items():
        e = np.array(v)
        rms_rot = np.degrees(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1))))
        rms_trans = 1e3 * np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, axis=1)))
        assert abs(rms_rot / plan.predicted[k]["rot_deg"] - 1) < tol, (k, rms_rot, plan.predicted[k])
        assert abs(rms_trans / plan.predicted[k]["trans_mm"] - 1) < tol, (k, rms_trans, plan.predicted[k])


@pytest.mark.slow
def test_predicted_sigmas_are_honest(cell):
    """40 simulations on the 15 planned captures with the noise as given: the RMS rotation and
    translation errors of every unknown within 25% of the predicted sigmas."""
    covs = paper_covariances("medium")
    plan = plan_poses(cell.arm1, cell.arm2, cell.truth, 15, covs, criterion="D", seed=1, candidates=2000)
    err = {k: [] for k in "XYZ"}
    for t in range(40):
        rng = np.random.default_rng(500 + t)
        m = {k: gaussian_noise(plan.poses[k], covs[k], rng) for k in "ABC"}
        r = axbycz.calibrate(m["A"], m["B"], m["C"], **{f"cov_{k}": covs[k] for k in "ABC"})
        for k in "XYZ":
            err[k].append(tangent_error(r.estimates[k], cell.truth[k]))
    _assert_predictions_honest(err, plan)


@pytest.mark.slow
def test_next_best_and_poses_needed(cell):
    covs = paper_covariances("medium")
    rng = np.random.default_rng(7)
    d = cell.sample(8, rng)
    m = {k: gaussian_noise(getattr(d, k), covs[k], rng) for k in "ABC"}
    r = axbycz.calibrate(m["A"], m["B"], m["C"], **{f"cov_{k}": covs[k] for k in "ABC"})
    nb = next_best(cell.arm1, cell.arm2, cell.truth, covs, r, candidates=1000)
    assert nb.q1.shape == (1, cell.arm1.dof)
    before = np.linalg.slogdet(r.information)[1]
    assert np.linalg.slogdet(nb.information)[1] > before
    plan = plan_poses(cell.arm1, cell.arm2, cell.truth, 12, covs, criterion="Y", seed=2, candidates=1500)
    target = {"Y": (plan.predicted_by_step[9]["Y"]["rot_deg"], plan.predicted_by_step[9]["Y"]["trans_mm"])}
    n, _ = poses_needed(target, cell.arm1, cell.arm2, cell.truth, covs, max_n=12, criterion="Y", seed=2,
                        candidates=1500)
    assert n <= 10
    with pytest.raises(ValueError, match="do not reach"):
        poses_needed({"Y": (1e-6, 1e-6)}, cell.arm1, cell.arm2, cell.truth, covs, max_n=5, candidates=500)


def test_plan_for_a_fixed_target_ax_yb(cell):
    X = cell.X
    # a target 0.8 m in front of the sensor at the arm's zero configuration, facing it
    T_sensor = cell.arm1.fk(np.zeros(cell.arm1.dof)) @ X
    target = np.eye(4)
    target[:3, :3] = T_sensor[:3, :3] @ np.diag([1, -1, -1])
    target[:3, 3] = T_sensor[:3, 3] + 0.8 * T_sensor[:3, 2]
    plan = plan_poses(cell.arm1, None, {"X": X, "Y": target}, 8, {"A": paper_covariances("low")["A"],
                      "B": paper_covariances("low")["B"]}, seed=0, candidates=500)
    assert set(plan.predicted) == {"X", "Y"} and plan.q2 is None
    assert all(np.isfinite(v["trans_mm"]) for v in plan.predicted.values())


def test_plan_bad_input(cell):
    with pytest.raises(ValueError, match="criterion"):
        plan_poses(cell.arm1, cell.arm2, cell.truth, 5, "medium", criterion="W")
    with pytest.raises(ValueError, match="criterion"):
        plan_poses(cell.arm1, None, {"X": cell.X, "Y": cell.Y}, 5, "medium", criterion="Z")
    with pytest.raises(ValueError, match="noise must be"):
        plan_poses(cell.arm1, cell.arm2, cell.truth, 5, "loud")
    with pytest.raises(ValueError, match="nominal needs"):
        plan_poses(cell.arm1, cell.arm2, {"X": cell.X}, 5, "medium")


def test_plan_cli(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "--n", "6", "--candidates", "500", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("q1_0,") and "Y_rot_deg" in lines[0] and len(lines) == 7
    assert "predicted 1-sigma" in capsys.readouterr().out
    assert main(["plan", "--range", "0.2"]) == 2


def test_plan_for_a_fixed_sensor_eye_to_hand(cell):
    """A fixed camera 1.0 m in front of the arm looking back at it, the target on the flange."""
    X = np.eye(4)
    X[:3, 3] = [0.0, 0.0, 0.1]                                   # target 10 cm off the flange, facing +z
    flange = cell.arm1.fk(np.zeros(cell.arm1.dof)) @ X
    cam = np.eye(4)
    cam[:3, :3] = flange[:3, :3] @ np.diag([1, -1, -1])          # looking back along -z of the target
    cam[:3, 3] = flange[:3, 3] + 1.0 * flange[:3, 2]
    plan = plan_poses(cell.arm1, None, {"X": X, "Y": cam}, 8, {"A": paper_covariances("low")["A"],
                      "B": paper_covariances("low")["B"]}, seed=0, candidates=500, mount="eye_to_hand")
    view = np.linalg.inv(cam) @ plan.poses["A"] @ X                # the target in the camera frame
    assert Camera().visible(view).all()
    with pytest.raises(ValueError, match="mount"):
        plan_poses(cell.arm1, None, {"X": X, "Y": cam}, 3, "low", mount="eye_on_head")


def test_plan_rejects_collisions_with_urdf_geometry():
    """Two UR5s facing each other: with collision=True no planned capture has a self- or an
    arm-arm collision; a DH arm without geometry is planned with a note."""
    pytest.importorskip("coal")
    from axbycz.kinematics.collision import arms_collide, collision_model
    cell = default_scenario("ur5", "ur5")
    cell.Y[:3, 3] = [0.9, 0.0, 0.0]                      # bases 0.9 m apart: the arms can touch
    plan = plan_poses(cell.arm1, cell.arm2, cell.truth, 6, "medium", seed=0, candidates=300, collision=True)
    m = collision_model(cell.arm1)
    for q1, q2 in zip(plan.q1, plan.q2):
        assert not m.self_collision(q1) and not m.self_collision(q2)
        assert not arms_collide(m, q1, m, q2, cell.Y)
    rng = np.random.default_rng(0)
    qs = cell.arm1.random_configurations(300, rng, 0.05)
    assert any(m.self_collision(q) for q in qs)          # the check can fail: random poses do collide
    puma = default_scenario()
    p2 = plan_poses(puma.arm1, puma.arm2, puma.truth, 4, "medium", seed=0, candidates=200, collision=True)
    assert any("no collision geometry" in n for n in p2.notes)


def test_next_best_from_an_online_calibration(cell):
    from axbycz.online.online_calibration import OnlineCalibration
    covs = paper_covariances("medium")
    rng = np.random.default_rng(9)
    d = cell.sample(10, rng)
    oc = OnlineCalibration(cov_A=covs["A"], cov_B=covs["B"], cov_C=covs["C"])
    oc.add(*(gaussian_noise(getattr(d, k), covs[k], rng) for k in "ABC"))
    assert oc.ready
    nb = next_best(cell.arm1, cell.arm2, cell.truth, covs, oc, candidates=500)
    assert np.linalg.slogdet(nb.information)[1] > np.linalg.slogdet(oc.last_result.information)[1]
    # one capture: its bound is the best single candidate's score, exactly, and the capture moved
    # in joint space is at least as good
    assert nb.optimality is not None and nb.optimality <= 1.0 + 1e-9
    pooled = next_best(cell.arm1, cell.arm2, cell.truth, covs, oc, candidates=500, refine=False)
    assert pooled.optimality == pytest.approx(1.0, abs=1e-9)


@pytest.mark.slow
def test_eye_in_hand_predictions_are_honest_with_the_views_noise():
    """AX=YB with the camera on the arm: noise['B'] is the noise of what the camera measures (the
    target in the camera frame, as every command takes B), so the plan maps it to the model's B
    (its inverse).  30 simulations on 12 planned captures, calibrated by robot_world with the
    noise given: the RMS errors of X and Y within 25% of the predicted sigmas."""
    import gtsam

    from axbycz.kinematics import Arm

    arm = Arm.by_name("ur5")
    X = gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([0.0, 0.05, 0.06]))
    Y = gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Rz(0.4)), np.array([0.5, 0.1, 0.0]))
    covs = {k: v for k, v in paper_covariances("medium").items() if k in "AB"}
    plan = plan_poses(arm, None, {"X": X, "Y": Y}, 12, covs, criterion="X", seed=2, candidates=800)
    views = np.linalg.inv(plan.poses["B"])                       # the target in the camera frame
    err = {"X": [], "Y": []}
    for t in range(30):
        rng = np.random.default_rng(700 + t)
        A = gaussian_noise(plan.poses["A"], covs["A"], rng)
        V = gaussian_noise(views, covs["B"], rng)
        r = axbycz.robot_world(A, V, cov_A=covs["A"], cov_B=covs["B"])
        for k, T in (("X", X), ("Y", Y)):
            err[k].append(tangent_error(r.estimates[k], T))
    _assert_predictions_honest(err, plan)


@pytest.mark.slow
def test_plan_reports_its_distance_from_the_best_possible(cell):
    """The relaxation's lower bound is below the score of every set of candidates tried (the
    plan's and random ones), and the D-optimal plan chosen from the pool is within a few percent
    of it; moved in joint space (the default) the plan goes below it, its configurations within
    the limits and seen, and the notes say which."""
    from axbycz.planning.design import Selector, pose_noise, whitened_jacobians
    import axbycz.planning.planner as pl

    pooled = plan_poses(cell.arm1, cell.arm2, cell.truth, 10, "medium", seed=3, candidates=400, refine=False)
    assert pooled.optimality is not None and 1.0 <= pooled.optimality < 1.1
    assert any("of the best any 10 of the 400 candidates" in n for n in pooled.notes)
    plan = plan_poses(cell.arm1, cell.arm2, cell.truth, 10, "medium", seed=3, candidates=400)
    assert plan.optimality is not None and plan.optimality < 1.0
    assert any("beyond the pool" in n for n in plan.notes) and any("move(s) in joint space" in n for n in plan.notes)
    for arm, q in ((cell.arm1, plan.q1), (cell.arm2, plan.q2)):
        lo = np.maximum(arm.limits[:, 0], -np.pi) + 0.05
        hi = np.minimum(arm.limits[:, 1], np.pi) - 0.05
        assert np.all((q >= lo) & (q <= hi))
    A, C = cell.arm1.fk(plan.q1), cell.arm2.fk(plan.q2)
    np.testing.assert_allclose(A, plan.poses["A"], atol=1e-12)
    assert Camera().visible(cell.loop_b(A, C)).all()
    assert np.linalg.slogdet(plan.information)[1] > np.linalg.slogdet(pooled.information)[1]
    # an unknown's criterion (the worse of its blocks, minimax) is reported against its bound too
    y = plan_poses(cell.arm1, cell.arm2, cell.truth, 10, "medium", criterion="Y", seed=3, candidates=400,
                   refine=False)
    assert y.optimality is not None and 1.0 <= y.optimality < 1.25
    # the bound itself, on a pool: below any subset's score
    model, unknowns = pl.planning_problem(cell.arm2)
    nom = pl.nominal_poses(cell.truth, unknowns)
    _, _, poses = pl.candidate_pool(cell.arm1, cell.arm2, nom, pl.Camera(), 300, np.random.default_rng(4))
    L = whitened_jacobians(model, nom, poses, pose_noise("medium", model.measurements))
    sel = Selector(L, np.zeros((L.shape[-1],) * 2), "D", unknowns, np.zeros(L.shape[-1]))
    bound = sel.lower_bound(10)
    rng = np.random.default_rng(5)
    assert all(bound <= sel.score(sel.info(rng.choice(len(L), 10, replace=False))) for _ in range(20))
    assert bound <= sel.score(sel.info(sel.exchange(sel.greedy(10))))


def test_next_best_starts_from_the_online_calibrations_current_information(cell):
    """next_best(existing=OnlineCalibration) plans from ISAM2's information of the measurements
    added so far (not a stale result of the first ones): the plan's information is the online
    one plus the capture's."""
    from axbycz.online.online_calibration import OnlineCalibration

    covs = paper_covariances("medium")
    rng = np.random.default_rng(8)
    d = cell.sample(12, rng)
    oc = OnlineCalibration(**{f"cov_{k}": covs[k] for k in "ABC"}, chunk=1)
    for i in range(12):
        oc.add(*(gaussian_noise(getattr(d, k)[i:i + 1], covs[k], rng) for k in "ABC"))
    info = oc.information()
    nb = next_best(cell.arm1, cell.arm2, oc.estimates, covs, oc, candidates=300)
    assert np.linalg.slogdet(nb.information)[1] > np.linalg.slogdet(info)[1]
    r = axbycz.calibrate(*(gaussian_noise(getattr(d, k), covs[k], np.random.default_rng(9)) for k in "ABC"),
                         **{f"cov_{k}": covs[k] for k in "ABC"})
    # ISAM2's information of 12 measurements is near a batch fit's of 12 (not of the first few)
    assert abs(np.linalg.slogdet(info)[1] - np.linalg.slogdet(r.information)[1]) < 2.0


@pytest.mark.slow
def test_plan_takes_the_noise_as_calibrate_does(cell):
    """plan_poses(..., cov_A=, cov_B=, cov_C=) (calibrate()'s vocabulary: 6x6 or six sigmas)
    plans exactly as noise={...} does; both, or neither, is a ValueError naming the arguments."""
    from axbycz.presets import paper_covariances
    c = paper_covariances("medium")
    a = plan_poses(cell.arm1, cell.arm2, cell.truth, 5, c, seed=2, candidates=300)
    b = plan_poses(cell.arm1, cell.arm2, cell.truth, 5, cov_A=c["A"], cov_B=np.sqrt(np.diag(c["B"])),
                   cov_C=c["C"], seed=2, candidates=300)
    np.testing.assert_array_equal(a.q1, b.q1)
    assert a.predicted == b.predicted
    with pytest.raises(ValueError, match="noise= or as cov_A, not both"):
        plan_poses(cell.arm1, cell.arm2, cell.truth, 5, c, cov_A=c["A"], candidates=300)
    with pytest.raises(ValueError, match="needs the poses' noise"):
        plan_poses(cell.arm1, cell.arm2, cell.truth, 5, candidates=300)
    with pytest.raises(ValueError, match="cov_C: without arm2"):
        plan_poses(cell.arm1, None, cell.truth, 5, cov_A=c["A"], cov_B=c["B"], cov_C=c["C"], candidates=300)


def test_minimax_criterion_gains_are_its_scores_and_its_bound_holds():
    """An unknown's criterion is the worse of its rotation and translation blocks (weighted
    traces of the inverse information): the vectorized gains equal the score after adding each
    candidate, and the relaxation bound (the best convex combination of the blocks) is below
    the score of every subset tried."""
    from axbycz.planning.design import Selector

    rng = np.random.default_rng(0)
    L = rng.normal(size=(60, 6, 12))
    w = np.r_[np.full(3, 2.0), np.full(3, 0.5), np.zeros(6)]
    sel = Selector(L, np.zeros((12, 12)), "X", ("X", "Y"), w)
    assert [list(b) for b in sel.blocks] == [[0, 1, 2], [3, 4, 5]]
    M = sel.info(range(5))
    direct = [sel.score(M + L[i].T @ L[i] + sel.ridge) for i in range(5, 60)]
    np.testing.assert_allclose(sel.gains(M, np.arange(5, 60)), direct, rtol=1e-9)
    Mi = np.linalg.inv(M)
    assert sel.score(M) == pytest.approx(max(np.sum(w[:3] * np.diag(Mi)[:3]), np.sum(w[3:6] * np.diag(Mi)[3:6])))
    bound = sel.lower_bound(8)
    assert all(bound <= sel.score(sel.info(rng.choice(60, 8, replace=False))) for _ in range(30))
    assert bound <= sel.score(sel.info(sel.exchange(sel.greedy(8))))
    # the bound's Lagrangian weights: a convex combination of the blocks, whose smooth sum has
    # the same bound (the designs plan_poses starts from)
    dual = sel.dual_weights
    share = dual[0] / w[0]
    assert 0 < share < 1 and np.allclose(dual[3:6], (1 - share) * w[3:6]) and not np.any(dual[6:])
    summed = Selector(L, np.zeros((12, 12)), "X", ("X", "Y"), dual, combine="sum")
    Mi = np.linalg.inv(summed.info(range(8)))
    assert summed.score(summed.info(range(8))) == pytest.approx(float(np.sum(dual * np.diag(Mi))))
    assert summed.lower_bound(8) == pytest.approx(bound)


def test_the_plan_states_the_floor_no_captures_go_below():
    """The trace bound (axbycz.planning.design.capture_floor) is below the predicted sigmas of every subset
    of the captures it is taken over; with a fixed sensor and the target on a UR5 (eye to hand)
    each capture gives X's rotation the same information, so the plan for X sits on the floor
    and its note says so."""
    import gtsam

    from axbycz.kinematics import Arm
    from axbycz.planning.design import capture_floor, predicted_sigmas

    rng = np.random.default_rng(1)
    L = rng.normal(size=(40, 6, 12))
    floor = capture_floor(L, np.zeros((12, 12)), 6, 0)
    for _ in range(20):
        idx = rng.choice(40, 6, replace=False)
        got = predicted_sigmas(np.einsum("nip,niq->pq", L[idx], L[idx]), ("X", "Y"))["X"]
        assert got["rot_deg"] >= floor["rot_deg"] and got["trans_mm"] >= floor["trans_mm"]
    arm = Arm.by_name("ur5")
    nom = {"X": gtsam.Pose3(gtsam.Rot3.Rz(0.2), np.array([0.02, -0.01, 0.03])),
           "Y": gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.array([0.45, 0.0, 0.75]))}
    covs = {k: v for k, v in paper_covariances("medium").items() if k in "AB"}
    plan = plan_poses(arm, None, nom, 8, covs, criterion="X", seed=0, candidates=500, mount="eye_to_hand")
    note = next(n for n in plan.notes if "trace bound" in n)
    below = float(note.split("go below ")[1].split(" deg")[0])
    assert below <= plan.predicted["X"]["rot_deg"] + 5e-4 and plan.predicted["X"]["rot_deg"] < 1.02 * below


def test_plan_poses_takes_arm_names_and_names_bad_noise():
    """plan_poses with arm names (as the CLI's --arm1) plans; a covariance that is not positive
    semi-definite, or noise that is zero on every pose, is a ValueError naming it (it was a
    LinAlgError, and all-zero noise a plan of infinities)."""
    from axbycz.cli import main
    from axbycz.planning.planner import plan_poses
    from axbycz.sim.scenario import default_scenario
    s = default_scenario()
    p = plan_poses("puma560", "puma560", s.truth, 4, noise="medium", candidates=60, refine=False, exchange=False)
    assert len(p.q1) == 4
    with pytest.raises(ValueError, match=r"noise\['A'\]: the covariance is not positive semi-definite"):
        plan_poses(s.arm1, s.arm2, s.truth, 4, noise={"A": -np.eye(6), "B": np.eye(6) * 1e-6, "C": np.eye(6) * 1e-6},
                   candidates=60)
    with pytest.raises(ValueError, match="every pose's covariance is zero or singular"):
        plan_poses(s.arm1, s.arm2, s.truth, 4, noise={k: np.zeros((6, 6)) for k in "ABC"}, candidates=60)
    with pytest.raises(TypeError, match="arm1 must be"):
        plan_poses(3, s.arm2, s.truth, 4, noise="medium", candidates=60)
    assert main(["plan", "--n", "4", "--candidates", "60", "--noise", "A=0,0;B=0,0;C=0,0"]) == 2
