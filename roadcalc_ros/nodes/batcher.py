"""batcher_node: per-sample spindle loads -> WrenchWindow streams.

For input that arrives one ``geometry_msgs/WrenchStamped`` per sample on
``spindle/<wheel>/wrench`` — ``ros2 bag play`` of a recorded drive, or a wheel-force-transducer
driver publishing live — so that the node suite runs on it unchanged. Each sample's index in
the drive is ``k = round((stamp - t_start) / sample_period)``, with ``t_start`` the first stamp
of the drive (any wheel). Checked, and reported with the sample index, never bridged:

- rate: a stamp more than ``stamp_tolerance`` x period off the grid;
- gaps: a wheel's index jumps (the window so far is published, the gap logged, windows resume
  after it: downstream trackers see and report the same gap);
- duplicates / reordering: an index at or below the last one of that wheel is dropped;
- wheel synchronisation: the wheels share the grid by construction; a wheel that falls more than
  ``max_skew`` samples behind the most advanced one is reported.

A drive ends when no sample has arrived for ``idle_timeout`` seconds: what is pending is
published with ``final = true`` on every wheel, and the node waits for the next drive.
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from roadcalc_ros import WHEELS
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import (WINDOW_QOS, describe, fill_window_msg, reject_changes,
                                        timer_callback)


class BatcherNode(Node):
    """Turns per-sample WrenchStamped topics into WrenchWindow streams (see module docstring)."""

    def __init__(self, *, node_name: str = "batcher_node", **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p("window", 50, describe("samples per published window", unit="samples", lo=1, integer=True))
        p("sample_period", 0.001, describe("sample period of the input; 0 = take it from the first "
                                           "two stamps", unit="s", lo=0.0))
        p("stamp_tolerance", 0.1, describe("largest deviation of a stamp from the sample grid "
                                           "before it is reported", unit="sample periods", lo=0.0))
        p("max_skew", 200, describe("report a wheel that falls this far behind the others",
                                    unit="samples", lo=1, integer=True))
        p("idle_timeout", 0.5, describe("end of drive after this long without samples", unit="s", lo=0.0))
        p("reliable", True, describe("subscribe RELIABLE (false: BEST_EFFORT, matches sensor-data "
                                     "publishers too)"))
        self.add_on_set_parameters_callback(reject_changes(["window", "sample_period", "reliable"]))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.window = int(g("window"))
        self.period_param = float(g("sample_period"))
        self.tol = float(g("stamp_tolerance"))
        self.max_skew = int(g("max_skew"))
        self.idle_timeout = float(g("idle_timeout"))
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.RELIABLE if g("reliable") else ReliabilityPolicy.BEST_EFFORT)
        self.pubs = {w: self.create_publisher(WrenchWindow, f"spindle/{w}/wrench_window", WINDOW_QOS)
                     for w in WHEELS}
        for w in WHEELS:
            self.create_subscription(WrenchStamped, f"spindle/{w}/wrench",
                                     lambda m, w=w: self._on_sample(w, m), qos)
        self.problems: list[str] = []
        self.drives = 0
        self.windows_sent = 0
        self._reset()
        self.create_timer(max(0.01, self.idle_timeout / 5), timer_callback(self._check_idle))

    def _reset(self) -> None:
        self.t_start_ns: int | None = None
        self.period = self.period_param or None
        self.first_stamp_ns: int | None = None        # for inferring the period
        self.pending = {w: [] for w in WHEELS}       # samples of the open window
        self.first = {w: None for w in WHEELS}       # index of pending[w][0]
        self.last = {w: None for w in WHEELS}        # last index seen per wheel
        self.t_last_rx = None

    def _problem(self, text: str) -> None:
        self.problems.append(text)
        self.get_logger().warning(text)

    def _on_sample(self, wheel: str, msg) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        f, tq = msg.wrench.force, msg.wrench.torque
        v = (f.x, f.y, f.z, tq.x, tq.y, tq.z)
        if not all(np.isfinite(v)):
            self._problem(f"spindle/{wheel}/wrench: non-finite value at stamp {ns * 1e-9:.9f} s; dropped")
            return
        self.t_last_rx = time.monotonic()
        if self.t_start_ns is None:
            self.t_start_ns = ns
        if self.period is None:  # infer from the first two distinct stamps
            if self.first_stamp_ns is None or ns == self.first_stamp_ns:
                self.first_stamp_ns = ns
                self._hold = getattr(self, "_hold", []) + [(wheel, ns, v)]
                return
            self.period = (ns - self.first_stamp_ns) * 1e-9
            held, self._hold = self._hold, []
            for w, s, vv in held:
                self._place(w, s, vv)
        self._place(wheel, ns, v)

    def _place(self, wheel: str, ns: int, v) -> None:
        dt = self.period
        x = (ns - self.t_start_ns) * 1e-9 / dt
        k = int(round(x))
        if abs(x - k) > self.tol:
            self._problem(f"spindle/{wheel}/wrench: stamp {ns * 1e-9:.9f} s is {abs(x - k):.3f} periods "
                          f"off the {1 / dt:g} Hz grid at sample {k}")
        last = self.last[wheel]
        if last is not None and k <= last:
            self._problem(f"spindle/{wheel}/wrench: sample {k} repeats or goes back (last was {last}); dropped")
            return
        if last is not None and k > last + 1:
            self._problem(f"spindle/{wheel}/wrench: gap: samples {last + 1}..{k - 1} missing "
                          f"({k - last - 1} samples)")
            self._flush(wheel, final=False)
        if k < 0:
            self._problem(f"spindle/{wheel}/wrench: stamp before the drive's start; dropped")
            return
        self.last[wheel] = k
        if self.first[wheel] is None:
            self.first[wheel] = k
        self.pending[wheel].append(v)
        if len(self.pending[wheel]) > self.window:
            # a full window goes out once the next sample exists, so the last window of a drive
            # (published on idle, final=true) is never empty
            self._flush(wheel, final=False, count=self.window)
        lead = max(x for x in self.last.values() if x is not None)
        behind = [w for w, x in self.last.items() if lead - (-1 if x is None else x) > self.max_skew]
        if behind and lead % self.max_skew == 0:
            self._problem(f"wheels {', '.join(behind)} more than {self.max_skew} samples behind "
                          f"sample {lead} of the others")

    def _flush(self, wheel: str, final: bool, count: int | None = None) -> None:
        """Publish the first ``count`` pending samples (all when None) of ``wheel``."""
        first = self.first[wheel]
        if first is None:
            return
        take = self.pending[wheel] if count is None else self.pending[wheel][:count]
        data = np.asarray(take, dtype=float).reshape(-1, 6)
        stamp_ns = self.t_start_ns + int(round(first * self.period * 1e9))
        self.pubs[wheel].publish(fill_window_msg(
            WrenchWindow(), wheel=wheel, first_sample=first, sample_period=self.period,
            final=final and count is None, t0=stamp_ns * 1e-9, stamp_ns=stamp_ns, wrench=data))
        self.windows_sent += 1
        rest = [] if count is None else self.pending[wheel][count:]
        self.pending[wheel] = rest
        self.first[wheel] = first + len(take) if rest else None

    def _check_idle(self) -> None:
        if self.t_last_rx is None or time.monotonic() - self.t_last_rx < self.idle_timeout:
            return
        for w in WHEELS:
            self._flush(w, final=True)
        self.drives += 1
        n = max((x for x in self.last.values() if x is not None), default=-1) + 1
        self.get_logger().info(f"drive {self.drives} ended ({n} samples, idle {self.idle_timeout} s); "
                               f"waiting for the next")
        self._reset()
