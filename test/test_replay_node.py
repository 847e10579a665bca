"""replay_node and recorder_node, launch-free with rclpy (private Context, executor, probes).

Issue 2: every sample of the chosen span arrives exactly once, in order, with identical values
and stamps; burst mode does not outrun a slow RELIABLE/KEEP_ALL subscriber; replay -> recorder
reproduces the input bag.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from conftest import uniq
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import WINDOW_QOS, ProgressReporter, stamp_to_sec
from roadcalc_ros.nodes.recorder import RecorderNode
from roadcalc_ros.nodes.replay import ReplayError, ReplayNode, select_span

pytestmark = pytest.mark.dds


class Probe(Node):
    """Collects every WrenchWindow of the four wheels; optionally slow."""

    def __init__(self, context, namespace, delay=0.0, report=False, announce=False):
        super().__init__("probe", context=context, namespace=namespace)
        self.delay = delay
        self.reporter = ProgressReporter(self, enabled=report)
        self.end = {w: 0 for w in WHEELS}
        self.windows = {w: [] for w in WHEELS}
        self.finals = {w: False for w in WHEELS}
        subs = [self.create_subscription(WrenchWindow, f"spindle/{w}/wrench_window",
                                         lambda m, w=w: self._on(w, m), WINDOW_QOS) for w in WHEELS]
        if announce:
            self.reporter.announce_when_ready(subs, period=0.05)

    def _on(self, wheel, msg):
        if self.delay:
            time.sleep(self.delay)
        self.windows[wheel].append((msg.first_sample, stamp_to_sec(msg.header.stamp),
                                    msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                                    msg.final, np.array(msg.wrench).reshape(-1, 6), msg.wheel,
                                    msg.header.frame_id, msg.sample_period))
        if msg.final:
            self.finals[wheel] = True
        self.end[wheel] = msg.first_sample + len(msg.wrench) // 6
        self.reporter.report(min(self.end.values()))

    def complete(self):
        return all(self.finals.values())


def replay(ctx, ns, bag, probe_delay=0.0, separate_thread=False, timeout=60.0, report=False,
           watch=None, announce=False, **params):
    overrides = [Parameter("bag", value=str(bag))] + [Parameter(k, value=v) for k, v in params.items()]
    probe = Probe(ctx, ns, probe_delay, report, announce)
    node = ReplayNode(context=ctx, namespace=ns, parameter_overrides=overrides)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    if separate_thread:  # the probe spins in its own thread: a really slow, independent consumer
        ex2 = SingleThreadedExecutor(context=ctx)
        ex2.add_node(probe)
        th = threading.Thread(target=lambda: [ex2.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
        th.start()
    else:
        ex.add_node(probe)
    t_end = time.monotonic() + timeout
    try:
        while not probe.complete() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
            if watch is not None:
                watch(node, probe)
        # paced: the replay ends its pass once it has heard the final progress report
        t_drain = min(t_end, time.monotonic() + 10.0)
        while not node.done.done() and time.monotonic() < t_drain:
            ex.spin_once(timeout_sec=0.05)
    finally:
        stop.set()
        if separate_thread:
            th.join()
    assert node.done.done() and node.done.result()[0], node.done.result() if node.done.done() else "replay not done"
    assert probe.complete(), f"probe incomplete after {timeout} s: {probe.finals}"
    return node, probe


def check_stream(probe, drive, i0, i1, window):
    for w in WHEELS:
        wins = probe.windows[w]
        firsts = [x[0] for x in wins]
        assert firsts == list(range(i0, i1, window)), f"{w}: windows {firsts[:5]}..."
        values = np.concatenate([x[4] for x in wins])
        np.testing.assert_array_equal(values, drive.wrench[w][i0:i1])  # identical, bit for bit
        np.testing.assert_array_equal([x[2] for x in wins], drive.stamps_ns[i0:i1:window])
        assert [x[3] for x in wins] == [False] * (len(wins) - 1) + [True]
        assert all(x[5] == w and x[6] == f"{w}_spindle" for x in wins)
        assert all(x[7] == drive.sample_period for x in wins)


@pytest.mark.parametrize("window", [1, 7, 1000])
def test_every_sample_once_in_order(ros_context, synthetic_bag, window):
    drive = read_drive(synthetic_bag)
    node, probe = replay(ros_context, uniq(f"t_win{window}"), synthetic_bag, window=window, rate=0.0)
    check_stream(probe, drive, 0, drive.n, window)
    assert f"replayed {drive.n} samples" in node.summary


def test_start_offset_and_duration(ros_context, synthetic_bag):
    drive = read_drive(synthetic_bag)
    dt = drive.sample_period
    node, probe = replay(ros_context, uniq("t_span"), synthetic_bag, window=50, rate=0.0,
                         start_offset=0.25, duration=0.5)
    i0, i1 = round(0.25 / dt), round(0.25 / dt) + round(0.5 / dt)
    check_stream(probe, drive, i0, i1, 50)


def test_real_time_pacing(ros_context, synthetic_bag):
    """rate 4: a 0.4 s span takes about 0.1 s of wall time (loose bounds: shared machine)."""
    drive = read_drive(synthetic_bag)
    t0 = time.monotonic()
    node, probe = replay(ros_context, uniq("t_rate"), synthetic_bag, window=20, rate=4.0, duration=0.4)
    wall = time.monotonic() - t0
    check_stream(probe, drive, 0, round(0.4 / drive.sample_period), 20)
    assert wall >= 0.09  # cannot be faster than the schedule


def test_burst_with_slow_subscriber_loses_nothing(ros_context, synthetic_bag):
    drive = read_drive(synthetic_bag)
    # 2 ms per message x 4 wheels x 200 windows: the probe is ~10x slower than the replay.
    node, probe = replay(ros_context, uniq("t_slow"), synthetic_bag, probe_delay=0.002,
                         separate_thread=True, window=10, rate=0.0, ack_every=5)
    check_stream(probe, drive, 0, drive.n, 10)


def test_credit_pacing_bounds_samples_in_flight(ros_context, synthetic_bag):
    """pace=1: the replay never runs more than max_ahead samples ahead of the consumer's
    reported progress (+ one window that may be in the consumer's hands)."""
    drive = read_drive(synthetic_bag)
    ahead = []

    def watch(node, probe):
        if node.k:
            ahead.append(node.windows[node.k - 1][1] - min(probe.end.values()))

    node, probe = replay(ros_context, uniq("t_pace"), synthetic_bag, probe_delay=0.001, separate_thread=True,
                         report=True, watch=watch, window=10, rate=0.0, pace=1, max_ahead=100)
    check_stream(probe, drive, 0, drive.n, 10)
    assert max(ahead) <= 100 + 10, max(ahead)
    assert max(ahead) >= 50  # it did run ahead: pacing, not lock-step


def test_wait_for_consumers_starts_after_the_announcement_and_paces_from_the_span_start(
        ros_context, synthetic_bag):
    """wait_for_consumers=1: no window before the consumer announced that its inputs are
    matched (value 0 on replay/progress); that 0 counts as the pass's first sample, so credit
    pacing from start_offset (i0 = 500 > max_ahead = 100) runs instead of stalling."""
    drive = read_drive(synthetic_bag)
    heard_at_first = []

    def watch(node, probe):
        if node.k and not heard_at_first:
            heard_at_first.append(set(node.heard))

    i0 = 500
    node, probe = replay(ros_context, uniq("t_cons"), synthetic_bag, report=True, announce=True,
                         separate_thread=True,
                         watch=watch, window=10, rate=0.0, pace=1, max_ahead=100,
                         wait_for_consumers=1, start_offset=float(drive.t[i0] - drive.t[0]))
    check_stream(probe, drive, i0, drive.n, 10)
    assert heard_at_first == [{probe.get_fully_qualified_name()}]
    assert probe.reporter._announcer is None       # stopped at the first report


def test_wait_for_consumers_times_out_naming_whom_it_heard(ros_context, synthetic_bag):
    ns = uniq("t_cons2")
    probe = Probe(ros_context, ns, report=True, announce=True)
    node = ReplayNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter("bag", value=str(synthetic_bag)), Parameter("rate", value=0.0),
        Parameter("wait_for_consumers", value=2), Parameter("wait_timeout", value=1.0)])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(probe)
    t_end = time.monotonic() + 30
    while not node.done.done() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    ok, text = node.done.result()
    assert not ok and "wait_for_consumers 2: only 1 consumers announced" in text, text
    assert probe.get_fully_qualified_name() in text and "nothing published" in text
    assert node.samples_sent == 0 and not any(probe.windows.values())
    for n in (node, probe):
        ex.remove_node(n)
        n.destroy_node()


def test_a_consumer_announces_only_once_its_inputs_have_publishers(ros_context):
    """ProgressReporter.announce_when_ready: silent while an input has no publisher, value 0
    every period once all have, and never again after the first progress report."""
    from diagnostic_msgs.msg import KeyValue
    from roadcalc_ros.nodes.common import PROGRESS_QOS, PROGRESS_TOPIC

    ns = uniq("t_announce")
    heard = []
    cons = Node("consumer", context=ros_context, namespace=ns)
    listener = Node("listener", context=ros_context, namespace=ns)
    listener.create_subscription(KeyValue, PROGRESS_TOPIC, lambda m: heard.append(m.value), PROGRESS_QOS)
    subs = [cons.create_subscription(WrenchWindow, f"in_{k}", lambda m: None, WINDOW_QOS) for k in "ab"]
    reporter = ProgressReporter(cons)
    reporter.announce_when_ready(subs, period=0.05)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (cons, listener):
        ex.add_node(n)

    def spin(seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)

    pub_a = listener.create_publisher(WrenchWindow, f"in_a", WINDOW_QOS)
    spin(0.6)
    assert heard == []                       # in_b has no publisher yet
    pub_b = listener.create_publisher(WrenchWindow, f"in_b", WINDOW_QOS)
    spin(0.6)
    assert len(heard) >= 3 and set(heard) == {"0"}, heard
    reporter.report(7)
    spin(0.4)
    assert heard[-1] == "7" and heard.count("7") == 1, heard
    assert "0" not in heard[heard.index("7"):]
    for n in (cons, listener):
        ex.remove_node(n)
    listener.destroy_publisher(pub_a)
    listener.destroy_publisher(pub_b)
    cons.destroy_node()
    listener.destroy_node()


def test_replay_to_recorder_round_trip(ros_context, synthetic_bag, tmp_path):
    drive = read_drive(synthetic_bag)
    out = tmp_path / "rec"
    ns = uniq("t_rec")
    rec = RecorderNode(context=ros_context, namespace=ns,
                       parameter_overrides=[Parameter("output", value=str(out))])
    rep = ReplayNode(context=ros_context, namespace=ns,
                     parameter_overrides=[Parameter("bag", value=str(synthetic_bag)),
                                          Parameter("window", value=64), Parameter("rate", value=0.0),
                                          Parameter("pace", value=1), Parameter("max_ahead", value=256)])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(rec)
    ex.add_node(rep)
    t_end = time.monotonic() + 60
    while not rec.done.done() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    assert rec.done.done() and rec.done.result()[0], rec.problems
    back = read_drive(out)
    assert back.partial is None
    np.testing.assert_array_equal(back.stamps_ns, drive.stamps_ns)
    for w in WHEELS:
        np.testing.assert_array_equal(back.wrench[w], drive.wrench[w])


def test_bad_parameters_are_named(ros_context, synthetic_bag, tmp_path):
    with pytest.raises(ReplayError, match="parameter 'bag' is empty"):
        ReplayNode(context=ros_context)
    with pytest.raises(ReplayError, match="start_offset 99.0 s is past the end"):
        ReplayNode(context=ros_context, parameter_overrides=[
            Parameter("bag", value=str(synthetic_bag)), Parameter("start_offset", value=99.0)])
    with pytest.raises(ValueError, match="metadata|not found|does not exist"):
        ReplayNode(context=ros_context, parameter_overrides=[Parameter("bag", value=str(tmp_path / "nope"))])
    assert select_span(1000, 1e-3, 0.0, 0.0, "x") == (0, 1000)
    assert select_span(1000, 1e-3, 0.1, 0.2, "x") == (100, 300)
    with pytest.raises(ReplayError, match="selects no sample"):
        select_span(1000, 1e-3, 0.0, 1e-5, "x")


def test_publish_clock_and_loop(ros_context, synthetic_bag):
    """publish_clock: /clock carries the sample time of each window's last sample; loop: after
    the final window the drive starts again (a new drive: first_sample restarts)."""
    from rosgraph_msgs.msg import Clock
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    drive = read_drive(synthetic_bag)
    ns = uniq("t_loop")
    probe = Probe(ros_context, ns)
    clocks = []
    probe.create_subscription(Clock, "/clock", lambda m: clocks.append(stamp_to_sec(m.clock)),
                              QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    node = ReplayNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter("bag", value=str(synthetic_bag)), Parameter("window", value=100),
        Parameter("rate", value=20.0), Parameter("duration", value=0.5),
        Parameter("loop", value=True), Parameter("publish_clock", value=True)])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(probe)
    t_end = time.monotonic() + 30
    while sum(x[3] for x in probe.windows["fl"]) < 2 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    firsts = [x[0] for x in probe.windows["fl"]]
    assert firsts[:10] == [0, 100, 200, 300, 400] * 2, firsts
    assert node.passes >= 2 and not node.done.done()  # looping: never done
    assert clocks and set(np.round(clocks, 9)) <= set(np.round(drive.t[99:500:100], 9))
    assert drive.t[499] in np.round(clocks, 9) or any(abs(c - drive.t[499]) < 1e-9 for c in clocks)


@pytest.mark.parametrize("rate", [0.0, 1.0])
def test_no_subscriber_gives_up_after_wait_timeout_publishing_nothing(ros_context, synthetic_bag,
                                                                      rate):
    """The start (issue 12: a 10 ms start timer, the data timer parked until then): without
    subscribers the replay fails after wait_timeout, naming the parameter, and sends nothing;
    its timers are all cancelled."""
    ns = uniq(f"t_nosub{int(rate)}")
    node = ReplayNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter("bag", value=str(synthetic_bag)), Parameter("rate", value=rate),
        Parameter("wait_timeout", value=0.3)])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    t_end = time.monotonic() + 30
    while not node.done.done() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    assert node.done.done()
    ok, text = node.done.result()
    assert not ok and "wait_for_subscribers 1" in text and "nothing published" in text
    assert node.samples_sent == 0 and node.windows_sent == 0 and node.t_wall0 is None
    assert node.timer.is_canceled() and node.start_timer.is_canceled()
    node.destroy_node()


def test_paced_replay_reports_its_lag_behind_the_schedule(ros_context, synthetic_bag):
    """rate > 0 (issue 12): one lag per window, >= 0 (a window goes out once its last sample
    is due), in the summary and lag_statistics()."""
    node, probe = replay(ros_context, uniq("t_lag"), synthetic_bag, window=20, rate=4.0,
                         duration=0.4)
    assert len(node.lags) == round(0.4 / read_drive(synthetic_bag).sample_period) // 20
    assert min(node.lags) >= -1e-9          # (rounding of the schedule comparison)
    lag = node.lag_statistics()
    assert lag["lag_max_ms"] == pytest.approx(max(node.lags) * 1e3)
    assert "lag behind the schedule p50/p99/max" in node.summary
