"""recorder_node: subscribes to window streams and writes per-sample messages to a bag.

Topic mapping (DESIGN.md, Bags), whatever namespace the window topic has:
``.../wrench_window`` -> ``/spindle/<wheel>/wrench`` (geometry_msgs/WrenchStamped),
``.../state_window`` -> ``/spindle/<wheel>/state`` (SpindleState), ``.../profile_window`` ->
``/road/<wheel>/profile`` (RoadProfile), wheel from the message; per-sample stamps are the window's
stamp + i * sample_period. The bag is finalised when every stream has delivered its ``final``
window, and on shutdown (SIGINT/SIGTERM) with everything received so far; a bag that misses
samples (gap, interrupted run, a stream that never finished) is marked partial with the reason.

The bag is opened at the first window, written under a locked hidden temporary beside ``output``
(:class:`roadcalc_ros.io.outputs.AtomicOutput`) and renamed into place when finalised: a killed
recorder leaves nothing at ``output`` and its temporary for ``roadcalc repair``. A stream whose
publisher disappears before its final window is reported at once; after ``stall_timeout`` seconds
without any window the bag is finalised, marked partial, and the node fails (exit 1).

Issue 12 (live CPU): the window subscriptions are polled (:class:`~roadcalc_ros.nodes.common.
PolledSubscriptions`): no executor serves them, so a window arriving wakes nobody, and a timer
takes everything queued every ``poll_period`` seconds (at window 10 the twelve streams bring
~1200 windows/s; each wake-up of the process cost ~40-50 us, at the moment the latency chain
replay -> vehicle -> inversions needs the cores). Each topic's windows are handled in arrival
order as the callbacks handled them (the same checks, problems, buffers and bag writes); the
wrench and state topics of a poll before the profile topics, so that their due batches are
still written in a profile window's handling. ``poll_period`` 0: a callback per window, as
before. Whatever is queued when the node finalises (final windows, stall, SIGINT/SIGTERM) is
taken first.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from rclpy.task import Future

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import BagError, BagWriter
from roadcalc_ros.io.stream import StreamTracker, WindowError
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import (
    PolledSubscriptions,
    fast_log,
    WINDOW_QOS,
    ProgressReporter,
    RawWindowMsg,
    queued_taker,
    describe,
    reject_changes,
    timer_callback,
    window_from_msg,
    window_msg,
)

SUFFIXES = {
    "wrench_window": (WrenchWindow, "wrench"),
    "state_window": (SpindleStateWindow, "state"),
    "profile_window": (RoadProfileWindow, "profile"),
}


#: the arrays of each stream kind (window message fields)
FIELDS_OF = {"wrench": ("wrench",), "state": ("position", "velocity", "acceleration"),
             "profile": ("displacement",)}
#: a stream's received samples are written to the bag once this many are buffered (and at its
#: final window, and when the bag is finalised): ~1 s of a 1 kHz drive, about what one MCAP
#: chunk (1 MiB) of the twelve streams holds anyway before it reaches the file
FLUSH_SAMPLES = 1000
#: at most this many queued windows of a topic are taken in one callback (issue 12, burst)
DRAIN_WINDOWS = 32
#: default ``poll_period`` [s] (issue 12): the window subscriptions are drained this often
POLL_PERIOD_S = 0.02


def default_topics(kinds=("wrench",)) -> list[str]:
    names = {"wrench": "spindle/{w}/wrench_window", "state": "spindle/{w}/state_window",
             "profile": "road/{w}/profile_window"}
    return [names[k].format(w=w) for k in kinds for w in WHEELS]


def stream_kind(window_topic: str) -> tuple[type, str]:
    """(message class, kind) for a window topic name."""
    for suffix, (cls, kind) in SUFFIXES.items():
        if window_topic.rstrip("/").endswith(suffix):
            return cls, kind
    raise ValueError(f"recorder_node: topic {window_topic!r} is not a window stream "
                     f"(name must end in {', '.join(SUFFIXES)})")


class RecorderNode(PolledSubscriptions, Node):
    """Records window streams into a rosbag2 (MCAP) directory (see module docstring)."""

    def __init__(self, *, node_name: str = "recorder_node", **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p("output", "", describe("output bag directory (rosbag2: metadata.yaml + MCAP)"))
        p("topics", default_topics(), describe("window topics to record (names ending in "
                                               "wrench_window, state_window or profile_window)"))
        p("overwrite", False, describe("replace an existing output bag"))
        p("exit_on_final", True, describe("finalise the bag and finish once every stream has "
                                          "delivered its final window"))
        p("report_progress", True, describe("publish progress on replay/progress (credit flow "
                                            "control of a burst replay with pace > 0)"))
        p("stall_timeout", 30.0, describe("finalise the bag (partial) and fail when no window "
                                          "arrived for this long after the first one; 0 = wait "
                                          "forever", unit="s", lo=0.0))
        p("poll_period", POLL_PERIOD_S, describe(
            "take the queued windows of all streams this often (no wake-up per window; the "
            "bag is finalised within about this long after the last final window); 0 = a "
            "callback per window", unit="s", lo=0.0))
        self.add_on_set_parameters_callback(reject_changes(["output", "topics", "overwrite",
                                                            "poll_period"]))
        output = self.get_parameter("output").value
        if not output:
            raise ValueError("recorder_node: parameter 'output' is empty: name the bag to write")
        topics = list(self.get_parameter("topics").value)
        if not topics:
            raise ValueError("recorder_node: parameter 'topics' is empty")
        self.exit_on_final = bool(self.get_parameter("exit_on_final").value)
        from roadcalc_ros.io.outputs import check_output

        self.output = output
        self.overwrite = bool(self.get_parameter("overwrite").value)
        check_output(output, (), overwrite=self.overwrite, option="parameter 'output'")
        self.stall_timeout = float(self.get_parameter("stall_timeout").value)
        self.flush_samples = FLUSH_SAMPLES
        self.dest = None           # AtomicOutput, opened at the first window
        self.writer = None
        self.last_window = None    # monotonic time of the last window
        self.streams: dict[str, dict] = {}
        self._offsets: dict[tuple, np.ndarray] = {}   # (n, period) -> per-sample stamp offsets [ns]
        self.poll_period = float(self.get_parameter("poll_period").value)
        self.subs = []             # the rclpy subscriptions (graph, publisher counts)
        self.polled = []           # (topic, stream, PolledSubscription) in the order drained
        self._polling = False      # in _poll (a close from there takes nothing more)
        for i, topic in enumerate(topics):
            cls, kind = stream_kind(topic)
            self.streams[topic] = dict(kind=kind, tracker=StreamTracker(), final=False,
                                       samples=0, windows=0, first=None, buf=[], buffered=0,
                                       cls=cls, stagger=i / len(topics), flushed=False)
            # raw (issue 12): the CDR bytes, read by window_msg without a Python message
            if self.poll_period > 0:
                polled = self.create_polled_subscription(cls, topic, WINDOW_QOS, raw=True)
                self.subs.append(polled.sub)
                self.polled.append((topic, self.streams[topic], polled))
            else:
                self.subs.append(self.create_subscription(
                    cls, topic, lambda msg, topic=topic: self._on_window(topic, msg),
                    WINDOW_QOS, raw=True))
        # wrench and state topics first: their batches due are written at a profile window
        self.polled.sort(key=lambda e: e[1]["kind"] == "profile")
        self._sub_of = dict(zip(self.streams, self.subs))
        self._trackers = [v["tracker"] for v in self.streams.values()]
        self._takers: dict[str, object] = {}     # topic -> take() of its queued messages
        # issue 12 (live): with profile streams, the other streams' batches are written in a
        # profile window's callback (see _window); the topics with a batch due
        self._defer = any(v["kind"] == "profile" for v in self.streams.values())
        self._due: set[str] = set()
        self.progress = ProgressReporter(self, bool(self.get_parameter("report_progress").value))
        self.progress.announce_when_ready(self.subs)
        self.done = Future()
        self.problems: list[str] = []
        self.closed = False
        self.lost_publishers: set[str] = set()
        self.watch = self.create_timer(1.0, timer_callback(self._watch))
        self.poller = self.create_timer(self.poll_period, timer_callback(self._poll)) \
            if self.polled else None
        self._warm = self._start_warm_up()
        self.get_logger().info(f"recording {len(topics)} streams to {output}")

    def _start_warm_up(self):
        """Issue 12: the bag writer's typestore (the package's message definitions parsed,
        ~40-60 ms), the connection definitions and serialisers of the bag types to write
        (``warm_bag_types``: ~1-2 ms a topic at its first write) built in a background thread
        while the node waits for its first window, which joins it (:meth:`_open`), instead of
        on the data path."""
        import threading

        from roadcalc_ros.io import bags
        types = {"wrench": bags.WRENCH_TYPE, "state": bags.STATE_TYPE,
                 "profile": bags.PROFILE_TYPE}
        kinds = sorted({s["kind"] for s in self.streams.values()})

        def run():
            try:
                bags.warm_bag_types([types[k] for k in kinds])
            except Exception:          # the first window builds it again and reports
                pass
        t = threading.Thread(target=run, name="roadcalc-recorder-warm-up", daemon=True)
        t.start()
        return t

    def _open(self) -> None:
        from roadcalc_ros.io.outputs import AtomicOutput

        if self._warm is not None:
            self._warm.join()
            self._warm = None

        self.dest = AtomicOutput(self.output, overwrite=self.overwrite, recording=True,
                                 say=lambda line: self.get_logger().warning(line))
        self.writer = BagWriter(self.dest.path)

    def _watch(self) -> None:
        """Publisher gone before the final window: say so at once; no window for
        ``stall_timeout``: finalise partial."""
        if self.polled:
            self._poll()           # (what is queued counts as arrived)
        if self.closed or self.last_window is None:
            return
        for sub, (topic, s) in zip(self.subs, self.streams.items()):
            if s["windows"] and not s["final"] and topic not in self.lost_publishers \
                    and sub.get_publisher_count() == 0:
                self.lost_publishers.add(topic)
                self._problem(f"{topic}: publisher disappeared after sample "
                              f"{s['tracker'].expected - 1 if s['tracker'].expected else '?'} "
                              f"before the final window")
        idle = time.monotonic() - self.last_window
        if self.stall_timeout > 0 and idle > self.stall_timeout:
            self.failure = f"no window for {idle:.0f} s (stall_timeout {self.stall_timeout:g} s)"
            self.close(self.failure)

    def _on_window(self, topic: str, msg) -> None:
        if self.closed:
            return
        s = self.streams[topic]
        more = self._window(topic, s, msg)
        # issue 12 (burst): the windows queued behind it on this topic, handled one by one as
        # their callbacks would (the same checks, buffer and bag writes), without a trip through
        # the executor each; live (rate 1) nothing is queued and this changes nothing
        if more and not self.closed:
            if topic not in self._takers:       # (made once per topic)
                self._takers[topic] = queued_taker(self._sub_of[topic])
            take = self._takers[topic]
            for _ in range(DRAIN_WINDOWS if take is not None else 0):
                m = take()
                if m is None or not self._window(topic, s, m[0]) or self.closed:
                    break
        if not self.closed:
            self._report_progress()

    def _poll(self) -> None:
        """Issue 12: every window queued on the polled subscriptions handled as its callback
        would have been (per topic in arrival order; wrench and state topics before profile
        topics), then one progress report, published at once."""
        if self.closed or self._polling:
            return
        self._polling = True
        try:
            got = False
            for topic, s, polled in self.polled:
                msgs = polled.take_all()
                if not msgs:
                    continue
                got = True
                for m in msgs:
                    self._window(topic, s, m)
                    if self.closed:
                        return
            if got:
                self._report_progress()
                self.progress.flush()    # (no timer of its own: the process is awake now)
        finally:
            self._polling = False

    def _report_progress(self) -> None:
        ends = [t.expected for t in self._trackers]
        if None not in ends:
            self.progress.report(min(ends))

    def _window(self, topic: str, s: dict, msg) -> bool:
        """One window message of ``topic`` checked and buffered (written when due); False after
        the stream's final window (what is queued behind it waits for the next callback)."""
        msg = window_msg(msg, s["cls"])
        # (a window read from bytes that passed the quick check has its Window already)
        win = msg.window if type(msg) is RawWindowMsg else None
        if win is None:
            try:
                win = window_from_msg(msg, where=lambda: f"{topic} (first_sample {msg.first_sample})")
            except WindowError as exc:
                self._problem(f"rejected window: {exc}")
                return True
        tracker = s["tracker"]
        first, n = win.first_sample, win.n
        if not tracker.advance(first, n, win.final):     # (else: continues its stream)
            verdict = tracker.check(first, n)
            if verdict.kind in ("duplicate", "overlap", "gap"):
                self._problem(verdict.message(topic))
                if verdict.kind != "gap":
                    return True
            tracker.accept(verdict, win.final)
        self.last_window = time.monotonic()
        if self.writer is None:
            self._open()
        if s["first"] is None:
            s["first"] = first
        # per-sample stamps [ns]: the window's exact stamp + i * period (made at the flush)
        st = msg.header.stamp
        stamp = st.sec * 1_000_000_000 + st.nanosec
        if s["buf"] and s["buf"][-1][0] != win.wheel:   # (the wheel names the bag topic)
            self._flush(s)
        s["buf"].append((win.wheel, stamp, n, win.sample_period, win.arrays))
        s["buffered"] += n
        # issue 12 (live): the streams' first batches staggered over one more batch, so that
        # the twelve streams of the suite, which fill at the same pace, are written one or two
        # per window, not all in the same window (~12 x 0.5-4 ms once a second: the suite's
        # p99 latency at window 50 in one process)
        # and a wrench or state stream's batch (and its rest at its final window) is written in
        # the next profile window's callback (a profile window comes out at the end of the
        # suite's chain; the wrench and state windows' callbacks come before the inversions
        # that wait for them), at the latest at twice the batch
        due = self.flush_samples if s["flushed"] else \
            self.flush_samples + int(s["stagger"] * self.flush_samples)
        now = not self._defer or s["kind"] == "profile" or s["buffered"] >= 2 * due
        if (win.final or s["buffered"] >= due) and now:
            self._flush(s)
            self._due.discard(topic)
        elif win.final or s["buffered"] >= due:
            self._due.add(topic)       # (written by close at the latest)
        if s["kind"] == "profile" and self._due:
            for other in sorted(self._due):
                self._flush(self.streams[other])
            self._due.clear()
        s["samples"] += n
        s["windows"] += 1
        if win.final:
            s["final"] = True
            self._report_progress()     # before close (which sends the last report)
            if self.exit_on_final and all(v["final"] for v in self.streams.values()):
                self.close()
        return not win.final

    def _flush(self, s: dict) -> None:
        """Write a stream's buffered windows to the bag in one call (issue 12: the bag writer's
        cost per call, ~0.2 ms, made the recorder the suite's busiest process at small windows;
        the same samples and stamps, in the same order per topic)."""
        buf = s["buf"]
        if not buf or self.writer is None:
            return
        s["buf"], s["buffered"], s["flushed"] = [], 0, True
        wheel = buf[0][0]
        t = self._stamps(buf)
        names = FIELDS_OF[s["kind"]]
        a = {k: (np.concatenate([b[4][k] for b in buf]) if len(buf) > 1 else buf[0][4][k])
             for k in names}
        kind = s["kind"]
        if kind == "wrench":
            self.writer.append_wrenches(wheel, t, a["wrench"])
        elif kind == "state":
            self.writer.append_states(wheel, t, a["position"], a["velocity"], a["acceleration"])
        else:
            self.writer.append_profiles(wheel, t, a["displacement"])

    def _offsets_of(self, n: int, period: float) -> np.ndarray:
        """Per-sample stamp offsets [ns] of a window of ``n`` samples: round(i * period)."""
        key = (n, period)
        offsets = self._offsets.get(key)
        if offsets is None:        # issue 12: the same offsets for every window of a stream
            offsets = self._offsets[key] = np.round(
                np.arange(n) * (period * 1e9)).astype(np.int64)
        return offsets

    def _stamps(self, buf: list) -> np.ndarray:
        """The per-sample stamps [ns] of the buffered windows ``buf`` (wheel, stamp [ns], n,
        period, arrays): each window's stamp + its offsets; issue 12: made here, at the flush,
        in one numpy operation when the windows have one length and period (the bytes of
        ``stamp + offsets`` per window, concatenated)."""
        _, stamp, n, period, _ = buf[0]
        if len(buf) == 1:
            return stamp + self._offsets_of(n, period)
        if all(b[2] == n and b[3] == period for b in buf):
            return (np.array([b[1] for b in buf], dtype=np.int64)[:, None]
                    + self._offsets_of(n, period)).reshape(-1)
        return np.concatenate([b[1] + self._offsets_of(b[2], b[3]) for b in buf])

    def _problem(self, text: str) -> None:
        self.problems.append(text)
        fast_log(self).warning(text)

    def close(self, reason: str | None = None) -> None:
        """Finalise the bag (idempotent); mark it partial when anything is missing."""
        if self.closed:
            return
        if self.polled and not self._polling:
            self._poll()       # what is queued first (its final windows may close the bag)
            if self.closed:
                return
        self.closed = True
        if self.poller is not None:
            self.poller.cancel()
        # the last progress report (ProgressReporter sends it from a timer) goes out now: the
        # recorder's process ends with its bag, and a replay paced by it waits for it
        self.progress.flush()
        unfinished = [t for t, s in self.streams.items() if not s["final"]]
        starts = [s["first"] for s in self.streams.values() if s["first"] is not None]
        for topic, s in self.streams.items():  # a stream that began late (consumer started late)
            if starts and s["first"] is not None and s["first"] > min(starts):
                self._problem(f"{topic}: starts at sample {s['first']}, the drive at {min(starts)}: "
                              f"samples {min(starts)}..{s['first'] - 1} missing")
            elif starts and s["first"] is None:
                self._problem(f"{topic}: no sample received")
        reasons = list(self.problems)
        if reason:
            reasons.insert(0, reason)
        if unfinished:
            reasons.append("streams without final window: " + ", ".join(unfinished))
        if self.writer is None:            # nothing arrived: nothing written
            reasons = reasons or ["no window received"]
        else:
            for topic, s in self.streams.items():
                try:
                    self._flush(s)
                except BagError as exc:     # what the writer refuses: the bag is partial
                    reasons.append(f"{topic}: {exc}")
            if reasons:
                self.writer.mark_partial("; ".join(reasons))
            self.writer.close()    # on failure the temporary stays (roadcalc repair)
            self.dest.commit()
        n = sum(s["samples"] for s in self.streams.values())
        summary = (f"wrote {self.output}: {n} samples in {len(self.streams)} streams"
                   + (f" (PARTIAL: {'; '.join(reasons)})" if reasons else "")
                   if self.writer is not None else
                   f"{self.output}: not written ({'; '.join(reasons)})")
        fast_log(self).info(summary)
        if not self.done.done():
            self.done.set_result((not reasons, summary))
