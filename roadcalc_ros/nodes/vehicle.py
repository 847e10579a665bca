"""vehicle_node: step 1 streaming — system A force-excited by the spindle loads (eq. 36).

Subscribes to the four ``spindle/<wheel>/wrench_window`` streams, joins them sample by sample
(whatever the window sizes), integrates system A window by window with the same
:class:`~roadcalc_ros.core.method.step1.Step1Stream` set-up as ``roadcalc invert``
(:func:`roadcalc_ros.core.method.twostep.make_step1_stream`) and publishes the spindle motion on
``spindle/<wheel>/state_window``. The stream lags two samples (RK4 midpoint interpolation);
the final window flushes them. Streaming equals the offline result to rounding.

Guidance (parameter ``guide``): the drive's ``/truth`` from ``reference_bag`` (as ``roadcalc
invert --guide truth``), or the live chassis sensors ``chassis/odom``, ``chassis/imu`` and
``spindle/joint_states`` (:class:`roadcalc_ros.core.method.guided.SensorStep1Stream`, equal to
``roadcalc invert`` guided by the same sensors for any window sizes; the driver's target speed
is the offline fit of ``reference_bag``'s sensors or the parameter ``target_speed``).  Sensor
messages may arrive before or after the wrench windows they belong to; the guidance waits for
them (after the final window at most ``sensor_timeout``): a window's spindle motion is computed
only once every sensor stream in use has a message stamped at or after its samples, so the
result does not depend on arrival order.  A stream whose first message is stamped more than
``SensorLimits.max_gap`` after the drive's first wrench sample (its first messages lost, e.g.
published before this node's subscription matched: ``replay_node`` waits for it,
``wait_for_sensor_subscribers``) is reported.  Issue 12: of the sensor streams only the one
whose message releases the rows after a window (:data:`EVENT_STREAMS`: ins the odometry, imu
the IMU, wheels none) wakes the node; the others are polled subscriptions (still this node's in
the ROS graph), taken with each wrench window, with that stream's messages, on the sensor
timers, and - when rows wait only for them - by a short one-shot poll (:data:`POLL_S`).

A gap in any wheel's stream is reported with its sample indices and not bridged: the drive so
far is flushed (not final) and integration starts again at the first sample after the gap (a new
initial state, from the reference if there is one). Duplicates are dropped and reported.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future

from roadcalc_ros import WHEELS
from roadcalc_ros.msg import SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import (
    PolledSubscriptions,
    fast_log,
    start_kernels,
    WINDOW_QOS,
    JoinedInputs,
    ProgressReporter,
    WindowEncoder,
    describe,
    reject_changes,
    timer_callback,
    window_msg,
)


#: queued wrench windows are taken in one callback (issue 12: one step-1 push and one state
#: window for all of them) until they hold this many samples per wheel: so the state windows
#: stay small messages (with 32 windows of 50 samples, 230 kB state windows, seven-process
#: bursts stalled 3 s at a time more often: Fast DDS resending at its heartbeat); at window
#: 1000 nothing more is taken
DRAIN_SAMPLES = 250

#: issue 12 (live): the sensor stream of each set-up whose message releases the guidance rows
#: that wait after a wrench window (the slowest one in use: a paced replay sends its next
#: message when due, after the window) - served by the executor, a callback per message; the
#: other sensor streams are polled subscriptions (nodes.common.PolledSubscriptions: a message
#: wakes nobody), taken where they are needed (a wrench window, the releasing stream's
#: callback, the sensor timers). ``None``: the set-up is chosen only at the drive's first
#: window (guide auto without reference_bag: from the topics that have publishers); sensors
#: not used (truth, unguided): none
EVENT_STREAMS = {"ins": ("odom",), "imu": ("imu",), "wheels": (), None: ("odom", "imu")}
#: issue 12 (live): when the guidance rows wait only for polled streams (their messages sent
#: with the one that released the rows, or with the window, and not yet arrived when it was
#: handled), they are taken again after these delays [s] (a one-shot timer, re-armed with the
#: next delay, the last repeated, while they still wait): the first retry catches a message
#: sent in the same instant, the growing ones bound the wake-ups of a stream that lags
POLL_S = (0.0005, 0.001, 0.002, 0.004)


class VehicleNode(PolledSubscriptions, Node):
    """Step 1 as a node (see module docstring)."""

    def __init__(self, *, node_name: str = "vehicle_node", **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p("vehicle", "ref", describe("vehicle model: a name from config/vehicles or a YAML path"))
        p("surrogate", "", describe("tire-surrogate YAML (only for the shared configuration; "
                                    "empty = the shipped config/surrogate.yaml)"))
        p("reference_bag", "", describe("bag with the drive's /truth chassis motion (drift "
                                        "guidance and initial state; empty = none: the car starts "
                                        "straight, spindle motion only approximate)"))
        p("target_speed", 0.0, describe("driver target speed; 0 = from the reference", unit="m/s", lo=0.0))
        p("report_progress", True, describe("publish progress on replay/progress (credit pacing)"))
        p("guide", "auto", describe(
            "what guides step 1: auto = with reference_bag its recorded sensors (ins > imu > "
            "wheels) or else its /truth, without reference_bag the live sensors that have "
            "publishers; ins / imu / wheels = the live sensors chassis/odom + chassis/imu, "
            "chassis/imu, spindle/joint_states (always with the wheel angles); truth = "
            "reference_bag's /truth"))
        p("sensor_timeout", 10.0, describe("after the final wrench window, wait this long at most "
                                           "for the sensor messages up to the drive's end (a "
                                           "reliable writer re-sends a lost message at its next "
                                           "heartbeat, ~3 s with Fast DDS)", unit="s", lo=0.0))
        self.add_on_set_parameters_callback(reject_changes(
            ["vehicle", "surrogate", "reference_bag", "target_speed", "guide"]))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        from roadcalc_ros.io.inputs import load_reference, load_two_step_config

        self.cfg = load_two_step_config(g("vehicle"), g("surrogate") or None,
                                        target_speed=g("target_speed") or None)
        self.reference = None
        self.setup = None          # sensor set-up guiding step 1 (None: truth or unguided)
        self.guide_mode = str(g("guide"))
        self.sensor_speed = g("target_speed") or None
        self.with_imu = True
        self.sensor_timeout = float(g("sensor_timeout"))
        self._resolve_guide(g("reference_bag"), load_reference)
        # sensor subscriptions first: when both are ready the executor takes them before the
        # wrench window that follows them
        from roadcalc_ros.nodes.sensors import LIVE_TOPICS, SENSOR_QOS, SensorInbox
        self.inbox = SensorInbox(self._problem)
        # raw (issue 12): the CDR bytes, read by SensorInbox.add_raw without rclpy's conversion
        # into Python messages (a 1 kHz joint-state stream: ~30 us per message saved); only the
        # stream that releases guidance rows is served by the executor, the others are polled
        # (EVENT_STREAMS: no wake-up per message)
        unknown = self.setup is None and self.reference is None and self.guide_mode == "auto" \
            and not g("reference_bag")
        self.event_streams = frozenset(EVENT_STREAMS[None] if unknown else
                                       EVENT_STREAMS.get(self.setup, ()))
        self._polled: dict = {}        # attr -> PolledSubscription
        self.sensor_subs = []          # the rclpy subscriptions (graph, announce_when_ready)
        for topic, (typ, attr) in LIVE_TOPICS.items():
            if attr in self.event_streams:
                sub = self.create_subscription(typ, topic, lambda m, a=attr: self._on_sensor(a, m),
                                               SENSOR_QOS, raw=True)
            else:
                self._polled[attr] = self.create_polled_subscription(typ, topic, SENSOR_QOS,
                                                                     raw=True)
                sub = self._polled[attr].sub
            self.sensor_subs.append(sub)
        self._sensor_sub = {attr: sub for (_, (_, attr)), sub in zip(LIVE_TOPICS.items(),
                                                                     self.sensor_subs)}
        self._final_wait = None
        self._release_timer = None     # step 1 over rows the sensors released (_on_sensor)
        self._poll_timer = None        # polled streams taken again (_arm_poll): the armed one
        self._poll_timers = [None] * len(POLL_S)
        self._poll_tries = 0
        self._started: set[str] = set()   # sensor streams whose first message was checked
        self.create_timer(0.02, timer_callback(self._flush_sensors))
        # raw (issue 12): the CDR bytes, read by window_msg without a Python message
        self.subs = [self.create_subscription(WrenchWindow, f"spindle/{w}/wrench_window",
                                              lambda m, w=w: self._on_window(w, m), WINDOW_QOS,
                                              raw=True)
                     for w in WHEELS]
        self.pubs = {w: self.create_publisher(SpindleStateWindow, f"spindle/{w}/state_window", WINDOW_QOS)
                     for w in WHEELS}
        self._enc = WindowEncoder(SpindleStateWindow)   # CDR bytes published (issue 12)
        self.progress = ProgressReporter(self, bool(g("report_progress")))
        # a callable: the inputs as they are at each check (a test replaces the sensor ones)
        self.progress.announce_when_ready(
            lambda: self.subs + ([self._sensor_sub[a] for a in self._uses()] if self.setup else []))
        self.problems: list[str] = []
        self.failure: str | None = None
        self._failing: str | None = None     # a failure not yet made known (_fail)
        # a drive whose step 1 diverged or could not start: its remaining windows are dropped
        # until its final window (the next drive starts afresh); restarting step 1 mid-drive
        # from a steady state would publish a made-up transient after the failure
        self._abandoned = False
        self.inputs = JoinedInputs({w: f"spindle/{w}/wrench_window" for w in WHEELS},
                                   {w: w for w in WHEELS}, report=self._problem,
                                   on_gap=self._on_gap, what="step 1")
        self.aligner = self.inputs.aligner
        self.stream = None
        self.drive_first = None    # drive index of the stream's sample 0
        self.t_first = None        # time of that sample
        self.dt = None
        self.samples_out = 0
        self.compute_time = 0.0
        self.compute_time_total = 0.0
        self.drives = 0
        self.done = None           # runs until shut down (one drive after another)
        self.get_logger().info(f"vehicle {self.cfg.vehicle_name or g('vehicle')}, reference "
                               f"{g('reference_bag') or 'none'}, guide {self.guide_mode}"
                               + (f" -> {self.setup} sensors" if self.setup else ""))
        start_kernels(self, ("system_a", "estimate"))   # issue 12: compiled step 1 and sensor guidance
        self._warm = self._start_warm_up()

    def _start_warm_up(self):
        """Issue 12: what the drive's first window needs and does not depend on it - the RK4
        stability limit of step 1 (``check_step1_rate``: a Jacobian, ~0.05 s) and the imports
        of the initial-state solve (scipy.optimize, ~0.2 s) - computed in a background thread
        while the node waits for its first window, not on the data path (it cost ~0.25 s of
        every burst drive's wall). The first window joins it (see :meth:`_process`)."""
        import threading

        vehicle = self.cfg.vehicle

        def run():
            try:
                from roadcalc_ros.core.method.rates import step1_min_rate
                step1_min_rate(vehicle)      # cached per parameter set; also imports scipy.optimize
            except Exception:                # the first window computes it again and reports
                pass
        t = threading.Thread(target=run, name="roadcalc-vehicle-warm-up", daemon=True)
        t.start()
        return t

    def _resolve_guide(self, ref_bag, load_reference) -> None:
        """Set-up from the ``guide`` parameter and ``reference_bag`` (see its description)."""
        from roadcalc_ros.io.guidance import GUIDES, SETUP_TOPICS, choose_setup, prepare_guidance
        mode = self.guide_mode
        if mode not in GUIDES:
            raise ValueError(f"vehicle_node: parameter 'guide' must be one of {', '.join(GUIDES)}, "
                             f"got {mode!r}")
        if ref_bag:
            from roadcalc_ros.io.bags import read_drive
            from roadcalc_ros.io.sensors import IMU_TOPIC
            from roadcalc_ros.io.truth import bag_topics
            topics = bag_topics(ref_bag)
            setup = choose_setup(mode, topics, ref_bag)
            if setup in SETUP_TOPICS:
                self.setup = setup
                self.with_imu = IMU_TOPIC in topics
                if self.sensor_speed is None:   # the driver's target speed: the offline fit
                    gd = prepare_guidance(ref_bag, read_drive(ref_bag), setup, self.cfg.vehicle,
                                          topics=topics)
                    self.sensor_speed = gd.target_speed
            elif setup == "truth":
                self.reference = load_reference(ref_bag)
        elif mode == "truth":
            raise ValueError("vehicle_node: guide 'truth' needs reference_bag (the drive's /truth)")
        elif mode in SETUP_TOPICS:
            self.setup = mode

    def _live_setup(self) -> str | None:
        """auto without reference_bag: the richest set-up whose live topics have publishers."""
        from roadcalc_ros.nodes.sensors import LIVE_TOPICS
        have = {a for topic, (_, a) in LIVE_TOPICS.items()
                if self.count_publishers(self.resolve_topic_name(topic)) > 0}
        self.with_imu = "imu" in have
        if "joints" not in have:
            return None
        return "ins" if "odom" in have else "imu" if "imu" in have else "wheels"

    def _on_sensor(self, attr: str, msg) -> None:
        # collected here: the estimator and step 1 run per wrench window and on a timer with
        # every message collected so far (one push per message costs about a millisecond each,
        # which a 1 kHz joint-state stream cannot afford) - and as soon as the executor has
        # served what is queued now when this message is the last one the next guidance row
        # waited for (issue 12, live: a 100 Hz INS stamp after a window's last samples arrives
        # after that window; waiting for the 20 ms timer or the next window cost up to a window
        # of latency; in a burst the next wrench window, queued behind its sensor messages, is
        # served first and its push covers those rows: no extra push or state window).
        # Issue 12: the executor serves only the releasing streams (EVENT_STREAMS); what the
        # polled ones hold now is taken with it (the IMU's message sent with the INS')
        self._drain_sensor(attr, [msg])
        if self.setup is not None:
            for a in self._uses():
                if a != attr and a in self._polled:
                    self._drain_sensor(a, [])
        if self._released():
            if self._release_timer is None:
                self._release_timer = self.create_timer(0.0, timer_callback(self._push_released))
            elif self._release_timer.is_canceled():
                self._release_timer.reset()
        else:
            self._arm_poll()

    def _released(self) -> bool:
        """Do the sensor messages in hand release guidance rows that wrench samples wait for?"""
        if self.setup is None or self.stream is None or self._final_wait is not None \
                or self._failing is not None:
            return False
        t = self.stream.waiting_for()
        return t is not None and all(self.inbox.last_t[a] >= t for a in self._uses())

    def _push_released(self) -> None:
        """(one-shot, see :meth:`_on_sensor`) step 1 over the rows the sensors released, with
        what the sensor subscriptions have queued now (the IMU's next stamp with the INS')."""
        if self._release_timer is not None:
            self._release_timer.cancel()
        if not self._released():
            return
        for a in self._uses():
            self._drain_sensor(a, [])
        self._push_sensors()
        self._arm_poll()

    def _waits_on_polled(self) -> bool:
        """Issue 12: do guidance rows wait only for polled sensor streams - the wrench samples
        of the next row are in, every stream the executor serves has reached its time, a polled
        one has not? Then nothing else would wake step 1 for them (:meth:`_arm_poll`)."""
        if self.setup is None or self.stream is None or self._final_wait is not None \
                or self._failing is not None or not self._polled:
            return False
        t = self.stream.waiting_for()
        if t is None or t > self.t_first + (self.stream.n_received - 1) * self.dt + 1e-9:
            return False                # (the start window: the next wrench windows come first)
        last = self.inbox.last_t
        wait = [a for a in self._uses() if last[a] < t]
        return bool(wait) and all(a in self._polled and self._sensor_sub[a] is self._polled[a].sub
                                  for a in wait)

    def _arm_poll(self) -> None:
        """Issue 12: if the guidance rows wait only for polled streams (:meth:`_waits_on_polled`:
        their messages sent with the one that released the rows, or with the wrench window, and
        not yet in when it was handled), take them again after POLL_S (one-shot, re-armed with
        the next delay while they still wait): step 1 releases every sample as soon as its
        inputs are in, as when every stream woke the node."""
        armed = self._poll_timer is not None and not self._poll_timer.is_canceled()
        if not self._waits_on_polled():
            self._poll_tries = 0
            if armed:                   # (what it waited for came otherwise: no wake-up)
                self._poll_timer.cancel()
            return
        if armed:
            return
        i = min(self._poll_tries, len(POLL_S) - 1)
        self._poll_tries += 1
        timer = self._poll_timers[i]    # one per delay, made once (re-armed by reset)
        if timer is None:
            timer = self._poll_timers[i] = self.create_timer(
                POLL_S[i], timer_callback(self._poll_released))
        else:
            timer.reset()
        self._poll_timer = timer

    def _poll_released(self) -> None:
        """(one-shot, :meth:`_arm_poll`) the polled streams taken; step 1 over what they release."""
        if self._poll_timer is not None:
            self._poll_timer.cancel()
        if not self._waits_on_polled():
            self._poll_tries = 0
            return
        for a in self._uses():
            if a in self._polled:
                self._drain_sensor(a, [])
        if self._released():
            self._push_sensors()
        self._arm_poll()

    def _drain_polled(self) -> None:
        """What every polled sensor subscription holds now into the inbox (also while no drive
        reads them: their readers' histories must not fill up, a reliable writer would block)."""
        for a in self._polled:
            self._drain_sensor(a, [])

    def _drain_sensor(self, attr: str, batch: list) -> None:
        """``batch`` and what else is queued on the attr's subscription now into the inbox: an
        executor hands over one message per subscription and wait cycle, far fewer than 1000
        joint states per second of drive; the CDR bytes of them all are read at once (issue
        12: SensorInbox.add_raw_batch). A polled subscription (issue 12) is read only here."""
        sub = self._sensor_sub[attr]
        typ, raw = sub.msg_type, sub.raw
        polled = self._polled.get(attr)
        if polled is not None and polled.sub is sub:
            got = polled.take_all()
            if got:
                batch.extend(got)
        else:
            try:
                handle = sub.handle
                with handle:
                    take = handle.take_message
                    append = batch.append
                    for _ in range(5000):
                        got = take(typ, raw)
                        if got is None:
                            break
                        append(got[0])
            except Exception:        # rclpy internals not as expected: one per callback then
                pass
        if not batch:
            return
        if raw and set(map(type, batch)) == {bytes}:      # (in C: no Python per message)
            self.inbox.add_raw_batch(attr, batch,
                                     lambda a, m: self.inbox.add(a, deserialize_message(m, typ)))
        else:
            for m in batch:
                self._add_sensor(attr, m, typ)

    def _add_sensor(self, attr: str, msg, typ) -> None:
        """A sensor message (or its CDR bytes, from a raw subscription) into the inbox."""
        if isinstance(msg, bytes):
            if self.inbox.add_raw(attr, msg):
                return
            msg = deserialize_message(msg, typ)      # a layout parse_raw does not know
        self.inbox.add(attr, msg)

    def _flush_sensors(self) -> None:
        """(every 20 ms) the polled streams taken; step 1 over every row their messages release."""
        self._drain_polled()
        self._push_sensors()
        self._arm_poll()

    def _push_sensors(self) -> None:
        """Step 1 over the sensor messages in the inbox (no new wrench samples)."""
        if self.setup is None or self.stream is None or self._final_wait is not None \
                or self._failing is not None or not any(self.inbox.rows.values()):
            return
        t_start = time.perf_counter()
        out = self.stream.push(np.empty((4, 0, 6)), **self._sensor_batch())
        self.compute_time += time.perf_counter() - t_start
        self._publish(out, final=False)

    def _make_sensor_stream(self, first):
        from roadcalc_ros.core.method.guided import SensorStep1Stream
        from roadcalc_ros.core.models.sensors import SensorMount
        from roadcalc_ros.core.models.vehicle import VehicleModel
        if self.sensor_speed is None:
            raise ValueError("the driver's target speed is unknown: set parameter target_speed "
                             "or give reference_bag (its sensors give the offline fit)")
        veh = self.cfg.vehicle
        model = VehicleModel({k: v for k, v in veh.items() if k not in ("imu", "odom")},
                             target_speed=0.0)
        return SensorStep1Stream(model, self.t_first, self.dt, self.setup, self.sensor_speed,
                                 mount=SensorMount.from_vehicle(veh), with_imu=self.with_imu)

    def _uses(self) -> tuple[str, ...]:
        """The sensor streams the set-up reads (SensorInbox attributes)."""
        return {"ins": ("odom", "imu", "joints") if self.with_imu else ("odom", "joints"),
                "imu": ("imu", "joints"), "wheels": ("joints",)}[self.setup]

    def _sensor_batch(self):
        od, im, js = self.inbox.take(imu_rpy=False)   # (the estimator reads no IMU attitude)
        self._check_start({"odom": od, "imu": im, "joints": js})
        return dict(odom=od if self.setup == "ins" else None,
                    imu=im if self.setup in ("ins", "imu") else None, joints=js)

    def _check_start(self, recs: dict) -> None:
        """A stream whose first message comes later than the drive's first wrench sample + the
        offline limit (``SensorLimits.max_gap``): its first messages were lost (published before
        this node's subscription matched) or the sensor started late - reported once per drive
        (the guidance holds its first value before it; ``invert`` refuses such a drive)."""
        if self._started.issuperset(self._uses()):
            return                         # (every stream checked: the drive's usual case)
        from roadcalc_ros.io.sensors import SensorLimits
        from roadcalc_ros.nodes.sensors import LIVE_TOPICS
        topic = {a: t for t, (_, a) in LIVE_TOPICS.items()}
        for a in self._uses():
            r = recs.get(a)
            if a in self._started or r is None or not r.t.size:
                continue
            self._started.add(a)
            late = float(r.t[0]) - self.t_first
            if late > SensorLimits.max_gap + 1e-9:
                self._problem(f"{topic[a]}: first message at t = {float(r.t[0]):.6f} s, "
                              f"{late:.6f} s after the drive's first wrench sample (limit "
                              f"{SensorLimits.max_gap:g} s): its earlier messages were lost "
                              f"(published before this subscription matched?) or the sensor "
                              f"started late; step 1 holds its first value before it")

    def _problem(self, text: str) -> None:
        self.problems.append(text)
        fast_log(self).warning(text)

    def _fail(self, text: str) -> None:
        """A drive that cannot go on (``failure``: ``roadcalc run`` ends at once).

        Issue 12: windows taken together (:meth:`_on_window`) may be ahead of what the other
        nodes of the process were handed of the same publications (a recorder: the loads up
        to the failure); the failure is made known once the executor has served what is
        queued now (a zero-period one-shot timer comes after it), and until then this node
        integrates nothing more (what arrives is kept)."""
        fast_log(self).error(text)
        self.problems.append(text)
        if self._failing is None:
            self._failing = text
            self._fail_timer = self.create_timer(0.0, timer_callback(self._announce_failure))

    def _announce_failure(self) -> None:
        if self._failing is None:
            return
        self._fail_timer.cancel()
        self.destroy_timer(self._fail_timer)
        self.failure, self._failing = self._failing, None
        if self.aligner.available():
            self._process()

    def _on_window(self, wheel: str, msg) -> None:
        # issue 12: the polled sensor streams' messages sent before it, in the inbox before it
        # is handled (as the executor served them first when each woke the node)
        self._drain_polled()
        got = self.inputs.receive(wheel, window_msg(msg, WrenchWindow)) is not None
        if self._failing is not None:     # (kept for after the failure is known, see _fail)
            return
        if self.stream is None:     # a drive starts with its first window alone, as ever
            if got:
                self._process()
            if self.stream is None:
                return
        # issue 12 (burst): the windows queued behind it on the four wheels' subscriptions are
        # taken now too, so that step 1 runs once over all of them (the aligner pops what the
        # four wheels have in common in one piece; step 1's and the guidance's results do not
        # depend on how the samples are cut) and publishes one state window per wheel instead
        # of one per input window; live (rate 1) nothing is queued and this changes nothing
        got = self._drain_windows() or got
        if not got:
            return
        if self.setup is not None:       # their sensor messages, published before them
            for attr in self._uses():
                self._drain_sensor(attr, [])
        self._process()
        for _ in range(100):   # windows of the next drive, released when this one ended
            if not self.aligner.available() or self._final_wait is not None:
                break
            self._process()
        self._arm_poll()

    def _drain_windows(self, limit: int = DRAIN_SAMPLES) -> bool:
        """Receive the wrench windows queued on the four subscriptions (per wheel until they
        hold ``limit`` samples) in the order of their first samples, as a replay publishes them (wheel after
        wheel, window after window: so that a gap in one wheel is found after the other
        wheels' windows before it, which are integrated first; a wheel's windows stay in
        their order, and a drive's windows come before the next drive's); True if any was
        accepted."""
        queued = []
        for i, (w, sub) in enumerate(zip(WHEELS, self.subs)):
            try:
                handle = sub.handle
                with handle:
                    take = handle.take_message
                    msgs = []
                    taken = 0
                    while taken < limit and len(msgs) < limit:
                        m = take(sub.msg_type, sub.raw)
                        if m is None:
                            break
                        msgs.append(window_msg(m[0], WrenchWindow))
                        taken += len(msgs[-1].wrench) // 6
            except Exception:        # rclpy internals not as expected: one per callback then
                msgs = []
            run, last = 0, None
            for j, m in enumerate(msgs):   # runs: a first sample below the last starts a drive
                if last is not None and m.first_sample < last:
                    run += 1
                last = m.first_sample
                queued.append((run, m.first_sample, i, j, w, m))
        queued.sort(key=lambda q: q[:4])
        got = False
        for *_, w, m in queued:
            got = (self.inputs.receive(w, m) is not None) or got
        return got

    def _on_gap(self) -> None:
        """A gap in a wheel's stream: the samples complete before it (windows taken together,
        see :meth:`_on_window`) are integrated, then the drive so far is flushed (not final)."""
        if self._final_wait is None:
            self._process()
        self._end_drive(final=False)

    def _process(self) -> None:
        while (item := self.aligner.pop()) is not None:
            if self._abandoned:
                continue
            first, data = item
            W = np.stack([data[w]["wrench"] for w in WHEELS])        # (4, m, 6)
            t_start = time.perf_counter()
            if self.stream is None:
                from roadcalc_ros.core.method.twostep import make_step1_stream

                self.dt = self.aligner.sample_period
                self.t_first = self.aligner.t0 - W.shape[1] * self.dt
                self.drive_first = first
                if self._warm is not None:   # the background warm-up (mostly done by now)
                    self._warm.join()
                    self._warm = None
                try:
                    from roadcalc_ros.core.method.rates import check_step1_rate

                    check_step1_rate(self.cfg.vehicle, 1.0 / self.dt, where="spindle/<w>/wrench_window")
                    if self.setup is None and self.guide_mode == "auto" and self.reference is None \
                            and not self.get_parameter("reference_bag").value:
                        self.setup = self._live_setup()
                    if self.setup is not None:
                        self.stream = self._make_sensor_stream(first)
                    else:
                        self.stream = make_step1_stream(self.cfg, self.t_first, self.dt, W[:, 0],
                                                        self.reference)
                except ValueError as exc:
                    self._fail(f"step 1 cannot start at sample {first}: {exc}; drive abandoned")
                    self._abandoned = True
                    continue
            if self.setup is not None:
                out = self.stream.push(W, **self._sensor_batch())
            else:
                out = self.stream.push(W)
            if not all(np.isfinite(a).all() for a in out[1:]):
                # from the first sample whose motion is not finite (windows taken together
                # are one push: their first sample may be well before it)
                bad = ~np.isfinite(np.stack(out[1:])).all(axis=(0, 1, 3))
                lo = max(first, self.drive_first + out[0] + int(np.flatnonzero(bad)[0]))
                self._fail(f"step 1 diverged in samples {lo}..{first + W.shape[1] - 1} "
                           f"(non-finite spindle motion); drive abandoned")
                self.stream = None
                self._abandoned = True
                continue
            self.compute_time += time.perf_counter() - t_start
            self._publish(out, final=False)
        if self.aligner.final and self._final_wait is None:
            self._abandoned = False             # its final window: the next drive starts afresh
            if self.setup is not None and self.stream is not None:
                # the sensor messages up to the drive's end may still be on their way
                self._final_wait = time.monotonic()
                self._final_timer = self.create_timer(0.01, timer_callback(self._check_final))
                self._check_final()
            else:
                self._end_drive(final=True)

    def _sensors_complete(self) -> bool:
        t_end = self.t_first + (self.stream.n_received - 1) * self.dt
        return all(self.inbox.last_t[a] >= t_end - 1e-9 for a in self._uses())

    def _check_final(self) -> None:
        if self._final_wait is None:
            return
        for a in self._uses():
            if a in self._polled:
                self._drain_sensor(a, [])
        if any(self.inbox.rows.values()):
            out = self.stream.push(np.empty((4, 0, 6)), **self._sensor_batch())
            self._publish(out, final=False)
        late = time.monotonic() - self._final_wait > self.sensor_timeout
        if self._sensors_complete() or late:
            if late and not self._sensors_complete():
                self._problem(f"sensor messages up to the drive's end missing "
                              f"{self.sensor_timeout} s after the final window (last stamps "
                              f"{self.inbox.last_t}); step 1 holds their last values")
            self._final_timer.cancel()
            self.destroy_timer(self._final_timer)
            self._final_wait = None
            self._end_drive(final=True)
            if self.aligner.available():   # the next drive's windows were held (JoinedInputs)
                self._process()

    def _publish(self, out, final: bool) -> None:
        k, pos, vel, acc = out
        n = pos.shape[1]
        if n == 0 and not final:
            return
        first = self.drive_first + k
        for j, w in enumerate(WHEELS):
            self.pubs[w].publish(self._enc.encode(
                wheel=w, first_sample=first, sample_period=self.dt,
                final=final, t0=self.t_first + k * self.dt,
                position=pos[j], velocity=vel[j], acceleration=acc[j]))
        self.samples_out += n
        self.progress.report(first + n)

    def _end_drive(self, final: bool) -> None:
        if self.stream is not None:
            t_start = time.perf_counter()
            try:
                out = self.stream.finish()
            except ValueError as exc:   # e.g. a sensor stream in use never delivered a message
                self._fail(f"step 1 cannot finish the drive from sample {self.drive_first}: {exc}")
                out = None
            self.compute_time += time.perf_counter() - t_start
            if out is not None:
                self._publish(out, final=final)
            self.drives += int(final and out is not None)
            sim = self.stream.n_received * self.dt
            fast_log(self).info(
                f"step 1 {'finished' if final else 'interrupted'}: {self.stream.n_received} samples "
                f"from sample {self.drive_first}, compute {self.compute_time:.3f} s "
                f"({self.compute_time / sim if sim else 0:.3f} x real time)")
        self.stream = None
        self.compute_time_total += self.compute_time
        self.compute_time = 0.0
        self.aligner.reset()
        self._started = set()
        if self.setup is not None:
            self.inbox.reset()
            if self.guide_mode == "auto" and not self.get_parameter("reference_bag").value:
                self.setup = None          # chosen again from the live topics of the next drive
