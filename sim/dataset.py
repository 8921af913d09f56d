"""A simulated calibration data set as the command line writes it: a two-arm cell (or one arm
with a camera on its flange), the paper's noise, optional gross outliers of B and encoder noise
on joint readings."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from axbycz.sim.noise import encoder_noise, inject_outliers, paper_noise
from axbycz.sim import protocols
from axbycz.sim.protocols import eye_in_hand, eye_to_hand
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
    Z: np.ndarray | None
    A: np.ndarray | None = None
    C: np.ndarray | None = None
    q1: np.ndarray | None = None
    q2: np.ndarray | None = None
    outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    meta: dict = field(default_factory=dict)


def simulate(n: int, *, seed: int = 0, arm1: str = "puma560", arm2: str = "puma560",
             noise: str = "medium", outliers: float = 0.0, joints: bool = False,
             encoder_sigma_deg: float | None = None, mount: str = "eye_in_hand") -> SimulatedData:
    """N measurements of the default cell (``arm1``, ``arm2`` by name), drawn from
    ``numpy.random.default_rng(seed)``.

    noise: a Table I level ("low", "medium", "high") on A, B and C, or "none"; outliers:
    fraction of B corrupted by gross perturbations; joints: joint readings instead of A and C,
    with Gaussian encoder noise of ``encoder_sigma_deg`` per joint.  ``arm2="none"``: one arm
    and a camera (no arm model, the flange's poses follow the views), ``mount`` "eye_in_hand"
    (the camera on the flange, a fixed target: axbycz.sim.protocols.eye_in_hand; truth X =
    flange -> camera, Y = base -> target) or "eye_to_hand" (the camera fixed, the target on the
    flange: protocols.eye_to_hand; X = flange -> target, Y = base -> camera); A and B only (B the
    target in the camera frame), Z None; what ``axbycz hand-eye [--mount ...]`` calibrates.
    ``arm1="scara"`` with ``arm2="none"``: a SCARA's cell (protocols.scara), which leaves X's
    translation along the base's z undetermined (``--hold X.tz=...``).
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if not 0.0 <= outliers < 1.0:
        raise ValueError(f"outliers must be a fraction in [0, 1), got {outliers}")
    rng = np.random.default_rng(seed)
    if arm2 == "none":
        return _one_arm(n, rng, noise, outliers, seed, joints, mount, scara=arm1 == "scara")
    if arm1 == "scara":
        raise ValueError("arm1='scara' is a one-arm cell: give arm2='none'")
    if mount != "eye_in_hand":
        raise ValueError(f"mount={mount!r} is for one arm (arm2='none'); two arms hold the sensor and the tool")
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


def _one_arm(n: int, rng: np.random.Generator, noise: str, outliers: float, seed: int, joints: bool,
             mount: str, scara: bool = False) -> SimulatedData:
    """One arm and a camera (``simulate(arm2="none")``; ``scara``: a SCARA, every rotation about
    its base's z, protocols.scara)."""
    if joints:
        raise ValueError("joint readings need arm models: one arm without a model (arm2='none') writes poses")
    if mount not in ("eye_in_hand", "eye_to_hand"):
        raise ValueError(f"mount must be 'eye_in_hand' or 'eye_to_hand', got {mount!r}")
    p = protocols.scara(rng, n, mount=mount) if scara else \
        (eye_in_hand if mount == "eye_in_hand" else eye_to_hand)(rng, n)
    levels = None if noise == "none" else paper_noise(noise)
    A = levels["A"].apply(p.measurements["A"], rng) if levels else p.measurements["A"]
    B = levels["B"].apply(p.measurements["B"], rng) if levels else p.measurements["B"]
    bad = np.zeros(0, dtype=int)
    if outliers:
        B, bad = inject_outliers(B, outliers, rng)
    meta = {"arm1": "scara" if scara else "none", "arm2": "none", "mount": mount, "noise": noise, "seed": seed, "n": n,
            "joints": False, "outliers": bad.tolist()}
    return SimulatedData(B=B, X=p.truth["X"], Y=p.truth["Y"], Z=None, A=A, outliers=bad, meta=meta)
