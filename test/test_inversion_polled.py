"""inversion_node with ``poll_inputs`` (issue 12): only a state window wakes the node; the
wrench windows and the latency_sensors messages are polled subscriptions, taken when a state
window arrives (or by the fallback poll while the wrench stream is behind), each with its DDS
reception time as its arrival.

References: what the executor is given (the node's served subscriptions, the graph), the node
with ``poll_inputs: false`` (a callback per message, main's behaviour) and the streaming inverter
fed the whole drive in one push, bit for bit; the latencies against the test's own clock
readings around the publications (a message taken late must keep its reception time: the
statistic is not shortened); states published before their wrenches (a bag's replay: no order
across topics) still give the whole drive.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.inputs import load_two_step_config
from roadcalc_ros.msg import SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import fill_window_msg
from roadcalc_ros.nodes.inversion import STEP1_LAG
from test_inversion_drain import H, N, WIN, drive, joined, offline_profile, profiles
from test_inversion_drain import Rig as DrainRig

pytestmark = pytest.mark.dds

SENSORS = "chassis/odom,chassis/imu"


class Rig(DrainRig):
    """test_inversion_drain's rig with the node's ``poll_inputs`` = ``poll`` and
    ``latency_sensors`` = ``sensors`` (and then an odometry publisher); counts the node's window
    callbacks per kind."""

    def __init__(self, ctx, name, poll: bool, sensors: str = ""):
        super().__init__(ctx, name, parameters=[
            Parameter("poll_inputs", value=poll), Parameter("latency_sensors", value=sensors),
            Parameter("report_progress", value=False)], odometry=bool(sensors))
        self.calls = {"wrench": 0, "state": 0}
        on_window = self.inv._on_window

        def counted(kind, msg):
            self.calls[kind] += 1
            return on_window(kind, msg)
        self.inv._on_window = counted        # (the subscriptions' callbacks look it up)

    def wrench(self, data, a, b, n):
        t, wr = data[0], data[4]
        self.pw.publish(fill_window_msg(WrenchWindow(), wheel="fl", first_sample=a,
                                        sample_period=H, final=b == n, t0=float(t[a]),
                                        wrench=wr[a:b]))

    def state(self, data, a, b, n):
        t, q, v, acc = data[:4]
        self.ps.publish(fill_window_msg(SpindleStateWindow(), wheel="fl", first_sample=a,
                                        sample_period=H, final=b == n, t0=float(t[a]),
                                        position=q[a:b], velocity=v[a:b], acceleration=acc[a:b]))

    def odom(self, stamp: float):
        from nav_msgs.msg import Odometry
        m = Odometry()
        m.header.stamp.sec = int(np.floor(stamp))
        m.header.stamp.nanosec = int(round((stamp - np.floor(stamp)) * 1e9))
        self.po.publish(m)


@pytest.mark.parametrize("poll", [True, False])
def test_the_executor_serves_only_the_state_window_subscription(ros_context, poll):
    """Polled: the executor is given the state window subscription only; the wrench window
    and the sensor topics stay the node's in the graph (and are matched: announce_when_ready
    counts the wrench's publisher); a wrench window and odometry published while the executor
    spins call no callback of the node. Unpolled: all four are served."""
    rig = Rig(ros_context, f"polled_served_{poll}", poll, SENSORS)
    try:
        ns = rig.inv.get_namespace()
        served = {s.topic_name for s in rig.inv.subscriptions}
        want = {f"{ns}/spindle/fl/state_window"}
        if not poll:
            want |= {f"{ns}/spindle/fl/wrench_window", f"{ns}/chassis/odom", f"{ns}/chassis/imu"}
        assert served == want
        graph = dict(rig.inv.get_subscriber_names_and_types_by_node(rig.inv.get_name(), ns))
        assert {f"{ns}/spindle/fl/wrench_window", f"{ns}/spindle/fl/state_window",
                f"{ns}/chassis/odom", f"{ns}/chassis/imu"} <= set(graph)
        assert [s.get_publisher_count() for s in rig.inv.subs] == [1, 1]
        assert (rig.inv._wrench_poll is not None) == poll
        assert len(rig.inv._sensor_polls) == (2 if poll else 0)
        data = drive()
        rig.wrench(data, 0, WIN, N)
        rig.odom(float(data[0][0]))
        arrivals = rig.inv._sensor_arrivals["chassis/odom"][0]
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            rig.ex.spin_once(timeout_sec=0.01)
        if poll:       # nobody woke: everything still queued (the idle poll may have taken it)
            assert rig.calls["wrench"] == 0 and rig.inv._wrench_poll._pending == []
            assert rig.inv.inputs.trackers["wrench"].expected is None
        else:
            assert rig.calls["wrench"] == 1 and len(arrivals) == 1
            assert rig.inv.inputs.trackers["wrench"].expected == WIN
    finally:
        rig.close()


def _drive_through(rig, data, cuts, n, *, one_by_one: bool, state_first: bool = False):
    for i, (a, b) in enumerate(cuts):
        if state_first:
            rig.state(data, a, b, n)
            if one_by_one:         # the node has handled the state window before its wrench
                assert rig.spin(lambda: rig.calls["state"] == i + 1)
            rig.wrench(data, a, b, n)
        else:
            rig.wrench(data, a, b, n)
            rig.state(data, a, b, n)
        if one_by_one:
            tr = rig.inv.inputs.trackers           # (reset when the drive has ended)
            assert rig.spin(lambda: (tr["wrench"].expected == b and tr["state"].expected == b)
                            or (b == n and rig.got and rig.got[-1].final)), (a, b)
    if not one_by_one:
        time.sleep(0.5)            # all delivered to the node's reader queues
    assert rig.spin(lambda: rig.got and rig.got[-1].final)
    return profiles(rig.got)


@pytest.mark.parametrize("one_by_one", [True, False])
def test_polled_and_unpolled_give_the_same_profiles_bit_for_bit(ros_context, one_by_one):
    """Window by window (live) and all queued (burst): the polled node's profile windows equal
    the unpolled node's (same cuts window by window) and the inverter fed the whole drive;
    the polled node's wrench windows came without a callback of theirs."""
    cfg = load_two_step_config("ref")
    data = drive(seed=5)
    cuts = [(a, min(N, a + WIN)) for a in range(0, N, WIN)]
    ref = offline_profile(cfg, data)
    out = {}
    for poll in (True, False):
        rig = Rig(ros_context, f"polled_same_{poll}_{one_by_one}", poll)
        try:
            out[poll] = _drive_through(rig, data, cuts, N, one_by_one=one_by_one)
            assert not rig.inv.problems, rig.inv.problems
            assert rig.inv.last_statistics["samples"] == N
            # (unpolled, a wrench callback may take the state window queued behind it)
            assert (rig.calls["wrench"] == 0) if poll else (rig.calls["wrench"] >= 1)
            if poll:
                assert rig.inv._wrench_timer.is_canceled()     # no poll left running
        finally:
            rig.close()
    for poll in (True, False):
        np.testing.assert_array_equal(joined([_Msg(*p) for p in out[poll]]), ref)
    if one_by_one:
        assert [(f, fin, u.shape) for f, fin, u in out[True]] == \
            [(f, fin, u.shape) for f, fin, u in out[False]]


class _Msg:
    """(first_sample, final, displacement) as a profile message (for ``joined``)."""

    def __init__(self, first, final, u):
        self.first_sample, self.final, self.displacement = first, final, u.ravel()


def test_states_before_their_wrenches_still_give_the_whole_drive(ros_context, monkeypatch):
    """Each state window published and handled before its wrench window (nothing queued on
    the wrench subscription when the state comes): the short poll takes the wrench (the slow
    idle poll is put off for the test: it would take over), each window's profile goes out
    without waiting for the next state window, and the whole drive equals the inverter's;
    afterwards no poll is left running."""
    from roadcalc_ros.nodes import inversion
    monkeypatch.setattr(inversion, "IDLE_POLL_S", 3600.0)
    cfg = load_two_step_config("ref")
    data = drive(seed=6)
    cuts = [(a, min(N, a + WIN)) for a in range(0, N, WIN)]
    rig = Rig(ros_context, "polled_state_first", True)
    try:
        got = _drive_through(rig, data, cuts, N, one_by_one=True, state_first=True)
        assert not rig.inv.problems, rig.inv.problems
        assert rig.calls["wrench"] == 0 and rig.calls["state"] == len(cuts)
        np.testing.assert_array_equal(joined([_Msg(*p) for p in got]), offline_profile(cfg, data))
        assert len(got) >= len(cuts) - 2      # window by window (not all at the end)
        assert rig.inv._wrench_timer.is_canceled()
    finally:
        rig.close()


M = 50
#: the most a message's DDS reception may come after its publisher's call returned [s] (same
#: process, localhost: ~0.1 ms; a bound for a loaded machine)
DELIVERY = 0.05


def test_arrivals_are_the_reception_times_not_the_takes(ros_context, ref_bag):
    """The wrench window and odometry are published while nobody spins, the state window 0.5 s
    later, then the executor runs: the own latency of the window's samples counts from the
    wrench's reception (>= 0.4 s; a take-time or callback-time arrival gives ~ms, as main's
    callback does when its executor is late), at most from just before its publication to
    the profile's; 'ready' counts the odometry message the guidance waited for (the one
    stamped 50 ms, published 0.3 s after the wrench: 0.2 s) from its reception too."""
    d = read_drive(ref_bag)
    h = d.sample_period
    rig = Rig(ros_context, "polled_arrival", True, "chassis/odom")
    inv = rig.inv
    try:
        t00 = float(d.t[0])
        t_w0 = time.monotonic()
        rig.pw.publish(fill_window_msg(WrenchWindow(), wheel="fl", first_sample=0,
                                       sample_period=h, final=False, t0=t00,
                                       wrench=d.wrench["fl"][:M]))
        for k in range(5):                             # odometry stamped 0, 10, .., 40 ms
            rig.odom(t00 + 0.01 * k)
        t_w1 = time.monotonic()
        time.sleep(0.3)
        t_o0 = time.monotonic()
        rig.odom(t00 + 0.05)
        t_o1 = time.monotonic()
        time.sleep(0.2)
        z = np.zeros((M, 6))
        t_s0 = time.monotonic()
        rig.ps.publish(fill_window_msg(SpindleStateWindow(), wheel="fl", first_sample=0,
                                       sample_period=h, final=False, t0=t00, position=z,
                                       velocity=z, acceleration=z))
        assert rig.spin(lambda: rig.got)
        t_end = time.monotonic()
        n = inv.samples_out
        assert n == M - inv.inverter.lag
        # the publication P is after t_s0 and before t_end; a reception after the publisher's
        # call started and at most DELIVERY after it returned
        own = np.concatenate([np.full(c, v) for v, c in inv.lat_own])
        assert own.size == n
        assert np.all(own >= t_s0 - t_w1 - DELIVERY) and np.all(own <= t_end - t_w0), \
            (own.min(), t_s0 - t_w1, t_end - t_w0)
        ready = np.concatenate([r if isinstance(r, np.ndarray) else np.full(r[1], r[0])
                                for r in inv.lat_ready])
        assert ready.size == n
        look = inv.inverter.lag + STEP1_LAG
        j = np.arange(n)
        by_odom = (j + look > 40) & (j + look <= 50)     # waits for the 50 ms message
        assert np.count_nonzero(by_odom) == 10
        assert np.all(ready[~by_odom] >= t_s0 - t_w1 - DELIVERY)
        assert np.all(ready[~by_odom] <= t_end - t_w0)
        assert np.all(ready[by_odom] >= t_s0 - t_o1 - DELIVERY)
        assert np.all(ready[by_odom] <= t_end - t_o0)
        # the same publication: at least the 0.3 s between the wrench and that message shorter
        assert np.all(own[by_odom] - ready[by_odom] >= t_o0 - t_w1 - DELIVERY)
    finally:
        rig.close()


def test_arrival_mapping_and_its_guards():
    """received_timestamp [ns, system clock] onto time.monotonic(): a stamp 0.25 s before the
    take is 0.25 s before ``now``; none, 0, after the take or implausibly early (a system
    clock step): the take's time."""
    from roadcalc_ros.nodes.inversion import MAX_QUEUED_S, _arrival, _arrival_clock
    off, now = _arrival_clock()
    wall = time.time_ns()
    assert abs((wall - off) * 1e-9 - time.monotonic()) < 1e-3
    rx = int(now * 1e9) + off - 250_000_000
    assert _arrival({"received_timestamp": rx}, off, now) == pytest.approx(now - 0.25, abs=1e-6)
    for info in (None, {}, {"received_timestamp": 0},
                 {"received_timestamp": int(now * 1e9) + off + 10_000_000},
                 {"received_timestamp": int((now - MAX_QUEUED_S - 1) * 1e9) + off}):
        assert _arrival(info, off, now) == now
