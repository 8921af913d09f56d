"""Write docs/api.md, the API reference, from the public names' signatures and docstrings, and
docs/options.md, the option contract (axbycz.engine.option_contract).

    python docs/api_reference.py            # rewrite docs/api.md
    python docs/api_reference.py --check    # exit 1 if docs/api.md is not what the code says

tests/test_docs.py runs the check, so the reference cannot drift from the code.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import os
import sys

#: module -> the names documented (its __all__, in that order)
MODULES = ("axbycz", "axbycz.calibration", "axbycz.online.online_calibration", "axbycz.planning.planner", "axbycz.io.robot_exports", "axbycz.io.pose_files",
           "axbycz.io.result_files", "axbycz.streams.pose_streams", "axbycz.vision.image_calibration", "axbycz.vision.targets", "axbycz.vision.camera", "axbycz.engine.correspondence", "axbycz.factors", "axbycz.kinematics", "axbycz.sim.efficiency")
OUT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "api.md")


def _entry(qual: str, obj) -> list:
    doc = inspect.getdoc(obj) or "(no docstring)"
    try:
        sig = str(inspect.signature(obj))
    except (TypeError, ValueError):
        sig = ""
    kind = "class" if inspect.isclass(obj) else ("function" if callable(obj) else "value")
    if kind == "value":
        return [f"### `{qual}`", "", f"`{obj!r}`"[:300], ""]
    lines = [f"### `{qual}{sig}`" if kind == "function" else f"### class `{qual}{sig}`", "", doc, ""]
    if inspect.isclass(obj):
        for name, member in inspect.getmembers(obj):
            if name.startswith("_") or name not in obj.__dict__:
                continue
            if isinstance(member, property) or callable(member) or isinstance(obj.__dict__[name], property):
                mdoc = inspect.getdoc(obj.__dict__[name]) or ""
                if not mdoc:
                    continue
                try:
                    msig = str(inspect.signature(member)) if callable(member) else ""
                except (TypeError, ValueError):
                    msig = ""
                lines += [f"- `{name}{msig}`: " + mdoc.splitlines()[0], ""]
    return lines


def reference() -> str:
    out = ["# API reference", "",
           "Generated from the docstrings by `python docs/api_reference.py` (tests/test_docs.py checks it is "
           "current). Frames, units and the covariance convention are the README's: metres and radians, "
           "covariances 6x6 in GTSAM's Pose3 tangent at the estimate (right perturbation T Exp(xi), "
           "xi = [rot; trans]).", ""]
    for mod_name in MODULES:
        mod = importlib.import_module(mod_name)
        out += [f"## `{mod_name}`", "", (inspect.getdoc(mod) or "").split("\n\n")[0], ""]
        for name in getattr(mod, "__all__", ()):
            if name.startswith("__"):
                continue
            out += _entry(f"{mod_name}.{name}", getattr(mod, name))
    return "\n".join(out).rstrip() + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    from axbycz.engine.option_contract import markdown
    pages = {OUT: reference(), os.path.join(os.path.dirname(OUT), "options.md"): markdown()}
    if args.check:
        stale = [p for p, text in pages.items() if not os.path.exists(p) or open(p).read() != text]
        for p in stale:
            print(f"{p} is out of date: run python docs/api_reference.py", file=sys.stderr)
        return 1 if stale else 0
    for p, text in pages.items():
        with open(p, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
