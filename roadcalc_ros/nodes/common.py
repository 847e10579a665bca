"""Shared node plumbing: QoS, parameter declaration, window messages <-> numpy.

The only place (with the node modules) that touches rclpy and the generated messages.
"""
from __future__ import annotations

import array
import time
from typing import Any, Iterable

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from roadcalc_ros.io.stream import Window

# Window streams: reliable, keep-all, so a slow consumer queues instead of dropping
# (DESIGN.md: burst replay loses nothing for RELIABLE, KEEP_ALL subscribers).
WINDOW_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    depth=1000,
)

# Credit-based flow control for burst replay: consumers of the suite report how far they have
# processed (diagnostic_msgs/KeyValue: key = node's fully qualified name, value = index one
# past the last sample processed on every stream); replay_node with `pace` > 0 stays at most
# `max_ahead` samples ahead of the slowest of them. DDS acknowledgements are no throttle here:
# Fast DDS acknowledges only on its heartbeat (about 3 s), whatever the batch size.
PROGRESS_TOPIC = "replay/progress"
# KEEP_ALL: a keep-last history is shared by all writers of the topic, so a burst of other
# consumers' reports could evict the slowest consumer's latest one and stall the replay.
PROGRESS_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)

FIELDS = {
    "WrenchWindow": ("wrench",),
    "SpindleStateWindow": ("position", "velocity", "acceleration"),
    "RoadProfileWindow": ("displacement",),
}


def stamp_to_sec(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float, stamp) -> Any:
    """Fill a builtin_interfaces/Time from float seconds (rounded to the nearest ns)."""
    ns = int(round(t * 1e9))
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
    return stamp


def window_from_msg(msg, where: str) -> Window:
    """Validate a window message and turn it into a :class:`Window` (raises WindowError)."""
    kind = type(msg).__name__
    flat = {name: np.frombuffer(getattr(msg, name), dtype=np.float64) if isinstance(getattr(msg, name), array.array)
            else np.asarray(getattr(msg, name), dtype=np.float64) for name in FIELDS[kind]}
    return Window.from_flat(
        wheel=msg.wheel,
        first_sample=msg.first_sample,
        sample_period=msg.sample_period,
        final=msg.final,
        t0=stamp_to_sec(msg.header.stamp),
        where=where,
        **flat,
    )


def fill_window_msg(msg, *, wheel: str, first_sample: int, sample_period: float, final: bool,
                    t0: float, stamp_ns: int | None = None, **arrays: np.ndarray):
    """Fill a window message from (N, 6) arrays (sample-major flattening).

    ``stamp_ns`` (exact integer nanoseconds) takes precedence over the float ``t0``, which cannot
    hold nanoseconds at epoch times.
    """
    if stamp_ns is None:
        sec_to_stamp(t0, msg.header.stamp)
    else:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = f"{wheel}_spindle"
    msg.wheel = wheel
    msg.first_sample = int(first_sample)
    msg.sample_period = float(sample_period)
    msg.final = bool(final)
    for name, a in arrays.items():
        setattr(msg, name, array.array("d", np.ascontiguousarray(a, dtype=np.float64).tobytes()))
    return msg


def describe(description: str, *, unit: str = "", lo=None, hi=None, integer=False,
             read_only=False) -> ParameterDescriptor:
    """A ParameterDescriptor with a description (unit appended) and an optional range."""
    d = ParameterDescriptor(description=description + (f" [{unit}]" if unit else ""),
                            read_only=read_only)
    if lo is not None or hi is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo if lo is not None else -2**62),
                                            to_value=int(hi if hi is not None else 2**62), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(lo if lo is not None else -1e300),
                to_value=float(hi if hi is not None else 1e300), step=0.0)]
    return d


def reject_changes(names: Iterable[str]):
    """A set-parameters callback that refuses changes of ``names`` after start-up."""
    frozen = set(names)

    def callback(params):
        for p in params:
            if p.name in frozen:
                return SetParametersResult(
                    successful=False,
                    reason=f"parameter '{p.name}' is read at start-up and cannot change while running")
        return SetParametersResult(successful=True)

    return callback


class ProgressReporter:
    """Publishes a consumer's progress (index one past the last sample processed on all streams)."""

    def __init__(self, node, enabled: bool = True):
        from diagnostic_msgs.msg import KeyValue

        self._KeyValue = KeyValue
        self._key = node.get_fully_qualified_name()
        self._pub = node.create_publisher(KeyValue, PROGRESS_TOPIC, PROGRESS_QOS) if enabled else None
        self._last = None

    def report(self, end_sample: int | None) -> None:
        if self._pub is None or end_sample is None or end_sample == self._last:
            return
        self._last = end_sample
        self._pub.publish(self._KeyValue(key=self._key, value=str(int(end_sample))))


class JoinedInputs:
    """Input side of a node that joins several window streams sample by sample (vehicle_node:
    the four wheels' wrenches; inversion_node: one wheel's wrench and state): validation,
    sequencing by ``first_sample`` (gaps and duplicates reported, never bridged) and alignment.

    ``report(text)`` logs a problem; ``on_gap()`` ends the current drive before the window after
    a gap is used (the consumer starts again there).
    """

    def __init__(self, topics: dict, wheels: dict, *, report, on_gap, what: str):
        from roadcalc_ros.io.stream import Aligner, StreamTracker

        self.topics, self.wheels = dict(topics), dict(wheels)
        self.report, self.on_gap, self.what = report, on_gap, what
        self.trackers = {name: StreamTracker() for name in self.topics}
        self.aligner = Aligner(self.topics)

    def receive(self, name: str, msg):
        """Validate and sequence a window message; the accepted :class:`Window` or None."""
        from roadcalc_ros.io.stream import WindowError

        topic = self.topics[name]
        try:
            win = window_from_msg(msg, where=f"{topic} (first_sample {msg.first_sample})")
            if win.wheel != self.wheels[name]:
                raise WindowError(f"{topic}: window names wheel {win.wheel!r}, expected "
                                  f"{self.wheels[name]!r}")
        except WindowError as exc:
            self.report(f"rejected window: {exc}")
            return None
        tracker = self.trackers[name]
        verdict = tracker.check(win.first_sample, win.n)
        if verdict.kind in ("duplicate", "overlap"):
            self.report(verdict.message(topic))
            return None
        if verdict.kind == "gap":
            self.report(verdict.message(topic) + f"; {self.what} restarts after the gap")
            self.on_gap()
            for t in self.trackers.values():
                t.expected = None
        tracker.accept(verdict, win.final)
        self.aligner.add(name, win)
        return win


def start_kernels(node, names) -> None:
    """Issue 12: load the compiled kernels ``names`` in a background thread, so the node is
    ready at once (logs "ready"; "kernels loaded" when they are; a window that arrives earlier
    waits for them)."""
    from roadcalc_ros.core import kernels

    if kernels.enabled() and names:
        t0 = time.monotonic()
        kernels.load_in_background(names, done=lambda n: node.get_logger().info(
            f"kernels loaded ({', '.join(n)}) in {time.monotonic() - t0:.2f} s"))
    node.get_logger().info(f"ready (kernels: {kernels.mode()})")
