"""Argument types and help formatting shared by the subcommands' parsers (ranges named in the
errors, list options, poses and noise given on the command line).
"""
from __future__ import annotations

import argparse
import re

import numpy as np

from axbycz.cli.common import UsageError

def ranged(kind, lo=None, hi=None, *, lo_open=False, hi_open=False):
    """An argparse type: ``kind`` (int or float) within [lo, hi] (open ends where asked), its
    error naming the range."""
    lo_s = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
    hi_s = "" if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
    what = " and ".join(x for x in (lo_s, hi_s) if x)

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        ok = (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or (v < hi if hi_open else v <= hi))
        if not ok or (kind is float and not np.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return v
    parse.__name__ = kind.__name__            # argparse names the type in its messages
    return parse


COUNT = ranged(int, 1)                      # measurements, captures, trials, workers, iterations


SEED = ranged(int, 0)


SIGMA = ranged(float, 0, lo_open=True)


def mm_deg(text: str) -> tuple:
    """An argparse type: 'MM,DEG', two numbers >= 0 (a translation and a rotation 1-sigma)."""
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 2 or not all(np.isfinite(x) and x >= 0 for x in v):
        raise argparse.ArgumentTypeError(f"expected MM,DEG (two numbers >= 0), got {text!r}")
    return v


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Examples kept as written; an option's default shown once: not where its help states it
    already, nor where there is none (None, a flag's False)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default is None or action.default is False \
                or action.default is argparse.SUPPRESS or not action.option_strings:
            return text
        return super()._get_help_string(action)


class _HelpAll(argparse.Action):
    """``--help-all``: the help with every option (``--help`` shows the common ones)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        for action in parser._actions:
            full = getattr(action, "full_help", None)
            if full is not None:
                action.help = full
        parser.print_help()
        parser.exit()


def brief_help(parser: argparse.ArgumentParser, common: set) -> None:
    """``--help`` of ``parser`` shows only the options in ``common`` (dests); ``--help-all``
    shows them all.  Every option parses either way."""
    hidden = 0
    for action in parser._actions:
        if action.option_strings and action.dest not in common and action.dest != "help" \
                and action.help is not argparse.SUPPRESS:
            action.full_help = action.help            # type: ignore[attr-defined]
            action.help = argparse.SUPPRESS
            hidden += 1
    if hidden:
        parser.add_argument("--help-all", action=_HelpAll,
                            help=f"show every option (this help shows the common ones; {hidden} more)")


def joined(value) -> str:
    """A list option given as '--ns 10 20' or '--ns 10,20' (or both) -> '10,20'."""
    if isinstance(value, (list, tuple)):
        return ",".join(v.strip(",") for v in value if v.strip(","))
    return value


def int_list(text: str, what: str) -> tuple:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"{what}: expected comma-separated integers, got {text!r}") from None


def pose_arg(text: str, what: str) -> np.ndarray:
    from axbycz.io.pose_files import matrix_from_xyzq
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"{what}: expected x,y,z,qx,qy,qz,qw (m, quaternion), got {text!r}") from None
    if len(v) != 7:
        raise UsageError(f"{what}: expected 7 numbers x,y,z,qx,qy,qz,qw, got {len(v)}")
    q = np.array(v[3:])
    if abs(np.linalg.norm(q) - 1) > 1e-3:
        raise UsageError(f"{what}: the quaternion must have unit norm")
    v[3:] = q / np.linalg.norm(q)
    return matrix_from_xyzq(v)


def guesses(args, unknowns: str = "XYZ") -> dict:
    """The --guess-X, --guess-Y, --guess-Z given (of ``unknowns``): name -> 4x4."""
    return {k: pose_arg(getattr(args, f"guess_{k}"), f"--guess-{k}") for k in unknowns
            if getattr(args, f"guess_{k}", None)}


def parse_noise(items: list | None, poses=("A", "B", "C")) -> dict:
    """--noise values -> {pose: covariance | 'estimate' | None} (empty: estimate the default)."""
    from axbycz.presets import PAPER_LEVELS, isotropic_covariance, paper_covariances
    if not items:
        return {}
    out: dict = {}
    for item in items:
        for part in re.split(r"[;\s]+", item.strip()):
            if not part:
                continue
            if part in PAPER_LEVELS:
                out.update({k: v for k, v in paper_covariances(part).items() if k in poses})
                continue
            name, eq, val = part.partition("=")
            if not eq or name not in poses:
                raise UsageError(f"--noise: expected low|medium|high or POSE=ROT_DEG,TRANS_MM with POSE in "
                                 f"{'/'.join(poses)}, got {part!r}")
            if val == "estimate":
                out[name] = "estimate"
                continue
            try:
                rot_deg, trans_mm = (float(x) for x in val.split(","))
            except ValueError:
                raise UsageError(f"--noise {part}: expected ROT_DEG,TRANS_MM (two numbers)") from None
            if rot_deg < 0 or trans_mm < 0:
                raise UsageError(f"--noise {part}: sigmas must be non-negative")
            out[name] = isotropic_covariance(np.radians(rot_deg), trans_mm * 1e-3)
    return out


def fit_options(args) -> dict:
    """calibrate() keywords from the common options (robust, method, covariance, ...)."""
    kw = dict(robust=None if args.robust == "none" else args.robust, method=args.method,
              covariance=args.covariance, outlier_alpha=args.outlier_alpha,
              check_plausibility=not args.no_plausibility)
    if args.noise_model is not None:           # else the library's default (calibrate_joints may choose)
        kw["noise_model"] = args.noise_model
    if getattr(args, "max_iterations", None) is not None:
        if args.max_iterations < 0:
            raise UsageError("--max-iterations must be >= 0")
        kw["max_iterations"] = args.max_iterations
    if getattr(args, "hold", None):
        kw["hold"] = parse_holds(args.hold)
    if getattr(args, "prior", None):
        kw["prior"] = parse_priors(args.prior)
    return kw


def parse_holds(specs) -> dict:
    """``["X.tz=0.12", ...]`` -> ``{"X": {"tz": 0.12}}`` (the library checks the names)."""
    out: dict = {}
    for spec in specs:
        name, dot, rest = spec.partition(".")
        comp, eq, value = rest.partition("=")
        try:
            v = float(value)
        except ValueError:
            v = None
        if not (dot and eq and name and comp) or v is None:
            raise UsageError(f"--hold {spec!r}: expected UNKNOWN.COMPONENT=METRES, e.g. X.tz=0.12")
        out.setdefault(name, {})[comp] = v
    return out


def parse_priors(specs) -> dict:
    """``["X=result.json", ...]`` -> ``{"X": (pose, covariance)}`` from earlier result files."""
    from axbycz.io.result_files import load_result
    out = {}
    for spec in specs:
        name, eq, path = spec.partition("=")
        if not (eq and name and path):
            raise UsageError(f"--prior {spec!r}: expected UNKNOWN=RESULT_FILE, e.g. X=last_month.json")
        try:
            stored = load_result(path)
            out[name] = (stored.pose(name), stored.covariance(name))
        except (OSError, ValueError, KeyError) as exc:
            raise UsageError(f"--prior {spec}: {exc}") from None
    return out


def truth_for(args):
    """The true X, Y, Z of ``--truth FILE`` (None without it)."""
    from axbycz.io.truth_files import read_truth
    path = getattr(args, "truth", None)
    return read_truth(path) if path else None
