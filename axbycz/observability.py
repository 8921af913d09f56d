"""Which directions of the unknowns the data determine, from the information matrix.

The information matrix Lambda (blocks per unknown, each [rotation; translation] in the
Pose3 tangent, right perturbation) is scaled to unit diagonal; eigenvalues of the scaled
matrix far below its largest mark directions the data cannot determine.  Under noise a
degenerate set is not exactly singular: the noise itself perturbs the Jacobian by about the
relative noise level ``sigma_eff`` (rotation sigma in rad, translation sigma over the data's
length scale), so a scaled eigenvalue below ``noise_floor = ratio * sigma_eff^2`` is
information the noise alone could have made (measured on the PUMA cell at medium noise:
degenerate sets 0.05-0.13 sigma_eff^2, generic sets of 5 to 20 measurements >= 8.6e3
sigma_eff^2; the default ratio 10 sits between with two orders of margin each side).  Where it is
regular, the posterior covariance Lambda^-1 flags rotation (translation) directions whose
standard deviation exceeds ``max_sigma_rot`` rad (``max_sigma_trans`` m): determined on
paper, meaningless in practice.  Axes are unit vectors in the unknown's own frame (frame b
of T_a_b, where the right perturbation acts).
"""
from __future__ import annotations

import numpy as np

from axbycz.errors import DegenerateDataError

__all__ = ["undetermined_directions", "check_observability", "describe_directions",
           "motion_excitation", "check_motion_excitation", "weak_directions"]

_KINDS = (("rotation", slice(0, 3)), ("translation", slice(3, 6)))
#: A scalar unknown (the scale of a sensor known up to scale) is one column of Lambda.
SCALAR_NAMES = ("scale",)
SCALAR_KIND = "scale"


def _blocks(names) -> list:
    """(name, first column, kinds) of each unknown: a Pose3 takes 6 columns, a scalar (the
    scale, a time shift "dt_*") 1."""
    out: list = []
    start = 0
    for name in names:
        if name in SCALAR_NAMES or name.startswith("dt_"):
            out.append((name, start, ((SCALAR_KIND, slice(0, 1)),)))
            start += 1
        else:
            out.append((name, start, _KINDS))
            start += 6
    return out
_MAX_DESCRIBED = 4      # directions spelled out in a message; all are in DegenerateDataError.directions


def undetermined_directions(Lam: np.ndarray, names, *, rel_tol: float = 1e-9,
                            max_sigma_rot: float = 0.5, max_sigma_trans: float = 1.0,
                            noise_floor: float = 0.0) -> tuple:
    """Undetermined directions and the scaled condition number of ``Lam``.

    Returns (directions, condition) where directions is a list of dicts with keys
    ``group`` (index of the null direction; parts of one group move together), ``unknown``,
    ``kind``, ``axis`` (unit 3-vector), ``share`` (fraction of the direction in this part)
    and ``sigma`` (rad or m; inf for a direction not determined beyond the noise).
    noise_floor: scaled eigenvalues below it are undetermined at the noise level.
    """
    Lam = 0.5 * (Lam + Lam.T)
    d = np.sqrt(np.clip(np.diag(Lam), 0.0, None))
    dirs: list = []
    scale = np.where(d > 0, d, 1.0)
    Cn = Lam / np.outer(scale, scale)
    w, U = np.linalg.eigh(Cn)
    wmax = max(w[-1], 1e-300)
    condition = float(wmax / max(w[0], 1e-300))
    zero = d <= 1e-300 * max(d.max(), 1e-300)
    singular = [k for k in range(len(w)) if w[k] < max(rel_tol * wmax, noise_floor)]
    blocks = _blocks(names)
    for g, k in enumerate(singular):
        v = U[:, k] / scale
        u = U[:, k]
        parts = []
        for name, start, kinds in blocks:
            for kind, sl in kinds:
                idx = np.arange(start, start + 6)[sl] if kind != SCALAR_KIND else np.array([start])
                share = float(np.sum(u[idx] ** 2))
                if share > 0.05:
                    axis = v[idx] / max(float(np.linalg.norm(v[idx])), 1e-300) if kind != SCALAR_KIND \
                        else np.ones(1)
                    parts.append({"group": g, "unknown": name, "kind": kind, "axis": axis,
                                  "share": share, "sigma": float("inf")})
        dirs.extend(sorted(parts, key=lambda p: -p["share"]))
    if np.any(zero) and not singular:
        for c in np.flatnonzero(zero):
            name, start, kinds = next(b for b in blocks if b[1] <= c < b[1] + (1 if b[2][0][0] == SCALAR_KIND else 6))
            r = int(c) - start
            if kinds[0][0] == SCALAR_KIND:
                kind, axis = SCALAR_KIND, np.ones(1)
            else:
                kind = "rotation" if r < 3 else "translation"
                axis = np.zeros(3)
                axis[r % 3] = 1.0
            dirs.append({"group": len(dirs), "unknown": name, "kind": kind, "axis": axis,
                         "share": 1.0, "sigma": float("inf")})
    if dirs:
        return dirs, float("inf")
    if not (np.isfinite(max_sigma_rot) or np.isfinite(max_sigma_trans)):
        return dirs, condition
    cov = np.linalg.inv(Lam)
    g = 0
    for name, start, kinds in blocks:
        if kinds[0][0] == SCALAR_KIND:
            continue
        for (kind, sl), limit in zip(_KINDS, (max_sigma_rot, max_sigma_trans)):
            idx = np.arange(start, start + 6)[sl]
            cw, cv = np.linalg.eigh(cov[np.ix_(idx, idx)])
            if np.sqrt(max(cw[-1], 0.0)) > limit:
                dirs.append({"group": g, "unknown": name, "kind": kind, "axis": cv[:, -1],
                             "share": 1.0, "sigma": float(np.sqrt(cw[-1]))})
                g += 1
    return dirs, condition


def weak_directions(Lam: np.ndarray, names, noise_floor: float) -> list:
    """Directions whose scaled information is below ``noise_floor`` though the matrix is
    regular: determined, but weakly (a note, not a refusal).  As undetermined_directions,
    each part with ``sigma`` its posterior standard deviation along its own axis (rad or m;
    for the scalar parts, in their unit)."""
    dirs, _ = undetermined_directions(Lam, names, max_sigma_rot=np.inf, max_sigma_trans=np.inf,
                                      noise_floor=noise_floor)
    if not dirs:
        return []
    cov = np.linalg.inv(0.5 * (Lam + Lam.T))
    starts = {name: (start, kinds) for name, start, kinds in _blocks(names)}
    for p in dirs:
        start, kinds = starts[p["unknown"]]
        if p["kind"] == SCALAR_KIND:
            p["sigma"] = float(np.sqrt(max(cov[start, start], 0.0)))
            continue
        sl = dict(kinds)[p["kind"]]
        idx = np.arange(start, start + 6)[sl]
        a = p["axis"]
        p["sigma"] = float(np.sqrt(max(a @ cov[np.ix_(idx, idx)] @ a, 0.0)))
    return dirs


def describe_weak(directions) -> str:
    """One clause per weakly determined direction with its posterior sigma."""
    groups: dict = {}
    for p in directions:
        groups.setdefault(p["group"], []).append(p)
    out = []
    for parts in list(groups.values())[:_MAX_DESCRIBED]:
        txt = []
        for p in parts:
            if p["kind"] == SCALAR_KIND:
                txt.append(f"{p['unknown']} (sigma {p['sigma']:.3g})")
                continue
            val, unit = ((np.degrees(p["sigma"]), "deg") if p["kind"] == "rotation" else (1e3 * p["sigma"], "mm"))
            txt.append(f"{p['unknown']} {p['kind']} {'about' if p['kind'] == 'rotation' else 'along'} "
                       f"[{', '.join(f'{a:+.3f}' for a in p['axis'])}] (sigma {val:.3g} {unit})")
        out.append(" coupled with ".join(txt))
    more = len(groups) - _MAX_DESCRIBED
    return "; ".join(out) + (f"; and {more} more" if more > 0 else "")


def describe_directions(directions) -> str:
    """One line per undetermined direction, e.g. ``X rotation about [0, 0, 1]``."""
    lines = []
    groups: dict = {}
    for p in directions:
        groups.setdefault(p["group"], []).append(p)
    shown = list(groups.values())
    more = len(shown) - _MAX_DESCRIBED
    for parts in shown[:_MAX_DESCRIBED]:
        desc = " coupled with ".join(
            (f"the time offset of {p['unknown'][3:]}" if p["unknown"].startswith("dt_") else "the scale of B")
            if p["kind"] == SCALAR_KIND else
            f"{p['unknown']} {p['kind']} {'about' if p['kind'] == 'rotation' else 'along'} "
            f"[{', '.join(f'{a:+.3f}' for a in p['axis'])}]" for p in parts)
        sig = parts[0]["sigma"]
        if np.isinf(sig):
            lines.append(f"{desc}: not determined by the data (no information beyond what the "
                         f"noise alone gives)")
        else:
            unit = "deg" if parts[0]["kind"] == "rotation" else "mm"
            val = np.degrees(sig) if unit == "deg" else 1e3 * sig
            lines.append(f"{desc}: posterior sigma {val:.3g} {unit}, too weakly determined")
    if more > 0:
        lines.append(f"and {more} more direction(s) (see the error's .directions)")
    return "; ".join(lines)


def check_observability(Lam: np.ndarray, names, problem: str, **limits) -> float:
    """Raise DegenerateDataError naming each undetermined unknown and direction.

    Returns the scaled condition number of the information matrix otherwise.
    """
    dirs, condition = undetermined_directions(Lam, names, **limits)
    if dirs:
        raise DegenerateDataError(
            f"{problem}: degenerate data (motions do not excite every direction): "
            + describe_directions(dirs)
            + " (axes in each unknown's own frame). Add measurements with rotations about "
            "non-parallel axes.", dirs)
    return condition


def motion_excitation(rotations: np.ndarray, relative: bool = True) -> tuple:
    """Spread of an arm's rotation axes: (sigmas (3,) rad, ascending; principal axes (3, 3)).

    rotations: (N, 3, 3); with ``relative`` the rotation vectors are those of
    ``R_0^T R_i`` (absolute poses), else of ``R_i`` itself (relative motions).  The sigmas are
    the square roots of the eigenvalues of ``mean(w w^T)``: a second sigma near zero means
    every rotation is about one axis (the last principal axis, in the frame of pose 0's
    child), all three near zero means no rotation at all.
    """
    from scipy.spatial.transform import Rotation

    R = np.asarray(rotations, dtype=float)
    if relative:
        R = np.swapaxes(R[:1], 1, 2) @ R[1:]
    if len(R) == 0:
        return np.zeros(3), np.eye(3)
    w = Rotation.from_matrix(R).as_rotvec()
    lam, U = np.linalg.eigh(w.T @ w / len(w))
    return np.sqrt(np.clip(lam, 0.0, None)), U


def check_motion_excitation(arms, problem: str, limit_rad: float,
                            limit_name: str = "largest plausible arm noise") -> None:
    """Refuse arms whose rotations do not span two axes by more than ``limit_rad`` (the
    largest plausible arm noise): then the unknowns on that arm's side are undetermined
    whatever the noise, and no fit is needed to say so.

    arms: list of (pose name, frame name, unknowns on its side, (N, 3, 3) rotations, relative).
    """
    dirs: list = []
    for pose, frame, unknowns, R, relative in arms:
        sig, U = motion_excitation(R, relative)
        if sig[1] >= limit_rad:
            continue
        axis = U[:, 2]
        none = sig[2] < limit_rad
        for name in unknowns:
            if none:
                dirs.append({"group": len(dirs), "unknown": name, "kind": "rotation", "axis": axis,
                             "share": 1.0, "sigma": float("inf"), "frame": frame, "pose": pose})
            else:
                for kind in ("rotation", "translation"):
                    dirs.append({"group": len(dirs), "unknown": name, "kind": kind, "axis": axis,
                                 "share": 1.0, "sigma": float("inf"), "frame": frame, "pose": pose})
        what = ("do not rotate" if none else
                f"all rotate about one axis [{', '.join(f'{a:+.3f}' for a in axis)}] ({frame} frame)")
        spread = np.degrees(sig[2] if none else sig[1])
        raise DegenerateDataError(
            f"{problem}: degenerate data: the {pose} poses {what}: their rotations span "
            f"{'any axis' if none else 'a second axis'} by {spread:.3g} deg RMS, less than the "
            f"{limit_name} ({np.degrees(limit_rad):.3g} deg), so {unknowns[0]} rotation "
            f"{'' if none else 'about and translation along that axis '}"
            f"{'and ' + ', '.join(unknowns[1:]) + ' ' if len(unknowns) > 1 else ''}"
            f"{'are' if len(unknowns) > 1 else 'is'} not determined. Add measurements with "
            f"rotations about non-parallel axes.", dirs)
