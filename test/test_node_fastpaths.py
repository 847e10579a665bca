"""Issue 12, burst at small windows: the nodes' per-message fast paths give what the general
paths give.

- ``SensorInbox.add_raw`` (the vehicle node's raw sensor subscriptions: CDR bytes read
  without rclpy's conversion into Python messages) collects the same rows as ``add`` of the
  deserialised message, for frame names of every length mod 8 (CDR alignment), any joint
  order, empty and odd sequences, and reports the same problems; bytes of another layout
  give False (the node deserialises them then);
- ``window_from_msg``'s fast check accepts exactly what ``Window.from_flat`` accepts, with the
  same arrays, and a bad window raises ``from_flat``'s error, naming the place;
- a window message reused for every publication serialises to what a fresh one does;
- ``ProgressReporter`` coalesces the reports made while the executor is busy into one
  publication of the latest value, and never withholds the last one;
- ``WindowEncoder``'s bytes (what the nodes publish) read as the message ``fill_window_msg``
  fills, and it fills that message where its layout is not rclpy's; equal window bytes taken
  by several subscriptions are parsed once, a bad one rejected by each; ``FastLogger`` writes
  rclpy's line.
"""
from __future__ import annotations

import array
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState

from roadcalc_ros.io.stream import Window, WindowError
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import fill_window_msg, window_from_msg
from roadcalc_ros.nodes.sensors import SensorInbox, parse_raw

RNG = np.random.default_rng(12)


def _odom(t_ns, frame="odom", child="base_link"):
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id, m.child_frame_id = frame, child
    v = RNG.normal(size=13).tolist()
    p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = v[:7]
    tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = v[7:]
    m.pose.covariance = RNG.normal(size=36).tolist()
    m.twist.covariance = RNG.normal(size=36).tolist()
    return m


def _imu(t_ns, frame="imu_link", has_q=True):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id = frame
    v = RNG.normal(size=10).tolist()
    o, g, a = m.orientation, m.angular_velocity, m.linear_acceleration
    o.x, o.y, o.z, o.w = v[:4]
    g.x, g.y, g.z, a.x, a.y, a.z = v[4:]
    m.orientation_covariance = ([0.1] if has_q else [-1.0]) + RNG.normal(size=8).tolist()
    m.angular_velocity_covariance = RNG.normal(size=9).tolist()
    m.linear_acceleration_covariance = RNG.normal(size=9).tolist()
    return m


def _joints(t_ns, names=("fl", "fr", "rl", "rr"), n=4, nv=4, frame="", effort=0):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id = frame
    m.name = list(names)
    m.position = RNG.normal(size=n).tolist()
    m.velocity = RNG.normal(size=nv).tolist()
    m.effort = RNG.normal(size=effort).tolist()
    return m


def _both(messages, attr):
    """(rows, reports) of ``add`` of each message and of ``add_raw`` of its CDR bytes."""
    out = []
    for raw in (False, True):
        reports = []
        inbox = SensorInbox(reports.append)
        for m in messages:
            if raw:
                b = serialize_message(m)
                if not inbox.add_raw(attr, b):       # as the vehicle node: deserialised then
                    assert len(getattr(m, "velocity", (1,))) == 0, m   # (only the empty one)
                    inbox.add(attr, deserialize_message(b, type(m)))
            else:
                inbox.add(attr, m)
        out.append((inbox.take(), reports, dict(inbox.received)))
    return out


def _assert_same_records(a, b):
    for ra, rb in zip(a, b):
        assert (ra is None) == (rb is None)
        if ra is None:
            continue
        for k, va in vars(ra).items():
            vb = getattr(rb, k)
            if va is None or vb is None:
                assert va is None and vb is None, k
            else:
                np.testing.assert_array_equal(va, vb, err_msg=k)


@pytest.mark.parametrize("attr", ["odom", "imu", "joints"])
def test_raw_sensor_messages_give_the_rows_of_the_messages(attr):
    """Frame ids of 0..9 characters move every later field through all CDR alignments; a
    stamp that goes back, wrong frames, a joint order other than fl fr rl rr, wrong joint
    names and lengths (0 and 5 values, a trailing effort) are reported alike."""
    msgs = []
    t = 1_700_000_000_123_456_789
    for k in range(10):
        t += 1_000_000 + 7 * k
        if attr == "odom":
            msgs.append(_odom(t, child="base_link" if k != 6 else "chassis" + "x" * k))
            if k == 3:
                msgs.append(_odom(t + 1, frame="map"))
        elif attr == "imu":
            msgs.append(_imu(t, frame="imu_link" if k != 5 else "i" * k, has_q=k % 2 == 0))
        else:
            msgs.append(_joints(t, frame="x" * k, effort=k % 3,
                                names=("rr", "fl", "rl", "fr") if k >= 4 else
                                ("fl", "fr", "rl", "rr")))
            if k == 7:
                msgs += [_joints(t + 1, names=("fl", "fr", "rl", "xx")),
                         _joints(t + 2, n=5, names=("fl", "fr", "rl", "rr", "fl")),
                         _joints(t + 3, nv=0)]
        if k == 2:
            msgs.append(msgs[-1])        # same stamp: not after the previous one
    (rec_msg, rep_msg, n_msg), (rec_raw, rep_raw, n_raw) = _both(msgs, attr)
    assert rep_msg == rep_raw and n_msg == n_raw
    assert len(rep_msg) >= 2, rep_msg        # the cases above were reported
    _assert_same_records(rec_msg, rec_raw)
    assert any(r is not None for r in rec_msg)


def test_raw_bytes_of_another_layout_are_refused():
    m = _joints(1_000_000_000)
    b = serialize_message(m)
    assert parse_raw("joints", b[:20]) is None              # cut short
    assert parse_raw("joints", b"\x00\x00" + b[2:]) is None  # big-endian CDR: not parsed here
    assert parse_raw("imu", serialize_message(_imu(5))[:40]) is None
    inbox = SensorInbox(lambda s: None)
    assert not inbox.add_raw("odom", serialize_message(_odom(5))[:100])
    assert inbox.received["odom"] == 0


def _window(cls, n, wheel="fl", **over):
    m = cls()
    fields = {"WrenchWindow": ("wrench",), "RoadProfileWindow": ("displacement",),
              "SpindleStateWindow": ("position", "velocity", "acceleration")}[cls.__name__]
    arrays = {f: RNG.normal(size=(n, 6)) for f in fields}
    fill_window_msg(m, wheel=wheel, first_sample=17, sample_period=1e-3, final=False,
                    t0=12.345, **arrays)
    for k, v in over.items():
        setattr(m, k, v)
    return m, arrays


def test_window_fast_check_equals_from_flat():
    for cls in (WrenchWindow, SpindleStateWindow, RoadProfileWindow):
        m, arrays = _window(cls, 7)
        w = window_from_msg(m, where="x")
        ref = Window.from_flat(wheel=m.wheel, first_sample=m.first_sample,
                               sample_period=m.sample_period, final=m.final,
                               t0=m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, where="x",
                               **{f: np.asarray(a).ravel() for f, a in arrays.items()})
        assert (w.wheel, w.first_sample, w.sample_period, w.final, w.t0) == \
            (ref.wheel, ref.first_sample, ref.sample_period, ref.final, ref.t0)
        assert w.arrays.keys() == ref.arrays.keys()
        for f in arrays:
            np.testing.assert_array_equal(w.arrays[f], arrays[f])
            assert w.arrays[f].shape == (7, 6)


@pytest.mark.parametrize("case", ["nan", "inf", "length", "empty", "mismatch", "wheel", "period"])
def test_bad_window_raises_from_flats_error(case):
    cls = SpindleStateWindow
    m, _ = _window(cls, 5)
    if case == "nan":
        a = np.asarray(m.velocity)
        a[13] = np.nan
        m.velocity = array.array("d", a.tobytes())
    elif case == "inf":
        a = np.asarray(m.position)
        a[29] = -np.inf
        m.position = array.array("d", a.tobytes())
    elif case == "length":
        m.position = array.array("d", bytes(8 * 31))
    elif case == "empty":
        for f in ("position", "velocity", "acceleration"):
            setattr(m, f, array.array("d"))
    elif case == "mismatch":
        m.acceleration = array.array("d", bytes(8 * 24))
    elif case == "wheel":
        m.wheel = "xx"
    else:
        m.sample_period = 0.0
    calls = []

    def where():
        calls.append(1)
        return "topic t (first_sample 17)"
    with pytest.raises(WindowError) as fast:
        window_from_msg(m, where=where)
    with pytest.raises(WindowError) as ref:
        Window.from_flat(wheel=m.wheel, first_sample=m.first_sample,
                         sample_period=m.sample_period, final=m.final, t0=0.0,
                         where="topic t (first_sample 17)",
                         **{f: np.asarray(getattr(m, f)) for f in ("position", "velocity",
                                                                   "acceleration")})
    assert str(fast.value) == str(ref.value)
    assert str(fast.value).startswith("topic t (first_sample 17): ")
    assert calls == [1]
    if case == "nan":
        assert "sample 19 (channel 1" in str(fast.value)       # 17 + 13 // 6, 13 % 6


def test_reused_window_message_serialises_like_a_fresh_one():
    reused = WrenchWindow()
    for k, n in enumerate((50, 3, 50, 1)):
        a = RNG.normal(size=(n, 6))
        kw = dict(wheel="rl", first_sample=100 + k, sample_period=1e-3, final=k == 3,
                  t0=1.5 + k, wrench=a)
        fresh = serialize_message(fill_window_msg(WrenchWindow(), **kw))
        again = serialize_message(fill_window_msg(reused, **kw))
        # (bytes may differ only in CDR padding, which rclpy leaves undefined)
        assert len(again) == len(fresh)
        back = deserialize_message(fresh, WrenchWindow)
        assert deserialize_message(again, WrenchWindow) == back
        np.testing.assert_array_equal(np.asarray(back.wrench).reshape(-1, 6), a)


def test_progress_reports_coalesce_and_the_last_is_published(ros_context):
    """Five reports inside one callback: one publication, of the last value (EventsExecutor:
    the timer runs after what was queued; SingleThreadedExecutor: at its next spin)."""
    import rclpy
    from diagnostic_msgs.msg import KeyValue

    from conftest import uniq
    from roadcalc_ros.nodes.common import PROGRESS_QOS, PROGRESS_TOPIC, ProgressReporter
    from roadcalc_ros.nodes.entry import make_executor

    ns = uniq("progress_coalesce")
    node = rclpy.create_node("consumer", context=ros_context, namespace=ns)
    listener = rclpy.create_node("listener", context=ros_context, namespace=ns)
    heard = []
    listener.create_subscription(KeyValue, PROGRESS_TOPIC, lambda m: heard.append(m.value),
                                 PROGRESS_QOS)
    rep = ProgressReporter(node)
    ex = make_executor(ros_context)
    ex.add_node(node)
    ex.add_node(listener)
    t_end = time.monotonic() + 10
    while rep._pub.get_subscription_count() < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    kick = node.create_timer(0.0, lambda: ([rep.report(v) for v in (50, 100, 100, 150, 200)],
                                           kick.cancel()))

    def spin(until):
        t_end = time.monotonic() + 5
        while not until() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
    spin(lambda: heard)
    spin(lambda: False if time.monotonic() < t_end else True)   # nothing more comes
    assert heard == ["200"], heard
    rep.report(200)                 # unchanged: nothing
    rep.report(250)
    spin(lambda: len(heard) > 1)
    assert heard == ["200", "250"], heard
    ex.shutdown()


@pytest.mark.parametrize("cls", [WrenchWindow, SpindleStateWindow, RoadProfileWindow])
def test_raw_window_reads_like_the_message(cls):
    """``window_msg`` of a window's CDR bytes (the nodes' raw subscriptions) gives the fields
    and arrays of the deserialised message, for wheel and frame names of every length mod 8
    (alignment), both ``final`` values and first samples beyond 2**32; the arrays writable
    and aligned like a message's (the compiled kernels take them); empty arrays (another
    alignment) and bytes of another layout go through rclpy's deserialisation."""
    from roadcalc_ros.nodes.common import RawWindowMsg, parse_window, window_msg

    fields = {"WrenchWindow": ("wrench",), "RoadProfileWindow": ("displacement",),
              "SpindleStateWindow": ("position", "velocity", "acceleration")}[cls.__name__]
    for k in range(9):
        m, _ = _window(cls, 1 + 5 * k, wheel="fl" if k % 3 else "w" * k,
                       first_sample=2**33 + k, final=bool(k % 2))
        m.header.frame_id = "f" * k
        b = serialize_message(m)
        got = window_msg(b, cls)
        assert isinstance(got, RawWindowMsg)
        ref = deserialize_message(b, cls)
        assert (got.wheel, got.first_sample, got.sample_period, got.final, got.header.frame_id,
                got.header.stamp.sec, got.header.stamp.nanosec) == \
            (ref.wheel, ref.first_sample, ref.sample_period, ref.final, ref.header.frame_id,
             ref.header.stamp.sec, ref.header.stamp.nanosec)
        for f in fields:
            a = getattr(got, f)
            np.testing.assert_array_equal(a, np.asarray(getattr(ref, f)))
            assert a.flags.writeable and a.flags.aligned and a.dtype == np.float64
        w, wr = (window_from_msg(x, where="t") if x.wheel in ("fl",) else None for x in (got, ref))
        if w is not None:
            assert (w.first_sample, w.t0, w.final) == (wr.first_sample, wr.t0, wr.final)
    m, _ = _window(cls, 3)
    for f in fields:
        setattr(m, f, array.array("d"))
    b = serialize_message(m)
    assert parse_window(b, cls.__name__) is None
    back = window_msg(b, cls)
    assert not isinstance(back, RawWindowMsg) and back == deserialize_message(b, cls)
    assert parse_window(b[:30], cls.__name__) is None
    assert parse_window(b"\x00\x00" + serialize_message(_window(cls, 2)[0])[2:],
                        cls.__name__) is None         # big-endian CDR: not read here
    msg = _window(cls, 2)[0]
    assert window_msg(msg, cls) is msg                # a message object: as it is


def test_latency_runs_equal_the_per_sample_search():
    """The inversion node's per-sample latency bookkeeping as runs (issue 12) gives, for every
    sample, the window index that the per-sample search gave (clamped to the last window)."""
    from roadcalc_ros.nodes.inversion import _runs

    for trial in range(300):
        ends = np.cumsum(RNG.integers(1, 60, size=RNG.integers(1, 8))).tolist()
        lo = int(RNG.integers(0, ends[-1] + 20))
        hi = lo + int(RNG.integers(1, 120))
        got = np.repeat(*np.array(_runs(ends, lo, hi)).T) if _runs(ends, lo, hi) else []
        ref = np.minimum(np.searchsorted(np.asarray(ends), np.arange(lo, hi), side="right"),
                         len(ends) - 1)
        np.testing.assert_array_equal(got, ref)


def test_recorder_publishes_its_last_progress_before_it_finishes(ros_context, tmp_path):
    """The recorder's process ends with its bag: its final progress report (pending on the
    reporter's timer) is published when it closes, without another spin - a replay paced by
    it waited for it (ack_timeout, 30 s: found in bench_suite's seven-process burst)."""
    import rclpy
    from diagnostic_msgs.msg import KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from conftest import uniq
    from roadcalc_ros.nodes.common import PROGRESS_QOS, PROGRESS_TOPIC
    from roadcalc_ros.nodes.recorder import RecorderNode

    ns = uniq("rec_last_progress")
    rec = RecorderNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "out")),
        Parameter("topics", value=["spindle/fl/wrench_window"])])
    listener = rclpy.create_node("listener", context=ros_context, namespace=ns)
    heard = []
    listener.create_subscription(KeyValue, PROGRESS_TOPIC, lambda m: heard.append(m.value),
                                 PROGRESS_QOS)
    ex = SingleThreadedExecutor(context=ros_context)    # the listener only: the recorder is
    ex.add_node(listener)                               # never spun
    t_end = time.monotonic() + 10
    while rec.progress._pub.get_subscription_count() < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    for k in range(3):
        rec._on_window("spindle/fl/wrench_window", fill_window_msg(
            WrenchWindow(), wheel="fl", first_sample=10 * k, sample_period=1e-3, final=k == 2,
            t0=1.0 + 0.01 * k, wrench=RNG.normal(size=(10, 6))))
    assert rec.done.done() and rec.done.result()[0], rec.problems
    t_end = time.monotonic() + 5
    while "30" not in heard and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    assert heard and heard[-1] == "30", heard
    ex.shutdown()
    rec.destroy_node()


def test_progress_far_ahead_is_published_at_once(ros_context):
    """A report COALESCE_SAMPLES or more ahead of the last one published goes out at once
    (no spin between), so a busy consumer's progress is never that stale."""
    import rclpy

    from conftest import uniq
    from diagnostic_msgs.msg import KeyValue

    from roadcalc_ros.nodes.common import COALESCE_SAMPLES, ProgressReporter

    node = rclpy.create_node("consumer", context=ros_context, namespace=uniq("progress_far"))
    rep = ProgressReporter(node)
    sent = []
    # (the reporter publishes the CDR bytes of its KeyValue: read back as a subscriber does)
    rep._pub.publish = lambda m: sent.append(
        deserialize_message(m, KeyValue).value if isinstance(m, bytes) else m.value)
    rep.report(100)
    assert sent == []                          # the first: waits for the executor
    rep._send()                                # (what the timer does)
    assert sent == ["100"]
    rep.report(100 + COALESCE_SAMPLES - 1)
    assert sent == ["100"]
    rep.report(100 + COALESCE_SAMPLES)
    assert sent == ["100", str(100 + COALESCE_SAMPLES)]
    rep._send()                                # nothing new pending: nothing sent
    assert sent == ["100", str(100 + COALESCE_SAMPLES)]


# -- SensorInbox.add_raw_batch (issue 12: a subscription's queued messages read at once) ----
def _one_by_one(messages, attr, takes):
    """(records per take, reports, counts) of ``add`` of each message (the reference path),
    taking after the message indices in ``takes``."""
    reports = []
    inbox = SensorInbox(reports.append)
    recs = []
    for i, m in enumerate(messages):
        inbox.add(attr, m)
        if i in takes:
            recs.append(inbox.take())
    recs.append(inbox.take())
    return recs, reports, dict(inbox.received), dict(inbox.last_t)


def _batched(messages, attr, sizes, takes):
    """The same through ``add_raw_batch`` of the CDR bytes in batches of ``sizes`` (cycled),
    a batch never across a take; returns also how many rows came in bulk."""
    reports = []
    inbox = SensorInbox(reports.append)
    data = [serialize_message(m) for m in messages]
    recs, bulk, i, j = [], 0, 0, 0
    cuts = sorted(set(takes) | {len(data) - 1})
    while i < len(data):
        stop = min(i + sizes[j % len(sizes)], next(c for c in cuts if c >= i) + 1)
        j += 1
        inbox.add_raw_batch(attr, data[i:stop])
        i = stop
        if stop - 1 in takes or i == len(data):
            bulk += sum(len(r[0]) for r in inbox.rows[attr] if type(r).__name__ == "_Bulk")
            recs.append(inbox.take())
    return recs, reports, dict(inbox.received), dict(inbox.last_t), bulk


def _stream(attr, n, bad=()):
    """n messages of one stream as a replay sends them (one layout, increasing stamps), with
    the disturbances ``bad`` (index -> kind) in place of some."""
    out = []
    t = 1_700_000_000_123_456_789
    for k in range(n):
        t += 1_000_000
        kind = dict(bad).get(k)
        if attr == "odom":
            m = _odom(t, frame="map" if kind == "frame" else "odom")
        elif attr == "imu":
            m = _imu(t, frame="imu" if kind == "frame" else "imu_link", has_q=kind != "no_q")
        else:
            m = _joints(t, names=("rr", "fl", "rl", "fr") if kind == "order" else
                        ("fl", "fr", "rl", "xx") if kind == "frame" else ("fl", "fr", "rl", "rr"),
                        n=5 if kind == "long" else 4, frame="wft" if kind == "layout" else "")
        if kind == "back":
            m.header.stamp = out[-3].header.stamp
        out.append(m)
    return out


@pytest.mark.parametrize("attr", ["odom", "imu", "joints"])
@pytest.mark.parametrize("sizes", [(1,), (2, 5), (7,), (64,), (300,)])
def test_raw_batches_give_the_records_of_the_messages_one_by_one(attr, sizes):
    """Batches of every size, taken in between: the same records (bit for bit), reports
    (naming the topic and message index), counts and last stamps as ``add`` one by one, with
    stamps that go back, wrong frames or names, another joint order, another layout (a frame
    id that moves every field) and 5 positions inside the batches; and the batches that are
    clean come in bulk."""
    bad = {5: "back", 40: "frame", 41: "frame", 77: "layout", 78: "layout", 120: "back",
           200: "long", 230: "no_q", **{k: "order" for k in range(140, 170)}}
    if attr == "odom":
        bad = {k: v for k, v in bad.items() if v in ("back", "frame")}
    elif attr == "imu":
        bad = {k: v for k, v in bad.items() if v in ("back", "frame", "no_q")}
    msgs = _stream(attr, 300, bad)
    takes = {33, 99, 180}
    recs, reports, counts, last = _one_by_one(msgs, attr, takes)
    recs_b, reports_b, counts_b, last_b, bulk = _batched(msgs, attr, sizes, takes)
    assert reports_b == reports and counts_b == counts and last_b == last
    assert len(reports) >= 3, reports
    assert len(recs_b) == len(recs)
    for a, b in zip(recs, recs_b):
        _assert_same_records(a, b)
    if sizes == (1,):
        assert bulk == 0              # (one message: one by one)
    else:
        assert bulk >= (150 if sizes[0] >= 7 else 50), bulk   # the clean stretches in bulk


def test_take_without_imu_attitude_leaves_the_rest_as_it_is():
    """take(imu_rpy=False) (vehicle_node: the guidance reads no IMU attitude): the same records
    but the IMU's orientation None; with it the quaternions' Cardan angles as before."""
    from roadcalc_ros.io.sensors import quat_to_euler
    msgs = _stream("imu", 40)
    data = [serialize_message(m) for m in msgs]
    a, b = SensorInbox(lambda s: None), SensorInbox(lambda s: None)
    a.add_raw_batch("imu", data)
    b.add_raw_batch("imu", data)
    full, lean = a.take()[1], b.take(imu_rpy=False)[1]
    assert lean.rpy is None and full.rpy is not None
    q = np.array([[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w]
                  for m in msgs])
    np.testing.assert_array_equal(full.rpy, quat_to_euler(q))
    for k in ("t", "gyro", "accel"):
        np.testing.assert_array_equal(getattr(lean, k), getattr(full, k), err_msg=k)
    assert np.abs(full.gyro).max() > 0 or np.abs(full.accel).max() > 0


def test_raw_layout_reads_where_parse_raw_reads():
    """For frame ids of 0..9 characters (every CDR alignment): the doubles at raw_layout's
    offsets are the ones parse_raw returns; a string's bytes are among its fixed bytes."""
    from roadcalc_ros.nodes.sensors import raw_layout
    for k in range(10):
        for attr, m in (("joints", _joints(5, frame="x" * k)), ("imu", _imu(5, frame="y" * k)),
                        ("odom", _odom(5, child="z" * (k + 1)))):
            b = serialize_message(m)
            fixed, at = raw_layout(attr, b)
            f = parse_raw(attr, b)
            raw = np.frombuffer(b, dtype=np.uint8)
            if attr == "joints":
                got = [np.frombuffer(b, "<f8", 4, a).tolist() for a in at]
                assert got == [list(f[3]), list(f[4])]
                name = b"fl\x00"
            else:
                n = 37 if attr == "imu" else 85
                assert np.frombuffer(b, "<f8", n, at[0]).tolist() == f[-1].tolist()
                name = (b"y" if attr == "imu" else b"z") * k
            i = b.find(name, 12) if name else 12
            assert set(range(i, i + len(name))) <= set(fixed.tolist())
            assert not set(range(4, 12)) & set(fixed.tolist())     # the stamp is not fixed
            assert raw_layout("joints", serialize_message(_joints(5, n=5))) is None


def test_sensor_records_still_name_the_bad_sample():
    """The records' checks (only searched for the index when something is wrong, issue 12)
    name the stream, field, sample and column as before."""
    from roadcalc_ros.core.models.sensors import JointRecord, OdomRecord, SensorRecordError
    t = np.arange(6) * 1e-3
    ok = np.zeros((6, 4))
    JointRecord(t=t, angle=ok, rate=ok)
    bad = ok.copy()
    bad[4, 2] = np.nan
    with pytest.raises(SensorRecordError, match=r"joint states: 'rate' is not finite at sample 4, column 2"):
        JointRecord(t=t, angle=ok, rate=bad)
    tb = t.copy()
    tb[3] = tb[2]
    with pytest.raises(SensorRecordError, match=r"joint states: stamps not increasing at sample 3 "):
        JointRecord(t=tb, angle=ok, rate=ok)
    tb = t.copy()
    tb[5] = np.inf
    with pytest.raises(SensorRecordError, match=r"odometry: stamp 5 is not finite"):
        OdomRecord(t=tb, position=ok[:, :3], rpy=ok[:, :3], linear=ok[:, :3], angular=ok[:, :3])
    c = np.zeros((6, 36))
    c[0, 35] = np.inf
    with pytest.raises(SensorRecordError, match=r"odometry: 'twist_cov' is not finite at sample 0, column 35"):
        OdomRecord(t=t, position=ok[:, :3], rpy=ok[:, :3], linear=ok[:, :3], angular=ok[:, :3],
                   twist_cov=c)


def test_publish_many_sends_every_message_in_order(ros_context):
    """SensorPublisher.publish_many (the replay's sensor batch, issue 12): each CDR message
    arrives once, in order, the same bytes, and the vehicle node's bulk read of what a raw
    subscription received gives the records of the messages."""
    import rclpy

    from conftest import uniq
    from roadcalc_ros.nodes.entry import make_executor
    from roadcalc_ros.nodes.sensors import SENSOR_QOS, SensorPublisher

    ns = uniq("publish_many")
    a = rclpy.create_node("pub", context=ros_context, namespace=ns)
    b = rclpy.create_node("sub", context=ros_context, namespace=ns)
    got = []
    b.create_subscription(JointState, "js", got.append, SENSOR_QOS, raw=True)
    pub = a.create_publisher(JointState, "js", SENSOR_QOS)
    ex = make_executor(ros_context)
    ex.add_node(a)
    ex.add_node(b)
    t_end = time.monotonic() + 10
    while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    msgs = _stream("joints", 120)
    data = [serialize_message(m) for m in msgs]
    SensorPublisher.publish_many(pub, data[:70])
    SensorPublisher.publish_many(pub, data[70:])
    t_end = time.monotonic() + 10
    while len(got) < len(data) and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    assert got == data
    recs, reports, counts, _ = _one_by_one(msgs, "joints", set())
    inbox = SensorInbox(reports.append)
    inbox.add_raw_batch("joints", got)
    assert not reports and inbox.received == counts
    _assert_same_records(recs[0], inbox.take())


# -- issue 12, one-process burst: window messages as CDR bytes, parsed once per process ------
_FIELDS = {"WrenchWindow": ("wrench",), "RoadProfileWindow": ("displacement",),
           "SpindleStateWindow": ("position", "velocity", "acceleration")}


@pytest.mark.parametrize("cls", [WrenchWindow, SpindleStateWindow, RoadProfileWindow])
def test_window_encoder_bytes_read_as_the_filled_message(cls):
    """``WindowEncoder.encode`` (what the replay, vehicle and inversion nodes publish) gives
    bytes that rclpy reads as the message ``fill_window_msg`` fills, field by field and byte
    for byte in the arrays, of rclpy's serialised length: wheel names of every length mod 8
    (alignment of the strings and arrays), 1..250 samples, both ``final`` values, the stamp
    from float seconds and from exact ns at epoch times, first samples beyond 2**32; an empty
    window or arrays of different lengths give the filled message instead."""
    from roadcalc_ros.nodes.common import WindowEncoder, _same_window, parse_window

    fields = _FIELDS[cls.__name__]
    enc = WindowEncoder(cls)
    for k, (wheel, n) in enumerate([("fl", 1), ("rr", 50), ("w" * 3, 7), ("w" * 4, 250),
                                    ("w" * 5, 2), ("w" * 8, 13), ("w" * 9, 3)]):
        arrays = {f: RNG.normal(size=(n, 6)) for f in fields}
        kw = dict(wheel=wheel, first_sample=2**33 + k if k % 2 else k, sample_period=1e-3 * (k + 1),
                  final=bool(k % 2), t0=1798093246.780120444 + k if k % 3 else 0.25 * k,
                  stamp_ns=1798093246780120444 + k if k == 4 else None)
        raw = enc.encode(**kw, **arrays)
        assert isinstance(raw, bytes)
        ref = fill_window_msg(cls(), **kw, **arrays)
        back = deserialize_message(raw, cls)
        assert _same_window(back, ref, fields)
        assert len(raw) == len(serialize_message(ref))
        got = parse_window(raw, cls.__name__)
        for f in fields:
            np.testing.assert_array_equal(np.asarray(getattr(got, f)).reshape(-1, 6), arrays[f])
    empty = {f: np.empty((0, 6)) for f in fields}
    kw = dict(wheel="fl", first_sample=5, sample_period=1e-3, final=True, t0=1.0)
    out = enc.encode(**kw, **empty)
    assert isinstance(out, cls) and _same_window(out, fill_window_msg(cls(), **kw, **empty),
                                                 fields)
    if len(fields) > 1:
        odd = {f: RNG.normal(size=(3 + (f == fields[-1]), 6)) for f in fields}
        out = enc.encode(**kw, **odd)
        assert isinstance(out, cls) and _same_window(out, fill_window_msg(cls(), **kw, **odd),
                                                     fields)


def test_window_encoder_falls_back_when_its_layout_is_not_rclpys(monkeypatch):
    """A layout that rclpy does not read back as the filled message (checked at a wheel's
    first window) makes the encoder fill messages for that wheel from then on."""
    from roadcalc_ros.nodes import common

    enc = common.WindowEncoder(WrenchWindow)
    real = enc._head
    # (the wheel's name spelt otherwise: the padding bytes would not count)
    monkeypatch.setattr(enc, "_head", lambda wheel: (real(wheel)[0].replace(b"fr\x00", b"fx\x00"),
                                                     real(wheel)[1]))
    a = RNG.normal(size=(4, 6))
    kw = dict(wheel="fr", first_sample=3, sample_period=1e-3, final=False, t0=2.0)
    for _ in range(2):
        out = enc.encode(**kw, wrench=a)
        assert isinstance(out, WrenchWindow)
        np.testing.assert_array_equal(np.asarray(out.wrench).reshape(-1, 6), a)


def test_window_bytes_are_parsed_once_per_process():
    """Equal bytes taken by several subscriptions (``window_msg``): parsed once, the same
    message and, once valid, the same Window for each; bytes with the same head (stamp,
    wheel, first sample) and other data are their own window; a bad window is rejected by
    every subscription with its own place named; the cache keeps to its budget."""
    from roadcalc_ros.nodes import common

    m, arrays = _window(WrenchWindow, 50)
    b1 = serialize_message(m)
    b2 = bytes(bytearray(b1))                 # another subscription's copy of the bytes
    r1, r2 = common.window_msg(b1, WrenchWindow), common.window_msg(b2, WrenchWindow)
    assert r1 is r2
    w1 = window_from_msg(r1, where="a")
    assert window_from_msg(r2, where="b") is w1
    np.testing.assert_array_equal(w1.arrays["wrench"], arrays["wrench"])
    other = np.array(m.wrench)
    other[-1] += 1.0
    m.wrench = array.array("d", other.tobytes())
    r3 = common.window_msg(serialize_message(m), WrenchWindow)
    assert r3 is not r1
    np.testing.assert_array_equal(window_from_msg(r3, where="c").arrays["wrench"].ravel(), other)
    m.wrench[7] = float("nan")
    bad = serialize_message(m)
    for where in ("topic one", "topic two"):
        with pytest.raises(WindowError, match=f"^{where}: field 'wrench' is not finite at sample 18"):
            window_from_msg(common.window_msg(bytes(bytearray(bad)), WrenchWindow), where=where)
    for k in range(2000):
        mk, _ = _window(WrenchWindow, 50, first_sample=10**6 + k)
        common.window_msg(serialize_message(mk), WrenchWindow)
    assert 0 < common._parsed_bytes[0] <= common.PARSED_CACHE_BYTES
    assert common._parsed_bytes[0] == sum(2 * len(v[0]) for v in common._parsed.values())


def test_fast_logger_writes_rclpys_line(tmp_path):
    """``FastLogger`` (the nodes' drive-end logs) gives the line of rclpy's logger, with the
    caller's function, file and line, at each severity."""
    import os
    import subprocess
    import sys

    script = tmp_path / "log.py"
    script.write_text(
        "import rclpy\n"
        "from roadcalc_ros.nodes.common import FastLogger\n"
        "ctx = rclpy.Context(); rclpy.init(context=ctx)\n"
        "node = rclpy.create_node('n', context=ctx)\n"
        "fast = FastLogger(node.get_logger())\n"
        "def site():\n"
        "    node.get_logger().info('x'); fast.info('x')\n"
        "    node.get_logger().warning('x'); fast.warning('x')\n"
        "    node.get_logger().error('x'); fast.error('x')\n"
        "site()\n")
    env = dict(os.environ, RCUTILS_CONSOLE_OUTPUT_FORMAT=
               "[{severity}] [{name}] {function_name} {file_name}:{line_number}: {message}",
               PYTHONPATH=os.pathsep.join(sys.path), ROS_LOG_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         env=env, timeout=60)
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("[")]
    assert len(lines) == 6, out.stderr
    for line, sev, pair in zip((7, 8, 9), ("INFO", "WARN", "ERROR"), zip(lines[::2], lines[1::2])):
        assert pair[0] == pair[1] == f"[{sev}] [n] site {script}:{line}: x"
