"""Step 1 guided by a drive's recorded sensors (issue 9): roadcalc invert/simulate on
truth-stripped drives, the choice of the set-up, and every bad sensor input of point 5
(exit 2, one line naming bag, topic and sample or time, nothing written)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros.cli import main
from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord, OdomRecord, SensorRecords
from roadcalc_ros.io.bags import BagWriter, read_drive, read_topics_arrays
from roadcalc_ros.io.guidance import GUIDE_CHASSIS_TOPIC, GUIDE_SPIN_TOPIC, read_guide
from roadcalc_ros.io.sensors import IMU_TOPIC, IMU_TYPE, JOINTS_TOPIC, ODOM_TOPIC, write_sensors
from roadcalc_ros.io.truth import bag_topics, write_truth

sys.path.insert(0, str(Path(__file__).parent))
from drive_cuts import cut_truth, ref_cut  # noqa: E402

N_SHORT = 3001          # 3 s: the inversions
N_LONG = 5001           # 5 s: the input checks (the clock check needs >= 2.5 s of overlap)


def _sim_records(t, truth, sensors=("ins", "imu", "wheels"), config=None, seed=0):
    from roadcalc_ros.core.models.sensors import simulate_sensors
    from roadcalc_ros.io.config import load_vehicle
    return simulate_sensors(t, truth.chassis_pose, truth.chassis_velocity,
                            truth.chassis_acceleration, truth.spindle_pos, truth.spindle_vel,
                            truth.drive_torque, vehicle=load_vehicle("ref"), config=config,
                            seed=seed, sensors=sensors)


def _write(path, t, W, records=None, truth=None, **kw):
    with BagWriter(path) as wr:
        wr.write_wrenches(t, W)
        if truth is not None:
            write_truth(wr, t, truth)
        if records is not None:
            write_sensors(wr, records, **kw)
    return path


@pytest.fixture(scope="module")
def drive_long(ref_bag):
    t, W, truth = ref_cut(str(ref_bag), N_LONG)
    return t, W, truth, _sim_records(t, truth)


@pytest.fixture(scope="module")
def bags(tmp_path_factory, drive_long):
    """A 2 s drive with truth + sensors, and its truth-stripped copy."""
    t, W, truth, rec = drive_long
    n = N_SHORT
    d = tmp_path_factory.mktemp("drives")
    short = SensorRecords(
        odom=_cut(rec.odom, t[n - 1]), imu=_cut(rec.imu, t[n - 1]), joints=_cut(rec.joints, t[n - 1]))
    full = _write(d / "full", t[:n], W[:, :n], short, cut_truth(truth, n))
    assert main(["strip-truth", str(full), "-o", str(d / "stripped")]) == 0
    return {"full": full, "stripped": d / "stripped", "records": short, "t": t[:n], "W": W[:, :n]}


def _cut(r, t_end):
    k = r.t <= t_end + 1e-12
    kw = {f: (getattr(r, f)[k] if isinstance(getattr(r, f), np.ndarray) else getattr(r, f))
          for f in r.__dataclass_fields__}
    return type(r)(**kw)


def _invert(bag, out, *args):
    return main(["invert", str(bag), "-o", str(out), *args])


# ---------------------------------------------------------------------------------------------
def test_strip_truth_keeps_everything_else(bags):
    full, stripped = bag_topics(bags["full"]), bag_topics(bags["stripped"])
    assert {t for t in full if not t.startswith("/truth/")} == set(stripped)
    assert not any(t.startswith("/truth/") for t in stripped)
    assert {IMU_TOPIC, ODOM_TOPIC, JOINTS_TOPIC} <= set(stripped)
    a = read_topics_arrays(bags["full"], [IMU_TOPIC])[IMU_TOPIC]
    b = read_topics_arrays(bags["stripped"], [IMU_TOPIC])[IMU_TOPIC]
    assert np.array_equal(a[0], b[0]) and all(np.array_equal(a[1][k], b[1][k]) for k in a[1])


def test_strip_truth_refuses_output_inside_input(bags, tmp_path, capsys):
    assert main(["strip-truth", str(bags["full"]), "-o", str(bags["full"] / "inner")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "must not be the input bag" in err[0]
    assert not (bags["full"] / "inner").exists()


@pytest.mark.parametrize("setup", ["ins", "imu", "wheels"])
def test_stripped_drive_inverts_without_speed(bags, tmp_path, setup, capsys):
    """A truth-stripped drive (what a WFT drive looks like) inverts with no --speed; simulate
    of the same vehicle applies the recorded guidance: Theorem 2 (system AB driven by u
    reproduces the measured loads; bounds of test_theorem2: forces 1e-3, torques 1e-2)."""
    from roadcalc_ros.io.meta import read_meta
    from roadcalc_ros.cli.simulate import simulate_bag
    from roadcalc_ros.core.metrics import rms_error

    out = tmp_path / "inv"
    assert _invert(bags["stripped"], out, "--guide", setup) == 0
    line = capsys.readouterr().out
    assert f"guided by the {setup} sensors" in line
    meta = read_meta(out)
    assert meta["guide"]["setup"] == setup and meta["step1_skipped"] is False
    assert meta["target_speed"] == pytest.approx(50 / 3.6, rel=0.02)
    ref, spin = read_guide(out)
    n = bags["t"].size
    assert ref.shape == (n, 6) and spin.shape == (n, 4)
    d = read_drive(out)
    assert d.profiles is not None and d.states is not None and np.all(np.isfinite(d.wrench_array()))
    sim = simulate_bag(out, None, vehicle="ref")
    assert sim["guided"] and sim["same_vehicle"]
    W = d.wrench_array()
    e = np.array([[rms_error(W[j, :, c], sim["wrench"][j, :, c]) for c in range(6)] for j in range(4)])
    assert e[:, :3].max() < 1e-3 and e[:, 3:].max() < 1e-2, e


def test_auto_ignores_the_truth_of_a_bag_with_sensors(bags, tmp_path):
    """auto on truth + sensors == auto on the stripped copy (the truth never guides), topic by
    topic, value by value; --guide truth uses the truth instead (different states)."""
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert _invert(bags["full"], a) == 0 and _invert(bags["stripped"], b) == 0
    da, db = read_drive(a), read_drive(b)
    for w in ("fl", "fr", "rl", "rr"):
        assert np.array_equal(da.profiles[w], db.profiles[w])
        assert all(np.array_equal(x, y) for x, y in zip(da.states[w], db.states[w]))
    ga, gb = read_guide(a), read_guide(b)
    assert np.array_equal(ga[0], gb[0]) and np.array_equal(ga[1], gb[1])
    assert _invert(bags["full"], c, "--guide", "truth") == 0
    dc = read_drive(c)
    assert read_guide(c) is None
    assert not np.array_equal(dc.states["fl"][0], da.states["fl"][0])
    assert _invert(bags["stripped"], tmp_path / "d", "--guide", "truth") == 2


# ---------------------------------------------------------------------------------------------
# bad input (point 5): each exits 2 with one line naming bag, topic and sample/time
def _imu_fields(r: ImuRecord, *, frame="imu_link", quat=None, ocov0=-1.0):
    n = r.t.size
    f = {"header.frame_id": frame}
    q = np.zeros((n, 4)) if quat is None else quat
    oc = np.zeros((n, 9))
    oc[:, 0] = ocov0
    f["orientation_covariance"] = oc
    for j, c in enumerate("xyzw"):
        f[f"orientation.{c}"] = q[:, j]
    for j, c in enumerate("xyz"):
        f[f"angular_velocity.{c}"] = r.gyro[:, j]
        f[f"linear_acceleration.{c}"] = r.accel[:, j]
    return f


def _bad_case(name, t, W, rec):
    """(records, extra writer) of a bad input; the writer hook writes raw topics itself."""
    o, m, js = rec.odom, rec.imu, rec.joints
    hook = None
    kw = {}
    keep = lambda r, mask: type(r)(**{f: (getattr(r, f)[mask] if isinstance(getattr(r, f), np.ndarray)  # noqa: E731
                                          else getattr(r, f)) for f in r.__dataclass_fields__})
    if name == "imu_frame":
        kw = {"imu_frame": "base_link"}
    elif name == "gravity_sign":
        m = ImuRecord(t=m.t, gyro=m.gyro, accel=m.accel * np.array([1, 1, -1]))
    elif name == "imu_axes":
        m = ImuRecord(t=m.t, gyro=m.gyro, accel=m.accel[:, [2, 1, 0]])
    elif name == "orientation_no_flag":      # no orientation, covariance[0] left 0 instead of -1
        r, m = m, None
        hook = lambda wr: wr.write_samples(IMU_TOPIC, IMU_TYPE, r.t, _imu_fields(r, ocov0=0.0))  # noqa: E731
    elif name == "twist_frame":
        kw = {"base_frame": "odom"}
    elif name == "twist_in_road_frame":      # yawed 90 deg, twist given in the road frame
        c, s = 0.0, 1.0
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        pos = o.position @ Rz.T
        rpy = o.rpy + np.array([0, 0, np.pi / 2])
        v_road = np.gradient(pos, o.t, axis=0)
        o = OdomRecord(t=o.t, position=pos, rpy=rpy, linear=v_road, angular=o.angular,
                       pose_cov=o.pose_cov, twist_cov=o.twist_cov)
    elif name == "starts_late":
        m = keep(m, m.t >= 0.2)
    elif name == "stops_early":
        m = keep(m, m.t <= t[-1] - 0.3)
    elif name == "gap":
        m = keep(m, (m.t < 3.0) | (m.t > 3.1))
    elif name == "clock_offset":
        m = ImuRecord(t=m.t + 0.1, gyro=m.gyro, accel=m.accel)
    elif name in ("joint_unknown", "joint_subset"):
        names = ["fl", "fr", "rl", "xx"] if name == "joint_unknown" else ["fl", "fr", "rl"]
        r, js = js, None
        k = len(names)

        def hook(wr):
            JS = wr.typestore.types["sensor_msgs/msg/JointState"]
            wr.write_messages(JOINTS_TOPIC, "sensor_msgs/msg/JointState", r.t, lambda i, h: JS(
                header=h, name=names, position=r.angle[i, :k], velocity=r.rate[i, :k],
                effort=np.zeros(0)))
    return SensorRecords(odom=o, imu=m, joints=js), hook, kw


BAD = {
    "imu_frame": (IMU_TOPIC, r"sample 0: header.frame_id is 'base_link', expected 'imu_link'"),
    "gravity_sign": (IMU_TOPIC, r"linear_acceleration z reads -9\.\d+ m/s\^2 on average .*gravity sign"),
    "imu_axes": (IMU_TOPIC, r"gravity reads on axis x .* not on z"),
    "orientation_no_flag": (IMU_TOPIC, r"sample 0: orientation .* not a unit quaternion and "
                                       r"orientation_covariance\[0\] is 0, not -1"),
    "twist_frame": (ODOM_TOPIC, r"sample 0: child_frame_id is 'odom', expected 'base_link'"),
    "twist_in_road_frame": (ODOM_TOPIC, r"twist.twist.linear follows d\(position\)/dt in the road "
                                        r"frame .* must be in child_frame_id base_link"),
    "starts_late": (IMU_TOPIC, r"starts late: first sample at t = 0\.200000 s"),
    "stops_early": (IMU_TOPIC, r"stops early: last sample \(sample \d+\) at t = 4\.70"),
    "gap": (IMU_TOPIC, r"gap of 0\.1\d+ s after sample 599 \(t = 2\.995000 s\) longer than the limit 0\.05 s"),
    "clock_offset": (IMU_TOPIC, r"clock offset \+10\d\.\d ms against the spindle loads"),
    "joint_unknown": (JOINTS_TOPIC, r"sample 0: unknown joint name\(s\) 'xx'"),
    "joint_subset": (JOINTS_TOPIC, r"sample 0: joint names \['fl', 'fr', 'rl'\]: wheel\(s\) rr missing"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_sensor_input_exit_2(case, drive_long, tmp_path, capsys):
    import re
    t, W, truth, rec = drive_long
    recs, hook, kw = _bad_case(case, t, W, rec)
    bag = tmp_path / "bad"
    with BagWriter(bag) as wr:
        wr.write_wrenches(t, W)
        write_sensors(wr, recs, **kw)
        if hook is not None:
            hook(wr)
    capsys.readouterr()
    out = tmp_path / "out"
    assert _invert(bag, out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    topic, pattern = BAD[case]
    assert len(err) == 1, err
    assert err[0].startswith(f"roadcalc invert: error: {bag}: topic {topic}: "), err[0]
    assert re.search(pattern, err[0]), err[0]
    assert not out.exists() and not list(tmp_path.glob(".out.*"))


def test_bridged_gap_is_counted(drive_long, tmp_path, capsys):
    """A 25 ms IMU gap (below the 50 ms limit) is bridged: 4 missing samples at 200 Hz, counted
    in the summary line and in the guidance record; a limit below it refuses the drive."""
    from roadcalc_ros.io.meta import read_meta
    t, W, truth, rec = drive_long
    n = N_SHORT
    m = rec.imu
    keep = (m.t <= t[n - 1]) & ~((m.t > 1.0) & (m.t < 1.0249))
    assert int(np.sum(~keep[m.t <= t[n - 1]])) == 4
    short = SensorRecords(odom=_cut(rec.odom, t[n - 1]),
                          imu=ImuRecord(t=m.t[keep], gyro=m.gyro[keep], accel=m.accel[keep]),
                          joints=_cut(rec.joints, t[n - 1]))
    bag = _write(tmp_path / "gap", t[:n], W[:, :n], short)
    capsys.readouterr()
    assert _invert(bag, tmp_path / "out") == 0
    line = capsys.readouterr().out
    assert f"4 sensor samples bridged ({IMU_TOPIC} 4)" in line
    assert read_meta(tmp_path / "out")["guide"]["bridged"] == {ODOM_TOPIC: 0, IMU_TOPIC: 4, JOINTS_TOPIC: 0}
    assert _invert(bag, tmp_path / "out2", "--max-gap", "0.02") == 2
    assert "gap of 0.025000 s after sample 200" in capsys.readouterr().err


def test_guide_choice_errors(bags, tmp_path, capsys):
    t, W = bags["t"], bags["W"]
    rec = bags["records"]
    # chassis sensors without the wheel angles
    bag = _write(tmp_path / "nojoints", t, W, SensorRecords(odom=rec.odom, imu=rec.imu))
    assert _invert(bag, tmp_path / "o1") == 2
    assert f"topic {JOINTS_TOPIC} missing: every sensor set-up needs the wheel angles" in capsys.readouterr().err
    # --guide ins on a drive with only an IMU
    bag = _write(tmp_path / "imuonly", t, W, SensorRecords(imu=rec.imu, joints=rec.joints))
    assert _invert(bag, tmp_path / "o2", "--guide", "ins") == 2
    assert f"--guide ins: topic {ODOM_TOPIC} missing" in capsys.readouterr().err
    # neither sensors nor truth nor --speed
    bag = _write(tmp_path / "bare", t, W)
    assert _invert(bag, tmp_path / "o3") == 2
    assert "give the driver's target speed (--speed)" in capsys.readouterr().err
    assert _invert(bags["stripped"], tmp_path / "o4", "--max-gap", "-1") == 2
    assert "--max-gap must be a finite number > 0" in capsys.readouterr().err


def test_measure_records_the_chosen_sensors(tmp_path, capsys):
    """roadcalc measure --sensors imu,wheels --sensor-errors FILE: those topics only, at the
    rates of the error model (IMU 100 Hz from the file, encoders 1 kHz by default), and the
    recorded sensors pass every input check; bad values exit 2 naming the option."""
    errs = tmp_path / "errors.yaml"
    errs.write_text("imu: {rate: 100.0}\n")
    out = tmp_path / "m"
    assert main(["measure", "-o", str(out), "--duration", "0.3", "--no-progress",
                 "--sensors", "imu,wheels", "--sensor-errors", str(errs)]) == 0
    topics = bag_topics(out)
    assert IMU_TOPIC in topics and JOINTS_TOPIC in topics and ODOM_TOPIC not in topics
    from roadcalc_ros.io.sensors import read_sensors
    d = read_drive(out)
    rec, rep = read_sensors(out, t=d.t, wrench=d.wrench_array())
    assert rec.imu.t.size == 31 and np.allclose(np.diff(rec.imu.t), 0.01)
    assert rec.joints.t.size == d.n and rep.bridged_total == 0
    q = 2 * np.pi / 4096                                     # encoder counts (config/sensors.yaml)
    assert np.allclose(rec.joints.angle / q, np.round(rec.joints.angle / q), atol=1e-6)
    capsys.readouterr()
    assert main(["measure", "-o", str(tmp_path / "x"), "--duration", "0.1", "--sensors", "ins,gps"]) == 2
    assert "--sensors 'ins,gps': 'gps' not a sensor" in capsys.readouterr().err
    errs.write_text("imu: {rate: -1}\n")
    assert main(["measure", "-o", str(tmp_path / "y"), "--duration", "0.1", "--sensor-errors", str(errs)]) == 2
    assert "imu.rate' must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


@pytest.mark.parametrize("span", [2.5, 3.0])
def test_clock_check_on_short_drives(drive_long, span):
    """Drives of 2.5-4 s are clock-checked in the band 2/T-2.5 Hz: no offset reads under 10
    ms, within the 20 ms tolerance (measured up to 7.7 ms on 2.5 s slices: the band's bias),
    and +/-60 ms offsets are refused with their size (within 30 ms), from two start times."""
    import re
    from roadcalc_ros.io.sensors import SensorError, SensorReport, check_clocks
    t, W, truth, rec = drive_long
    for t0 in (1.0, 2.0):
        k0, k1 = int(round(t0 * 1000)), int(round((t0 + span) * 1000)) + 1
        tt, ww = t[k0:k1], W[:, k0:k1]
        m = rec.imu
        for off in (0.0, 0.06, -0.06):
            sel = (m.t + off >= tt[0] - 0.006) & (m.t + off <= tt[-1] + 0.006)
            r = SensorRecords(imu=ImuRecord(t=m.t[sel] + off, gyro=m.gyro[sel],
                                            accel=m.accel[sel]))
            rep = SensorReport()
            if off == 0.0:
                out = check_clocks("bag", r, tt, ww, 0.02, rep)
                assert abs(out[IMU_TOPIC]) < 0.01, (t0, span, out)
                assert not rep.clock_skipped
            else:
                with pytest.raises(SensorError, match="clock offset") as ei:
                    check_clocks("bag", r, tt, ww, 0.02, rep)
                got = float(re.search(r"clock offset ([+-][\d.]+) ms", str(ei.value)).group(1))
                assert abs(got * 1e-3 - off) < 0.03, (t0, span, off, got)


def test_clock_check_skipped_below_its_minimum_says_so(drive_long, tmp_path, capsys):
    """Under CLOCK_MIN_SPAN (2.5 s) of overlap the clocks are not checked; the invert summary
    line and the guide record say so and why (a 1.5 s drive)."""
    from roadcalc_ros.io.meta import read_meta
    from roadcalc_ros.io.sensors import CLOCK_MIN_SPAN
    assert CLOCK_MIN_SPAN == 2.5
    t, W, truth, rec = drive_long
    n = 1501
    short = SensorRecords(odom=_cut(rec.odom, t[n - 1]), imu=_cut(rec.imu, t[n - 1]),
                          joints=_cut(rec.joints, t[n - 1]))
    bag = _write(tmp_path / "short", t[:n], W[:, :n], short)
    capsys.readouterr()
    assert _invert(bag, tmp_path / "out", "--guide", "ins") == 0
    line = capsys.readouterr().out
    assert (f"clock check skipped ({IMU_TOPIC}: 1.50 s of overlap with the loads, the "
            f"cross-correlation needs 2.5 s; {ODOM_TOPIC}: 1.50 s") in line, line
    g = read_meta(tmp_path / "out")["guide"]
    assert set(g["clock_skipped"]) == {ODOM_TOPIC, IMU_TOPIC} and not g["clock_offset"]


def test_sensor_writer_batched_bytes_are_the_typestores(drive_long, tmp_path):
    """The one sensor writer (io.sensors.write_sensors, batched, also behind io.exchange's
    write_imu / write_joint_states): every message, read with the mcap reader, is the
    typestore's CDR of the message it decodes to (rosbags), and the values read back equal
    the records exactly - with and without an IMU orientation and covariances."""
    from mcap.reader import make_reader
    from roadcalc_ros.io import exchange
    from roadcalc_ros.io.sensors import read_sensors
    t, W, truth, rec = drive_long
    m = rec.imu
    with_q = ImuRecord(t=m.t, gyro=m.gyro, accel=m.accel,
                       rpy=np.column_stack((0.01 * np.sin(m.t), 0.02 * np.cos(m.t), 0.3 * m.t)))
    cases = {"plain": (rec, {}),
             "orientation": (SensorRecords(odom=rec.odom, imu=with_q, joints=rec.joints),
                             {"imu_noise": (1e-6, 1e-4)})}
    for name, (r, kw) in cases.items():
        bag = tmp_path / name
        with BagWriter(bag) as wr:
            write_sensors(wr, r, **kw)
            store = wr.typestore
        n = 0
        for f in sorted(bag.glob("*.mcap")):
            with open(f, "rb") as fh:
                for sch, ch, msg in make_reader(fh).iter_messages():
                    typ = {ODOM_TOPIC: "nav_msgs/msg/Odometry", IMU_TOPIC: IMU_TYPE,
                           JOINTS_TOPIC: "sensor_msgs/msg/JointState"}[ch.topic]
                    dec = store.deserialize_cdr(bytes(msg.data), typ)
                    assert bytes(store.serialize_cdr(dec, typ)) == bytes(msg.data)
                    assert msg.log_time == dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec
                    n += 1
        assert n == rec.odom.t.size + m.t.size + rec.joints.t.size
        back, _ = read_sensors(bag)
        np.testing.assert_array_equal(back.imu.accel, r.imu.accel)
        np.testing.assert_array_equal(back.imu.gyro, r.imu.gyro)
        np.testing.assert_array_equal(back.joints.angle, r.joints.angle)
        np.testing.assert_array_equal(back.odom.position, r.odom.position)
        np.testing.assert_array_equal(back.odom.pose_cov, r.odom.pose_cov)
        if r.imu.rpy is not None:
            np.testing.assert_allclose(back.imu.rpy, r.imu.rpy, rtol=0, atol=1e-12)
    # io.exchange's writers are the same (same bytes per message)
    with BagWriter(tmp_path / "ex") as wr:
        exchange.write_imu(wr, m)
        exchange.write_joint_states(wr, rec.joints)
    a = read_topics_arrays(tmp_path / "ex", [IMU_TOPIC])[IMU_TOPIC]
    np.testing.assert_array_equal(a[0], m.t)
