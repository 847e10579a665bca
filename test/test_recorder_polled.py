"""recorder_node drains its window subscriptions on a timer (issue 12, ``poll_period``): its
window subscriptions are polled (no executor serves them: a window wakes nobody), and what it
records is what the callback per window (``poll_period`` 0) records.

- Two recorders, one polled (the default) and one with a callback per window, get the same five
  streams (wrench fl/fr, state fl, profile fl/fr; 30 windows of 20 samples each, random data)
  through DDS with a duplicate window (wrench fl, 60..79), a gap (state fl, 200..219 never sent)
  and a rejected window (profile fr, NaN at sample 312). The polled recorder's window
  subscriptions are not among ``node.subscriptions`` (what executors serve), the other's are;
  both finish at the final windows (``exit_on_final``); their problems are the same per topic
  (exactly the three faults), their bags hold per topic the same messages (stamps and CDR
  bytes) and exactly the samples sent (the gap's missing). A small batch (``flush_samples``
  100) makes the deferred batches (``_due``: wrench and state batches written in a profile
  window's handling) part of the run.
- Finalised with its windows still queued (``close`` as ``run_nodes`` calls it on SIGINT /
  SIGTERM, the node never spun): every window is taken first. With ``exit_on_final`` the final
  windows complete the bag (not partial); without, it holds every sample and is marked partial
  with the interruption.
- ``stall_timeout``: a polled recorder whose streams stop without a final window finalises the
  bag (partial, "no window for ..."), with every sample sent.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter

from conftest import uniq
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import WINDOW_QOS, fill_window_msg
from roadcalc_ros.nodes.recorder import RecorderNode

pytestmark = pytest.mark.dds

PERIOD = 1e-3
WIN = 20
N = 600                 # 30 windows per stream
T0_NS = 1_700_000_000_123_456_789
TOPICS = ["spindle/fl/wrench_window", "spindle/fr/wrench_window", "spindle/fl/state_window",
          "road/fl/profile_window", "road/fr/profile_window"]
BAG_TOPICS = {"spindle/fl/wrench_window": "/spindle/fl/wrench",
              "spindle/fr/wrench_window": "/spindle/fr/wrench",
              "spindle/fl/state_window": "/spindle/fl/state",
              "road/fl/profile_window": "/road/fl/profile",
              "road/fr/profile_window": "/road/fr/profile"}
KIND = {"wrench_window": (WrenchWindow, ("wrench",)),
        "state_window": (SpindleStateWindow, ("position", "velocity", "acceleration")),
        "profile_window": (RoadProfileWindow, ("displacement",))}


def _data(seed=12):
    rng = np.random.default_rng(seed)
    return {t: {f: rng.standard_normal((N, 6)) for f in KIND[t.split("/")[-1]][1]}
            for t in TOPICS}


def _messages(data, *, faults=True, until=N, final=True):
    """(topic, message) in publication order: window by window, topic by topic."""
    for first in range(0, until, WIN):
        last = first + WIN
        for topic in TOPICS:
            cls, fields = KIND[topic.split("/")[-1]]
            wheel = topic.split("/")[1]

            def msg(arrays):
                return fill_window_msg(cls(), wheel=wheel, first_sample=first,
                                       sample_period=PERIOD, final=final and last == N, t0=0.0,
                                       stamp_ns=T0_NS + first * 1_000_000, **arrays)
            arrays = {f: data[topic][f][first:last] for f in fields}
            if faults and topic == "spindle/fl/state_window" and first == 200:
                continue                                       # gap: 200..219 never sent
            if faults and topic == "road/fr/profile_window" and first == 300:
                bad = {f: a.copy() for f, a in arrays.items()}
                bad["displacement"][12, 3] = np.nan
                yield topic, msg(bad)                          # rejected (NaN at sample 312)
            yield topic, msg(arrays)
            if faults and topic == "spindle/fl/wrench_window" and first == 60:
                yield topic, msg(arrays)                       # duplicate 60..79


def _recorder(ctx, ns, out, **params):
    over = [Parameter("output", value=str(out)), Parameter("topics", value=TOPICS),
            Parameter("report_progress", value=False)]
    over += [Parameter(k, value=v) for k, v in params.items()]
    rec = RecorderNode(context=ctx, namespace=ns, parameter_overrides=over)
    rec.flush_samples = 100          # several batches per stream, some deferred (_due)
    return rec


def _publish(ctx, ns, messages, rec_subs):
    """A node in ``ns`` publishing ``messages`` once every window topic is matched; returns it
    after every message is acknowledged (delivered into the readers' queues)."""
    src = Node("src", context=ctx, namespace=ns)
    pubs = {t: src.create_publisher(KIND[t.split("/")[-1]][0], t, WINDOW_QOS) for t in TOPICS}
    t_end = time.monotonic() + 20
    while time.monotonic() < t_end and not (
            all(p.get_subscription_count() for p in pubs.values())
            and all(s.get_publisher_count() for s in rec_subs)):
        time.sleep(0.02)
    assert all(p.get_subscription_count() for p in pubs.values())
    for topic, m in messages:
        pubs[topic].publish(m)
    for p in pubs.values():
        assert p.wait_for_all_acked(Duration(seconds=10))
    return src


def _bag_messages(path) -> dict[str, list]:
    """Per bag topic, its (log time, CDR bytes) in the bag's order."""
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {}
    with Reader(path) as r:
        for conn, t, raw in r.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw)))
    return out


def _by_topic(problems) -> dict[str, list]:
    out: dict[str, list] = {}
    for p in problems:
        out.setdefault(next(t for t in TOPICS if t in p), []).append(p)
    return out


def _spin_until(ex, cond, timeout):
    t_end = time.monotonic() + timeout
    while not cond() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    return cond()


def _events_executor(ctx):
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=ctx)


def test_polled_recorder_records_what_the_callback_path_records(ros_context, tmp_path):
    data = _data()
    ns_p, ns_c = uniq("recpoll_p"), uniq("recpoll_c")
    polled = _recorder(ros_context, ns_p, tmp_path / "polled")
    each = _recorder(ros_context, ns_c, tmp_path / "each", poll_period=0.0)
    assert polled.poll_period > 0 and polled.poller is not None
    served = list(polled.subscriptions)
    assert len(polled.subs) == len(TOPICS)
    assert not set(polled.subs) & set(served)          # no executor serves the window topics
    assert set(each.subs) <= set(each.subscriptions)   # the callback path: all served
    # still the node's in the graph (a ROS user sees who records what)
    names = dict(polled.get_subscriber_names_and_types_by_node("recorder_node", ns_p))
    assert {f"{ns_p}/{t}" for t in TOPICS} <= set(names)
    ex = _events_executor(ros_context)
    srcs = []
    try:
        ex.add_node(polled)
        ex.add_node(each)
        for ns, rec in ((ns_p, polled), (ns_c, each)):
            srcs.append(_publish(ros_context, ns, _messages(data), rec.subs))
        assert _spin_until(ex, lambda: polled.done.done() and each.done.done(), 30)
    finally:
        ex.shutdown()
        for nd in srcs + [polled, each]:
            nd.destroy_node()
    # the three faults, in both, per topic in the same order
    assert len(polled.problems) == 3, polled.problems
    assert _by_topic(polled.problems) == _by_topic(each.problems)
    probs = _by_topic(polled.problems)
    assert "duplicate: window 60..79" in probs["spindle/fl/wrench_window"][0]
    assert "200..219" in probs["spindle/fl/state_window"][0]
    assert "(first_sample 300)" in probs["road/fr/profile_window"][0] \
        and "not finite at sample 312" in probs["road/fr/profile_window"][0]
    # finished at the final windows (exit_on_final), both partial for the same reasons
    ok_p, summary_p = polled.done.result()
    ok_c, summary_c = each.done.result()
    assert not ok_p and not ok_c
    expect_n = len(TOPICS) * N - WIN     # the gap (the rejected window is sent again, valid)
    for summary in (summary_p, summary_c):
        assert f"{expect_n} samples in {len(TOPICS)} streams (PARTIAL: " in summary, summary
    assert all(s["final"] for s in polled.streams.values())
    # the bags: per topic the same messages, and the samples sent
    a, b = _bag_messages(tmp_path / "polled"), _bag_messages(tmp_path / "each")
    assert set(a) == set(b) == set(BAG_TOPICS.values())
    for topic, bag_topic in BAG_TOPICS.items():
        assert a[bag_topic] == b[bag_topic], topic
        gap = range(200, 220) if topic == "spindle/fl/state_window" else ()
        expect = [i for i in range(N) if i not in gap]
        stamps = [t for t, _ in a[bag_topic]]
        assert stamps == [T0_NS + i * 1_000_000 for i in expect], topic
    # the samples' values (a wrench message's 6 doubles end its CDR bytes)
    fl = np.array([np.frombuffer(raw[-48:], dtype="<f8") for _, raw in a["/spindle/fl/wrench"]])
    np.testing.assert_array_equal(fl, data["spindle/fl/wrench_window"]["wrench"])


@pytest.mark.parametrize("exit_on_final", [True, False])
def test_close_takes_the_queued_windows_first(ros_context, tmp_path, exit_on_final):
    """SIGINT/SIGTERM path (``run_nodes`` closes every node): windows queued but never polled
    (the recorder's node is in no executor) are all in the bag."""
    data = _data(seed=5)
    ns = uniq(f"recpoll_close_{int(exit_on_final)}")
    rec = _recorder(ros_context, ns, tmp_path / "out", exit_on_final=exit_on_final)
    src = None
    try:
        src = _publish(ros_context, ns, _messages(data, faults=False), rec.subs)
        assert rec.last_window is None             # nothing taken yet: all of it is queued
        rec.close("interrupted before the end of the drive (SIGINT)")
    finally:
        for nd in (src, rec):
            if nd is not None:
                nd.destroy_node()
    assert rec.done.done() and rec.closed
    ok, summary = rec.done.result()
    assert f"{len(TOPICS) * N} samples" in summary, summary
    if exit_on_final:      # the final windows were queued: the bag is complete
        assert ok and rec.problems == [], summary
    else:
        assert not ok and "interrupted" in summary
    bag = _bag_messages(tmp_path / "out")
    for topic, bag_topic in BAG_TOPICS.items():
        assert [t for t, _ in bag[bag_topic]] == [T0_NS + i * 1_000_000 for i in range(N)], topic
    meta = (tmp_path / "out" / "metadata.yaml").read_text()
    assert ("roadcalc_ros.partial" in meta) == (not exit_on_final)


def test_stall_finalises_with_every_window_sent(ros_context, tmp_path):
    data = _data(seed=7)
    ns = uniq("recpoll_stall")
    rec = _recorder(ros_context, ns, tmp_path / "out", stall_timeout=1.0)
    ex = _events_executor(ros_context)
    src = None
    try:
        ex.add_node(rec)
        src = _publish(ros_context, ns, _messages(data, faults=False, until=200, final=False),
                       rec.subs)
        assert _spin_until(ex, lambda: rec.done.done(), 20)
    finally:
        ex.shutdown()
        for nd in (src, rec):
            if nd is not None:
                nd.destroy_node()
    ok, summary = rec.done.result()
    assert not ok and "no window for" in summary and "stall_timeout 1 s" in summary, summary
    bag = _bag_messages(tmp_path / "out")
    for topic, bag_topic in BAG_TOPICS.items():
        assert [t for t, _ in bag[bag_topic]] == [T0_NS + i * 1_000_000 for i in range(200)], topic
    assert "roadcalc_ros.partial" in (tmp_path / "out" / "metadata.yaml").read_text()
