"""The real stamped captures in ../shared/realdata (a user's data: no false refusal, no crash,
warnings worth reading).  Skipped where the shared folder is not beside the checkout."""
import json
from pathlib import Path

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.streams.pose_streams import read_stream

REAL = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "eth"
PRIME = REAL / "prime_sense_1"
VICON = PRIME / "2017-04-09-18-13-10_vicon_prime_sense.csv"
CAMERA = PRIME / "2017-04-09-18-13-10_W_camera_rgb_image_raw.csv"

pytestmark = pytest.mark.skipif(not VICON.exists(), reason="../shared/realdata is not beside the checkout")


def test_eth_files_read_as_they_are():
    """Headerless ETH CSVs: read in their documented order; the 5 duplicate stamps of the
    motion-capture log dropped with a note naming their lines."""
    a, b = read_stream(str(VICON)), read_stream(str(CAMERA))
    rows = lambda p: sum(1 for line in p.read_text().splitlines() if line.strip())
    assert len(a.stamps) == rows(VICON) - 5 and len(b.stamps) == rows(CAMERA)
    assert any("5 duplicate time stamp(s) dropped" in n for n in a.notes)
    assert all("no header" in s.notes[0] for s in (a, b))


@pytest.mark.slow
def test_prime_sense_calibrates_from_the_bare_cli(tmp_path, capsys):
    """The camera file is T_W_E (the camera in the target frame): with --invert B it is the
    target in the sensor frame; the default call calibrates, finds the clocks' offset (10-20 ms
    on these logs, NOTES.md fact 4), puts the camera within 20 cm of the marker body, and has
    nothing to warn about beyond what changes the answer."""
    out = tmp_path / "r.json"
    rc = main(["calibrate", "--stream", f"A={VICON}", "--stream", f"B={CAMERA}", "--invert", "B",
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    r = json.loads(out.read_text())
    assert -0.025 < r["time_offset_s"]["A"]["value"] < -0.010
    assert np.linalg.norm(r["X"]["translation_m"]) < 0.2
    assert not [w for w in r["warnings"] if "sandwich" in w and "1.5" not in w]
    assert any("duplicate time stamp" in n for n in r["notes"])


@pytest.mark.slow
def test_prime_sense_without_the_inversion_names_b(tmp_path, capsys):
    """The camera poses as given (inverted): refused (exit 5) naming B, not the arm, and no
    output written."""
    out = tmp_path / "r.json"
    rc = main(["calibrate", "--stream", f"A={VICON}", "--stream", f"B={CAMERA}", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 5 and "B looks inverted" in err and "--invert B" in err, err
    assert not out.exists()


TANGO = REAL / "tango_triplet_easy"


@pytest.mark.slow
def test_tango_devices_with_their_own_clocks_calibrate_from_the_bare_cli(tmp_path, capsys):
    """Three Tango devices on one rig, each recording its own trajectory on its own clock (the
    stamps of any two do not overlap: the clocks differ by minutes): each pair calibrates from
    the bare call (B inverted: a device's pose in its world is the world in the device frame
    inverted), the clocks aligned by their angular speeds with a note; the three offsets close
    (A->B plus B->C equals A->C to 5 ms, with no truth needed), and the two worlds, both
    gravity-aligned, differ by a rotation about the vertical only."""
    files = {p.name.split("_")[0]: p for p in sorted(TANGO.glob("*.csv"))}
    offsets = {}
    for a, b in (("CALIGULA", "MARS"), ("MARS", "NERO"), ("CALIGULA", "NERO")):
        out = tmp_path / f"{a}-{b}.json"
        rc = main(["calibrate", "--stream", f"A={files[a]}", "--stream", f"B={files[b]}", "--invert", "B",
                   "--quiet", "--out", str(out)])
        assert rc == 0, capsys.readouterr().err
        r = json.loads(out.read_text())
        offsets[a, b] = r["time_offset_s"]["A"]["value"]
        assert any("angular speeds over every shift" in n for n in r["notes"]), r["notes"]
        q = np.asarray(r["Y"]["quaternion_xyzw"])
        axis = q[:3] / np.linalg.norm(q[:3])
        assert abs(abs(axis[2]) - 1) < 0.01, axis
    closure = offsets["CALIGULA", "MARS"] + offsets["MARS", "NERO"] - offsets["CALIGULA", "NERO"]
    assert abs(closure) < 5e-3, offsets
