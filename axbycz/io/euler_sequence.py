"""Which reading of a pose file fits: the Euler sequence its angles were written in.

A file of Euler angles read in the wrong sequence gives rotations no loop fits, and no
transform of the poses undoes it (the angles are gone once read), so the diagnosis re-reads
the file: each other sequence of scipy's twelve (intrinsic and extrinsic, the angles' unit
kept) is read, the controllers' sequences first, and its loop misfit measured by the
engine's quick fit (:func:`axbycz.engine.loop_misfit`); the first sequence that fits
plausibly and ``FIT_FACTOR`` times better than the sequence given is named.
"""
from __future__ import annotations

from dataclasses import replace

from axbycz.engine import loop_misfit
from axbycz.errors import DataFormatError
from axbycz.io.pose_files import PoseFormat, load_dataset
from axbycz.engine.mistakes import FIT_FACTOR

__all__ = ["EULER_SEQUENCES", "better_euler_sequence"]

#: scipy's Euler sequences, intrinsic (upper case) and extrinsic, the controllers' first (KUKA
#: and ABB: ZYX; FANUC W, P, R: fixed xyz; Kawasaki, Staubli: ZYZ), then the rest
EULER_SEQUENCES = ("ZYX", "xyz", "XYZ", "zyx", "ZYZ", "zyz") + tuple(
    s for base in ("XZY", "YXZ", "YZX", "ZXY", "XYX", "XZX", "YXY", "YZY", "ZXZ") for s in (base, base.lower()))


def better_euler_sequence(path: str, problem: str, fmt: PoseFormat, prefixes: dict | None = None,
                          poses: tuple = ("A", "B", "C")) -> tuple | None:
    """(rotation format, fit factor) of the Euler sequence under which the loop ``problem``
    fits the file ``path`` plausibly and FIT_FACTOR times better than under ``fmt``, or None
    (``fmt`` not Euler angles, or no sequence fits)."""
    parts = fmt.rotation.split(":")
    if parts[0] != "euler":
        return None
    unit = ":deg" if fmt.degrees else ""

    def misfit(seq: str) -> float:
        try:
            ds = load_dataset(path, prefixes, poses, replace(fmt, rotation=f"euler:{seq}{unit}"))
        except DataFormatError:
            return float("inf")
        return loop_misfit(problem, ds.poses)

    base = misfit(parts[1])
    # the first that fits plausibly and far better (a wrong sequence misfits grossly, so the
    # first such is the one; the controllers' sequences come first)
    for seq in EULER_SEQUENCES:
        if seq == parts[1]:
            continue
        m = misfit(seq)
        if m <= 1.0 and base >= FIT_FACTOR * m:
            return f"euler:{seq}{unit}", base / max(m, 1e-300)
    return None
