"""The API reference (docs/api.md) is what the code's signatures and docstrings say."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_api_reference_is_current():
    tool = os.path.join(ROOT, "docs", "api_reference.py")
    r = subprocess.run([sys.executable, tool, "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr + " (run: python docs/api_reference.py)"
    with open(os.path.join(ROOT, "docs", "api.md")) as f:
        text = f.read()
    assert "(no docstring)" not in text
    for name in ("axbycz.calibrate(", "axbycz.hand_eye(", "axbycz.online.online_calibration.OnlineCalibration", "axbycz.load_dataset("):
        assert name in text, name
