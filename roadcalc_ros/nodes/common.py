"""Shared node plumbing: QoS, parameter declaration, window messages <-> numpy.

The only place (with the node modules) that touches rclpy and the generated messages.
"""
from __future__ import annotations

import array
import inspect
import math
import os
import struct
import sys
import time
from typing import Any, Iterable

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from roadcalc_ros import WHEELS as _WHEELS_T
from roadcalc_ros.io.stream import Window

_WHEELS = frozenset(_WHEELS_T)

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
#: a consumer's progress report waits for the executor's queue (ProgressReporter.report) only
#: while it is less than this far ahead of the last one published [samples]: a tenth of the
#: default credit (max_ahead 2000)
COALESCE_SAMPLES = 200
#: how often a consumer says on replay/progress that its inputs are matched, until its first report
ANNOUNCE_PERIOD_S = 0.2

FIELDS = {
    "WrenchWindow": ("wrench",),
    "SpindleStateWindow": ("position", "velocity", "acceleration"),
    "RoadProfileWindow": ("displacement",),
}


_NO_PARAMETERS = inspect.Signature()


def timer_callback(fn):
    """``fn`` as a timer callback whose signature is known (issue 12): rclpy's executors look
    at a timer callback's signature on every call (for a TimerInfo parameter), and
    ``inspect.signature`` of a bound method takes ~30 us, as much as the replay's whole burst
    tick; a function with ``__signature__`` set answers in ~2 us."""
    def call():
        return fn()
    call.__signature__ = _NO_PARAMETERS
    call.__name__ = getattr(fn, "__name__", "timer_callback")
    return call


class FastLogger:
    """A node's logger (``node.get_logger()``) without rclpy's caller search (issue 12): rclpy
    finds the calling frame with ``inspect.getframeinfo``, which reads the caller's source
    file - ~2 ms at a call site's first message, ~0.6 ms after; the suite's nodes log at the
    end of every drive, 5-10 % of a one-process burst of 4 s. This passes the caller's
    function, file and line to rcutils as rclpy does (the same line on the console, in the log
    file and on /rosout); rclpy's logger (its filters: once, throttle) when that is not
    available."""

    def __init__(self, logger):
        self.logger = logger
        self.name = logger.name
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation as impl
            from rclpy.logging import LoggingSeverity
            self._log, self._enabled = impl.rclpy_logging_rcutils_log, \
                impl.rclpy_logging_logger_is_enabled_for
            self._sev = {s: getattr(LoggingSeverity, s.upper()) for s in ("info", "warn", "error")}
        except (ImportError, AttributeError):
            self._log = None

    def _emit(self, severity: str, text: str) -> None:
        if self._log is None:
            getattr(self.logger, "warning" if severity == "warn" else severity)(text)
            return
        sev = self._sev[severity]
        if not self._enabled(self.name, sev):
            return
        f = sys._getframe(2)
        code = f.f_code
        self._log(sev, self.name, text, code.co_name, os.path.abspath(code.co_filename),
                  f.f_lineno)

    def info(self, text: str) -> None:
        self._emit("info", text)

    def warning(self, text: str) -> None:
        self._emit("warn", text)

    def error(self, text: str) -> None:
        self._emit("error", text)


def fast_log(node) -> FastLogger:
    """The node's :class:`FastLogger` (made at the first call)."""
    log = node.__dict__.get("_roadcalc_fast_log")
    if log is None:
        log = node._roadcalc_fast_log = FastLogger(node.get_logger())
    return log


def stamp_to_sec(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float, stamp) -> Any:
    """Fill a builtin_interfaces/Time from float seconds (rounded to the nearest ns)."""
    ns = int(round(t * 1e9))
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
    return stamp


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_TAIL = struct.Struct("<Qd?")      # first_sample, sample_period, final (8-aligned)


class _Stamp:
    __slots__ = ("sec", "nanosec")


class _Header:
    __slots__ = ("stamp", "frame_id")


class RawWindowMsg:
    """A window message read from its CDR bytes (:func:`window_msg`): the fields the nodes
    read, the arrays as float64 numpy views of the bytes."""

    __slots__ = ("kind", "header", "wheel", "first_sample", "sample_period", "final",
                 "wrench", "position", "velocity", "acceleration", "displacement", "window")


def _cdr_string(b, o: int):
    o += -o % 4
    (n,) = _U32.unpack_from(b, o)
    if n < 1 or o + 4 + n > len(b):
        raise ValueError("string out of bounds")
    return b[o + 4:o + 3 + n].decode(), o + 4 + n


_F8 = np.dtype("<f8")
_isfinite = math.isfinite
_finite, _all = np.isfinite, np.logical_and.reduce


def parse_window(data: bytes, kind: str):
    """Issue 12: a window message (``kind``: WrenchWindow, SpindleStateWindow,
    RoadProfileWindow) from its serialised bytes (CDR, little endian) without rclpy's
    conversion into a Python message; None when the bytes are not in that layout. Offsets
    count from after the 4-byte encapsulation header (CDR alignment).

    A valid window (its arrays of one length, a multiple of 6, every value finite: one
    check over a strided view of all arrays; a known wheel; a finite period > 0) gets its
    :class:`Window` at once (``window``: what :func:`window_from_msg` returns for it); any
    other goes through :func:`window_from_msg`'s checks, which name the problem."""
    if len(data) < 16 or data[:2] != b"\x00\x01":
        return None
    # a writable, aligned copy: the arrays are numpy views of it, as of a message's buffers
    # (a read-only or unaligned array would make the compiled kernels specialise anew)
    b = bytearray(memoryview(data)[4:])
    try:
        m = RawWindowMsg()
        m.kind = kind
        m.window = None        # the valid Window of it (below, or once window_from_msg made it)
        h = m.header = _Header()
        st = h.stamp = _Stamp()
        sec, nsec = st.sec, st.nanosec = _STAMP.unpack_from(b, 0)
        h.frame_id, o = _cdr_string(b, 8)
        wheel, o = _cdr_string(b, o)
        m.wheel = wheel
        o += -o % 8
        first, period, final = m.first_sample, m.sample_period, m.final = _TAIL.unpack_from(b, o)
        o += 17
        size = len(b)
        views = []
        lo = None
        same = None
        for name in FIELDS[kind]:
            o += -o % 4
            (n,) = _U32.unpack_from(b, o)
            o += 4 + -(o + 4) % 8
            if n == 0 or o + 8 * n > size:    # (an empty array: rclpy's reading, rare)
                return None
            if lo is None:
                lo, same = o, n
            elif n != same:
                same = -1
            a = np.frombuffer(b, _F8, n, o)
            setattr(m, name, a)
            views.append((name, a))
            o += 8 * n
        if size - o >= 8:                      # more than padding left: not this layout
            return None
        if same > 0 and not same % 6 and wheel in _WHEELS and _isfinite(period) and period > 0:
            # the arrays as rows of one strided view (each is 8 bytes, its successor's length
            # and padding, before the next): one finite check for all of them
            chk = views[0][1] if len(views) == 1 else \
                np.ndarray((len(views), same), _F8, b, lo, (8 * same + 8, 8))
            if _all(_finite(chk), axis=None):
                rows = same // 6
                win = Window(wheel, first, period, final, float(sec + nsec * 1e-9),
                             {name: a.reshape(rows, 6) for name, a in views})
                win.__dict__["n"] = rows       # (Window.n, cached)
                m.window = win
        return m
    except (ValueError, UnicodeDecodeError, struct.error):
        return None


#: issue 12: window messages parsed lately, by type and bytes: in one process a publication
#: reaches several subscriptions (a wrench window: the vehicle node, its wheel's inversion node
#: and the recorder; a state window: the inversion and the recorder), and each would parse and
#: validate the same bytes (~20 us a window of 50 samples). The entries are shared read-only
#: (nothing writes into a received window's arrays). Looked up by the first PARSED_KEY_BYTES
#: (stamp, frame, wheel, first_sample: hashing whole state windows cost as much as parsing
#: them), then compared whole. The oldest entries go once the entries (their bytes twice: the
#: message and the parsed copy) hold more than PARSED_CACHE_BYTES, about what is in flight in
#: a burst (window 50: ~1500 samples), not more: the next drive, or a benchmark's next run of
#: the same drive in the process, finds nothing of an earlier one. A message above
#: PARSED_MAX_BYTES is parsed anew.
PARSED_CACHE_BYTES = 2 << 20
PARSED_MAX_BYTES = 256 << 10
PARSED_KEY_BYTES = 96
_parsed: dict[tuple[str, bytes], tuple[bytes, RawWindowMsg]] = {}
_parsed_bytes = [0]


def queued_taker(sub):
    """``take()``: the next message queued on the subscription ``sub`` as rclpy's
    ``take_message`` gives it (``(message or CDR bytes, info)``), or None when nothing is
    queued; a callback takes what is queued behind its message without a trip through the
    executor each (issue 12). None when rclpy's internals are not as expected (one message
    per callback then)."""
    try:
        handle = sub.handle
        typ, raw, take_message = sub.msg_type, sub.raw, handle.take_message
    except Exception:
        return None

    def take():
        try:
            with handle:
                return take_message(typ, raw)
        except Exception:
            return None
    return take


class PolledSubscriptions:
    """Mixin for a node class (``class X(PolledSubscriptions, Node)``): subscriptions made with
    :meth:`create_polled_subscription` stay the node's (DDS readers, seen in the graph under the
    node, destroyed with it) but are not handed to executors, so a message arriving on them
    wakes nobody; the node takes what is queued when it chooses (:meth:`PolledSubscription.take_all`)
    - from a timer, or from the callback of the message that needs them (issue 12: in a live run
    each wake-up of a process costs ~40-50 us of CPU beyond the message itself, and the
    processes that wake at a window's arrival compete for 2 cores).

    rclpy's executors learn a node's subscriptions from ``Node.subscriptions``; this property
    leaves the polled ones out while the node is in an executor that is known to serve the rest
    unchanged: rclpy's EventsExecutor and SingleThreadedExecutor (the suite's). Otherwise - a
    MultiThreadedExecutor, any other executor class, or rclpy's internals not as expected - the
    polled subscriptions are ordinary ones whose callback keeps each message for the next
    ``take_all`` (nothing is lost, in order; only the wake-ups stay). Why not the
    MultiThreadedExecutor: with a subscription hidden from it, another subscription of the same
    node on the same topic stopped being served after 60-170 of 300 queued messages (rclpy
    9.1.2, Fast DDS, AMD EPYC; the messages stayed queued, its wait set no longer reported
    them), reproducibly, while a hidden one of another node did not; the EventsExecutor and
    SingleThreadedExecutor are not affected (test_polled_subscription)."""

    @property
    def subscriptions(self):
        subs = getattr(self, "_subscriptions", None)
        polled = getattr(self, "_polled_subscription_ids", None)
        if not isinstance(subs, list) or not polled:
            yield from super().subscriptions
            return
        for s in subs:
            if s not in polled:
                yield s

    @property
    def executor(self):
        return Node.executor.fget(self)

    @executor.setter
    def executor(self, new_executor) -> None:
        # (rclpy's Executor.add_node sets it, before the executor waits on the node)
        if new_executor is not None and not _hides_polled(new_executor):
            self._serve_polled()
        Node.executor.fset(self, new_executor)

    def _serve_polled(self) -> None:
        """The fallback (see the class): every polled subscription handed to the executors,
        its callback keeping the messages for take_all, which then takes nothing directly."""
        for polled in getattr(self, "_polled_list", ()):
            polled._handle = None
        ids = getattr(self, "_polled_subscription_ids", None)
        if ids:
            ids.clear()

    def create_polled_subscription(self, msg_type, topic: str, qos, *, raw: bool = False,
                                   **kwargs) -> "PolledSubscription":
        """A subscription that no executor serves (see the class); its messages (CDR bytes
        with ``raw``) are taken by :meth:`PolledSubscription.take_all`."""
        pending: list = []

        def keep(msg):      # called only if an executor serves it anyway
            pending.append(msg)
        sub = self.create_subscription(msg_type, topic, keep, qos, raw=raw, **kwargs)
        polled = PolledSubscription(sub, pending)
        ex = self.executor
        if ex is not None and not _hides_polled(ex):
            polled._handle = None    # (in an executor that must serve it: the fallback)
        if polled.can_take:     # else the executor serves it: keep() collects for take_all
            if not hasattr(self, "_polled_subscription_ids"):
                self._polled_subscription_ids = set()
            self._polled_subscription_ids.add(sub)
        if not hasattr(self, "_polled_list"):
            self._polled_list = []
        self._polled_list.append(polled)
        return polled


def _hides_polled(executor) -> bool:
    """May :class:`PolledSubscriptions` leave its polled subscriptions out of ``executor``'s
    view? Only for the executors known to serve the rest unchanged (see there)."""
    from rclpy.executors import SingleThreadedExecutor
    try:        # (rclpy.experimental.EventsExecutor is a factory of this class)
        from rclpy.impl.implementation_singleton import rclpy_implementation
        events = (rclpy_implementation.EventsExecutor,)
    except (ImportError, AttributeError):        # (an rclpy without it)
        events = ()
    return isinstance(executor, (SingleThreadedExecutor, *events))


class PolledSubscription:
    """A subscription of :meth:`PolledSubscriptions.create_polled_subscription`: ``take_all``
    returns what is queued on it, in arrival order."""

    __slots__ = ("sub", "_pending", "_handle", "_args")

    def __init__(self, sub, pending: list):
        self.sub = sub
        self._pending = pending
        try:
            self._handle = sub.handle
            self._args = (sub.msg_type, bool(sub.raw))
            self._handle.take_message       # noqa: B018 (rclpy's take, checked once)
        except Exception:
            self._handle = None

    @property
    def can_take(self) -> bool:
        return self._handle is not None

    @property
    def topic_name(self) -> str:
        return self.sub.topic_name

    def take_all(self, limit: int = 100_000, *, info: bool = False) -> list:
        """Every message queued now (at most ``limit``), oldest first: messages (CDR bytes for a
        raw subscription), or with ``info`` pairs (message, rclpy's message info dict - with
        ``received_timestamp`` [ns, system clock] - or None for a message an executor handed
        over)."""
        out: list = []
        if self._pending:
            out.extend((m, None) if info else m for m in self._pending)
            self._pending.clear()
        handle = self._handle
        if handle is None:
            return out
        typ, raw = self._args
        append = out.append
        try:
            with handle:
                take = handle.take_message
                for _ in range(limit - len(out)):
                    got = take(typ, raw)
                    if got is None:
                        break
                    append(got if info else got[0])
        except InvalidHandle:   # a destroyed subscription (node shut down) has nothing left
            pass
        return out


def window_msg(data, cls):
    """The window message of a raw subscription's bytes (:func:`parse_window`, or rclpy's
    deserialisation for another layout); a message object is returned as it is."""
    if not isinstance(data, bytes):
        return data
    kind = cls.__name__
    small = len(data) <= PARSED_MAX_BYTES and kind in FIELDS
    if small:
        key = (kind, data[:PARSED_KEY_BYTES])
        hit = _parsed.get(key)
        if hit is not None and hit[0] == data:
            return hit[1]
    m = parse_window(data, kind)
    if m is None:
        from rclpy.serialization import deserialize_message
        return deserialize_message(data, cls)
    if small:
        old = _parsed.pop(key, None)       # (the same head, other data: the latest counts)
        if old is not None:
            _parsed_bytes[0] -= 2 * len(old[0])
        _parsed[key] = (data, m)
        _parsed_bytes[0] += 2 * len(data)
        while _parsed_bytes[0] > PARSED_CACHE_BYTES and _parsed:
            gone = _parsed.pop(next(iter(_parsed)))[0]
            _parsed_bytes[0] -= 2 * len(gone)
    return m


def window_from_msg(msg, where) -> Window:
    """Validate a window message and turn it into a :class:`Window` (raises WindowError).

    ``where`` (for the error message): a string, or a callable that returns it (issue 12: only
    formatted when the window is bad). Issue 12: the arrays are views of the message's buffers
    and a valid window is checked in a few numpy calls; a bad one goes through
    :meth:`Window.from_flat`, which names the problem. A message read from bytes
    (:class:`RawWindowMsg`, shared by the subscriptions of a process: :func:`window_msg`)
    keeps its valid Window, which the next subscriber gets as it is."""
    raw = type(msg) is RawWindowMsg
    if raw and msg.window is not None:
        return msg.window
    fields = FIELDS[msg.kind if raw else type(msg).__name__]
    arrays = {}
    n = None
    ok = True
    for name in fields:
        v = getattr(msg, name)
        a = np.frombuffer(v, dtype=np.float64) if type(v) is array.array and v.typecode == "d" \
            else np.asarray(v, dtype=np.float64)
        size = a.size
        if a.ndim != 1 or size % 6 or (n is not None and size != 6 * n) or size == 0 \
                or not np.isfinite(a).all():
            ok = False
            break
        n = size // 6
        arrays[name] = a.reshape(n, 6)
    period = msg.sample_period
    if ok and msg.wheel in _WHEELS and math.isfinite(period) and period > 0:
        st = msg.header.stamp
        win = Window(msg.wheel, int(msg.first_sample), float(period), bool(msg.final),
                     float(st.sec + st.nanosec * 1e-9), arrays)
        if raw:
            msg.window = win
        return win
    return Window.from_flat(
        wheel=msg.wheel,
        first_sample=msg.first_sample,
        sample_period=msg.sample_period,
        final=msg.final,
        t0=stamp_to_sec(msg.header.stamp),
        where=where() if callable(where) else where,
        **{name: np.frombuffer(getattr(msg, name), dtype=np.float64)
           if isinstance(getattr(msg, name), array.array) else np.asarray(getattr(msg, name), dtype=np.float64)
           for name in fields},
    )


def fill_window_msg(msg, *, wheel: str, first_sample: int, sample_period: float, final: bool,
                    t0: float, stamp_ns: int | None = None, **arrays: np.ndarray):
    """Fill a window message from (N, 6) arrays (sample-major flattening).

    ``stamp_ns`` (exact integer nanoseconds) takes precedence over the float ``t0``, which cannot
    hold nanoseconds at epoch times. ``msg`` may be one reused for every publication of a
    publisher (issue 12: rclpy serialises it in ``publish``; every field is set here).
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
        a = np.ascontiguousarray(a, dtype=np.float64)
        buf = array.array("d")
        buf.frombytes(a.data.cast("B") if a.size else b"")
        setattr(msg, name, buf)
    return msg


_ENCAPSULATION = b"\x00\x01\x00\x00"       # CDR little endian, no options


def _same_window(a, b, fields) -> bool:
    """Two window messages equal field by field (the arrays byte for byte)."""
    return (a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id, a.wheel,
            a.first_sample, a.final) == (b.header.stamp.sec, b.header.stamp.nanosec,
                                         b.header.frame_id, b.wheel, b.first_sample, b.final) \
        and struct.pack("<d", a.sample_period) == struct.pack("<d", b.sample_period) \
        and all(bytes(memoryview(getattr(a, f)).cast("B"))
                == bytes(memoryview(getattr(b, f)).cast("B")) for f in fields)


class WindowEncoder:
    """Issue 12: window messages of one type (WrenchWindow, SpindleStateWindow,
    RoadProfileWindow) as their CDR bytes, for ``Publisher.publish`` (rclpy publishes bytes
    as they are): no Python message is filled and rclpy does not convert one (~12-15 us of
    :func:`fill_window_msg` and ~5 us of rclpy's publish per window). Same arguments as
    :func:`fill_window_msg`. The layout (the one :func:`parse_window` reads) is checked per
    wheel at its first window: deserialised by rclpy, the bytes must give the message
    :func:`fill_window_msg` fills; if not (or for an empty window, arrays of different
    lengths, values out of range) the message is filled and returned instead, as before."""

    def __init__(self, cls):
        self.cls = cls
        self.fields = FIELDS[cls.__name__]
        self._msg = cls()          # the fallback, reused
        self._heads: dict[str, bytes | None] = {}   # wheel -> constant bytes after the stamp

    def _head(self, wheel: str):
        """(frame_id and wheel strings padded to the 8-aligned first_sample, the padding
        before and after each array's length) of ``wheel``'s windows."""
        out = bytearray()
        o = 8                                  # after the stamp (offsets from the CDR body)
        for s in (f"{wheel}_spindle", wheel):
            data = s.encode() + b"\x00"
            pad = -o % 4
            out += bytes(pad) + _U32.pack(len(data)) + data
            o += pad + 4 + len(data)
        out += bytes(-o % 8)
        o += -o % 8 + 17                       # first_sample, sample_period, final
        pads = []
        for _ in self.fields:                  # (the arrays are 8 n bytes: o stays 8-aligned)
            pad = -o % 4
            o += pad + 4
            pads.append((bytes(pad), bytes(-o % 8)))
            o += -o % 8
        return bytes(out), pads

    def encode(self, *, wheel: str, first_sample: int, sample_period: float, final: bool,
               t0: float, stamp_ns: int | None = None, **arrays: np.ndarray):
        head = self._heads.get(wheel, False)
        if head is None:
            return self._fill(wheel, first_sample, sample_period, final, t0, stamp_ns, arrays)
        ns = int(round(t0 * 1e9)) if stamp_ns is None else int(stamp_ns)
        try:
            data = [np.ascontiguousarray(arrays[f], dtype=np.float64) for f in self.fields]
            n = data[0].size
            if n == 0 or len(arrays) != len(self.fields) or any(a.size != n for a in data):
                raise ValueError("not the fast layout")
            if head is False:
                head = self._head(wheel)
            parts = [_ENCAPSULATION, _STAMP.pack(*divmod(ns, 1_000_000_000)), head[0],
                     _TAIL.pack(int(first_sample), float(sample_period), bool(final))]
            count = _U32.pack(n)
            for a, (pad, pad8) in zip(data, head[1]):
                parts += (pad, count, pad8, a.data)
            raw = b"".join(parts)
        except (ValueError, struct.error, KeyError, TypeError, OverflowError):
            return self._fill(wheel, first_sample, sample_period, final, t0, stamp_ns, arrays)
        if wheel not in self._heads:           # first window of this wheel: check the layout
            from rclpy.serialization import deserialize_message
            ref = fill_window_msg(self.cls(), wheel=wheel, first_sample=first_sample,
                                  sample_period=sample_period, final=final, t0=t0,
                                  stamp_ns=stamp_ns, **arrays)
            try:
                ok = _same_window(deserialize_message(raw, self.cls), ref, self.fields)
            except Exception:
                ok = False
            self._heads[wheel] = head if ok else None
            if not ok:
                return ref
        return raw

    def _fill(self, wheel, first_sample, sample_period, final, t0, stamp_ns, arrays):
        return fill_window_msg(self._msg, wheel=wheel, first_sample=first_sample,
                               sample_period=sample_period, final=final, t0=t0,
                               stamp_ns=stamp_ns, **arrays)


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
        self._node = node
        self._key = node.get_fully_qualified_name()
        self._pub = node.create_publisher(KeyValue, PROGRESS_TOPIC, PROGRESS_QOS) if enabled else None
        self._cdr = None          # CDR bytes of the key (_message), once checked
        self._last = None         # the latest progress (reported)
        self._sent = None         # the latest progress published
        self._sender = None       # timer that publishes it (report)
        self._armed = False       # ... and it is running (issue 12: known without asking rcl)
        self._announcer = None
        self._inputs = list

    def announce_when_ready(self, subscriptions, period: float = ANNOUNCE_PERIOD_S) -> None:
        """Until the first progress report: every ``period`` s, once each of ``subscriptions``
        (the consumer's inputs: a list, or a callable giving the current list, for a node that
        may replace a subscription) has a matched publisher, say so on ``replay/progress`` with
        value 0 (the consumer needs the drive from its first sample on). A replay with
        ``wait_for_consumers`` starts only when it has heard that many consumers, i.e. once
        every edge into them is matched: DDS matches each pair of endpoints on its own, and a
        VOLATILE window published before its reader matched is never delivered (a recorder
        matched to the replay but not yet to the vehicle node lost the first state windows).
        Repeated because the report itself may precede the replay's match of this publisher."""
        if self._pub is None:
            return
        self._inputs = subscriptions if callable(subscriptions) else list(subscriptions).copy
        self._announcer = self._node.create_timer(period, timer_callback(self._announce))

    def _announce(self) -> None:
        if self._announcer is None:
            return
        if all(_matched(s) for s in self._inputs()):
            self._pub.publish(self._KeyValue(key=self._key, value="0"))

    def _stop_announcing(self) -> None:
        if self._announcer is not None:
            self._announcer.cancel()
            self._node.destroy_timer(self._announcer)
            self._announcer = None

    def report(self, end_sample: int | None) -> None:
        """Progress up to ``end_sample`` (one past the last sample processed on all streams).

        Issue 12: published from a timer armed here (period 0, cancelled when it has run), not
        at once: with rclpy's EventsExecutor it runs after the events already queued, so the
        reports of a burst of windows (one per window and stream, ~6 per window of the suite)
        go out as one, with the latest value. Never withheld: the timer runs as soon as the
        executor has served what was queued before it (the replay's credit waits for it); and
        never more than ``COALESCE_SAMPLES`` behind: a report that far ahead of the last one
        published goes out at once (a consumer busy with a long queue in its own process
        would otherwise hold a replay in another process back)."""
        if self._pub is None or end_sample is None or end_sample == self._last:
            return
        # same thread as the announcer's timer (one executor): every announcement is published
        # before the first report, so the replay never sees this consumer's progress go back
        if self._announcer is not None:
            self._stop_announcing()
        self._last = end_sample
        if self._sent is not None and end_sample - self._sent >= COALESCE_SAMPLES:
            self._send()
            return
        if not self._armed:
            if self._sender is None:
                self._sender = self._node.create_timer(0.0, timer_callback(self._send))
            else:
                self._sender.reset()
            self._armed = True

    def _send(self) -> None:
        if self._armed:
            self._sender.cancel()
            self._armed = False
        if self._last is not None and self._last != self._sent:
            self._sent = self._last
            self._pub.publish(self._message(str(int(self._last))))

    def _message(self, value: str):
        """The KeyValue of this consumer's report ``value``: as its CDR bytes (issue 12: rclpy
        publishes them as they are, ~8 us instead of ~35 us for the Python message), checked
        once against rclpy's reading of them; else the Python message."""
        if self._cdr is None:
            from rclpy.serialization import deserialize_message
            key = self._key.encode() + b"\x00"
            head = _ENCAPSULATION + _U32.pack(len(key)) + key
            head += bytes(-(len(head) - 4) % 4)
            try:
                back = deserialize_message(head + _U32.pack(2) + b"0\x00", self._KeyValue)
                ok = (back.key, back.value) == (self._key, "0")
            except Exception:
                ok = False
            self._cdr = head if ok else False
        if self._cdr is False:
            return self._KeyValue(key=self._key, value=value)
        data = value.encode() + b"\x00"
        return self._cdr + _U32.pack(len(data)) + data

    def flush(self) -> None:
        """Publish a pending report now (e.g. before the node is destroyed)."""
        if self._armed:
            self._send()


def _matched(sub) -> bool:
    """Has the subscription a publisher? (A subscription destroyed meanwhile has none.)"""
    try:
        return sub.get_publisher_count() > 0
    except Exception:      # rclpy InvalidHandle: destruction was requested
        return False


def _key(win) -> tuple:
    """Identity of a window's content (a repeated final window has the same stamp and data)."""
    return (win.t0, tuple((k, a.tobytes()) for k, a in sorted(win.arrays.items())))


#: JoinedInputs: at most this many samples of a stream are held after a gap in it while the
#: other streams have not yet delivered their samples up to the gap (10 s at 1 kHz); then the
#: drive ends with what was joined (reported)
HOLD_SAMPLES = 10_000


class JoinedInputs:
    """Input side of a node that joins several window streams sample by sample (vehicle_node:
    the four wheels' wrenches; inversion_node: one wheel's wrench and state): validation,
    sequencing by ``first_sample`` (gaps and duplicates reported, never bridged) and alignment.

    ``report(text)`` logs a problem; ``on_gap()`` ends the current drive before the window after
    a gap is used (the consumer starts again there).

    Drives never mix: once a stream has delivered its final window, its later windows (the next
    drive, e.g. a looping replay that runs ahead on one stream) are held back until the consumer
    ends the drive (``aligner.reset()``), and an exact repeat of a stream's final window (same
    samples, stamp and data) is a duplicate (dropped, reported). Found by the fuzz corpus (test/test_fuzz.py).

    A gap (stream A's samples end at a, its next window starts at b > a) ends the drive only
    once everything joinable before it is in: A's windows from b on wait (:attr:`waiting`)
    until every other stream has delivered its samples up to a, or its final window, or shows
    a gap of its own (an executor hands over one subscription's queued windows before the
    next one's: A's window after the gap may come before the others' windows before it). Then
    the gap that comes first (the lowest a) is reported, the drive is flushed (``on_gap``), and
    the next part starts with the waiting windows; what the other streams delivered beyond a
    (e.g. a window across b) is carried over to it (aligned there as after any restart: the
    common start is the latest stream's first sample), and their sequencing goes on (a
    duplicate is still one); a gap of another stream that ends by b lies inside the samples
    reported missing: that stream starts again after it, not reported. Bound: once a waiting
    stream has received more than ``hold_samples`` samples since its gap (this drive's and
    later drives'), the streams that did not catch up are reported and the drive ends there
    (their samples before the gap that come later are dropped by the alignment of the next
    part). If no window arrives any more at all, the waiting windows (at most the bound) stay
    until one does (there is no clock here). The joined samples, their stamps and the set of problems
    reported do not depend on how the streams' windows interleave (test/test_gap_join.py).
    """

    def __init__(self, topics: dict, wheels: dict, *, report, on_gap, what: str,
                 hold_samples: int = HOLD_SAMPLES):
        from roadcalc_ros.io.stream import Aligner, StreamTracker

        self.topics, self.wheels = dict(topics), dict(wheels)
        self.report, self.on_gap, self.what = report, on_gap, what
        self.trackers = {name: StreamTracker() for name in self.topics}
        self.gen = 0                                          # the consumer's drive number
        self.rx_gen = {name: 0 for name in self.topics}       # drive of each stream's last window
        self.rx_start = {name: None for name in self.topics}  # first sample of that drive
        self.rx_final = {name: None for name in self.topics}  # (start, first, n, key) if final
        self.held = {name: [] for name in self.topics}        # (drive, window) of later drives
        self.hold_samples = int(hold_samples)
        self.waiting = {name: [] for name in self.topics}     # this drive's windows from a gap on
        self._gap = {name: None for name in self.topics}      # the verdict of that gap
        self._waited = {name: 0 for name in self.topics}      # samples received since it
        self._n_waiting = 0                                   # streams waiting
        self._floor = None      # first sample of the part after the last gap (see _accept)
        self.aligner = Aligner(self.topics)
        self.aligner.on_reset = self._release

    def receive(self, name: str, msg):
        """Validate and sequence a window message; the accepted :class:`Window` or None."""
        from roadcalc_ros.io.stream import WindowError

        topic = self.topics[name]
        try:
            win = msg.window if type(msg) is RawWindowMsg else None    # (valid, read at parse)
            if win is None:
                win = window_from_msg(msg, where=lambda: f"{topic} (first_sample {msg.first_sample})")
            if win.wheel != self.wheels[name]:
                raise WindowError(f"{topic}: window names wheel {win.wheel!r}, expected "
                                  f"{self.wheels[name]!r}")
        except WindowError as exc:
            self.report(f"rejected window: {exc}")
            return None
        return self._route(name, win)

    def _route(self, name: str, win):
        """Number the stream's drives as they arrive (a window after a final window starts the
        next drive, unless it repeats that final window: dropped); windows of a later drive than
        the consumer's wait until the consumer has ended its drive. (Windows carry no drive id:
        a window of drive k arriving after drive k's final window would count as drive k + 1;
        one DDS writer never reorders.)"""
        topic = self.topics[name]
        if self.rx_final[name] is not None:
            _start, first, n, key = self.rx_final[name]
            if win.final and (win.first_sample, win.n) == (first, n) and _key(win) == key:
                self.report(f"{topic}: duplicate: final window {first}..{first + n - 1} "
                            f"repeated; dropped")
                return None
            self.rx_gen[name] += 1
            self.rx_final[name] = None
            self.rx_start[name] = win.first_sample
        elif self.rx_start[name] is None:
            self.rx_start[name] = win.first_sample
        gen = self.rx_gen[name]
        if gen > self.gen:
            self.held[name].append((gen, win))     # waits until the consumer ends its drive
            out = win
            if self._n_waiting and self.waiting[name]:     # (counts towards the hold bound)
                self._count_waiting(name, win.n)
        else:
            out = self._accept(name, win)
        if win.final:          # after accepting: a gap reset inside must not end this drive yet
            self.rx_final[name] = (self.rx_start[name], win.first_sample, win.n, _key(win))
        return out

    def _release(self) -> None:
        """After the consumer's reset: a drive that every stream finished is over (the next
        drive's held windows start); after a gap, streams that already delivered their final
        window of this drive count as finished, so that the drive can still end. A stream with
        windows waiting after a gap has not finished (they belong to this drive)."""
        done = {n: not self.waiting[n] and (self.rx_gen[n] > self.gen or (
                    self.rx_gen[n] == self.gen and self.rx_final[n] is not None))
                for n in self.topics}
        self._floor = None
        if all(done.values()):
            self.gen += 1
            for t in self.trackers.values():     # nothing of the next drive accepted yet
                t.expected, t.closed = None, False
            held, self.held = self.held, {n: [] for n in self.topics}
            for name, wins in held.items():
                for gen, win in wins:
                    if gen > self.gen:
                        self.held[name].append((gen, win))
                    else:
                        self._accept(name, win)
        else:
            for name, d in done.items():
                if d:
                    self.aligner._final[name] = True

    def _accept(self, name: str, win):
        if self._n_waiting and self.waiting[name]:     # behind this stream's gap
            self.waiting[name].append(win)
            self._count_waiting(name, win.n)
            return win
        tracker = self.trackers[name]
        if not self._n_waiting and tracker.advance(win.first_sample, win.n, win.final):
            self.aligner.add(name, win)          # the stream goes on (the common case)
            return win
        topic = self.topics[name]
        verdict = tracker.check(win.first_sample, win.n)
        if verdict.kind in ("duplicate", "overlap"):
            self.report(verdict.message(topic))
            return None
        if verdict.kind == "gap" and self._floor is not None and win.first_sample <= self._floor:
            # a gap inside the samples already reported missing (the part after the last gap
            # starts at the floor): this stream starts again with this window, not reported
            self.aligner.drop(name)
            tracker.expected = None
            verdict = tracker.check(win.first_sample, win.n)
        elif verdict.kind == "gap":
            # waits for the other streams' samples before the gap (see the class docstring)
            self.waiting[name] = [win]
            self._gap[name] = verdict
            self._waited[name] = 0
            self._n_waiting += 1
            self._count_waiting(name, win.n)
            if self.waiting[name]:
                self._end_at_gap()
            return win
        tracker.accept(verdict, win.final)
        self.aligner.add(name, win)
        if self._n_waiting:
            self._end_at_gap()
        return win

    def _count_waiting(self, name: str, n: int) -> None:
        """``n`` more samples received on a waiting stream; past the bound the drive ends."""
        self._waited[name] += n
        if self._waited[name] > self.hold_samples:
            self._end_at_gap(force=True)

    def _end_at_gap(self, force: bool = False) -> bool:
        """End the drive at the first gap of the waiting streams if every other stream has
        delivered its samples up to it (or its final window), or ``force`` (the hold bound:
        the others are reported); the waiting windows start the next part. True if it ended."""
        names = [n for n in self.topics if self.waiting[n]]
        if not names:
            return False
        tr = self.trackers
        at = min(tr[n].expected for n in names)
        behind = [n for n in self.topics if n not in names and not tr[n].closed
                  and (tr[n].expected is None or tr[n].expected < at)]
        if behind and not force:
            return False
        first = min(names, key=lambda n: tr[n].expected)         # (topic order on a tie)
        if behind:
            longest = max(names, key=lambda n: self._waited[n])
            self.report(f"{', '.join(self.topics[n] for n in behind)}: no samples up to the gap "
                        f"in {self.topics[first]} at sample {at} while "
                        f"{self.topics[longest]} delivered {self._waited[longest]} samples after "
                        f"it (hold limit {self.hold_samples}); {self.what} ends the drive at "
                        f"what was joined, their later samples before the gap are dropped")
        self.report(self._gap[first].message(self.topics[first])
                    + f"; {self.what} restarts after the gap")
        # the next part starts at the floor (the first stream's window after its gap); the
        # gaps of other streams whose windows after them start by then lie inside the samples
        # reported missing (those streams start again there too, not reported); the others
        # wait on into the next part
        floor = self._gap[first].got
        restart = [n for n in names if self._gap[n].got <= floor]
        # what the other streams delivered beyond the gap goes on into the next part
        carry = {n: self.aligner.pieces(n, at) for n in self.topics if n not in restart}
        self.on_gap()          # (waiting windows still count as this drive's: _release)
        waiting = {n: self.waiting[n] for n in restart}
        for n in restart:
            self.waiting[n], self._gap[n], self._waited[n] = [], None, 0
            tr[n].expected = None
        self._n_waiting -= len(restart)
        for n, pieces in carry.items():
            self.aligner.carry(n, pieces)      # its tracker goes on where it was
        self._floor = floor
        for n, wins in waiting.items():
            for win in wins:
                self._accept(n, win)
        return True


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


#: margin of :func:`min_max_ahead` over the estimator's start rows [s]: the guidance rows trail
#: the wrench samples by up to one period of the slowest sensor, step 1 looks 2 samples ahead
#: and the inverters a few more
START_MARGIN_S = 0.05


def min_max_ahead(setup: str, h: float) -> int:
    """The smallest replay credit ``max_ahead`` [samples] with which a paced run can start:
    step 1 guided by the ``setup`` sensors emits nothing before the estimator's start rows are
    in (imu, wheels: ``start_window``, 1 s; ins, imu: the start-state fit, ``start_fit``,
    0.5 s), and until it emits no consumer reports progress, so the replay (which stays within
    ``max_ahead`` of the slowest consumer) would wait for ever. 1 for /truth or no guidance."""
    if setup not in ("ins", "imu", "wheels"):
        return 1
    from roadcalc_ros.core.method.estimate import estimator_config, start_fit_rows

    c = estimator_config()
    need = start_fit_rows(float(c["start_fit"]) if setup in ("ins", "imu") else 0.0, h)
    if setup in ("imu", "wheels"):
        need = max(need, int(round(float(c["start_window"]) / h)) + 1)
    return need + int(math.ceil(START_MARGIN_S / h))


def check_max_ahead(max_ahead: int, setup: str, h: float, name: str) -> None:
    """ValueError (one line naming the parameter and the minimum) for a credit that cannot
    start the run (:func:`min_max_ahead`)."""
    lo = min_max_ahead(setup, h)
    if max_ahead < lo:
        raise ValueError(f"parameter '{name}' = {max_ahead} samples is below the pipeline's start "
                         f"lag: step 1 guided by the {setup} sensors needs {lo} samples "
                         f"({lo * h:.3f} s) before its first output; give {name} >= {lo}")
