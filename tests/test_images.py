"""Calibration from images: the projection and the reprojection factor's Jacobians, targets and
their detection in rendered images, camera files, corners files, and the calibration itself
(exact recovery, outliers, bad input; NEES and accuracy against PnP + the pose fit in the
slow tests)."""
from __future__ import annotations

import dataclasses
import json
import os

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

cv2 = pytest.importorskip("cv2")

from axbycz.vision.camera import CameraModel, camera_info_yaml, load_camera, save_camera_info  # noqa: E402
from axbycz.errors import DataFormatError  # noqa: E402
from axbycz.factors.reprojection import CHAINS, project, reprojection_error, reprojection_factor  # noqa: E402
from axbycz.vision.image_calibration import calibrate_from_observations, pnp_poses  # noqa: E402
from axbycz.sim.images import DEFAULT_CAMERA, Renderer, image_scenario, projected_corners  # noqa: E402
from axbycz.vision import targets  # noqa: E402
from axbycz.vision.targets import Board, Observations, detect, parse_board, read_corners, write_corners  # noqa: E402

K9 = DEFAULT_CAMERA.params
BOARD = Board.chessboard(9, 6, 0.025)


def _pose(rng, rot=1.0, trans=0.3):
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.uniform(-rot, rot, 3)), rng.uniform(-trans, trans, 3))


def _err(T, E) -> float:
    e = gtsam.Pose3.Logmap(gtsam.Pose3(T).between(E if isinstance(E, gtsam.Pose3) else gtsam.Pose3(E)))
    return float(np.abs(e).max())


# ----------------------------------------------------------------------------- projection, factor
def test_projection_is_opencvs():
    rng = np.random.default_rng(0)
    p = rng.uniform([-0.3, -0.2, 0.4], [0.3, 0.2, 1.2], (40, 3))
    ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), DEFAULT_CAMERA.K, DEFAULT_CAMERA.dist)
    np.testing.assert_allclose(project(p, K9), ref[:, 0], atol=1e-9)


def test_projection_jacobians_match_numerical():
    rng = np.random.default_rng(1)
    p = rng.uniform([-0.3, -0.2, 0.4], [0.3, 0.2, 1.2], (7, 3))
    _, Jp, Jk = project(p, K9, jacobians=True)
    for m in range(len(p)):
        num_p = numericalDerivative11(lambda q: project(q[None], K9)[0], p[m], 1e-7)
        np.testing.assert_allclose(Jp[m], num_p, rtol=1e-5, atol=1e-4)
    num_k = numericalDerivative11(lambda k: project(p, k).ravel(), K9, 1e-7)
    np.testing.assert_allclose(Jk.reshape(-1, 9), num_k, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("problem", list(CHAINS))
@pytest.mark.parametrize("at", ["identity", "random"])
def test_reprojection_jacobians_match_numerical(problem, at):
    rng = np.random.default_rng(2)
    left_names, right_names = CHAINS[problem]
    names = left_names + right_names
    if at == "identity":
        poses = {n: gtsam.Pose3() for n in names}
        # the target 0.6 m in front of the camera (the last pose of the target chain)
        poses[right_names[-1]] = gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, 0.6]))
    else:
        B = gtsam.Pose3(gtsam.Rot3.Expmap(rng.uniform(-0.4, 0.4, 3)), np.array([0.05, -0.03, 0.6]))
        poses = {n: _pose(rng) for n in names}
        # make the chains close on a target in front of the camera: fix the last pose of the right chain
        L = poses[left_names[0]]
        for n in left_names[1:]:
            L = L.compose(poses[n])
        R_head = gtsam.Pose3()
        for n in right_names[:-1]:
            R_head = R_head.compose(poses[n])
        poses[right_names[-1]] = R_head.inverse().compose(L).compose(B)
    P = BOARD.points - BOARD.points.mean(axis=0)
    uv = np.zeros((len(P), 2))

    def f(poses_, k=K9):
        return reprojection_error([poses_[n] for n in left_names], [poses_[n] for n in right_names], k, P, uv)

    H: list = []
    e = reprojection_error([poses[n] for n in left_names], [poses[n] for n in right_names], K9, P, uv, H)
    np.testing.assert_allclose(e, f(poses))                     # the H-is-None path
    for j, n in enumerate(names):
        num = numericalDerivative11(lambda T: f({**poses, n: T}), poses[n], 1e-6)
        np.testing.assert_allclose(H[j], num, rtol=1e-5, atol=1e-3)
    num_k = numericalDerivative11(lambda k: f(poses, k), K9, 1e-6)
    np.testing.assert_allclose(H[-1], num_k, rtol=1e-5, atol=1e-3)


def test_reprojection_factor_linearizes_as_the_error_function():
    rng = np.random.default_rng(3)
    sc = image_scenario(3, rng, problem="eye_in_hand")
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    X, Y, A = gtsam.Pose3(sc.truth["X"]), gtsam.Pose3(sc.truth["Y"]), gtsam.Pose3(sc.A[0])
    P, uv = obs.points(0), obs.images[0].uv + 0.3
    noise = gtsam.noiseModel.Unit.Create(2 * len(P))
    kx, ky, ka, kk = (gtsam.symbol(c, 0) for c in "xyak")
    f = reprojection_factor("eye_in_hand", {"X": kx, "Y": ky, "A": ka}, {}, P, uv, noise, kk)
    fixed = reprojection_factor("eye_in_hand", {"X": kx, "Y": ky}, {"A": A}, P, uv, noise, K9)
    v = gtsam.Values()
    for k, T in ((kx, X), (ky, Y), (ka, A)):
        v.insert(k, T)
    v.insert(kk, K9)
    H: list = []
    e = reprojection_error([A, X], [Y], K9, P, uv, H)
    lin = f.linearize(v)
    Ab, b = lin.jacobian()
    np.testing.assert_allclose(-b, e, atol=1e-12)
    order = [ka, kx, ky]                   # H: left chain (A, X), right (Y), then k
    cols = {k: j for j, k in enumerate(f.keys())}
    for k, Hk in zip(order, H[:3]):
        np.testing.assert_allclose(Ab[:, 6 * cols[k]:6 * cols[k] + 6] if k != kk else None, Hk, atol=1e-12)
    np.testing.assert_allclose(Ab[:, -9:], H[3], atol=1e-12)
    np.testing.assert_allclose(fixed.error(v), 0.5 * e @ e, rtol=1e-12)
    with pytest.raises(ValueError, match="2 rows per point"):
        reprojection_factor("eye_in_hand", {"X": kx, "Y": ky, "A": ka}, {}, P, uv[:-1], noise, kk)
    with pytest.raises(ValueError, match="neither a key nor measured"):
        reprojection_factor("eye_in_hand", {"X": kx}, {}, P, uv, noise, kk)


# ----------------------------------------------------------------------------- boards, detection
def test_boards_points_and_specs():
    assert BOARD.points.shape == (54, 3) and np.allclose(BOARD.points[1], [0.025, 0, 0])
    assert np.allclose(BOARD.points[9], [0, 0.025, 0])           # row-major: x along cols
    a = Board.circles(4, 11, 0.02, asymmetric=True)
    assert np.allclose(a.points[4], [0.02, 0.02, 0]) and not a.half_turn_ambiguous
    ch = Board.charuco(5, 7, 0.04, 0.03)
    assert ch.points.shape == (24, 3)
    for b in (BOARD, a, ch, Board.circles(5, 5, 0.03)):
        assert parse_board(b.spec()) == b
    assert Board.chessboard(8, 6, 0.03).half_turn_ambiguous
    for bad in ("chessboard:9x6", "squares:9x6:0.02", "chessboard:9x6:-1", "charuco:5x7:0.04", "chessboard:1x6:0.02"):
        with pytest.raises(ValueError, match="board"):
            parse_board(bad)


@pytest.fixture(scope="module")
def rendered():
    rng = np.random.default_rng(11)
    sc = image_scenario(8, rng, problem="eye_in_hand")
    r = Renderer(DEFAULT_CAMERA, supersample=2)
    imgs = [r.render(BOARD, B, rng) for B in sc.B]
    return sc, imgs


@pytest.mark.slow
def test_detection_in_rendered_images_is_subpixel_and_oriented(rendered):
    sc, imgs = rendered
    obs = detect(imgs, BOARD)
    truth = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    assert len(obs.images) >= 5 and obs.order == [f"image_{i}" for i in range(8)]
    assert len(obs.images) + len(obs.missing) == 8
    for im in obs.images:
        i = obs.order.index(im.name)
        ref = truth.images[i]
        assert len(ref.ids) == 54 and np.array_equal(im.ids, np.arange(54))
        d = im.uv - ref.uv                                    # same ids, same order: oriented
        assert np.sqrt(np.mean(d ** 2)) < 0.1 and np.abs(d).max() < 0.4
    for name, why in obs.missing:                             # partly outside the image
        assert len(truth.images[obs.order.index(name)].ids) < 54 and "not found" in why


@pytest.mark.slow
def test_detection_of_charuco_and_asymmetric_circles():
    rng = np.random.default_rng(12)
    r = Renderer(DEFAULT_CAMERA, supersample=2)
    for board in (Board.charuco(6, 8, 0.03, 0.022), Board.circles(4, 11, 0.02, asymmetric=True)):
        B = np.eye(4)
        B[:3, :3] = gtsam.Rot3.Ypr(0.1, 0.15, -0.1).matrix()
        B[:3, 3] = -B[:3, :3] @ board.points.mean(axis=0) + [0.0, 0.0, 0.45]
        obs = detect([r.render(board, B, rng, noise=1.0)], board)
        assert len(obs.images) == 1, obs.missing
        im = obs.images[0]
        ref = DEFAULT_CAMERA.project(board.points[im.ids] @ B[:3, :3].T + B[:3, 3])
        assert len(im.ids) >= 0.8 * board.n_points
        assert np.sqrt(np.mean((im.uv - ref) ** 2)) < 0.3


@pytest.mark.slow
def test_detect_reads_a_folder_in_natural_order(tmp_path, rendered):
    _, imgs = rendered
    for i in (0, 1, 10):
        cv2.imwrite(str(tmp_path / f"img{i}.png"), imgs[i % len(imgs)])
    (tmp_path / "notes.txt").write_text("not an image")
    obs = detect(str(tmp_path), BOARD)
    assert obs.order == ["img0.png", "img1.png", "img10.png"]
    os.makedirs(tmp_path / "nothing")
    with pytest.raises(DataFormatError, match="no image files"):
        detect(str(tmp_path / "nothing"), BOARD)
    with pytest.raises(DataFormatError, match="first image"):
        detect([imgs[0], imgs[1][:200, :300]], BOARD)


def test_corners_file_roundtrip_and_errors(tmp_path):
    obs = projected_corners(BOARD, DEFAULT_CAMERA, image_scenario(3, np.random.default_rng(4)).B)
    p = str(tmp_path / "corners.csv")
    write_corners(p, obs)
    back = read_corners(p, BOARD)
    assert back.order == obs.order
    for a, b in zip(obs.images, back.images):
        assert np.array_equal(a.ids, b.ids) and np.array_equal(a.uv, b.uv)
    cases = {"image,u,v\na,1,2\n": "missing column", "image,point_id,u,v\na,54,1,2\n": "not a point",
             "image,point_id,u,v\na,1,1,2\na,1,3,4\n": "given twice", "image,point_id,u,v\na,x,1,2\n": "integer",
             "image,point_id,u,v\na,1,1\n": "fields"}
    for text, msg in cases.items():
        with open(p, "w") as f:
            f.write(text)
        with pytest.raises(DataFormatError, match=msg):
            read_corners(p, BOARD)


# ----------------------------------------------------------------------------- camera files
def test_camera_files_roundtrip(tmp_path):
    pytest.importorskip("yaml")
    cam = CameraModel(610.5, 612.25, 321.0, 239.5, (-0.1, 0.05, 1e-3, -2e-3, 0.01), size=(640, 480))
    p = str(tmp_path / "camera_info.yaml")
    save_camera_info(p, cam, cov=np.eye(9))
    assert load_camera(p) == cam
    fs_path = str(tmp_path / "opencv.yml")
    fs = cv2.FileStorage(fs_path, cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", cam.dist.reshape(1, 5))
    fs.release()
    assert load_camera(fs_path) == cam
    ros2 = str(tmp_path / "ros2.yaml")
    with open(ros2, "w") as f:
        f.write(f"width: 640\nheight: 480\nk: {cam.K.ravel().tolist()}\nd: {list(cam.distortion)}\n"
                f"distortion_model: plumb_bob\n")
    assert load_camera(ros2) == cam
    assert "plumb_bob" in camera_info_yaml(cam)


def test_camera_file_errors(tmp_path):
    pytest.importorskip("yaml")
    p = str(tmp_path / "cam.yaml")
    for text, msg in (("foo: 1\n", "no camera matrix"), ("camera_matrix: {data: [1, 2, 3]}\n", "not 9"),
                      ("k: [600, 0, 320, 0, 600, 240, 0, 0, 1]\ndistortion_model: equidistant\n", "not OpenCV"),
                      ("k: [600, 0, 320, 0, 600, 240, 0, 0, 1]\nd: [0.1, 0, 0, 0, 0, 0.2, 0, 0]\n", "k4"),
                      ("k: [-600, 0, 320, 0, 600, 240, 0, 0, 1]\n", "positive"), ("[1, 2\n", "YAML")):
        with open(p, "w") as f:
            f.write(text)
        with pytest.raises(DataFormatError, match=msg):
            load_camera(p)
    with pytest.raises(DataFormatError, match="no such"):
        load_camera(str(tmp_path / "missing.yaml"))


# ----------------------------------------------------------------------------- calibration
@pytest.mark.parametrize("problem", ["eye_in_hand", "eye_to_hand",
                                     pytest.param("AXB=YCZ", marks=pytest.mark.slow)])
def test_exact_recovery_from_noise_free_corners(problem):
    rng = np.random.default_rng(5)
    sc = image_scenario(12, rng, problem=problem)
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    for camera, mode in ((DEFAULT_CAMERA, "fixed"), (DEFAULT_CAMERA, None), (None, None)):
        r = calibrate_from_observations(sc.A, obs, problem=problem, C=sc.C, camera=camera, intrinsics=mode)
        assert r.intrinsics == (mode or "estimate")
        for u in r.unknowns:
            assert _err(sc.truth[u], r.estimates[u]) < 1e-8, (u, camera)
        np.testing.assert_allclose(r.camera.params, DEFAULT_CAMERA.params, rtol=1e-8, atol=1e-8)
        assert r.rms < 1e-6 and not r.outlier_images and not r.warnings


def test_pixel_stage_reads_max_iterations_and_says_when_it_stops_there():
    """The pixel stage's optimizations take max_iterations from the options (as the pose stage
    does): at 1 it stops there and a warning names the option; by default it converges without
    one (the old stage ran 100 iterations whatever the options said, without a word)."""
    rng = np.random.default_rng(5)
    sc = image_scenario(12, rng, problem="eye_in_hand")
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
    r = calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA)
    assert not any("max_iterations" in w for w in r.warnings), r.warnings
    r = calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, max_iterations=1)
    assert any("pixel-level optimization did not converge" in w and "max_iterations" in w for w in r.warnings), \
        r.warnings


def test_outlier_corners_and_images_are_left_out():
    rng = np.random.default_rng(6)
    sc = image_scenario(20, rng, problem="eye_in_hand", arm_sigma=(1e-4, 1e-4))
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
    obs.images[3].uv[7] += [12.0, -9.0]                      # a bad corner
    A = sc.A.copy()
    A[11] = sc.A[12]                                         # an image whose pose is another's
    r = calibrate_from_observations(A, obs, camera=DEFAULT_CAMERA, intrinsics="fixed")
    assert r.outlier_corners.get("image_3") == [7]
    assert "image_11" in r.outlier_images and len(r.outlier_images) <= 2
    assert any("image_11" in w for w in r.warnings)
    assert _err(sc.truth["X"], r.X) < 1e-3 and 0.25 < r.pixel_sigma < 0.35


def test_bad_input_is_named():
    rng = np.random.default_rng(7)
    sc = image_scenario(6, rng)
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    with pytest.raises(ValueError, match="6 images and 5 poses"):
        calibrate_from_observations(sc.A[:5], obs, camera=DEFAULT_CAMERA, intrinsics="fixed")
    with pytest.raises(ValueError, match="problem must be"):
        calibrate_from_observations(sc.A, obs, problem="hand_eye")
    with pytest.raises(ValueError, match="needs C"):
        calibrate_from_observations(sc.A, obs, problem="AXB=YCZ")
    with pytest.raises(ValueError, match="not the observations' board"):
        calibrate_from_observations(sc.A, obs, Board.chessboard(9, 6, 0.03))
    with pytest.raises(TypeError, match="CameraModel"):
        calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA.K)
    with pytest.raises(ValueError, match="intrinsics must be"):
        calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, intrinsics="free")
    with pytest.raises(ValueError, match="have no pose"):
        calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, intrinsics="fixed",
                                    image_names=[f"x{i}" for i in range(6)])
    other = CameraModel(1240.0, 1230.0, 644.0, 476.0, size=(1280, 960))
    with pytest.raises(ValueError, match="1280x960 px images, these are 640x480"):
        calibrate_from_observations(sc.A, obs, camera=other)
    nosize = Observations(BOARD, obs.images, [], None)
    with pytest.raises(ValueError, match="needs their size"):
        calibrate_from_observations(sc.A, nosize)


def test_images_matched_by_name():
    rng = np.random.default_rng(8)
    sc = image_scenario(10, rng)
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    perm = rng.permutation(10)
    names = [obs.order[i] for i in perm]
    r = calibrate_from_observations(sc.A[perm], obs, camera=DEFAULT_CAMERA, intrinsics="fixed",
                                    image_names=names)
    assert _err(sc.truth["X"], r.X) < 1e-8 and "by image name" in " ".join(r.notes)
    # a poses file naming the images by path, or without the extension
    obs_png = Observations(BOARD, [dataclasses.replace(im, name=im.name + ".png") for im in obs.images], [],
                           obs.size, [], [n + ".png" for n in obs.order])
    for given, how in (([f"shots/{n}.png" for n in names], "by image file name"), (names, "without extension")):
        r = calibrate_from_observations(sc.A[perm], obs_png, camera=DEFAULT_CAMERA, intrinsics="fixed",
                                        image_names=given)
        assert _err(sc.truth["X"], r.X) < 1e-8 and how in " ".join(r.notes)


def _heldout_rms(r, sc, obs, idx, problem):
    """Reprojection RMS (px) of images ``idx`` predicted from the arms' poses and the estimate."""
    from axbycz.factors.reprojection import CHAINS

    left, right = CHAINS[problem]
    out = []
    for i in idx:
        poses = dict(r.estimates)
        poses["A"] = gtsam.Pose3(sc.A[i])
        if sc.C is not None:
            poses["C"] = gtsam.Pose3(sc.C[i])
        e = reprojection_error([poses[n] for n in left], [poses[n] for n in right], r.camera.params
                               if hasattr(r, "camera") else K9, obs.points(i), obs.images[i].uv)
        out.append(e)
    e = np.concatenate(out)
    return float(np.sqrt(np.mean(e.reshape(-1, 2) ** 2) * 2))


@pytest.mark.slow
@pytest.mark.parametrize("problem", ["eye_in_hand", "eye_to_hand"])
def test_pixel_fit_is_honest_and_beats_pnp_then_poses(problem):
    """30 sets of 20 images (0.3 px corners, 0.1 mrad / 0.1 mm arm noise): mean NEES of X and Y
    within the 99% band of chi2_6 / 30, RMS error below PnP + the default pose fit and PnP +
    OpenCV's closed forms; held-out images reprojected no worse than by the pose fit."""
    from scipy.stats import chi2

    from axbycz import calibrate_axyb, robot_world
    from axbycz.sim.baselines import HAND_EYE_METHODS, BaselineFailed, opencv_hand_eye

    trials, n = 30, 20
    nees, err_pix, err_pose, err_cv = {"X": [], "Y": []}, [], [], []
    held_pix, held_pose = [], []
    for s in range(trials):
        rng = np.random.default_rng(300 + s)
        sc = image_scenario(n + 5, rng, problem=problem, arm_sigma=(1e-4, 1e-4))
        obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
        train = Observations(BOARD, obs.images[:n], [], obs.size, [], obs.order[:n])
        r = calibrate_from_observations(sc.A[:n], train, problem=problem, camera=DEFAULT_CAMERA,
                                        intrinsics="fixed")
        B = pnp_poses(train, DEFAULT_CAMERA).B
        rp = robot_world(sc.A[:n], B) if problem == "eye_in_hand" else calibrate_axyb(sc.A[:n], B)
        for u in ("X", "Y"):
            e = gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth[u]).between(r.estimates[u]))
            nees[u].append(e @ np.linalg.solve(r.covariance(u), e))
        ex = [gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth["X"]).between(q.X)) for q in (r, rp)]
        err_pix.append(ex[0])
        err_pose.append(ex[1])
        if problem == "eye_in_hand":
            best = np.inf
            for m in HAND_EYE_METHODS:
                try:
                    best = min(best, np.linalg.norm(gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth["X"]).between(
                        gtsam.Pose3(opencv_hand_eye(sc.A[:n], B, m))))[3:]))
                except BaselineFailed:
                    pass
            err_cv.append(best)
        held = range(n, n + 5)
        held_pix.append(_heldout_rms(r, sc, obs, held, problem))
        held_pose.append(_heldout_rms(rp, sc, obs, held, problem))
    lo, hi = chi2.ppf([0.005, 0.995], 6 * trials) / trials
    for u in ("X", "Y"):
        assert lo < np.mean(nees[u]) < hi, (u, np.mean(nees[u]))
    rms = [np.sqrt(np.mean(np.sum(np.array(e)[:, sl] ** 2, axis=1)))
           for e in (err_pix, err_pose) for sl in (slice(0, 3), slice(3, 6))]
    assert rms[0] < rms[2] and rms[1] < rms[3], rms
    if err_cv:
        assert rms[1] < 0.5 * np.sqrt(np.mean(np.square(err_cv)))
    assert np.mean(held_pix) <= np.mean(held_pose) * 1.01


@pytest.mark.slow
def test_from_rendered_images_end_to_end(rendered):
    """Detect the board in rendered images (blur, sensor noise, partial views) and calibrate with the
    intrinsics estimated: X and Y within a few sigma of the truth."""
    rng = np.random.default_rng(13)
    sc = image_scenario(16, rng, problem="eye_in_hand")
    r0 = Renderer(DEFAULT_CAMERA, supersample=2)
    obs = detect([r0.render(BOARD, B, rng) for B in sc.B], BOARD)
    r = calibrate_from_observations(sc.A, obs)
    for u in ("X", "Y"):
        e = gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth[u]).between(r.estimates[u]))
        assert e @ np.linalg.solve(r.covariance(u), e) < 30, u
    assert r.pixel_sigma < 0.2 and set(r.images) <= set(obs.names)
    assert r.camera_sigmas()["fx"] < 5


# ----------------------------------------------------------------------------- CLI
def _write_poses(path, sc, names=None, with_c=False):
    from axbycz.io.pose_files import xyzq_from_matrix

    cols = [f"A_{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    if with_c:
        cols += [f"C_{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    with open(path, "w") as f:
        f.write(",".join((["image"] if names else []) + cols) + "\n")
        for i, A in enumerate(sc.A):
            row = xyzq_from_matrix(A) + (xyzq_from_matrix(sc.C[i]) if with_c else [])
            f.write(",".join(([names[i]] if names else []) + [repr(float(v)) for v in row]) + "\n")


def test_cli_from_corners_writes_result_and_exports(tmp_path, capsys):
    from axbycz.cli import main
    from axbycz.io.result_files import load_result

    rng = np.random.default_rng(9)
    sc = image_scenario(14, rng, arm_sigma=(1e-4, 1e-4))
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.2)
    corners, poses, cam, out = (str(tmp_path / n) for n in ("corners.csv", "robot.csv", "cam.yaml", "r.json"))
    write_corners(corners, obs)
    _write_poses(poses, sc, names=obs.order)
    pytest.importorskip("yaml")
    save_camera_info(cam, DEFAULT_CAMERA)
    base = ["robot-world", "--corners", corners, "--poses", poses, "--board", BOARD.spec()]
    assert main(base + ["--camera", cam, "--intrinsics", "fixed", "--image-column", "image", "--out", out]) == 0
    report = capsys.readouterr().out
    assert "calibration from images" in report and "camera (fixed, as given)" in report
    stored = load_result(out)
    assert _err(sc.truth["X"], stored.X) < 2e-3 and stored.data["camera"]["intrinsics"] == "fixed"
    assert main(["export", out, "--to", "urdf", "--unknown", "Y"]) == 0
    assert 'child link="target"' in capsys.readouterr().out
    # estimated intrinsics need the image size with --corners; then the camera exports
    assert main(base + ["--out", out]) == 2
    assert "size" in capsys.readouterr().err
    assert main(base + ["--image-size", "640x480", "--out", out]) == 0
    capsys.readouterr()
    assert main(["export", out, "--to", "camera-info"]) == 0
    text = capsys.readouterr().out
    assert "plumb_bob" in text and "# 1-sigma of fx" in text
    # options that mean nothing here are refused, not ignored; a failed run leaves the result
    before = open(out).read()
    for extra, msg in ((["--invert", "B"], "B is measured from the images"), (["--scale", "estimate"], "pose files"), (["--images", str(tmp_path)], "not both"),
                       (["--intrinsics", "fixed"], "needs --camera"), (["--image-size", "640"], "WIDTHxHEIGHT")):
        assert main(base + extra + ["--out", out]) == 2
        assert msg in capsys.readouterr().err
    assert main(["robot-world", "--poses", poses, "--board", BOARD.spec(), "--out", out]) == 2
    assert "--images DIR or --corners" in capsys.readouterr().err
    assert open(out).read() == before


@pytest.mark.slow
def test_cli_from_images_eye_to_hand(tmp_path, capsys):
    from axbycz.cli import main
    from axbycz.io.result_files import load_result

    rng = np.random.default_rng(10)
    sc = image_scenario(12, rng, problem="eye_to_hand", arm_sigma=(1e-4, 1e-4))
    r = Renderer(DEFAULT_CAMERA, supersample=2)
    folder = tmp_path / "shots"
    folder.mkdir()
    for i, B in enumerate(sc.B):
        cv2.imwrite(str(folder / f"shot{i}.png"), r.render(BOARD, B, rng))
    poses, out = str(tmp_path / "robot.csv"), str(tmp_path / "r.yaml")
    _write_poses(poses, sc)
    pytest.importorskip("yaml")
    assert main(["hand-eye", "--images", str(folder), "--poses", poses, "--board", BOARD.spec(),
                 "--mount", "eye_to_hand", "--quiet", "--out", out]) == 0
    stored = load_result(out)
    assert stored.data["problem"] == "eye_to_hand"
    assert _err(sc.truth["Y"], stored.Y) < 5e-3
    assert main(["export", out, "--to", "tf2-yaml", "--unknown", "Y"]) == 0
    assert "child_frame_id: sensor" in capsys.readouterr().out


@pytest.mark.slow
def test_image_residual_plot(tmp_path):
    pytest.importorskip("matplotlib")
    from axbycz.report.plots import plot_image_residuals

    rng = np.random.default_rng(14)
    sc = image_scenario(8, rng)
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
    obs.images[2].uv[5] += 15.0
    r = calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, intrinsics="fixed")
    assert set(r.predicted) == set(r.images)
    np.testing.assert_allclose(np.sqrt(np.mean(np.sum((r.predicted["image_0"] - obs.images[0].uv) ** 2, 1))),
                               r.image_rms["image_0"])
    path = str(tmp_path / "res.png")
    plot_image_residuals(r, obs, path, images={"image_2": np.zeros((480, 640), np.uint8)})
    assert open(path, "rb").read(4) == b"\x89PNG"


@pytest.mark.slow
def test_planning_from_pixels_predicts_the_pixel_fit():
    """A plan with the camera's intrinsics and board: its views show the whole board, and its
    predicted X sigma (from the corners' PnP information) is what calibrate_from_observations
    reports on those captures (within 10%)."""
    from axbycz.kinematics import Arm
    from axbycz.planning.planner import Camera, plan_poses
    from axbycz.sim.noise import gaussian_noise

    X = gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([0.0, 0.05, 0.06]))
    Y = gtsam.Pose3(gtsam.Rot3.Rx(np.pi).compose(gtsam.Rot3.Rz(0.4)), np.array([0.5, 0.1, 0.0]))
    cam = Camera(fov_deg=24, range_m=(0.45, 0.8), max_incidence_deg=50, intrinsics=DEFAULT_CAMERA, board=BOARD,
                 pixel_sigma=0.3)
    cov_A = np.diag([1e-8] * 6)
    Yb = Y.compose(gtsam.Pose3(BOARD.centre_pose()))                  # base -> the board's own frame
    plan = plan_poses(Arm.by_name("ur5"), None, {"X": X, "Y": Yb}, 12, {"A": cov_A}, sensor=cam, criterion="X",
                      candidates=400, seed=1)
    views = np.linalg.inv(plan.poses["B"])                            # the board in the camera frame
    rng = np.random.default_rng(0)
    got = []
    for _ in range(3):
        obs = projected_corners(BOARD, DEFAULT_CAMERA, views, rng, sigma_px=0.3)
        assert all(len(im.ids) == BOARD.n_points for im in obs.images)
        r = calibrate_from_observations(gaussian_noise(plan.poses["A"], cov_A, rng), obs, camera=DEFAULT_CAMERA,
                                        intrinsics="fixed", cov_A=cov_A)
        C = r.covariance("X")
        got.append([np.degrees(np.sqrt(np.trace(C[:3, :3]))), 1e3 * np.sqrt(np.trace(C[3:, 3:]))])
    pred = plan.predicted["X"]
    np.testing.assert_allclose(np.mean(got, axis=0), [pred["rot_deg"], pred["trans_mm"]], rtol=0.1)
    plain = plan_poses(Arm.by_name("ur5"), None, {"X": X, "Y": Y}, 12, {"A": cov_A, "B": np.eye(6) * 1e-8},
                       sensor=Camera(fov_deg=24, range_m=(0.45, 0.8), max_incidence_deg=50), candidates=400, seed=1)
    assert plain.predicted["X"] != pred


def test_reprojection_factors_pickle_and_save_with_the_graph(tmp_path):
    import pickle

    from axbycz.factors import load_graph, save_graph

    rng = np.random.default_rng(15)
    sc = image_scenario(3, rng)
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
    kx, ky, kk = (gtsam.symbol(c, 0) for c in "xyk")
    noise = gtsam.noiseModel.Isotropic.Sigma(2 * len(obs.images[0].ids), 0.3)
    f_var = reprojection_factor("eye_in_hand", {"X": kx, "Y": ky}, {"A": sc.A[0]}, obs.points(0), obs.images[0].uv,
                                noise, kk)
    f_fix = reprojection_factor("eye_in_hand", {"X": kx, "Y": ky}, {"A": sc.A[0]}, obs.points(0), obs.images[0].uv,
                                noise, K9)
    v = gtsam.Values()
    v.insert(kx, gtsam.Pose3(sc.truth["X"]).retract(rng.normal(0, 1e-3, 6)))
    v.insert(ky, gtsam.Pose3(sc.truth["Y"]))
    v.insert(kk, K9 * 1.001)
    for f in (f_var, f_fix):
        g = pickle.loads(pickle.dumps(f))
        assert list(g.keys()) == list(f.keys()) and g.error(v) == pytest.approx(f.error(v), rel=1e-14)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(f_var)
    graph.add(gtsam.PriorFactorVector(kk, K9, gtsam.noiseModel.Isotropic.Sigma(9, 1.0)))
    path = str(tmp_path / "g.pkl")
    save_graph(path, graph, v)
    g2, v2 = load_graph(path)
    assert g2.size() == 2 and g2.error(v2) == pytest.approx(graph.error(v), rel=1e-14)


def test_mistakes_are_named_for_images():
    """The pose stage's diagnoses said in the terms of images: a board printed 1% small is a
    warning about the board's size; images shifted against the poses and the wrong mount are
    refused with the fix."""
    from axbycz.errors import ImplausibleDataError

    rng = np.random.default_rng(31)
    sc = image_scenario(25, rng, arm_sigma=(1e-4, 1e-4))
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.3)
    small = Observations(Board.chessboard(9, 6, 0.025 * 1.01), obs.images, [], obs.size, [], obs.order)
    r = calibrate_from_observations(sc.A, small, camera=DEFAULT_CAMERA, intrinsics="fixed")
    assert any("board's points fit better scaled by 0.99" in w and "size looks off" in w for w in r.warnings)
    clean = calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, intrinsics="fixed")
    assert not clean.warnings and clean.pose_result.diagnostics.scale_test["warned"] is False
    shifted = Observations(BOARD, obs.images[1:], [], obs.size, [], obs.order[1:])
    with pytest.raises(ImplausibleDataError, match="images look shifted by one against the arm's poses"):
        calibrate_from_observations(sc.A[:-1], shifted, camera=DEFAULT_CAMERA, intrinsics="fixed")
    with pytest.raises(ImplausibleDataError, match=r"problem='eye_in_hand' \(CLI --mount eye_in_hand\)"):
        calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, intrinsics="fixed", problem="eye_to_hand")


@pytest.mark.slow
def test_rendered_images_pixel_fit_is_honest_and_beats_the_usual_pipeline():
    """16 sets of 12 rendered images (blur 1 px, sensor noise 8 grey levels: corners good to
    about 0.06 px), the board detected by the real detector.  The pixel fit's mean NEES of X is in
    the 99% band, intrinsics given or estimated; with them estimated jointly it beats the usual
    pipeline (OpenCV's calibrateCamera, PnP, then the default pose call, or OpenCV's hand-eye
    closed forms); with them given it beats PnP + the default pose call."""
    from scipy.stats import chi2

    from axbycz import robot_world
    from axbycz.vision.camera import calibrate_intrinsics
    from axbycz.sim.baselines import HAND_EYE_METHODS, BaselineFailed, opencv_hand_eye

    sets = 16
    renderer = Renderer(DEFAULT_CAMERA, supersample=2)
    nees: dict = {"given": [], "estimated": []}
    err: dict = {"given": [], "estimated": [], "pnp+poses": [], "calibrateCamera+pnp+poses": [], "opencv": []}
    for s in range(sets):
        rng = np.random.default_rng(500 + s)
        sc = image_scenario(12, rng, arm_sigma=(1e-4, 1e-4))
        obs = detect([renderer.render(BOARD, B, rng, noise=8.0, blur_px=1.0) for B in sc.B], BOARD)
        truth = gtsam.Pose3(sc.truth["X"])
        for label, cam in (("given", DEFAULT_CAMERA), ("estimated", None)):
            r = calibrate_from_observations(sc.A, obs, camera=cam, intrinsics="fixed" if cam else None)
            e = gtsam.Pose3.Logmap(truth.between(r.X))
            nees[label].append(e @ np.linalg.solve(r.covariance("X"), e))
            err[label].append(e)
        rows = [obs.order.index(n) for n in obs.names]
        err["pnp+poses"].append(gtsam.Pose3.Logmap(truth.between(
            robot_world(sc.A[rows], pnp_poses(obs, DEFAULT_CAMERA).B).X)))
        K, _ = calibrate_intrinsics([obs.points(i) for i in range(len(obs))], [im.uv for im in obs.images], obs.size)
        B = pnp_poses(obs, K).B
        err["calibrateCamera+pnp+poses"].append(gtsam.Pose3.Logmap(truth.between(robot_world(sc.A[rows], B).X)))
        cands = []
        for m in HAND_EYE_METHODS:
            try:
                cands.append(gtsam.Pose3.Logmap(truth.between(gtsam.Pose3(opencv_hand_eye(sc.A[rows], B, m)))))
            except BaselineFailed:
                pass
        err["opencv"].append(min(cands, key=lambda e: np.linalg.norm(e[3:])))     # the best, by the truth
    lo, hi = chi2.ppf([0.005, 0.995], 6 * sets) / sets
    for label, v in nees.items():
        assert lo < np.mean(v) < hi, (label, np.mean(v))
    rms = {k: (np.sqrt(np.mean(np.sum(np.array(v)[:, :3] ** 2, 1))), np.sqrt(np.mean(np.sum(np.array(v)[:, 3:] ** 2, 1))))
           for k, v in err.items()}
    for other in ("calibrateCamera+pnp+poses", "opencv"):
        assert rms["estimated"][0] < rms[other][0] and rms["estimated"][1] < rms[other][1], rms
    assert rms["given"][0] < rms["pnp+poses"][0] and rms["given"][1] < rms["pnp+poses"][1], rms


@pytest.mark.slow
def test_charuco_partial_views_calibrate():
    """A ChArUco board seen close, partly outside most images: the corners found (by id) in every
    image are used; X within a few sigma of the truth, the intrinsics estimated."""
    from axbycz.planning.planner import Camera

    board = Board.charuco(7, 5, 0.04, 0.03)
    rng = np.random.default_rng(40)
    sc = image_scenario(14, rng, board=board, view=Camera(fov_deg=30, range_m=(0.3, 0.45), max_incidence_deg=50),
                        arm_sigma=(1e-4, 1e-4))
    renderer = Renderer(DEFAULT_CAMERA, supersample=2)
    obs = detect([renderer.render(board, B, rng, noise=4.0) for B in sc.B], board)
    partial = [im for im in obs.images if len(im.ids) < board.n_points]
    assert len(obs.images) == 14 and len(partial) >= 7
    r = calibrate_from_observations(sc.A, obs)
    assert set(r.images) == set(obs.names)
    e = gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth["X"]).between(r.X))
    assert e @ np.linalg.solve(r.covariance("X"), e) < 25


@pytest.mark.slow
def test_intrinsics_from_calibrate_camera_are_refined_by_default():
    """../shared/NOTES.md fact 3: intrinsics fixed at calibrateCamera's values make the covariance
    far too small (their uncertainty left out); the default refines them from those values:
    mean NEES of X in band over 8 rendered sets, while fixed is far above it."""
    from scipy.stats import chi2

    from axbycz.vision.camera import calibrate_intrinsics

    renderer = Renderer(DEFAULT_CAMERA, supersample=2)
    nees: dict = {"default": [], "fixed": []}
    for s in range(8):
        rng = np.random.default_rng(800 + s)
        sc = image_scenario(12, rng, arm_sigma=(1e-4, 1e-4))
        obs = detect([renderer.render(BOARD, B, rng, noise=8.0, blur_px=1.0) for B in sc.B], BOARD)
        K, _ = calibrate_intrinsics([obs.points(i) for i in range(len(obs))], [im.uv for im in obs.images], obs.size)
        for label, mode in (("default", None), ("fixed", "fixed")):
            r = calibrate_from_observations(sc.A, obs, camera=K, intrinsics=mode)
            e = gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth["X"]).between(r.X))
            nees[label].append(e @ np.linalg.solve(r.covariance("X"), e))
    lo, hi = chi2.ppf([0.005, 0.995], 6 * 8) / 8
    assert lo < np.mean(nees["default"]) < hi, np.mean(nees["default"])
    assert np.mean(nees["fixed"]) > 5 * hi


@pytest.mark.slow
def test_arm_error_dominating_the_pixels_is_weighted_right():
    """../shared/NOTES.md fact 2: the arm's pose error (1 mrad / 1 mm here) moves every corner of an
    image together, far beyond the corners' 0.1 px noise.  The arms' poses are variables of the
    pixel fit with their own estimated noise: the corners' noise comes out at 0.1 px, the NEES of
    X in band, and held-out images are predicted as well as by PnP + the pose fit."""
    from scipy.stats import chi2

    from axbycz import robot_world

    sets, nees, px, held = 12, [], [], {"pixels": [], "pnp": []}
    for s in range(sets):
        rng = np.random.default_rng(900 + s)
        sc = image_scenario(25, rng, arm_sigma=(1e-3, 1e-3))
        obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B, rng, sigma_px=0.1)
        train = Observations(BOARD, obs.images[:20], [], obs.size, [], obs.order[:20])
        r = calibrate_from_observations(sc.A[:20], train, camera=DEFAULT_CAMERA, intrinsics="fixed")
        e = gtsam.Pose3.Logmap(gtsam.Pose3(sc.truth["X"]).between(r.X))
        nees.append(e @ np.linalg.solve(r.covariance("X"), e))
        px.append(r.pixel_sigma)
        rp = robot_world(sc.A[:20], pnp_poses(train, DEFAULT_CAMERA).B)
        held["pixels"].append(_heldout_rms(r, sc, obs, range(20, 25), "eye_in_hand"))
        held["pnp"].append(_heldout_rms(rp, sc, obs, range(20, 25), "eye_in_hand"))
    lo, hi = chi2.ppf([0.005, 0.995], 6 * sets) / sets
    assert lo < np.mean(nees) < hi, np.mean(nees)
    assert abs(np.mean(px) - 0.1) < 0.01
    assert np.mean(held["pixels"]) <= 1.02 * np.mean(held["pnp"]), held


def test_held_intrinsics():
    """k3 held while the rest is estimated: with the true camera as the start the recovery is
    exact and k3's covariance rows are zero; the factor's camera Jacobian has the free columns."""
    rng = np.random.default_rng(16)
    sc = image_scenario(12, rng)
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    r = calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, hold=("k3",))
    assert _err(sc.truth["X"], r.X) < 1e-8 and r.camera.distortion[4] == DEFAULT_CAMERA.distortion[4]
    S = r.covariance("camera")
    assert np.all(S[8] == 0) and np.all(S[:, 8] == 0) and np.all(np.diag(S)[:8] > 0)
    assert any("held" in n for n in r.notes)
    with pytest.raises(ValueError, match="not intrinsics"):
        calibrate_from_observations(sc.A, obs, camera=DEFAULT_CAMERA, hold=("k4",))
    P, uv = obs.points(0), obs.images[0].uv
    kx, ky, kk = (gtsam.symbol(c, 0) for c in "xyk")
    f = reprojection_factor("eye_in_hand", {"X": kx, "Y": ky}, {"A": sc.A[0]}, P, uv,
                            gtsam.noiseModel.Unit.Create(2 * len(P)), kk, held={"k3": -0.01, "p1": 4e-4})
    v = gtsam.Values()
    v.insert(kx, gtsam.Pose3(sc.truth["X"]))
    v.insert(ky, gtsam.Pose3(sc.truth["Y"]))
    free = [j for j in range(9) if j not in (6, 8)]
    v.insert(kk, K9[free])
    Ab, _ = f.linearize(v).jacobian()
    H: list = []
    reprojection_error([gtsam.Pose3(sc.A[0]), gtsam.Pose3(sc.truth["X"])], [gtsam.Pose3(sc.truth["Y"])], K9, P, uv, H)
    np.testing.assert_allclose(Ab[:, -7:], H[-1][:, free], atol=1e-12)
    assert f.error(v) < 1e-16


def test_a_wrong_board_is_named_before_every_image_is_read(capsys):
    """Issue 33 item 3: none of the first images shows the board given, a neighbour does: the
    error names it (the CLI with its --board) after the first images only; dictionary names and
    sizes in millimetres are refused when the spec is read."""
    from axbycz.cli import main
    from axbycz.errors import DataFormatError
    from axbycz.io.samples import sample_path
    from axbycz.vision.targets import PROBE_IMAGES, neighbour_boards, parse_board
    folder = sample_path("images")
    read = []
    real_gray = targets._gray

    def counting(im, name):
        read.append(name)
        return real_gray(im, name)
    targets._gray = counting
    try:
        with pytest.raises(DataFormatError, match=r"chessboard:9x6:0.025 is \(in 5 of them\)") as err:
            detect(folder, parse_board("chessboard:8x6:0.025"))
    finally:
        targets._gray = real_gray
    assert len(read) == PROBE_IMAGES and err.value.args[0].fixes[0].cli == "--board chessboard:9x6:0.025"
    poses = os.path.join(folder, "robot.csv")
    assert main(["hand-eye", "--images", folder, "--poses", poses, "--image-column", "image",
                 "--board", "chessboard:8x5:0.025", "--quiet"]) == 2
    assert "--board chessboard:9x6:0.025" in capsys.readouterr().err
    assert parse_board("charuco:5x7:0.04:0.03:5x5_100").dictionary == "DICT_5X5_100"
    with pytest.raises(ValueError, match="unknown ArUco dictionary '5X5_100x'; OpenCV's are DICT_4X4_50"):
        parse_board("charuco:5x7:0.04:0.03:5X5_100x")
    with pytest.raises(ValueError, match=r"20 mm is 0.02"):
        parse_board("chessboard:9x6:20")
    assert parse_board("chessboard:9x6:0.025") not in neighbour_boards(parse_board("chessboard:9x6:0.025"))
    # a board larger than the images show may be a partial view: never taken for a wrong board
    obs = detect(folder, parse_board("chessboard:10x7:0.025"))
    assert not obs.images and len(obs.missing) == len(obs.order)
    counts = []
    obs = detect(folder, parse_board("chessboard:9x6:0.025"), progress=lambda k, n: counts.append((k, n)))
    assert counts[-1] == (len(obs.order), len(obs.order)) and len(counts) == len(obs.order)


def test_pose_files_as_users_have_them(tmp_path, capsys):
    """Issue 33 item 4: row-major 4x4 matrices (16 numbers a line, or 4 lines of 4; MATLAB's and
    robots' exports, --units mm too) read as A; the column 'image' used without --image-column;
    the count mismatch named in the command line's words."""
    from axbycz.cli import main
    from axbycz.errors import DataFormatError
    from axbycz.io.pose_files import load_dataset
    from axbycz.io.samples import sample_path
    folder = sample_path("images")
    A = load_dataset(os.path.join(folder, "robot.csv"), poses=("A",), label_columns=("image",)).poses["A"]
    np.savetxt(tmp_path / "m16.txt", A.reshape(-1, 16), fmt="%.12f")
    np.savetxt(tmp_path / "m4.csv", A.reshape(-1, 4), fmt="%.12f", delimiter=",")
    mm = A.copy()
    mm[:, :3, 3] *= 1e3
    np.savetxt(tmp_path / "mm.txt", mm.reshape(-1, 16), fmt="%.9f")
    for name, units in (("m16.txt", "m"), ("m4.csv", "m"), ("mm.txt", "mm")):
        from axbycz.io.pose_files import PoseFormat
        got = load_dataset(str(tmp_path / name), poses=("A",), fmt=PoseFormat(units)).poses["A"]
        np.testing.assert_allclose(got, A, atol=1e-9)
    with pytest.raises(DataFormatError, match="holds one pose per row; A and B need a pose CSV"):
        load_dataset(str(tmp_path / "m16.txt"), poses=("A", "B"))
    bad = A.reshape(-1, 16).copy()
    bad[2, 12] = 0.5
    np.savetxt(tmp_path / "bad.txt", bad, fmt="%.12f")
    with pytest.raises(DataFormatError, match=r"bad.txt: line 3: the matrix's last row"):
        load_dataset(str(tmp_path / "bad.txt"), poses=("A",))
    board = "chessboard:9x6:0.025"
    assert main(["hand-eye", "--images", folder, "--poses", str(tmp_path / "m16.txt"), "--board", board,
                 "--quiet", "--out", str(tmp_path / "m.json")]) == 0
    assert main(["hand-eye", "--images", folder, "--poses", os.path.join(folder, "robot.csv"), "--board", board]) == 0
    assert "matched to the poses by image name" in capsys.readouterr().out
    np.savetxt(tmp_path / "short.txt", A[:-2].reshape(-1, 16), fmt="%.12f")
    assert main(["hand-eye", "--images", folder, "--poses", str(tmp_path / "short.txt"), "--board", board]) == 2
    err = capsys.readouterr().err
    assert "15 images and 13 poses of A" in err and "--image-column COLUMN" in err and "image_names" not in err


def test_an_inverted_arm_pose_is_never_answered_with_x_and_y_exchanged(tmp_path, capsys):
    """Issue 33 item 2: the arm's poses inverted fit the images exactly as the other mount does,
    with X and Y exchanged in meaning: the refusal names first the fix that keeps the mount
    (--invert A, with X's offset), then the other mount; --invert A works with images."""
    from axbycz.cli import main
    from axbycz.io.pose_files import load_dataset, xyzq_from_matrix
    from axbycz.io.samples import sample_path
    from axbycz.io.truth_files import read_truth
    folder = sample_path("images")
    d = load_dataset(os.path.join(folder, "robot.csv"), poses=("A",), label_columns=("image",))
    inv = tmp_path / "inverted.csv"
    inv.write_text("image,A_x,A_y,A_z,A_qx,A_qy,A_qz,A_qw\n" + "".join(
        n + "," + ",".join(repr(float(v)) for v in xyzq_from_matrix(T)) + "\n"
        for n, T in zip(d.labels["image"], np.linalg.inv(d.poses["A"]))))
    args = ["hand-eye", "--images", folder, "--poses", str(inv), "--board", "chessboard:9x6:0.025"]
    assert main(args + ["--quiet"]) == 5
    err = capsys.readouterr().err
    first, second = err.index("--invert A"), err.index("--mount eye_to_hand")
    assert first < second and "X, the camera, is then 78 mm from the flange" in err
    out = tmp_path / "r.json"
    assert main(args + ["--invert", "A", "--out", str(out)]) == 0
    assert "A inverted as asked (--invert A)" in capsys.readouterr().out
    truth, r = read_truth(os.path.join(folder, "truth.json")), json.loads(out.read_text())
    assert np.linalg.norm(np.array(r["X"]["matrix"])[:3, 3] - truth["X"][:3, 3]) < 1e-3
    assert main(args + ["--invert", "B"]) == 2
    assert "B is measured from the images" in capsys.readouterr().err


def test_reprojection_factors_travel_in_graph_files(tmp_path):
    """A graph of reprojection factors (intrinsics a variable, or fixed; a robust pixel noise)
    saved as plain data and loaded back: the same error at the same values."""
    from axbycz.factors import load_graph, save_graph
    rng = np.random.default_rng(3)
    sc = image_scenario(3, rng, problem="eye_in_hand")
    obs = projected_corners(BOARD, DEFAULT_CAMERA, sc.B)
    P, uv = obs.points(0), obs.images[0].uv + 0.3
    kx, ky, ka, kk = (gtsam.symbol(c, 0) for c in "xyak")
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.345),
                                            gtsam.noiseModel.Isotropic.Sigma(2 * len(P), 0.3))
    graph = gtsam.NonlinearFactorGraph()
    graph.add(reprojection_factor("eye_in_hand", {"X": kx, "Y": ky, "A": ka}, {}, P, uv, robust, kk))
    graph.add(reprojection_factor("eye_in_hand", {"X": kx, "Y": ky}, {"A": gtsam.Pose3(sc.A[0])}, P, uv,
                                  gtsam.noiseModel.Unit.Create(2 * len(P)), K9))
    v = gtsam.Values()
    for k, T in ((kx, sc.truth["X"]), (ky, sc.truth["Y"]), (ka, sc.A[0])):
        v.insert(k, gtsam.Pose3(T))
    v.insert(kk, K9)
    save_graph(str(tmp_path / "pixels.graph"), graph, v)
    g2, v2 = load_graph(str(tmp_path / "pixels.graph"))
    for i in range(2):
        assert g2.at(i).error(v2) == pytest.approx(graph.at(i).error(v), rel=1e-12)


def test_pose_stage_advice_the_pixel_fit_cannot_take_is_not_passed_on():
    """Issue 33 item 6: a pose-stage warning whose fix is a covariance, noise model or scale (none
    of which a calibration from images takes) is not a note there; others are."""
    from axbycz.findings import Finding, Fix
    from axbycz.vision.image_calibration import pose_stage_notes
    sandwich = Finding("the sandwich raises a sigma 1.8x: {fix}", kind="warning", code="sandwich",
                       fixes=(Fix("covariance", "sandwich"),))
    other = Finding("X's translation is 612 mm: {fix}", kind="warning", code="offset",
                    fixes=(Fix("limits", ...),))
    assert pose_stage_notes([sandwich, other]) == [f"pose-level fit (PnP poses): {other}"]


def _rendered(board, n: int, seed: int) -> tuple:
    """(scenario, images, observations, px distance of every detected corner from its true
    projection) of ``n`` rendered eye-in-hand views of ``board``."""
    rng = np.random.default_rng(seed)
    sc = image_scenario(n, rng, problem="eye_in_hand", board=board, arm_sigma=(1e-4, 1e-4))
    renderer = Renderer(DEFAULT_CAMERA, supersample=2)
    images = [renderer.render(board, B, rng) for B in sc.B]
    obs = detect(images, board)
    return sc, images, obs, _corner_errors(obs, board, sc.B)


def _corner_errors(obs, board, B_true) -> np.ndarray:
    """px distance of every detected corner from its true projection (images named image_<i>)."""
    import cv2
    errors = []
    for im in obs.images:
        B = B_true[int(im.name.split("_")[1])]
        uv, _ = cv2.projectPoints(board.points[im.ids], cv2.Rodrigues(B[:3, :3])[0], B[:3, 3], DEFAULT_CAMERA.K,
                                  DEFAULT_CAMERA.dist)
        errors += list(np.linalg.norm(uv.reshape(-1, 2) - im.uv, axis=1))
    return np.array(errors)


def test_kalibr_aprilgrid_detected_and_calibrated(tmp_path):
    """Issue 33 item 5: Kalibr's AprilGrid (its target YAML read; the tags' corners in Kalibr's
    order and frame), rendered as Kalibr prints it (two-bit tag borders, corner squares): corners
    found to 0.15 px RMS, a hand-eye calibration from them within its covariance; a grid with
    more tags than the spec says is named."""
    from axbycz.vision.targets import Board, read_kalibr_target
    spec = tmp_path / "aprilgrid.yaml"
    spec.write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 5\ntagSize: 0.03\ntagSpacing: 0.3\n")
    board = parse_board(str(spec))
    assert board == Board.aprilgrid(6, 5, 0.03, 0.3) == read_kalibr_target(str(spec))
    assert board.n_points == 120 and np.allclose(board.points[39, :2], [0.039 + 0.03, 0.039 + 0.03])   # tag 7's
    assert np.allclose(board.points[[0, 1, 12, 13], :2], [[0, 0], [0.03, 0], [0, 0.03], [0.03, 0.03]])  # Kalibr's ids
    sc, images, obs, errors = _rendered(board, 14, 1)
    assert len(obs.images) >= 10 and np.sqrt(np.mean(np.square(errors))) < 0.15
    r = calibrate_from_observations(sc.A, obs, problem="eye_in_hand")
    for k in ("X", "Y"):                       # (mean NEES 8-9 over six such sets: see the notes)
        xi = gtsam.Pose3.Logmap(r.estimates[k].between(gtsam.Pose3(sc.truth[k])))
        assert np.degrees(np.linalg.norm(xi[:3])) < 0.1 and np.linalg.norm(xi[3:]) < 5e-4, (k, xi)
    with pytest.raises(DataFormatError, match="tag id .* has tags 0..19: the grid has more tags"):
        detect(images[:3], Board.aprilgrid(5, 4, 0.03, 0.3))


def test_a_single_marker_is_a_target():
    """Issue 33 item 5: one ArUco / AprilTag marker (``marker:SIZE_M:ID:DICT``), its four corners
    in OpenCV's order and frame: rendered views detected to 0.3 px RMS and a hand-eye calibration
    with the camera known to 0.2 deg / 5 mm; another id is not taken for it."""
    board = parse_board("marker:0.12:7:APRILTAG_36h11")
    assert board.spec() == "marker:0.12:7:DICT_APRILTAG_36h11" and board.n_points == 4
    sc, images, obs, errors = _rendered(board, 20, 2)
    assert len(obs.images) >= 15 and np.sqrt(np.mean(np.square(errors))) < 0.3
    r = calibrate_from_observations(sc.A, obs, problem="eye_in_hand", camera=DEFAULT_CAMERA, intrinsics="fixed")
    xi = gtsam.Pose3.Logmap(r.estimates["X"].between(gtsam.Pose3(sc.truth["X"])))
    assert np.degrees(np.linalg.norm(xi[:3])) < 0.2 and np.linalg.norm(xi[3:]) < 5e-3
    other = detect(images[:3], parse_board("marker:0.12:8:DICT_APRILTAG_36h11"))
    assert not other.images and "marker 8 of DICT_APRILTAG_36h11 not found (ids seen: [7])" in other.missing[0][1]


def test_review_image_refusals_and_matrix_files(tmp_path):
    """Review: an array cov_B for images is refused naming it (it crashed on comparing an array);
    a matrix pose file with a label column asked for is named, not a KeyError."""
    from axbycz.cli import main
    from axbycz.io.pose_files import load_dataset
    from axbycz.io.samples import sample_path
    folder = sample_path("images")
    obs = detect(folder, parse_board("chessboard:9x6:0.025"))
    rows = load_dataset(os.path.join(folder, "robot.csv"), poses=("A",), label_columns=("image",))
    with pytest.raises(ValueError, match="cov_B=given: a calibration from images takes no cov_B"):
        calibrate_from_observations(rows.poses["A"], obs, image_names=list(rows.labels["image"]), cov_B=np.eye(6))
    np.savetxt(tmp_path / "m.txt", rows.poses["A"].reshape(-1, 16), fmt="%.12f")
    assert main(["hand-eye", "--images", folder, "--poses", str(tmp_path / "m.txt"), "--image-column", "image",
                 "--board", "chessboard:9x6:0.025", "--quiet"]) == 2
