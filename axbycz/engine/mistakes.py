"""Plausibility of a calibration: noise levels no sensor or arm has, and the usual mistakes.

A fit whose estimated noise exceeds what any real sensor or arm has (``PlausibilityLimits``),
or whose outliers are most of the data, is not a calibration but a symptom: the data hold a
gross mistake.  :func:`diagnose` then tries the usual ones (each measured pose inverted, A and
C swapped, translations in millimetres in a metre file, quaternions in another order, the
sensor's rows shifted by one, a sensor scale, and the problem's own: absolute poses given as
AX=XB motions) with a quick linear fit each, and
names the one under which the loop fits far better; when none does, no rigid loop fits the
data (rows out of order, wrong pairing, or a wrong arm model).
"""
from __future__ import annotations

import dataclasses

import math
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from axbycz.findings import Finding, Fix

__all__ = ["PlausibilityLimits", "Mistake", "component_limit", "diagnose", "scale_mistake", "unit_mistakes",
           "shift_mistakes", "absolute_motion_mistake", "unpaired_mistake", "noise_fraction", "FIT_FACTOR"]

#: A candidate fix must make the loop fit at least this many times better to be named.
FIT_FACTOR = 10.0
#: Two fixes whose fit factors are within this ratio fit alike (ranked by plausibility).
FIT_TIE = 1.5
#: Of two fixes that fit alike, the one whose sensor offset |t_X| is shorter is named when the
#: other's is OFFSET_RATIO times longer and beyond SENSOR_OFFSET_M (no sensor sits half a
#: metre from its flange); else both are named.
OFFSET_RATIO, SENSOR_OFFSET_M = 2.0, 0.5
#: Fixes whose misfits are both below this fraction of the plausible noise fit exactly: alike.
TIE_FLOOR = 1e-3


@dataclass(frozen=True)
class PlausibilityLimits:
    """Largest plausible 1-sigma noise of a sensor and of an arm's flange pose, the largest
    plausible fraction of outliers, and the longest plausible offset of a sensor or tool from
    its flange (degrees, millimetres)."""

    sensor_rot_deg: float = 5.0
    sensor_trans_mm: float = 50.0
    arm_rot_deg: float = 2.0
    arm_trans_mm: float = 20.0
    max_outlier_fraction: float = 0.5
    #: a hand-eye or tool offset (X, Z: flange -> sensor, flange -> tool) longer than any arm's
    #: tool (half a metre): an estimate beyond it is evidence of a mistake in the data
    offset_mm: float = 500.0

    def pose_limit(self, pose: str, kind: str, sensor: str = "B") -> float:
        """Limit of one pose's block in rad (rotation) or m (translation)."""
        if pose == sensor:
            return math.radians(self.sensor_rot_deg) if kind == "rotation" else 1e-3 * self.sensor_trans_mm
        return math.radians(self.arm_rot_deg) if kind == "rotation" else 1e-3 * self.arm_trans_mm

    def loop_limit(self, poses, kind: str, sensor: str = "B") -> float:
        """Limit of a loop residual's block: root-sum-square of the poses' limits (rad or m)."""
        return math.sqrt(sum(self.pose_limit(p, kind, sensor) ** 2 for p in poses))

    def loop_rotation_sigma(self, poses, sensor: str = "B") -> float:
        return self.loop_limit(poses, "rotation", sensor)


def noise_fraction(components, limits: PlausibilityLimits, sensor: str = "B") -> float:
    """The largest of estimated noise components ((poses, kind, sigma) each, rad or m) as a
    fraction of its plausible limit (0 if none)."""
    return max((float(sigma) / limits.loop_limit(tuple(poses), kind, sensor) for poses, kind, sigma in components),
               default=0.0)


def component_limit(component, limits: PlausibilityLimits, sensor: str = "B") -> float:
    """Limit of a (possibly pooled) noise component: root-sum-square of its members' limits,
    as its sigma is the root-sum-square of theirs; per-axis limits equal isotropic ones."""
    return limits.loop_limit(component.poses, component.kind, sensor)


@dataclass(frozen=True)
class Mistake:
    """A usual data mistake and the transform of the measured poses that undoes it."""

    key: str                      # e.g. "invert B": what --invert / the fix names
    symptom: str                  # e.g. "B looks inverted"
    fix: str                      # what the user should do (a Finding where Python and the CLI say it apart)
    apply: Callable[[dict], dict]


def _advice(template: str, python: str = "", cli: str = "", option: str = "", value=None, **quantities) -> Finding:
    """A fix's words, ``{fix}`` in ``template`` said as Python (``python``) or the CLI (``cli``)
    says it; ``option`` / ``value``: the keyword it sets, where it is one."""
    return Finding(template, kind="refusal", code="mistake-fix", fixes=(Fix(option, value, python=python, cli=cli),),
                   **quantities)


def _inverted(name):
    return lambda d: {**d, name: np.linalg.inv(d[name])}


def _millimetres(name):
    return _scaled((name,), 1e-3)


#: No arm's flange is farther than this from its base (m): arm translations beyond it are
#: millimetres; nearer than MIN_REACH_M, metres read as millimetres.
MAX_REACH_M, MIN_REACH_M = 10.0, 0.005


def unit_mistakes(arrays: Mapping, poses: tuple, sensor: str) -> list:
    """Every translation in millimetres (the arms' flanges beyond any reach) or metres read as
    millimetres (the flanges within millimetres of their bases): a scaled world closes the loop
    as well, so the arms' reach decides."""
    arms = [p for p in poses if p != sensor]
    if not arms:
        return []
    reach = float(np.median(np.concatenate([np.linalg.norm(np.asarray(arrays[p])[:, :3, 3], axis=1)
                                            for p in arms])))
    names = ", ".join(poses)
    if reach > MAX_REACH_M:
        return [Mistake("mm all", f"every translation looks like millimetres (the flanges {reach:.3g} m from "
                        f"their bases, beyond any arm's reach)", _advice("give the translations of {names} in metres{fix}",
                        " (divide them by 1000)", " (--units mm)", "units", "mm", names=names),
                        _scaled(poses, 1e-3))]
    if reach < MIN_REACH_M:
        return [Mistake("m as mm", f"every translation looks like metres read as millimetres (the flanges "
                        f"{1e3 * reach:.3g} mm from their bases)", _advice("give the translations in metres{fix}",
                        cli=" (drop --units mm)"), _scaled(poses, 1e3))]
    return []


def _requaternioned(name, order):
    """The rotations of ``name`` re-read with their quaternion's components in another order:
    ``order`` maps the true (x, y, z, w) to the positions they were read from."""
    def f(d):
        from scipy.spatial.transform import Rotation
        T = np.array(d[name], dtype=float)
        q = Rotation.from_matrix(T[:, :3, :3]).as_quat()          # as read: (x, y, z, w)
        T[:, :3, :3] = Rotation.from_quat(q[:, order]).as_matrix()
        return {**d, name: T}
    return f


def _transposed(name):
    """The rotations of ``name`` transposed, the translations kept (a matrix written by columns)."""
    def f(d):
        T = np.array(d[name], dtype=float)
        T[:, :3, :3] = np.swapaxes(T[:, :3, :3], 1, 2)
        return {**d, name: T}
    return f


def _each(poses: tuple, fix_of):
    """One fix applied to every pose in turn (``fix_of(pose)``: its fix of the data)."""
    def f(d):
        for p in poses:
            d = fix_of(p)(d)
        return d
    return f


def _mistakes(poses: tuple) -> list:
    out = []
    for p in poses:
        # written w, x, y, z into columns read as x, y, z, w: the true x is in the y column, ...
        out.append(Mistake(f"wxyz {p}", f"{p}'s quaternions look written w, x, y, z but read as x, y, z, w",
                           _advice("give {p}'s quaternion columns in the documented order{fix}",
                                   cli=f" (name them {p}_q1..{p}_q4 and pass --quat-order wxyz)", p=p),
                           _requaternioned(p, [1, 2, 3, 0])))
        out.append(Mistake(f"xyzw {p}", f"{p}'s quaternions look written x, y, z, w but read as w, x, y, z",
                           _advice("give them in the documented order{fix}", cli=" (drop --quat-order wxyz)"),
                           _requaternioned(p, [3, 0, 1, 2])))
    if len(poses) > 1:
        # one exporter writes every pose: all of them w first (or x first) at once
        names = ", ".join(poses)
        out.append(Mistake("wxyz all", f"every pose's quaternions ({names}) look written w, x, y, z but read as "
                           f"x, y, z, w", _advice("give the quaternion columns in the documented order{fix}",
                                                cli=" (name them P_q1..P_q4 and pass --quat-order wxyz)"),
                           _each(poses, lambda p: _requaternioned(p, [1, 2, 3, 0]))))
        out.append(Mistake("xyzw all", f"every pose's quaternions ({names}) look written x, y, z, w but read as "
                           f"w, x, y, z", _advice("give them in the documented order{fix}", cli=" (drop --quat-order wxyz)"),
                           _each(poses, lambda p: _requaternioned(p, [3, 0, 1, 2]))))
        out.append(Mistake("transpose all", f"every pose's rotation matrix ({names}) looks transposed (written "
                           f"column by column: R^T where R belongs)",
                           _advice("write the rotations row by row{fix}",
                                   " (swap the rotation block's axes; the translation stays)"),
                           _each(poses, _transposed)))
    for p in poses:
        out.append(Mistake(f"invert {p}", f"{p} looks inverted",
                           _advice("{p} must be {frame}; fix the data{fix}", " (pass its inverse)",
                                   f" (--invert {p})", "invert", p, p=p, frame=_FRAME_TEXT.get(p, p)),
                           _inverted(p)))
    if "A" in poses and "B" in poses and "C" in poses:
        # (in AX=YB, AXB=Y the loop fits A and B exchanged as well, with X and Y inverted)
        out.append(Mistake("swap A B", "A and B look exchanged (the sensor's poses read as arm 1's, e.g. the "
                           "streams' files given the other way round)",
                           _advice("A must be arm 1's flange in its base, B the target in the sensor frame; "
                                   "exchange them{fix}", cli=" (--stream A=... B=..., or the columns)"),
                           lambda d: {**d, "A": d["B"], "B": d["A"]}))
    if "A" in poses and "C" in poses:
        out.append(Mistake("swap A C", "A and C look swapped",
                           _advice("A must come from the arm holding the sensor, C from the arm holding the "
                                   "tool; swap them{fix}", cli=" (swap the columns, or --prefix A=... C=...)"),
                           lambda d: {**d, "A": d["C"], "C": d["A"]}))
    # (all translations in millimetres is self-consistent, a scaled world: no fit can tell)
    for p in poses:
        out.append(Mistake(f"mm {p}", f"the translations of {p} look like millimetres",
                           f"give {p}'s translations in metres", _millimetres(p)))
    return out


#: rows a set needs before a shift by one is a candidate: a shifted set compares n - 1 pairs,
#: and with fewer than this the closed forms fit nearly any pairs (AXB=YCZ's 18 parameters
#: against 6 (n - 1) equations), so a better fit of the shifted rows says nothing
MIN_SHIFT_ROWS = 10


def shift_mistakes(poses: tuple, sensor: str, n: int | None = None) -> list:
    """The sensor's rows shifted by one against the others' (an image missing or a header read
    as data at the top of one column): the loop fits with the sensor's row i +- 1 paired with
    the others' row i (one row fewer); none for fewer than MIN_SHIFT_ROWS rows (``n``)."""
    if sensor not in poses or len(poses) < 2 or (n is not None and n < MIN_SHIFT_ROWS):
        return []
    others = ", ".join(p for p in poses if p != sensor)

    def shifted(k):
        def f(d):
            out = {p: (np.asarray(v)[k:] if p == sensor else np.asarray(v)[:len(v) - k]) if k > 0 else
                   (np.asarray(v)[:len(v) + k] if p == sensor else np.asarray(v)[-k:]) for p, v in d.items()}
            return out
        return f
    return [Mistake(f"shift {sensor} +1", f"{sensor}'s rows look shifted by one against {others}'s (its row "
                    f"i + 1 belongs with their row i)", f"drop {sensor}'s first row and the last row of {others}",
                    shifted(1)),
            Mistake(f"shift {sensor} -1", f"{sensor}'s rows look shifted by one against {others}'s (its row "
                    f"i - 1 belongs with their row i)", f"drop {sensor}'s last row and the first row of {others}",
                    shifted(-1))]


def unpaired_mistake() -> Mistake:
    """AXB=YCZ records taken in runs with one arm still, B's rows out of order within the runs:
    the loop fits once each run is paired by its motions' screw invariants
    (axbycz.engine.correspondence; the runs read from the data by ``still_runs``)."""
    def f(d):
        from axbycz.engine.correspondence import recover_pairing, still_runs
        runs = still_runs(d["A"], d["C"])
        if runs is None:
            return d
        A2, C2, _ = recover_pairing(d["A"], d["B"], d["C"], runs)
        return {**d, "A": A2, "C": C2}
    return Mistake("correspondence unknown", "the rows of B look out of order against A's and C's within the runs "
                   "where one arm holds still",
                   _advice("{fix} pairs them by their motions (the runs are read from the data, or give them: "
                           "{groups})", "calibrate(..., correspondence='unknown')", "--correspondence unknown",
                           "correspondence", "unknown", groups=Finding("{fix}", kind="refusal", code="groups",
                                                                       fixes=(Fix("groups", "labels", python="groups=labels",
                                                                                  cli="--group-column COL"),))), f)


def absolute_motion_mistake() -> Mistake:
    """AX=XB given absolute poses (the flange in the base, the target in the sensor) instead
    of relative motions: the loop fits with the motions of disjoint pairs formed from them."""
    def f(d):
        A, B = np.asarray(d["A"]), np.asarray(d["B"])
        i = np.arange(0, len(A) - 1, 2)
        return {"A": np.linalg.inv(A[i + 1]) @ A[i], "B": B[i + 1] @ np.linalg.inv(B[i])}
    return Mistake("absolute poses", "A and B look like absolute poses (the flange in the base frame, the target "
                   "in the sensor frame), not relative motions",
                   _advice("calibrate absolute poses with {fix}, which uses every pose", "hand_eye(A, B)",
                           "axbycz hand-eye"), f)


_FRAME_TEXT = {"A": "base1 -> flange1 (the flange in the base frame)",
               "B": "sensor -> tool (the target in the sensor frame, as OpenCV's target2cam)",
               "C": "base2 -> flange2 (the flange in the base frame)"}


def _scaled(poses: tuple, s: float):
    """The measurements with the translations of ``poses`` times s."""
    def f(d):
        out = dict(d)
        for p in poses:
            T = np.array(d[p], dtype=float)
            T[:, :3, 3] *= s
            out[p] = T
        return out
    return f


def scale_mistake(sensor: str, s: float) -> Mistake:
    """The sensor's translations known only up to scale: the loop fits with them times s."""
    return Mistake(f"scale {sensor}", f"{sensor}'s translations look scaled (the loop fits with them "
                   f"times {s:.4g})", Finding("{sensor} may be known only up to scale (e.g. monocular visual "
                                               "odometry): pass {fix}, or fix its units", kind="refusal",
                                               code="mistake-fix", fixes=(Fix("scale", "estimate"),),
                                               sensor=sensor), _scaled((sensor,), s))


def _or_inf(misfit: Callable[[dict], tuple], arrays: dict) -> tuple:
    """misfit(arrays), or infinite misfits where the quick fit fails."""
    try:
        return misfit(arrays)
    except (ValueError, np.linalg.LinAlgError):
        return (float("inf"), float("inf"))


def diagnose(arrays: Mapping, misfit: Callable[[dict], tuple], limits: PlausibilityLimits,
             sensor: str = "B", scale_of: Callable[[dict], float] | None = None,
             base_misfit: tuple | None = None, extra: tuple = (), plain: Callable[[dict], tuple] | None = None) -> tuple:
    """The likely mistake behind implausible data.

    arrays: name -> (N, 4, 4) measured poses; misfit(arrays) -> (rotation sigma rad,
    translation sigma m) of the loop after a quick fit (robust, median based).  Returns
    (mistake or None, factor): the mistake whose fix makes the loop fit at least
    ``FIT_FACTOR`` times better (in units of the plausibility limits) and plausible, and that
    factor.  scale_of(arrays) -> the factor of the sensor's translations that fits best (from
    the linear method with a scale): tried after the usual mistakes, named only when it fits
    twice as well as the best of them (a millimetre file is named as such).  base_misfit:
    misfit(arrays) if the caller has it already.  extra: the problem's own candidate mistakes
    (e.g. absolute_motion_mistake for AX=XB).  plain: the same misfit without the robust
    initialization (no consensus): each candidate is screened with it first,
    and only those whose plain fit beats the data as given get the robust ``misfit`` (a fix that
    is right fits better even before its outliers are found; the wrong ones, most of the
    candidates, then cost a closed form instead of a consensus).
    """
    poses = tuple(arrays)
    rot_lim = limits.loop_limit(poses, "rotation", sensor)
    trans_lim = limits.loop_limit(poses, "translation", sensor)

    offsets: dict = {}

    def badness(d, key=None, known=None):
        try:
            r, t, *rest = known if known is not None else misfit(d)
        except (ValueError, np.linalg.LinAlgError):
            return float("inf")
        if rest:
            offsets[key] = float(rest[0])
        return max(r / rot_lim, t / trans_lim)

    base = badness(dict(arrays), known=base_misfit)
    n_rows = len(next(iter(arrays.values()))) if arrays else 0
    candidates = (_mistakes(poses) + unit_mistakes(arrays, poses, sensor) + shift_mistakes(poses, sensor, n_rows)
                  + list(extra))
    if scale_of is not None and sensor in poses:
        try:
            s = float(scale_of(dict(arrays)))
        except (ValueError, np.linalg.LinAlgError):
            s = float("nan")
        # millimetres are the specific case of a scale of 1e-3: named as such
        if np.isfinite(s) and s > 0 and abs(s - 1) > 1e-3 and abs(s / 1e-3 - 1) > 0.1:
            candidates.append(scale_mistake(sensor, s))
    fits = []          # the fixes that make the loop plausible, with their fit factors
    for m in candidates:
        fixed_arrays = m.apply(dict(arrays))
        if plain is not None and badness(fixed_arrays, known=_or_inf(plain, fixed_arrays)) >= base:
            continue
        b = badness(fixed_arrays, m.key)
        if b <= 1.0:
            fits.append((m, base / max(b, 1e-300)))
    if not fits or max(f for _, f in fits) < FIT_FACTOR:
        return None, 1.0
    fits.sort(key=lambda mf: -mf[1])
    # a fitted scale has a free parameter: it must beat a fixed fix clearly to be named
    fixed = [mf for mf in fits if not mf[0].key.startswith("scale")]
    scaled = [mf for mf in fits if mf[0].key.startswith("scale")]
    if scaled and fixed and fixed[0][1] >= FIT_FACTOR and scaled[0][1] <= 2.0 * fixed[0][1]:
        fits = fixed
    best = fits[0]
    # two fixes that fit alike (AX=YB: inverting A or B fits with X and Y exchanged): the one
    # whose hand-eye offset X is shorter is the likely one (a sensor sits near the flange;
    # the other solution puts it where the target is)
    # alike: within FIT_TIE, or both exact (misfits below TIE_FLOOR of the plausible noise)
    exact = base / TIE_FLOOR
    ties = [mf for mf in fits[1:] if (mf[1] * FIT_TIE >= best[1] or mf[1] >= exact) and mf[0].key in offsets]
    if ties and best[0].key in offsets:
        m2, f2 = min(ties, key=lambda mf: offsets[mf[0].key])
        if offsets[m2.key] < offsets[best[0].key]:
            (m2, f2), best = best, (m2, f2)
        m1 = best[0]
        x1, x2 = offsets[m1.key], offsets[m2.key]
        if x2 > max(OFFSET_RATIO * x1, SENSOR_OFFSET_M):
            symptom = (f"{m1.symptom} (undoing '{m2.key}' fits as well, {f2:.3g}x, but puts the sensor {x2:.3g} m "
                       f"from the flange against {x1:.3g} m)")
        else:
            # an exact equivalence (AXB=YCZ: B inverted or A and C swapped, X and Z exchanged;
            # AX=XB: A or B inverted, X inverted): the data cannot tell which
            symptom = (f"{m1.symptom}, or {m2.symptom}: the two fit alike "
                       f"({best[1]:.3g}x and {f2:.3g}x; the sensor {x1:.3g} m and {x2:.3g} m from the flange), "
                       f"so check which")
        best = (dataclasses.replace(m1, symptom=symptom), best[1])
    return best
