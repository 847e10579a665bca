"""The node suite (issue 5): replay -> vehicle -> four inversions -> recorder, launch-free.

The suite's output equals the offline two-step procedure (`core.method.twostep.two_step`, what
`roadcalc invert` runs) to <= 1e-9 relative for any window size; malformed windows, gaps and
late consumers are reported, never bridged.
"""
from __future__ import annotations

import time

import numpy as np
from conftest import uniq
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from roadcalc_ros import WHEELS
from roadcalc_ros.core.method.twostep import two_step
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.inputs import load_reference, load_two_step_config
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import WINDOW_QOS, fill_window_msg
from roadcalc_ros.nodes.entry import build_suite
from roadcalc_ros.nodes.inversion import InversionNode

pytestmark = pytest.mark.dds
SPAN = 0.6  # s: the last SPAN seconds of the reference drive are replayed in these tests
# (the end of the drive, so that step 1's reference -- the drive's /truth -- ends where the span
# does, as it does for a whole drive; a mid-drive span would see guidance references beyond
# its end that the offline run, cut to the span, does not have)


@pytest.fixture(scope="module")
def offline(ref_bag):
    """two_step on the last SPAN seconds of the reference drive (samples i0..)."""
    d = read_drive(ref_bag)
    n = int(round(SPAN / d.sample_period))
    i0 = d.n - n
    cfg = load_two_step_config("ref")
    return d, i0, n, two_step(cfg, d.t[i0:], d.wrench_array()[:, i0:], reference=load_reference(ref_bag))


def spin(ex, cond, timeout=120.0):
    t_end = time.monotonic() + timeout
    while not cond() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    return cond()


def run_suite(ctx, ns, bag, out, window, rate=0.0):
    d = read_drive(bag)
    nodes = build_suite(ctx, bag=str(bag), output=str(out), namespace=ns, window=window, rate=rate,
                        guide="truth",
                        start_offset=float(d.t[d.n - int(round(SPAN / d.sample_period))] - d.t[0]))
    ex = SingleThreadedExecutor(context=ctx)
    for nd in nodes:
        ex.add_node(nd)
    assert spin(ex, lambda: nodes[0].done.done()), "recorder did not finish"
    return nodes


def assert_matches_offline(out, offline, tol=1e-9):
    d, i0, n, ref = offline
    back = read_drive(out)
    assert back.partial is None, back.partial
    assert back.n == n
    np.testing.assert_array_equal(back.stamps_ns, d.stamps_ns[i0:])
    for j, w in enumerate(WHEELS):
        np.testing.assert_array_equal(back.wrench[w], d.wrench[w][i0:])
        for a, b in zip(back.states[w], (ref.pos[j], ref.vel[j], ref.acc[j])):
            np.testing.assert_allclose(a, b, rtol=tol, atol=tol * np.max(np.abs(b)))
        u = ref.u[j]
        np.testing.assert_allclose(back.profiles[w], u, rtol=tol, atol=tol * np.max(np.abs(u)))


@pytest.mark.parametrize("window", [7, 50, 1000])
def test_suite_equals_offline_two_step(ros_context, ref_bag, offline, tmp_path, window):
    nodes = run_suite(ros_context, uniq(f"suite_{window}"), ref_bag, tmp_path / "out", window)
    assert all(not getattr(nd, "problems", []) for nd in nodes), [nd.problems for nd in nodes if getattr(nd, "problems", [])]
    assert_matches_offline(tmp_path / "out", offline)
    stats = nodes[2].last_statistics
    assert stats["samples"] == offline[2] and stats["latency_p99_ms"] > 0


def test_malformed_windows_are_rejected_and_nothing_downstream_is_corrupted(ros_context, offline):
    """Wrong length, NaN and a wrong wheel: each is refused with its reason; the good windows
    around them still invert to the offline result."""
    d, i0, n, ref = offline
    ns = uniq("suite_bad")
    inv = InversionNode(context=ros_context, namespace=ns, wheel="fl")
    from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow
    from rclpy.node import Node

    src = Node("src", context=ros_context, namespace=ns)
    pw = src.create_publisher(WrenchWindow, "spindle/fl/wrench_window", WINDOW_QOS)
    ps = src.create_publisher(SpindleStateWindow, "spindle/fl/state_window", WINDOW_QOS)
    got = []
    src.create_subscription(RoadProfileWindow, "road/fl/profile_window", got.append, WINDOW_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(inv)
    ex.add_node(src)
    assert spin(ex, lambda: pw.get_subscription_count() and ps.get_subscription_count()
                and src.count_publishers("road/fl/profile_window"), 20)
    W = d.wrench["fl"][i0:]
    T = d.t[i0:]
    dt = d.sample_period

    def wmsg(a, b, **over):
        m = fill_window_msg(WrenchWindow(), wheel="fl", first_sample=a, sample_period=dt,
                            final=b == n, t0=float(T[a]), wrench=W[a:b])
        for k, v in over.items():
            setattr(m, k, v)
        return m

    def smsg(a, b):
        return fill_window_msg(SpindleStateWindow(), wheel="fl", first_sample=a, sample_period=dt,
                               final=b == n, t0=float(T[a]), position=ref.pos[0, a:b],
                               velocity=ref.vel[0, a:b], acceleration=ref.acc[0, a:b])

    bad_nan = W[100:200].copy()
    bad_nan[3, 2] = np.nan
    step = 100
    for a in range(0, n, step):
        b = min(n, a + step)
        if a == 100:
            pw.publish(wmsg(a, b, wrench=list(W[a:b].ravel())[:-1]))             # wrong length
            m = wmsg(a, b)
            m.wrench = bad_nan.ravel().tolist()
            pw.publish(m)                                                          # NaN
            pw.publish(wmsg(a, b, wheel="xx"))                                     # unknown wheel
        pw.publish(wmsg(a, b))
        ps.publish(smsg(a, b))
    assert spin(ex, lambda: got and got[-1].final, 30)
    probs = " | ".join(inv.problems)
    assert "not a multiple of 6" in probs and "not finite at sample 103 (channel 2" in probs
    assert "unknown wheel 'xx'" in probs and len(inv.problems) == 3
    u = np.concatenate([np.array(m.displacement).reshape(-1, 6) for m in got])
    np.testing.assert_allclose(u, ref.u[0], rtol=1e-9, atol=1e-9 * np.max(np.abs(ref.u[0])))


def test_late_consumer_gap_is_reported_and_marked(ros_context, ref_bag, tmp_path):
    """The fr inversion starts mid-drive: the recorder reports the samples its profile stream
    misses (with their indices) and marks the bag partial."""
    ns = uniq("suite_late")
    nodes = build_suite(ros_context, bag=str(ref_bag), output=str(tmp_path / "out"), namespace=ns,
                        window=20, rate=1.0, duration=1.0, guide="truth")
    early = nodes.pop(3)  # inversion fr: replaced by one created mid-drive
    assert early.wheel == "fr"
    early.destroy_node()
    ex = SingleThreadedExecutor(context=ros_context)
    for nd in nodes:
        ex.add_node(nd)
    rec = nodes[0]
    assert spin(ex, lambda: rec.streams["road/fl/profile_window"]["samples"] > 200, 60)
    replay = nodes[-1]
    ex.remove_node(replay)         # hold the drive until the late node is discovered (load)
    late = InversionNode(context=ros_context, namespace=ns, wheel="fr")  # joins mid-drive
    ex.add_node(late)
    rec_fr = rec.subs[list(rec.streams).index("road/fr/profile_window")]
    assert spin(ex, lambda: late.count_publishers(f"{ns}/spindle/fr/wrench_window") > 0
                and late.count_publishers(f"{ns}/spindle/fr/state_window") > 0
                and rec_fr.get_publisher_count() > 0
                and late.count_subscribers(f"{ns}/road/fr/profile_window") > 0, 60)
    ex.add_node(replay)
    assert spin(ex, lambda: rec.done.done(), 60)
    meta = (tmp_path / "out" / "metadata.yaml").read_text()
    assert "roadcalc_ros.partial" in meta
    fr = rec.streams["road/fr/profile_window"]
    assert 0 < fr["samples"] < rec.streams["road/fl/profile_window"]["samples"]
    first = fr["first"]
    assert any(f"road/fr/profile_window: starts at sample {first}" in p and f"..{first - 1} missing" in p
               for p in rec.problems), rec.problems
    assert "road/fr/profile_window: starts at sample" in meta
