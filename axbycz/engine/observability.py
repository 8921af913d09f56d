"""Which directions of the unknowns the data determine, from the information matrix.

The information matrix Lambda (blocks per unknown, each [rotation; translation] in the
Pose3 tangent, right perturbation) is scaled to unit diagonal.  A direction is undetermined
when the data cannot fix it, by one of three stated tests (the third and the profile check
of axbycz.engine.checks apply where the first two pass):

1. **Singular**: a scaled eigenvalue below ``rel_tol`` (1e-9) of the largest, the precision of
   the arithmetic and of the data's digits: no information at all.
2. **Posterior sigma beyond the limits**: the largest rotation (translation) standard deviation
   of an unknown above ``max_sigma_rot`` rad (``max_sigma_trans`` m): determined on paper,
   meaningless in practice.
3. **No more information than the noise makes** (:func:`determinacy`).  Measured poses carry
   noise, so the Jacobians at the measurements differ from those at the true poses: a
   direction the true poses leave undetermined (``J_i v = 0``) still gets the information
   ``v^T Lambda v = sum_i |dJ_i(n_i) v|^2`` from the noise ``n_i`` alone.  Its expectation is
   ``v^T N0 v`` with ``N0 = sum_i sum_c D_ic^T S_i^-1 D_ic``, ``D_ic`` the change of J_i under
   a one-sigma move of noise coordinate c (a whitened coordinate of the measured poses' noise),
   ``S_i`` the residual covariance.  The ratio ``q = v^T Lambda v / v^T N0 v`` is 1 on average
   for such a direction and (the true information added) far above 1 for a determined one;
   the directions of smallest q are the generalized eigenvectors of (Lambda, N0).  Under
   "undetermined", ``v^T Lambda v`` is a quadratic form in Gaussian noise (mean ``sum tr G_i``,
   variance ``2 sum tr G_i^2``, ``G_i`` its per-record matrix), referred to a scaled chi-square
   with Satterthwaite's ``nu = (sum tr G_i)^2 / sum tr G_i^2`` degrees of freedom: the direction
   is determined when q exceeds ``chi2_isf(alpha, nu) / nu``, so a direction the data do not
   determine passes with probability ``alpha`` (``determinacy_alpha``, 1e-3).  Since
   ``nu >= 1`` no direction with ``q > chi2_isf(alpha, 1)`` can fail: those are not examined.

Axes are unit vectors in the unknown's own frame (frame b of T_a_b, where the right
perturbation acts).
"""
from __future__ import annotations

import numpy as np

from axbycz.errors import DegenerateDataError
from axbycz.findings import Finding, Fix
from axbycz.engine.stats import chi2_isf

__all__ = ["undetermined_directions", "check_observability", "describe_directions", "describe_weak",
           "noise_information", "determinacy", "refuse", "block_layout", "motion_excitation", "check_motion_excitation"]

_KINDS = (("rotation", slice(0, 3)), ("translation", slice(3, 6)))
#: A scalar unknown (the scale of a sensor known up to scale) is one column of Lambda.
SCALAR_NAMES = ("scale",)
SCALAR_KIND = "scale"


def block_layout(names) -> list:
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


def _parts(u: np.ndarray, scale: np.ndarray, blocks: list, group: int) -> list:
    """The parts of one direction (``u`` unit in the scaled coordinates, ``u / scale`` in the
    tangent): per unknown and kind with more than 5% of it, its axis and share, largest first."""
    v = u / scale
    parts = []
    for name, start, kinds in blocks:
        for kind, sl in kinds:
            idx = np.arange(start, start + 6)[sl] if kind != SCALAR_KIND else np.array([start])
            share = float(np.sum(u[idx] ** 2))
            if share > 0.05:
                axis = v[idx] / max(float(np.linalg.norm(v[idx])), 1e-300) if kind != SCALAR_KIND \
                    else np.ones(1)
                parts.append({"group": group, "unknown": name, "kind": kind, "axis": axis,
                              "share": share, "sigma": float("inf")})
    return sorted(parts, key=lambda p: -p["share"])


def _scaled(Lam: np.ndarray) -> tuple:
    """(symmetric Lambda, scale (its diagonal's square roots, 1 where 0), Lambda scaled to a unit
    diagonal)."""
    Lam = 0.5 * (Lam + Lam.T)
    d = np.sqrt(np.clip(np.diag(Lam), 0.0, None))
    scale = np.where(d > 0, d, 1.0)
    return Lam, scale, Lam / np.outer(scale, scale)


def undetermined_directions(Lam: np.ndarray, names, *, rel_tol: float = 1e-9,
                            max_sigma_rot: float = 0.25, max_sigma_trans: float = 0.25) -> tuple:
    """Directions the information ``Lam`` leaves undetermined by tests 1 and 2 of the module
    docstring, and the scaled condition number of ``Lam``.

    Returns (directions, condition) where directions is a list of dicts with keys
    ``group`` (index of the null direction; parts of one group move together), ``unknown``,
    ``kind``, ``axis`` (unit 3-vector), ``share`` (fraction of the direction in this part)
    and ``sigma`` (rad or m; inf for a direction with no information).
    """
    Lam, scale, Cn = _scaled(Lam)
    w, U = np.linalg.eigh(Cn)
    wmax = max(w[-1], 1e-300)
    condition = float(wmax / max(w[0], 1e-300))
    zero = np.diag(Lam) <= 0
    singular = [k for k in range(len(w)) if w[k] < rel_tol * wmax]
    blocks = block_layout(names)
    dirs: list = []
    for g, k in enumerate(singular):
        dirs.extend(_parts(U[:, k], scale, blocks, g))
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
                             "share": 1.0, "sigma": float(np.sqrt(cw[-1])), "limit": limit})
                g += 1
    return dirs, condition


def noise_information(D: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``N0 = sum_i sum_c D_ic^T W_i D_ic``: the information the measurement noise alone gives
    (module docstring, test 3).  D: (N, C, 6, P) changes of the residual Jacobians under one-sigma
    moves of the C noise coordinates; W: (N, 6, 6) inverse residual covariances."""
    WD = W[:, None] @ D
    N0 = np.einsum("ncip,nciq->pq", D, WD)
    return 0.5 * (N0 + N0.T)


def determinacy(Lam: np.ndarray, D: np.ndarray, W: np.ndarray, names, alpha: float, at_least: int = 1) -> list:
    """Test 3 of the module docstring: the directions whose information could be the noise's.

    Lam: (P, P) information (regular: tests 1 and 2 passed); D, W as :func:`noise_information`;
    alpha in (0, 1]: the level (1 examines nothing).  Returns, smallest q first, one dict per
    generalized eigen-direction with ``q <= chi2_isf(alpha, 1)`` (the only ones that can fail),
    and at least the ``at_least`` of smallest q:
    ``q``, ``q_crit`` (the direction is undetermined when ``q <= q_crit``), ``nu``, ``vector``
    (P,) (the direction scaled to one posterior sigma: ``vector^T Lam vector = 1``) and ``parts``
    (as :func:`undetermined_directions`, each part's ``sigma`` its posterior standard deviation
    along its own axis, rad or m).
    """
    if alpha >= 1:
        return []
    Lam, scale, Cn = _scaled(Lam)
    N0 = noise_information(D, W) / np.outer(scale, scale)
    Li = np.linalg.inv(np.linalg.cholesky(Cn))
    m, U = np.linalg.eigh(Li @ N0 @ Li.T)
    q_any = chi2_isf(alpha, 1)
    cov = np.linalg.inv(Lam)
    blocks = block_layout(names)
    starts = {name: (start, kinds) for name, start, kinds in blocks}
    out: list = []
    for j in range(len(m) - 1, -1, -1):
        if len(out) >= at_least and (m[j] <= 0 or 1.0 / m[j] > q_any):
            break
        u = Li.T @ U[:, j]                         # scaled coordinates, u^T Cn u = 1
        v = u / scale                              # tangent, v^T Lam v = 1
        Dv = D @ v                                 # (N, C, 6)
        G = np.einsum("nci,nij,ndj->ncd", Dv, W, Dv)
        mu = float(np.trace(G, axis1=1, axis2=2).sum())
        nu = max(mu ** 2 / max(float(np.einsum("ncd,ndc->", G, G)), 1e-300), 1.0)
        parts = _parts(u / np.linalg.norm(u), scale, blocks, len(out))
        for p in parts:
            start, kinds = starts[p["unknown"]]
            idx = (np.array([start]) if p["kind"] == SCALAR_KIND else
                   np.arange(start, start + 6)[dict(kinds)[p["kind"]]])
            a = p["axis"]
            p["sigma"] = float(np.sqrt(max(a @ cov[np.ix_(idx, idx)] @ a, 0.0)))
        out.append({"q": float(1.0 / m[j]) if m[j] > 0 else float("inf"), "q_crit": chi2_isf(alpha, nu) / nu, "nu": nu, "vector": v,
                    "parts": parts})
    return out


def describe_weak(directions) -> str:
    """One clause per weakly determined direction with its posterior sigma."""
    groups: dict = {}
    for p in directions:
        groups.setdefault(p["group"], []).append(p)
    out = []
    for parts in list(groups.values())[:_MAX_DESCRIBED]:
        out.append(" coupled with ".join(
            f"{p['unknown']} (sigma {p['sigma']:.3g})" if p["kind"] == SCALAR_KIND else
            f"{_part_text(p)} (sigma {_value(p['sigma'], p['kind'])})" for p in parts))
    more = len(groups) - _MAX_DESCRIBED
    return "; ".join(out) + (f"; and {more} more" if more > 0 else "")


def _part_text(p) -> str:
    if p["kind"] == SCALAR_KIND:
        return f"the time offset of {p['unknown'][3:]}" if p["unknown"].startswith("dt_") else "the scale of B"
    return (f"{p['unknown']} {p['kind']} {'about' if p['kind'] == 'rotation' else 'along'} "
            f"[{', '.join(f'{a:+.3f}' for a in p['axis'])}]")


def _value(sigma: float, kind: str) -> str:
    return f"{np.degrees(sigma):.3g} deg" if kind == "rotation" else f"{1e3 * sigma:.3g} mm"


def describe_directions(directions) -> str:
    """One clause per undetermined direction, e.g. ``X rotation about [0, 0, 1]: not
    determined by the data (no information at all)``; a direction of :func:`determinacy`
    (parts with ``q``) says how much information it holds against the noise's."""
    lines = []
    groups: dict = {}
    for p in directions:
        groups.setdefault(p["group"], []).append(p)
    shown = list(groups.values())
    more = len(shown) - _MAX_DESCRIBED
    for parts in shown[:_MAX_DESCRIBED]:
        desc = " coupled with ".join(_part_text(p) for p in parts)
        first = parts[0]
        if "q" in first:
            lines.append(f"{desc}: not determined by the data (it holds {first['q']:.3g}x the information "
                         f"the noise alone would give; determined needs more than {first['q_crit']:.3g}x, "
                         f"test at level {first['alpha']:g})")
        elif "profile" in first:
            lines.append(f"{desc}: not determined as its sigma says (moving {first['profile_k']:g} sigma along "
                         f"it changes the cost by {first['profile']:.3g} where the covariance predicts "
                         f"{first['profile_k'] ** 2 / 2:g}: the likelihood there is not the quadratic the "
                         f"covariance assumes, tolerance a factor {first['profile_factor']:g})")
        elif np.isinf(first["sigma"]):
            lines.append(f"{desc}: not determined by the data (no information at all)")
        else:
            lines.append(f"{desc}: posterior sigma {_value(first['sigma'], first['kind'])}, beyond the "
                         f"limit of {_value(first['limit'], first['kind'])} (max_sigma_"
                         f"{'rot' if first['kind'] == 'rotation' else 'trans'}): determined on paper only")
    if more > 0:
        lines.append(f"and {more} more direction(s) (see the error's .directions)")
    return "; ".join(lines)


def refuse(problem: str, directions: list, one_axis: tuple | None = None) -> None:
    """Raise the DegenerateDataError naming each undetermined direction (``directions``: parts
    as :func:`undetermined_directions` or :func:`determinacy` give them); ``one_axis`` (axis,
    frame, unknown) where an arm rotates about one axis up to its noise: what to hold, too
    (:func:`one_axis_arm`)."""
    advice, fixes = ("", ()) if one_axis is None else _hold_advice(one_axis[0], one_axis[2])
    where = "" if one_axis is None else (
        f" The {one_axis[1]} rotations are all about one axis [{', '.join(f'{a:+.3f}' for a in one_axis[0])}] "
        f"up to their noise.")
    head = (f"{problem}: degenerate data (motions do not excite every direction): " + describe_directions(directions)
            + " (axes in each unknown's own frame)." + where)
    raise DegenerateDataError(Finding("{head} Add measurements with rotations about non-parallel axes" + advice + ".",
                                      kind="refusal", code="undetermined", fixes=fixes, head=head), directions)


def one_axis_arm(arms, sigma_rot) -> tuple | None:
    """(axis, frame, first unknown on its side) of the first arm whose rotations span a second
    axis by no more than ONE_AXIS_SIGMAS times its rotation noise (``sigma_rot``: pose name ->
    1-sigma, rad; a motion between two poses has sqrt(2) times it): an arm that can only rotate
    about one axis, as far as the data tell.  For rotations truly about one axis, that spread is
    the noise's (its square about sigma^2 chi2 / dof over hundreds of dof), so such an arm is
    missed with probability far below 1e-6; an arm that turns about a second axis by more is
    not called one-axis.  Advice only: nothing is refused by it.  ``arms`` as
    :func:`check_motion_excitation`'s."""
    for pose, frame, unknowns, R, relative in arms:
        s = sigma_rot.get(pose)
        if not s:
            continue
        sig, U = motion_excitation(R, relative)
        if sig[1] <= ONE_AXIS_SIGMAS * s * (np.sqrt(2.0) if relative else 1.0):
            return U[:, 2], frame, unknowns[0]
    return None


#: :func:`one_axis_arm`: a second-axis spread within this many noise sigmas is the noise's
ONE_AXIS_SIGMAS = 3.0


def check_observability(Lam: np.ndarray, names, problem: str, **limits) -> float:
    """Raise DegenerateDataError naming each direction undetermined by tests 1 and 2 of the
    module docstring.

    Returns the scaled condition number of the information matrix otherwise.
    """
    dirs, condition = undetermined_directions(Lam, names, **limits)
    if dirs:
        refuse(problem, dirs)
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
        head = (f"{problem}: degenerate data: the {pose} poses {what}: their rotations span "
                f"{'any axis' if none else 'a second axis'} by {spread:.3g} deg RMS, less than the "
                f"{limit_name} ({np.degrees(limit_rad):.3g} deg), so "
                + (f"{unknowns[0]} rotation {'and ' + ', '.join(unknowns[1:]) + ' are' if len(unknowns) > 1 else 'is'}"
                   if none else
                   f"{unknowns[0]} translation along that axis (and {unknowns[0]} rotation about it, unless the arm "
                   f"also translates){' and ' + ', '.join(unknowns[1:]) + ' are' if len(unknowns) > 1 else ' is'}"))
        advice, fixes = ("", ()) if none else _hold_advice(axis, unknowns[0])
        raise DegenerateDataError(Finding("{head} not determined. Add measurements with rotations about non-parallel "
                                          "axes" + advice + ".", kind="refusal", code="arm-excitation", fixes=fixes,
                                          head=head), dirs)


def _hold_advice(axis: np.ndarray, unknown: str) -> tuple:
    """(template, fixes): what to give where an arm can only rotate about one axis (a SCARA, a
    planar base): the unknown's translation along it, when the axis is one of its frame's."""
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) < 0.999:
        return (", or, for an arm that can only rotate about this axis, a prior on the unknowns (holds take the "
                "frame's x, y, z, and this axis is none of them)"), ()
    comp = "t" + "xyz"[k]
    return (f"; or, for an arm that can only rotate about this axis (a SCARA, a planar base), give {unknown}'s "
            f"translation along it: {{fix}}, the rest is then determined"), \
        (Fix("hold", {unknown: {comp: "METRES"}}, python=f"hold={{'{unknown}': {{'{comp}': METRES}}}}",
            cli=f"--hold {unknown}.{comp}=METRES"),)
