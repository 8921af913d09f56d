"""Issue 36 item 1: the option contract (axbycz.engine.option_contract) walked cell by cell on
small simulated data: where an entry point takes an option, the option changes what it should;
where it does not, the call refuses at once naming the option."""
import functools
import os

import gtsam
import numpy as np
import pytest

import axbycz
from axbycz.engine.option_contract import CLI_COMMANDS, CONTRACT, ENTRY_POINTS, OPTIONS
from axbycz.online.online_calibration import OnlineCalibration
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.synthetic import random_axyb_problem, random_problem

COV = isotropic_covariance(1e-3, 1e-3)


@functools.lru_cache(maxsize=None)
def _cells() -> dict:
    """entry point -> (call(**options) -> result, the truth or a start near it, its poses)."""
    from axbycz.kinematics import Arm
    from axbycz.sim.dataset import simulate
    from axbycz.sim.streams import simulate_streams
    from axbycz.vision.targets import detect, parse_board
    rng = np.random.default_rng(0)
    p3 = random_problem(40, rng)
    m3 = p3.noisy({k: COV for k in "ABC"}, rng)
    p2 = random_axyb_problem(40, rng)
    m2 = p2.noisy({k: COV for k in "AB"}, rng)
    h = axbycz.load_dataset(axbycz.sample_path("eye_in_hand"), poses=("A", "B"))
    Ah, Bh = h.poses["A"], h.poses["B"]
    st = simulate_streams(12.0, seed=1, problem="AX=YB", cov_robot=COV, cov_sensor=COV)
    sj = simulate(25, arm1="ur5", arm2="panda", joints=True, encoder_sigma_deg=0.01, seed=3)
    arms = (Arm.from_robot_data("ur5"), Arm.from_robot_data("panda"))
    folder = axbycz.sample_path("images")
    obs = detect(folder, parse_board("chessboard:9x6:0.025"))
    rows = axbycz.load_dataset(os.path.join(folder, "robot.csv"), poses=("A",), label_columns=("image",))

    def online(**kw):
        oc = OnlineCalibration("AXB=YCZ", **kw)
        oc.add(m3["A"], m3["B"], m3["C"])
        oc.flush()
        return oc.result()
    calls = {
        "calibrate": lambda **kw: axbycz.calibrate(m3["A"], m3["B"], m3["C"], **kw),
        "calibrate_axxb": lambda **kw: axbycz.calibrate_axxb(np.linalg.inv(Ah[:-1]) @ Ah[1:], Bh[:-1] @ np.linalg.inv(Bh[1:]),
                                                              **kw),
        "calibrate_axyb": lambda **kw: axbycz.calibrate_axyb(m2["A"], m2["B"], **kw),
        "calibrate_axby": lambda **kw: axbycz.calibrate_axby(Ah, Bh, **kw),
        "hand_eye": lambda **kw: axbycz.hand_eye(Ah, Bh, **kw),
        "robot_world": lambda **kw: axbycz.robot_world(Ah, Bh, **kw),
        "calibrate_streams": lambda **kw: axbycz.calibrate_streams(st.streams, **kw),
        "calibrate_joints": lambda **kw: axbycz.calibrate_joints(sj.q1, sj.B, sj.q2, *arms,
                                                                  encoder_sigma=np.radians(0.01), **kw),
        "calibrate(placement=...)": lambda **kw: axbycz.calibrate(m3["A"], m3["B"], m3["C"],
                                                                  placement=np.arange(40) % 2, **kw),
        "calibrate_from_observations": lambda **kw: axbycz.calibrate_from_observations(
            rows.poses["A"], obs, image_names=list(rows.labels["image"]), **kw),
        "OnlineCalibration": online,
    }
    out = {}
    for name, call in calls.items():
        base = call() if name != "calibrate(placement=...)" else calls["calibrate"]()
        out[name] = (call, {k: base.estimates[k] for k in base.unknowns if k[:1] in "XYZ"})
    return out


def _options(option: str, entry: str, start: dict) -> dict:
    """The keyword arguments that set ``option`` for ``entry``."""
    poses = "ABC" if entry in ("calibrate", "OnlineCalibration", "calibrate(placement=...)") else "AB"
    unknown = "X" if entry == "calibrate_axxb" else "Y"
    return {
        "guess": {"guess": start},
        "scale='estimate'": {"scale": "estimate"},
        "time_offset=None": {"time_offset": None},
        "time_offset={...}": {"time_offset": {"A": 0.02}},
        "offset_start": {"offset_start": {"A": 0.01}},
        "cov_<pose> given": ({"cov_B": COV} if entry == "calibrate_joints" else
                             {"cov_A": COV} if entry == "calibrate_from_observations" else
                             {f"cov_{p}": COV for p in poses}),
        "noise_model='per_axis'": {"noise_model": "per_axis"},
        "noise_model='camera'": {"noise_model": "camera"},
        "robust=None": {"robust": None},
        "robust='cauchy'": {"robust": "cauchy"},
        "method='linear'": {"method": "linear"},
        "method='fixed'": {"method": "fixed", "guess": start},
        "covariance='sandwich'": {"covariance": "sandwich"},
        "covariance='hac'": {"covariance": "hac"},
        "params": {"params": axbycz.CalibrationParams(outlier_alpha=0.5)},
        "hold": ({"hold": ("k3",)} if entry == "calibrate_from_observations" else
                 {"hold": {"X": {"tz": float(start["X"].translation()[2])}}}),
        "prior": {"prior": {unknown: (start[unknown], np.eye(6) * 1e-4)}},
        "correspondence='unknown'": {"correspondence": "unknown"},
    }[option]


def _changed(option: str, r, kw: dict) -> bool:
    """The result shows what ``option`` does."""
    if option == "guess":
        return getattr(r, "initialization", None) is None or r.initialization.method == "guess"
    if option == "scale='estimate'":
        return r.scale is not None
    if option.startswith("time_offset"):
        given = kw["time_offset"] or {"A": 0.0}
        return all(r.time_offsets[k]["value"] == v and not r.time_offsets[k].get("sigma") for k, v in given.items())
    if option == "offset_start":
        return r.time_offsets["A"]["sigma"] is not None
    if option == "cov_<pose> given":
        if hasattr(r, "arm_covariances"):
            return np.allclose(r.arm_covariances["A"], COV)
        return r.noise.source in ("given", "given+estimated") or "B" not in (r.noise.estimated_pose or "")
    if option.startswith("noise_model"):
        return r.noise.model == kw["noise_model"]
    if option.startswith("robust"):
        return getattr(r, "diagnostics", None) is None or r.diagnostics.robust == kw["robust"]
    if option.startswith("method"):
        return r.method == kw["method"] and r.joint_cov is None
    if option.startswith("covariance"):
        return r.diagnostics.covariance == kw["covariance"]
    if option == "params":
        return "0.5" in (r.noise.outlier_rule if hasattr(r, "noise") else str(r.notes)) or hasattr(r, "pixel_sigma")
    if option == "hold":
        if hasattr(r, "pixel_sigma"):
            k3 = 8
            return np.allclose(r.covariance("camera")[k3], 0.0)
        return r.diagnostics.held == kw["hold"]
    if option == "prior":
        return tuple(kw["prior"]) == tuple(r.diagnostics.priors)
    if option == "correspondence='unknown'":
        return r.correspondence is not None
    raise AssertionError(option)


def test_the_contract_covers_every_option_and_entry_point():
    assert set(CONTRACT) == set(OPTIONS)
    assert all(set(row) == set(ENTRY_POINTS) for row in CONTRACT.values())


CELLS = [(o, e) for o in OPTIONS for e in ENTRY_POINTS if o != "correspondence='unknown'" or e != "calibrate"]


@pytest.mark.slow
@pytest.mark.parametrize("option, entry", CELLS, ids=[f"{e}-{o}" for o, e in CELLS])
def test_every_cell_works_or_is_refused_naming_the_option(option, entry):
    call, start = _cells()[entry]
    kw = _options(option, entry, start)
    why = CONTRACT[option][entry]
    if why is None:
        r = call(**kw)
        assert _changed(option, r, kw), (option, entry)
        return
    with pytest.raises((TypeError, ValueError)) as err:
        call(**kw)
    named = [k for k in kw if k != "guess" or option == "guess"]
    assert any(k in str(err.value) for k in named), (option, entry, str(err.value)[:300])


def test_correspondence_unknown_on_runs_with_one_arm_still():
    from axbycz.sim.noise import paper_noise
    from axbycz.sim.protocols import one_arm_still
    rng = np.random.default_rng(9)
    p = one_arm_still(rng, trials=4, per_trial=20)
    A, B, C = (paper_noise("medium")[k].apply(p.measurements[k], rng) for k in "ABC")
    r = axbycz.calibrate(A, B, C, correspondence="unknown", groups=p.info["trial"])
    assert r.correspondence is not None and _changed("correspondence='unknown'", r, {})
    assert gtsam.Pose3(p.truth["Y"]).equals(r.Y, 0.05)


# ---- the command line: each command against the same options, as flags ---------------------
CLI_ENTRIES = CLI_COMMANDS
#: the options as the command line gives them (CalibrationParams has no flag: it is left out)
CLI_OPTIONS = [o for o in OPTIONS if o not in ("params", "time_offset=None", "offset_start")]


@functools.lru_cache(maxsize=None)
def _cli_cells(folder: str) -> dict:
    """command -> (argv, its default result file) in ``folder``."""
    import json
    from axbycz.cli import main
    from axbycz.sim.streams import write_streams
    os.chdir(folder)
    write_streams(".", seed=1)
    assert main(["simulate", "--arm1", "ur5", "--arm2", "panda", "--joints", "--encoder-sigma", "0.01", "--n", "25",
                 "--seed", "3", "--out", "joints.csv"]) == 0
    img = axbycz.sample_path("images")
    argvs = {"calibrate FILE": ["calibrate", axbycz.sample_path("default")],
             "hand-eye FILE": ["hand-eye", axbycz.sample_path("eye_in_hand")],
             "robot-world FILE": ["robot-world", axbycz.sample_path("eye_in_hand")],
             "calibrate --stream": ["calibrate", "--stream", "A=robot1.tum", "--stream", "B=camera.tum"],
             "calibrate JOINTS": ["calibrate", "joints.csv", "--arm1", "ur5", "--arm2", "panda", "--encoder-sigma",
                                  "0.01"],
             "hand-eye --images": ["hand-eye", "--images", img, "--poses", os.path.join(img, "robot.csv"), "--board",
                                   "chessboard:9x6:0.025"]}
    out = {}
    for k, (name, argv) in enumerate(argvs.items()):
        base = os.path.join(folder, f"base{k}.json")
        assert main(argv + ["--quiet", "--out", base]) == 0, name
        out[name] = (argv, base, json.load(open(base)))
    return out


def _flags(option: str, command: str, base: str, d: dict) -> list:
    from axbycz.io.pose_files import xyzq_from_matrix
    guess = [f"--guess-{k}={','.join(repr(float(v)) for v in xyzq_from_matrix(np.array(d[k]['matrix'])))}"
             for k in "XYZ" if isinstance(d.get(k), dict)]
    noise = {"calibrate FILE": ["A", "B", "C"], "calibrate JOINTS": ["B"], "hand-eye --images": ["A"]}.get(command,
                                                                                                        ["A", "B"])
    return {
        "guess": guess, "scale='estimate'": ["--scale", "estimate"], "time_offset={...}": ["--time-offset", "0.02"],
        "cov_<pose> given": sum((["--noise", f"{p}=0.05,0.5"] for p in noise), []),
        "noise_model='per_axis'": ["--noise-model", "per_axis"], "noise_model='camera'": ["--noise-model", "camera"],
        "robust=None": ["--robust", "none"], "robust='cauchy'": ["--robust", "cauchy"],
        "method='linear'": ["--method", "linear"], "method='fixed'": ["--method", "fixed"] + guess,
        "covariance='sandwich'": ["--covariance", "sandwich"], "covariance='hac'": ["--covariance", "hac"],
        "hold": (["--hold-intrinsics", "k3"] if command == "hand-eye --images" else
                 ["--hold", f"X.tz={d['X']['matrix'][2][3]!r}"]),
        "prior": ["--prior", f"Y={base}"],
        "correspondence='unknown'": ["--correspondence", "unknown"],
    }[option]


def _cli_changed(option: str, d: dict, flags: list) -> bool:
    """The result file shows what the flag does (an image result holds fewer fields: there the
    run itself is the check)."""
    if "pixels" in d:
        return option != "hold" or np.allclose(np.array(d["camera"]["covariance"])[8], 0.0)
    checks = {
        "guess": lambda: d["initialization"]["method"] == "guess",
        "scale='estimate'": lambda: d["scale"] is not None,
        "time_offset={...}": lambda: d["time_offset_s"]["A"]["value"] == 0.02,
        "cov_<pose> given": lambda: "given" in d["noise"]["source"] or "B" not in (d["noise"]["estimated_pose"] or ""),
        "noise_model='per_axis'": lambda: d["noise"]["model"] == "per_axis",
        "noise_model='camera'": lambda: d["noise"]["model"] == "camera",
        "robust=None": lambda: d["robust"] is None,
        "robust='cauchy'": lambda: d["robust"] == "cauchy",
        "method='linear'": lambda: d["method"] == "linear",
        "method='fixed'": lambda: d["method"] == "fixed",
        "covariance='sandwich'": lambda: d["covariance_kind"] == "sandwich",
        "covariance='hac'": lambda: d["covariance_kind"] == "hac",
        "hold": lambda: d["held"] == {"X": {"tz": float(flags[1].split("=")[1])}},
        "prior": lambda: d["priors"] == ["Y"],
        "correspondence='unknown'": lambda: d["correspondence"] is not None,
    }
    return checks[option]()


CLI_CELLS = [(o, c) for o in CLI_OPTIONS for c in CLI_ENTRIES if not (o == "correspondence='unknown'"
                                                                      and c == "calibrate FILE")]


@pytest.mark.slow
@pytest.mark.parametrize("option, command", CLI_CELLS, ids=[f"{c}-{o}" for o, c in CLI_CELLS])
def test_every_command_takes_or_refuses_each_flag(option, command, tmp_path_factory, capsys):
    """Each command follows its Python call's contract: a flag taken changes the result file as
    it should (a calibration from images holds intrinsics with --hold-intrinsics), a flag refused
    exits 2 naming it."""
    import json
    from axbycz.cli import main
    folder = str(tmp_path_factory.getbasetemp() / "cli_contract")
    os.makedirs(folder, exist_ok=True)
    here = os.getcwd()
    try:
        argv, base, d = _cli_cells(folder)[command]
        os.chdir(folder)
        flags = _flags(option, command, base, d)
        out = os.path.join(folder, f"r-{abs(hash((option, command)))}.json")
        try:
            code = main(argv + flags + ["--quiet", "--out", out])
        except SystemExit as exc:                    # argparse: a flag the command does not have
            code = int(exc.code or 0)
    finally:
        os.chdir(here)
    err = capsys.readouterr().err
    if CONTRACT[option][CLI_ENTRIES[command]] is None:
        assert code == 0, (option, command, err[-400:])
        assert _cli_changed(option, json.load(open(out)), flags), (option, command)
    else:
        assert code == 2 and flags[0].split("=")[0] in err, (option, command, code, err[-400:])
