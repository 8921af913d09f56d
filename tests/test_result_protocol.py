"""One result protocol: the batch, image and online results share estimates by name, X/Y/Z,
covariance(name), sigmas_deg_mm(name) (axbycz.result.PoseEstimates), and the two with a joint
covariance its parameters, index(name) and joint_covariance() (JointCovariance)."""
import numpy as np
import pytest

import axbycz
from axbycz.online.online_calibration import OnlineCalibration
from axbycz.result import JointCovariance, PoseEstimates
from axbycz.sim.noise import gaussian_noise, isotropic_covariance
from axbycz.sim.synthetic import random_axyb_problem
from axbycz.vision.image_result import ImageCalibrationResult


def _data(n=40):
    rng = np.random.default_rng(4)
    p = random_axyb_problem(n, rng)
    c = isotropic_covariance(np.radians(0.05), 2e-4)
    return {m: gaussian_noise(p.measurements[m], c, rng) for m in ("A", "B")}, c


def _same_sigmas(r, name):
    rot, trans = r.sigmas_deg_mm(name)
    s = np.sqrt(np.diag(r.covariance(name)))
    np.testing.assert_allclose(rot, np.degrees(s[:3]))
    np.testing.assert_allclose(trans, 1e3 * s[3:])


def test_batch_and_online_results_answer_alike():
    m, c = _data()
    batch = axbycz.calibrate_axyb(m["A"], m["B"], cov_A=c, cov_B=c)
    online = OnlineCalibration("AX=YB", cov_A=c, cov_B=c, chunk=10)
    online.add(m["A"], m["B"])
    online.flush()
    for r in (batch, online):
        assert isinstance(r, PoseEstimates)
        assert r.Z is None and r.X.equals(r.estimates["X"], 1e-12)
        assert r.covariance("X").shape == (6, 6)
        _same_sigmas(r, "Y")
    assert isinstance(batch, JointCovariance)
    assert batch.parameters == ("X", "Y") and batch.index("Y") == slice(6, 12)
    np.testing.assert_allclose(batch.joint_covariance()[6:, 6:], batch.covariance("Y"))
    np.testing.assert_allclose(online.covariance("X"), batch.covariance("X"), rtol=0.05, atol=1e-12)
    with pytest.raises(KeyError):
        batch.index("Z")


def test_an_image_result_indexes_its_camera_after_the_poses():
    joint = np.diag(np.arange(1.0, 22.0))
    r = ImageCalibrationResult(problem="AX=YB", unknowns=("X", "Y"), estimates={}, camera=None, intrinsics="estimate",
                               joint_cov=joint, pixel_sigma=0.3, arm_covariances={}, image_rms={}, rms=0.3,
                               outlier_images=[], outlier_corners={}, images=[], pose_result=None)
    assert isinstance(r, JointCovariance)
    assert r.parameters == ("X", "Y", "camera") and r.index("camera") == slice(12, 21)
    np.testing.assert_allclose(np.diag(r.covariance("camera")), np.arange(13.0, 22.0))
    _same_sigmas(r, "X")
    assert set(r.camera_sigmas()) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
