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


# ---- README and docs/: every code block runs as pasted, on the bundled samples ----------------
import glob                                                     # noqa: E402
import json                                                     # noqa: E402
import re                                                       # noqa: E402
import tempfile                                                 # noqa: E402

import pytest                                                   # noqa: E402

#: the pages a user reads (the API reference and the study tables are generated)
PAGES = ["README.md"] + sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "docs", "*.md"))
                               if os.path.basename(p) not in ("api.md", "study_results.md", "study_default_path.md"))
RUN, DATA, TEXT = ("python", "sh"), ("json",), ("text", "csv")
SKIP = re.compile(r"^<!-- not run by the tests: (.+) -->$")


def _blocks(page: str) -> list:
    """(line, language, code, reason it is not run or None) of each fenced block of ``page``."""
    out, lines = [], open(os.path.join(ROOT, page), encoding="utf-8").read().split("\n")
    i = 0
    while i < len(lines):
        m = re.match(r"^```(\S*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        j = next(k for k in range(i + 1, len(lines)) if lines[k].startswith("```"))
        skip = SKIP.match(lines[i - 1]) if i else None
        out.append((i + 1, m.group(1), "\n".join(lines[i + 1:j]) + "\n", skip.group(1) if skip else None))
        i = j + 1
    return out


def test_readme_is_read_in_five_minutes():
    """Issue 35 item 2: at most 250 lines; every other topic in docs/, linked from it."""
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert len(text.split("\n")) <= 250, len(text.split("\n"))
    for page in PAGES[1:]:
        assert f"]({page})" in text, f"README links no {page}"


@pytest.mark.parametrize("page", PAGES)
def test_every_block_is_tagged_and_every_link_resolves(page):
    text = open(os.path.join(ROOT, page), encoding="utf-8").read()
    for line, lang, code, skip in _blocks(page):
        assert lang in RUN + DATA + TEXT, f"{page}:{line}: a block must say its language ({RUN + DATA + TEXT})"
        if lang == "json":
            json.loads(code)
    fenced = set()
    for line, _, code, _ in _blocks(page):
        fenced.update(range(line, line + code.count("\n") + 2))
    for n, ln in enumerate(text.split("\n"), 1):
        assert n in fenced or not re.match(r"^ {4}(axbycz|python|make|\.venv)\b", ln), \
            f"{page}:{n}: an indented command (make it a fenced block the tests run)"
    for target in re.findall(r"\]\(([^)\s#]+)(?:#[^)]*)?\)", text):
        if not target.startswith(("http://", "https://", "mailto:")):
            assert os.path.exists(os.path.normpath(os.path.join(ROOT, os.path.dirname(page), target))), \
                f"{page}: link to {target} does not resolve"


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES)
def test_every_block_runs_as_pasted(page):
    """Each page's python and sh blocks in order, in one fresh folder (as a user following it),
    with the installed ``axbycz`` on the PATH; a block not run says why, in a comment before it."""
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""),
               MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1")
    skipped = 0
    with tempfile.TemporaryDirectory() as folder:
        for line, lang, code, skip in _blocks(page):
            if lang not in RUN:
                continue
            if skip:
                skipped += 1
                continue
            cmd = [sys.executable, "-c", code] if lang == "python" else ["bash", "-e", "-o", "pipefail", "-c", code]
            r = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=600)
            assert r.returncode == 0, f"{page}:{line} ({lang}) exit {r.returncode}:\n{code}\n{r.stdout[-1500:]}\n" \
                                      f"{r.stderr[-3000:]}"
    assert skipped <= 2, f"{page}: {skipped} blocks not run"
