"""Paced replay wakes when a publication is due, never publishes early (issue 12).

At rate > 0 the replay's data timer is a one-shot armed for the next publication due - the next
window's last sample, or between windows the first INS/IMU message after the last window
(``SensorPublisher.next_due``) - instead of a 1 kHz poll. What it sends is unchanged: every
window and sensor message, in the same order and bytes as a burst, and none before its due
time on the wall-clock schedule (``t_wall0`` + drive time / rate); the number of timer
callbacks is about the number of due times (the 1 kHz poll made ~10x as many at window 10).
Without pacing (``pace`` 0) the replay/progress subscription, needed only by
``wait_for_consumers``, is destroyed at the start; with ``pace`` > 0 it stays (the credit).
Bounds on lateness are generous correctness bounds (a shared machine), not timing figures.
"""
from __future__ import annotations

import struct
import threading
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from conftest import uniq
from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import PROGRESS_TOPIC, WINDOW_QOS, ProgressReporter
from roadcalc_ros.nodes.replay import ReplayNode
from roadcalc_ros.nodes.sensors import LIVE_TOPICS
from rclpy.serialization import deserialize_message

pytestmark = pytest.mark.dds

#: generous bound on a publication's lateness behind its due time [s] (correctness, not speed)
LATE_BOUND_S = 2.0


def _stamp_s(b: bytes) -> float:
    """header.stamp [s] of a CDR message that starts with a std_msgs/Header."""
    sec, nsec = struct.unpack_from("<iI", b, 4)
    return sec + nsec * 1e-9


def _run(ctx, monkeypatch, bag, executor, ns, *, sensors, announce=False, timeout=60.0,
         shared=False, **params):
    """Replay ``bag`` to a probe node; the probe records every window and sensor message as
    raw bytes with its arrival time (time.monotonic). The replay has an executor of its own
    (as in its own process: the one-shot timer), the probe one spun in a thread; ``shared``:
    both in one executor (the 1 kHz timer). Returns (replay node, {topic: [(arrival,
    bytes)]}, probe node)."""
    from rclpy.node import Node
    from roadcalc_ros.nodes.entry import make_executor
    from roadcalc_ros.nodes.sensors import SENSOR_QOS

    monkeypatch.setenv("ROADCALC_EXECUTOR", executor)
    probe = Node("probe", context=ctx, namespace=ns)
    got: dict[str, list] = {}
    subs = []
    topics = [f"spindle/{w}/wrench_window" for w in WHEELS]
    reporter = ProgressReporter(probe, enabled=announce)
    end = dict.fromkeys(topics, 0)

    def on_window(t, b):
        got[t].append((time.monotonic(), bytes(b)))
        if announce:     # a consumer: its progress (the credit with pace > 0)
            m = _deser(b)
            end[t] = m.first_sample + len(m.wrench) // 6
            reporter.report(min(end.values()))
    for t in topics:
        got[t] = []
        subs.append(probe.create_subscription(WrenchWindow, t, lambda b, t=t: on_window(t, b),
                                              WINDOW_QOS, raw=True))
    if sensors:
        for t, (typ, _) in LIVE_TOPICS.items():
            got[t] = []
            probe.create_subscription(typ, t, lambda b, t=t: got[t].append((time.monotonic(), bytes(b))),
                                      SENSOR_QOS, raw=True)
    if announce:
        reporter.announce_when_ready(subs, period=0.05)
    overrides = [Parameter("bag", value=str(bag)), Parameter("sensors", value=sensors)] + \
        [Parameter(k, value=v) for k, v in params.items()]
    node = ReplayNode(context=ctx, namespace=ns, parameter_overrides=overrides)
    ex = make_executor(ctx, burst=params.get("rate", 1.0) == 0)
    ex.add_node(node)
    stop = threading.Event()
    if shared:
        ex.add_node(probe)
    else:
        ex2 = make_executor(ctx)
        ex2.add_node(probe)
        th = threading.Thread(target=lambda: [ex2.spin_once(timeout_sec=0.05)
                                              for _ in iter(stop.is_set, True)])
        th.start()
    finals = set()
    t_end = time.monotonic() + timeout
    try:
        while time.monotonic() < t_end and not (node.done.done() and len(finals) == 4):
            ex.spin_once(timeout_sec=0.05)
            finals = {t for t in topics if got[t] and _is_final(got[t][-1][1])}
        # sensor messages still in flight (a reliable writer repairs a lost one on its
        # heartbeat: up to 3 s with Fast DDS's default)
        want = _sent(node)
        while time.monotonic() < t_end and any(len(got[t]) < c for t, c in want.items()):
            ex.spin_once(timeout_sec=0.05)
    finally:
        stop.set()
        if not shared:
            th.join()
            ex2.remove_node(probe)
            ex2.shutdown()
        ex.remove_node(node)
        if shared:
            ex.remove_node(probe)
        ex.shutdown()
    assert node.done.done() and node.done.result()[0], node.done.result() if node.done.done() else "not done"
    assert len(finals) == 4, f"final windows seen: {finals}"
    return node, got, probe


def _sent(node) -> dict[str, int]:
    """Sensor messages the replay has sent per topic (from the one before its first sample)."""
    if node.sensors is None:
        return {}
    t0 = float(node.drive.t[node.i0])
    out = {}
    for topic, (_, attr) in LIVE_TOPICS.items():
        if attr in node.sensors.sent:
            t = node.sensors.records_t[attr]
            out[topic] = node.sensors.sent[attr] - max(0, int(np.searchsorted(t, t0 - 1e-12)) - 1)
    return out


def _is_final(b: bytes) -> bool:
    msg = _deser(b)
    return bool(msg.final)


def _deser(b: bytes):
    return deserialize_message(b, WrenchWindow)


def _due_check(node, got, drive, rate):
    """Every message arrived no earlier than its due time on the replay's wall-clock schedule
    and within LATE_BOUND_S of it; returns the number of messages checked."""
    t_first = float(drive.t[node.i0])
    n = 0
    for topic, items in got.items():
        for arrival, b in items:
            if topic.endswith("wrench_window"):
                m = _deser(b)
                last = m.first_sample + len(m.wrench) // 6 - 1
                t_due = float(drive.t[last])
            else:
                t_due = _stamp_s(b)
            due = node.t_wall0 + (t_due - t_first) / rate
            assert arrival >= due - 1e-6, f"{topic}: stamp {t_due} arrived {due - arrival:.6f} s early"
            assert arrival - due <= LATE_BOUND_S, f"{topic}: stamp {t_due} {arrival - due:.3f} s late"
            n += 1
    return n


@pytest.mark.parametrize("executor,shared", [("events", False), ("default", False),
                                             ("events", True)])
def test_windows_never_early_and_one_wake_per_window(ros_context, monkeypatch, synthetic_bag,
                                                     executor, shared):
    """Alone in its executor the replay wakes about once per window; sharing it (one
    process) it keeps the 1 kHz timer; either way no window goes out before it is due."""
    drive = read_drive(synthetic_bag)
    window, duration = 10, 0.3
    node, got, _ = _run(ros_context, monkeypatch, synthetic_bag, executor,
                        uniq(f"due_w{executor}{int(shared)}"), sensors=False, shared=shared,
                        window=window, rate=1.0, duration=duration, pace=0)
    n_win = round(duration / drive.sample_period) // window
    assert all(len(got[f"spindle/{w}/wrench_window"]) == n_win for w in WHEELS)
    assert _due_check(node, got, drive, 1.0) == 4 * n_win
    assert len(node.lags) == n_win and min(node.lags) >= -1e-9
    assert max(node.lags) <= LATE_BOUND_S
    assert node.oneshot is not shared
    if shared:
        return
    # two wake-ups per due window (PACED_EARLY_S before it, at it), plus a few (a stale
    # executor wake re-arms, a timer that fires early on a loaded machine: 67 seen in CI);
    # the 1 kHz poll made ~duration * 1000 = 300 here (220-285 measured)
    assert node.ticks <= 3 * n_win + 10, node.ticks


@pytest.mark.parametrize("executor", ["events", "default"])
def test_sensor_messages_between_windows_at_their_stamps_and_as_in_a_burst(
        ros_context, monkeypatch, ref_bag, executor):
    """The drive's INS/IMU/joint messages: each no earlier than its stamp on the schedule, the
    same bytes in the same order per topic as a burst replay of the span, and the replay woke
    about once per due time (a window, the first INS and IMU message after it)."""
    drive = read_drive(ref_bag)
    # the drive's last 0.4 s; windows end a sample before an INS stamp (a window ending on one
    # needs no later message)
    window, duration = 50, 0.4
    offset = float(drive.t[-1] - drive.t[0]) - duration
    span = dict(window=window, start_offset=offset, duration=0.0, pace=0)
    node, got, _ = _run(ros_context, monkeypatch, ref_bag, executor, uniq(f"due_s{executor}"),
                        sensors=True, rate=1.0, **span)
    _, burst, _ = _run(ros_context, monkeypatch, ref_bag, executor, uniq(f"due_b{executor}"),
                       sensors=True, rate=0.0, **span)
    for topic in got:      # the same messages (CDR padding bytes may differ: compared parsed)
        typ = WrenchWindow if topic.endswith("window") else LIVE_TOPICS[topic][0]
        assert len(got[topic]) == len(burst[topic]), topic
        assert all(deserialize_message(x, typ) == deserialize_message(y, typ)
                   for (_, x), (_, y) in zip(got[topic], burst[topic])), topic
    assert {t: len(v) > 0 for t, v in got.items()} == {t: True for t in got}
    n_win = len(node.windows)
    n = _due_check(node, got, drive, 1.0)
    assert n == sum(len(v) for v in got.values())
    # between windows the paced replay sends the first INS and the first IMU message after the
    # last window when due: at most 3 due times per window, 2 wake-ups each (PACED_EARLY_S)
    assert len(node.sensor_lags) >= 1 and min(node.sensor_lags) >= -1e-9
    assert node.ticks <= 6 * n_win + 5, node.ticks
    lag = node.lag_statistics()
    assert lag["sensor_lag_max_ms"] == pytest.approx(max(node.sensor_lags) * 1e3)
    assert "sensor messages between windows" in node.summary


@pytest.mark.parametrize("pace", [0, 1])
def test_progress_subscription_dropped_at_the_start_without_pacing(ros_context, monkeypatch,
                                                                    synthetic_bag, pace):
    """wait_for_consumers 1: the replay starts after the probe's announcement; with pace 0 it
    then has no subscription on replay/progress (the consumers' reports would wake it for
    nothing), with pace 1 it keeps it (the credit needs it)."""
    ns = uniq(f"due_p{pace}")
    node, got, probe = _run(ros_context, monkeypatch, synthetic_bag, "events", ns, sensors=False,
                            announce=True, window=50, rate=1.0 if pace == 0 else 0.0, duration=0.2,
                            pace=pace, wait_for_consumers=1)
    topics = [s.topic_name for s in node.subscriptions]
    assert "probe" in " ".join(node.heard)
    if pace == 0:
        assert not any(t.endswith(PROGRESS_TOPIC) for t in topics), topics
        assert node._progress_sub is None
    else:
        assert any(t.endswith(PROGRESS_TOPIC) for t in topics), topics
    np.testing.assert_array_equal(
        [_deser(b).first_sample for _, b in got["spindle/fl/wrench_window"]],
        list(range(0, round(0.2 / read_drive(synthetic_bag).sample_period), 50)))


@pytest.mark.parametrize("rate", [0.0, 1.0])
def test_a_span_inside_the_drive_sends_the_sensor_messages_around_it_only(ros_context, monkeypatch,
                                                                          ref_bag, rate):
    """A replay of 0.3 s from 2 s into the 10 s drive sends, per sensor stream, the last message
    stamped at or before the span's first sample (skip_before), every one inside the span and
    the first one after its last sample - nothing of the 7.7 s after it (the final window sent
    the rest of the drive's ~7700 joint states, INS and IMU messages before). A message stamped
    at the last sample does not count as after it (SensorPublisher._next_after: the guidance's
    row there can be an ulp later): the 1 kHz joint states send the one after it too."""
    from roadcalc_ros.io.sensors import read_sensors
    drive = read_drive(ref_bag)
    records, _ = read_sensors(ref_bag)
    window, offset, duration = 50, 2.0, 0.3
    node, got, _ = _run(ros_context, monkeypatch, ref_bag, "events",
                        uniq(f"due_span{int(rate)}"), sensors=True, rate=rate, window=window,
                        start_offset=offset, duration=duration, pace=0)
    t0, t1 = float(drive.t[node.i0]), float(drive.t[node.i1 - 1])
    assert node.i1 - node.i0 == round(duration / drive.sample_period)
    for topic, (_, attr) in LIVE_TOPICS.items():
        t = getattr(records, attr).t
        i_first = int(np.searchsorted(t, t0 - 1e-12, side="left")) - 1   # last one before t0
        i_after = int(np.searchsorted(t, t1 + 1e-12, side="right"))      # first one after t1
        want = t[max(i_first, 0):i_after + 1]
        stamps = np.array([_stamp_s(b) for _, b in got[topic]])
        assert stamps.size == want.size, (topic, stamps.size, want.size)
        np.testing.assert_allclose(stamps, want, rtol=0, atol=1e-9, err_msg=topic)
        assert stamps[-1] > t1 + 1e-9 and (stamps.size < 2 or stamps[-2] < t1 + 1e-9), topic
