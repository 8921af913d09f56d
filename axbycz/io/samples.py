"""The bundled samples (``axbycz/data``): small simulated data sets with their truth, for a first
calibration without a robot.

==============  =========================================================================
name            what
==============  =========================================================================
default         two PUMA 560 arms (AXB=YCZ), 50 records, the seed paper's medium noise
eye_in_hand     one arm, a camera on its flange, a fixed target: 30 poses (hand-eye)
eye_to_hand     one arm, the target on its flange, a fixed camera: 30 poses (hand-eye,
                mount eye_to_hand)
later           6 later captures of the eye_in_hand cell (``axbycz verify``)
images          one UR5 with a camera on its flange: 15 images of a 9x6 chessboard (25 mm
                squares) and the flange pose of each (``robot.csv``, column ``image``)
==============  =========================================================================

The pose files were written by ``axbycz simulate`` (eye_in_hand: ``--arm2 none --n 30 --seed 1``;
eye_to_hand: the same with ``--mount eye_to_hand``; later: the last 6 rows of ``--arm2 none
--n 36 --seed 1``, whose cell is eye_in_hand's); the images by
``axbycz.sim.images.write_capture(folder, seed=0, n=15, noise=0.0)``.
"""
from __future__ import annotations

import os

__all__ = ["SAMPLES", "sample_path", "truth_path_of"]

#: name -> (data file or folder under axbycz/data, its truth file, what it is)
SAMPLES = {
    "default": ("default.csv", "default.truth.json",
                "two PUMA 560 arms, 50 measurements with the paper's medium noise"),
    "eye_in_hand": ("eye_in_hand.csv", "eye_in_hand.truth.json",
                    "one arm, a camera on its flange looking at a fixed target, 30 poses with the paper's medium noise"),
    "eye_to_hand": ("eye_to_hand.csv", "eye_to_hand.truth.json",
                    "one arm holding the target, a fixed camera looking at it, 30 poses with the paper's medium noise"),
    "later": ("eye_in_hand_later.csv", "eye_in_hand.truth.json",
              "6 later captures of the eye_in_hand cell, to check its calibration with axbycz verify"),
    "images": ("images", os.path.join("images", "truth.json"),
               "a camera on a UR5's flange, 15 images of a 9x6 chessboard (25 mm squares) and the flange poses"),
}

_HERE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")


def sample_path(name: str = "default") -> str:
    """The bundled sample ``name``'s data file (the folder of images for "images")."""
    if name not in SAMPLES:
        raise ValueError(f"no bundled sample {name!r}; samples: {', '.join(SAMPLES)}")
    return os.path.join(_HERE, SAMPLES[name][0])


def truth_path_of(name: str = "default") -> str:
    """The bundled sample ``name``'s truth file (``axbycz.io.truth_files.read_truth`` reads it)."""
    sample_path(name)
    return os.path.join(_HERE, SAMPLES[name][1])
