"""axbycz: simultaneous hand-eye (X), robot-robot (Y) and tool-flange (Z) calibration.

Solves ``A_i X B_i = Y C_i Z`` (and the special cases AX=XB, AX=YB) as a maximum-likelihood
estimate on a GTSAM factor graph.  Frames: A_i = base1->flange1, X = flange1->sensor,
B_i = sensor->tool, Y = base1->base2, C_i = base2->flange2, Z = flange2->tool; metres and
radians.  Covariances: 6x6 in GTSAM's Pose3 tangent at the estimate (right perturbation
``T Exp(xi)``, ``xi = [rot; trans]``).
"""
import os as _os

# Installed, the subpackages sit inside this folder (pyproject's package-dir mapping).  In a
# source checkout imported directly (``python -m pytest`` from the repository root puts the
# root first on sys.path, so this folder shadows the installed package), they are the
# root's factors/, kinematics/ and sim/: let the package find them there.
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(__path__[0], "factors")) and \
        _os.path.isfile(_os.path.join(_root, "factors", "__init__.py")) and \
        _os.path.isfile(_os.path.join(_root, "pyproject.toml")):
    __path__.append(_root)

from axbycz.calibration import CalibrationParams, calibrate, calibrate_axby, calibrate_axxb, calibrate_axyb
from axbycz.errors import DataFormatError, DegenerateDataError, ImplausibleDataError
from axbycz.calibration import hand_eye, robot_world
from axbycz.vision.image_calibration import ImageCalibrationResult, calibrate_from_observations
from axbycz.io.pose_files import load_dataset
from axbycz.io.result_files import load_result
from axbycz.io.samples import sample_path
from axbycz.engine.mistakes import PlausibilityLimits
from axbycz.joints import calibrate_joints
from axbycz.streams.stream_calibration import calibrate_streams
from axbycz.verification import Verification, verify
from axbycz.result import COVARIANCE_CONVENTION, CalibrationResult, NoiseSummary, Residuals

__version__ = "0.1.0"

__all__ = [
    "calibrate", "calibrate_axxb", "calibrate_axyb", "calibrate_axby", "calibrate_joints", "calibrate_streams",
    "hand_eye", "robot_world", "calibrate_from_observations", "ImageCalibrationResult", "load_dataset", "load_result", "sample_path", "DataFormatError", "CalibrationResult", "Residuals", "NoiseSummary", "COVARIANCE_CONVENTION",
    "DegenerateDataError", "ImplausibleDataError", "CalibrationParams", "PlausibilityLimits", "verify",
    "Verification", "__version__",
]
