"""The reprojection factor: a target's points seen by a camera at the end of a pose chain.

The camera's pose and the target's pose are each a chain of poses from a common base frame:
``L = L_1 L_2 ...`` (base -> camera) and ``R = R_1 R_2 ...`` (base -> target), so the target
in the camera frame is ``B = L^-1 R`` (OpenCV's target2cam, solvePnP's pose).  The chains of
the three problems (:data:`CHAINS`):

* ``eye_in_hand``: camera on the flange, target fixed: ``L = A X``, ``R = Y`` (Y = base ->
  target), the robot-world loop ``A X B = Y``;
* ``eye_to_hand``: camera fixed, target on the flange: ``L = Y`` (base -> camera), ``R = A X``
  (X = flange -> target), the loop ``A X = Y B``;
* ``AXB=YCZ``: camera on arm 1, target on arm 2: ``L = A X``, ``R = Y C Z``.

A target point ``P`` (target frame, metres) is seen at ``p = B P`` (camera frame) and projected
by OpenCV's pinhole model with distortion, intrinsics ``k = (fx, fy, cx, cy, k1, k2, p1, p2,
k3)`` (:data:`INTRINSICS`): ``x = p_x / p_z``, ``y = p_y / p_z``, ``r^2 = x^2 + y^2``,
``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)`` (y alike with p1,
p2 exchanged), ``u = fx x_d + cx``, ``v = fy y_d + cy`` (pixels).  GTSAM's Cal3DS2 is the same
model without k3, hence the projection here.  The residual of one image is the (2M,) stack of
``(u, v)_predicted - (u, v)_detected``.

The factor describes itself (axbycz.factors.serialize: pickle, save_graph).  Jacobians by the
chain rule: the chains by GTSAM's ``Pose3.compose`` / ``between`` out-arguments,
the point by ``Pose3.transformFrom``'s (``dp/dxi = [-R [P]x, R]`` for ``B Exp(xi)``, evaluated
for all points at once), the projection by hand (no GTSAM function has k3).  Right
perturbations, rotation first, as everywhere.
"""
from __future__ import annotations

import gtsam
import numpy as np

from axbycz.factors.description import FactorDescription, described

__all__ = ["INTRINSICS", "CHAINS", "project", "chain", "camera_target_pose", "reprojection_error",
           "reprojection_factor"]

#: The intrinsic parameters in order (OpenCV's camera matrix and 5-coefficient distortion).
INTRINSICS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")

#: problem -> (camera chain, target chain) from the base frame, names of poses in order.
CHAINS = {
    "eye_in_hand": (("A", "X"), ("Y",)),
    "eye_to_hand": (("Y",), ("A", "X")),
    "AXB=YCZ": (("A", "X"), ("Y", "C", "Z")),
}


def project(p: np.ndarray, k: np.ndarray, jacobians: bool = False):
    """Pixels (M, 2) of camera-frame points ``p`` (M, 3) under intrinsics ``k`` (9,); with
    ``jacobians``, also d(uv)/dp (M, 2, 3) and d(uv)/dk (M, 2, 9)."""
    p = np.asarray(p, dtype=float)
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = np.asarray(k, dtype=float)
    # a point at or behind the camera (an optimizer's trial step): a finite, huge residual the
    # step is rejected for, never a NaN that would stop the solve
    z = np.maximum(p[:, 2], 1e-6)
    x, y = p[:, 0] / z, p[:, 1] / z
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
    if not jacobians:
        return uv
    m = len(p)
    drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)          # d radial / d r2
    # d(xd, yd) / d(x, y)
    dxd_dx = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    dxd_dy = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    dyd_dx = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    dyd_dy = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    D = np.empty((m, 2, 2))
    D[:, 0, 0], D[:, 0, 1] = fx * dxd_dx, fx * dxd_dy
    D[:, 1, 0], D[:, 1, 1] = fy * dyd_dx, fy * dyd_dy
    N = np.zeros((m, 2, 3))                           # d(x, y) / dp
    N[:, 0, 0] = N[:, 1, 1] = 1.0 / z
    N[:, 0, 2], N[:, 1, 2] = -x / z, -y / z
    Jp = D @ N
    Jk = np.zeros((m, 2, 9))
    Jk[:, 0, 0], Jk[:, 1, 1] = xd, yd
    Jk[:, 0, 2] = Jk[:, 1, 3] = 1.0
    for col, (gx, gy) in enumerate(((x * r2, y * r2), (x * r2 ** 2, y * r2 ** 2),
                                    (2 * x * y, r2 + 2 * y * y), (r2 + 2 * x * x, 2 * x * y),
                                    (x * r2 ** 3, y * r2 ** 3))):
        Jk[:, 0, 4 + col], Jk[:, 1, 4 + col] = fx * gx, fy * gy
    return uv, Jp, Jk


def chain(poses, H: list | None = None) -> gtsam.Pose3:
    """The product ``T_1 T_2 ...`` of gtsam.Pose3; with list ``H``, appends d(product)/dT_i
    (6x6 each, in order) from ``Pose3.compose``'s out-arguments."""
    T = poses[0]
    J = [np.eye(6)] if H is not None else None
    for P in poses[1:]:
        if J is None:
            T = T.compose(P)
            continue
        H1, H2 = np.zeros((6, 6), order="F"), np.zeros((6, 6), order="F")
        T = T.compose(P, H1, H2)
        J = [H1 @ j for j in J] + [np.array(H2)]
    if H is not None:
        assert J is not None
        H.extend(J)
    return T


def camera_target_pose(left, right, H: list | None = None) -> gtsam.Pose3:
    """``B = L^-1 R`` (the target in the camera frame) of the chains ``left`` (base -> camera)
    and ``right`` (base -> target); with list ``H``, appends dB/d(each pose of left, then
    right)."""
    if H is None:
        return chain(left).between(chain(right))
    HL: list = []
    HR: list = []
    L, R = chain(left, HL), chain(right, HR)
    H1, H2 = np.zeros((6, 6), order="F"), np.zeros((6, 6), order="F")
    B = L.between(R, H1, H2)
    H.extend([H1 @ j for j in HL] + [H2 @ j for j in HR])
    return B


def reprojection_error(left, right, k: np.ndarray, points: np.ndarray, uv: np.ndarray,
                       H: list | None = None) -> np.ndarray:
    """(2M,) pixels predicted minus ``uv`` (M, 2) detected for target ``points`` (M, 3) seen
    through the chains ``left`` / ``right`` (gtsam.Pose3 each) with intrinsics ``k`` (9,).

    With list ``H``: appends the (2M, 6) Jacobian for each pose of ``left`` then ``right``,
    then the (2M, 9) Jacobian for ``k``."""
    HB: list | None = [] if H is not None else None
    B = camera_target_pose(left, right, HB)
    R, t = B.rotation().matrix(), B.translation()
    P = np.asarray(points, dtype=float)
    p = P @ R.T + t
    if H is None:
        return (project(p, k) - uv).ravel()
    pred, Jp, Jk = project(p, k, jacobians=True)
    # Pose3.transformFrom: d p / d xi = [R (-[P]x), R] = [-R [P]x, R]
    Gp = np.zeros((len(P), 3, 6))
    RP = np.einsum("ij,mj->mi", R, P)
    Gp[:, :, :3] = -_skew_rows(RP) @ R      # -R [P]x = -[R P]x R
    Gp[:, :, 3:] = R
    JB = (Jp @ Gp).reshape(-1, 6)            # (2M, 6): d residual / dB
    assert HB is not None
    H.extend([JB @ j for j in HB] + [Jk.reshape(-1, 9)])
    return (pred - uv).ravel()


def _skew_rows(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return S - np.swapaxes(S, -1, -2)


def reprojection_factor(problem: str, keys: dict, measured: dict, points: np.ndarray, uv: np.ndarray,
                        noise: gtsam.noiseModel.Base, intrinsics, held: dict | None = None) -> gtsam.CustomFactor:
    """GTSAM factor of one image on the caller's keys.

    problem : a key of :data:`CHAINS`
    keys : pose name -> gtsam key for the poses that are variables (the unknowns; A or C too
        when the arms' poses are variables of the graph)
    measured : pose name -> gtsam.Pose3 (or 4x4) for the poses held fixed (the measured A, C)
    points, uv : the image's target points (M, 3) and their detected pixels (M, 2)
    noise : a (2M,)-dimensional noise model (pixels; robust if wanted)
    intrinsics : a gtsam key (the intrinsics a Vector variable) or the fixed (9,) values
    held : with a key, intrinsics held at fixed values (INTRINSICS name -> value, e.g.
        ``{"k3": 0.0}``): the Vector variable then holds the others, in INTRINSICS order
    """
    if problem not in CHAINS:
        raise ValueError(f"problem must be one of {tuple(CHAINS)}, got {problem!r}")
    left, right = CHAINS[problem]
    order = left + right
    missing = [n for n in order if n not in keys and n not in measured]
    if missing:
        raise ValueError(f"{problem}: pose(s) {missing} neither a key nor measured")
    fixed = {n: (m if isinstance(m, gtsam.Pose3) else gtsam.Pose3(np.asarray(m, dtype=float)))
             for n, m in measured.items() if n not in keys}
    var_names = [n for n in order if n in keys]
    k_key = int(intrinsics) if isinstance(intrinsics, (int, np.integer)) else None
    k_fixed = np.asarray(intrinsics, dtype=float) if k_key is None else np.zeros(9)
    held = dict(held or {})
    bad = [h for h in held if h not in INTRINSICS]
    if bad:
        raise ValueError(f"held intrinsics {bad} are not of {INTRINSICS}")
    free = np.array([j for j, name in enumerate(INTRINSICS) if name not in held])
    for name, v in held.items():
        k_fixed[INTRINSICS.index(name)] = float(v)
    P = np.asarray(points, dtype=float).copy()
    D = np.asarray(uv, dtype=float).copy()
    if P.shape[0] != D.shape[0] or noise.dim() != 2 * len(P):
        raise ValueError(f"{len(P)} points, {len(D)} pixels and a noise model of dimension {noise.dim()} "
                         f"do not match (2 rows per point)")
    factor_keys = [keys[n] for n in var_names] + ([k_key] if k_key is not None else [])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        pose = {n: values.atPose3(keys[n]) for n in var_names}
        pose.update(fixed)
        if k_key is not None:
            k = k_fixed.copy()
            k[free] = np.asarray(values.atVector(k_key))
        else:
            k = k_fixed
        want = H is not None
        HH: list | None = [] if want else None
        e = reprojection_error([pose[n] for n in left], [pose[n] for n in right], k, P, D, HH)
        if want:
            assert HH is not None
            by_name = dict(zip(order, HH[:len(order)]))
            for j, n in enumerate(var_names):
                H[j] = by_name[n]
            if k_key is not None:
                H[len(var_names)] = HH[-1][:, free]
        return e

    desc = FactorDescription("reprojection", problem, tuple(factor_keys),
                             {n: m.matrix() for n, m in fixed.items()}, noise,
                             data={"keys": dict(keys), "points": P, "uv": D,
                                   "intrinsics": k_key if k_key is not None else k_fixed.copy(), "held": held})
    return gtsam.CustomFactor(noise, factor_keys, described(error, desc))
