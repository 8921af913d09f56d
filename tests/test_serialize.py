"""Factors that serialize (issue 21): describe / build, pickle of the factor, and graphs saved
with our factors next to GTSAM's own, replayed in ISAM2."""
import pickle

import gtsam
import numpy as np
import pytest

from axbycz.factors import (AXBYCZ, Loop, batch_loop_factor, build, describe, load_graph, loop_factor,
                            measurement_stack, propagated_noise_models, save_graph, whitened_batch_factor)
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.synthetic import random_problem

KEYS = [gtsam.symbol(c, 0) for c in "xyz"]


def _data(n=8, seed=0):
    rng = np.random.default_rng(seed)
    p = random_problem(n, rng)
    m = {k: gaussian_noise(v, isotropic_covariance(1e-3, 1e-3), rng) for k, v in p.measurements.items()}
    values = gtsam.Values()
    for k, name in zip(KEYS, "XYZ"):
        values.insert(k, gtsam.Pose3(p.truth[name]).compose(gtsam.Pose3.Expmap(rng.normal(0, 0.01, 6))))
    return p, m, values


def _factors(m):
    stack = measurement_stack(m)
    cov = isotropic_covariance(1e-3, 1e-3)
    models = propagated_noise_models(AXBYCZ, dict(zip("XYZ", [gtsam.Pose3()] * 3)), stack,
                                     {"A": cov, "B": cov, "C": cov})
    S = np.broadcast_to(np.eye(6) * 1e-4, (stack.n, 6, 6)).copy()
    return {
        "loop": loop_factor(AXBYCZ, KEYS, {k: v[0] for k, v in m.items()}, gtsam.noiseModel.Isotropic.Sigma(6, 0.01)),
        "loop from a Loop": loop_factor(Loop("A X B = Y C Z"), dict(zip("XYZ", KEYS)), {k: v[1] for k, v in m.items()},
                                        gtsam.noiseModel.Isotropic.Sigma(6, 0.01)),
        "batch": batch_loop_factor(AXBYCZ, KEYS, stack, models),
        "whitened": whitened_batch_factor(AXBYCZ, KEYS, stack, S),
        "whitened robust": whitened_batch_factor(AXBYCZ, KEYS, stack, S, gtsam.noiseModel.mEstimator.Cauchy.Create(1.0)),
    }


@pytest.mark.parametrize("kind", ["loop", "loop from a Loop", "batch", "whitened", "whitened robust"])
def test_describe_build_and_pickle_give_the_identical_factor(kind):
    _, m, values = _data()
    f = _factors(m)[kind]
    for g in (build(describe(f)), pickle.loads(pickle.dumps(f))):
        assert list(g.keys()) == list(f.keys()) and g.dim() == f.dim()
        np.testing.assert_array_equal(g.unwhitenedError(values), f.unwhitenedError(values))
        assert g.error(values) == f.error(values)
        a, b = f.linearize(values), g.linearize(values)
        np.testing.assert_array_equal(a.jacobian()[0], b.jacobian()[0])


def test_a_factor_read_back_from_a_graph_is_described_and_others_are_refused():
    _, m, values = _data()
    graph = gtsam.NonlinearFactorGraph()
    graph.add(_factors(m)["batch"])                     # no Python reference kept
    assert describe(graph.at(0)).kind == "batch"
    foreign = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [1], lambda this, v, H: np.zeros(1))
    with pytest.raises(TypeError, match="not a factor of axbycz.factors"):
        describe(foreign)
    with pytest.raises(TypeError, match="not a factor of axbycz.factors"):
        pickle.dumps(foreign)
    with pytest.raises(TypeError, match="not a factor of axbycz.factors"):
        describe(gtsam.BetweenFactorPose3(1, 2, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))


def test_graphs_with_our_factors_and_gtsams_round_trip_and_replay_in_isam2(tmp_path):
    p, m, values = _data(20, 3)
    graph = gtsam.NonlinearFactorGraph()
    fs = _factors(m)
    graph.add(fs["whitened"])
    graph.add(gtsam.PriorFactorPose3(KEYS[0], gtsam.Pose3(p.truth["X"]), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    graph.add(fs["loop"])
    graph.add(gtsam.BetweenFactorPose3(KEYS[1], KEYS[2], gtsam.Pose3(np.linalg.inv(p.truth["Y"]) @ p.truth["Z"]),
                                       gtsam.noiseModel.Isotropic.Sigma(6, 10.0)))
    path = tmp_path / "g.graph"
    save_graph(str(path), graph, values)
    g2, v2 = load_graph(str(path))
    assert g2.size() == graph.size() and v2.size() == values.size()
    assert g2.error(v2) == pytest.approx(graph.error(values), rel=1e-14)
    for i in range(graph.size()):
        assert type(g2.at(i)) is type(graph.at(i))
    est = []
    for g, v in ((graph, values), (g2, v2)):
        isam = gtsam.ISAM2()
        isam.update(g, v)
        isam.update()
        est.append(isam.calculateEstimate())
    for k in KEYS:
        np.testing.assert_allclose(est[0].atPose3(k).matrix(), est[1].atPose3(k).matrix(), atol=1e-12)


def test_save_graph_refuses_what_it_cannot_write_and_load_graph_what_it_did_not(tmp_path):
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [1], lambda this, v, H: np.zeros(1)))
    path = tmp_path / "g.graph"
    path.write_bytes(b"PRIOR")
    with pytest.raises(TypeError, match="factor 0: .*not a factor of axbycz.factors"):
        save_graph(str(path), graph)
    assert path.read_bytes() == b"PRIOR"                  # never an empty or partial file
    with pytest.raises(ValueError, match="not a graph file"):
        load_graph(str(path))
    other = tmp_path / "o.pkl"
    other.write_bytes(pickle.dumps({"something": 1}))
    with pytest.raises(ValueError, match="not a graph file of save_graph but a pickle"):
        load_graph(str(other))


class _Boom:
    """A pickle that runs code when loaded (writes a file)."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_load_graph_runs_no_code_and_refuses_tampered_files(tmp_path):
    """Issue 36 item 5: the file is plain data read without pickles; a crafted pickle is refused
    unread (its code never runs), and every field of a tampered file is checked with an error
    naming it."""
    import io
    import json
    import zipfile
    evil, touched = tmp_path / "evil.graph", tmp_path / "touched"
    evil.write_bytes(pickle.dumps({"format": "axbycz-graph", "version": 1, "x": _Boom(str(touched))}))
    with pytest.raises(ValueError, match="a pickle runs code when loaded"):
        load_graph(str(evil))
    assert not touched.exists()
    _, m, values = _data()
    graph = gtsam.NonlinearFactorGraph()
    for f in _factors(m).values():
        graph.add(f)
    good = tmp_path / "g.graph"
    save_graph(str(good), graph, values)
    assert zipfile.ZipFile(good).testzip() is None
    with np.load(good, allow_pickle=False) as z:
        files = {k: z[k] for k in z.files}
    meta = json.loads(str(files["meta"]))

    def tampered(edit):
        doc = json.loads(json.dumps(meta))
        arrays = dict(files)
        edit(doc, arrays)
        arrays["meta"] = np.array(json.dumps(doc))
        path = tmp_path / "t.graph"
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path.write_bytes(buf.getvalue())
        return str(path)
    cases = [
        (lambda d, a: d["factors"][0].update(kind="exec"), "factor entry 0: kind must be one of"),
        (lambda d, a: d["factors"][0].update(keys=["x"]), "keys must be a list of non-negative integers"),
        (lambda d, a: d["factors"][0]["model"].update(left=["A", "Q"]), "factor entry 0"),
        (lambda d, a: d["factors"][0]["noise"].update(type="Eval"), "unknown noise model type 'Eval'"),
        (lambda d, a: d["factors"][0]["measured"].update(A="nope"), "measured A: no finite array"),
        (lambda d, a: a.update({d["factors"][2]["measured"]["A"]: np.full((8, 4, 4), np.nan)}), "no finite array"),
        (lambda d, a: d.update(version=99), "not a graph file of save_graph"),
        (lambda d, a: a.update(gtsam=np.array("22 serialization::archive garbage")), "GTSAM could not read"),
    ]
    for edit, message in cases:
        with pytest.raises(ValueError, match=message):
            load_graph(tampered(edit))
    obj = tmp_path / "obj.graph"
    with open(obj, "wb") as f:
        np.savez(f, meta=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="not a graph file"):
        load_graph(str(obj))


def test_foreign_factors_skipped_on_request_isam2_saved_and_graphs_rekeyed(tmp_path):
    from axbycz.factors import rekey
    p, m, values = _data(12, 2)
    fs = _factors(m)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(fs["whitened"])
    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [KEYS[0]], lambda this, v, H: np.zeros(1)))
    graph.add(gtsam.PriorFactorPose3(KEYS[0], gtsam.Pose3(p.truth["X"]), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    path = tmp_path / "g.graph"
    with pytest.raises(TypeError, match=r"factor 1: .*skip_foreign=True"):
        save_graph(str(path), graph, values)
    save_graph(str(path), graph, values, skip_foreign=True)
    g2, _ = load_graph(str(path))
    assert g2.size() == 2
    with np.load(path, allow_pickle=False) as z:
        import json
        assert json.loads(str(z["meta"]))["skipped"] == [{"index": 1, "why": "a CustomFactor that is not axbycz's"}]
    isam = gtsam.ISAM2()
    clean = gtsam.NonlinearFactorGraph()
    clean.add(fs["whitened"])
    clean.add(graph.at(2))
    isam.update(clean, values)
    save_graph(str(path), isam)
    g3, v3 = load_graph(str(path))
    assert g3.size() == 2 and v3.size() == 3
    assert g3.error(v3) == pytest.approx(clean.error(isam.calculateEstimate()), rel=1e-12)
    new = [gtsam.symbol(c, 7) for c in "xyz"]
    moved = rekey(clean, dict(zip(KEYS, new)))
    v4 = gtsam.Values()
    for old, k in zip(KEYS, new):
        v4.insert(k, values.atPose3(old))
    assert [list(moved.at(i).keys()) for i in range(2)] == [new, [new[0]]]
    assert moved.error(v4) == pytest.approx(clean.error(values), rel=1e-14)
