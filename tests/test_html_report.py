"""The HTML report (axbycz.report.html_report) as a person sees it: opened in headless Chromium
(Debian's ``chromium``, installed by ``make test`` where it can be), drawn without a script
error or console message, its figures not blank, its 3D view turning; and as data: self-contained,
saying what the result says, never written by a failed run."""
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from axbycz.cli import main
from axbycz.cli.main import demo_files
from axbycz.io.pose_files import load_dataset
from axbycz.report.html_report import html_report, scene_of

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_browser = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (make test installs Debian's "
                                   "chromium where apt-get can): the page is not opened in a browser")
WINDOW = (900, 2400)


def _png_pixels(path: str) -> np.ndarray:
    """(height, width, 3) uint8 of a screenshot (OpenCV's reader: the [all] extra)."""
    cv2 = pytest.importorskip("cv2", reason="opencv-python-headless (the [all] extra) reads the screenshot")
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    assert img is not None, f"{path}: not an image"
    return img


def _chromium(url: str, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           f"--window-size={WINDOW[0]},{WINDOW[1]}", "--enable-logging=stderr", "--v=0", *flags, url],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def two_arm_page(tmp_path_factory):
    """The bundled two-arm sample calibrated with --report: (page path, result data)."""
    d = tmp_path_factory.mktemp("page")
    data, _ = demo_files("default")
    assert main(["calibrate", data, "--quiet", "--out", str(d / "r.json"), "--report", str(d / "r.html")]) == 0
    return str(d / "r.html"), json.load(open(d / "r.json"))


def test_page_is_self_contained_and_says_what_the_result_says(two_arm_page):
    path, data = two_arm_page
    text = open(path, encoding="utf-8").read()
    assert not re.search(r"""(src|href)\s*=\s*['"]?(https?:|//)""", text), "the page fetches something"
    assert "http://" not in text and "https://" not in text
    assert "Data OK" in text and "flange1 &rarr; sensor" in text
    for k in ("X", "Y", "Z"):
        assert f"{data['verdict']['unknowns'][k]['trans_mm']:.3g} mm" in text
    assert text.count("<circle") >= len(data["residuals"])          # a mark per record


def test_scene_places_every_record_in_arm_1s_base():
    data_file, _ = demo_files("default")
    ds = load_dataset(data_file)
    r = json.loads(json.dumps({k: {"matrix": np.eye(4).tolist(), "parent": p, "child": c}
                               for k, (p, c) in {"X": ("flange1", "sensor"), "Y": ("base1", "base2"),
                                                 "Z": ("flange2", "tool")}.items()}))
    scene = scene_of(r, ds.poses)
    assert set(scene["points"]) == {"flange", "sensor", "seen", "flange2", "tool"}
    assert set(scene["records"]) == {"flange1", "sensor", "flange2", "tool"}
    assert np.allclose(scene["records"]["flange1"][9], ds.poses["A"][9], atol=1e-9)
    assert np.allclose(scene["points"]["flange"], ds.poses["A"][:, :3, 3])
    assert np.allclose(scene["points"]["tool"], ds.poses["C"][:, :3, 3])      # Y = Z = I
    assert "base1" in scene["frames"] and "base2" in scene["frames"]


def test_outliers_are_marked_red():
    data = {"problem": "AXB=Y", "residuals": [{"index": i, "rotation_deg": 0.1, "translation_mm": 1.0,
                                               "whitened": 9.0 if i == 3 else 2.0, "outlier": i == 3,
                                               "used": i != 3} for i in range(10)],
            "noise": {"outlier_threshold": 5.0}, "verdict": {"unknowns": {}, "data_ok": False,
                                                             "first_warning": "1 outlier"}}
    text = html_report(data)
    assert text.count("stroke='#d62728'>") == 1 and "fill='none' stroke='#d62728'" in text
    assert "Check: 1 outlier" in text


def test_a_failed_run_writes_no_page(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("A_x,A_y\n1,2\n")
    page = tmp_path / "r.html"
    page.write_text("earlier")
    assert main(["calibrate", str(bad), "--quiet", "--report", str(page)]) != 0
    assert page.read_text() == "earlier"
    assert main(["calibrate", str(bad), "--quiet", "--report", str(tmp_path / "r.png")]) == 2


def test_report_command_checks_the_data_file(tmp_path, capsys):
    data, _ = demo_files("eye_in_hand")
    assert main(["hand-eye", data, "--quiet", "--out", str(tmp_path / "h.json")]) == 0
    assert main(["report", str(tmp_path / "h.json"), "--data", data, "--out", str(tmp_path / "h.html")]) == 0
    assert "sensor (30)" not in open(tmp_path / "h.html").read()      # (the legend is drawn by the script)
    other, _ = demo_files("default")
    assert main(["report", str(tmp_path / "h.json"), "--data", other, "--out", str(tmp_path / "x.html")]) == 2
    assert "not the file" in capsys.readouterr().err and not os.path.exists(tmp_path / "x.html")


@needs_browser
def test_page_in_a_browser(two_arm_page, tmp_path):
    path, _ = two_arm_page
    url = "file://" + os.path.abspath(path)
    dom = _chromium(url, "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body[^>]*>", dom.stdout).group(0)
    assert 'data-ready="1"' in body, "the page's script did not finish"
    assert "data-errors" not in body, body
    assert "CONSOLE" not in dom.stderr, [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln]
    boxes = {m.group(1): json.loads(m.group(2).replace("&quot;", '"'))
             for m in re.finditer(r"id=\"([\w-]+)\"[^>]*data-box=\"([^\"]+)\"", dom.stdout)}
    assert {"view3d", "residual-chart", "uncertainty-bars"} <= set(boxes), boxes
    shots = {}
    for yaw in (0.7, 2.2):
        png = str(tmp_path / f"shot{yaw}.png")
        r = _chromium(f"{url}#yaw={yaw}", f"--screenshot={png}")
        assert r.returncode == 0 and os.path.exists(png), r.stderr[-2000:]
        shots[yaw] = _png_pixels(png)
    img = shots[0.7]
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    for name, (x, y, w, h) in boxes.items():
        x, y, w, h = (int(round(v)) for v in (x, y, w, h))
        region = img[y + 2:y + h - 2, x + 2:x + w - 2, :3].astype(int)
        inked = np.mean(np.any(region < 200, axis=2))
        assert 0.003 < inked < 0.6, f"{name}: {inked:.4f} of its pixels drawn"
    x, y, w, h = (int(round(v)) for v in boxes["view3d"])
    turned = np.mean(np.any(shots[0.7][y:y + h, x:x + w] != shots[2.2][y:y + h, x:x + w], axis=2))
    assert turned > 0.002, "the 3D view does not turn"
    elsewhere = shots[0.7][:y] == shots[2.2][:y]
    assert elsewhere.all(), "only the 3D view changes with its angle"
    png = str(tmp_path / "record.png")
    assert _chromium(f"{url}#yaw=0.7&record=9", f"--screenshot={png}").returncode == 0
    other = _png_pixels(png)
    moved = np.mean(np.any(other[y:y + h, x:x + w] != shots[0.7][y:y + h, x:x + w], axis=2))
    assert moved > 0.0005 and (other[:y] == shots[0.7][:y]).all(), "the record slider moves the drawn frames"


def test_the_page_of_a_command_says_its_fixes_as_flags(tmp_path):
    """A warning's fix on a page written by the command line is its flag, not a keyword."""
    data, _ = demo_files("default")
    page = tmp_path / "p.html"
    assert main(["calibrate", data, "--quiet", "--noise", "low", "--report", str(page)]) == 0
    text = page.read_text()
    assert "Check:" in text and "--" in text.split("Check:")[1].split("</p>")[0]
    assert "cov_A=" not in text and "noise='estimate'" not in text


def test_the_target_as_seen_in_each_loop():
    """Review: the 'seen' points are the target as each loop has it: A X B (B the target in the
    sensor), Y B (a fixed sensor), A X B^-1 (AX=YB: B the sensor in the target)."""
    import gtsam
    rng = np.random.default_rng(4)
    X, Y = (gtsam.Pose3.Expmap(rng.normal(size=6)).matrix() for _ in range(2))
    A = np.array([gtsam.Pose3.Expmap(rng.normal(size=6)).matrix() for _ in range(5)])
    for problem, child, B in (("AXB=Y", "sensor", np.linalg.inv(X) @ np.linalg.inv(A) @ Y),
                              ("AX=YB", "sensor", np.linalg.inv(Y) @ A @ X)):
        data = {"problem": problem, "X": {"matrix": X.tolist(), "parent": "flange", "child": child},
                "Y": {"matrix": Y.tolist(), "parent": "base", "child": "target"}}
        seen = np.array(scene_of(data, {"A": A, "B": B})["points"]["seen"])
        np.testing.assert_allclose(seen, np.tile(Y[:3, 3], (5, 1)), atol=1e-9)
