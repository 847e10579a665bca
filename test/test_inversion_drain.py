"""inversion_node takes the windows queued behind the one its callback got (issue 12, burst):
one inverter push and one profile window for all of them; recorder_node likewise per topic.

References: the same node fed window by window (one spin per window, nothing queued) and the
streaming inverter fed the whole drive in one push (the inverter is bit-identical for any window
split: test_sample_map_kernel.py, test_inverter_glue.py), bit for bit; gaps reported with their
sample indices as before, the final window still ends the drive.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import uniq
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from roadcalc_ros.core.method.twostep import make_inverter
from roadcalc_ros.io.inputs import load_two_step_config
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import WINDOW_QOS, fill_window_msg
from roadcalc_ros.nodes.inversion import InversionNode

pytestmark = pytest.mark.dds

H = 1.0 / 500.0     # sample period [s]
N = 360             # samples of the synthetic drive
WIN = 20            # samples per input window (18 windows, fewer than DRAIN_WINDOWS)


def drive(n=N, seed=0):
    """A smooth synthetic spindle drive of one wheel: hub position/velocity/acceleration and
    a wrench about the static load (any finite input is a valid inverter input)."""
    t = np.arange(n) * H
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.5, 4.0, 6)
    ph = rng.uniform(0, 2 * np.pi, 6)
    amp = np.array([0.01, 0.005, 0.02, 0.002, 0.003, 0.001])
    w = 2 * np.pi * f
    q = amp * np.sin(w * t[:, None] + ph)
    v = amp * w * np.cos(w * t[:, None] + ph)
    a = -amp * w ** 2 * np.sin(w * t[:, None] + ph)
    wr = np.array([50.0, -20.0, 3500.0, 5.0, 30.0, 2.0]) * (1 + 0.1 * np.sin(3 * t[:, None] + ph))
    return t, q, v, a, wr


def offline_profile(cfg, data):
    """The streaming inverter fed the whole drive in one push (then finished)."""
    _, q, v, a, wr = data
    inv = make_inverter(cfg, "fl", H)
    outs = [inv.push(q, v, a, wr), inv.finish()]
    return np.concatenate([u for _, u in outs if u.shape[0]])


class Rig:
    """An inversion node (fl; ``parameters``: its parameter overrides) and a source node that
    publishes its input windows (and with ``odometry`` chassis/odom messages) and collects its
    profile windows, in one executor."""

    def __init__(self, ctx, name, parameters=(), odometry=False):
        ns = uniq(name)
        self.inv = InversionNode(context=ctx, namespace=ns, wheel="fl",
                                 parameter_overrides=list(parameters))
        self.src = Node("src", context=ctx, namespace=ns)
        self.pw = self.src.create_publisher(WrenchWindow, "spindle/fl/wrench_window", WINDOW_QOS)
        self.ps = self.src.create_publisher(SpindleStateWindow, "spindle/fl/state_window", WINDOW_QOS)
        self.po = None
        if odometry:
            from nav_msgs.msg import Odometry
            from roadcalc_ros.nodes.sensors import SENSOR_QOS
            self.po = self.src.create_publisher(Odometry, "chassis/odom", SENSOR_QOS)
        self.got: list = []
        self.src.create_subscription(RoadProfileWindow, "road/fl/profile_window", self.got.append,
                                     WINDOW_QOS)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.inv)
        self.ex.add_node(self.src)
        assert self.spin(lambda: self.pw.get_subscription_count() and self.ps.get_subscription_count()
                         and self.src.count_publishers("road/fl/profile_window")
                         and (self.po is None or self.po.get_subscription_count()), 20)

    def spin(self, cond, timeout=30.0):
        t_end = time.monotonic() + timeout
        while not cond() and time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.02)
        return cond()

    def publish(self, data, a, b, n, first=None):
        """Samples a..b-1 of ``data`` as the wrench and state windows of first_sample
        ``first`` (default a) in a drive of n samples."""
        t, q, v, acc, wr = data
        first = a if first is None else first
        fin = first + (b - a) == n
        self.pw.publish(fill_window_msg(WrenchWindow(), wheel="fl", first_sample=first,
                                        sample_period=H, final=fin, t0=float(t[a]), wrench=wr[a:b]))
        self.ps.publish(fill_window_msg(SpindleStateWindow(), wheel="fl", first_sample=first,
                                        sample_period=H, final=fin, t0=float(t[a]),
                                        position=q[a:b], velocity=v[a:b], acceleration=acc[a:b]))

    def count_received(self):
        """Count the window messages the node receives (:attr:`n_received`)."""
        self.n_received = 0
        receive = self.inv.inputs.receive

        def counted(name, msg):
            self.n_received += 1
            return receive(name, msg)
        self.inv.inputs.receive = counted

    def close(self):
        self.ex.shutdown()
        self.inv.destroy_node()
        self.src.destroy_node()


def profiles(msgs):
    """(first_sample, final, (m, 6) displacement) of the profile messages."""
    return [(m.first_sample, m.final, np.array(m.displacement).reshape(-1, 6)) for m in msgs]


def joined(msgs):
    """The drive's profile as one array; the windows must be contiguous from sample 0."""
    k = 0
    for first, _, u in profiles(msgs):
        assert first == k, (first, k)
        k += u.shape[0]
    return np.concatenate([u for _, _, u in profiles(msgs)])


def one_by_one(ctx, name, data, cuts, n, firsts=None):
    """Publish the windows [a, b) one at a time, spinning until each is received."""
    rig = Rig(ctx, name)
    rig.count_received()
    try:
        for i, (a, b) in enumerate(cuts):
            rig.publish(data, a, b, n, None if firsts is None else firsts[i])
            assert rig.spin(lambda: rig.n_received == 2 * (i + 1)), (a, b)
        assert rig.spin(lambda: rig.got and rig.got[-1].final)
        return list(rig.got), list(rig.inv.problems), rig.inv.last_statistics
    finally:
        rig.close()


def all_queued(ctx, name, data, cuts, n, firsts=None):
    """Publish every window before the node spins (a burst: all of them queued)."""
    rig = Rig(ctx, name)
    try:
        for i, (a, b) in enumerate(cuts):
            rig.publish(data, a, b, n, None if firsts is None else firsts[i])
        time.sleep(0.5)      # delivered to the node's reader queue (same process, localhost)
        assert rig.spin(lambda: rig.got and rig.got[-1].final)
        return list(rig.got), list(rig.inv.problems), rig.inv.last_statistics
    finally:
        rig.close()


def test_queued_windows_give_the_same_profile_bit_for_bit(ros_context):
    cfg = load_two_step_config("ref")
    data = drive()
    cuts = [(a, min(N, a + WIN)) for a in range(0, N, WIN)]
    ref = offline_profile(cfg, data)
    seq, p_seq, s_seq = one_by_one(ros_context, "drain_seq", data, cuts, N)
    bur, p_bur, s_bur = all_queued(ros_context, "drain_burst", data, cuts, N)
    assert not p_seq and not p_bur, (p_seq, p_bur)
    u_seq, u_bur = joined(seq), joined(bur)
    assert u_seq.shape == u_bur.shape == (N, 6)
    np.testing.assert_array_equal(u_seq, ref)
    np.testing.assert_array_equal(u_bur, ref)
    # one window per input window one by one; the queued ones far fewer (all the windows queued
    # behind the first callback's one were inverted in one push)
    assert len(seq) >= len(cuts) - 2, len(seq)
    assert len(bur) <= 4 < len(cuts), [(f, u.shape[0]) for f, _, u in profiles(bur)]
    assert sum(1 for m in bur if m.final) == 1 and bur[-1].final
    # latency statistics per sample still cover every sample and window
    for s in (s_seq, s_bur):
        assert s["samples"] == N and s["startup_samples"] <= N
        assert np.isfinite(s["sample_latency_max_ms"]) and s["sample_latency_p50_ms"] >= 0
    assert s_bur["windows"] == len(bur)


def test_a_gap_among_queued_windows_is_reported_and_the_drive_restarts_as_window_by_window(
        ros_context):
    """Windows 100..139 are lost on both streams: the samples before the gap are flushed as an
    interrupted drive, the inversion restarts at 140 and the final window ends that drive; the
    published samples equal window-by-window's bit for bit."""
    cfg = load_two_step_config("ref")
    data = drive(seed=1)
    cuts = [(a, min(N, a + WIN)) for a in range(0, N, WIN) if not 100 <= a < 140]
    seq, p_seq, _ = one_by_one(ros_context, "drain_gap_seq", data, cuts, N)
    bur, p_bur, s_bur = all_queued(ros_context, "drain_gap_burst", data, cuts, N)
    for probs in (p_seq, p_bur):
        # the first stream to show the gap reports it (with the samples lost); the inversion
        # restarts, and the other stream's window at 140 starts the new drive
        assert len(probs) == 1, probs
        assert "gap: expected sample 100, window starts at 140" in probs[0], probs
        assert "100..139" in probs[0] and "restarts after the gap" in probs[0], probs
    for msgs in (seq, bur):
        fin = [i for i, m in enumerate(msgs) if m.final]
        assert fin == [len(msgs) - 1], fin          # only the drive's last window is final
        assert not any(100 <= m.first_sample < 140 for m in msgs)
    # per drive (before and after the gap): the samples, bit for bit; and each drive equals the
    # inverter fed that drive alone
    def split(msgs):
        before = np.concatenate([u for f, _, u in profiles(msgs) if f < 100])
        after = np.concatenate([u for f, _, u in profiles(msgs) if f >= 140])
        return before, after
    (b_seq, a_seq), (b_bur, a_bur) = split(seq), split(bur)
    np.testing.assert_array_equal(b_bur, b_seq)
    np.testing.assert_array_equal(a_bur, a_seq)
    t, q, v, a, wr = data
    np.testing.assert_array_equal(b_bur, offline_profile(cfg, (t[:100], q[:100], v[:100], a[:100],
                                                               wr[:100])))
    np.testing.assert_array_equal(a_bur, offline_profile(cfg, tuple(x[140:] for x in data)))
    assert b_bur.shape[0] == 100 and a_bur.shape[0] == N - 140
    assert s_bur["samples"] == N - 140     # the restarted drive's statistics


def test_two_drives_queued_back_to_back_end_each_with_its_final_window(ros_context):
    """A drive's final window ends its part of the drain: the next drive's windows (first_sample
    from 0 again) queued behind it start a drive of their own; each equals the inverter fed that
    drive alone."""
    cfg = load_two_step_config("ref")
    d1, d2 = drive(200, seed=2), drive(160, seed=3)
    rig = Rig(ros_context, "drain_two")
    try:
        for data, n in ((d1, 200), (d2, 160)):
            for a in range(0, n, WIN):
                rig.publish(data, a, min(n, a + WIN), n)
        time.sleep(0.5)
        assert rig.spin(lambda: sum(1 for m in rig.got if m.final) == 2)
        assert not rig.inv.problems, rig.inv.problems
        got = profiles(rig.got)
        cut = next(i for i, (_, fin, _) in enumerate(got) if fin) + 1
        np.testing.assert_array_equal(joined(rig.got[:cut]), offline_profile(cfg, d1))
        np.testing.assert_array_equal(joined(rig.got[cut:]), offline_profile(cfg, d2))
        assert rig.inv.last_statistics["samples"] == 160
    finally:
        rig.close()


@pytest.mark.parametrize("poll_period", [0.0, 0.02])
def test_recorder_takes_queued_windows_and_writes_the_same_bag(ros_context, synthetic_bag,
                                                               tmp_path, poll_period):
    """recorder_node likewise (issue 12): the wrench windows of a whole drive queued before it
    spins (with a repeated and a NaN window in fl) are taken in far fewer callbacks than
    windows (``poll_period`` 0: a callback per window, which drains what is queued behind it)
    or in none (polled on its timer); the problems reported and the bag equal those of
    window-by-window calls without DDS, and the bag holds the drive bit for bit."""
    from roadcalc_ros import WHEELS
    from roadcalc_ros.io.bags import read_drive
    from rclpy.parameter import Parameter
    from roadcalc_ros.nodes.recorder import RecorderNode

    d = read_drive(synthetic_bag)
    win = 50

    def messages():
        for first in range(0, d.n, win):
            last = min(first + win, d.n)
            for w in WHEELS:
                def m(wrench=None):
                    return fill_window_msg(
                        WrenchWindow(), wheel=w, first_sample=first,
                        sample_period=d.sample_period, final=last == d.n, t0=0.0,
                        stamp_ns=int(d.stamps_ns[first]),
                        wrench=d.wrench[w][first:last] if wrench is None else wrench)
                if w == "fl" and first == 5 * win:
                    bad = d.wrench[w][first:last].copy()
                    bad[2, 1] = np.nan
                    yield w, m(bad)                          # rejected (NaN at sample 252)
                yield w, m()
                if w == "fl" and first == 3 * win:
                    yield w, m()                             # duplicate

    def recorder(ns, out, poll=0.0):
        return RecorderNode(context=ros_context, namespace=ns,
                            parameter_overrides=[Parameter("output", value=str(out)),
                                                 Parameter("report_progress", value=False),
                                                 Parameter("poll_period", value=poll)])

    direct = recorder(uniq("drain_rec_direct"), tmp_path / "direct")
    try:
        for w, m in messages():
            direct._on_window(f"spindle/{w}/wrench_window", m)
        assert direct.done.done()
    finally:
        direct.destroy_node()

    ns = uniq("drain_rec_dds")
    rec = recorder(ns, tmp_path / "dds", poll_period)
    src = Node("src", context=ros_context, namespace=ns)
    pubs = {w: src.create_publisher(WrenchWindow, f"spindle/{w}/wrench_window", WINDOW_QOS)
            for w in WHEELS}
    calls = []
    on_window = rec._on_window
    rec._on_window = lambda topic, msg: (calls.append(topic), on_window(topic, msg))
    ex = SingleThreadedExecutor(context=ros_context)
    try:
        ex.add_node(src)
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end and not all(p.get_subscription_count() for p in pubs.values()):
            time.sleep(0.02)
        n_msgs = 0
        for w, m in messages():
            pubs[w].publish(m)
            n_msgs += 1
        time.sleep(0.5)
        ex.add_node(rec)
        t_end = time.monotonic() + 30
        while not rec.done.done() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
        assert rec.done.done()
    finally:
        ex.shutdown()
        rec.destroy_node()
        src.destroy_node()
    if poll_period > 0:
        assert calls == [] and not set(rec.subs) & set(rec.subscriptions)   # no executor serves them
    else:
        assert 0 < len(calls) < n_msgs / 4, (len(calls), n_msgs)
    assert rec.problems == direct.problems and len(rec.problems) == 2, rec.problems
    assert "duplicate: window 150..199" in rec.problems[0]
    assert "(first_sample 250)" in rec.problems[1] and "not finite at sample 252" in rec.problems[1]
    assert rec.done.result()[1].replace("dds", "direct") == direct.done.result()[1]
    a, b = read_drive(tmp_path / "dds"), read_drive(tmp_path / "direct")
    np.testing.assert_array_equal(a.stamps_ns, d.stamps_ns)
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    for w in WHEELS:
        np.testing.assert_array_equal(a.wrench[w], d.wrench[w])
        np.testing.assert_array_equal(b.wrench[w], d.wrench[w])
