"""Simulated unsynchronized pose streams: two arms sampled at a robot rate, a sensor at its
own rate, each robot clock shifted by an offset (``t_sensor = t_stream + offset``)."""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from axbycz.sim.noise import gaussian_noise
from axbycz.sim.synthetic import random_pose
from axbycz.streams.pose_streams import Stream

__all__ = ["SimulatedStreams", "simulate_streams", "smooth_trajectory", "write_streams"]


@dataclass
class SimulatedStreams:
    """``streams`` name -> Stream (A, C on their own clocks, B the sensor); ``truth`` X, Y, Z;
    ``offsets`` the true time offsets; ``synchronized``: A, B, C at the sensor's stamps with the
    same noise model, as perfectly synchronized samples would be."""

    streams: dict
    truth: dict
    offsets: dict
    synchronized: dict


def smooth_trajectory(rng: np.random.Generator, rot_amp: float = 0.6, trans_amp: float = 0.2,
                      freqs=(0.13, 0.29, 0.47)):
    """A smooth pose trajectory ``t -> T0 Exp(f(t))`` (f: sums of sinusoids per tangent axis)."""
    T0 = gtsam.Pose3(random_pose(rng))
    amp = np.array([rot_amp] * 3 + [trans_amp] * 3)
    a = rng.uniform(0.3, 1.0, (len(freqs), 6)) * amp / len(freqs)
    ph = rng.uniform(0, 2 * np.pi, (len(freqs), 6))
    f = np.asarray(freqs)[:, None] * rng.uniform(0.8, 1.2, (len(freqs), 6))

    def at(t: np.ndarray) -> np.ndarray:
        xi = np.einsum("kj,nkj->nj", a, np.sin(2 * np.pi * f[None] * np.asarray(t)[:, None, None] + ph[None]))
        return np.stack([T0.compose(gtsam.Pose3.Expmap(x)).matrix() for x in xi])
    return at


def simulate_streams(duration: float = 20.0, *, seed: int = 0, robot_rate: float = 125.0,
                     sensor_rate: float = 30.0, offsets: dict | None = None, cov_robot=None,
                     cov_sensor=None, problem: str = "AXB=YCZ", jitter_s: float = 0.0) -> SimulatedStreams:
    """Streams of ``problem`` ("AXB=YCZ": A, B, C; "AX=YB": A, B) over ``duration`` seconds.

    B is what the sensor reports: the tool (AXB=YCZ) or the fixed target (AX=YB, Y = base ->
    target) in the sensor frame, as calibrate_streams takes it.  ``jitter_s``: the sensor's
    stamps are off its true capture times by Gaussian jitter of that 1-sigma (seconds; a
    camera's exposure-to-stamp latency varies), kept increasing."""
    rng = np.random.default_rng(seed)
    offsets = dict(offsets if offsets is not None else ({"A": 0.023, "C": -0.017} if problem == "AXB=YCZ"
                                                        else {"A": 0.023}))
    X, Y = random_pose(rng), random_pose(rng)
    Z = random_pose(rng) if problem == "AXB=YCZ" else None
    arms = {"A": smooth_trajectory(rng)}
    if problem == "AXB=YCZ":
        arms["C"] = smooth_trajectory(rng)
    tb = np.arange(0.5, duration - 0.5, 1.0 / sensor_rate)

    def sensor_at(t):
        A = arms["A"](t)
        if problem == "AXB=YCZ":
            return np.linalg.inv(X) @ np.linalg.inv(A) @ Y @ arms["C"](t) @ Z
        return np.linalg.inv(X) @ np.linalg.inv(A) @ Y      # the target in the sensor frame

    def noisy(T, cov):
        return T if cov is None else gaussian_noise(T, cov, rng)

    stamped = tb
    if jitter_s > 0:        # kept strictly increasing
        stamped = np.maximum.accumulate(tb + rng.normal(scale=jitter_s, size=len(tb)) + np.arange(len(tb)) * 1e-9)
    streams = {"B": Stream(stamped, noisy(sensor_at(tb), cov_sensor), "sensor")}
    sync = {"B": streams["B"].poses}
    for name, traj in arms.items():
        tr = np.arange(0.0, duration, 1.0 / robot_rate)          # true times of the robot samples
        streams[name] = Stream(tr - offsets.get(name, 0.0), noisy(traj(tr), cov_robot), f"robot {name}")
        sync[name] = noisy(traj(tb), cov_robot)
    truth = {"X": X, "Y": Y} if Z is None else {"X": X, "Y": Y, "Z": Z}
    return SimulatedStreams(streams, truth, offsets, sync)


#: the TUM file each simulated stream is written to by :func:`write_streams`
STREAM_FILES = {"A": "robot1.tum", "B": "camera.tum", "C": "robot2.tum"}


def write_streams(folder: str, *, seed: int = 0, problem: str = "AX=YB", duration: float = 20.0) -> dict:
    """Simulated streams as TUM files (``timestamp tx ty tz qx qy qz qw``) in ``folder``:
    robot1.tum (125 Hz, its clock 23 ms behind the camera's), camera.tum (30 Hz, B the target
    in the camera frame) and, for "AXB=YCZ", robot2.tum (17 ms ahead); noise 0.01 deg / 0.05 mm
    on the robots, 0.05 deg / 0.3 mm on the camera (1-sigma).  Returns the truth (X, Y[, Z] as
    4x4, the offsets in seconds)."""
    import os

    from axbycz.io.pose_files import write_atomic, xyzq_from_matrix

    cov = lambda r_deg, t_mm: np.diag([np.radians(r_deg) ** 2] * 3 + [(1e-3 * t_mm) ** 2] * 3)   # noqa: E731
    sim = simulate_streams(duration, seed=seed, problem=problem, cov_robot=cov(0.01, 0.05), cov_sensor=cov(0.05, 0.3))
    for name, stream in sim.streams.items():
        rows = [f"{float(t)!r} " + " ".join(repr(float(v)) for v in xyzq_from_matrix(T))
                for t, T in zip(stream.stamps, stream.poses)]
        write_atomic(os.path.join(folder, STREAM_FILES[name]), "\n".join(rows) + "\n")
    return {**{k: v.tolist() for k, v in sim.truth.items()}, "offsets_s": dict(sim.offsets)}
