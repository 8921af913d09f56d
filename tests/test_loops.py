"""Loops as data: parsing, factors on any choice of variables, inverses, one evaluator."""
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from axbycz.factors import AXBYCZ, AXXB, AXYB, Loop, loop_factor
from axbycz.factors.evaluation import loop_residuals, noise_transfers, residual_covariances
from axbycz.factors.measurements import measurement_stack
from axbycz.sim.noise import gaussian_noise

POINTS = ["identity", "random", "random_large"]
SPECS = ["A X B = Y C Z", "A X = Y P", "A X = X B", "A X B^-1 = Y C Z", "A^-1 X = Y P^-1 Q",
         "X^-1 A X = B"]


def pose(rng, point):
    if point == "identity":
        return gtsam.Pose3()
    return gtsam.Pose3.Expmap(rng.normal(size=6) * (0.5 if point == "random" else 2.0))


def test_parsing():
    loop = Loop("A X B^-1 = Y C Z")
    assert loop.left == (("A", False), ("X", False), ("B", True))
    assert loop.right == (("Y", False), ("C", False), ("Z", False))
    assert loop.symbols == ("A", "X", "B", "Y", "C", "Z")
    assert str(loop) == "A X B^-1 = Y C Z"
    assert Loop("AXB^-1=YCZ") == loop                      # single letters written together
    assert Loop("T_cam X = Y P").left == (("T_cam", False), ("X", False))
    for bad, msg in [("A X B", "one '='"), ("A X = ", "empty"), ("A X^2 = Y", "\\^-1"), ("A = B = C", "one '='")]:
        with pytest.raises(ValueError, match=msg):
            Loop(bad)


def test_named_loops_are_instances():
    assert AXBYCZ.structure == Loop("A X B = Y C Z").model(("X", "Y", "Z")).structure
    assert AXXB.structure == Loop("A X = X B").model(("X",)).structure
    assert AXYB.structure == Loop("A X = Y B").model(("X", "Y")).structure


def _setup(spec, point, seed):
    """A loop, a split of its symbols (each measured symbol occurring once is measured, every
    other one a variable), values of all symbols."""
    rng = np.random.default_rng(seed)
    loop = Loop(spec)
    counts = {s: [n for n, _ in loop.left + loop.right].count(s) for s in loop.symbols}
    variables = [s for s in loop.symbols if counts[s] > 1 or s in "XYZ"]
    values = {s: pose(rng, point) for s in loop.symbols}
    return loop, variables, values


@pytest.mark.parametrize("point", POINTS)
@pytest.mark.parametrize("spec", SPECS)
def test_factor_jacobians_of_every_variable_match_numerical(spec, point):
    loop, variables, values = _setup(spec, point, 1)
    keys = {s: gtsam.symbol("v", j) for j, s in enumerate(variables)}
    measured = {s: values[s] for s in loop.symbols if s not in keys}
    f = loop_factor(loop, keys, measured, gtsam.noiseModel.Unit.Create(6))
    vals = gtsam.Values()
    for s, k in keys.items():
        vals.insert(k, values[s])
    assert f.unwhitenedError(vals).shape == (6,)
    _assert_pose_jacobians(f, vals, keys, variables, values)


def _assert_pose_jacobians(f, vals, keys, variables, values):
    """The factor's Jacobian blocks of the Pose3 ``variables`` against numerical derivatives."""
    J = f.linearize(vals).jacobian()[0]
    for j, s in enumerate(variables):
        def err(x, s=s):
            v = gtsam.Values(vals)
            v.update(keys[s], x)
            return f.unwhitenedError(v)
        np.testing.assert_allclose(J[:, 6 * j:6 * j + 6], numericalDerivative11(err, values[s], 1e-6), atol=1e-6)
    return J


@pytest.mark.parametrize("spec", SPECS)
def test_jacobians_of_measured_poses_and_noise_transfers(spec):
    """Jacobians w.r.t. measured poses (used for scale and propagation) match numerical ones;
    at a closed loop they are the first-order noise transfers."""
    loop, variables, values = _setup(spec, "random", 2)
    model = loop.model(variables)
    xs = [values[s] for s in variables]
    stack = measurement_stack({m: [values[m]] for m in model.measurements})
    _, J = loop_residuals(model, xs, stack, wrt=model.measurements)
    for m in model.measurements:
        def err(T, m=m):
            st = measurement_stack({k: [T if k == m else values[k]] for k in model.measurements})
            return loop_residuals(model, xs, st)[0][0]
        np.testing.assert_allclose(J[m][0], numericalDerivative11(err, values[m], 1e-6), atol=1e-6)
    # close the loop by solving for the last measured symbol's value numerically: use a
    # measured symbol of the left chain and set it so that the residual is zero
    e0 = loop_residuals(model, xs, stack)[0][0]
    if np.linalg.norm(e0) > 0:
        m = model.measurements[-1]
        T = values[m]
        for _ in range(20):          # Gauss-Newton on that pose alone
            st = measurement_stack({k: [T if k == m else values[k]] for k in model.measurements})
            e, Jm = loop_residuals(model, xs, st, wrt=(m,))
            T = T.retract(-np.linalg.solve(Jm[m][0], e[0]))
        values = {**values, m: T}
        stack = measurement_stack({k: [values[k]] for k in model.measurements})
        assert np.linalg.norm(loop_residuals(model, xs, stack)[0][0]) < 1e-10
    _, J = loop_residuals(model, xs, stack, wrt=model.measurements)
    T = noise_transfers(model, xs, stack)
    for m in model.measurements:
        np.testing.assert_allclose(T[m][0], J[m][0], atol=1e-9)


def test_propagated_covariance_of_an_inverted_measurement_is_honest():
    """B enters inverted: the first-order residual covariance matches the empirical one."""
    rng = np.random.default_rng(3)
    loop = Loop("A X B^-1 = Y C Z")
    model = loop.model(("X", "Y", "Z"))
    X, Y, Z, A, C = (pose(rng, "random") for _ in range(5))
    B = (Y.compose(C).compose(Z)).inverse().compose(A).compose(X)      # A X B^-1 = Y C Z
    cov = np.diag([4e-6, 1e-6, 2e-6, 1e-6, 3e-6, 2e-6])
    n = 4000
    Bs = gaussian_noise(np.broadcast_to(B.matrix(), (n, 4, 4)), cov, rng)
    stack = measurement_stack({"A": np.broadcast_to(A.matrix(), (n, 4, 4)), "B": Bs,
                               "C": np.broadcast_to(C.matrix(), (n, 4, 4))})
    e, _ = loop_residuals(model, (X, Y, Z), stack)
    S = residual_covariances(model, (X, Y, Z), stack, {"B": np.broadcast_to(cov, (n, 6, 6))})[0]
    emp = e.T @ e / n
    # whitened by the predicted covariance, the empirical one is I6 within sampling error
    L = np.linalg.cholesky(S)
    W = np.linalg.solve(L, np.linalg.solve(L, emp).T)
    assert np.abs(W - np.eye(6)).max() < 0.12, W


def test_factor_errors_name_what_is_wrong():
    loop = Loop("A X = Y B")
    noise = gtsam.noiseModel.Unit.Create(6)
    with pytest.raises(ValueError, match=r"no key or measured pose for \['B'\]"):
        loop_factor(loop, {"X": 1, "Y": 2}, {"A": gtsam.Pose3()}, noise)
    with pytest.raises(ValueError, match="both as variables"):
        loop_factor(loop, {"X": 1, "Y": 2, "A": 3}, {"A": gtsam.Pose3(), "B": gtsam.Pose3()}, noise)
    with pytest.raises(ValueError, match=r"\['W'\] are not symbols"):
        loop_factor(loop, {"X": 1, "Y": 2, "W": 3}, {"A": gtsam.Pose3(), "B": gtsam.Pose3()}, noise)
    with pytest.raises(ValueError, match="must appear exactly once"):
        loop_factor(Loop("A X = X A"), {"X": 1}, {"A": gtsam.Pose3()}, noise)
    with pytest.raises(TypeError, match="keys must map"):
        loop_factor(loop, [1, 2], {"A": gtsam.Pose3(), "B": gtsam.Pose3()}, noise)


def test_robust_noise_model_in_a_loop_factor():
    """A gtsam Robust model works as for any factor: a gross residual is down-weighted."""
    loop = Loop("A X = Y B")
    base = gtsam.noiseModel.Isotropic.Sigma(6, 1e-2)
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), base)
    A = gtsam.Pose3(gtsam.Rot3.Rx(1.0), np.array([1.0, 0, 0]))
    vals = gtsam.Values()
    vals.insert(1, gtsam.Pose3())
    vals.insert(2, gtsam.Pose3())
    fg = loop_factor(loop, {"X": 1, "Y": 2}, {"A": A, "B": gtsam.Pose3()}, base)
    fr = loop_factor(loop, {"X": 1, "Y": 2}, {"A": A, "B": gtsam.Pose3()}, robust)
    assert fr.error(vals) < 0.01 * fg.error(vals)
    np.testing.assert_allclose(fr.unwhitenedError(vals), fg.unwhitenedError(vals))


@pytest.mark.parametrize("spec", ["A X B = Y C Z", "A X = X B", "A X = Y B", "A X B^-1 = Y C Z"])
def test_scaled_loop_jacobians_match_numerical(spec):
    """Loop(spec, scaled='B'): B's translation times a scale variable; the factor's Jacobians
    (poses and the scale) against numerical derivatives, and the scaled residual vanishes on
    data made with the true scale."""
    rng = np.random.default_rng(4)
    loop = Loop(spec, scaled="B")
    variables = [s for s in loop.symbols if s in "XYZ"]
    values = {s: pose(rng, "random") for s in loop.symbols}
    keys = {s: gtsam.symbol("v", j) for j, s in enumerate(variables)}
    keys["scale"] = gtsam.symbol("s", 0)
    measured = {s: values[s] for s in loop.symbols if s not in variables}
    f = loop_factor(loop, keys, measured, gtsam.noiseModel.Unit.Create(6))
    vals = gtsam.Values()
    for s in variables:
        vals.insert(keys[s], values[s])
    vals.insert(keys["scale"], np.array([0.37]))
    J = _assert_pose_jacobians(f, vals, keys, variables, values)

    def err_s(x):
        v = gtsam.Values(vals)
        v.update(keys["scale"], np.array([x[0]]))
        return f.unwhitenedError(v)
    num = np.column_stack([(err_s([0.37 + h]) - err_s([0.37 - h])) / (2 * h) for h in (1e-6,)])
    np.testing.assert_allclose(J[:, -1:], num, atol=1e-6)
    with pytest.raises(ValueError, match="needs 'scale'"):
        loop_factor(loop, {k: v for k, v in keys.items() if k != "scale"}, measured, gtsam.noiseModel.Unit.Create(6))


def test_time_shift_jacobian_matches_numerical():
    """A shifted measured pose M Exp(-d v): the Jacobian of the residual w.r.t. the time shift
    d (axbycz.factors.loop, used by calibrate_streams) against a numerical derivative."""
    rng = np.random.default_rng(6)
    model = Loop("A X B = Y C Z").model(("X", "Y", "Z"))
    import dataclasses
    model = dataclasses.replace(model, shifted=("A", "C"))
    xs = [pose(rng, "random") for _ in range(3)]
    n = 4
    meas = {m: np.stack([pose(rng, "random").matrix() for _ in range(n)]) for m in "ABC"}
    stack = measurement_stack(meas).with_velocities({"A": rng.normal(size=(n, 6)), "C": rng.normal(size=(n, 6))})
    sh = {"A": 0.013, "C": -0.02}
    _, J = loop_residuals(model, xs, stack, wrt=("dt_A", "dt_C"), shifts=sh)
    for m in "AC":
        h = 1e-6
        up = loop_residuals(model, xs, stack, shifts={**sh, m: sh[m] + h})[0]
        dn = loop_residuals(model, xs, stack, shifts={**sh, m: sh[m] - h})[0]
        np.testing.assert_allclose(J[f"dt_{m}"][..., 0], (up - dn) / (2 * h), atol=1e-6)


def _reference_model(spec, scaled_kind="measured"):
    """The loop's model with X, Y, Z (or every repeated symbol) variable, a measured pose (or
    the last variable) scaled and up to two measured ones shifted, where the loop has them."""
    import dataclasses
    loop, variables, _ = _setup(spec, "random", 0)
    model = loop.model(tuple(variables))
    measured = list(model.measurements)
    if scaled_kind == "none":                # no scale, no shift: the plain path where no variable is inverted
        return model
    if scaled_kind == "variable":            # the last variable scaled, the first one shifted
        scaled = model.unknowns[-1]
        shifted = tuple(m for m in measured[:1]) + tuple(u for u in model.unknowns[:1] if u != scaled)
    else:
        scaled = measured[-1] if measured else None
        shifted = tuple(m for m in measured if m != scaled)[:2]
    return dataclasses.replace(model, scaled=scaled, shifted=shifted)


@pytest.mark.parametrize("scaled_kind", ["none", "measured", "variable"])
@pytest.mark.parametrize("point", POINTS)
@pytest.mark.parametrize("spec", SPECS)
def test_one_measurement_chain_equals_the_vectorized_evaluator(spec, point, scaled_kind):
    """The per-frame factor's evaluator (GTSAM compose / inverse / between / Logmap Jacobians,
    axbycz.factors.chain) against the vectorized reference loop_residuals: residual and every
    Jacobian (poses, scale and time shifts of measured or variable poses) to 1e-9, inverses
    included, and the plain path (no scale or shift, no variable inverted: AXB=YCZ, AX=XB, A X =
    Y P); the H-is-None path gives the same residual."""
    from axbycz.factors.loop import parameter_names
    from axbycz.factors.per_frame import measurement_chain
    rng = np.random.default_rng(11)
    model = _reference_model(spec, scaled_kind)
    xs = [pose(rng, point) for _ in model.unknowns]
    meas = {m: pose(rng, point) for m in model.measurements}
    vel = {m: rng.normal(size=6) for m in model.shifted}
    scale = 0.8 if model.scaled else None
    shifts = {m: 0.01 * (j + 1) for j, m in enumerate(model.shifted)}
    stack = measurement_stack({m: T.matrix()[None] for m, T in meas.items()})
    if vel:
        stack = stack.with_velocities({m: v[None] for m, v in vel.items()})
    names = parameter_names(model)
    e_ref, J_ref = loop_residuals(model, xs, stack, wrt=names, scale=scale, shifts=shifts)
    chain = measurement_chain(model, meas, vel)
    e, J = chain.residual(xs, scale, shifts, jacobians=True)
    # within 0.045 rad of pi GTSAM's Logmap takes a first-order branch, off by up to ~1e-7
    # (tests/test_lie.py); the reference is the exact logarithm there
    tol = 1e-6 if np.linalg.norm(e_ref[0, :3]) > np.pi - 0.045 else 1e-9
    np.testing.assert_allclose(e, e_ref[0], atol=tol)
    assert len(J) == len(names)
    for name, Jj in zip(names, J):
        np.testing.assert_allclose(Jj, J_ref[name][0], atol=tol, err_msg=name)
    e0, none = chain.residual(xs, scale, shifts)
    assert none is None
    np.testing.assert_allclose(e0, e, atol=1e-14)


def test_loop_factor_honours_time_shifts():
    """loop_factor of a LoopModel with shifted poses: keys for the shifts (dt_A, dt_C), their
    Jacobians against numerical derivatives, the velocities required by name, and the factor
    serialized and rebuilt identically."""
    import dataclasses
    import pickle

    from axbycz.factors import build, describe
    rng = np.random.default_rng(3)
    model = dataclasses.replace(Loop("A X B = Y C Z").model(("X", "Y", "Z")), shifted=("A", "C"))
    xs = [pose(rng, "random") for _ in range(3)]
    meas = {m: pose(rng, "random") for m in "ABC"}
    vel = {m: rng.normal(size=6) for m in "AC"}
    keys = [gtsam.symbol("x", j) for j in range(3)] + [gtsam.symbol("d", 0), gtsam.symbol("d", 1)]
    unit = gtsam.noiseModel.Unit.Create(6)
    with pytest.raises(ValueError, match="expected 5 keys"):
        loop_factor(model, keys[:3], meas, unit, vel)
    with pytest.raises(ValueError, match=r"shifted poses \['C'\] need their body velocities"):
        loop_factor(model, keys, meas, unit, {"A": vel["A"]})
    f = loop_factor(model, keys, meas, unit, vel)
    vals = gtsam.Values()
    for k, x in zip(keys, xs):
        vals.insert(k, x)
    vals.insert(keys[3], np.array([0.02]))
    vals.insert(keys[4], np.array([-0.01]))
    shifted = {"A": meas["A"].compose(gtsam.Pose3.Expmap(-0.02 * vel["A"])),
               "C": meas["C"].compose(gtsam.Pose3.Expmap(0.01 * vel["C"]))}
    plain = loop_factor(Loop("A X B = Y C Z"), {"X": keys[0], "Y": keys[1], "Z": keys[2]},
                        {**meas, **shifted}, unit)
    np.testing.assert_allclose(f.unwhitenedError(vals), plain.unwhitenedError(vals), atol=1e-12)
    J = f.linearize(vals).jacobian()[0]
    for j, k in ((18, keys[3]), (19, keys[4])):
        def err(x, k=k):
            v = gtsam.Values(vals)
            v.update(k, np.array([x[0]]))
            return f.unwhitenedError(v)
        d0 = vals.atVector(k)[0]
        num = (err([d0 + 1e-6]) - err([d0 - 1e-6])) / 2e-6
        np.testing.assert_allclose(J[:, j], num, atol=1e-6)
    g = pickle.loads(pickle.dumps(build(describe(f))))
    np.testing.assert_allclose(g.linearize(vals).jacobian()[0], J, atol=1e-14)
    from axbycz.factors import batch_loop_factor, whitened_batch_factor
    stack = measurement_stack({m: T.matrix()[None] for m, T in meas.items()})     # no velocities
    for make in (lambda: batch_loop_factor(model, keys, stack, unit),
                 lambda: whitened_batch_factor(model, keys, stack, np.eye(6)[None])):
        with pytest.raises(ValueError, match=r"shifted poses \['A', 'C'\] need their body velocities"):
            make()
    fb = batch_loop_factor(model, keys, stack.with_velocities({m: v[None] for m, v in vel.items()}), unit)
    np.testing.assert_allclose(fb.linearize(vals).jacobian()[0], J, atol=1e-9)


@pytest.mark.parametrize("spec", ["A X = Y P", "A X = Y P^-1", "X^-1 A X = B"])
def test_a_scale_on_a_variable_pose_matches_numerical(spec):
    """Loop(spec, scaled=<a variable>) (a monocular camera's poses as variables of a VO graph):
    loop_factor's Jacobians of the poses and the scale against numerical derivatives, and the
    vectorized evaluator (the batch factor) agrees with it."""
    from axbycz.factors import batch_loop_factor
    rng = np.random.default_rng(8)
    var = "P" if "P" in spec else "X"
    loop = Loop(spec, scaled=var)
    variables = [s for s in loop.symbols if s in "XYP"]
    values = {s: pose(rng, "random") for s in loop.symbols}
    keys = {s: gtsam.symbol("v", j) for j, s in enumerate(variables)}
    keys["scale"] = gtsam.symbol("s", 0)
    measured = {s: values[s] for s in loop.symbols if s not in variables}
    unit = gtsam.noiseModel.Unit.Create(6)
    f = loop_factor(loop, keys, measured, unit)
    vals = gtsam.Values()
    for s in variables:
        vals.insert(keys[s], values[s])
    vals.insert(keys["scale"], np.array([1.7]))
    J = _assert_pose_jacobians(f, vals, keys, variables, values)
    h = 1e-6
    up, dn = gtsam.Values(vals), gtsam.Values(vals)
    up.update(keys["scale"], np.array([1.7 + h]))
    dn.update(keys["scale"], np.array([1.7 - h]))
    np.testing.assert_allclose(J[:, -1], (f.unwhitenedError(up) - f.unwhitenedError(dn)) / (2 * h), atol=1e-6)
    model = loop.model(tuple(variables))
    stack = measurement_stack({m: T.matrix()[None] for m, T in measured.items()})
    fb = batch_loop_factor(model, [keys[s] for s in variables] + [keys["scale"]], stack, unit)
    np.testing.assert_allclose(fb.linearize(vals).jacobian()[0], J, atol=1e-9)


@pytest.mark.parametrize("spec", ["A X = Y P", "A X = Y P^-1"])
def test_a_time_shift_on_a_variable_pose_matches_numerical(spec):
    """A variable pose read at an adjustable time (P Exp(-d v), v given: a VO camera pose whose
    clock is off): loop_factor's error is the loop at the shifted pose, its Jacobians of the
    poses and the shift match numerical derivatives, and the batch factor agrees."""
    import dataclasses

    from axbycz.factors import batch_loop_factor
    rng = np.random.default_rng(9)
    model = dataclasses.replace(Loop(spec).model(("X", "Y", "P")), shifted=("P",))
    values = {s: pose(rng, "random") for s in "AXYP"}
    v = rng.normal(size=6)
    keys = {"X": gtsam.symbol("v", 0), "Y": gtsam.symbol("v", 1), "P": gtsam.symbol("v", 2), "dt_P": gtsam.symbol("d", 0)}
    unit = gtsam.noiseModel.Unit.Create(6)
    f = loop_factor(model, keys, {"A": values["A"]}, unit, {"P": v})
    vals = gtsam.Values()
    for s in "XYP":
        vals.insert(keys[s], values[s])
    vals.insert(keys["dt_P"], np.array([0.03]))
    plain = loop_factor(Loop(spec), {"X": keys["X"], "Y": keys["Y"], "P": keys["P"]}, {"A": values["A"]}, unit)
    at_shift = gtsam.Values(vals)
    at_shift.update(keys["P"], values["P"].compose(gtsam.Pose3.Expmap(-0.03 * v)))
    np.testing.assert_allclose(f.unwhitenedError(vals), plain.unwhitenedError(at_shift), atol=1e-12)
    J = _assert_pose_jacobians(f, vals, keys, ["X", "Y", "P"], values)
    h = 1e-6
    up, dn = gtsam.Values(vals), gtsam.Values(vals)
    up.update(keys["dt_P"], np.array([0.03 + h]))
    dn.update(keys["dt_P"], np.array([0.03 - h]))
    np.testing.assert_allclose(J[:, -1], (f.unwhitenedError(up) - f.unwhitenedError(dn)) / (2 * h), atol=1e-6)
    stack = measurement_stack({"A": values["A"].matrix()[None]}).with_velocities({"P": v[None]})
    fb = batch_loop_factor(model, [keys[k] for k in ("X", "Y", "P", "dt_P")], stack, unit)
    np.testing.assert_allclose(fb.linearize(vals).jacobian()[0], J, atol=1e-9)


def test_noise_propagation_per_frame_with_a_variable_per_frame():
    """Per-frame factors with a variable per frame ("A X = Y B P", P_i a camera pose of frame i,
    scaled, after the measured B in its chain so that B's noise reaches the residual through
    P_i): propagated_noise_models with a value of P per measurement equals the
    single-measurement propagation frame by frame at the metric pose [R_P, s t_P]."""
    from axbycz.factors import propagated_noise_models, residual_covariance
    rng = np.random.default_rng(12)
    n = 5
    model = Loop("A X = Y B P", scaled="P").model(("X", "Y", "P"))
    X, Y = pose(rng, "random"), pose(rng, "random")
    P = [pose(rng, "random") for _ in range(n)]
    meas = {m: [pose(rng, "random") for _ in range(n)] for m in "AB"}
    covs = {m: np.diag(rng.uniform(1e-6, 1e-4, size=6)) for m in "AB"}
    stack = measurement_stack({m: np.stack([a.matrix() for a in v]) for m, v in meas.items()})
    models = propagated_noise_models(model, {"X": X, "Y": Y, "P": P}, stack, covs, scale=0.6)
    plain = Loop("A X = Y B P").model(("X", "Y", "P"))
    for i in range(n):
        metric = gtsam.Pose3(P[i].rotation(), 0.6 * P[i].translation())    # the pose the loop sees
        S = residual_covariance(plain, (X, Y, metric), {m: meas[m][i] for m in "AB"}, covs)
        np.testing.assert_allclose(models[i].covariance(), S, rtol=1e-10, atol=1e-18)
    assert not np.allclose(models[0].covariance(), models[1].covariance(), rtol=1e-3)   # P_i matters
    with pytest.raises(ValueError, match="must be a gtsam.Pose3 or 5 of them"):
        propagated_noise_models(model, {"X": X, "Y": Y, "P": P[:3]}, stack, covs, scale=0.6)
