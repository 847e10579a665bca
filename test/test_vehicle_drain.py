"""vehicle_node takes the wrench windows queued behind the one it is called with (issue 12,
burst: one step-1 push and one state window per wheel for all of them): the spindle motion it
publishes equals, bit for bit and sample by sample, what it publishes taking them one at a time,
with a gap in one wheel's stream (reported, the drive restarted after it) and a duplicate
(dropped, reported) among them; and it does publish fewer state windows."""
from __future__ import annotations

import time

import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from conftest import uniq
from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import WINDOW_QOS, fill_window_msg, parse_window
from roadcalc_ros.nodes.entry import make_executor

N, M = 1500, 50          # samples, window
GAP = ("fl", 12)         # fl's window 12 never sent
DUP = ("rr", 5)          # rr's window 5 sent twice


def _windows(ref_bag):
    d = read_drive(ref_bag)
    W = d.wrench_array()
    out = []
    for k in range(N // M):
        for j, w in enumerate(WHEELS):
            if (w, k) == GAP:
                continue
            lo = k * M
            m = fill_window_msg(WrenchWindow(), wheel=w, first_sample=lo,
                                sample_period=d.sample_period, final=k == N // M - 1,
                                t0=float(d.t[lo]), wrench=W[j, lo:lo + M])
            out += [(w, m)] * (2 if (w, k) == DUP else 1)
    return out


def _capture(vehicle):
    """The state windows the node publishes, as {wheel: {sample: row (18,)}} (copied at
    publication: the node reuses its message objects)."""
    rows = {w: {} for w in WHEELS}
    count = {w: 0 for w in WHEELS}
    for w, pub in vehicle.pubs.items():
        real = pub.publish

        def publish(m, w=w, real=real):
            # (the node publishes CDR bytes: read back as the subscribers do)
            v = parse_window(m, "SpindleStateWindow") if isinstance(m, bytes) else m
            a = [np.frombuffer(getattr(v, f), dtype=np.float64).reshape(-1, 6)
                 for f in ("position", "velocity", "acceleration")]
            for i in range(a[0].shape[0]):
                rows[w].setdefault(v.first_sample + i, []).append(np.hstack([x[i] for x in a]))
            count[w] += 1
            real(m)
        pub.publish = publish
    return rows, count


def _vehicle(ros_context, ref_bag, name):
    from roadcalc_ros.nodes.vehicle import VehicleNode
    return VehicleNode(context=ros_context, namespace=uniq(name), parameter_overrides=[
        Parameter("reference_bag", value=str(ref_bag)), Parameter("guide", value="truth"),
        Parameter("report_progress", value=False)])


def _one_at_a_time(ros_context, ref_bag):
    """The reference: each window's bytes handed to the node's callback in publication order,
    nothing else queued (the node as before issue 12's drain)."""
    vehicle = _vehicle(ros_context, ref_bag, "drain_ref")
    vehicle._drain_windows = lambda limit=0: False
    rows, count = _capture(vehicle)
    for w, m in _windows(ref_bag):
        vehicle._on_window(w, serialize_message(m))
    return rows, list(vehicle.problems), count, vehicle.drives


def _queued(ros_context, ref_bag, first):
    """Through DDS: the first ``first`` windows of each wheel one after the other (the drive
    started), then all the others published before the node takes any (its subscriptions
    then hold them all: the executor hands them over a subscription at a time)."""
    vehicle = _vehicle(ros_context, ref_bag, "drain")
    rows, count = _capture(vehicle)
    io = rclpy.create_node("io", context=ros_context, namespace=vehicle.get_namespace())
    pubs = {w: io.create_publisher(WrenchWindow, f"spindle/{w}/wrench_window", WINDOW_QOS)
            for w in WHEELS}
    ex = make_executor(ros_context)
    ex.add_node(vehicle)
    ex.add_node(io)

    def spin(until, limit=60.0):
        t_end = time.monotonic() + limit
        while time.monotonic() < t_end and not until():
            ex.spin_once(timeout_sec=0.02)
    try:
        spin(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20)
        wins = _windows(ref_bag)
        for w, m in wins[:4 * first]:
            pubs[w].publish(m)
        spin(lambda: vehicle.samples_out >= M * (first - 1))
        for w, m in wins[4 * first:]:
            pubs[w].publish(m)
        spin(lambda: vehicle.drives >= 1)
    finally:
        ex.shutdown()
    return rows, list(vehicle.problems), count, vehicle.drives


def test_windows_taken_together_give_the_motion_of_one_at_a_time(ros_context, ref_bag):
    ref, problems_ref, n_ref, drives_ref = _one_at_a_time(ros_context, ref_bag)
    out, problems, n_out, drives = _queued(ros_context, ref_bag, 3)
    assert drives == drives_ref == 1
    assert sorted(problems) == sorted(problems_ref)
    assert any("gap" in p and "restarts after the gap" in p for p in problems), problems
    assert any("duplicate" in p for p in problems), problems
    for w in WHEELS:
        assert sorted(out[w]) == sorted(ref[w])
        # the samples up to the gap, flushed when it was found, and the drive after it
        assert set(range(GAP[1] * M)) | set(range((GAP[1] + 1) * M, N)) == set(ref[w])
        for k, rows in ref[w].items():
            assert len(out[w][k]) == len(rows) == 1, (w, k)
            np.testing.assert_array_equal(out[w][k][0], rows[0], err_msg=f"{w} sample {k}")
        assert n_out[w] < n_ref[w] / 2, (n_out, n_ref)    # taken together: fewer windows
