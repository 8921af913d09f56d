"""Shared machinery of the loop-closure factors (AXB=YCZ, AX=XB, AX=YB and any other loop).

Every problem of the family is a closed loop of poses, ``L_1 L_2 ... = R_1 R_2 ...``,
where each item of either chain is a pose or the inverse of one (``B^-1``), and each pose
is either *measured* or a graph *variable*.  :class:`Loop` parses such an equation from
text ("A X B = Y C Z", "A X = Y P", "A X B^-1 = Y C Z"); :meth:`Loop.model` binds which
symbols are variables, giving the :class:`LoopModel` every evaluator works on
(axbycz.factors.evaluation for N measurements at once, axbycz.factors.per_frame for one).
The residual of one measurement is

    e = Log( R^-1 L ),     L = prod(left chain),  R = prod(right chain),

a 6-vector in GTSAM's Pose3 tangent (rotation first, then translation) of the loop's
end frame.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Sequence


__all__ = ["SCALE", "SHIFT", "shift_name", "Loop", "LoopModel", "parameter_names"]


#: Name of the scale variable of a loop with a ``scaled`` pose (measured or variable).
SCALE = "scale"


#: Prefix of the time-shift variable of a ``shifted`` measured pose: "dt_A" for A.
SHIFT = "dt_"


def shift_name(pose: str) -> str:
    """The name of the time-shift variable of measured pose ``pose``."""
    return SHIFT + pose


_SYMBOL = r"[A-Za-z_][A-Za-z0-9_]*"


_TOKEN = re.compile(rf"^({_SYMBOL})(\^-1)?$")


_COMPACT = re.compile(r"([A-Za-z])(\^-1)?")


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


def parameter_names(model: LoopModel) -> tuple:
    """A factor's variables in key order: the unknown poses, then SCALE for a scaled loop,
    then the time shifts (``dt_<pose>``) of its shifted poses."""
    return model.unknowns + ((SCALE,) if model.scaled else ()) + tuple(shift_name(m) for m in model.shifted)
