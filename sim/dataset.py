"""A simulated calibration data set as the command line writes it: a two-arm cell, the
paper's noise, optional gross outliers of B and encoder noise on joint readings."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from axbycz.sim.noise import encoder_noise, inject_outliers, paper_noise
from axbycz.sim.scenario import default_scenario

__all__ = ["SimulatedData", "simulate"]


@dataclass
class SimulatedData:
    """Measurements (poses (N, 4, 4), metres; joint readings (N, dof), radians) and the truth.

    ``A``, ``C`` are None when ``joints`` (then ``q1``, ``q2`` hold the noisy readings);
    ``outliers``: indices of the corrupted B; ``meta``: how the data were made (for the
    truth file).
    """

    B: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    Z: np.ndarray
    A: np.ndarray | None = None
    C: np.ndarray | None = None
    q1: np.ndarray | None = None
    q2: np.ndarray | None = None
    outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    meta: dict = field(default_factory=dict)


def simulate(n: int, *, seed: int = 0, arm1: str = "puma560", arm2: str = "puma560",
             noise: str = "medium", outliers: float = 0.0, joints: bool = False,
             encoder_sigma_deg: float | None = None) -> SimulatedData:
    """N measurements of the default cell (``arm1``, ``arm2`` by name), drawn from
    ``numpy.random.default_rng(seed)``.

    noise: a Table I level ("low", "medium", "high") on A, B and C, or "none"; outliers:
    fraction of B corrupted by gross perturbations; joints: joint readings instead of A and C,
    with Gaussian encoder noise of ``encoder_sigma_deg`` per joint.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if not 0.0 <= outliers < 1.0:
        raise ValueError(f"outliers must be a fraction in [0, 1), got {outliers}")
    rng = np.random.default_rng(seed)
    cell = default_scenario(arm1, arm2)
    data = cell.sample(n, rng)
    levels = None if noise == "none" else paper_noise(noise)
    B = levels["B"].apply(data.B, rng) if levels else data.B
    bad = np.zeros(0, dtype=int)
    if outliers:
        B, bad = inject_outliers(B, outliers, rng)
    meta = {"arm1": arm1, "arm2": arm2, "noise": noise, "seed": seed, "n": n, "joints": bool(joints),
            "encoder_sigma_deg": encoder_sigma_deg, "outliers": bad.tolist()}
    out = SimulatedData(B=B, X=cell.X, Y=cell.Y, Z=cell.Z, outliers=bad, meta=meta)
    if joints:
        sig = np.radians(encoder_sigma_deg or 0.0)
        out.q1, out.q2 = encoder_noise(data.q1, sig, rng), encoder_noise(data.q2, sig, rng)
    else:
        out.A = levels["A"].apply(data.A, rng) if levels else data.A
        out.C = levels["C"].apply(data.C, rng) if levels else data.C
    return out
