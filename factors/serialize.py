"""Factors that serialize: a plain description of each loop factor, and graphs saved to a file.

GTSAM's Python CustomFactor cannot be pickled or serialized (its error function is a Python
callable).  Every factor this package builds (``loop_factor``, ``batch_loop_factor``,
``whitened_batch_factor``, ``reprojection_factor``) carries a :class:`FactorDescription` (the loop model, the keys,
the measured poses and their velocities, the noise): :func:`describe` returns it from the
factor (also from a factor read back out of a graph or ISAM2), :func:`build` rebuilds the
identical factor, and ``pickle`` of the factor itself works (a reducer registered for
``gtsam.CustomFactor``: describe, then build).  A CustomFactor of someone else's is refused
with a TypeError that says so.

:func:`save_graph` / :func:`load_graph` write and read a ``NonlinearFactorGraph`` holding our
factors next to GTSAM's own, with its ``Values``.  The file is a pickle of a dict::

    {"format": "axbycz-graph", "version": 1,
     "factors": [("axbycz", FactorDescription) | ("gtsam", j), ...],   # in graph order
     "gtsam": <NonlinearFactorGraph.serialize() of GTSAM's own factors, j-th = ("gtsam", j)>,
     "values": <Values.serialize()>}

Read only files you trust (a pickle can run code on load, like any pickle).
"""
from __future__ import annotations

import copyreg
import os
import pickle
import tempfile

import gtsam
import numpy as np

from axbycz.factors.description import KINDS, FactorDescription, describe

__all__ = ["FactorDescription", "describe", "build", "save_graph", "load_graph", "GRAPH_FORMAT"]

GRAPH_FORMAT = ("axbycz-graph", 1)


def build(description: FactorDescription) -> gtsam.CustomFactor:
    """The factor of ``description`` (identical to the one it was taken from)."""
    from axbycz.factors.batch import batch_loop_factor, whitened_batch_factor
    from axbycz.factors.per_frame import loop_factor
    from axbycz.factors.measurements import measurement_stack
    d = description
    if d.kind not in KINDS:
        raise ValueError(f"factor kind must be one of {KINDS}, got {d.kind!r}")
    if d.kind == "reprojection":
        from axbycz.factors.reprojection import reprojection_factor
        return reprojection_factor(d.model, d.data["keys"], d.measured, d.data["points"], d.data["uv"], d.noise,
                                   d.data["intrinsics"], d.data.get("held"))
    if d.kind == "loop":
        return loop_factor(d.model, list(d.keys), {m: np.asarray(v)[0] for m, v in d.measured.items()}, d.noise,
                           {m: np.asarray(v)[0] for m, v in d.velocities.items()})
    stack = measurement_stack(d.measured)
    if d.velocities:
        stack = stack.with_velocities(d.velocities)
    if d.kind == "batch":
        return batch_loop_factor(d.model, list(d.keys), stack, list(d.noise))
    return whitened_batch_factor(d.model, list(d.keys), stack, np.asarray(d.noise), d.robust)


def _reduce_custom_factor(factor):
    return build, (describe(factor),)


copyreg.pickle(gtsam.CustomFactor, _reduce_custom_factor)


def save_graph(path: str, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values | None = None) -> None:
    """Write ``graph`` (our factors and GTSAM's own) and ``values`` to ``path`` (the module's
    format), atomically; TypeError naming the factor when one is neither ours nor GTSAM's."""
    entries: list = []
    rest = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            raise ValueError(f"factor {i} of the graph is empty (removed?): save the graph without it")
        if isinstance(f, gtsam.CustomFactor):
            try:
                entries.append(("axbycz", describe(f)))
            except TypeError as exc:
                raise TypeError(f"factor {i}: {exc}") from None
            continue
        entries.append(("gtsam", rest.size()))
        rest.push_back(f)
    try:
        gtsam_text = rest.serialize()
    except RuntimeError as exc:
        raise TypeError(f"GTSAM cannot serialize one of the graph's own factors ({exc})") from None
    doc = {"format": GRAPH_FORMAT[0], "version": GRAPH_FORMAT[1], "factors": entries, "gtsam": gtsam_text,
           "values": (values if values is not None else gtsam.Values()).serialize()}
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".axbycz-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as out:
            pickle.dump(doc, out, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_graph(path: str) -> tuple:
    """(graph, values) saved by :func:`save_graph`, the factors in their saved order."""
    with open(path, "rb") as f:
        try:
            doc = pickle.load(f)
        except Exception as exc:
            raise ValueError(f"{path}: not a graph file of save_graph ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict) or (doc.get("format"), doc.get("version")) != GRAPH_FORMAT:
        raise ValueError(f"{path}: not a graph file of save_graph (format {GRAPH_FORMAT[0]} version {GRAPH_FORMAT[1]})")
    rest = gtsam.NonlinearFactorGraph()
    rest.deserialize(doc["gtsam"])
    values = gtsam.Values()
    values.deserialize(doc["values"])
    graph = gtsam.NonlinearFactorGraph()
    for kind, item in doc["factors"]:
        graph.push_back(build(item) if kind == "axbycz" else rest.at(item))
    return graph, values
