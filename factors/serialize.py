"""Factors that serialize: a plain description of each loop factor, and graphs saved to a file.

GTSAM's Python CustomFactor cannot be pickled or serialized (its error function is a Python
callable); GTSAM's own ``serialize()``, ``writeG2o``, ``clone()`` and ``rekey()`` fail on it or
drop it without a word.  Every factor this package builds (``loop_factor``,
``batch_loop_factor``, ``whitened_batch_factor``, ``reprojection_factor``) carries a
:class:`FactorDescription` (the loop model, the keys, the measured poses and their velocities,
the noise): :func:`describe` returns it from the factor (also from a factor read back out of a
graph or ISAM2), :func:`build` rebuilds the identical factor, :func:`rekey` rebuilds a graph on
new keys, and ``pickle`` of one factor works (for process pools: a reducer registered for
``gtsam.CustomFactor``); a CustomFactor of someone else's is refused with a TypeError that says so.

:func:`save_graph` / :func:`load_graph` write and read a ``NonlinearFactorGraph`` (or an ISAM2's
factors) holding our factors next to GTSAM's own, with its ``Values``, as plain data: a NumPy
``.npz`` archive read with ``allow_pickle=False`` (no object arrays, so loading runs no code)
holding ``meta`` (JSON text)::

    {"format": "axbycz-graph", "version": 2,
     "factors": [{"source": "axbycz", "kind": ..., "model": {...}, "keys": [...], "noise": {...},
                  "robust": {...} | null, "measured": {"A": "f0.A", ...}, ...}
                 | {"source": "gtsam", "index": j}, ...],          # in graph order
     "skipped": [{"index": i, "why": ...}, ...]}                    # skip_foreign=True

the arrays it names (``f<i>.<name>``: measured poses, velocities, covariances, pixels), ``gtsam``
(GTSAM's own factors, their ``NonlinearFactorGraph.serialize()`` text, the j-th entry
``{"source": "gtsam", "index": j}``) and ``values`` (``Values.serialize()``).  A noise model is
``{"type": "Gaussian" | "Diagonal" | "Isotropic" | "Unit" | "Robust", ...}`` (its square-root
information, sigmas or sigma; a Robust one its Huber or Cauchy loss and its base model).
:func:`load_graph` checks every field and refuses a malformed or tampered file with a
ValueError naming what is wrong; GTSAM's parts are read by GTSAM's own (C++) deserializer.
"""
from __future__ import annotations

import copyreg
import dataclasses
import io
import json
import os
import tempfile
import zipfile

import gtsam
import numpy as np

from axbycz.factors.description import KINDS, FactorDescription, describe

__all__ = ["FactorDescription", "describe", "build", "rekey", "save_graph", "load_graph", "GRAPH_FORMAT"]

GRAPH_FORMAT = ("axbycz-graph", 2)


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


def save_graph(path: str, graph, values: gtsam.Values | None = None, *, skip_foreign: bool = False) -> None:
    """Write ``graph`` (a NonlinearFactorGraph, or an ISAM2: its factors and, without
    ``values``, its estimate) and ``values`` to ``path`` as the module's plain-data file,
    atomically.  A CustomFactor that is not ours raises a TypeError naming its index, unless
    ``skip_foreign``: then it is left out and listed in the file (``skipped``), as are the
    slots an ISAM2 left empty by removing factors."""
    if isinstance(graph, gtsam.ISAM2):
        values = graph.calculateEstimate() if values is None else values
        graph = graph.getFactorsUnsafe()
    entries: list = []
    skipped: list = []
    arrays: dict = {}
    rest = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            if not skip_foreign:
                raise ValueError(f"factor {i} of the graph is empty (removed?): save with skip_foreign=True to "
                                 f"leave the empty slots out")
            skipped.append({"index": i, "why": "empty (removed)"})
            continue
        if isinstance(f, gtsam.CustomFactor):
            try:
                d = describe(f)
            except TypeError as exc:
                if not skip_foreign:
                    raise TypeError(f"factor {i}: {exc}; save_graph(..., skip_foreign=True) leaves it out "
                                    f"(listed in the file)") from None
                skipped.append({"index": i, "why": "a CustomFactor that is not axbycz's"})
                continue
            entries.append(_description_data(d, f"f{i}", arrays))
            continue
        entries.append({"source": "gtsam", "index": rest.size()})
        rest.push_back(f)
    try:
        gtsam_text = rest.serialize()
    except RuntimeError as exc:
        raise TypeError(f"GTSAM cannot serialize one of the graph's own factors ({exc})") from None
    meta = {"format": GRAPH_FORMAT[0], "version": GRAPH_FORMAT[1], "factors": entries, "skipped": skipped}
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(meta)), gtsam=np.array(gtsam_text),
                        values=np.array((values if values is not None else gtsam.Values()).serialize()), **arrays)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".axbycz-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(buf.getvalue())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_graph(path: str) -> tuple:
    """(graph, values) saved by :func:`save_graph`, the factors in their saved order; a file
    that is not one, or whose content does not check, raises ValueError naming what is wrong.
    Nothing in the file is executed (no pickles)."""
    if not os.path.isfile(path):
        raise ValueError(f"{path}: no such graph file")
    try:
        with np.load(path, allow_pickle=False) as z:
            files = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        if _is_pickle(path):
            raise ValueError(f"{path}: not a graph file of save_graph but a pickle (an earlier axbycz's graph file?): "
                             f"not read, since a pickle runs code when loaded; if you trust the file, unpickle it "
                             f"yourself and save_graph again") from None
        raise ValueError(f"{path}: not a graph file of save_graph ({type(exc).__name__}: {exc})") from None
    meta = _meta(path, files)
    rest = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    try:
        rest.deserialize(str(_text(path, files, "gtsam")))
        values.deserialize(str(_text(path, files, "values")))
    except RuntimeError as exc:
        raise ValueError(f"{path}: GTSAM could not read the file's GTSAM part ({exc})") from None
    graph = gtsam.NonlinearFactorGraph()
    for k, entry in enumerate(meta["factors"]):
        where = f"{path}: factor entry {k}"
        if not isinstance(entry, dict) or entry.get("source") not in ("axbycz", "gtsam"):
            raise ValueError(f"{where}: source must be 'axbycz' or 'gtsam'")
        if entry["source"] == "gtsam":
            j = entry.get("index")
            if not isinstance(j, int) or not 0 <= j < rest.size():
                raise ValueError(f"{where}: index {j!r} is not one of the file's {rest.size()} GTSAM factors")
            graph.push_back(rest.at(j))
            continue
        try:
            graph.push_back(build(_description_of(entry, files)))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    return graph, values


def rekey(graph: gtsam.NonlinearFactorGraph, mapping: dict) -> gtsam.NonlinearFactorGraph:
    """``graph`` with every key in ``mapping`` (old -> new) replaced: our factors rebuilt from
    their descriptions, GTSAM's own by their ``rekey`` (GTSAM's rekey fails on a Python factor)."""
    out = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if isinstance(f, gtsam.CustomFactor):
            try:
                d = describe(f)
            except TypeError as exc:
                raise TypeError(f"factor {i}: {exc}") from None
            data = dict(d.data)
            if "keys" in data:
                data["keys"] = {n: mapping.get(k, k) for n, k in data["keys"].items()}
            if isinstance(data.get("intrinsics"), (int, np.integer)):
                data["intrinsics"] = mapping.get(int(data["intrinsics"]), int(data["intrinsics"]))
            out.push_back(build(dataclasses.replace(d, keys=tuple(mapping.get(k, k) for k in d.keys), data=data)))
        else:
            out.push_back(f.rekey([mapping.get(k, k) for k in f.keys()]))
    return out


# ---- the file's parts ----------------------------------------------------------------------
def _is_pickle(path: str) -> bool:
    with open(path, "rb") as f:
        return f.read(1) == b"\x80"


def _text(path: str, files: dict, name: str) -> str:
    a = files.get(name)
    if a is None or a.dtype.kind != "U" or a.shape != ():
        raise ValueError(f"{path}: not a graph file of save_graph (no text {name!r})")
    return str(a)


def _meta(path: str, files: dict) -> dict:
    try:
        meta = json.loads(_text(path, files, "meta"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: its meta is not JSON ({exc})") from None
    if not isinstance(meta, dict) or (meta.get("format"), meta.get("version")) != GRAPH_FORMAT:
        raise ValueError(f"{path}: not a graph file of save_graph (format {GRAPH_FORMAT[0]} version {GRAPH_FORMAT[1]})")
    if not isinstance(meta.get("factors"), list):
        raise ValueError(f"{path}: its meta has no list of factors")
    return meta


def _noise_data(n) -> dict:
    """A gtsam noise model as plain data (Robust: a Huber or Cauchy loss on a Gaussian model)."""
    if isinstance(n, gtsam.noiseModel.Robust):
        return {"type": "Robust", "robust": _loss_data(n.robust()), "noise": _noise_data(n.noise())}
    if isinstance(n, gtsam.noiseModel.Constrained):
        raise TypeError("a Constrained noise model cannot be saved")
    if isinstance(n, gtsam.noiseModel.Unit):
        return {"type": "Unit", "dim": int(n.dim())}
    if isinstance(n, gtsam.noiseModel.Isotropic):
        return {"type": "Isotropic", "dim": int(n.dim()), "sigma": float(n.sigma())}
    if isinstance(n, gtsam.noiseModel.Diagonal):
        return {"type": "Diagonal", "sigmas": [float(v) for v in n.sigmas()]}
    if isinstance(n, gtsam.noiseModel.Gaussian):
        return {"type": "Gaussian", "R": np.asarray(n.R(), dtype=float).tolist()}
    raise TypeError(f"a {type(n).__name__} noise model cannot be saved")


def _loss_data(m) -> dict:
    """A Huber or Cauchy m-estimator as plain data: its threshold, read back from its weights
    (Huber: k / e beyond k; Cauchy: 1 / (1 + (e / k)^2))."""
    if isinstance(m, gtsam.noiseModel.mEstimator.Huber):
        return {"type": "Huber", "k": float(m.weight(1e6) * 1e6)}
    if isinstance(m, gtsam.noiseModel.mEstimator.Cauchy):
        w = float(m.weight(1.0))
        return {"type": "Cauchy", "k": float(np.sqrt(w / (1.0 - w)))}
    raise TypeError(f"a {type(m).__name__} loss cannot be saved (Huber and Cauchy can)")


def _noise_of(d) -> gtsam.noiseModel.Base:
    if not isinstance(d, dict):
        raise ValueError("a noise model must be an object")
    t = d.get("type")
    if t == "Robust":
        loss = d.get("robust") or {}
        return gtsam.noiseModel.Robust.Create(_loss_of(loss), _noise_of(d.get("noise")))
    if t == "Unit":
        return gtsam.noiseModel.Unit.Create(_dim(d.get("dim")))
    if t == "Isotropic":
        return gtsam.noiseModel.Isotropic.Sigma(_dim(d.get("dim")), _positive(d.get("sigma"), "sigma"))
    if t == "Diagonal":
        sig = _finite(d.get("sigmas"), "sigmas", 1)
        if not (sig > 0).all():
            raise ValueError("sigmas must be positive")
        return gtsam.noiseModel.Diagonal.Sigmas(sig)
    if t == "Gaussian":
        R = _finite(d.get("R"), "R", 2)
        if R.shape[0] != R.shape[1] or not np.all(np.abs(np.diag(R)) > 0):
            raise ValueError("R must be a square, invertible square-root information")
        return gtsam.noiseModel.Gaussian.SqrtInformation(R)
    raise ValueError(f"unknown noise model type {t!r}")


def _loss_of(loss: dict):
    """The Huber or Cauchy m-estimator of :func:`_loss_data`'s data."""
    k = _positive(loss.get("k"), "a robust loss's threshold")
    if loss.get("type") == "Huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(k)
    if loss.get("type") == "Cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    raise ValueError(f"unknown robust loss {loss.get('type')!r}")


def _dim(v) -> int:
    if not isinstance(v, int) or not 0 < v <= 100000:
        raise ValueError(f"a noise model's dimension must be a positive integer, got {v!r}")
    return v


def _positive(v, what: str) -> float:
    if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
        raise ValueError(f"{what} must be a positive number, got {v!r}")
    return float(v)


def _finite(v, what: str, ndim: int) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be numbers") from None
    if a.ndim != ndim or not np.isfinite(a).all():
        raise ValueError(f"{what} must be a finite {ndim}-d array")
    return a


def _put(arrays: dict, name: str, value) -> str:
    arrays[name] = np.asarray(value, dtype=float)
    return name


def _array(files: dict, ref, what: str, shape_tail: tuple) -> np.ndarray:
    a = files.get(ref) if isinstance(ref, str) else None
    if a is None or a.dtype.kind != "f" or a.shape[-len(shape_tail):] != shape_tail or not np.isfinite(a).all():
        raise ValueError(f"{what}: no finite array of shape (..., {', '.join(map(str, shape_tail))}) named {ref!r}")
    return a


def _description_data(d: FactorDescription, tag: str, arrays: dict) -> dict:
    """A FactorDescription as JSON-ready data, its arrays put in ``arrays`` under ``tag``."""
    entry: dict = {"source": "axbycz", "kind": d.kind, "keys": [int(k) for k in d.keys],
                   "measured": {m: _put(arrays, f"{tag}.{m}", v) for m, v in d.measured.items()},
                   "velocities": {m: _put(arrays, f"{tag}.v{m}", v) for m, v in d.velocities.items()},
                   "robust": None if d.robust is None else _loss_data(d.robust)}
    if d.kind == "reprojection":
        entry["model"] = str(d.model)
        entry["noise"] = _noise_data(d.noise)
        k = d.data["intrinsics"]
        entry["data"] = {"keys": {n: int(v) for n, v in d.data["keys"].items()},
                         "points": _put(arrays, f"{tag}.points", d.data["points"]),
                         "uv": _put(arrays, f"{tag}.uv", d.data["uv"]),
                         "intrinsics": int(k) if isinstance(k, (int, np.integer)) else _put(arrays, f"{tag}.k", k),
                         "held": d.data.get("held")}
        return entry
    m = d.model
    entry["model"] = {"name": m.name, "unknowns": list(m.unknowns), "measurements": list(m.measurements),
                      "left": list(m.left), "right": list(m.right), "scaled": m.scaled, "shifted": list(m.shifted)}
    if d.kind == "whitened":
        entry["noise"] = _put(arrays, f"{tag}.noise", d.noise)
    elif d.kind == "batch":
        entry["noise"] = [_noise_data(n) for n in d.noise]
    else:
        entry["noise"] = _noise_data(d.noise)
    return entry


def _description_of(entry: dict, files: dict) -> FactorDescription:
    """The FactorDescription of a file's entry, every field checked."""
    from axbycz.factors.loop import LoopModel
    kind = entry.get("kind")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    keys = entry.get("keys")
    if not isinstance(keys, list) or not all(isinstance(k, int) and k >= 0 for k in keys):
        raise ValueError("keys must be a list of non-negative integers")
    measured = {str(m): _array(files, r, f"measured {m}", (4, 4)) for m, r in (entry.get("measured") or {}).items()}
    velocities = {str(m): _array(files, r, f"velocities {m}", (6,)) for m, r in (entry.get("velocities") or {}).items()}
    robust = entry.get("robust")
    if robust is not None and not isinstance(robust, dict):
        raise ValueError("robust must be a loss object or null")
    loss = None if robust is None else _loss_of(robust)
    if kind == "reprojection":
        data = entry.get("data") or {}
        k = data.get("intrinsics")
        held = data.get("held")
        if held is not None and not (isinstance(held, dict) and all(isinstance(v, (int, float)) for v in held.values())):
            raise ValueError("held must map intrinsics names to numbers")
        return FactorDescription(kind, str(entry.get("model")), tuple(keys), {n: v[0] if v.ndim == 3 else v
                                                                             for n, v in measured.items()},
                                 _noise_of(entry.get("noise")), velocities, loss,
                                 {"keys": {str(n): int(v) for n, v in (data.get("keys") or {}).items()},
                                  "points": _array(files, data.get("points"), "points", (3,)),
                                  "uv": _array(files, data.get("uv"), "uv", (2,)),
                                  "intrinsics": k if isinstance(k, int) else _array(files, k, "intrinsics", (9,)),
                                  "held": held})
    m = entry.get("model") or {}
    model = LoopModel(str(m.get("name")), tuple(m.get("unknowns") or ()), tuple(m.get("measurements") or ()),
                      tuple(m.get("left") or ()), tuple(m.get("right") or ()), m.get("scaled"),
                      tuple(m.get("shifted") or ()))
    noise = entry.get("noise")
    if kind == "whitened":
        noise = _array(files, noise, "noise", (6, 6))
    elif kind == "batch":
        if not isinstance(noise, list):
            raise ValueError("a batch factor's noise must be a list of noise models")
        noise = [_noise_of(n) for n in noise]
    else:
        noise = _noise_of(noise)
    return FactorDescription(kind, model, tuple(keys), measured, noise, velocities, loss)
