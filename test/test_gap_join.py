"""A gap in one input stream must not lose the other streams' data before it (issue 12).

An executor (rclpy's EventsExecutor) hands over one subscription's queued windows before the
next one's, so stream A's window after a gap can arrive before the other streams' windows
before the gap. ``JoinedInputs`` holds A's windows from the gap on until the others have
delivered their samples up to it (or their final window, or a gap of their own, or the hold
bound is reached), then reports the gap once, flushes and starts the next part there.

References: the source samples themselves (every joined sample is the source's, drive 1 is
samples 0..a-1, drive 2 is b..N-1 exactly) and delivery in the order of first samples (what
the nodes' drains do for windows queued together); any other interleaving of the streams
(each stream's own order kept) gives the same joined samples, stamps and reports. Node level
(no DDS traffic: the nodes' receive paths are called with the windows' bytes, as in
test_vehicle_drain.py): the profiles / spindle motions published before the gap bit for bit
equal to in-order delivery.
"""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from roadcalc_ros import WHEELS
from roadcalc_ros.msg import SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import HOLD_SAMPLES, JoinedInputs, fill_window_msg

H = 1e-3
T0 = 1_700_000_000.0 + 0.123      # epoch-like stamps: t0 arithmetic is not exact there


def cuts(n, rng, lo, hi, must=()):
    """Window cut points 0 = c0 < c1 < ... = n, sizes lo..hi, including the points ``must``."""
    pts = {0, n, *must}
    j = 0
    while j < n:
        j += int(rng.integers(lo, hi + 1))
        pts.add(min(j, n))
    return sorted(pts)


def source(names, n, seed):
    """Per stream: (n, 6) rows, column 0 the stream's index, 1 the sample, the rest noise."""
    rng = np.random.default_rng(seed)
    out = {}
    for i, name in enumerate(names):
        r = rng.normal(size=(n, 6))
        r[:, 0], r[:, 1] = i, np.arange(n)
        out[name] = r
    return out


def windows(name, rows, pts, lost=(0, 0), final=True):
    """(name, first, stop, final) of the windows between the cut points, samples lost[0]..
    lost[1]-1 left out (whole windows)."""
    n = rows.shape[0]
    return [(name, a, b, final and b == n) for a, b in zip(pts[:-1], pts[1:])
            if not (lost[0] <= a and b <= lost[1])]


def msg(name, rows, a, b, final):
    return fill_window_msg(WrenchWindow(), wheel=name, first_sample=a, sample_period=H,
                           final=final, t0=T0 + a * H, wrench=rows[a:b])


class Consumer:
    """What vehicle_node / inversion_node do with JoinedInputs: pop after every window, on a
    gap pop what is joinable and end the drive, end it at the aligner's final."""

    def __init__(self, names, **kw):
        self.names = names
        self.problems: list[str] = []
        self.gaps = 0
        self.drives: list[list] = [[]]     # per drive: (first, t0 after pop, {name: rows})
        self.inputs = JoinedInputs({n: f"spindle/{n}/wrench_window" for n in names},
                                   {n: n for n in names}, report=self.problems.append,
                                   on_gap=self.on_gap, what="step 1", **kw)
        self.al = self.inputs.aligner

    def pop(self):
        while (got := self.al.pop()) is not None:
            first, data = got
            self.drives[-1].append((first, self.al.t0, {n: data[n]["wrench"] for n in self.names}))

    def end(self):
        self.drives.append([])
        self.al.reset()

    def on_gap(self):
        self.gaps += 1
        self.pop()
        self.end()

    def feed(self, plan, data):
        for name, a, b, fin in plan:
            self.inputs.receive(name, msg(name, data[name], a, b, fin))
            self.pop()
            for _ in range(10):
                if not self.al.final:
                    break
                self.end()
                self.pop()
        return self

    def joined(self):
        """Per non-empty drive: (first sample, t0 of its first sample, {name: rows})."""
        out = []
        for blocks in self.drives:
            if not blocks:
                continue
            k = blocks[0][0]
            for first, _, d in blocks:
                assert first == k, (first, k)          # contiguous within a drive
                k += d[self.names[0]].shape[0]
            m0 = blocks[0][2][self.names[0]].shape[0]
            out.append((blocks[0][0], blocks[0][1] - m0 * H,
                        {n: np.concatenate([d[n] for _, _, d in blocks]) for n in self.names}))
        return out


def in_order(plans):
    """The streams' windows by first sample (ties: stream order), as the nodes' drains merge."""
    idx = {p[0][0]: i for i, p in enumerate(plans)}
    return sorted((w for p in plans for w in p), key=lambda w: (w[1], idx[w[0]]))


def a_first(plans, gi):
    """Stream ``gi``'s windows all first (its windows after the gap before the others' before
    it: the executor handing over that subscription's queue first), then the others."""
    return list(plans[gi]) + in_order([p for i, p in enumerate(plans) if i != gi])


def interleaved(plans, rng):
    """A random interleaving keeping each stream's own order."""
    order = rng.permutation(np.repeat(np.arange(len(plans)), [len(p) for p in plans]))
    its = [iter(p) for p in plans]
    return [next(its[i]) for i in order]


def check_drives(got, data, names, a, b, n):
    """Drive 1 = samples 0..a-1, drive 2 = b..n-1, each the source's rows exactly."""
    assert [(g[0], g[2][names[0]].shape[0]) for g in got] == [(0, a), (b, n - b)], \
        [(g[0], g[2][names[0]].shape[0]) for g in got]
    for (first, t0, d), (lo, hi) in zip(got, ((0, a), (b, n))):
        assert abs(t0 - (T0 + lo * H)) < 1e-6     # the stamp of its first sample
        for name in names:
            np.testing.assert_array_equal(d[name], data[name][lo:hi])


CASES = [  # (streams, gap stream, a, b, other streams' cuts at a and b too?)
    (2, 0, 200, 300, True), (2, 0, 200, 300, False), (2, 1, 120, 137, False),
    (2, 0, 37, 451, False), (4, 0, 200, 300, True), (4, 2, 233, 260, False),
    (4, 3, 500, 517, False), (4, 1, 60, 61, True),
]


@pytest.mark.parametrize("k, gi, a, b, at_bounds", CASES)
def test_gap_join_does_not_depend_on_the_order_of_the_streams(k, gi, a, b, at_bounds):
    names = list(WHEELS[:k])
    n = 600
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        data = source(names, n, seed)
        plans = []
        for i, name in enumerate(names):
            if i == gi:
                pts = cuts(n, rng, 10, 60, must=(a, b))
                plans.append(windows(name, data[name], pts, lost=(a, b)))
            else:
                pts = cuts(n, rng, 5, 120, must=(a, b) if at_bounds else ())
                if not at_bounds:         # a and b inside windows of these streams
                    pts = [p for p in pts if p not in (a, b) or p in (0, n)]
                plans.append(windows(name, data[name], pts))
        ref = Consumer(names).feed(in_order(plans), data)
        want_problem = [f"spindle/{names[gi]}/wrench_window: gap: expected sample {a}, window "
                        f"starts at {b} ({b - a} samples missing: {a}..{b - 1}); step 1 restarts "
                        f"after the gap"]
        assert ref.problems == want_problem and ref.gaps == 1
        check_drives(ref.joined(), data, names, a, b, n)
        others_first = in_order([p for i, p in enumerate(plans) if i != gi]) + list(plans[gi])
        orders = [a_first(plans, gi), others_first] + \
                 [interleaved(plans, rng) for _ in range(6)]
        for plan in orders:
            c = Consumer(names).feed(plan, data)
            assert c.problems == ref.problems and c.gaps == 1, c.problems
            got = c.joined()
            check_drives(got, data, names, a, b, n)
            for (f1, t1, d1), (f2, t2, d2) in zip(got, ref.joined()):
                assert (f1, t1) == (f2, t2)
            assert not any(c.inputs.waiting.values())


def test_the_bug_a_gap_seen_first_lost_the_other_streams_samples_before_it():
    """Without the hold (hold_samples 0: the gap ends the drive when it is seen), stream A's
    windows delivered first lose everything before the gap: nothing of 0..a-1 is joined."""
    names = ["fl", "fr"]
    n, a, b = 400, 150, 200
    data = source(names, n, 7)
    rng = np.random.default_rng(7)
    plans = [windows("fl", data["fl"], cuts(n, rng, 10, 40, (a, b)), lost=(a, b)),
             windows("fr", data["fr"], cuts(n, rng, 10, 40))]
    old = Consumer(names, hold_samples=0).feed(a_first(plans, 0), data)
    assert all(g[0] >= b for g in old.joined()), [g[0] for g in old.joined()]
    new = Consumer(names).feed(a_first(plans, 0), data)
    check_drives(new.joined(), data, names, a, b, n)


def test_a_stream_that_never_catches_up_ends_the_hold_at_the_bound():
    """fr stops at sample 90 (its publisher gone) while fl has a gap at 150..199 and goes on:
    fl's windows wait until it has delivered more than hold_samples after the gap; then the
    drive ends at what was joined (0..89), reported, nothing waits any more, and fl's later
    windows are taken at once. fr's samples that come late join in the next part from b."""
    names = ["fl", "fr"]
    n, a, b, hold = 600, 150, 200, 120
    data = source(names, n, 3)
    fl = windows("fl", data["fl"], list(range(0, n + 1, 25)), lost=(a, b))
    fr = windows("fr", data["fr"], list(range(0, n + 1, 30)))
    early, late = [w for w in fr if w[2] <= 90], [w for w in fr if w[2] > 90]
    c = Consumer(names, hold_samples=hold)
    c.feed(early, data)
    post = [w for w in fl if w[1] >= b]
    c.feed([w for w in fl if w[1] < b] + post[:4], data)   # 100 samples after the gap: waiting
    assert c.gaps == 0 and not c.problems
    assert sum(w.n for w in c.inputs.waiting["fl"]) == 100
    c.feed(post[4:5], data)                             # 125 > 120: the bound
    assert c.gaps == 1 and len(c.problems) == 2, c.problems
    assert c.problems[0] == (
        "spindle/fr/wrench_window: no samples up to the gap in spindle/fl/wrench_window at "
        "sample 150 while spindle/fl/wrench_window delivered 125 samples after it (hold limit "
        "120); step 1 ends the drive at what was joined, their later samples before the gap are "
        "dropped")
    assert c.problems[1].startswith("spindle/fl/wrench_window: gap: expected sample 150, "
                                    "window starts at 200")
    assert not any(c.inputs.waiting.values()) and c.inputs._n_waiting == 0
    assert c.al._end["fl"] == 325 and c.al._end["fr"] is None      # fl's windows taken
    c.feed(post[5:7], data)                             # taken at once, nothing waits
    assert not any(c.inputs.waiting.values()) and c.al._end["fl"] == 375
    got = c.joined()
    assert len(got) == 1 and got[0][0] == 0 and got[0][2]["fl"].shape[0] == 90
    np.testing.assert_array_equal(got[0][2]["fr"], data["fr"][:90])
    # fr comes back late: its samples before the gap are dropped, from b on it joins fl
    c.feed(late + post[7:], data)
    got = c.joined()
    assert [(g[0], g[2]["fl"].shape[0]) for g in got] == [(0, 90), (b, n - b)]
    for name in names:
        np.testing.assert_array_equal(got[1][2][name], data[name][b:])
    assert len(c.problems) == 2
    assert HOLD_SAMPLES >= 10 * 500       # the default: seconds of a drive at 0.5-1 kHz


def test_gap_in_the_second_of_two_drives_queued_back_to_back():
    """Drive 1 (300 samples) and drive 2 (400, fl loses 100..159) queued back to back, fl's
    windows of both drives first: drive 1 whole, drive 2 split at the gap; as in order."""
    names = ["fl", "fr"]
    d1, d2 = source(names, 300, 11), source(names, 400, 12)
    rng = np.random.default_rng(5)
    plans = {}
    for name in names:
        lost = (100, 160) if name == "fl" else (0, 0)
        p1 = [(w, 1) for w in windows(name, d1[name], cuts(300, rng, 10, 50))]
        p2 = [(w, 2) for w in windows(name, d2[name], cuts(400, rng, 10, 50, (100, 160)
                                                           if name == "fl" else ()), lost=lost)]
        plans[name] = p1 + p2

    def run(plan):
        c = Consumer(names)
        for (name, a, b, fin), d in plan:
            c.feed([(name, a, b, fin)], d1 if d == 1 else d2)
        return c
    ref = run(sorted(plans["fl"] + plans["fr"], key=lambda x: (x[1], x[0][1], x[0][0])))
    out = run(plans["fl"] + plans["fr"])
    for c in (ref, out):
        got = c.joined()
        assert [(g[0], g[2]["fl"].shape[0]) for g in got] == [(0, 300), (0, 100), (160, 240)]
        for (first, t0, d), (src, lo, hi) in zip(got, ((d1, 0, 300), (d2, 0, 100), (d2, 160, 400))):
            assert abs(t0 - (T0 + lo * H)) < 1e-6
            for name in names:
                np.testing.assert_array_equal(d[name], src[name][lo:hi])
        assert len(c.problems) == 1 and "expected sample 100, window starts at 160" in c.problems[0]


# -- node level (no DDS traffic: the receive paths called with the windows' bytes) ----------

def _capture_profiles(node):
    """inversion_node's profile windows as (first_sample, final, rows) (copied: the node
    reuses its message)."""
    out = []
    real = node.pub.publish

    def publish(m):
        out.append((m.first_sample, m.final,
                    np.frombuffer(m.displacement, dtype=np.float64).reshape(-1, 6).copy()))
        real(m)
    node.pub.publish = publish
    return out


@pytest.mark.dds
def test_inversion_node_profiles_before_the_gap_equal_in_order_delivery(ros_context):
    """The wrench stream loses 100..139 (windows of 20), the state stream (windows of 30, one
    across 100 and one across 140) is whole: the wrench windows all first (after the gap
    too), then the states, give the profiles of in-order delivery bit for bit: 0..99 then
    140..359, each the inverter fed that part alone."""
    from conftest import uniq
    from test_inversion_drain import drive, offline_profile

    from roadcalc_ros.io.inputs import load_two_step_config
    from roadcalc_ros.nodes.inversion import InversionNode

    cfg = load_two_step_config("ref")
    n, a, b = 360, 100, 140
    t, q, v, acc, wr = data = drive(n, seed=4)
    wins = [("wrench", lo, min(n, lo + 20)) for lo in range(0, n, 20) if not a <= lo < b]
    sts = [("state", lo, min(n, lo + 30)) for lo in range(0, n, 30)]

    def raw(kind, lo, hi):
        kw = dict(wheel="fl", first_sample=lo, sample_period=1.0 / 500, final=hi == n,
                  t0=float(t[lo]))
        if kind == "wrench":
            return serialize_message(fill_window_msg(WrenchWindow(), wrench=wr[lo:hi], **kw))
        return serialize_message(fill_window_msg(SpindleStateWindow(), position=q[lo:hi],
                                                 velocity=v[lo:hi], acceleration=acc[lo:hi], **kw))

    def run(name, plan):
        node = InversionNode(context=ros_context, namespace=uniq(name), wheel="fl")
        try:
            got = _capture_profiles(node)
            for kind, lo, hi in plan:
                node._on_window(kind, raw(kind, lo, hi))
            return got, list(node.problems)
        finally:
            node.destroy_node()

    ref, p_ref = run("gapjoin_inv_ref", sorted(wins + sts, key=lambda w: (w[1], w[0] == "state")))
    out, p_out = run("gapjoin_inv_out", wins + sts)
    for got, probs in ((ref, p_ref), (out, p_out)):
        assert len(probs) == 1 and "gap: expected sample 100, window starts at 140" in probs[0]
        assert [f for f, fin, _ in got if fin] == [got[-1][0]]     # one final: the drive's end
    def parts(got):
        """The samples before and after the gap (contiguous from 0 and from b)."""
        out = []
        for lo, hi in ((0, a), (b, n)):
            k = lo
            for f, _, u in got:
                if lo <= f < hi:
                    assert f == k, (f, k)
                    k += u.shape[0]
            out.append(np.concatenate([u for f, _, u in got if lo <= f < hi]))
        return out
    (b_ref, a_ref), (b_out, a_out) = parts(ref), parts(out)
    assert b_out.shape == b_ref.shape == (a, 6) and a_out.shape == a_ref.shape == (n - b, 6)
    np.testing.assert_array_equal(b_out, b_ref)
    np.testing.assert_array_equal(a_out, a_ref)
    np.testing.assert_array_equal(b_out, offline_profile(cfg, tuple(x[:a] for x in data)))
    np.testing.assert_array_equal(a_out, offline_profile(cfg, tuple(x[b:] for x in data)))
    assert all(f < a or f >= b for f, _, _ in out + ref)


VN, VA, VB = 1500, 600, 650       # vehicle drive: samples, fl's gap a..b-1


def _vehicle_windows(ref_bag):
    """fl's wrench windows (50 samples) without 600..649, the other wheels' of 70 (one across
    600, one across 650); and the messages' builder."""
    from roadcalc_ros.io.bags import read_drive

    d = read_drive(ref_bag)
    W = d.wrench_array()
    n, a, b = VN, VA, VB
    plan = {w: [(w, lo, min(n, lo + (50 if w == "fl" else 70))) for lo in
                range(0, n, 50 if w == "fl" else 70) if not (w == "fl" and a <= lo < b)]
            for w in WHEELS}

    def message(w, lo, hi):
        return fill_window_msg(
            WrenchWindow(), wheel=w, first_sample=lo, sample_period=d.sample_period,
            final=hi == n, t0=float(d.t[lo]), wrench=W[WHEELS.index(w), lo:hi])
    return plan, message


def _vehicle_in_order(ros_context, ref_bag, name):
    """vehicle_node fed the windows' bytes by first sample, one per callback."""
    return _vehicle_run(ros_context, ref_bag, name, in_order(list(_vehicle_windows(ref_bag)[0]
                                                                  .values())))


def _vehicle_run(ros_context, ref_bag, name, order):
    from test_vehicle_drain import _capture, _vehicle

    _, message = _vehicle_windows(ref_bag)
    vehicle = _vehicle(ros_context, ref_bag, name)
    try:
        vehicle._drain_windows = lambda limit=0: False      # one window per callback
        rows, _ = _capture(vehicle)
        for w, lo, hi in order:
            vehicle._on_window(w, serialize_message(message(w, lo, hi)))
        return rows, list(vehicle.problems), vehicle.drives
    finally:
        vehicle.destroy_node()


def _same_motion(out, ref):
    for w in WHEELS:
        assert set(ref[w]) == set(out[w]) == set(range(VA)) | set(range(VB, VN)), w
        for k, rows in ref[w].items():
            assert len(out[w][k]) == len(rows) == 1, (w, k)
            np.testing.assert_array_equal(out[w][k][0], rows[0], err_msg=f"{w} sample {k}")


@pytest.mark.dds
def test_vehicle_node_motion_before_the_gap_equals_in_order_delivery(ros_context, ref_bag):
    """fl's windows all first (after its gap too), then the other wheels': the spindle motion
    of in-order delivery bit for bit, samples 0..599 and 650..1499."""
    plan, _ = _vehicle_windows(ref_bag)
    ref, p_ref, d_ref = _vehicle_in_order(ros_context, ref_bag, "gapjoin_veh_ref")
    out, p_out, d_out = _vehicle_run(ros_context, ref_bag, "gapjoin_veh_out",
                                     [x for w in WHEELS for x in plan[w]])
    assert p_out == p_ref and len(p_ref) == 1, (p_ref, p_out)
    assert "fl/wrench_window: gap: expected sample 600, window starts at 650" in p_ref[0]
    assert d_out == d_ref == 1
    _same_motion(out, ref)


@pytest.mark.dds
def test_vehicle_node_through_dds_fl_queue_first(ros_context, ref_bag):
    """Through DDS with the nodes' executor: fl's windows published and taken first (the
    executor hands over a subscription's queue at a time), then the other wheels': the same
    motion as in-order delivery, nothing before the gap lost (the bug: 0..599 lost)."""
    import time

    import rclpy
    from test_vehicle_drain import _capture, _vehicle

    from roadcalc_ros.nodes.common import WINDOW_QOS
    from roadcalc_ros.nodes.entry import make_executor

    plan, message = _vehicle_windows(ref_bag)
    ref, p_ref, _ = _vehicle_in_order(ros_context, ref_bag, "gapjoin_veh_ref2")
    vehicle = _vehicle(ros_context, ref_bag, "gapjoin_veh_dds")
    rows, _ = _capture(vehicle)
    io = rclpy.create_node("io", context=ros_context, namespace=vehicle.get_namespace())
    pubs = {w: io.create_publisher(WrenchWindow, f"spindle/{w}/wrench_window", WINDOW_QOS)
            for w in WHEELS}
    ex = make_executor(ros_context)
    ex.add_node(vehicle)
    ex.add_node(io)
    received = []
    receive = vehicle.inputs.receive
    vehicle.inputs.receive = lambda name, msg: (received.append(name), receive(name, msg))[1]

    def spin(until, limit=60.0):
        t_end = time.monotonic() + limit
        while time.monotonic() < t_end and not until():
            ex.spin_once(timeout_sec=0.02)
        return until()
    try:
        assert spin(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20)
        for w, lo, hi in plan["fl"]:
            pubs["fl"].publish(message(w, lo, hi))
        assert spin(lambda: len(received) == len(plan["fl"]))     # all of fl's taken first
        for w in WHEELS[1:]:
            for x in plan[w]:
                pubs[w].publish(message(*x))
        assert spin(lambda: vehicle.drives >= 1)
    finally:
        ex.shutdown()
        vehicle.destroy_node()
        io.destroy_node()
    assert set(received[:len(plan["fl"])]) == {"fl"}
    _same_motion(rows, ref)
    assert vehicle.problems == p_ref and len(p_ref) == 1, vehicle.problems


@pytest.mark.parametrize("k", [2, 4])
def test_several_gaps_and_duplicates_whatever_the_interleaving(k):
    """Gaps in several streams (1-3 whole windows lost, anywhere, up to two per stream) and
    repeated windows: every interleaving of the streams gives the joined samples (drive by
    drive, with their stamps) and the problems (as a set of lines) of in-order delivery; every
    joined sample is the source's. (Of the 80 drives: 77 with gaps, up to 6; 69 with repeats.)"""
    names = list(WHEELS[:k])
    n = 500
    checked = 0
    for seed in range(40):
        rng = np.random.default_rng(1000 + seed)
        data = source(names, n, seed)
        plans = []
        for name in names:
            pts = cuts(n, rng, 5, 60)
            ws = windows(name, data[name], pts)
            for _ in range(int(rng.integers(0, 3))):           # lose 1..3 windows in a row
                i = int(rng.integers(1, len(ws) - 1))
                del ws[i:i + int(rng.integers(1, 4))]
                if not ws[-1][3]:
                    break
            if not ws[-1][3]:       # the final window kept (a lost final is another drive count)
                ws.append((name, pts[-2], n, True))
            for _ in range(int(rng.integers(0, 2))):           # a repeated window
                i = int(rng.integers(0, len(ws) - 1))
                ws.insert(i + 1, ws[i])
            plans.append(ws)
        ref = Consumer(names).feed(in_order(plans), data)
        want = ref.joined()
        for first, t0, d in want:
            m = d[names[0]].shape[0]
            for name in names:
                np.testing.assert_array_equal(d[name], data[name][first:first + m])
        for plan in [a_first(plans, i) for i in range(k)] + \
                [interleaved(plans, rng) for _ in range(8)]:
            c = Consumer(names).feed(plan, data)
            got = c.joined()
            assert [(f, t, d[names[0]].shape[0]) for f, t, d in got] == \
                [(f, t, d[names[0]].shape[0]) for f, t, d in want], (seed, plan)
            for (_, _, d1), (_, _, d2) in zip(got, want):
                for name in names:
                    np.testing.assert_array_equal(d1[name], d2[name])
            assert sorted(c.problems) == sorted(ref.problems), (seed, c.problems, ref.problems)
            assert not any(c.inputs.waiting.values())
            checked += 1
    assert checked == 40 * (k + 8)
