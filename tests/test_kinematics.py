"""Arms over Pinocchio: PUMA 560 DH, FK/Jacobian conventions, encoder-noise propagation."""
import gtsam
import numpy as np
import pytest

from axbycz.kinematics import PUMA560_DH, Arm, encoder_covariance, flange_poses_and_covariances


def dh_product(q):
    """An independent standard-DH product (written out, not Pinocchio)."""
    T = np.eye(4)
    for i, th in enumerate(q):
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(PUMA560_DH["alpha"][i]), np.sin(PUMA560_DH["alpha"][i])
        a, d = PUMA560_DH["a"][i], PUMA560_DH["d"][i]
        Rz = np.array([[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        Tz = np.eye(4); Tz[2, 3] = d
        Tx = np.eye(4); Tx[0, 3] = a
        Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1]])
        T = T @ Rz @ Tz @ Tx @ Rx
    return T


def test_puma560_is_exactly_the_dh_product(rng):
    arm = Arm.puma560()
    assert arm.dof == 6
    np.testing.assert_allclose(np.degrees(arm.limits),
                               [[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100], [-266, 266]])
    q = arm.random_configurations(50, rng)
    T = arm.fk(q)
    assert T.shape == (50, 4, 4)
    for qi, Ti in zip(q, T):
        np.testing.assert_allclose(Ti, dh_product(qi), atol=1e-12)
    # at q = 0 the flange is at x = a2 + a3 along, the DH offsets d2 + ... (book value)
    np.testing.assert_allclose(arm.fk(np.zeros(6))[:3, 3], [0.4521, -0.15005, 0.4318], atol=1e-12)


@pytest.mark.parametrize("name", [n for n in Arm.available()])
def test_body_jacobian_convention(name, rng):
    """fk(q + dq) ~ fk(q) Exp(J dq), J rows (rotation, translation)."""
    arm = Arm.by_name(name)
    assert arm.limits.shape == (arm.dof, 2)
    q = arm.random_configurations(3, rng, margin=0.1)
    for qi in q:
        T, J = arm.fk_and_jacobian(qi)
        np.testing.assert_allclose(T, arm.fk(qi))
        assert J.shape == (6, arm.dof)
        h = 1e-6
        num = np.empty_like(J)
        for j in range(arm.dof):
            dq = np.zeros(arm.dof)
            dq[j] = h
            Tp, Tm = gtsam.Pose3(arm.fk(qi + dq)), gtsam.Pose3(arm.fk(qi - dq))
            num[:, j] = (gtsam.Pose3.Logmap(gtsam.Pose3(T).between(Tp))
                         - gtsam.Pose3.Logmap(gtsam.Pose3(T).between(Tm))) / (2 * h)
        np.testing.assert_allclose(J, num, atol=1e-7)
    assert arm.jacobian(q).shape == (3, 6, arm.dof)


@pytest.mark.parametrize("name", ["puma560", "ur5", "panda"])
def test_placement_jacobian_against_numerical_derivatives(name, rng):
    """fk with joint j's placement M_j Exp(xi) ~ fk(q) Exp(K xi), xi = [rot; trans] (GTSAM's
    tangent), at q = 0 and at random configurations; central differences of the perturbed model."""
    import pinocchio as pin

    arm = Arm.by_name(name)
    for q in (np.zeros(arm.dof), *arm.random_configurations(2, rng, margin=0.1)):
        K = arm.placement_jacobian(q)
        assert K.shape == (6, 6 * arm.dof)
        F = gtsam.Pose3(arm.fk(q))
        num = np.empty_like(K)
        h = 1e-6
        for j in range(1, arm.model.njoints):
            for a in range(6):
                out = []
                for sign in (1, -1):
                    xi = np.zeros(6)
                    xi[a] = sign * h
                    model = pin.Model(arm.model)
                    model.jointPlacements[j] = model.jointPlacements[j] * pin.SE3(gtsam.Pose3.Expmap(xi).matrix())
                    data = model.createData()
                    pin.framesForwardKinematics(model, data, q)
                    out.append(gtsam.Pose3.Logmap(F.between(gtsam.Pose3(data.oMf[arm.frame_id].homogeneous))))
                num[:, 6 * (j - 1) + a] = (out[0] - out[1]) / (2 * h)
        np.testing.assert_allclose(K, num, atol=1e-8)
    assert arm.placement_jacobian(arm.random_configurations(3, rng)).shape == (3, 6, 6 * arm.dof)


def test_available_names_and_reduction():
    names = Arm.available()
    assert {"ur5", "panda", "puma560"} <= set(names)
    panda = Arm.from_robot_data("panda")
    assert panda.dof == 7 and panda.frame == "panda_link8"     # fingers locked: they do not move the flange


def test_propagated_covariance_matches_monte_carlo(rng):
    """J Sigma_q J^T against the sample covariance of Log(fk(q)^-1 fk(q + dq)):
    Pinocchio's (linear, angular) order against GTSAM's (angular, linear) is the trap."""
    for name in ("ur5", "puma560"):
        arm = Arm.by_name(name)
        q = arm.random_configurations(1, rng, margin=0.2)
        S = encoder_covariance(np.linspace(1e-4, 6e-4, arm.dof), arm.dof)
        T, J, cov = flange_poses_and_covariances(arm, q, S)
        dq = rng.multivariate_normal(np.zeros(arm.dof), S, size=20000)
        P0 = gtsam.Pose3(T[0])
        xi = np.stack([gtsam.Pose3.Logmap(P0.between(gtsam.Pose3(Ti))) for Ti in arm.fk(q[0] + dq)])
        sample = np.cov(xi.T)
        scale = np.sqrt(np.outer(np.diag(cov[0]), np.diag(cov[0])))
        assert np.max(np.abs(sample - cov[0]) / scale) < 0.05, name


def test_from_urdf_and_errors(tmp_path, rng):
    urdf = tmp_path / "two_link.urdf"
    urdf.write_text("""<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/><link name="l1"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>""")
    arm = Arm.from_urdf(str(urdf))
    assert arm.frame == "tip" and arm.dof == 2
    np.testing.assert_allclose(arm.limits, [[-1, 1], [-2, 2]])
    np.testing.assert_allclose(arm.fk([0.0, 0.0])[:3, 3], [0.5, 0, 0.1])
    assert Arm.by_name(f"{urdf}:l1").frame == "l1"
    with pytest.raises(ValueError, match="no frame 'nope'"):
        Arm.from_urdf(str(urdf), "nope")
    with pytest.raises(FileNotFoundError):
        Arm.from_urdf(str(tmp_path / "missing.urdf"))
    with pytest.raises(ValueError, match="unknown robot"):
        Arm.from_robot_data("r2d2")
    with pytest.raises(ValueError, match="expected 2 joint values"):
        arm.fk([0.0, 0.0, 0.0])
    q = arm.random_configurations(100, rng)
    assert arm.within_limits(q).all()
