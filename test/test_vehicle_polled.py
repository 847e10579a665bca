"""vehicle_node's fast sensor streams are polled (issue 12): only the stream that releases the
guidance rows after a wrench window (ins: chassis/odom, imu: chassis/imu, wheels: none) is
served by the executor; the others (spindle/joint_states, and with ins chassis/imu) stay the
node's subscriptions in the ROS graph but wake nobody, and are taken where they are needed.

Live feed through DDS (one executor, a replay-like publisher node): the windows of M samples
with the sensor messages up to their last sample before them, then - as a paced replay sends
them when due - the next INS and IMU messages and the joint state after the window's last
sample. To make the case that only the poll covers
deterministic, one stream's messages are held until the node has handled what came before:
ins - the IMU's next message only after the INS' (its callback and the push of what it released
have run, the IMU's was not in yet); wheels - the joint states of a window's last samples only after the node has handled the
window. In both, the node must publish the window's spindle motion (up to its last sample -
step 1's lag of 2 samples) before the next window comes, with its 20 ms sensor timer stopped:
nothing but the poll (nodes.vehicle.POLL_S) wakes it. The same feed with every sensor stream
served by the executor (the node before issue 12) gives the same motion bit for bit; the
release delays (last input sent -> state published) of both are printed, and held to a
generous bound (a broken release would wait for the next window, which never comes)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter

from conftest import uniq
from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import WINDOW_QOS, fill_window_msg
from roadcalc_ros.nodes.entry import make_executor

pytestmark = pytest.mark.dds

M = 10                     # window [samples]
LIMIT_S = 1.0              # generous: a release that works takes ~1-3 ms


def _vehicle(ros_context, ref_bag, guide, name, *, ref=True):
    from roadcalc_ros.nodes.vehicle import VehicleNode
    over = [Parameter("guide", value=guide), Parameter("report_progress", value=False)]
    if ref:
        over.append(Parameter("reference_bag", value=str(ref_bag)))
    else:
        over.append(Parameter("target_speed", value=13.9))
    return VehicleNode(context=ros_context, namespace=uniq(name), parameter_overrides=over)


@pytest.mark.parametrize("guide, served", [("ins", {"odom"}), ("imu", {"imu"}),
                                           ("wheels", set()), ("auto", {"odom", "imu"})])
def test_only_the_releasing_sensor_stream_is_served_by_the_executor(ros_context, ref_bag,
                                                                    guide, served):
    """The executor's view (``Node.subscriptions``) holds the four wrench windows and only the
    set-up's releasing sensor stream (auto without reference_bag: the set-up is chosen at the
    first window, INS and IMU may release); every sensor topic is still the node's in the
    graph; a joint state published while the executor spins never reaches a callback, and is
    in the inbox after the node's 20 ms sensor timer."""
    from roadcalc_ros.nodes.sensors import LIVE_TOPICS, SENSOR_QOS
    vehicle = _vehicle(ros_context, ref_bag, guide, f"polled_{guide}", ref=guide != "auto")
    ns = vehicle.get_namespace()
    seen = {s.topic_name for s in vehicle.subscriptions}
    assert {f"{ns}/spindle/{w}/wrench_window" for w in WHEELS} <= seen
    sensor = {a: f"{ns}/{t}" for t, (_, a) in LIVE_TOPICS.items()}
    assert {a for a, t in sensor.items() if t in seen} == served
    assert set(vehicle._polled) == set(sensor) - served
    io = rclpy.create_node("io", context=ros_context, namespace=ns)
    ex = make_executor(ros_context)
    ex.add_node(vehicle)
    ex.add_node(io)
    try:
        t_end = time.monotonic() + 10
        names = {}
        while time.monotonic() < t_end and not set(sensor.values()) <= set(names):
            ex.spin_once(timeout_sec=0.05)
            names = dict(io.get_subscriber_names_and_types_by_node("vehicle_node", ns))
        assert set(sensor.values()) <= set(names)         # the graph: all three subscribed
        calls = []
        real = vehicle._on_sensor
        vehicle._on_sensor = lambda a, m: (calls.append(a), real(a, m))
        from sensor_msgs.msg import JointState
        pub = io.create_publisher(JointState, "spindle/joint_states", SENSOR_QOS)
        while time.monotonic() < t_end and pub.get_subscription_count() < 1:
            ex.spin_once(timeout_sec=0.05)
        for k in range(5):
            m = JointState(name=list(WHEELS), position=[0.1 * k] * 4, velocity=[1.0] * 4)
            m.header.stamp.sec, m.header.stamp.nanosec = 1, 1000 * k
            pub.publish(m)
        t_end = time.monotonic() + 10
        while time.monotonic() < t_end and vehicle.inbox.received["joints"] < 5:
            ex.spin_once(timeout_sec=0.05)
        assert vehicle.inbox.received["joints"] == 5
        assert "joints" not in calls
        rows = vehicle.inbox.take()[2]
        np.testing.assert_array_equal(rows.angle[:, 0], 0.1 * np.arange(5))
    finally:
        ex.shutdown()
        vehicle.destroy_node()
        io.destroy_node()


def _live(ros_context, ref_bag, guide, n, *, all_events=False):
    """The live feed of the module docstring; returns (rows {wheel: {sample: row}}, per window
    after the start: (hi, samples published before the next window, release delay [s]),
    problems, the polled streams' callback count)."""
    from roadcalc_ros.io.sensors import read_sensors
    from roadcalc_ros.nodes import vehicle as vmod
    from roadcalc_ros.nodes.sensors import SensorPublisher
    from test_vehicle_drain import _capture

    saved = dict(vmod.EVENT_STREAMS)
    if all_events:        # the node as before issue 12: every sensor stream wakes it
        for k in vmod.EVENT_STREAMS:
            vmod.EVENT_STREAMS[k] = ("odom", "imu", "joints")
    try:
        vehicle = _vehicle(ros_context, ref_bag, guide, f"live_{guide}_{int(all_events)}")
    finally:
        vmod.EVENT_STREAMS.clear()
        vmod.EVENT_STREAMS.update(saved)
    for t in list(vehicle.timers):     # the 20 ms sensor timer stopped: only the poll may release
        if t.timer_period_ns == 20_000_000:
            t.cancel()
    rows, _ = _capture(vehicle)
    d = read_drive(ref_bag)
    W = d.wrench_array()
    io = rclpy.create_node("io", context=ros_context, namespace=vehicle.get_namespace())
    records, _ = read_sensors(str(ref_bag), t=d.t, wrench=W)
    sp = SensorPublisher(io, records)
    pubs = {w: io.create_publisher(WrenchWindow, f"spindle/{w}/wrench_window", WINDOW_QOS)
            for w in WHEELS}
    used = {"ins": ("odom", "imu", "joints"), "wheels": ("joints",)}[guide]
    for a in set(sp.pubs) - set(used):
        del sp.pubs[a]                 # (wheels: the INS and the IMU not sent)
    seen = {"windows": 0, "sensor": []}
    receive, on_sensor = vehicle.inputs.receive, vehicle._on_sensor

    def count_window(w, m):    # (the node takes the windows queued behind the one it is handed)
        seen["windows"] += 1
        return receive(w, m)

    def count_sensor(a, m):
        seen["sensor"].append(a)
        on_sensor(a, m)
    vehicle.inputs.receive, vehicle._on_sensor = count_window, count_sensor
    ex = make_executor(ros_context)
    ex.add_node(vehicle)
    ex.add_node(io)

    def spin(until, limit=LIMIT_S):
        t_end = time.monotonic() + limit
        while not until() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.0005)
        return until()

    def send_next(attr, t_last, t_now):
        """Only ``attr``'s next message after t_last (SensorPublisher.publish_next_due)."""
        keep = dict(sp.pubs)
        sp.pubs.clear()
        sp.pubs[attr] = keep[attr]
        try:
            sp.publish_next_due(t_last, t_now)
        finally:
            sp.pubs.clear()
            sp.pubs.update(keep)
    out = []
    try:
        assert spin(lambda: all(p.get_subscription_count() > 0
                                for p in list(pubs.values()) + list(sp.pubs.values())), 20)
        sp.reset()
        for k in range(n // M):
            lo, hi = k * M, (k + 1) * M
            t_end = float(d.t[hi - 1])
            if guide == "wheels":      # the window first, its last joint states after it
                sp.publish_until(t_end - 3.5 * d.sample_period)
            else:
                sp.publish_until(t_end)
            n0 = seen["windows"]
            for j, w in enumerate(WHEELS):
                pubs[w].publish(fill_window_msg(
                    WrenchWindow(), wheel=w, first_sample=lo, sample_period=d.sample_period,
                    final=False, t0=float(d.t[lo]), wrench=W[j, lo:hi]))
            assert spin(lambda: seen["windows"] >= n0 + 4, 20)
            if guide == "wheels":
                sp.publish_until(t_end)
            else:            # the next INS message, handled, then the next IMU message
                s0 = len(seen["sensor"])
                send_next("odom", t_end, float(d.t[hi]) + 0.01)
                assert spin(lambda: "odom" in seen["sensor"][s0:] and (
                    vehicle._release_timer is None or vehicle._release_timer.is_canceled()), 20)
                send_next("imu", t_end, float(d.t[hi]) + 0.01)
            # and, as the paced replay sends it when due, the joint state after the window's
            # last sample: a window whose last row's time lies a rounding beyond the joint
            # state stamped there needs it (without it, ~10 % of the windows lagged a sample
            # more, their last row coming with the next window)
            send_next("joints", t_end, float(d.t[hi]) + 0.01)
            t_sent = time.perf_counter()
            if not vehicle.samples_out:       # before step 1's start: a short look only
                spin(lambda: vehicle.samples_out > 0, 0.03)
            if vehicle.samples_out:
                spin(lambda: vehicle.samples_out >= hi - 2)
                out.append((hi, vehicle.samples_out, time.perf_counter() - t_sent))
    finally:
        ex.shutdown()
    problems = list(vehicle.problems)
    polled_calls = sum(a != "odom" for a in seen["sensor"])
    vehicle.destroy_node()
    io.destroy_node()
    return rows, out, problems, polled_calls


@pytest.mark.parametrize("guide, n", [("ins", 800), ("wheels", 1300)])
def test_a_live_feed_gets_every_sample_once_its_inputs_are_in(ros_context, ref_bag, guide, n):
    rows, steps, problems, polled_calls = _live(ros_context, ref_bag, guide, n)
    ref, steps_ref, problems_ref, calls_ref = _live(ros_context, ref_bag, guide, n,
                                                    all_events=True)
    delays = np.array([s[2] for s in steps if s[1] == s[0] - 2]) * 1e3
    delays_ref = np.array([s[2] for s in steps_ref if s[1] == s[0] - 2]) * 1e3
    print(f"\n{guide}: release delay (last input sent -> state published) [ms], polled "
          f"p50/max {np.median(delays):.2f}/{np.max(delays, initial=0):.2f}, every stream "
          f"served {np.median(delays_ref):.2f}/{np.max(delays_ref, initial=0):.2f}; polled-stream callbacks "
          f"{polled_calls} vs {calls_ref}")
    assert not problems and not problems_ref, (problems, problems_ref)
    assert polled_calls == 0 and calls_ref > n // M         # the polled streams woke nobody
    assert len(steps) >= 20 and len(steps) == len(steps_ref)
    for (hi, published, delay), (hi_r, published_r, _) in zip(steps, steps_ref):
        # every window's motion up to its last sample (step 1's lag) before the next window,
        # what the node released when every stream woke it
        assert hi == hi_r and published == published_r, (hi, published, published_r)
        assert published == hi - 2 and delay < LIMIT_S, (hi, published, delay)
    for w in WHEELS:
        assert sorted(rows[w]) == sorted(ref[w]) and len(rows[w]) >= n - 1000
        for s in ref[w]:
            assert len(rows[w][s]) == len(ref[w][s]) == 1, (w, s)
            np.testing.assert_array_equal(rows[w][s][0], ref[w][s][0], err_msg=f"{w} sample {s}")
