"""Timestamped streams: readers, interpolation, synchronization, time offsets, bags, the CLI."""
import json

import gtsam
import numpy as np
import pytest

from axbycz.findings import in_words
import axbycz
from axbycz.cli import main
from axbycz.io.pose_files import DataFormatError, xyzq_from_matrix
from axbycz.engine.metrics import tangent_error
from axbycz.sim.noise import isotropic_covariance
from axbycz.sim.streams import simulate_streams
from axbycz.streams.stream_calibration import calibrate_streams
from axbycz.streams.pose_streams import (Stream, correlation_offset, interpolate, read_bag, read_stamped_csv, read_stream,
                            read_tum, synchronize)

COV_ROBOT, COV_SENSOR = isotropic_covariance(2e-4, 1e-4), isotropic_covariance(1e-3, 1e-3)


def write_tum(path, stream, header="# timestamp tx ty tz qx qy qz qw"):
    lines = [header] + [" ".join(repr(float(x)) for x in [t] + xyzq_from_matrix(T))
                        for t, T in zip(stream.stamps, stream.poses)]
    path.write_text("\n".join(lines) + "\n")


def test_interpolation_is_exact_on_a_geodesic():
    """A constant-twist trajectory T(t) = T0 Exp(t xi): interpolating its samples gives T(t)
    and its body velocity xi; a query inside a gap longer than max_gap is invalid."""
    xi = np.array([0.3, -0.2, 0.5, 0.1, 0.2, -0.3])
    T0 = gtsam.Pose3(gtsam.Rot3.Rx(0.4), np.array([0.1, 0.2, 0.3]))
    at = lambda t: T0.compose(gtsam.Pose3.Expmap(t * xi)).matrix()
    stamps = np.array([0.0, 0.1, 0.2, 0.3, 1.0])
    s = Stream(stamps, np.stack([at(t) for t in stamps]))
    q = np.array([0.05, 0.17, 0.29, 0.6])
    poses, vel, valid = interpolate(s, q, max_gap=0.3)
    for k in range(3):
        np.testing.assert_allclose(poses[k], at(q[k]), atol=1e-12)
        np.testing.assert_allclose(vel[k], xi, atol=1e-12)
    assert valid.tolist() == [True, True, True, False]


def test_readers_tum_and_csv_agree(tmp_path):
    sim = simulate_streams(3.0, seed=1)
    s = sim.streams["A"]
    tum, csv = tmp_path / "a.tum", tmp_path / "a.csv"
    write_tum(tum, s)
    csv.write_text("t,x,y,z,qx,qy,qz,qw\n" + "\n".join(
        ",".join(repr(float(x)) for x in [t] + xyzq_from_matrix(T)) for t, T in zip(s.stamps, s.poses)) + "\n")
    a, b = read_tum(str(tum)), read_stamped_csv(str(csv))
    np.testing.assert_allclose(a.stamps, s.stamps)
    np.testing.assert_allclose(a.poses, s.poses, atol=1e-12)
    np.testing.assert_allclose(b.poses, a.poses, atol=1e-12)
    assert read_stream(str(tum)).lines[0] == 2 and read_stream(str(csv)).lines[0] == 2


@pytest.mark.parametrize("content, msg", [
    ("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n", r"line 2: time stamps not increasing"),
    ("1.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n", r"1 sample\(s\) after dropping duplicate stamps"),
    ("1.0 0 0 0 0 0 1\n", r"line 1: expected 8 numbers"),
    ("# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 x 0 0 0 1\n", r"line 3: not a number"),
    ("1.0 0 0 0 0 0 0 2\n2.0 0 0 0 0 0 0 1\n", r"line 1: quaternion norm 2"),
    ("# only a comment\n", r"no samples"),
])
def test_malformed_tum_names_file_and_line(tmp_path, content, msg):
    p = tmp_path / "bad.tum"
    p.write_text(content)
    with pytest.raises(DataFormatError, match=msg) as exc:
        read_tum(str(p))
    assert str(p) in str(exc.value)


def test_malformed_csv(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n")
    with pytest.raises(DataFormatError, match="no time column"):
        read_stamped_csv(str(p))


def test_gaps_drop_sensor_samples_and_are_counted():
    sim = simulate_streams(6.0, seed=2)
    a = sim.streams["A"]
    keep = (a.stamps < 2.0) | (a.stamps > 3.0)           # a 1 s hole in robot A's stream
    streams = dict(sim.streams, A=Stream(a.stamps[keep], a.poses[keep], "A"))
    sync = synchronize(streams, "B", sim.offsets)
    assert 25 <= sync.dropped["A"] <= 35                 # 30 Hz sensor over a 1 s gap
    assert sync.dropped["C"] == 0
    assert len(sync.stamps) == sync.n_reference - sync.dropped["A"]


@pytest.mark.parametrize("problem, offsets", [("AXB=YCZ", {"A": 0.023, "C": -0.017}), ("AX=YB", {"A": 0.041})])
def test_time_offsets_recovered_and_unknowns_honest(problem, offsets):
    """125 Hz robots, a 30 Hz sensor, offsets of tens of ms: recovered to <= 1 ms and within 4
    of their sigmas; X, Y (, Z) within 4 sigma of the truth; without the offsets the estimate
    is far off."""
    sim = simulate_streams(15.0, seed=3, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR, problem=problem,
                           offsets=offsets)
    r = calibrate_streams(sim.streams)
    for k, d in offsets.items():
        got = r.time_offsets[k]
        assert abs(got["value"] - d) < 1e-3 and abs(got["value"] - d) < 4 * got["sigma"], (k, got, d)
    for k, T in sim.truth.items():
        xi = tangent_error(r.estimates[k], T)
        assert np.all(np.abs(xi) < 4 * np.sqrt(np.diag(r.covariance(k)))), (k, xi)
    r0 = calibrate_streams(sim.streams, time_offset=None, check_plausibility=False)
    worst = max(np.abs(tangent_error(r0.estimates[k], T)[:3]).max() for k, T in sim.truth.items())
    assert worst > 10 * max(np.sqrt(np.diag(r.covariance(k)))[:3].max() for k in sim.truth)


@pytest.mark.slow
def test_offset_estimation_as_accurate_as_synchronized_samples():
    """Over 8 data sets, the RMS rotation error of X from unsynchronized streams with the
    offsets estimated is at most 1.3x that from perfectly synchronized samples (target 1.2x;
    the 0.1 margin is the ratio's sampling spread over 8 sets)."""
    err = {"streams": [], "sync": []}
    for seed in range(8):
        sim = simulate_streams(15.0, seed=10 + seed, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR)
        r = calibrate_streams(sim.streams)
        s = sim.synchronized
        rs = axbycz.calibrate(s["A"], s["B"], s["C"])
        err["streams"].append(np.sum(tangent_error(r.X, sim.truth["X"])[:3] ** 2))
        err["sync"].append(np.sum(tangent_error(rs.X, sim.truth["X"])[:3] ** 2))
    ratio = np.sqrt(np.mean(err["streams"]) / np.mean(err["sync"]))
    assert ratio <= 1.3, ratio


def test_correlation_offset_for_a_hand_eye_pair():
    sim = simulate_streams(15.0, seed=4, problem="AX=YB", offsets={"A": -0.035})
    assert abs(correlation_offset(sim.streams["B"], sim.streams["A"]) + 0.035) < 0.005


def test_clocks_apart_by_more_than_the_recordings_overlap_are_aligned():
    """A hand-eye pair whose robot clock is 100 s off (devices keeping their own time: the
    stamps do not overlap at all): the bare call aligns the angular speeds over every shift,
    then estimates the offset to 1 ms and within 4 sigma, X and Y within 4 sigma of the truth,
    with a note saying how the clocks were aligned; the wide search itself finds the shift to
    a few ms."""
    from axbycz.streams.pose_streams import overlap_seconds, wide_correlation_offset

    sim = simulate_streams(15.0, seed=4, problem="AX=YB", offsets={"A": 100.0}, cov_robot=COV_ROBOT,
                           cov_sensor=COV_SENSOR)
    assert overlap_seconds(sim.streams["B"], sim.streams["A"]) < 0
    offset, r = wide_correlation_offset(sim.streams["B"], sim.streams["A"])
    assert abs(offset - 100.0) < 5e-3 and r > 0.9, (offset, r)
    res = calibrate_streams(sim.streams)
    got = res.time_offsets["A"]
    assert abs(got["value"] - 100.0) < 1e-3 and abs(got["value"] - 100.0) < 4 * got["sigma"], got
    for k, T in sim.truth.items():
        xi = tangent_error(res.estimates[k], T)
        assert np.all(np.abs(xi) < 4 * np.sqrt(np.diag(res.covariance(k)))), (k, xi)
    assert any("cross-correlation of their angular speeds over every shift" in n for n in res.notes), res.notes


def _write_bag(path, stream, topic, ros1=False, kind="PoseStamped", child=None):
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    msgtype = {"PoseStamped": "geometry_msgs/msg/PoseStamped", "TFMessage": "tf2_msgs/msg/TFMessage"}[kind]
    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import Writer
        writer = Writer(path, version=8)
    with writer:
        conn = writer.add_connection(topic, msgtype, typestore=ts)
        for t, P in zip(stream.stamps, stream.poses):
            sec = int(np.floor(t))
            stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
            x, y, z, qx, qy, qz, qw = xyzq_from_matrix(P)
            header = T["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), stamp=stamp, frame_id="base")
            if kind == "PoseStamped":
                msg = T[msgtype](header=header, pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))
            else:
                tr = T["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id=child, transform=T[
                    "geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                                                   rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))
                msg = T[msgtype](transforms=[tr])
            data = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
            writer.write(conn, int(t * 1e9) + 1, data)


@pytest.mark.parametrize("ros1, kind", [(False, "PoseStamped"), (True, "PoseStamped"), (False, "TFMessage")])
def test_bags_round_trip_without_ros(tmp_path, ros1, kind):
    pytest.importorskip("rosbags")
    sim = simulate_streams(2.0, seed=5)
    s = sim.streams["B"]
    path = tmp_path / ("b.bag" if ros1 else "b_bag")
    _write_bag(path, s, "/camera/pose", ros1, kind, child="camera")
    spec = f"{path}:/camera/pose" + ("#camera" if kind == "TFMessage" else "")
    got = read_stream(spec)
    np.testing.assert_allclose(got.stamps, s.stamps, atol=1e-9)
    np.testing.assert_allclose(got.poses, s.poses, atol=1e-12)
    with pytest.raises(DataFormatError, match=r"no topic '/nope' \(topics: /camera/pose\)"):
        read_bag(str(path), "/nope")


def test_cli_streams_round_trip(tmp_path, capsys):
    sim = simulate_streams(12.0, seed=6, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR)
    for k, s in sim.streams.items():
        write_tum(tmp_path / f"{k}.tum", s)
    out = tmp_path / "r.json"
    argv = ["calibrate"] + [f"--stream={k}={tmp_path / (k + '.tum')}" for k in "ABC"] + ["--out", str(out)]
    assert main(argv) == 0
    assert "time offsets" in capsys.readouterr().out
    d = json.loads(out.read_text())
    for k, v in sim.offsets.items():
        assert abs(d["time_offset_s"][k]["value"] - v) < 1e-3 and d["time_offset_s"][k]["sigma"] > 0
    assert d["sync"]["dropped"] == {"A": 0, "C": 0}
    assert main(["calibrate", "--stream", f"A={tmp_path / 'A.tum'}", "--stream", f"C={tmp_path / 'C.tum'}"]) == 2
    assert main(["calibrate", str(tmp_path / "A.tum"), "--time-offset", "0.01"]) == 2


@pytest.mark.slow
def test_axbycz_offsets_converge_from_zero_even_when_large():
    """AXB=YCZ starts the offsets at zero (the sensor's angular speed is neither arm's): offsets
    of several hundred ms, far beyond the 33 ms sensor period, are still recovered to < 1 ms."""
    offsets = {"A": -0.4, "C": 0.3}
    sim = simulate_streams(20.0, seed=1, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR, offsets=offsets)
    r = calibrate_streams(sim.streams)
    for k, d in offsets.items():
        assert abs(r.time_offsets[k]["value"] - d) < 1e-3


def test_headerless_csv_and_duplicate_stamps_are_read_with_notes(tmp_path):
    """The ETH format (no header, ``t, x, y, z, qx, qy, qz, qw``) is read, and a repeated
    stamp keeps its first sample; both are said in the stream's notes with the file's lines."""
    s = simulate_streams(2.0, seed=5).streams["A"]
    rows = [", ".join(repr(float(x)) for x in [t] + xyzq_from_matrix(T)) for t, T in zip(s.stamps, s.poses)]
    rows.insert(10, rows[9])                       # line 11 repeats line 10's stamp
    p = tmp_path / "eth.csv"
    p.write_text("\n".join(rows) + "\n")
    got = read_stream(str(p))
    np.testing.assert_allclose(got.stamps, s.stamps)
    np.testing.assert_allclose(got.poses, s.poses, atol=1e-12)
    assert "no header" in got.notes[0] and "t, x, y, z, qx, qy, qz, qw" in got.notes[0]
    assert "1 duplicate time stamp(s) dropped" in got.notes[1] and "line 11" in got.notes[1]
    assert got.lines[10] == 12


def test_scale_sigma_is_the_scales_not_a_time_offsets():
    """Streams with a scale: the scale's row follows the poses in the joint covariance; the time
    shift's comes after it."""
    sim = simulate_streams(10.0, seed=6, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR, problem="AX=YB",
                           offsets={"A": 0.02})
    r = calibrate_streams(sim.streams, scale="estimate")
    k = 6 * len(r.unknowns)
    assert r.scale_sigma == pytest.approx(np.sqrt(r.joint_cov[k, k]))
    assert r.scale_sigma != pytest.approx(r.time_offsets["A"]["sigma"], rel=1e-3)
    assert abs(r.scale - 1) < 5 * r.scale_sigma


@pytest.mark.parametrize("problem, offsets", [("AXB=YCZ", {"A": 0.04, "C": 0.0}), ("AX=YB", {"A": 0.04})])
def test_a_clock_offset_not_estimated_is_warned_of(problem, offsets):
    """time_offset=None on streams whose clock is 40 ms off: the residuals follow that arm's
    velocity; the warning names the stream, the offset (to 5 ms) and time_offset='estimate'."""
    sim = simulate_streams(15.0, seed=3, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR, problem=problem,
                           offsets=offsets)
    r = calibrate_streams(sim.streams, time_offset=None)
    warned = [w for w in r.warnings if "time_offset='estimate'" in w]
    assert len(warned) == 1 and "A's velocity" in warned[0], r.warnings
    ms = float(warned[0].split("further ")[1].split(" ms")[0])
    assert abs(ms - 40.0) < 5.0


@pytest.mark.slow
def test_clock_offset_score_test_false_alarms():
    """Synchronized clocks (offset 0, given as None): no clock warning in 12 sets per problem
    (level 0.001: P(any) = 1.2%)."""
    for problem, names in (("AXB=YCZ", ("A", "C")), ("AX=YB", ("A",))):
        for seed in range(12):
            sim = simulate_streams(10.0, seed=300 + seed, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR,
                                   problem=problem, offsets={k: 0.0 for k in names})
            r = calibrate_streams(sim.streams, time_offset=None)
            assert not [w for w in r.warnings if "velocity" in w], (problem, seed, r.warnings)


def test_streams_that_do_not_overlap_are_aligned():
    """Recordings that do not overlap (as the real Tango triplet's files): their clocks cannot be
    within the +-0.5 s search, so the angular speeds are aligned over every shift (the robot
    stream 100 s late: offset -100 s found; a ValueError was the only outcome before); streams
    too short to calibrate are still refused, as too few measurements."""
    from axbycz.errors import DegenerateDataError

    sim = simulate_streams(6.0, seed=2, problem="AX=YB")
    a = sim.streams["A"]
    late = Stream(a.stamps + 100.0, a.poses, "late A")
    r = calibrate_streams({"A": late, "B": sim.streams["B"]})
    assert abs(r.time_offsets["A"]["value"] + 100.0 - sim.offsets["A"]) < 1e-3, r.time_offsets
    b = sim.streams["B"]
    with pytest.raises(DegenerateDataError, match=r"cannot determine X, Y"):
        calibrate_streams({"A": Stream(late.stamps[:12], late.poses[:12], "late A"),
                           "B": Stream(b.stamps[:3], b.poses[:3], "sensor")})


def test_offsets_recovered_under_stamp_jitter():
    """The sensor's stamps off its capture times by 2 ms jitter (1-sigma): the offsets are still
    recovered to 1.5 ms and X within 5 sigma (the jitter is extra noise the model lacks)."""
    sim = simulate_streams(15.0, seed=7, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR, problem="AX=YB",
                           offsets={"A": 0.03}, jitter_s=0.002)
    r = calibrate_streams(sim.streams)
    assert abs(r.time_offsets["A"]["value"] - 0.03) < 1.5e-3, r.time_offsets
    xi = tangent_error(r.X, sim.truth["X"])
    assert np.all(np.abs(xi) < 5 * np.sqrt(np.diag(r.covariance("X")))), xi


def test_joint_covariance_indexed_by_name():
    """Streams with a scale: every parameter's rows by name; the scale's follow the poses, the
    time shift's the scale; the covariance of each is its block."""
    sim = simulate_streams(10.0, seed=6, cov_robot=COV_ROBOT, cov_sensor=COV_SENSOR, problem="AX=YB",
                           offsets={"A": 0.02})
    r = calibrate_streams(sim.streams, scale="estimate")
    assert r.parameters == ("X", "Y", "scale", "dt_A")
    assert r.index("scale") == slice(12, 13) and r.index("dt_A") == slice(13, 14)
    J = r.joint_covariance()
    assert r.covariance("dt_A")[0, 0] == J[13, 13] and r.covariance("Y").shape == (6, 6)
    assert r.time_offsets["A"]["sigma"] == pytest.approx(np.sqrt(J[13, 13]))
    with pytest.raises(KeyError, match="parameters are"):
        r.index("Z")


@pytest.mark.slow
def test_streams_a_and_b_exchanged_are_refused_and_named():
    """AXB=YCZ streams with the camera's file given as arm 1's and arm 1's as the camera's: the
    swapped loop fits within the noise limits (near them), but the noise model describes nothing
    of it; the streams the other way round fit 10x better: refused with the exchange named.  The
    arms' files exchanged (A and C): named too."""
    from axbycz.errors import ImplausibleDataError
    from axbycz.presets import paper_covariances

    c = paper_covariances("medium")
    sim = simulate_streams(8.0, seed=0, cov_robot=c["A"], cov_sensor=c["B"], problem="AXB=YCZ")
    swapped = {**sim.streams, "A": sim.streams["B"], "B": sim.streams["A"]}
    with pytest.raises(ImplausibleDataError, match="A and B look exchanged") as exc:
        calibrate_streams(swapped)
    assert exc.value.cause == "swap A B"
    calibrate_streams(sim.streams)                      # the same data the right way round: accepted
    arms = {**sim.streams, "A": sim.streams["C"], "C": sim.streams["A"]}     # the arms' files exchanged
    with pytest.raises(ImplausibleDataError, match="A and C look exchanged") as exc:
        calibrate_streams(arms)
    assert exc.value.cause == "swap A C" and "--stream C=<arm 2's>" in in_words(exc.value.args[0], "cli")


@pytest.mark.slow
def test_short_streams_with_the_arms_exchanged_are_named_not_degenerate():
    """4 s of AXB=YCZ streams with the arms' files exchanged misfit near the plausible limits and
    were refused as degenerate; they are named as the A-C exchange (the fix given), while correct
    streams too short to determine the unknowns stay a DegenerateDataError (no exchange tried:
    their misfit is far from the limits)."""
    from axbycz.errors import DegenerateDataError, ImplausibleDataError
    from axbycz.presets import paper_covariances

    c = paper_covariances("medium")
    sim = simulate_streams(4.0, seed=0, cov_robot=c["A"], cov_sensor=c["B"], problem="AXB=YCZ")
    arms = {**sim.streams, "A": sim.streams["C"], "C": sim.streams["A"]}
    with pytest.raises(ImplausibleDataError, match="A and C look exchanged") as exc:
        calibrate_streams(arms)
    assert exc.value.cause == "swap A C" and "--stream C=<arm 2's>" in in_words(exc.value.args[0], "cli")
    calibrate_streams(sim.streams)                                  # the same streams as recorded
    short = simulate_streams(1.6, seed=0, cov_robot=c["A"], cov_sensor=c["B"], problem="AXB=YCZ")
    with pytest.raises(DegenerateDataError):
        calibrate_streams(short.streams)


@pytest.mark.slow
def test_clock_offset_beyond_reach_names_the_clocks_and_the_option():
    """AXB=YCZ streams with arm 1's clock 1.5 s off (beyond what the rounds reach from zero): refused
    with the offsets reached and --time-offset named, and the exchanged streams not calibrated in
    full (they fit no better even roughly); started near the offset, the same streams calibrate."""
    import dataclasses
    import time

    from axbycz.errors import ImplausibleDataError
    from axbycz.engine.mistakes import PlausibilityLimits
    from axbycz.presets import paper_covariances

    c = paper_covariances("medium")
    sim = simulate_streams(6.0, seed=0, cov_robot=c["A"], cov_sensor=c["B"], problem="AXB=YCZ")
    A = sim.streams["A"]
    off = {**sim.streams, "A": dataclasses.replace(A, stamps=A.stamps + 1.5)}
    t0 = time.perf_counter()
    with pytest.raises(ImplausibleDataError, match="searched from zero") as exc:
        calibrate_streams(off)
    assert "offset_start={'A': seconds, 'C': seconds}" in str(exc.value) and "look exchanged" not in str(exc.value)
    assert "--time-offset estimate:A=SECONDS,C=SECONDS" in in_words(exc.value.args[0], "cli")
    # (the simulator's X sits 0.53 m from the flange, beyond the plausible offset: allowed here)
    r = calibrate_streams(off, offset_start={"A": -1.5}, limits=PlausibilityLimits(offset_mm=1000.0))
    assert not r.warnings, r.warnings
    truth = {"A": 0.023 - 1.5, "C": -0.017}
    for k in "AC":
        assert abs(r.time_offsets[k]["value"] - truth[k]) < 4 * r.time_offsets[k]["sigma"] + 1e-4
    with pytest.raises(ValueError, match="offset_start"):
        calibrate_streams(off, time_offset=None, offset_start={"A": -1.5})
    assert time.perf_counter() - t0 < 120            # a sanity bound (the exchange was a 47 s extra run)


def _drifting_sensor(sim, rho: float, cov, rng):
    """The simulated streams with the sensor's noise an AR(1) in time (coefficient ``rho``, each
    sample's marginal covariance ``cov``, right perturbation): a drifting or smoothly tracking
    sensor."""
    import dataclasses

    import gtsam

    B = sim.streams["B"]
    L = np.linalg.cholesky(cov)
    xi = np.empty((len(B.poses), 6))
    xi[0] = L @ rng.normal(size=6)
    for i in range(1, len(xi)):
        xi[i] = rho * xi[i - 1] + np.sqrt(1 - rho ** 2) * (L @ rng.normal(size=6))
    poses = np.stack([T @ gtsam.Pose3.Expmap(x).matrix() for T, x in zip(B.poses, xi)])
    return {**sim.streams, "B": dataclasses.replace(B, poses=poses)}


@pytest.mark.slow
def test_errors_correlated_in_time_get_the_hac_covariance():
    """Hand-eye streams whose sensor noise is an AR(1) in time (coefficient 0.9: the variance of
    a mean 19x that of independent samples): the default reports the HAC (Newey-West)
    covariance with a note, its marginal sigmas within 1.5x of the RMS errors over 12 sets
    (measured 1.28x median on 20; Bartlett's bias at ~20 effective samples) where the model's
    are 2.5x or more too small (3.65x measured); covariance='model' keeps the model's and warns,
    naming covariance='hac'; with independent noise the default stays the model's."""
    cov = isotropic_covariance(np.radians(0.1), 1e-3)
    err, sig = {"auto": [], "model": []}, {"auto": [], "model": []}
    for seed in range(12):
        rng = np.random.default_rng(500 + seed)
        sim = simulate_streams(15.0, seed=500 + seed, cov_robot=COV_ROBOT, problem="AX=YB", offsets={"A": 0.02})
        streams = _drifting_sensor(sim, 0.9, cov, rng)
        for c in err:
            r = calibrate_streams(streams, covariance=c)
            err[c].append(np.concatenate([tangent_error(r.estimates[k], sim.truth[k]) for k in sim.truth]))
            sig[c].append(np.concatenate([np.diag(r.covariance(k)) for k in sim.truth]))
            if c == "auto":
                assert r.diagnostics.covariance == "hac", r.diagnostics.covariance
                assert any("the covariance reported is the HAC" in n for n in r.notes), r.notes
            else:
                assert r.diagnostics.covariance == "model"
                assert any("covariance='hac'" in w for w in r.warnings), r.warnings
        if seed < 4:
            independent = calibrate_streams(_drifting_sensor(sim, 0.0, cov, rng))
            assert independent.diagnostics.covariance == "model"
    ratio = {c: np.median(np.sqrt(np.mean(np.array(err[c]) ** 2, axis=0) / np.mean(np.array(sig[c]), axis=0)))
             for c in err}
    assert ratio["auto"] <= 1.5 and ratio["model"] >= 2.5, ratio


@pytest.mark.slow
def test_score_tests_on_correlated_errors_keep_their_level_and_power():
    """Sensor noise an AR(1) in time (coefficient 0.9) and no scale error: the scale's score
    test takes its sigma from the HAC of the residuals left after the scale is fitted, so no
    set of 12 is warned (3 of 20 were, at z up to 6.4, when the samples counted as
    independent); with B's translations 1% long, 10 or more of the 12 are (11 measured; 12 of
    12 with independent noise); a clock offset, whose own smooth residuals the step explains,
    is still warned of (test_a_clock_offset_not_estimated_is_warned_of); the camera-noise test's
    variance is the HAC one of its per-record terms, so no set notes a camera's noise (3 of 20
    did)."""
    import dataclasses

    cov = isotropic_covariance(np.radians(0.1), 1e-3)
    warned = {1.0: 0, 1.01: 0}
    camera = 0
    for seed in range(12):
        rng = np.random.default_rng(700 + seed)
        sim = simulate_streams(15.0, seed=700 + seed, cov_robot=COV_ROBOT, problem="AX=YB", offsets={"A": 0.02})
        streams = _drifting_sensor(sim, 0.9, cov, rng)
        for scale in warned:
            P = streams["B"].poses.copy()
            P[:, :3, 3] *= scale
            r = calibrate_streams({**streams, "B": dataclasses.replace(streams["B"], poses=P)})
            warned[scale] += any("scale='estimate'" in w for w in r.warnings)
            camera += bool((r.diagnostics.camera_test or {}).get("noted"))
    assert warned[1.0] == 0 and warned[1.01] >= 10, warned
    assert camera == 0, camera


def test_stream_options_combine_scale_guess_and_given_offsets():
    """Issue 36, items 1-2: calibrate_streams with scale='estimate' and a guess, a guess alone,
    and a scale with the offsets given (None or a dict) each calibrate (they raised a TypeError
    on 'guess' and 'B is scaled: give the value of scale'); a guess at the truth changes nothing
    beyond the tolerance, a scale is estimated where asked."""
    from axbycz.presets import paper_covariances

    c = paper_covariances("medium")
    sim = simulate_streams(6.0, seed=0, cov_robot=c["A"], cov_sensor=c["B"], problem="AXB=YCZ")
    guess = {k: sim.truth[k] for k in ("X", "Y")}
    plain = calibrate_streams(sim.streams)
    guessed = calibrate_streams(sim.streams, guess=guess)
    for k in "XYZ":
        assert np.linalg.norm(tangent_error(plain.estimates[k], guessed.estimates[k])) < 1e-6
    for kw in ({"guess": guess}, {"time_offset": None}, {"time_offset": {"A": 0.023, "C": -0.017}}):
        r = calibrate_streams(sim.streams, scale="estimate", **kw)
        assert r.scale is not None and abs(r.scale - 1) < 0.1, (kw, r.scale)


def test_body_velocities_are_a_smoothing_derivative():
    """Issue 36 item 3: exact on a constant twist; on noisy samples several times less noisy
    than the one-sample difference (about sqrt(2) / sqrt(12 / 6^3) = 6x by its stated sigma)."""
    from axbycz.streams.pose_streams import body_velocities
    from axbycz.sim.noise import gaussian_noise
    twist = np.array([0.3, -0.2, 0.5, 0.1, 0.05, -0.2])
    h = 1 / 125
    stamps = np.arange(0, 2, h)
    poses = np.array([gtsam.Pose3.Expmap(twist * s).matrix() for s in stamps])
    t = np.linspace(0.1, 1.9, 37)
    np.testing.assert_allclose(body_velocities(Stream(stamps, poses), t), np.tile(twist, (len(t), 1)), atol=1e-9)
    rng = np.random.default_rng(0)
    noisy = Stream(stamps, gaussian_noise(poses, isotropic_covariance(1e-4, 1e-4), rng))
    err_smooth = body_velocities(noisy, t) - twist
    err_secant = interpolate(noisy, t, 1.0)[1] - twist
    assert np.sqrt(np.mean(err_secant ** 2)) > 3 * np.sqrt(np.mean(err_smooth ** 2))


@pytest.mark.slow
def test_time_offset_sigmas_hold_over_seeds():
    """Issue 36 item 2 for the offset: z-scores of a 35 ms offset over 40 simulated recordings
    (a 125 Hz robot with 0.02 deg / 0.1 mm noise, a 30 Hz camera with 0.1 deg / 0.5 mm) with
    RMS in [0.85, 1.15] and mean within +-0.3 (with one-sample velocities the RMS was 1.45)."""
    cov = lambda r, t: np.diag([np.radians(r) ** 2] * 3 + [(1e-3 * t) ** 2] * 3)     # noqa: E731
    z = []
    for seed in range(40):
        sim = simulate_streams(20.0, seed=seed, problem="AX=YB", offsets={"A": 0.035}, cov_robot=cov(0.02, 0.1),
                               cov_sensor=cov(0.1, 0.5))
        v = calibrate_streams(sim.streams).time_offsets["A"]
        z.append((v["value"] - 0.035) / v["sigma"])
    z = np.array(z)
    assert 0.85 <= np.sqrt(np.mean(z ** 2)) <= 1.15 and abs(z.mean()) <= 0.3, (np.sqrt(np.mean(z ** 2)), z.mean())


def test_body_velocities_do_not_reach_across_a_gap():
    """Review: samples beyond a gap in the stream are left out of the window (a constant twist,
    a 0.2 s gap: the velocity next to it still exact)."""
    from axbycz.streams.pose_streams import body_velocities
    twist = np.array([0.3, -0.2, 0.5, 0.1, 0.05, -0.2])
    stamps = np.r_[np.arange(0, 1, 0.008), np.arange(1.2, 2, 0.008)]
    poses = np.array([gtsam.Pose3.Expmap(twist * (s if s < 1.1 else s + 0.3)).matrix() for s in stamps])
    v = body_velocities(Stream(stamps, poses), np.array([0.98, 0.99, 1.21, 1.22]))
    np.testing.assert_allclose(v, np.tile(twist, (4, 1)), atol=1e-6)


def test_stamps_in_milliseconds_are_named():
    """Issue 38 item 5: stamps written in milliseconds (a robot's 125 Hz stream 8 'seconds'
    apart) are named with the unit and the fix, not taken as a 23 s clock offset (both streams in
    ms) or refused as degenerate (one stream)."""
    sim = simulate_streams(6.0, seed=1, problem="AX=YB")
    ms = {k: Stream(1e3 * s.stamps, s.poses, s.source) for k, s in sim.streams.items()}
    for streams in (ms, {"A": ms["A"], "B": sim.streams["B"]}):
        with pytest.raises(DataFormatError, match=r"stream [AB] .* the stamps look like milliseconds.*divide by 1000"):
            calibrate_streams(streams)
    us = {"A": Stream(1e6 * sim.streams["A"].stamps, sim.streams["A"].poses), "B": sim.streams["B"]}
    with pytest.raises(DataFormatError, match="microseconds"):
        calibrate_streams(us)


def test_a_two_arm_recording_without_arm_2s_stream_says_so():
    """Issue 38 item 5: the streams of an AXB=YCZ recording given without C fit no robot-world
    loop; the refusal says that C may be missing."""
    cov = isotropic_covariance(np.radians(0.02), 1e-4)
    sim = simulate_streams(20.0, seed=2, problem="AXB=YCZ", cov_robot=cov, cov_sensor=cov)
    with pytest.raises(axbycz.ImplausibleDataError, match="give that arm's stream as C"):
        calibrate_streams({"A": sim.streams["A"], "B": sim.streams["B"]})
