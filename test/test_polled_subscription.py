"""Polled subscriptions (``nodes.common.PolledSubscriptions``, issue 12): a subscription that no
executor serves - a message on it wakes nobody - but that stays the node's (its DDS reader,
seen in the ROS graph under the node) and gives every message, in order, to ``take_all``.

Checked with each executor the suite can run (EventsExecutor, SingleThreadedExecutor) and with
rclpy's MultiThreadedExecutor: 300 messages published, the executor spun while they arrive; an
ordinary subscription of the same node on the same topic gets all 300 through its callback;
``take_all`` returns all 300 in the order sent (and then nothing); the graph lists the topic
among the node's subscriptions; after the node is destroyed ``take_all`` gives nothing instead
of failing. With the Events and SingleThreaded executors the polled subscription's callback is
never called. The MultiThreadedExecutor serves it (the fallback: its callback keeps the
messages for take_all): with a subscription hidden from it, the ordinary one stopped after
60-170 of the 300 (rclpy 9.1.2 on an AMD EPYC; reproducible, also with a plain rclpy node
whose ``subscriptions`` leaves one out), and the node is added to it after the polled
subscription was made or before."""
from __future__ import annotations

import time

import pytest
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import UInt64

from conftest import uniq
from roadcalc_ros.nodes.common import WINDOW_QOS, PolledSubscriptions

pytestmark = pytest.mark.dds

N = 300


class _Polling(PolledSubscriptions, Node):
    pass


def _executor(name, ctx):
    if name == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=ctx)
    if name == "single":
        return SingleThreadedExecutor(context=ctx)
    return MultiThreadedExecutor(num_threads=2, context=ctx)


@pytest.mark.parametrize("raw", [True, False])
@pytest.mark.parametrize("executor", ["events", "single", "multi"])
def test_a_polled_subscription_wakes_no_executor_and_loses_nothing(ros_context, executor, raw):
    ns = uniq("polled")
    node = _Polling("polling", context=ros_context, namespace=ns)
    pub_node = Node("pub", context=ros_context, namespace=ns)
    pub = pub_node.create_publisher(UInt64, "numbers", WINDOW_QOS)
    polled = node.create_polled_subscription(UInt64, "numbers", WINDOW_QOS, raw=raw)
    assert polled.can_take
    ordinary = []
    node.create_subscription(UInt64, "numbers", lambda m: ordinary.append(m.data), WINDOW_QOS)
    ex = _executor(executor, ros_context)
    ex.add_node(node)
    ex.add_node(pub_node)
    t_end = time.monotonic() + 20.0
    while pub.get_subscription_count() < 2 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    assert pub.get_subscription_count() == 2
    # the node's graph entry holds the polled topic (a ROS user sees who subscribes)
    names = dict(node.get_subscriber_names_and_types_by_node("polling", ns))
    assert f"{ns}/numbers" in names
    for k in range(N):
        pub.publish(UInt64(data=k))
    while len(ordinary) < N and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    assert ordinary == list(range(N))
    if executor == "multi":       # the fallback: served, its callback kept every message
        assert not polled.can_take and polled.sub in list(node.subscriptions)
        while len(polled._pending) < N and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
    else:
        assert polled.can_take and polled.sub not in list(node.subscriptions)
        assert polled._pending == []          # no executor called the polled callback
    got = polled.take_all()
    values = [m.data for m in got] if not raw else \
        [int.from_bytes(b[4:12], "little") for b in got]      # CDR: 4-byte header, uint64
    assert values == list(range(N))
    assert polled.take_all() == []
    # info: rclpy's message info with the reception stamp
    pub.publish(UInt64(data=7))
    t_end = time.monotonic() + 10.0
    pairs = []
    while not pairs and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
        pairs = polled.take_all(info=True)
    assert len(pairs) == 1 and pairs[0][0] is not None
    if executor != "multi":       # (a message the executor handed over has no info)
        assert pairs[0][1]["received_timestamp"] > 0
    ex.shutdown()
    node.destroy_node()
    assert polled.take_all() == []


def test_without_rclpy_internals_the_callback_keeps_the_messages(ros_context):
    """Where the subscription cannot be taken from (rclpy internals not as expected) it is an
    ordinary one: the executor serves it and take_all hands over what the callback kept."""
    from roadcalc_ros.nodes import common

    ns = uniq("polled_fb")
    node = _Polling("polling", context=ros_context, namespace=ns)

    class NoTake(common.PolledSubscription):
        __slots__ = ()

        def __init__(self, sub, pending):
            super().__init__(sub, pending)
            self._handle = None
    orig = common.PolledSubscription
    common.PolledSubscription = NoTake
    try:
        polled = node.create_polled_subscription(UInt64, "numbers", WINDOW_QOS)
    finally:
        common.PolledSubscription = orig
    assert not polled.can_take
    assert polled.sub in list(node.subscriptions)       # served by executors
    pub_node = Node("pub", context=ros_context, namespace=ns)
    pub = pub_node.create_publisher(UInt64, "numbers", WINDOW_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    t_end = time.monotonic() + 20.0
    while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    for k in range(20):
        pub.publish(UInt64(data=k))
    got = []
    while len(got) < 20 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
        got += [m.data for m in polled.take_all()]
    assert got == list(range(20))
    ex.shutdown()


def test_a_polled_subscription_made_in_a_multithreaded_executor_is_served(ros_context):
    """A node already in a MultiThreadedExecutor makes its polled subscriptions in the fallback
    mode (see the module): served by the executor, every message kept in order for take_all."""
    ns = uniq("polled_mt")
    node = _Polling("polling", context=ros_context, namespace=ns)
    ex = MultiThreadedExecutor(num_threads=2, context=ros_context)
    ex.add_node(node)
    polled = node.create_polled_subscription(UInt64, "numbers", WINDOW_QOS)
    assert not polled.can_take and polled.sub in list(node.subscriptions)
    ordinary = []
    node.create_subscription(UInt64, "numbers", lambda m: ordinary.append(m.data), WINDOW_QOS)
    pub_node = Node("pub", context=ros_context, namespace=ns)
    pub = pub_node.create_publisher(UInt64, "numbers", WINDOW_QOS)
    ex.add_node(pub_node)
    t_end = time.monotonic() + 20.0
    while pub.get_subscription_count() < 2 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    for k in range(N):
        pub.publish(UInt64(data=k))
    got = []
    while (len(got) < N or len(ordinary) < N) and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
        got += [m.data for m in polled.take_all()]
    assert ordinary == list(range(N)) and got == list(range(N))
    ex.shutdown()
    node.destroy_node()
    pub_node.destroy_node()
