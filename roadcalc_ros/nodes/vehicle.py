"""vehicle_node: step 1 streaming — system A force-excited by the spindle loads (eq. 36).

Subscribes to the four ``spindle/<wheel>/wrench_window`` streams, joins them sample by sample
(whatever the window sizes), integrates system A window by window with the same
:class:`~roadcalc_ros.core.method.step1.Step1Stream` set-up as ``roadcalc invert``
(:func:`roadcalc_ros.core.method.twostep.make_step1_stream`) and publishes the spindle motion on
``spindle/<wheel>/state_window``. The stream lags two samples (RK4 midpoint interpolation);
the final window flushes them. Streaming equals the offline result to rounding.

A gap in any wheel's stream is reported with its sample indices and not bridged: the drive so
far is flushed (not final) and integration starts again at the first sample after the gap (a new
initial state, from the reference if there is one). Duplicates are dropped and reported.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from rclpy.task import Future

from roadcalc_ros import WHEELS
from roadcalc_ros.msg import SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import (
    start_kernels,
    WINDOW_QOS,
    JoinedInputs,
    ProgressReporter,
    describe,
    fill_window_msg,
    reject_changes,
)


class VehicleNode(Node):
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
        self.add_on_set_parameters_callback(reject_changes(
            ["vehicle", "surrogate", "reference_bag", "target_speed"]))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        from roadcalc_ros.io.inputs import load_reference, load_two_step_config

        self.cfg = load_two_step_config(g("vehicle"), g("surrogate") or None,
                                        target_speed=g("target_speed") or None)
        self.reference = load_reference(g("reference_bag")) if g("reference_bag") else None
        self.subs = [self.create_subscription(WrenchWindow, f"spindle/{w}/wrench_window",
                                              lambda m, w=w: self._on_window(w, m), WINDOW_QOS)
                     for w in WHEELS]
        self.pubs = {w: self.create_publisher(SpindleStateWindow, f"spindle/{w}/state_window", WINDOW_QOS)
                     for w in WHEELS}
        self.progress = ProgressReporter(self, bool(g("report_progress")))
        self.problems: list[str] = []
        self.inputs = JoinedInputs({w: f"spindle/{w}/wrench_window" for w in WHEELS},
                                   {w: w for w in WHEELS}, report=self._problem,
                                   on_gap=lambda: self._end_drive(final=False), what="step 1")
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
                               f"{g('reference_bag') or 'none'}")
        start_kernels(self, ("system_a",))     # issue 12: compiled step 1, loaded in the background

    def _problem(self, text: str) -> None:
        self.problems.append(text)
        self.get_logger().warning(text)

    def _on_window(self, wheel: str, msg) -> None:
        if self.inputs.receive(wheel, msg) is not None:
            self._process()

    def _process(self) -> None:
        while (item := self.aligner.pop()) is not None:
            first, data = item
            W = np.stack([data[w]["wrench"] for w in WHEELS])        # (4, m, 6)
            t_start = time.perf_counter()
            if self.stream is None:
                from roadcalc_ros.core.method.twostep import make_step1_stream

                self.dt = self.aligner.sample_period
                self.t_first = self.aligner.t0 - W.shape[1] * self.dt
                self.drive_first = first
                try:
                    self.stream = make_step1_stream(self.cfg, self.t_first, self.dt, W[:, 0],
                                                    self.reference)
                except ValueError as exc:
                    self._problem(f"step 1 cannot start at sample {first}: {exc}")
                    self.aligner.reset()
                    return
            out = self.stream.push(W)
            self.compute_time += time.perf_counter() - t_start
            self._publish(out, final=False)
        if self.aligner.final:
            self._end_drive(final=True)

    def _publish(self, out, final: bool) -> None:
        k, pos, vel, acc = out
        n = pos.shape[1]
        if n == 0 and not final:
            return
        first = self.drive_first + k
        for j, w in enumerate(WHEELS):
            self.pubs[w].publish(fill_window_msg(
                SpindleStateWindow(), wheel=w, first_sample=first, sample_period=self.dt,
                final=final, t0=self.t_first + k * self.dt,
                position=pos[j], velocity=vel[j], acceleration=acc[j]))
        self.samples_out += n
        self.progress.report(first + n)

    def _end_drive(self, final: bool) -> None:
        if self.stream is not None:
            t_start = time.perf_counter()
            out = self.stream.finish()
            self.compute_time += time.perf_counter() - t_start
            self._publish(out, final=final)
            self.drives += final
            sim = self.stream.n_received * self.dt
            self.get_logger().info(
                f"step 1 {'finished' if final else 'interrupted'}: {self.stream.n_received} samples "
                f"from sample {self.drive_first}, compute {self.compute_time:.3f} s "
                f"({self.compute_time / sim if sim else 0:.3f} x real time)")
        self.stream = None
        self.compute_time_total += self.compute_time
        self.compute_time = 0.0
        self.aligner.reset()
