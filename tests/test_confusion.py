"""The confusion matrix of the diagnosis: each usual mistake x each problem x noise-free and
noisy data.  The cause named is the mistake (or, where two mistakes fit exactly alike, one of
the pair, with both named), and the named fix applied gives a clean calibration."""
import functools

import numpy as np
import pytest

from axbycz.findings import in_words
import axbycz
from axbycz.errors import ImplausibleDataError
from axbycz.calibration import hand_eye, robot_world
from axbycz.engine.metrics import tangent_error
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.protocols import eye_in_hand
from axbycz.sim.scenario import default_scenario
from axbycz.sim.synthetic import random_axxb_problem, random_axyb_problem, random_problem

NOISE = isotropic_covariance(np.radians(0.05), 0.3e-3)


def _puma(rng):
    cell = default_scenario()
    d = cell.sample(40, rng)
    return {"A": d.A, "B": d.B, "C": d.C}


def _far(rng):
    return eye_in_hand(rng, 30, distance_m=(1.5, 3.0), lateral_m=0.3, tilt_deg=20.0).measurements


def _near(rng, n=30):
    """A close target seen at steep angles: rotations of the view larger, lever arms shorter."""
    return eye_in_hand(rng, n, distance_m=(0.25, 0.5), lateral_m=0.1, tilt_deg=50.0).measurements


def _near_camera_pose(rng):
    m = _near(rng)
    return {"A": m["A"], "B": np.linalg.inv(m["B"])}


def _near_motions(rng):
    m = _near(rng, 61)
    i = np.arange(0, 60, 2)
    return {"A": np.linalg.inv(m["A"][i + 1]) @ m["A"][i], "B": m["B"][i + 1] @ np.linalg.inv(m["B"][i])}


def _still(rng):
    from axbycz.sim.protocols import one_arm_still
    return one_arm_still(rng, trials=4, per_trial=10).measurements


def _eye_in_hand_camera_pose(rng):
    m = eye_in_hand(rng, 30).measurements        # AX=YB's B: the camera in the target frame
    return {"A": m["A"], "B": np.linalg.inv(m["B"])}


def _eye_in_hand_motions(rng):
    m = eye_in_hand(rng, 61).measurements        # AX=XB from the motions of disjoint pairs
    i = np.arange(0, 60, 2)
    return {"A": np.linalg.inv(m["A"][i + 1]) @ m["A"][i], "B": m["B"][i + 1] @ np.linalg.inv(m["B"][i])}


PROBLEMS = {
    "AXB=YCZ random": (lambda rng: random_problem(40, rng).measurements, lambda m: axbycz.calibrate(**m)),
    "AXB=YCZ two PUMAs": (_puma, lambda m: axbycz.calibrate(**m)),
    "AXB=YCZ one arm still": (_still, lambda m: axbycz.calibrate(**m)),
    "robot-world": (lambda rng: eye_in_hand(rng, 30).measurements, lambda m: robot_world(m["A"], m["B"])),
    "robot-world far": (_far, lambda m: robot_world(m["A"], m["B"])),
    "hand-eye": (lambda rng: eye_in_hand(rng, 30).measurements, lambda m: hand_eye(m["A"], m["B"])),
    "hand-eye far": (_far, lambda m: hand_eye(m["A"], m["B"])),
    "AX=YB": (lambda rng: random_axyb_problem(30, rng).measurements, lambda m: axbycz.calibrate_axyb(**m)),
    "AX=YB eye in hand": (_eye_in_hand_camera_pose, lambda m: axbycz.calibrate_axyb(**m)),
    "AX=XB": (lambda rng: random_axxb_problem(30, rng).measurements, lambda m: axbycz.calibrate_axxb(**m)),
    "AX=XB eye in hand": (_eye_in_hand_motions, lambda m: axbycz.calibrate_axxb(**m)),
    "robot-world near": (_near, lambda m: robot_world(m["A"], m["B"])),
    "hand-eye near": (_near, lambda m: hand_eye(m["A"], m["B"])),
    "AX=YB eye in hand near": (_near_camera_pose, lambda m: axbycz.calibrate_axyb(**m)),
    "AX=XB eye in hand near": (_near_motions, lambda m: axbycz.calibrate_axxb(**m)),
}
#: Mistakes that fit exactly alike with other unknowns (AXB=YCZ: B inverted or A and C swapped,
#: with X and Z exchanged and Y inverted; AX=XB: A or B inverted, with X inverted, or either
#: read as absolute poses: the motions of an inverted A, A_j A_i^-1 = X B_j B_i^-1 X^-1, are
#: what absolute poses would give).
ALIKE = {"AXB=YCZ": [{"invert B", "swap A C"}], "AX=XB": [{"invert A", "invert B", "absolute poses"}]}


def _mm(T, s=1e3):
    T = np.array(T, dtype=float)
    T[:, :3, 3] *= s
    return T


def _apply(key, m, undo=False):
    """The mistake ``key`` made on (or, with ``undo``, removed from) the measurements ``m``."""
    if key.startswith("invert "):
        p = key.split()[1]
        return {**m, p: np.linalg.inv(m[p])}
    if key == "swap A C":
        return {**m, "A": m["C"], "C": m["A"]}
    if key.startswith(("wxyz ", "xyzw ")):
        from scipy.spatial.transform import Rotation
        p = key.split()[1]
        T = np.array(m[p], dtype=float)
        q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
        # the mistake: w-first written, read x-first (wxyz) or the reverse; undo is the inverse map
        order = {("wxyz", False): [3, 0, 1, 2], ("wxyz", True): [1, 2, 3, 0],
                 ("xyzw", False): [1, 2, 3, 0], ("xyzw", True): [3, 0, 1, 2]}[(key.split()[0], undo)]
        T[:, :3, :3] = Rotation.from_quat(q[:, order]).as_matrix()
        return {**m, p: T}
    if key == "shuffled":
        return {**m, "B": m["B"][np.random.default_rng(0).permutation(len(m["B"]))]}
    if key == "shift B":            # B's row i + 1 written beside the others' row i
        if undo:                    # the named fix: drop B's last row and the others' first
            return {k: (v[:-1] if k == "B" else v[1:]) for k, v in m.items()}
        return {k: (v[1:] if k == "B" else v[:-1]) for k, v in m.items()}
    s = 1e-3 if undo else 1e3
    if key == "mm all":
        return {k: _mm(v, s) for k, v in m.items()}
    if key == "m as mm":
        return {k: _mm(v, 1 / s) for k, v in m.items()}
    return {**m, key.split()[1]: _mm(m[key.split()[1]], s)}


def _mistakes(poses):
    keys = [f"invert {p}" for p in poses] + [f"mm {p}" for p in poses] + ["mm all", "m as mm", "shuffled",
                                                                           "shift B"]
    keys += [f"wxyz {p}" for p in poses]
    return keys + (["swap A C"] if "C" in poses else [])


#: Known misses (none now: the one-arm-still cell's inverted C, which misfits by little, is found
#: since a quarter of the records flagged runs the diagnosis); strict, so a fix shows.
KNOWN_MISSES: set = set()
#: The cells added second (a third geometry per problem) run on noisy data only: make test's budget
SECOND_CELLS = ("AXB=YCZ one arm still", "robot-world far", "hand-eye far", "AX=YB eye in hand", "AX=XB eye in hand",
                "robot-world near", "hand-eye near", "AX=YB eye in hand near", "AX=XB eye in hand near")
CASES = [pytest.param(name, noisy, key, marks=[pytest.mark.xfail(strict=True, reason="known miss")]
                      if (name, noisy, key) in KNOWN_MISSES else [])
         for name, (make, _) in PROBLEMS.items() for noisy in ((True,) if name in SECOND_CELLS else (False, True))
         for key in _mistakes(("A", "B", "C") if name.startswith("AXB=YCZ") else ("A", "B"))]


@functools.lru_cache(maxsize=None)
def _reference(name, noisy, shifted):
    """The clean calibration of a cell (the rows a shift's fix keeps: it loses the first and last),
    computed once for all the mistakes made on it."""
    make, fit = PROBLEMS[name]
    rng = np.random.default_rng(5)
    clean = make(rng)
    if noisy:
        clean = {k: gaussian_noise(v, NOISE, rng) for k, v in clean.items()}
    return fit({k: v[1:-1] for k, v in clean.items()} if shifted else clean)


@pytest.mark.slow
@pytest.mark.parametrize("name, noisy, key", CASES,
                         ids=[f"{c.values[0]}-{'noisy' if c.values[1] else 'exact'}-{c.values[2]}" for c in CASES])
def test_the_mistake_is_named_and_its_fix_works(name, noisy, key):
    make, fit = PROBLEMS[name]
    rng = np.random.default_rng(5)
    clean = make(rng)
    if noisy:
        clean = {k: gaussian_noise(v, NOISE, rng) for k, v in clean.items()}
    bad = _apply(key, clean)
    family = name.split()[0] if name.startswith("AX") else name
    alike = next((group for group in ALIKE.get(family, []) if key in group),
                 {"shift B -1"} if key == "shift B" else {key})
    try:
        r = fit(bad)
    except ImplausibleDataError as exc:
        if key == "shuffled":           # no fix to name: the message says what to check
            assert exc.cause is None and "rows" in str(exc) and "belong together" in str(exc), str(exc)
            return
        assert exc.cause in alike, (exc.cause, str(exc))
        if len(alike) > 1:
            assert "fit alike" in str(exc), str(exc)
        fixed = fit(_apply(key, bad, undo=True))
        ref = _reference(name, noisy, key == "shift B")
        for k in ref.unknowns:
            assert np.abs(tangent_error(fixed.estimates[k], ref.estimates[k].matrix())).max() < 1e-6
        return
    # a scaled world closes the loop: only the arms' reach names the units, as a warning
    assert key in ("mm all", "m as mm"), (key, r.warnings)
    assert any("millimetres" in w and "--units mm" in in_words(w, "cli") for w in r.warnings), r.warnings


@pytest.mark.parametrize("noisy", [False, True])
def test_absolute_poses_given_to_calibrate_axxb_are_named(noisy):
    """Absolute poses (the flange in the base, the target in the camera) passed as AX=XB motions:
    named, and the named fix (hand_eye on the same poses) gives the calibration."""
    rng = np.random.default_rng(7)
    p = eye_in_hand(rng, 30)
    m = {k: gaussian_noise(v, NOISE, rng) for k, v in p.measurements.items()} if noisy else p.measurements
    with pytest.raises(ImplausibleDataError) as exc:
        axbycz.calibrate_axxb(m["A"], m["B"])
    assert exc.value.cause == "absolute poses" and "hand_eye(A, B)" in str(exc.value), str(exc.value)
    r = hand_eye(m["A"], m["B"])
    e = tangent_error(r.X, p.truth["X"])
    assert np.abs(e).max() < (5 * np.sqrt(np.diag(r.covariance("X")))).max() + 1e-9
