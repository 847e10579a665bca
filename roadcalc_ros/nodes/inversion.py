"""inversion_node: step 2 streaming for one wheel — the control-constraint DAE (eqs. 45-47).

Subscribes to ``spindle/<wheel>/wrench_window`` (v_REF) and ``spindle/<wheel>/state_window``
(q_R, v_R, q''_R from step 1), joins them sample by sample, solves the index-2 DAE of the tire
surrogate window by window with the streaming inverter that ``roadcalc invert`` uses (any
surrogate model, by the YAML's ``model:`` key:
:func:`roadcalc_ros.core.method.twostep.make_inverter`,
:class:`~roadcalc_ros.core.models.surrogates.base.Inverter`; fixed-step Radau IIA, state
carried between windows) and publishes the virtual road u_j on ``road/<wheel>/profile_window``. The inverter lags a few samples (interpolation look-ahead);
the final window flushes them, then the node idles, ready for the next drive.

Reported, never bridged: gaps and duplicates (with sample indices), malformed windows (wrong
length, NaN, wrong wheel: rejected with the reason, nothing downstream is touched). Statistics
(samples, windows, solve time per window, latency from a wrench window's arrival to the
publication of the profile that completes it: p50/p99, samples the surrogate cannot reproduce)
go to the log and to ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) at the end of every drive.

Per-sample latency (issue 12), p50/p99/max: ``own`` = publication of sample j's profile - arrival
of the wrench window holding j; ``ready`` = the same from the arrival of the window holding
j + look-ahead (step 1's 2 samples + the inverter's ``lag``), the last input j's profile needs,
i.e. what the nodes add beyond the buffering that the look-ahead implies (with windows of W
samples, the last look-ahead samples of each window wait for the next window: ``own`` >= W
sample periods for them); with ``latency_sensors`` (sensor guidance, live) ``ready`` counts
also the guidance's slower sensor messages, each from the arrival of the first one stamped at
or after sample j + look-ahead (the guidance interpolates between stamps: with a 100 Hz INS
and 1 kHz loads a sample's guidance needs the INS sample after it, up to 9 sample periods
later); ``steady_*`` = without the start-up (samples that arrived before the
drive's first profile publication: e.g. the 0.5 s start-state fit of sensor guidance). Each
node publishes every sample as soon as its inputs allow it (step 1: each wrench window;
the inverter: each joined wrench + state window).

Wake-ups (issue 12, ``poll_inputs``, default on): only a state window wakes the node (a
callback); the wrench windows and the ``latency_sensors`` messages are polled subscriptions
(:class:`~roadcalc_ros.nodes.common.PolledSubscriptions`: in the graph, served by no executor),
taken when a state window arrives - the vehicle computes it from the wrench window, which is
therefore queued already - with a short poll as the fallback while the wrench stream is behind
(states replayed from a bag), and a slow one that keeps their queues short between drives.
Their arrivals for the latencies above are their DDS reception stamps (rclpy's message info),
mapped onto time.monotonic(), not the times they were taken: the figures keep their meaning.
"""
from __future__ import annotations

import bisect
import heapq
import struct
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from roadcalc_ros import WHEELS
from roadcalc_ros.core.method.step1 import Step1Stream
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import (
    fast_log,
    start_kernels,
    WINDOW_QOS,
    JoinedInputs,
    PolledSubscriptions,
    ProgressReporter,
    WindowEncoder,
    describe,
    queued_taker,
    reject_changes,
    timer_callback,
    window_msg,
)


#: samples step 1 (RK4 with midpoint interpolation, vehicle_node) holds back: a profile sample j
#: needs the wrench up to j + STEP1_LAG + the inverter's lag
STEP1_LAG = Step1Stream.lag

#: at most this many queued windows per input stream are taken in one callback (issue 12, burst:
#: one inverter push and one profile window for all of them)
DRAIN_WINDOWS = 32


#: poll_inputs: while the wrench stream is behind the state stream after a state window (no
#: wrench window queued for its samples: states replayed from a bag arrive together with the
#: wrenches, in no guaranteed order across the topics), the wrench subscription is polled this
#: often [s] ...
WRENCH_POLL_S = 0.001
#: ... for at most this long without a new wrench window [s]; then (and always) every
#: IDLE_POLL_S: this poll also drains the latency_sensors' queues while no state window comes
#: (between drives), so that their DDS histories stay short
WRENCH_POLL_FOR_S = 1.0
IDLE_POLL_S = 0.5
#: a reception stamp further than this before its take is not believed (the system clock was
#: stepped back meanwhile): the take's time counts [s]
MAX_QUEUED_S = 60.0


def _arrival_clock():
    """``(offset, now)``: ``now`` = time.monotonic() [s], ``offset`` = time.time_ns() -
    time.monotonic_ns() [ns, integer: no rounding of the 1.8e18 ns stamps], read together, to
    map a message's DDS reception stamp onto the monotonic clock that the node's latencies
    use (:func:`_arrival`)."""
    a = time.monotonic_ns()
    w = time.time_ns()
    b = time.monotonic_ns()
    return w - (a + b) // 2, b * 1e-9


def _arrival(info, offset: float, now: float) -> float:
    """The arrival [s, time.monotonic()] of a message taken at ``now`` with rclpy's message
    ``info``: its ``received_timestamp`` (rmw_fastrtps: Fast DDS's SampleInfo
    reception_timestamp, set when the receive thread stored the sample in the reader's history,
    system clock [ns]) minus ``offset`` (:func:`_arrival_clock`, read at the take), i.e. when
    DDS delivered it, not when the node took it (a message that waited in the queue keeps its
    wait in the latency statistics). Error: the two clock readings of ``offset`` (< 1 us
    apart: half of that) plus any change of time.time() - time.monotonic() between the
    reception and the take. NTP's frequency slewing applies to both clocks alike, so only a
    step of the system clock changes it (settimeofday, a leap second): a stamp after the take
    or more than MAX_QUEUED_S before it is such a case, and the take's time counts. Without a
    stamp (no info: a message an executor handed over, or an RMW that leaves it 0) the take's
    time counts too."""
    if info is None:
        return now
    rx = info.get("received_timestamp") or 0
    if rx <= 0:
        return now
    t = (rx - offset) * 1e-9
    if t > now or t < now - MAX_QUEUED_S:
        return now
    return t


def _runs(ends: list, lo: int, hi: int) -> list:
    """For the samples j = lo..hi-1: the index of the first of the (sorted) window ``ends``
    that is > j, clamped to the last window (the drive's end), as runs [(index, count)]
    (what ``np.minimum(np.searchsorted(ends, j, 'right'), len(ends) - 1)`` gives per j)."""
    top = len(ends) - 1
    out = []
    j = lo
    while j < hi:
        i = bisect.bisect_right(ends, j)
        if i >= top:
            out.append((top, hi - j))
            break
        stop = min(hi, ends[i])
        out.append((i, stop - j))
        j = stop
    return out


def _p50_p99_max(a: np.ndarray) -> tuple[float, float, float]:
    """(np.median(a), np.percentile(a, 99), np.max(a)) bit for bit from one sort (issue 12:
    the three numpy calls per series, 16 per drive end, cost ~1 ms per wheel); NaN if empty."""
    n = a.size
    if not n:
        return (float("nan"),) * 3
    s = np.sort(a, kind="quicksort")
    m = n // 2
    med = s[m] if n % 2 else np.mean(s[m - 1:m + 1])    # as np.median (the mean of the two)
    if np.isnan(s[-1]):                  # numpy: NaN propagates (sorted last)
        return (float("nan"),) * 3
    # np.percentile's 'linear' method: virtual index (n - 1) q, numpy's lerp
    x = (n - 1) * 0.99
    lo = int(np.floor(x))
    hi = min(lo + 1, n - 1)
    t = x - lo
    a0, b0 = s[lo], s[hi]
    d = b0 - a0
    p99 = b0 - d * (1 - t) if t >= 0.5 else a0 + d * t
    return float(med), float(p99), float(s[-1])


class InversionNode(PolledSubscriptions, Node):
    """Step 2 of one wheel as a node (see module docstring)."""

    def __init__(self, *, node_name: str | None = None, wheel: str | None = None, **kwargs):
        super().__init__(node_name or (f"inversion_{wheel}" if wheel else "inversion_node"), **kwargs)
        p = self.declare_parameter
        p("wheel", wheel or "", describe("wheel of this node: fl, fr, rl or rr"))
        p("vehicle", "ref", describe("vehicle (name or YAML path) of the shared two-step configuration"))
        p("surrogate", "", describe("tire-surrogate YAML (DESIGN.md surrogate:); empty = the "
                                    "shipped config/surrogate.yaml"))
        p("report_progress", True, describe("publish progress on replay/progress (credit pacing)"))
        p("latency_sensors", "", describe(
            "live latency statistics only: comma-separated sensor topics that guide step 1 and "
            "are slower than the wrench (e.g. chassis/odom,chassis/imu); the 'ready' latency of "
            "a profile sample then counts from the later of its wrench window and, on each, the "
            "first message stamped at or after its look-ahead sample (the guidance interpolates "
            "to it); empty = the wrench windows only"))
        p("poll_inputs", True, describe(
            "issue 12: take the wrench windows and the latency_sensors messages when a state "
            "window arrives (their messages wake nobody; arrivals from their DDS reception "
            "stamps) instead of a callback per message; same profiles either way"))
        self.add_on_set_parameters_callback(reject_changes(["wheel", "vehicle", "surrogate",
                                                            "latency_sensors", "poll_inputs"]))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.wheel = g("wheel")
        if self.wheel not in WHEELS:
            raise ValueError(f"inversion_node: parameter 'wheel' must be one of {', '.join(WHEELS)}, "
                             f"got {self.wheel!r}")
        from roadcalc_ros.io.inputs import load_two_step_config

        self.cfg = load_two_step_config(g("vehicle"), g("surrogate") or None)
        w = self.wheel
        self.topics = {"wrench": f"spindle/{w}/wrench_window", "state": f"spindle/{w}/state_window"}
        # issue 12: polled inputs (see poll_inputs and _take_wrench); falls back to a callback
        # per message where rclpy's internals do not allow taking (PolledSubscription.can_take)
        self._poll = bool(g("poll_inputs"))
        self._wrench_poll = None          # the polled wrench subscription, if polled
        self._wq: deque = deque()         # wrench messages taken from it: (CDR bytes, arrival)
        self._sensor_polls: list = []     # (polled subscription, arrivals) of latency_sensors
        # raw (issue 12): the CDR bytes, read by window_msg without a Python message
        wsub, self._wrench_poll = self._subscribe(WrenchWindow, self.topics["wrench"], WINDOW_QOS,
                                                  lambda m: self._on_window("wrench", m))
        self.subs = subs = [wsub, self.create_subscription(
            SpindleStateWindow, self.topics["state"], lambda m: self._on_window("state", m),
            WINDOW_QOS, raw=True)]
        # issue 12: arrival of the guidance's slower sensor messages, for 'ready' (see
        # latency_sensors): topic -> ([stamp], [arrival]) of those a later sample may need
        self._sensor_arrivals: dict[str, tuple[list, list]] = {}
        for topic in [t.strip() for t in str(g("latency_sensors")).split(",") if t.strip()]:
            from roadcalc_ros.nodes.sensors import LIVE_TOPICS, SENSOR_QOS
            if topic not in LIVE_TOPICS:
                raise ValueError(f"inversion_node: parameter 'latency_sensors': {topic!r} is not "
                                 f"one of {', '.join(LIVE_TOPICS)}")
            self._sensor_arrivals[topic] = arrivals = ([], [])
            _, polled = self._subscribe(LIVE_TOPICS[topic][0], topic, SENSOR_QOS,
                                        lambda m, a=arrivals: self._on_sensor(a, m))
            if polled is not None:
                self._sensor_polls.append((polled, arrivals))
        # issue 12, polled: the wrench stream behind the state stream (no wrench window queued
        # for a state window's samples, e.g. states replayed from a bag): a short poll
        # (_on_wrench_poll); and a slow one that drains the sensors' queues while no state
        # window comes (between drives) and takes over a wrench poll that found nothing
        self._wrench_timer = None
        self._wrench_poll_since = 0.0
        self._idle_timer = None
        if self._wrench_poll is not None or self._sensor_polls:
            self._wrench_timer = self.create_timer(WRENCH_POLL_S, timer_callback(self._on_wrench_poll))
            self._wrench_timer.cancel()       # armed when needed (_arm_wrench_poll)
            self._idle_timer = self.create_timer(IDLE_POLL_S, timer_callback(self._on_idle_poll))
        self.pub = self.create_publisher(RoadProfileWindow, f"road/{w}/profile_window", WINDOW_QOS)
        self._enc = WindowEncoder(RoadProfileWindow)   # CDR bytes published (issue 12)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.progress = ProgressReporter(self, bool(g("report_progress")))
        self.progress.announce_when_ready(subs)
        self.problems: list[str] = []
        self.failure: str | None = None    # a drive that could not go on (roadcalc run ends)
        self.inputs = JoinedInputs(self.topics, {k: w for k in self.topics}, report=self._problem,
                                   on_gap=self._on_gap, what="the inversion")
        self.aligner = self.inputs.aligner
        self.done = None
        self._warm = None             # background preparation (prepare)
        self.solve_time_total = 0.0   # inverter time of all drives [s] (benchmarks)
        # issue 12: (drive, end sample, arrival) of wrench windows that JoinedInputs holds for a
        # later part (after a gap) or drive: their latency counts in that part (_new_drive)
        self._held_arrivals: list[tuple[int, int, float]] = []
        self._wa_end: list[int] = []
        self._wa_t: list[float] = []
        self.arrivals: deque[tuple[int, float]] = deque()
        self._pub_end = None
        self._new_drive()
        start_kernels(self, ("sample_map",))  # issue 12: compiled inversion, loaded in the background

    def prepare(self, sample_period: float):
        """Issue 12: build the inverter's precomputed sample map for drives of
        ``sample_period`` (cached, shared by the wheels; ~10-30 ms) in a background thread
        while the node waits for its first window (``roadcalc run`` knows the drive's period
        before the start), instead of at the first window; that window joins it."""
        import threading

        cfg, wheel = self.cfg, self.wheel

        def run():
            try:
                from roadcalc_ros.core.method.twostep import make_inverter
                make_inverter(cfg, wheel, float(sample_period))
            except Exception:        # the first window makes it again and reports
                pass
        self._warm = threading.Thread(target=run, name="roadcalc-inversion-warm-up", daemon=True)
        self._warm.start()
        return self._warm

    def _new_drive(self, gap: bool = False) -> None:
        """A fresh drive (or, ``gap``, the part after a gap: the wrench windows received for
        it before the drive so far ended keep their arrivals, issue 12)."""
        # (end sample, arrival) of the wrench windows the next part may need: after a gap those
        # with samples the ended part did not publish (e.g. a window across the gap: carried
        # over); the earlier ones are dropped at the part's first push (_process)
        keep = [(e, t) for e, t in zip(self._wa_end, self._wa_t)
                if self._pub_end is None or e > self._pub_end] if gap else []
        keep_arr = [(e, t) for e, t in self.arrivals
                    if self._pub_end is None or e > self._pub_end] if gap else []
        self.inverter = None
        self.drive_first = None
        self.dt = None
        self.t_first = None
        self._pub_end = None              # end of the last profile sample published
        self.arrivals: deque[tuple[int, float]] = deque(keep_arr)   # (end sample, wall time) of wrench windows
        self.latencies: list[float] = []
        # issue 12: per-sample latencies (see _publish and statistics)
        self._wa_end: list[int] = [e for e, _ in keep]   # ends of the wrench windows that may still be needed
        self._wa_t: list[float] = [t for _, t in keep]   # their arrival times
        self.t_first_pub = None           # the drive's first profile publication
        self.lat_own: list[tuple[float, int]] = []      # (latency [s], samples) runs
        self.lat_ready: list[tuple[float, int]] = []
        self.lat_startup: list[tuple[bool, int]] = []
        self.solve_times: list[float] = []
        self.samples_out = 0
        self.windows_out = 0
        self.unmatched = 0          # samples the surrogate cannot reproduce (lift-off)
        self.aligner.reset()        # (JoinedInputs releases held windows: its drive number)
        if self._held_arrivals:     # the held windows of this part or drive count in it
            gen = self.inputs.gen
            now = [(e, t) for g, e, t in self._held_arrivals if g <= gen]
            self._held_arrivals = [x for x in self._held_arrivals if x[0] > gen]
            for e, t in now:
                self._record_arrival(e, t)

    def _problem(self, text: str) -> None:
        self.problems.append(text)
        fast_log(self).warning(text)

    def _subscribe(self, cls, topic: str, qos, callback):
        """``(subscription, polled)``: with poll_inputs a polled subscription (raw: CDR
        bytes) and its rclpy subscription, else (or where rclpy's internals do not allow
        taking) an ordinary one with ``callback`` per message and None."""
        if self._poll:
            polled = self.create_polled_subscription(cls, topic, qos, raw=True)
            if polled.can_take:
                return polled.sub, polled
            self.destroy_subscription(polled.sub)     # (would be served, into a list)
        return self.create_subscription(cls, topic, callback, qos, raw=True), None

    def _on_window(self, kind: str, msg) -> None:
        now = time.monotonic()
        msg = window_msg(msg, WrenchWindow if kind == "wrench" else SpindleStateWindow)
        if self._sensor_polls:      # (the publication that this window may bring needs them)
            self._drain_sensors()
        # issue 12 (burst): the windows queued behind it on both subscriptions are taken now
        # too, so that the inverter pushes once over all their common samples and one (longer)
        # profile window is published (the inverter's output does not depend on how the samples
        # are cut; windows are matched by first_sample); live (rate 1) nothing is queued and
        # this changes nothing. poll_inputs: the wrench windows are taken here (and by the
        # polls) only: the vehicle computes each state window from them, so those its samples
        # need were published before it and are almost always queued
        taken = self._take_queued(stop=kind if msg.final else None)
        if taken is None:           # nothing queued (live): this window alone
            if self._receive(kind, msg, now) is not None:
                self._process()
        else:
            taken[kind].insert(0, (msg, now))
            self._receive_taken(taken)
        if self._wrench_poll is not None:
            self._arm_wrench_poll()

    def _receive_taken(self, taken: dict) -> None:
        got = False
        # both streams in the order of their samples (each stream's own order kept), as window
        # by window: a gap in one stream ends the drive after the other stream's samples
        # before it were joined
        for name, m, t in heapq.merge(*([(n, m, t) for m, t in taken[n]] for n in self.topics),
                                      key=lambda x: x[1].first_sample):
            got = (self._receive(name, m, t) is not None) or got
        if got:
            self._process()

    def _take_wrench(self) -> None:
        """poll_inputs: move the wrench messages queued on the polled subscription to
        :attr:`_wq`, each with its arrival = its DDS reception (:func:`_arrival`): the 'own'
        and 'ready' latencies count from there, not from the take (else a window that waited
        for the state window would count as arrived when it was taken and the statistics would
        improve by construction; test_inversion_polled)."""
        pairs = self._wrench_poll.take_all(info=True)
        if pairs:
            off, now = _arrival_clock()
            self._wq.extend((m, _arrival(i, off, now)) for m, i in pairs)

    def _queued_wrench(self) -> list:
        """poll_inputs: the wrench windows queued now, ``(message, arrival)`` in order, up to
        and with the first final window (the next drive's wait in :attr:`_wq`, see
        :meth:`_take_queued`). All of them, not DRAIN_WINDOWS: no callback of their own
        comes for those left."""
        self._take_wrench()
        wq = self._wq
        out = []
        while wq:
            m, t = wq.popleft()
            msg = window_msg(m, WrenchWindow)      # bad bytes raise here as in the callback
            out.append((msg, t))
            if msg.final:
                break
        return out

    def _drain_sensors(self) -> None:
        """poll_inputs: the latency_sensors messages queued now, each noted (:meth:`_on_sensor`)
        with its arrival = its DDS reception (:func:`_arrival`), not the time it was taken."""
        for polled, arrivals in self._sensor_polls:
            pairs = polled.take_all(info=True)
            if pairs:
                off, now = _arrival_clock()
                for m, info in pairs:
                    self._on_sensor(arrivals, m, _arrival(info, off, now))

    def _wrench_behind(self) -> bool:
        """State samples wait for wrench samples that have not come: the state stream has
        samples beyond the joined ones, or waits after a gap, or holds the next drive's
        windows while this drive's wrench has not ended (with the vehicle node the state
        stream is always behind: step 1 lags)."""
        inp = self.inputs
        return bool(self.aligner._buf["state"] or inp.waiting["state"] or inp.held["state"])

    def _arm_wrench_poll(self) -> None:
        """poll_inputs, after a state window: the fallback when its wrench window was not
        queued (states replayed from a bag: no order across topics) - poll the wrench
        subscription every WRENCH_POLL_S while the wrench stream is behind."""
        timer = self._wrench_timer
        if self._wrench_behind():
            if timer.is_canceled():
                self._wrench_poll_since = time.monotonic()
                timer.reset()
        elif not timer.is_canceled():
            timer.cancel()

    def _poll_inputs(self) -> bool:
        """Take and handle what is queued on every input (a timer's poll); True if a wrench
        window came."""
        if self._sensor_polls:
            self._drain_sensors()
        taken = self._take_queued()
        if taken is None:
            return False
        self._receive_taken(taken)
        return bool(taken["wrench"])

    def _on_wrench_poll(self) -> None:
        got = self._poll_inputs()
        if not self._wrench_behind():
            self._wrench_timer.cancel()
        elif got:
            self._wrench_poll_since = time.monotonic()
        elif time.monotonic() - self._wrench_poll_since > WRENCH_POLL_FOR_S:
            self._wrench_timer.cancel()           # the idle poll takes over

    def _on_idle_poll(self) -> None:
        """Every IDLE_POLL_S: the polled queues drained (sensors noted, wrench windows kept in
        :attr:`_wq` with their arrivals), so that no DDS history grows while no state window
        comes; the wrench stream behind: handled as by the short poll."""
        if self._wrench_poll is not None and self._wrench_behind():
            self._poll_inputs()
            return
        if self._sensor_polls:
            self._drain_sensors()
        if self._wrench_poll is not None:
            self._take_wrench()

    @staticmethod
    def _on_sensor(arrivals: tuple, msg, arrival: float | None = None) -> None:
        """A guidance sensor message (CDR bytes): its header stamp (as SensorInbox reads it)
        and its ``arrival`` (default now), for the 'ready' latency (latency_sensors)."""
        now = time.monotonic() if arrival is None else arrival
        try:
            sec, nsec = struct.unpack_from("<iI", msg, 4)
        except (struct.error, TypeError):
            return
        t = sec + nsec * 1e-9
        st, ar = arrivals
        if st and t < st[-1] - 1.0:      # stamps went back: the next drive's
            del st[:], ar[:]
        if not st or t > st[-1]:
            st.append(t)
            ar.append(now)

    def _receive(self, kind: str, msg, now: float):
        """Receive one window message (arrived at ``now``, monotonic); the accepted window."""
        inp = self.inputs
        win = inp.receive(kind, msg)
        if win is not None and kind == "wrench":
            gen = inp.rx_gen[kind]
            wait = inp.waiting[kind]
            if gen > inp.gen or (wait and wait[-1] is win):
                # held by JoinedInputs for the next drive, or after a gap until the other stream
                # caught up: its samples belong to the next part (issue 12: their arrivals were
                # recorded under the part that ends and cleared with it)
                self._held_arrivals.append((gen, win.end, now))
            else:
                self._record_arrival(win.end, now)
        return win

    def _record_arrival(self, end: int, now: float) -> None:
        self.arrivals.append((end, now))
        self._wa_end.append(end)
        self._wa_t.append(now)

    def _takers(self) -> list:
        """(kind, message class, take) of the two subscriptions (:func:`queued_taker`, made
        once, issue 12); [] when rclpy's internals are not as expected (one window per
        callback then)."""
        out = []
        for kind, sub in zip(("wrench", "state"), self.subs):
            if kind == "wrench" and self._wrench_poll is not None:
                continue               # (polled: _queued_wrench)
            take = queued_taker(sub)
            if take is None:
                return []
            out.append((kind, WrenchWindow if kind == "wrench" else SpindleStateWindow, take))
        return out

    _taker_list = None

    def _take_queued(self, limit: int = DRAIN_WINDOWS, stop=None) -> dict | None:
        """The window messages queued now on the wrench and state subscriptions, each with the
        time it was taken (monotonic; its arrival for the latency statistics; a polled wrench
        window's: its DDS reception, :meth:`_take_wrench`), at most ``limit`` per stream (a
        polled wrench: all); a stream's final window ends its part (the next drive's windows
        wait for the next callback; ``stop`` names a stream whose final window the callback
        got). None when nothing was queued."""
        takers = self._taker_list
        if takers is None:
            takers = self._taker_list = self._takers()
        out = None
        if self._wrench_poll is not None and stop != "wrench":
            got = self._queued_wrench()
            if got:
                out = {n: [] for n in self.topics}
                out["wrench"] = got
        for kind, cls, take in takers:
            if kind == stop:
                continue
            for _ in range(limit):
                m = take()
                if m is None:
                    break
                msg = window_msg(m[0], cls)      # bad bytes raise here as in the callback
                if out is None:
                    out = {n: [] for n in self.topics}
                out[kind].append((msg, time.monotonic()))
                if msg.final:
                    break
        return out

    def _on_gap(self) -> None:
        """A gap in a stream: the samples complete before it (windows taken together, see
        :meth:`_on_window`) are inverted first, then the drive so far is flushed (not final) —
        what window-by-window processing does."""
        self._process()
        self._end_drive(final=False, gap=True)

    def _process(self) -> None:
        while (item := self.aligner.pop()) is not None:
            first, data = item
            st, wr = data["state"], data["wrench"]
            t0 = time.perf_counter()
            if self.inverter is None:
                from roadcalc_ros.core.method.twostep import make_inverter

                if self._warm is not None:     # the background preparation (done by now)
                    self._warm.join()
                    self._warm = None
                self.dt = self.aligner.sample_period
                self.t_first = self.aligner.t0 - wr["wrench"].shape[0] * self.dt
                self.drive_first = first
                # windows kept across a gap that hold no sample of this part (issue 12)
                drop = bisect.bisect_right(self._wa_end, first)
                if drop:
                    del self._wa_end[:drop], self._wa_t[:drop]
                while self.arrivals and self.arrivals[0][0] <= first:
                    self.arrivals.popleft()
                self.inverter = make_inverter(self.cfg, self.wheel, self.dt)
            try:
                out = self.inverter.push(st["position"], st["velocity"], st["acceleration"], wr["wrench"])
            except ValueError as exc:
                self.failure = (f"inversion failed at samples {first}..{first + wr['wrench'].shape[0] - 1}: "
                                f"{exc}")
                self._problem(f"{self.failure}; restarting")
                self._new_drive()
                return
            dt_solve = time.perf_counter() - t0
            self.solve_times.append(dt_solve)
            self.solve_time_total += dt_solve
            self._publish(out, final=False)
        if self.aligner.final:
            self._end_drive(final=True)
            if self.aligner.available():   # the next drive's windows were held (JoinedInputs)
                self._process()

    def _publish(self, out, final: bool) -> None:
        k, u = out
        n = u.shape[0]
        if n == 0 and not final:
            return
        first = self.drive_first + k
        self._pub_end = first + n
        self.pub.publish(self._enc.encode(wheel=self.wheel, first_sample=first,
                                          sample_period=self.dt, final=final,
                                          t0=self.t_first + k * self.dt, displacement=u))
        now = time.monotonic()
        end = first + n
        while self.arrivals and self.arrivals[0][0] <= end:   # wrench windows now complete
            self.latencies.append(now - self.arrivals.popleft()[1])
        if n and self._wa_end:
            # issue 12, per sample j: publication - arrival of the wrench window that holds j
            # (its own) and of the one that holds j + look-ahead, the last input its profile
            # needs (clamped to the last window received: the drive's end)
            if self.t_first_pub is None:
                self.t_first_pub = now
            # only the windows that these samples can need (the front is dropped below): a
            # backlog of received windows (the inverter behind) must not make every
            # publication convert and search the whole list (issue 12: O(backlog) each)
            # issue 12: as runs of equal values ((value, count): the samples of one window
            # share their window), in Python floats; statistics() expands them
            look = self.inverter.lag + STEP1_LAG
            t = self._wa_t
            own = _runs(self._wa_end, first, end)
            self.lat_own += [(now - t[i], c) for i, c in own]
            ready = [(now - t[i], c) for i, c in _runs(self._wa_end, first + look, end + look)]
            if self._sensor_arrivals:
                ready = [self._ready_with_sensors(ready, first + look, end + look, now)]
            self.lat_ready += ready
            self.lat_startup += [(t[i] <= self.t_first_pub, c) for i, c in own]
            drop = own[0][0]               # earlier windows are needed by no later sample
            if drop:
                del self._wa_end[:drop], self._wa_t[:drop]
        self.samples_out += n
        self.windows_out += 1
        self.progress.report(end)

    def _ready_with_sensors(self, runs: list, lo: int, hi: int, now: float) -> np.ndarray:
        """The 'ready' latencies of the look-ahead samples lo..hi-1 (``runs`` of the wrench
        windows' part) counting also, on each latency_sensors topic, the arrival of the first
        message stamped at or after the sample's time (1 ns slack: the guidance's own test is
        exact); a sample with none yet (the drive's end: step 1 holds the last values) counts
        its wrench only. One numpy pass per publication."""
        v, c = zip(*runs)
        last = now - np.repeat(np.asarray(v), np.asarray(c, dtype=np.int64))
        tm = self.t_first + (np.arange(lo, hi) - self.drive_first) * self.dt
        for st, ar in self._sensor_arrivals.values():
            if not st:
                continue
            i = np.searchsorted(np.asarray(st), tm - 1e-9, side="left")
            ok = i < len(st)
            if ok.any():
                last[ok] = np.maximum(last[ok], np.asarray(ar)[i[ok]])
            # messages stamped before this publication's last sample time are needed by no
            # later sample (keep the one at or after it)
            drop = int(np.searchsorted(np.asarray(st), tm[-1] - 1e-9, side="left"))
            if drop:
                del st[:drop], ar[:drop]
        return now - last

    def _end_drive(self, final: bool, gap: bool = False) -> None:
        if self.inverter is not None:
            try:
                out = self.inverter.finish()
            except ValueError as exc:
                self._problem(f"inversion could not flush the drive: {exc}")
                out = (0, np.empty((0, 6)))
            self._publish(out, final=final)
            self.unmatched = int(np.count_nonzero(self.inverter.unmatched()))
            self._report(final)
        self._new_drive(gap=gap)

    def statistics(self) -> dict[str, float]:
        lat = np.asarray(self.latencies) * 1e3
        st = np.asarray(self.solve_times) * 1e3
        def cat(runs, per_sample=False):
            if not runs:
                return np.empty(0)
            if per_sample:              # latency_sensors: arrays per sample among the runs
                return np.concatenate([r if isinstance(r, np.ndarray) else
                                       np.full(r[1], float(r[0])) for r in runs])
            v, c = zip(*runs)
            return np.repeat(np.asarray(v), np.asarray(c, dtype=np.int64))
        own = cat(self.lat_own) * 1e3
        ready = cat(self.lat_ready, per_sample=bool(self._sensor_arrivals)) * 1e3
        steady = ~cat(self.lat_startup).astype(bool)
        # (one call: the same numbers as one per percentile)
        lp = np.percentile(lat, [50, 99]) if lat.size else (float("nan"),) * 2

        def stats(prefix, a):
            return dict(zip((f"{prefix}_{k}_ms" for k in ("p50", "p99", "max")), _p50_p99_max(a)))
        return {
            "samples": float(self.samples_out), "windows": float(self.windows_out),
            "latency_p50_ms": float(lp[0]), "latency_p99_ms": float(lp[1]),
            "solve_ms_per_window": float(st.mean()) if st.size else float("nan"),
            **stats("sample_latency", own), **stats("ready_latency", ready),
            **stats("steady_sample_latency", own[steady]),
            **stats("steady_ready_latency", ready[steady]),
            "startup_samples": float(own.size - int(np.count_nonzero(steady))),
            "look_ahead_samples": float(STEP1_LAG + (self.inverter.lag if self.inverter else 0)),
            "problems": float(len(self.problems)),
            "unmatched_samples": float(self.unmatched),
        }

    def _report(self, final: bool) -> None:
        s = self.statistics()
        self.last_statistics = s
        fast_log(self).info(
            f"inversion {self.wheel} {'finished' if final else 'interrupted'}: {int(s['samples'])} "
            f"samples in {int(s['windows'])} windows, solve {s['solve_ms_per_window']:.3f} ms/window, "
            f"latency p50 {s['latency_p50_ms']:.1f} ms p99 {s['latency_p99_ms']:.1f} ms; per sample "
            f"p50 {s['sample_latency_p50_ms']:.2f} p99 {s['sample_latency_p99_ms']:.2f} "
            f"max {s['sample_latency_max_ms']:.2f} ms; per-sample latency p50/p99/max [ms] "
            f"(look-ahead {int(s['look_ahead_samples'])} samples, start-up "
            f"{int(s['startup_samples'])} samples): "
            + " ".join(f"{k}={'/'.join(format(s[f'{p}_{q}_ms'], '.2f') for q in ('p50', 'p99', 'max'))}"
                       for k, p in (("own", "sample_latency"), ("ready", "ready_latency"),
                                    ("steady_own", "steady_sample_latency"),
                                    ("steady_ready", "steady_ready_latency")))
            + (f", {self.unmatched} samples the {self.cfg.surrogate_model.name} surrogate cannot "
               f"reproduce (lift-off)" if self.unmatched else ""))
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [DiagnosticStatus(
            level=DiagnosticStatus.OK if not self.problems else DiagnosticStatus.WARN,
            name=self.get_fully_qualified_name(), hardware_id=f"{self.wheel}_spindle",
            message="drive finished" if final else "drive interrupted",
            values=[KeyValue(key=k, value=f"{v:g}") for k, v in s.items()])]
        self.diag_pub.publish(arr)
