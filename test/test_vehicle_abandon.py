"""A drive whose step 1 diverges is abandoned (vehicle_node): after the failure the node
publishes no spindle motion for that drive - not from a step 1 restarted mid-drive on its
later windows (it did: a fresh steady-state start at the next window, a made-up transient that
a recorder draining its queue at the end put into the partial bag; found by CI in
test_failures) - and the next drive, after the abandoned one's final window, is integrated
afresh, equal bit for bit to the same drive given to a node that saw nothing before.

Windows are handed to the node's callback one at a time (no DDS, the drain switched off), so
each window is its own step-1 push: the divergence is found in the window holding the absurd
sample, and later windows of the drive would have restarted step 1."""
from __future__ import annotations

import numpy as np
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from conftest import uniq
from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import fill_window_msg, parse_window

N, M, BAD = 1500, 50, 1000       # samples, window, the absurd sample (rl, Fz = 1e30 N)


def _windows(d, W):
    for k in range(N // M):
        lo = k * M
        for j, w in enumerate(WHEELS):
            yield w, serialize_message(fill_window_msg(
                WrenchWindow(), wheel=w, first_sample=lo, sample_period=d.sample_period,
                final=k == N // M - 1, t0=float(d.t[lo]), wrench=W[j, lo:lo + M]))


def _node(ros_context, ref_bag, name):
    from roadcalc_ros.nodes.vehicle import VehicleNode
    v = VehicleNode(context=ros_context, namespace=uniq(name), parameter_overrides=[
        Parameter("reference_bag", value=str(ref_bag)), Parameter("guide", value="truth"),
        Parameter("report_progress", value=False)])
    v._drain_windows = lambda limit=0: False
    sent = []       # (drive, first_sample, n, final, position) per wheel-fl state window
    drive = [0]
    real = v.pubs["fl"].publish

    def publish(m):
        s = parse_window(m, "SpindleStateWindow")
        pos = np.frombuffer(s.position, dtype=np.float64).reshape(-1, 6).copy()
        sent.append((drive[0], s.first_sample, pos.shape[0], s.final, pos))
        real(m)
    v.pubs["fl"].publish = publish
    return v, sent, drive


def _feed(v, windows):
    for w, b in windows:
        v._on_window(w, b)
        if v._failing is not None:        # the executor's zero-period timer, here by hand
            v._announce_failure()


def test_a_diverged_drive_is_abandoned_and_the_next_one_starts_afresh(ros_context, ref_bag):
    d = read_drive(ref_bag)
    W = d.wrench_array()[:, :N].copy()
    bad = W.copy()
    bad[2, BAD, 2] = 1e30
    v, sent, drive = _node(ros_context, ref_bag, "abandon")
    try:
        _feed(v, _windows(d, bad))
        assert v.failure is not None and f"step 1 diverged in samples {BAD}.." in v.failure
        first_drive = [s for s in sent if s[0] == 0]
        assert first_drive, "step 1 published nothing before the failure"
        # nothing after the failure: every sample published lies before the absurd one
        assert max(f + n for _, f, n, _, _ in first_drive) <= BAD
        assert all(np.isfinite(p).all() for *_, p in first_drive)
        n_problems = len(v.problems)
        drive[0] = 1
        _feed(v, _windows(d, W))           # the next drive: the clean loads from sample 0
        assert len(v.problems) == n_problems, v.problems[n_problems:]
        second = [s for s in sent if s[0] == 1]
    finally:
        v.destroy_node()
    ref, ref_sent, _ = _node(ros_context, ref_bag, "abandon_ref")
    try:
        _feed(ref, _windows(d, W))
    finally:
        ref.destroy_node()
    assert [(f, n, fin) for _, f, n, fin, _ in second] == \
        [(f, n, fin) for _, f, n, fin, _ in ref_sent]
    assert second[-1][3] and second[-1][1] + second[-1][2] == N
    for a, b in zip(second, ref_sent):
        np.testing.assert_array_equal(a[4], b[4])
