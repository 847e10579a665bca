"""replay_node: publishes a recorded drive as WrenchWindow streams (DESIGN.md, Live topics).

With ``sensors`` (default) the drive's recorded sensors go out too, on ``chassis/odom``,
``chassis/imu`` and ``spindle/joint_states`` at their own stamps: before each wrench window
every sensor message up to the window's last sample (the rest with the final window), and
paced (``rate`` > 0) between windows the first message after the last window's last sample of
each stream once it is due: the guidance of that window's last samples interpolates to it (the
100 Hz INS and 200 Hz IMU; and the 1 kHz joint states' message after the last sample, which the
row there needs when its time lies a rounding beyond the joint state stamped at it).
With ``wait_for_subscribers`` it also waits until every sensor topic has a subscriber
(``wait_for_sensor_subscribers``): the sensor and wrench subscriptions of a vehicle node match
independently, and a VOLATILE message published before its reader matched is never delivered.

One ``WrenchWindow`` per wheel and window on ``spindle/<wheel>/wrench_window``, every sample of
the chosen span exactly once and in order, ``first_sample`` = index in the drive, ``final`` on
the last window. ``rate`` > 0 paces windows against the wall clock (a window is published once
its last sample is due; the timer wakes when the next publication is due, not at a fixed rate);
``rate`` = 0 is burst mode. The publishers are RELIABLE + KEEP_ALL,
so a RELIABLE + KEEP_ALL subscriber, however slow, queues everything and loses nothing. Two
kinds of back-pressure bound what is in flight:

- credit (``pace`` > 0): the suite's consumers report their progress on ``replay/progress``
  (see :class:`roadcalc_ros.nodes.common.ProgressReporter`); the replay stays at most
  ``max_ahead`` samples ahead of the slowest of ``pace`` consumers (a window is published when
  its first sample is within ``max_ahead`` of it: at most ``max_ahead`` + window in flight);
- acknowledgement: every ``ack_every`` windows, and after the final one, it waits until every
  subscriber has acknowledged all samples (coarse: Fast DDS acknowledges on its heartbeat).
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from diagnostic_msgs.msg import KeyValue
from rosgraph_msgs.msg import Clock

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.stream import split_windows
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import (
    fast_log,
    PROGRESS_QOS,
    PROGRESS_TOPIC,
    WINDOW_QOS,
    WindowEncoder,
    describe,
    reject_changes,
    sec_to_stamp,
    timer_callback,
)


#: how often the replay looks for its subscribers before the start [s]
START_POLL_S = 0.01
#: burst mode: windows are published per timer tick until they hold this many samples (per
#: wheel; at least one window): the vehicle node takes up to as many queued (DRAIN_SAMPLES)
BURST_TICK_SAMPLES = 250
#: paced: the one-shot data timer wakes this long before a due time further ahead than twice
#: this, then once more at it [s] (issue 12: on this machine, a VM, a wake-up after a sleep of a
#: window came ~0.2 ms later than one after a 1 ms sleep, the 1 kHz timer's: 0.37-0.48 against
#: 0.19-0.22 ms median; a last sleep of 1-2 ms: 0.24-0.28 ms)
PACED_EARLY_S = 0.001


class ReplayError(ValueError):
    """Bad replay parameters (named) for the chosen bag."""


def select_span(n: int, dt: float, start_offset: float, duration: float, where: str) -> tuple[int, int]:
    """Sample range [i0, i1) for ``start_offset`` and ``duration`` [s] (0 = to the end)."""
    if start_offset < 0 or not math.isfinite(start_offset):
        raise ReplayError(f"{where}: start_offset must be >= 0 s, got {start_offset}")
    if duration < 0 or not math.isfinite(duration):
        raise ReplayError(f"{where}: duration must be >= 0 s (0 = to the end), got {duration}")
    i0 = int(math.ceil(start_offset / dt - 1e-6))
    if i0 >= n:
        raise ReplayError(f"{where}: start_offset {start_offset} s is past the end of the drive "
                          f"({n} samples, {n * dt:.6g} s)")
    i1 = n if duration == 0 else min(n, i0 + int(math.floor(duration / dt + 1e-6)))
    if i1 <= i0:
        raise ReplayError(f"{where}: duration {duration} s selects no sample (period {dt} s)")
    return i0, i1


class ReplayNode(Node):
    """Publishes a recorded drive window by window (see module docstring)."""

    def __init__(self, *, node_name: str = "replay_node", **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p("bag", "", describe("recorded drive: rosbag2 directory (metadata.yaml + MCAP)"))
        p("window", 50, describe("samples per published window", unit="samples", lo=1, integer=True))
        p("rate", 1.0, describe("replay speed: 1.0 real time, 2.0 twice as fast, 0 = burst "
                                "(as fast as the subscribers acknowledge)", lo=0.0))
        p("start_offset", 0.0, describe("skip this much of the drive's start", unit="s", lo=0.0))
        p("duration", 0.0, describe("replay this much of the drive; 0 = to the end", unit="s", lo=0.0))
        p("loop", False, describe("start again after the final window (each pass is a new drive)"))
        p("publish_clock", False, describe("publish rosgraph_msgs/Clock on /clock (sample time of "
                                           "each window's last sample) for use_sim_time consumers"))
        p("wait_for_subscribers", 1, describe("wait until every wheel topic has at least this many "
                                              "subscribers before starting (0 = do not wait)",
                                              lo=0, integer=True))
        p("wait_for_sensor_subscribers", 1, describe(
            "with the drive's sensors published and wait_for_subscribers > 0: also wait until "
            "every sensor topic has at least this many subscribers (the vehicle node; its "
            "sensor and wrench subscriptions match independently, and a sensor message sent "
            "before its subscriber matched is lost, so step 1 would start on later messages; "
            "0 = do not wait, e.g. with no vehicle node)", lo=0, integer=True))
        p("wait_for_consumers", 0, describe(
            "wait until this many consumers have announced on replay/progress that every one of "
            "their inputs has a publisher (the suite's vehicle, inversion and recorder nodes do "
            "until their first window), so a multi-process graph is matched end to end, not only "
            "to the replay, before the first window; 0 = do not wait", lo=0, integer=True))
        p("start_delay", 0.0, describe("once the subscribers are there, wait this long before the "
                                       "first window (lets the rest of a multi-process graph "
                                       "discover itself)", unit="s", lo=0.0))
        p("wait_timeout", 30.0, describe("give up waiting for subscribers after this long", unit="s", lo=0.0))
        p("ack_every", 5000, describe("burst mode: windows per wheel between waits for acknowledgement",
                                     unit="windows", lo=1, integer=True))
        p("pace", 0, describe("burst mode: number of consumers whose progress (replay/progress) "
                              "paces the replay; 0 = none", lo=0, integer=True))
        p("max_ahead", 2000, describe("burst mode with pace > 0: publish at most this far ahead "
                                      "of the slowest consumer", unit="samples", lo=1, integer=True))
        p("ack_timeout", 30.0, describe("burst mode: longest wait for an acknowledgement before "
                                        "giving up (a stalled subscriber)", unit="s", lo=0.0))
        p("sensors", True, describe("also publish the drive's recorded sensors (chassis/odom, "
                                    "chassis/imu, spindle/joint_states) at their own stamps, each "
                                    "message before the wrench window that reaches its stamp"))
        self.add_on_set_parameters_callback(reject_changes(
            ["bag", "window", "rate", "start_offset", "duration", "publish_clock"]))

        g = lambda name: self.get_parameter(name).value  # noqa: E731
        bag = g("bag")
        if not bag:
            raise ReplayError("replay_node: parameter 'bag' is empty: name a recorded drive")
        self.window = int(g("window"))
        self.rate = float(g("rate"))
        if self.window < 1:
            raise ReplayError(f"replay_node: parameter 'window' must be >= 1, got {self.window}")
        if self.rate < 0 or not math.isfinite(self.rate):
            raise ReplayError(f"replay_node: parameter 'rate' must be >= 0, got {self.rate}")
        self.loop = bool(g("loop"))
        self.wait_for_subscribers = int(g("wait_for_subscribers"))
        self.wait_for_sensor_subscribers = int(g("wait_for_sensor_subscribers"))
        self.wait_for_consumers = int(g("wait_for_consumers"))
        self.wait_timeout = float(g("wait_timeout"))
        self.start_delay = float(g("start_delay"))
        self.t_subscribed = None
        self.ack_every = max(1, int(g("ack_every")))
        self.ack_timeout = float(g("ack_timeout"))
        self.pace = int(g("pace"))
        self.max_ahead = int(g("max_ahead"))
        self.progress: dict[str, int] = {}
        self.heard: set[str] = set()   # consumers heard on replay/progress (wait_for_consumers)
        self.t_credit = None
        self.draining = False      # paced: final window sent, waiting for the consumers
        self.t_published = None

        self.drive = read_drive(bag)
        self.dt = self.drive.sample_period
        self.i0, self.i1 = select_span(len(self.drive.t), self.dt, float(g("start_offset")),
                                       float(g("duration")), f"replay_node ({bag})")
        self.wrench = {w: np.ascontiguousarray(self.drive.wrench[w]) for w in WHEELS}
        self.sensors = None
        if g("sensors"):
            from roadcalc_ros.io.sensors import read_sensors, sensor_topics_in
            if sensor_topics_in(self.drive.topics):
                from roadcalc_ros.nodes.sensors import SensorPublisher
                records, _ = read_sensors(bag, t=self.drive.t, wrench=self.drive.wrench_array())
                self.sensors = SensorPublisher(self, records)
        if self.pace > 0 and self.sensors is not None:
            # the vehicle node guided by these sensors (its auto set-up) emits nothing before
            # the estimator's start rows are in: a smaller credit would stall the run
            from roadcalc_ros.io.guidance import choose_setup
            from roadcalc_ros.nodes.common import check_max_ahead
            try:
                check_max_ahead(self.max_ahead, choose_setup("auto", self.drive.topics, bag),
                                self.dt, "max_ahead")
            except ValueError as exc:
                raise ReplayError(f"replay_node: {exc} (or sensors:=false when step 1 is "
                                  f"guided by /truth)") from None
        self.windows = list(split_windows(self.i1 - self.i0, self.window, self.i0))

        self.pubs = {w: self.create_publisher(WrenchWindow, f"spindle/{w}/wrench_window", WINDOW_QOS)
                     for w in WHEELS}
        self._enc = WindowEncoder(WrenchWindow)   # CDR bytes published (issue 12)
        self.clock_pub = None
        if g("publish_clock"):
            self.clock_pub = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

        self._progress_sub = None
        if self.pace > 0 or self.wait_for_consumers > 0:
            self._progress_sub = self.create_subscription(KeyValue, PROGRESS_TOPIC,
                                                          self._on_progress, PROGRESS_QOS)
        if self.pace > 0:
            # stall detection (ack_timeout) and a safety net for a missed wake-up
            self.create_timer(0.2, timer_callback(self._resume_if_credit))

        self.done = Future()
        self.passes = 0
        self.k = 0                 # next window index
        self.t_wall0 = None        # wall time of the pass start
        self.t_wait0 = time.monotonic()
        self.samples_sent = 0
        self.windows_sent = 0
        self.lags: list[float] = []    # paced: publication - due time of each window [s]
        # paced: publication - due time of each sensor message sent between windows
        # (publish_next_due; the earliest stamp of a tick) [s]
        self.sensor_lags: list[float] = []
        self.ticks = 0             # paced: data timer callbacks (issue 12: one per due time)
        self.oneshot = False       # paced: the data timer is a one-shot (_alone, _arm_next)
        self.summary = ""
        self.timer = self.create_timer(0.001 if self.rate > 0 else 0.0, timer_callback(self._tick))
        # issue 12: until the subscribers are there (and start_delay is over) a 10 ms timer
        # looks for them; the data timer (burst: period 0, i.e. run again at once) starts then.
        # The data timer polling instead kept a burst replay busy at 100 % of a core while the
        # other processes of the suite were still starting on the same cores.
        # Paced (rate > 0) and alone in its executor (_alone), the data timer is a one-shot
        # re-armed for the next publication due (the next window's last sample, or a sensor
        # message sent between windows, see _arm_next): the 1 kHz timer (still used with other
        # nodes in the executor) woke 1000 times per second, at window 50 for 20-60 publications.
        self.timer.cancel()
        self.start_timer = self.create_timer(START_POLL_S, timer_callback(self._wait_start))
        self.get_logger().info(
            f"replaying {bag}: samples {self.i0}..{self.i1 - 1} ({(self.i1 - self.i0) * self.dt:.3f} s), "
            f"{len(self.windows)} windows of {self.window}, rate {self.rate or 'burst'}")

    # -- publishing -------------------------------------------------------------------------
    def _publish(self, k: int) -> None:
        first, stop = self.windows[k]
        final = k == len(self.windows) - 1
        t0 = float(self.drive.t[first])
        ns = None if self.drive.stamps_ns is None else int(self.drive.stamps_ns[first])
        if self.sensors is not None:   # sensor messages up to the window's last sample first
            if k == 0:
                self.sensors.reset()
                self.sensors.skip_before(float(self.drive.t[first]))
            t_last = float(self.drive.t[stop - 1])
            self.sensors.publish_until(t_last)
            if final:
                # and each stream's first message after the span's last sample (what an
                # estimator interpolating at it needs; as skip_before at the start): a span
                # that ends before the drive sent the rest of the drive's messages here
                self.sensors.publish_next_due(t_last, math.inf)
        for w in WHEELS:
            msg = self._enc.encode(wheel=w, first_sample=first, sample_period=self.dt,
                                   final=final, t0=t0, stamp_ns=ns, wrench=self.wrench[w][first:stop])
            self.pubs[w].publish(msg)
        if self.clock_pub is not None:
            c = Clock()
            sec_to_stamp(float(self.drive.t[stop - 1]), c.clock)
            self.clock_pub.publish(c)
        self.samples_sent += stop - first
        self.windows_sent += 1

    def _wait_acked(self) -> bool:
        """Back-pressure: wait until every subscriber acknowledged what was published."""
        deadline = time.monotonic() + self.ack_timeout
        for w, pub in self.pubs.items():
            while not pub.wait_for_all_acked(Duration(seconds=min(1.0, max(0.0, deadline - time.monotonic())))):
                if pub.get_subscription_count() == 0:
                    break
                if time.monotonic() >= deadline:
                    fast_log(self).error(
                        f"spindle/{w}/wrench_window: no acknowledgement for {self.ack_timeout} s "
                        f"after window {self.k} (sample {self.windows[self.k - 1][0]}); stopping")
                    return False
        return True

    def _on_progress(self, msg) -> None:
        try:
            value = int(msg.value)
        except ValueError:
            self.get_logger().warning(f"{PROGRESS_TOPIC}: ignored progress {msg.value!r} from {msg.key}")
            return
        self.heard.add(msg.key)
        if self.pace <= 0:
            return
        # a consumer announcing itself before its first window needs the drive from sample 0 on,
        # i.e. from the pass's first sample
        self.progress[msg.key] = max(value, self.i0)
        self._resume_if_credit()

    def _resume_if_credit(self) -> None:
        """Re-arm the burst timer, parked while waiting for credit, once there is credit again
        (event-driven: no busy loop in the executor while the consumers work); after the final
        window, end the pass once the consumers are through."""
        if self.draining:
            self._check_drained()
            return
        if self.timer.is_canceled() and not self.done.done() and self.t_wall0 is not None \
                and self.k < len(self.windows) and self._credit():
            self.timer.reset()

    def _credit(self) -> bool:
        """Credit flow control: may window ``self.k`` be published now?"""
        if self.pace <= 0:
            return True
        slowest = min(list(self.progress.values())[: self.pace]
                      + [self.i0] * max(0, self.pace - len(self.progress)))
        start, stop = self.windows[self.k]
        # the window starts within max_ahead of the slowest consumer (its end may lie further:
        # bounding the end instead never sent a window longer than max_ahead, and stalled when
        # the consumers' own lag kept them short of the end of what they had)
        if start - slowest <= self.max_ahead:
            self.t_credit = None
            return True
        now = time.monotonic()
        if self.t_credit is None:
            self.t_credit = now
        elif now - self.t_credit > self.ack_timeout:
            self._finish(f"{PROGRESS_TOPIC}: no progress for {self.ack_timeout} s at sample "
                         f"{slowest} (consumers: {self.progress}); stopping", ok=False)
        return False

    def _sensor_counts(self) -> dict[str, int]:
        """Subscribers per sensor topic that must have one before the start (may be empty)."""
        if self.sensors is None or self.wait_for_subscribers <= 0 \
                or self.wait_for_sensor_subscribers <= 0:
            return {}
        return {pub.topic_name: pub.get_subscription_count()
                for pub in self.sensors.pubs.values()}

    def _ready(self) -> bool:
        need = max(0, self.wait_for_subscribers)
        counts = [pub.get_subscription_count() for pub in self.pubs.values()]
        sensor_counts = self._sensor_counts()
        if min(counts) >= need and all(c >= self.wait_for_sensor_subscribers
                                       for c in sensor_counts.values()) \
                and len(self.heard) >= self.wait_for_consumers:
            if self.t_subscribed is None:
                self.t_subscribed = time.monotonic()
            return time.monotonic() - self.t_subscribed >= self.start_delay
        if time.monotonic() - self.t_wait0 > self.wait_timeout:
            if min(counts) < need:
                found = ", ".join(f"{w} {c}" for w, c in zip(self.pubs, counts))
                text = (f"wait_for_subscribers {need}: spindle/<w>/wrench_window has fewer "
                        f"subscribers after {self.wait_timeout} s (found: {found})")
            elif len(self.heard) < self.wait_for_consumers:
                text = (f"wait_for_consumers {self.wait_for_consumers}: only {len(self.heard)} "
                        f"consumers announced on {PROGRESS_TOPIC} after {self.wait_timeout} s "
                        f"(heard: {', '.join(sorted(self.heard)) or 'none'}; a consumer "
                        f"announces once each of its inputs has a publisher)")
            else:
                found = ", ".join(f"{t} {c}" for t, c in sensor_counts.items())
                text = (f"wait_for_sensor_subscribers {self.wait_for_sensor_subscribers}: a "
                        f"sensor topic has fewer subscribers after {self.wait_timeout} s "
                        f"(found: {found}; no vehicle node? then set it to 0)")
            self._finish(text + "; nothing published", ok=False)
        return False

    def _wait_start(self) -> None:
        """Start timer: once the subscribers are there, the pass starts (first window now)."""
        if self.done.done() or self.t_wall0 is not None:
            self.start_timer.cancel()
            return
        if not self._ready():
            return
        self.start_timer.cancel()
        if self.pace <= 0 and self._progress_sub is not None:
            # issue 12: without pacing, replay/progress only served wait_for_consumers: the
            # consumers' reports (one per window and consumer) would wake this process for
            # nothing during the drive
            self.destroy_subscription(self._progress_sub)
            self._progress_sub = None
        self.t_wall0 = time.monotonic()
        if self.rate > 0:
            self.oneshot = self._alone()
        if self.rate == 0 or not self.oneshot:
            self.timer.reset()
        self._tick()   # paced: publishes what is due at once (one-shot: arms the timer)

    def _tick(self) -> None:
        if self.done.done() or self.t_wall0 is None:
            return
        n = len(self.windows)
        if self.rate == 0:
            # issue 12: windows of up to BURST_TICK_SAMPLES samples per tick (window 50: five),
            # each published only within the credit, as one per tick: in one process the
            # consumers then take them together (one step-1 push and one state window for
            # five), and the executor runs this timer a fifth as often
            sent = 0
            while True:
                if not self._credit():
                    self.timer.cancel()  # parked until progress arrives (_on_progress / watchdog)
                    return
                first, stop = self.windows[self.k]
                self._publish(self.k)
                self.k += 1
                sent += stop - first
                last_unpaced = self.k == n and self.pace <= 0
                if (self.k % self.ack_every == 0 or last_unpaced) and not self._wait_acked():
                    self._finish("stalled subscriber", ok=False)
                    return
                if self.k == n or sent >= BURST_TICK_SAMPLES:
                    break
        else:
            now = time.monotonic()
            self.ticks += 1
            elapsed = (now - self.t_wall0) * self.rate
            t_first = self.drive.t[self.i0]
            while self.k < n and self.drive.t[self.windows[self.k][1] - 1] - t_first <= elapsed:
                # issue 12: how late against the wall-clock schedule (its last sample due)
                due = float(self.drive.t[self.windows[self.k][1] - 1] - t_first) / self.rate
                self.lags.append(now - self.t_wall0 - due)
                self._publish(self.k)
                self.k += 1
            if self.sensors is not None and 0 < self.k < n:
                # issue 12: each sensor stream's next message after the last window's last
                # sample (the 100 Hz INS, the 200 Hz IMU; the 1 kHz joint states' one after
                # the last sample, SensorPublisher._next_after): the guidance of that window's
                # last samples needs it (it interpolates), so it goes out when due (its
                # stamp), not with the next window (which cost a window of latency); the rest
                # of the joint states stay batched with the windows
                t_last = float(self.drive.t[self.windows[self.k - 1][1] - 1])
                ts = self.sensors.next_due(t_last)
                if ts is not None and ts <= float(t_first) + elapsed + 1e-12:
                    self.sensor_lags.append(now - self.t_wall0 - (ts - float(t_first)) / self.rate)
                    self.sensors.publish_next_due(t_last, float(t_first) + elapsed)
            if self.k == n and self.pace <= 0:
                self._wait_acked()
            if self.k < n and self.oneshot:
                self._arm_next()
        if self.k == n:
            self.t_published = time.monotonic()
            if self.pace > 0:
                # paced: the pass ends when every consumer has processed the last sample
                # (its progress), not on DDS acknowledgements (heartbeat-slow across processes)
                self.timer.cancel()
                self.draining = True
                self._check_drained()
            else:
                self._end_of_pass()

    def _alone(self) -> bool:
        """Paced: is this node alone in its executor (its own process, as in the suite's
        seven processes)? Then the data timer is a one-shot armed for each due time. With
        other nodes in the executor it stays the 1 kHz timer (issue 12): rclpy's
        EventsExecutor queues a timer's re-arm and its firing behind the callbacks already
        queued, so a one-shot waited for the other nodes' backlog twice per due time (one
        process, ins, window 10: lag behind the schedule p99/max 95/187 ms against 12/21 ms)."""
        ex = self.executor
        try:
            return ex is not None and len(ex.get_nodes()) == 1
        except Exception:         # an executor without get_nodes: the 1 kHz timer
            return False

    def _next_due(self) -> float:
        """Paced: the wall time [s, monotonic] at which the next publication is due: window
        ``self.k`` (its last sample) or, between windows, the first INS/IMU message after the
        last window (:meth:`SensorPublisher.next_due`), whichever comes first."""
        t = self.drive.t
        t_first = float(t[self.i0])
        due = float(t[self.windows[self.k][1] - 1]) - t_first
        if self.sensors is not None and self.k > 0:
            ts = self.sensors.next_due(float(t[self.windows[self.k - 1][1] - 1]))
            if ts is not None and ts - t_first < due:
                due = ts - t_first
        return self.t_wall0 + due / self.rate

    def _arm_next(self) -> None:
        """Paced: the data timer fires once, when the next publication is due (issue 12).
        Never early: the tick compares the clock with the schedule, publishes only what is due
        and arms again (a timer that fires before the due time - rounding, a stale wake-up of
        the executor - costs one more tick, not an early sample)."""
        delay = self._next_due() - time.monotonic()
        if delay > 2 * PACED_EARLY_S:
            delay -= PACED_EARLY_S     # a short last sleep: woken on time (see PACED_EARLY_S)
        # + 1 us: the tick's comparison in drive time must see the publication as due
        self.timer.timer_period_ns = max(1000, int(math.ceil(delay * 1e9)) + 1000)
        self.timer.reset()

    def _check_drained(self) -> None:
        if not self.draining or self.done.done():
            return
        slowest = min(list(self.progress.values())[: self.pace]
                      + [self.i0] * max(0, self.pace - len(self.progress)))
        if slowest >= self.i1:
            self._end_of_pass()
        elif time.monotonic() - self.t_published > self.ack_timeout:
            fast_log(self).warning(
                f"{PROGRESS_TOPIC}: consumers at sample {slowest} of {self.i1} {self.ack_timeout} s "
                f"after the final window ({self.progress})")
            self._end_of_pass()

    def _end_of_pass(self) -> None:
        self.draining = False
        now = time.monotonic()
        wall = now - self.t_wall0
        sim = (self.i1 - self.i0) * self.dt
        self.passes += 1
        paced = (f", published in {self.t_published - self.t_wall0:.3f} s, processed by {self.pace} "
                 f"consumers in {wall:.3f} s" if self.pace > 0 else "")
        if self.rate > 0 and self.lags:
            lag = self.lag_statistics()
            paced += (f", lag behind the schedule p50/p99/max {lag['lag_p50_ms']:.1f}/"
                      f"{lag['lag_p99_ms']:.1f}/{lag['lag_max_ms']:.1f} ms")
            if self.sensor_lags:
                paced += (f" (sensor messages between windows {lag['sensor_lag_p50_ms']:.1f}/"
                          f"{lag['sensor_lag_p99_ms']:.1f}/{lag['sensor_lag_max_ms']:.1f} ms)")
        self.summary = (f"replayed {self.i1 - self.i0} samples x {len(WHEELS)} wheels in "
                        f"{len(self.windows)} windows of {self.window}: wall {wall:.3f} s, "
                        f"{sim / wall if wall > 0 else float('inf'):.1f} x real time{paced}")
        fast_log(self).info(self.summary + (f" (pass {self.passes})" if self.loop else ""))
        self.last_lag = self.lag_statistics()
        if self.loop:
            self.k = 0
            self.lags = []
            self.sensor_lags = []
            self.progress.clear()
            self.t_wall0 = time.monotonic()
            if self.rate > 0 and self.oneshot:
                self._arm_next()
            else:
                self.timer.reset()
        else:
            self._finish(self.summary, ok=True)

    def lag_statistics(self) -> dict[str, float]:
        """Paced replay (rate > 0), issue 12: how late the windows of the last pass went out
        against the wall-clock schedule (a window is due when its last sample is), p50/p99/max
        [ms]. A consumer's latency counts from a window's arrival: an executor that serves the
        replay's timer late hides its backlog there, which this shows."""
        out = {}
        for name, lags in (("lag", self.lags), ("sensor_lag", self.sensor_lags)):
            a = np.asarray(lags) * 1e3
            out.update({f"{name}_{k}_ms": float(f(a)) if a.size else float("nan")
                        for k, f in (("p50", np.median), ("p99", lambda x: np.percentile(x, 99)),
                                     ("max", np.max))})
        return out

    def _finish(self, text: str, ok: bool) -> None:
        if not ok:
            fast_log(self).error(text)
        self.timer.cancel()
        self.start_timer.cancel()
        self.done.set_result((ok, text))
