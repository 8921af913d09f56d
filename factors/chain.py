"""One measurement's loop residual from GTSAM's own Jacobians: the per-frame factor's fast path.

A loop ``L_1 L_2 ... = R_1 R_2 ...`` (:mod:`axbycz.factors.loop`) evaluated for a single
measurement as a hand-written factor would be: each chain is composed with
``Pose3.compose`` / ``Pose3.inverse`` and their Jacobian out-arguments, the residual is
``Log(R^-1 L)`` by ``Pose3.between`` and ``Pose3.Logmap`` with theirs, and the chain rule
joins them.  Consecutive measured poses are multiplied once, when the evaluator is built.
No step loops over measurements and nothing here is hand-written SE(3) algebra; the
vectorized evaluator :func:`axbycz.factors.loop.loop_residuals` (N measurements at once) is
the reference the tests hold this one to.

A leaf module (numpy and GTSAM only): the loop module builds it from a LoopModel's structure.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import gtsam
import numpy as np

__all__ = ["MeasurementChain"]

_FIXED, _VARIABLE, _SCALED, _SHIFTED, _SCALED_VARIABLE, _SHIFTED_VARIABLE = range(6)


def _jac() -> np.ndarray:
    """A 6x6 out-argument GTSAM writes in place (column-major)."""
    return np.empty((6, 6), order="F")


class MeasurementChain:
    """The residual ``Log(R^-1 L)`` of one measurement of a loop, and its Jacobians.

    Parameters
    ----------
    structure : the LoopModel's ``structure``: per chain (left, right) a tuple of items
        ``(index, name, inverse)``, ``index`` the unknown's position (>= 0) or -1 for a
        measured pose
    measured : name -> gtsam.Pose3 of the measured poses (``T_a_b``, metres)
    n_poses : number of unknown poses (the first parameters, in ``model.unknowns`` order)
    scaled : the pose (measured or unknown) whose translation is times the scale parameter,
        or None; the scale is parameter ``n_poses``
    shifted : name -> (6,) body velocity (GTSAM tangent order, per second) of each pose
        (measured or unknown) read at an adjustable time: the pose is ``M Exp(-d v)`` for the
        shift ``d``, its parameters following the scale's in the order given

    Jacobians are with respect to right perturbations ``T <- T Exp(xi)`` of the unknown
    poses (6x6) and with respect to the scalars (6x1), in parameter order.
    """

    def __init__(self, structure, measured: Mapping, n_poses: int, scaled: str | None = None,
                 shifted: Mapping | None = None):
        shifted = dict(shifted or {})
        self.n_poses = n_poses
        self._scaled = scaled
        self.n_params = n_poses + (1 if scaled else 0) + len(shifted)
        shift_index = {m: n_poses + (1 if scaled else 0) + j for j, m in enumerate(shifted)}
        self._chains = []
        for chain in structure:
            items: list = []
            for index, name, inv in chain:
                if index >= 0 and name == scaled:
                    items.append((_SCALED_VARIABLE, (index, n_poses), inv))
                elif index >= 0 and name in shifted:
                    v = np.asarray(shifted[name], dtype=float).reshape(6)
                    items.append((_SHIFTED_VARIABLE, (index, v, -v[:, None], shift_index[name], name), inv))
                elif index >= 0:
                    items.append((_VARIABLE, index, inv))
                elif name == scaled:
                    M = measured[name]
                    R, t = M.rotation(), np.asarray(M.translation(), dtype=float)
                    tangent = np.concatenate([np.zeros(3), R.unrotate(t)])[:, None]   # [0; R^T t]
                    items.append((_SCALED, (R, t, tangent, n_poses), inv))
                elif name in shifted:
                    v = np.asarray(shifted[name], dtype=float).reshape(6)
                    items.append((_SHIFTED, (measured[name], v, -v[:, None], shift_index[name], name), inv))
                else:
                    T = measured[name].inverse() if inv else measured[name]
                    if items and items[-1][0] == _FIXED:           # measured neighbours: one product
                        items[-1] = (_FIXED, items[-1][1].compose(T), False)
                    else:
                        items.append((_FIXED, T, False))
            self._chains.append(items)
        # which chains hold each parameter (1 left, 2 right, 3 both): fixed by the structure
        held = [{p for kind, data, _ in items if kind != _FIXED for p in self._parameters(kind, data)}
                for items in self._chains]
        self._where = tuple((p in held[0]) + 2 * (p in held[1]) for p in range(self.n_params))
        self._one_side = (1 in self._where, 2 in self._where)
        # the common case (AXB=YCZ, AX=XB, AX=YB): measured products and pose variables only, no
        # inverse, scale or shift, each variable once per chain: :meth:`_plain_residual`
        self._plain: list | None = None
        if not scaled and not shifted and all(kind == _FIXED or (kind == _VARIABLE and not inv)
                                              for items in self._chains for kind, _, inv in items):
            ops = [tuple((kind == _VARIABLE, data) for kind, data, _ in items) for items in self._chains]
            if all(len([d for var, d in c if var]) == len({d for var, d in c if var}) for c in ops):
                self._plain = ops

    @staticmethod
    def _parameters(kind, data) -> tuple:
        """The parameters an item depends on."""
        if kind == _VARIABLE:
            return (data,)
        if kind == _SCALED_VARIABLE:
            return data
        return (data[0], data[3]) if kind == _SHIFTED_VARIABLE else (data[3],)

    # ------------------------------------------------------------------ one item
    @staticmethod
    def _item(kind, data, inv, xs, scale, shifts, jacobians: bool):
        """(pose, {parameter: Jacobian of the pose}) of one chain item."""
        J: dict
        if kind == _FIXED:
            return data, {}
        if kind == _VARIABLE:
            T, J = xs[data], {data: None}                       # None: the identity
        elif kind == _SCALED_VARIABLE:
            j, p = data
            x = xs[j]
            R, t = x.rotation(), np.asarray(x.translation(), dtype=float)
            T = gtsam.Pose3(R, scale * t)
            # x Exp([w; rho]) scaled is T Exp([w; s rho]) to first order; d/ds as a measured one's
            J = {j: np.diag([1.0, 1.0, 1.0, scale, scale, scale]),
                 p: np.concatenate([np.zeros(3), R.unrotate(t)])[:, None]}
        elif kind == _SHIFTED_VARIABLE:
            j, v, tangent, p, name = data
            d = float(shifts.get(name, 0.0))
            x = xs[j]
            if d == 0.0:
                T, J = x, {j: None, p: tangent}
            else:                                               # (x Exp(xi)) E = x E Exp(Ad(E^-1) xi)
                H = _jac() if jacobians else None
                T = x.compose(gtsam.Pose3.Expmap(-d * v), H, None)
                J = {j: H, p: tangent}
        elif kind == _SCALED:
            R, t, tangent, p = data
            T, J = gtsam.Pose3(R, scale * t), {p: tangent}      # d/ds of [R, s t]: [0; R^T t]
        else:
            M, v, tangent, p, name = data
            d = float(shifts.get(name, 0.0))
            T = M if d == 0.0 else M.compose(gtsam.Pose3.Expmap(-d * v))
            J = {p: tangent}                                    # d/dd of M Exp(-d v): -v, exactly
        if not inv:
            return T, J
        if not jacobians:
            return T.inverse(), J
        H = _jac()
        Ti = T.inverse(H)                                       # H = -Ad(T)
        return Ti, {p: H if j is None else H @ j for p, j in J.items()}

    def _product(self, items, xs, scale, shifts, jacobians: bool):
        """(product of the chain, {parameter: Jacobian}); the identity for an empty chain.

        The common items (measured products and plain variables) are handled inline: this is
        the per-call cost of a per-frame factor."""
        P = None
        J: dict = {}                   # parameter -> Jacobian of the product (None: the identity)
        for kind, data, inv in items:
            if kind == _FIXED:
                T, JT = data, None
            elif kind == _VARIABLE and not inv:
                T, JT = xs[data], {data: None}
            else:
                T, JT = self._item(kind, data, inv, xs, scale, shifts, jacobians)
            if P is None:
                P, J = T, dict(JT or {})
            elif not jacobians:
                P = P.compose(T)
            else:
                if J:
                    H1 = _jac()
                    P = P.compose(T, H1, None)                  # H2 = I
                    J = {p: H1 if j is None else H1 @ j for p, j in J.items()}
                else:
                    P = P.compose(T)
                if JT:
                    for p, j in JT.items():
                        if p in J:                              # a symbol twice in one chain
                            J[p] = J[p] + (np.eye(6) if j is None else j)
                        else:
                            J[p] = j
        return (gtsam.Pose3() if P is None else P), J

    @staticmethod
    def _plain_product(ops, xs, jacobians: bool):
        """:meth:`_product` of a plain chain (measured products and pose variables, each once)."""
        P = None
        J: dict = {}
        for var, d in ops:
            T = xs[d] if var else d
            if P is None:
                P = T
            elif jacobians and J:
                H1 = _jac()
                P = P.compose(T, H1, None)                      # H2 = I
                for p, j in J.items():
                    J[p] = H1 if j is None else H1 @ j
            else:
                P = P.compose(T)
            if var:
                J[d] = None
        return (gtsam.Pose3() if P is None else P), J

    def _plain_residual(self, xs: Sequence, jacobians: bool):
        """:meth:`residual` of a plain loop: the same GTSAM calls, without the items' kinds."""
        assert self._plain is not None
        left, right = self._plain
        L, JL = self._plain_product(left, xs, jacobians)
        R, JR = self._plain_product(right, xs, jacobians)
        return self._joined(L, JL, R, JR, jacobians)

    # ------------------------------------------------------------------ the residual
    def residual(self, xs: Sequence, scale: float | None = None, shifts: Mapping | None = None,
                 jacobians: bool = False):
        """Residual (6,) (rotation rad, then translation m, in the loop's end frame) and, with
        ``jacobians``, the list of its Jacobians in parameter order (6x6 per pose, 6x1 per
        scalar; None without).  ``xs``: the unknown poses (gtsam.Pose3); ``scale``: the scale's
        value (a scaled loop); ``shifts``: shifted pose name -> shift in seconds (0 if absent)."""
        if self._plain is not None:
            return self._plain_residual(xs, jacobians)
        if self._scaled and scale is None:
            raise ValueError(f"the loop's {self._scaled} is scaled: give the value of the scale")
        sh = shifts or {}
        (left, right) = self._chains
        L, JL = self._product(left, xs, scale, sh, jacobians)
        R, JR = self._product(right, xs, scale, sh, jacobians)
        return self._joined(L, JL, R, JR, jacobians)

    def _joined(self, L, JL: dict, R, JR: dict, jacobians: bool):
        """``Log(R^-1 L)`` and (``jacobians``) its Jacobians in parameter order, by the chain rule
        from the chains' products and their Jacobians."""
        if not jacobians:
            return gtsam.Pose3.Logmap(R.between(L)), None
        Hr, Hl, Hlog = _jac(), _jac(), _jac()
        e = gtsam.Pose3.Logmap(R.between(L, Hr, Hl), Hlog)
        left_side = Hlog @ Hl if self._one_side[0] else None     # shared by the one-sided ones
        right_side = Hlog @ Hr if self._one_side[1] else None
        out = []
        for p, where in enumerate(self._where):
            if where == 3:                                      # both chains: Hlog (Hl jl + Hr jr)
                jl, jr = JL[p], JR[p]
                out.append(Hlog @ ((Hl if jl is None else Hl @ jl) + (Hr if jr is None else Hr @ jr)))
            elif where == 1:
                j = JL[p]
                out.append(left_side if j is None else left_side @ j)
            elif where == 2:
                j = JR[p]
                out.append(right_side if j is None else right_side @ j)
            else:                                               # a parameter outside both chains
                out.append(np.zeros((6, 6 if p < self.n_poses else 1)))
        return e, out
