"""Shared machinery of the loop-closure factors (AXB=YCZ, AX=XB, AX=YB and any other loop).

Every problem of the family is a closed loop of poses, ``L_1 L_2 ... = R_1 R_2 ...``,
where each item of either chain is a pose or the inverse of one (``B^-1``), and each pose
is either *measured* or a graph *variable*.  :class:`Loop` parses such an equation from
text ("A X B = Y C Z", "A X = Y P", "A X B^-1 = Y C Z"); :meth:`Loop.model` binds which
symbols are variables, giving the :class:`LoopModel` every evaluator here works on.
The residual of one measurement is

    e = Log( R^-1 L ),     L = prod(left chain),  R = prod(right chain),

a 6-vector in GTSAM's Pose3 tangent (rotation first, then translation) of the loop's
end frame.  One chain evaluator (:func:`loop_residuals`) gives it for N measurements at
once with the Jacobians with respect to right perturbations ``T <- T Exp(xi)`` of any
symbol, variable or measured: with ``S_k`` the product of the chain items after item k and
``D = R^-1 L``, an item contributes

    +H_log(D) t_k              (left chain)      -H_log(D) Ad(D^-1) t_k   (right chain),

``t_k = Ad(S_k^-1)`` for an item T and ``t_k = -Ad(S_k^-1) Ad(T)`` for an item T^-1 (since
``(T Exp(xi))^-1 = T^-1 Exp(-Ad(T) xi)``); a symbol that occurs several times sums its
items.  Every adjoint is GTSAM's ``AdjointMap``, ``Logmap`` and its Jacobian are GTSAM's.

Measurement noise is a right perturbation of each measured pose, ``M <- M Exp(m)``,
``m ~ N(0, Sigma_M)``.  To first order at a closed loop (``D = I``, so ``H_log = I`` and
``Ad(D^-1) = I``) it enters the residual as ``T_M m`` with ``T_M = sum_left t_k -
sum_right t_k`` (:func:`noise_transfers`), hence the residual covariance

    Sigma_e = sum_M T_M Sigma_M T_M^T,

evaluated at reference values of the variables (see :func:`residual_covariances`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import gtsam
import numpy as np

from axbycz.factors.chain import MeasurementChain
from axbycz.factors.description import FactorDescription, described
from axbycz.factors.measurements import MeasurementStack, measurement_stack, pose3_list

#: Name of the scale variable of a loop with a ``scaled`` pose (measured or variable).
SCALE = "scale"
#: Prefix of the time-shift variable of a ``shifted`` measured pose: "dt_A" for A.
SHIFT = "dt_"


def shift_name(pose: str) -> str:
    """The name of the time-shift variable of measured pose ``pose``."""
    return SHIFT + pose

__all__ = ["SCALE", "SHIFT", "shift_name", "Loop", "LoopModel", "parameter_names", "measurement_chain", "loop_error", "loop_residuals", "noise_transfers", "residual_covariance",
           "residual_covariances", "loop_factor"]

_SYMBOL = r"[A-Za-z_][A-Za-z0-9_]*"
_TOKEN = re.compile(rf"^({_SYMBOL})(\^-1)?$")
_COMPACT = re.compile(r"([A-Za-z])(\^-1)?")
_I6 = np.eye(6)
_I6.setflags(write=False)
_COMPACT_SIDE = re.compile(r"(?:[A-Za-z](?:\^-1)?)+")


def _parse_item(item: str) -> tuple:
    """``"B"`` -> ("B", False); ``"B^-1"`` -> ("B", True)."""
    m = _TOKEN.match(item.strip())
    if not m:
        raise ValueError(f"loop item {item!r}: expected a symbol, optionally followed by ^-1")
    return m.group(1), bool(m.group(2))


def _parse_side(text: str, spec: str) -> tuple:
    """One chain: symbols separated by spaces, or (a spec without any space) single letters
    written together ("AXB^-1")."""
    text = text.strip()
    if not text:
        raise ValueError(f"loop {spec!r}: a side of the equation is empty")
    if not re.search(r"\s", spec.strip()) and _COMPACT_SIDE.fullmatch(text):
        tokens = [m.group(0) for m in _COMPACT.finditer(text)]
    else:
        tokens = text.split()
    try:
        return tuple(_parse_item(t) for t in tokens)
    except ValueError as exc:
        raise ValueError(f"loop {spec!r}: {exc}") from None


def _item_text(name: str, inv: bool) -> str:
    return f"{name}^-1" if inv else name


class Loop:
    """A loop equation over named poses, parsed from text.

    ``Loop("A X B = Y C Z")``, ``Loop("A X = Y P")``, ``Loop("A X = X B")``,
    ``Loop("A X B^-1 = Y C Z")``: symbols separated by spaces, ``^-1`` after a symbol for
    its inverse; single-letter symbols may be written together ("AXB=YCZ").  Which symbols
    are graph variables and which are measured is decided when a factor is made
    (:func:`loop_factor`, :meth:`model`).  A pose ``T_a_b`` maps points of frame b into
    frame a, so each chain reads from the common base frame to the common end frame.

    Attributes
    ----------
    left, right : tuple of (symbol, inverted) pairs
    symbols : tuple of str, in order of first appearance
    """

    def __init__(self, spec: str, scaled: str | None = None):
        if spec.count("=") != 1:
            raise ValueError(f"loop {spec!r}: expected one '=' between two chains of poses")
        lhs, rhs = spec.split("=")
        self.left = _parse_side(lhs, spec)
        self.right = _parse_side(rhs, spec)
        self.symbols = tuple(dict.fromkeys(name for name, _ in self.left + self.right))
        if scaled is not None and scaled not in self.symbols:
            raise ValueError(f"loop {spec!r}: scaled={scaled!r} is not a symbol of the loop")
        self.scaled = scaled
        self._models: dict = {}

    def __str__(self) -> str:
        side = lambda items: " ".join(_item_text(n, i) for n, i in items)
        return f"{side(self.left)} = {side(self.right)}"

    def __repr__(self) -> str:
        return f"Loop({str(self)!r}" + (f", scaled={self.scaled!r})" if self.scaled else ")")

    def __eq__(self, other) -> bool:
        return isinstance(other, Loop) and (self.left, self.right, self.scaled) == \
            (other.left, other.right, other.scaled)

    def __hash__(self) -> int:
        return hash((self.left, self.right, self.scaled))

    def model(self, variables: Sequence[str], name: str | None = None) -> "LoopModel":
        """The loop with ``variables`` (in this order) as graph variables and every other
        symbol measured (each measured symbol must occur once)."""
        variables = tuple(variables)
        key = (variables, name)
        if key not in self._models:
            unknown = [v for v in variables if v not in self.symbols]
            if unknown:
                raise ValueError(f"loop {self}: {unknown} are not symbols of the loop (symbols: "
                                 f"{', '.join(self.symbols)})")
            measured = tuple(s for s in self.symbols if s not in variables)
            self._models[key] = LoopModel(
                name=name or str(self), unknowns=variables, measurements=measured,
                left=tuple(_item_text(n, i) for n, i in self.left),
                right=tuple(_item_text(n, i) for n, i in self.right), scaled=self.scaled)
        return self._models[key]


@dataclass(frozen=True)
class LoopModel:
    """A loop equation ``prod(left) = prod(right)`` with its variables and measured poses bound.

    Parameters
    ----------
    name : str
        Human-readable equation, e.g. ``"AXB=YCZ"``.
    unknowns : tuple of str
        Names of the variable (unknown) poses, in the order of the factor's keys.
    measurements : tuple of str
        Names of the measured poses, in the order they are passed in.
    left, right : tuple of str
        The two chains, each a sequence of names from ``unknowns`` or ``measurements``, a
        name optionally followed by ``^-1`` for its inverse.
    scaled : str or None
        A pose, measured or variable, whose translation is known up to a factor: the metric
        pose in the loop is ``[R, s t]`` with the scalar ``s`` a graph variable (named
        :data:`SCALE`, a gtsam Vector of dimension 1), e.g. a monocular camera's trajectory,
        measured or (camera poses of a visual-odometry graph) variables of the user's graph.
    shifted : tuple of str
        Poses (measured or variable) read from a stream at an adjustable time: with ``d`` the
        time-shift variable (named ``shift_name(pose)``, seconds, a gtsam Vector of dimension 1)
        the pose is ``M Exp(-d v)``, v its body velocity there, given per measurement
        (``MeasurementStack.velocities``, also for a variable pose): the stream's sample read
        ``d`` later on its own clock, to first order in ``d``.
    """

    name: str
    unknowns: tuple
    measurements: tuple
    left: tuple
    right: tuple
    scaled: str | None = None
    shifted: tuple = ()
    #: per chain, the items as (variable index or -1, symbol, inverted); set on creation
    structure: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self):
        names = set(self.unknowns) | set(self.measurements)
        if set(self.unknowns) & set(self.measurements):
            raise ValueError(f"{self.name}: a name is both unknown and measured")
        items = [_parse_item(i) for i in self.left + self.right]
        for item, _ in items:
            if item not in names:
                raise ValueError(f"{self.name}: chain item {item!r} is neither unknown nor measured")
        for m in self.measurements:
            if [n for n, _ in items].count(m) != 1:
                raise ValueError(f"{self.name}: measured pose {m!r} must appear exactly once")
        if self.scaled is not None and self.scaled not in names:
            raise ValueError(f"{self.name}: scaled={self.scaled!r} is neither unknown nor measured")
        bad = [s for s in self.shifted if s not in names or s == self.scaled]
        if bad:
            raise ValueError(f"{self.name}: shifted {bad} must be poses of the loop (and not the scaled one)")
        index = {name: j for j, name in enumerate(self.unknowns)}
        structure = tuple(tuple((index.get(n, -1), n, inv) for n, inv in map(_parse_item, chain))
                          for chain in (self.left, self.right))
        object.__setattr__(self, "structure", structure)


# ----------------------------------------------------------------------------- evaluation
def _scaled_translation(M: np.ndarray, s: float, block: bool = False) -> np.ndarray:
    """A pose (N,4,4) with its translation times s, or (``block``) an adjoint (N,6,6) of a
    pose or its inverse with its lower-left block (``[t]x R``, linear in t) times s."""
    M = np.array(M, dtype=float)
    if block:
        M[..., 3:, :3] *= s
    else:
        M[..., :3, 3] *= s
    return M


def _symbol_data(model: LoopModel, unknowns: Sequence, stack: MeasurementStack,
                 scale: float | None = None, shifts: Mapping | None = None) -> tuple:
    """Per symbol: matrix, inverse matrix, Ad(T), Ad(T^-1); variables (4,4)/(6,6), measured
    (N,4,4)/(N,6,6), all from GTSAM (the scaled pose's from its measured ones: its inverse's
    translation and both adjoints' lower-left blocks are linear in the translation)."""
    mats, invs, ads, ads_inv = {}, {}, {}, {}
    for name, T in zip(model.unknowns, unknowns):
        Ti = T.inverse()
        mats[name], invs[name] = T.matrix(), Ti.matrix()
        ads[name], ads_inv[name] = T.AdjointMap(), Ti.AdjointMap()
    for name in model.measurements:
        mats[name], invs[name] = stack.matrices[name], stack.inverses[name]
        ads[name], ads_inv[name] = stack.adjoints[name], stack.inv_adjoints[name]
    if model.scaled is not None:
        if scale is None:
            raise ValueError(f"{model.name}: {model.scaled} is scaled: give the value of {SCALE}")
        m = model.scaled
        mats[m], invs[m] = _scaled_translation(mats[m], scale), _scaled_translation(invs[m], scale)
        ads[m], ads_inv[m] = _scaled_translation(ads[m], scale, True), _scaled_translation(ads_inv[m], scale, True)
    for m in model.shifted:                  # T E_i, E_i = Exp(-d v_i): measured or variable T
        d = float((shifts or {}).get(m, 0.0))
        if d != 0.0:
            E, Ei, adE, adEi = stack.shift_factors(m, d)
            mats[m], invs[m] = mats[m] @ E, Ei @ invs[m]
            ads[m], ads_inv[m] = ads[m] @ adE, adEi @ ads_inv[m]
    return mats, invs, ads, ads_inv


def _chain_terms(chain, ads: Mapping, ads_inv: Mapping, wrt) -> tuple:
    """Sum over the items of ``chain`` of t_k (module docstring) per symbol in ``wrt``, and
    Ad(chain^-1) (the adjoint of the whole chain's inverse; None = identity)."""
    sums: dict = {}
    acc = None                                   # Ad(S^-1) of the items after the current one
    for _, name, inv in reversed(chain):
        if name in wrt:
            term = _I6 if acc is None else acc
            if inv:
                term = -(term @ ads[name])
            sums[name] = term if name not in sums else sums[name] + term
        ad = ads[name] if inv else ads_inv[name]     # Ad(item^-1)
        acc = ad if acc is None else acc @ ad
    return sums, acc


def _chain_product(chain, mats: Mapping, invs: Mapping, inverse: bool = False):
    """Product of the chain's items (or, with ``inverse``, of their inverses in reverse order)."""
    out = None
    items = reversed(chain) if inverse else chain
    for _, name, inv in items:
        m = (mats[name] if inv else invs[name]) if inverse else (invs[name] if inv else mats[name])
        out = m if out is None else out @ m
    return out


def loop_residuals(model: LoopModel, unknowns: Sequence, stack: MeasurementStack,
                   wrt: Sequence[str] | None = None, scale: float | None = None,
                   shifts: Mapping | None = None) -> tuple:
    """Residuals ``Log(R_i^-1 L_i)`` of N measurements and their Jacobians: the one chain
    evaluator of the package.

    Parameters
    ----------
    model : LoopModel
    unknowns : sequence of gtsam.Pose3, in ``model.unknowns`` order
    stack : MeasurementStack of the measured poses (axbycz.factors.measurements)
    wrt : symbols (variables or measured, or :data:`SCALE`) to differentiate by; None: no
        Jacobians
    scale : value of the scale variable (a model with a ``scaled`` pose only)
    shifts : measured pose -> value of its time-shift variable (``shifted`` poses; 0 if absent)

    Returns
    -------
    e : (N, 6) residuals, rotation (rad) then translation (m), in the loop's end frame
    J : dict symbol -> (N, 6, 6) Jacobian w.r.t. a right perturbation of that symbol, and
        SCALE -> (N, 6, 1) w.r.t. the scale (only the names in ``wrt``; empty when ``wrt``
        is None).  ``s -> s + ds`` moves the scaled pose ``M_s = [R, s t]`` by
        ``M_s Exp([0; R^T t ds])``, so ``de/ds = J_M [0; R^T t]``.
    """
    left, right = model.structure
    n = stack.n
    mats, invs, ads, ads_inv = _symbol_data(model, unknowns, stack, scale, shifts)
    L = _chain_product(left, mats, invs)
    Rinv = _chain_product(right, mats, invs, inverse=True)
    D_mats = Rinv @ L
    D = pose3_list(D_mats if D_mats.ndim == 3 else D_mats[None].repeat(n, axis=0))
    e = np.empty((n, 6))
    if wrt is None:
        for i, d in enumerate(D):
            e[i] = gtsam.Pose3.Logmap(d)
        return e, {}
    # GTSAM writes each Jacobian into a column-major 6x6: slice i of a (6, 6, N) F-order array
    h_log = np.empty((6, 6, n), order="F")
    for i, d in enumerate(D):
        e[i] = gtsam.Pose3.Logmap(d, h_log[:, :, i])
    h_log = h_log.transpose(2, 0, 1)
    wrt = list(wrt)
    want_scale = SCALE in wrt
    if want_scale:
        if model.scaled is None:
            raise ValueError(f"{model.name}: no scaled pose, so no {SCALE} to differentiate by")
        wrt = [w for w in wrt if w != SCALE] + ([model.scaled] if model.scaled not in wrt else [])
    want_shift = [m for m in model.shifted if shift_name(m) in wrt]
    wrt = [w for w in wrt if not w.startswith(SHIFT)] + [m for m in want_shift if m not in wrt]
    targets = set(wrt)
    sum_l, ad_l_inv = _chain_terms(left, ads, ads_inv, targets)
    sum_r, _ = _chain_terms(right, ads, ads_inv, targets)
    J = {}
    m_r = None
    for name in wrt:
        jl = h_log @ sum_l[name] if name in sum_l else None
        jr = None
        if name in sum_r:
            if m_r is None:
                ad_r = _chain_product(right, ads, ads_inv)                                 # Ad(R)
                m_r = h_log @ (ad_r if ad_l_inv is None else ad_l_inv @ ad_r)              # H_log Ad(D^-1)
            jr = m_r @ sum_r[name]
        if jl is None:
            j = np.zeros((n, 6, 6)) if jr is None else -jr
        else:
            j = jl if jr is None else jl - jr
        J[name] = j if j.shape == (n, 6, 6) else np.broadcast_to(j, (n, 6, 6))
    scaled_variable = model.scaled is not None and model.scaled in model.unknowns
    if want_scale and model.scaled is not None:
        M = (unknowns[model.unknowns.index(model.scaled)].matrix()[None] if scaled_variable
             else stack.matrices[model.scaled])
        v = np.einsum("nji,nj->ni", M[:, :3, :3], M[:, :3, 3])        # R^T t (unscaled t)
        J[SCALE] = J[model.scaled][:, :, 3:] @ v[..., None]
    if scaled_variable and model.scaled in J:
        # P Exp(xi) scaled is P_s Exp([w; s rho]) to first order: dP_s/dP = diag(I, s I)
        J[model.scaled] = J[model.scaled] * np.r_[1.0, 1.0, 1.0, scale, scale, scale]
    for m in want_shift:                     # d/dd of M Exp(-d v): the tangent -v, exactly
        J[shift_name(m)] = -(J[m] @ stack.velocities[m][..., None])
    for m in model.shifted:                  # a variable T: (T Exp(xi)) E = T E Exp(Ad(E^-1) xi)
        d = float((shifts or {}).get(m, 0.0))
        if m in model.unknowns and m in J and d != 0.0:
            J[m] = J[m] @ stack.shift_factors(m, d)[3]
    return e, J


def _stack_of(measured: Mapping) -> MeasurementStack:
    """A MeasurementStack of one measurement (name -> gtsam.Pose3 or 4x4)."""
    return measurement_stack({m: [_as_pose3(T)] for m, T in measured.items()})


def loop_error(model: LoopModel, unknowns: Sequence, measured: Mapping, H: list | None = None,
               adjoints: Mapping | None = None, stack: MeasurementStack | None = None):
    """Residual ``Log(R^-1 L)`` of one measurement of ``model``.

    Parameters
    ----------
    model : LoopModel
    unknowns : sequence of gtsam.Pose3
        Values of the unknowns, in ``model.unknowns`` order.
    measured : mapping name -> gtsam.Pose3
        The measured poses of this measurement.
    H : list or None
        If a list, it is filled with one 6x6 Jacobian per unknown (right perturbation).
    adjoints : unused (kept for callers of 0.1)
    stack : the measurement as a MeasurementStack of one, if the caller keeps it

    Returns
    -------
    numpy.ndarray, shape (6,)
        Residual, rotation (rad) first, then translation (m), in the loop's end frame.
    """
    if stack is not None:                         # the vectorized evaluator on the caller's stack
        if H is None:
            return loop_residuals(model, unknowns, stack)[0][0]
        e, J = loop_residuals(model, unknowns, stack, wrt=model.unknowns)
        H.clear()
        H.extend(np.array(J[name][0]) for name in model.unknowns)
        return e[0]
    chain = measurement_chain(model, measured)
    e, J = chain.residual(list(unknowns), jacobians=H is not None)
    if H is not None:
        H.clear()
        H.extend(J[:len(model.unknowns)])
    return e


def _forward_adjoints(stack_or_adjoints) -> tuple:
    """(Ad(M), Ad(M^-1)) per measured name from a MeasurementStack or a dict of Ad(M^-1)."""
    if isinstance(stack_or_adjoints, MeasurementStack):
        return stack_or_adjoints.adjoints, stack_or_adjoints.inv_adjoints
    inv = {k: np.asarray(v, dtype=float) for k, v in stack_or_adjoints.items()}
    return _LazyInverse(inv), inv


class _LazyInverse(dict):
    """Ad(M) = Ad(M^-1)^-1 computed only for the names asked (inverted measured items)."""

    def __init__(self, inv: dict):
        super().__init__()
        self._inv = inv

    def __missing__(self, key):
        self[key] = np.linalg.inv(self._inv[key])
        return self[key]


def noise_transfers(model: LoopModel, unknowns: Sequence, measured, scale: float | None = None) -> dict:
    """How each measured pose's noise enters the residual, to first order, for N measurements.

    Returns name -> (N, 6, 6) ``T_M = sum_left t_k - sum_right t_k`` over the items of
    measured pose M (module docstring; ``t_k = Ad(S_k^-1)``, times ``-Ad(M)`` for an item
    ``M^-1``), so that ``e ~ sum_M T_M m_M`` and ``Sigma_e = sum_M T_M Sigma_M T_M^T``.

    Parameters
    ----------
    unknowns : sequence, in ``model.unknowns`` order, of gtsam.Pose3 (one value for all N
        measurements) or of N gtsam.Pose3 (a variable with a value per measurement, e.g. the
        camera poses of a visual-odometry graph, one per frame): reference values
    measured : MeasurementStack, or mapping name -> (N, 6, 6) ``Ad(M_i^-1)``
    scale : value of the scale variable (a model with a ``scaled`` pose: the transfers are
        those of the metric pose ``[R, s t]``)
    """
    fwd, inv = _forward_adjoints(measured)
    n = len(next(iter(inv.values())))
    ads, ads_inv = dict(fwd) if not isinstance(fwd, _LazyInverse) else fwd, dict(inv)
    for name, T in zip(model.unknowns, unknowns):
        ads[name], ads_inv[name] = _variable_adjoints(T, n, name)
    if model.scaled is not None:
        if scale is None:
            raise ValueError(f"{model.name}: {model.scaled} is scaled: give the value of {SCALE}")
        m = model.scaled
        ads[m], ads_inv[m] = _scaled_translation(ads[m], scale, True), _scaled_translation(ads_inv[m], scale, True)
    wrt = set(model.measurements)
    left, right = model.structure
    sum_l, _ = _chain_terms(left, ads, ads_inv, wrt)
    sum_r, _ = _chain_terms(right, ads, ads_inv, wrt)
    out = {}
    for name in model.measurements:
        t = sum_l[name] if name in sum_l else -sum_r[name]
        out[name] = np.broadcast_to(t, (n, 6, 6))
    return out


def _variable_adjoints(T, n: int, name: str) -> tuple:
    """(Ad(T), Ad(T^-1)) of a variable's reference value: (6, 6) for one gtsam.Pose3, (n, 6, 6)
    for a sequence of n of them (GTSAM's AdjointMap)."""
    if isinstance(T, gtsam.Pose3):
        return T.AdjointMap(), T.inverse().AdjointMap()
    poses = list(T)
    if len(poses) != n or not all(isinstance(p, gtsam.Pose3) for p in poses):
        raise ValueError(f"the reference value of {name!r} must be a gtsam.Pose3 or {n} of them (one per measurement)")
    return np.array([p.AdjointMap() for p in poses]), np.array([p.inverse().AdjointMap() for p in poses])


def residual_covariances(model: LoopModel, unknowns: Sequence, measured,
                         covariances: Mapping, scale: float | None = None) -> np.ndarray:
    """First-order residual covariances of N measurements, vectorized:
    ``Sigma_e = sum_M T_M Sigma_M T_M^T`` (see :func:`noise_transfers`).

    ``covariances``: name -> (N, 6, 6) noise of each measured pose (rotation first, right
    perturbation) or None (noise-free); ``measured`` as in :func:`noise_transfers`.
    """
    transfers = noise_transfers(model, unknowns, measured, scale)
    n = len(next(iter(transfers.values())))
    total = np.zeros((n, 6, 6))
    for name, T in transfers.items():
        cov = covariances.get(name)
        if cov is not None:
            total += T @ cov @ np.swapaxes(T, -1, -2)
    return 0.5 * (total + np.swapaxes(total, -1, -2))


def residual_covariance(model: LoopModel, unknowns: Sequence, measured: Mapping,
                        covariances: Mapping) -> np.ndarray:
    """6x6 first-order residual covariance of one measurement (see residual_covariances).

    ``measured`` maps each measured name to its gtsam.Pose3; ``covariances`` maps a measured
    name to its 6x6 covariance (missing or None: noise-free); unknowns at reference values.
    """
    stack = _stack_of({m: measured[m] for m in model.measurements})
    covs = {k: (None if v is None else np.asarray(v, dtype=float)[None]) for k, v in covariances.items()}
    return residual_covariances(model, unknowns, stack, covs)[0]


def parameter_names(model: LoopModel) -> tuple:
    """A factor's variables in key order: the unknown poses, then SCALE for a scaled loop,
    then the time shifts (``dt_<pose>``) of its shifted poses."""
    return model.unknowns + ((SCALE,) if model.scaled else ()) + tuple(shift_name(m) for m in model.shifted)


def measurement_chain(model: LoopModel, measured: Mapping, velocities: Mapping | None = None) -> MeasurementChain:
    """The one-measurement evaluator of ``model`` (axbycz.factors.chain) on the measured poses
    (name -> gtsam.Pose3 or 4x4) and, for shifted poses, their body velocities (name -> (6,))."""
    missing = [m for m in model.measurements if m not in measured]
    if missing:
        raise ValueError(f"{model.name}: missing measured poses {missing}")
    velocities = velocities or {}
    no_v = [m for m in model.shifted if m not in velocities]
    if no_v:
        raise ValueError(f"{model.name}: shifted poses {no_v} need their body velocities (velocities={{name: (6,) "
                         f"rotation then translation, per second}})")
    return MeasurementChain(model.structure, {m: _as_pose3(measured[m]) for m in model.measurements},
                            len(model.unknowns), model.scaled, {m: velocities[m] for m in model.shifted})


def loop_factor(loop, keys, measured: Mapping, noise: gtsam.noiseModel.Base,
                velocities: Mapping | None = None) -> gtsam.CustomFactor:
    """A GTSAM factor of one measurement of a loop on the caller's keys.

    Parameters
    ----------
    loop : Loop or LoopModel
        ``Loop("A X B^-1 = Y C Z")``: each symbol is a graph variable (in ``keys``) or a
        measured pose (in ``measured``).  A LoopModel fixes which symbols are variables.
    keys : mapping symbol -> gtsam key of a Pose3 value, or (LoopModel) a sequence of keys
        in :func:`parameter_names` order; a loop with a scaled pose also needs the key of its
        scale (mapping key :data:`SCALE`, or after the poses in the sequence), a gtsam Vector
        of dim 1; a LoopModel with ``shifted`` poses the keys of their time shifts (``dt_A``,
        gtsam Vectors of dim 1, seconds) last
    measured : mapping symbol -> gtsam.Pose3 or 4x4 array (``T_a_b``, metres)
    noise : gtsam noise model of the 6-dim residual (rotation first): Gaussian, diagonal,
        isotropic or robust; e.g. ``gtsam.noiseModel.Gaussian.Covariance(residual_covariance(...))``
    velocities : mapping shifted pose -> (6,) body velocity (rotation rad/s, then translation
        m/s, GTSAM tangent order): a shifted pose is read at its stamp plus the shift ``d``,
        ``M Exp(-d v)``; required for every shifted pose, refused otherwise

    The factor's error is ``Log(R^-1 L)`` (:func:`loop_error`), its Jacobians analytic for
    every variable, inverses included, by the chain rule from GTSAM's compose / inverse /
    between / Logmap Jacobians (axbycz.factors.chain; held to :func:`loop_residuals` in the tests).
    """
    if isinstance(loop, Loop):
        if not isinstance(keys, Mapping):
            raise TypeError(f"loop {loop}: keys must map each variable symbol to a gtsam key")
        keys = dict(keys)
        scale_key = keys.pop(SCALE, None)
        if loop.scaled is not None and scale_key is None:
            raise ValueError(f"loop {loop}: {loop.scaled} is scaled: keys needs {SCALE!r} (a gtsam Vector of dimension 1)")
        if loop.scaled is None and scale_key is not None:
            raise ValueError(f"loop {loop}: a {SCALE!r} key needs Loop(..., scaled=...)")
        both = sorted(set(keys) & set(measured))
        if both:
            raise ValueError(f"loop {loop}: {both} are given both as variables (keys) and as measured")
        missing = [s for s in loop.symbols if s not in keys and s not in measured]
        extra = [s for s in list(keys) + list(measured) if s not in loop.symbols]
        if missing or extra:
            raise ValueError(f"loop {loop}: " + "; ".join(
                ([f"no key or measured pose for {missing}"] if missing else []) +
                ([f"{extra} are not symbols of the loop"] if extra else [])))
        model = loop.model(tuple(s for s in loop.symbols if s in keys))
        if scale_key is not None:
            keys[SCALE] = scale_key
    else:
        model = loop
    names = parameter_names(model)
    if isinstance(keys, Mapping):
        absent = [name for name in names if name not in keys]
        if absent:
            raise ValueError(f"{model.name}: keys has no key for {absent} (the factor's variables: {', '.join(names)})")
        key_list = [int(keys[name]) for name in names]
    else:
        key_list = [int(k) for k in keys]
    if len(key_list) != len(names):
        raise ValueError(f"{model.name}: expected {len(names)} keys ({', '.join(names)}), got {len(key_list)}")
    if noise.dim() != 6:
        raise ValueError(f"{model.name}: the noise model must be 6-dimensional, got {noise.dim()}")
    chain = measurement_chain(model, measured, velocities)
    n_pose = len(model.unknowns)
    scale_at = n_pose if model.scaled else None
    shift_at = [(m, n_pose + (1 if model.scaled else 0) + j) for j, m in enumerate(model.shifted)]
    pose_keys = key_list[:n_pose]

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        xs = [values.atPose3(k) for k in pose_keys]
        s = None if scale_at is None else float(values.atVector(key_list[scale_at])[0])
        sh = {m: float(values.atVector(key_list[j])[0]) for m, j in shift_at} if shift_at else None
        if jacobians is None:
            return chain.residual(xs, s, sh)[0]
        e, J = chain.residual(xs, s, sh, jacobians=True)
        for j, Jj in enumerate(J):
            jacobians[j] = Jj
        return e

    desc = FactorDescription("loop", model, tuple(key_list),
                             {m: _as_pose3(measured[m]).matrix().reshape(1, 4, 4) for m in model.measurements}, noise,
                             {m: np.asarray((velocities or {})[m], dtype=float).reshape(1, 6) for m in model.shifted})
    return gtsam.CustomFactor(noise, key_list, described(error, desc))


def _as_pose3(T) -> gtsam.Pose3:
    if isinstance(T, gtsam.Pose3):
        return T
    return gtsam.Pose3(np.asarray(T, dtype=float))

