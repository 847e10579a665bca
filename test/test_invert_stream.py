"""The streamed ``roadcalc invert`` (issue 10, point 3): equal to the whole-array path, bounded
pieces (windowed guidance table, inverters releasing states), bad input mid-stream."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS

REF = Path(__file__).resolve().parents[1] / "bags" / "ref_isoC_50kmh_10s"


def _raw(path):
    from roadcalc_ros.io.bags import _open_reader, _read_raw
    r = _open_reader(Path(path))
    try:
        topics = sorted(r.topics)
        return {t: [(lt, bytes(b)) for lt, b in v] for t, v in _read_raw(r, Path(path), topics).items()}
    finally:
        r.close()


def test_stream_equals_whole_array_on_reference_drive(tmp_path, monkeypatch):
    """Small windows (777 samples, not a divisor of the drive) against --no-stream: every
    message byte-identical except the profiles, which agree to 1e-9 of their range (rounding of
    the inverters' windowed FIR/recursion); the default switches to streaming above the
    threshold."""
    from roadcalc_ros.cli.invert import invert_bag
    from roadcalc_ros.io import invert_stream
    from roadcalc_ros.io.bags import read_drive

    whole = invert_bag(REF, tmp_path / "whole", stream=False, guide="truth")
    monkeypatch.setattr(invert_stream, "STREAM_ABOVE", 5000)       # the drive has 10001
    streamed = invert_bag(REF, tmp_path / "str", window=777, guide="truth")
    assert streamed.get("streamed") and "streamed" not in whole
    assert streamed["samples"] == whole["samples"] == 10001
    assert streamed["residual_max"] == pytest.approx(whole["residual_max"], rel=1e-6)
    a, b = _raw(tmp_path / "whole"), _raw(tmp_path / "str")
    assert sorted(a) == sorted(b)
    for topic in a:
        if topic.startswith("/road/"):
            continue
        assert a[topic] == b[topic], topic
    da, db = read_drive(tmp_path / "whole"), read_drive(tmp_path / "str")
    assert np.array_equal(da.stamps_ns, db.stamps_ns)
    for w in WHEELS:
        ua, ub = da.profiles[w], db.profiles[w]
        err = np.abs(ua - ub).max(axis=0) / np.abs(ua).max(axis=0)
        assert err.max() <= 1e-9, (w, err)
        assert err.max() > 0 or np.array_equal(ua, ub)


def test_nan_mid_stream_exits_2_and_leaves_nothing(tmp_path, capsys):
    from roadcalc_ros.cli import main
    from roadcalc_ros.io.bags import BagWriter, read_drive

    d = read_drive(REF)
    W = d.wrench_array()[:, :3000].copy()
    W[1, 1700, 2] = np.nan
    bag = tmp_path / "nan_drive"
    with BagWriter(bag, validate=False) as wr:
        wr.write_wrenches(d.t[:3000], W)
    out = tmp_path / "out"
    rc = main(["invert", str(bag), "-o", str(out), "--speed", "50", "--stream",
               "--window", "500"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "/spindle/fr/wrench" in err[0] and "sample 1700" in err[0] \
        and "Fz" in err[0], err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan_drive"]   # no temp dir left


N_SENSOR = 5001        # 5 s at 1 kHz: the clock check needs >= 4 s of overlap


def _cut(r, t_end):
    k = r.t <= t_end + 1e-12
    return type(r)(**{f: (getattr(r, f)[k] if isinstance(getattr(r, f), np.ndarray)
                          else getattr(r, f)) for f in r.__dataclass_fields__})


def _sensor_drive(path, shift_imu=0.0):
    """The first 5 s of the shipped drive as a real drive holds it: loads and the recorded
    sensors (INS, IMU, wheel angles), no /truth (what ``roadcalc strip-truth`` leaves)."""
    from roadcalc_ros.core.models.sensors import SensorRecords
    from roadcalc_ros.io.bags import BagWriter, read_drive
    from roadcalc_ros.io.sensors import read_sensors, write_sensors

    d = read_drive(REF)
    t, W = d.t[:N_SENSOR], d.wrench_array()[:, :N_SENSOR]
    rec, _ = read_sensors(REF)
    cut = SensorRecords(odom=_cut(rec.odom, t[-1]), imu=_cut(rec.imu, t[-1] - shift_imu),
                        joints=_cut(rec.joints, t[-1]))
    if shift_imu:
        cut.imu.t = cut.imu.t + shift_imu
    with BagWriter(path) as wr:
        wr.write_wrenches(t, W)
        write_sensors(wr, cut)
    return path


@pytest.fixture(scope="module")
def sensor_bag(tmp_path_factory):
    return _sensor_drive(tmp_path_factory.mktemp("sensor_drive") / "drive")


@pytest.mark.parametrize("setup", ["ins", "imu", "wheels"])
def test_sensor_guided_stream_equals_whole(sensor_bag, tmp_path, monkeypatch, setup):
    """A sensor-guided drive streamed in 7 windows of 777 samples (shorter than the imu/wheels
    estimators' 1 s start window: no guidance row in the first window) against --no-stream:
    every message byte-identical except the profiles - the wrenches, the spindle states, the
    guidance record /roadcalc/guide/*, and /roadcalc/invert (target speed, x0, clock offsets,
    estimator summary): the estimator and step 1 are sequential recursions with carried state
    and the whole-drive figures are computed from the same arrays, so the arithmetic is the
    same; the profiles agree to 1e-9 of their range (the inverters' windowed FIR/recursion
    rounds differently, measured ~1e-15). The default streams above the threshold."""
    from roadcalc_ros.cli.invert import invert_bag
    from roadcalc_ros.io import invert_stream
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.guidance import GUIDE_CHASSIS_TOPIC, GUIDE_SPIN_TOPIC
    from roadcalc_ros.io.meta import read_meta

    whole = invert_bag(sensor_bag, tmp_path / "whole", stream=False, guide=setup)
    monkeypatch.setattr(invert_stream, "STREAM_ABOVE", 4000)
    streamed = invert_bag(sensor_bag, tmp_path / "str", window=777, guide=setup)
    assert streamed.get("streamed") and streamed["guide"] == whole["guide"] == setup
    assert streamed["target_speed"] == whole["target_speed"]
    assert streamed["bridged"] == whole["bridged"]
    assert streamed["residual_max"] == pytest.approx(whole["residual_max"], rel=1e-6)
    a, b = _raw(tmp_path / "whole"), _raw(tmp_path / "str")
    assert sorted(a) == sorted(b)
    assert {GUIDE_CHASSIS_TOPIC, GUIDE_SPIN_TOPIC} <= set(a)
    for topic in a:
        if not topic.startswith("/road/"):
            assert a[topic] == b[topic], topic
    meta = read_meta(tmp_path / "str")
    assert meta["guide"]["setup"] == setup
    assert meta["target_speed"] == pytest.approx(50 / 3.6, rel=0.02)
    if setup != "wheels":       # the clock check ran (>= 4 s) and found the clocks in step
        assert all(abs(v) < 0.02 for v in meta["guide"]["clock_offset"].values())
        assert meta["guide"]["clock_offset"]
    da, db = read_drive(tmp_path / "whole"), read_drive(tmp_path / "str")
    for w in WHEELS:
        ua, ub = da.profiles[w], db.profiles[w]
        err = np.abs(ua - ub).max(axis=0) / np.abs(ua).max(axis=0)
        assert err.max() <= 1e-9, (w, err)


def test_sensor_guided_stream_theorem2(sensor_bag, tmp_path, capsys):
    """``roadcalc invert --stream`` of a sensor drive (CLI): its summary line, and ``roadcalc
    simulate`` of the result: system AB of the same vehicle, started at step 1's start state and
    guided by the recorded /roadcalc/guide/*, driven by u reproduces the measured loads
    (Theorem 2; bounds of test_theorem2 / test_guidance: forces 1e-3, torques 1e-2)."""
    from roadcalc_ros.cli import main
    from roadcalc_ros.cli.simulate import simulate_bag
    from roadcalc_ros.core.metrics import rms_error
    from roadcalc_ros.io.bags import read_drive

    out = tmp_path / "inv"
    assert main(["invert", str(sensor_bag), "-o", str(out), "--stream", "--window",
                 "1500"]) == 0
    line = capsys.readouterr().out
    assert "guided by the ins sensors" in line and f"{N_SENSOR} samples" in line, line
    sim = simulate_bag(out, None, vehicle="ref")
    assert sim["guided"] and sim["same_vehicle"]
    W = read_drive(out).wrench_array()
    e = np.array([[rms_error(W[j, :, c], sim["wrench"][j, :, c]) for c in range(6)]
                  for j in range(4)])
    assert e[:, :3].max() < 1e-3 and e[:, 3:].max() < 1e-2, e


def test_sensor_check_after_the_first_pass_exits_2_and_leaves_nothing(tmp_path, capsys):
    """A check that needs the whole drive (the IMU clock 60 ms late against the loads) fails
    after the streamed first pass: one line naming bag and topic, exit 2, nothing written."""
    from roadcalc_ros.cli import main

    bag = _sensor_drive(tmp_path / "late_imu", shift_imu=0.06)
    out = tmp_path / "out"
    rc = main(["invert", str(bag), "-o", str(out), "--stream", "--window", "1000"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "/chassis/imu" in err[0] and "clock offset" in err[0], err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["late_imu"]   # no temp dir left


def test_states_in_input_cannot_stream(tmp_path, capsys):
    """What still cannot stream: a drive whose step 1 is done (spindle states in the input):
    --stream is refused with one line, --no-stream inverts it."""
    from roadcalc_ros.cli import main
    from roadcalc_ros.io.bags import BagWriter, read_drive

    d = read_drive(REF)
    bag = tmp_path / "states"
    pos = np.zeros((4, 200, 6))
    with BagWriter(bag) as wr:
        wr.write_wrenches(d.t[:200], d.wrench_array()[:, :200])
        wr.write_states(d.t[:200], pos, pos, pos)
    rc = main(["invert", str(bag), "-o", str(tmp_path / "out"), "--stream"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--no-stream" in err[0] and "state" in err[0], err
    assert not (tmp_path / "out").exists()


def test_stream_table_equals_whole_drive_table():
    """The windowed guidance table gives step 1's whole-drive values bit for bit."""
    from roadcalc_ros.core.method.step1 import _RefTable
    from roadcalc_ros.core.method.streaming import StreamTable

    rng = np.random.default_rng(3)
    r = np.cumsum(rng.standard_normal((1203, 6)), axis=0)
    h = 1 / 2000
    ref = _RefTable(r, h, 0.0, "reference", 6)
    for win in (2, 7, 500):
        tab = StreamTable(h, "reference", 6)
        k2 = 0
        for s in range(0, r.shape[0], win):
            tab.extend(r[s:s + win])
            if s + win >= r.shape[0]:
                tab.close()
            top = 2 * (r.shape[0] - 1) if tab.closed else 2 * (min(s + win, r.shape[0]) - 2)
            while k2 <= top:
                assert np.array_equal(tab.at(k2), ref.at(k2)), (win, k2)
                k2 += 1
        assert k2 == 2 * r.shape[0] - 1
    with pytest.raises(ValueError, match="sample 3 needed"):
        t = StreamTable(h, "reference", 6)
        t.extend(r[:3])
        t.at(4)                      # node 2's rate needs sample 3 (or the end of the drive)


@pytest.mark.parametrize("model", ["diagonal", "nonlinear"])
def test_inverter_release_states_same_profiles(model):
    """Windows with release_states give the profiles and states of one push without it."""
    from roadcalc_ros.io.config import load_surrogate
    from roadcalc_ros.core.models.surrogates import from_config

    cfg = load_surrogate(None if model == "diagonal" else
                         str(REF.parents[1] / "config" / "surrogate_nl.yaml"))
    sur = from_config(cfg)
    assert sur.name == model
    n, h = 900, 1e-3
    t = np.arange(n) * h
    q = np.column_stack([0.01 * np.sin(2 * np.pi * f * t) for f in (1, 2, 3, 4, 5, 6)])
    v = np.gradient(q, h, axis=0)
    a = np.gradient(v, h, axis=0)
    w = np.column_stack([100 * np.sin(2 * np.pi * 3 * t + c) for c in range(6)])
    w[:, 2] += 4000.0
    one = sur.inverter("fl", h)
    u1 = np.concatenate([one.push(q, v, a, w)[1], one.finish()[1]])
    qb1, vb1 = one.state()
    inv = sur.inverter("fl", h)
    us, qbs = [], []
    for s in range(0, n, 97):
        f, u = inv.push(q[s:s + 97], v[s:s + 97], a[s:s + 97], w[s:s + 97])
        us.append(u)
        qb, _ = inv.state()
        assert inv.state_offset == sum(x.shape[0] for x in qbs)
        qbs.append(qb)
        inv.release_states()
    us.append(inv.finish()[1])
    qbs.append(inv.state()[0])
    u2, qb2 = np.concatenate(us), np.concatenate(qbs)
    assert u2.shape == u1.shape == (n, 6) and qb2.shape == qb1.shape
    scale = np.abs(u1).max(axis=0)
    assert (np.abs(u2 - u1).max(axis=0) / scale).max() <= 1e-9
    assert np.abs(qb2 - qb1).max() <= 1e-9 * np.abs(qb1).max()


def test_batched_sensor_read_equals_whole_read():
    """The streamed invert's batched decode of the sensor topics (333 messages a batch) gives
    read_topics_arrays' arrays exactly, and read_sensors the same records."""
    from roadcalc_ros.io.bags import read_topics_arrays
    from roadcalc_ros.io.drive_stream import read_topics_batched
    from roadcalc_ros.io.sensors import IMU_TOPIC, JOINTS_TOPIC, ODOM_TOPIC, read_sensors

    topics = [ODOM_TOPIC, IMU_TOPIC, JOINTS_TOPIC]
    a = read_topics_arrays(REF, topics)
    b = read_topics_batched(REF, topics, batch=333)
    for tp in topics:
        assert np.array_equal(a[tp][0], b[tp][0]) and a[tp][0].size > 333, tp
        assert sorted(a[tp][1]) == sorted(b[tp][1])
        for k, v in a[tp][1].items():
            assert type(v) is type(b[tp][1][k]) and np.array_equal(v, b[tp][1][k]), (tp, k)
    ra, _ = read_sensors(REF)
    rb, _ = read_sensors(REF, batched=True)
    for name in ("odom", "imu", "joints"):
        x, y = getattr(ra, name), getattr(rb, name)
        for f in x.__dataclass_fields__:
            u, v = getattr(x, f), getattr(y, f)
            assert (u is None and v is None) or np.array_equal(u, v), (name, f)


def test_batched_merge_of_ragged_and_changing_batches():
    """The batch merge falls back to one array per message when a sequence's length changes
    between batches (as one decode of all messages gives it), and keeps strings whole."""
    from roadcalc_ros.io.drive_stream import _Merge

    m = _Merge()
    m.total = 5
    m.append((np.arange(2.0), {"a": np.ones((2, 3)), "s": np.array(["x", "y"]),
                               "b": np.zeros(2)}))
    m.append((np.arange(2.0, 5.0), {"a": [np.ones(2), np.ones(4), np.ones(3)],
                                    "s": np.array(["zz", "w", "v"]), "b": np.ones(3)}))
    t, f = m.result()
    assert np.array_equal(t, np.arange(5.0)) and list(f) == ["a", "s", "b"]
    assert isinstance(f["a"], list) and [len(r) for r in f["a"]] == [3, 3, 2, 4, 3]
    assert f["s"].tolist() == ["x", "y", "zz", "w", "v"]
    assert np.array_equal(f["b"], [0, 0, 1, 1, 1])


@pytest.mark.parametrize("group_bytes", [1 << 20, 64 << 20])
def test_truth_copy_by_chunk_groups_equals_message_by_message(tmp_path, monkeypatch, group_bytes):
    """``drive_stream.copy_topics`` (the streamed invert's /truth copy) by groups of chunks -
    several groups of ~1 MB, or one - writes every message as rosbags' message-by-message copy
    does (same stamps and bytes per topic), and counts them."""
    from roadcalc_ros.io import drive_stream as ds
    from roadcalc_ros.io.bags import BagWriter, _open_reader
    from roadcalc_ros.io.truth import bag_topics

    topics = {t: m for t, m in bag_topics(REF).items() if t.startswith("/truth/")}
    assert len(topics) >= 10
    groups = []
    orig = ds._copy_grouped

    def counting(*a):
        from roadcalc_ros.io import mcapfast
        groups.append(sum(1 for _ in mcapfast.read_raw_groups(a[1], list(a[3]), a[4], group_bytes)))
        return orig(*a)
    monkeypatch.setattr(ds, "COPY_GROUP_BYTES", group_bytes)
    monkeypatch.setattr(ds, "_copy_grouped", counting)
    with BagWriter(tmp_path / "grouped") as wr:
        got = ds.copy_topics(REF, wr, topics)
    assert (groups[0] > 5) == (group_bytes < (8 << 20))
    monkeypatch.setattr(ds, "_copy_grouped", lambda *a: False)   # rosbags, message by message
    with BagWriter(tmp_path / "plain") as wr:
        want = ds.copy_topics(REF, wr, topics)
    assert got == want and set(got) == set(topics) and sum(v == 10001 for v in got.values()) >= 10
    a, b = _raw(tmp_path / "grouped"), _raw(tmp_path / "plain")
    assert sorted(a) == sorted(topics) and all(a[t] == b[t] for t in topics)
    r = _open_reader(tmp_path / "grouped")                   # metadata.yaml's counts
    assert {c.topic: c.msgcount for c in r.connections} == got
    r.close()


def test_a_chunk_group_it_cannot_read_is_read_by_rosbags_from_there_on(tmp_path, monkeypatch):
    """When a later group of chunks cannot be cut out with numpy (an index or record not as
    expected, a checksum: ``read_raw_groups`` yields None), the drive stream's pass and the
    /truth copy go on through rosbags after the messages already taken: per topic the same
    messages as rosbags alone, none twice."""
    from roadcalc_ros.io import drive_stream as ds
    from roadcalc_ros.io import mcapfast
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.truth import bag_topics

    real = mcapfast.read_raw_groups

    firsts = []

    def first_group_then_none(*a):
        first = next(real(*a))
        firsts.append(sum(len(v) for v in first.values()))
        yield first
        yield None
    topics = {t: m for t, m in bag_topics(REF).items() if t.startswith("/truth/")}
    monkeypatch.setattr(ds, "COPY_GROUP_BYTES", 2 << 20)
    monkeypatch.setattr(ds, "GROUP_BYTES", 2 << 20)
    whole = ds.DriveStream(REF)
    names = [ds.wrench_topic("fl"), ds.CHASSIS_TOPIC]

    def seq(stream):
        out = {t: [] for t in names}
        for t, ns, raw in stream._messages(names):
            out[t].append((ns, bytes(raw)))
        return out
    want = seq(whole)
    monkeypatch.setattr(mcapfast, "read_raw_groups", first_group_then_none)
    got = seq(whole)
    assert all(len(want[t]) == 10001 for t in names)
    assert 0 < firsts[0] < 2 * 10001                             # rosbags read the rest
    assert got == want
    with BagWriter(tmp_path / "c") as wr:
        counts = ds.copy_topics(REF, wr, topics)
    assert sum(v == 10001 for v in counts.values()) >= 10
    monkeypatch.setattr(mcapfast, "read_raw_groups", real)
    a = _raw(tmp_path / "c")
    with BagWriter(tmp_path / "d") as wr:
        ds.copy_topics(REF, wr, topics)
    b = _raw(tmp_path / "d")
    assert all(a[t] == b[t] for t in topics)
