"""The 'ready' latency with sensor guidance counts the guidance's slower sensor messages too
(issue 12, inversion parameter ``latency_sensors``): a profile sample j needs the wrench up to
j + look-ahead and, step 1 being guided by a 100 Hz INS that it interpolates, the first INS
message stamped at or after that sample. On a clock of the test's own (arrival times set by
hand): wrench window 0..49 at T, INS messages up to 40 ms at T, the next (50 ms) at T + 0.5 s,
the state window at T + 0.6 s when the profile goes out: the samples whose look-ahead sample is
at or before 40 ms are ready 0.6 s before publication, those up to 50 ms 0.1 s (the one after
has no INS message at or after it yet: its wrench counts); without the parameter all 0.6 s."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from conftest import uniq
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes.common import fill_window_msg

M = 50
T = 1000.0


class Clock:
    """Stands in for the inversion module's ``time`` (monotonic set by the test)."""

    def __init__(self):
        import time
        self.now = 0.0
        self.perf_counter = time.perf_counter

    def monotonic(self):
        return self.now


def _ins(t: float) -> bytes:
    """CDR bytes whose header stamp is t (what the node reads of an Odometry message)."""
    sec = int(np.floor(t))
    return b"\x00\x01\x00\x00" + struct.pack("<iI", sec, int(round((t - sec) * 1e9))) + bytes(64)


@pytest.mark.parametrize("sensors", ["chassis/odom", ""])
def test_ready_counts_the_ins_message_the_guidance_waits_for(ros_context, ref_bag, monkeypatch,
                                                            sensors):
    from roadcalc_ros.nodes import inversion
    from roadcalc_ros.nodes.inversion import STEP1_LAG, InversionNode
    clock = Clock()
    monkeypatch.setattr(inversion, "time", clock)
    d = read_drive(ref_bag)
    h = d.sample_period
    node = InversionNode(context=ros_context, namespace=uniq("ready_sensors"), wheel="fl",
                         parameter_overrides=[Parameter("latency_sensors", value=sensors),
                                              Parameter("report_progress", value=False)])
    try:
        arrivals = node._sensor_arrivals.get("chassis/odom")
        assert (arrivals is not None) == bool(sensors)
        clock.now = T
        for k in range(5):                          # INS at 0, 10, .., 40 ms
            if arrivals is not None:
                node._on_sensor(arrivals, _ins(float(d.t[0]) + 0.01 * k))
        w = fill_window_msg(WrenchWindow(), wheel="fl", first_sample=0, sample_period=h,
                            final=False, t0=float(d.t[0]), wrench=d.wrench["fl"][:M])
        node._on_window("wrench", serialize_message(w))
        clock.now = T + 0.5
        if arrivals is not None:
            node._on_sensor(arrivals, _ins(float(d.t[0]) + 0.05))
        clock.now = T + 0.6
        z = np.zeros((M, 6))
        s = fill_window_msg(SpindleStateWindow(), wheel="fl", first_sample=0, sample_period=h,
                            final=False, t0=float(d.t[0]), position=z, velocity=z, acceleration=z)
        node._on_window("state", serialize_message(s))
        look = node.inverter.lag + STEP1_LAG
        n = node.samples_out
        assert n == M - node.inverter.lag
        runs = node.lat_ready
        ready = np.concatenate([r if isinstance(r, np.ndarray) else np.full(r[1], r[0])
                                for r in runs])
        assert ready.size == n
        j = np.arange(n)
        early = j + look <= 40                       # its look-ahead sample at or before 40 ms
        after = j + look > 50     # past the last INS stamp received: its wrench only
        want = np.where(early | after | (not sensors), 0.6, 0.1)
        assert np.count_nonzero(want == 0.1) == (10 if sensors else 0)
        np.testing.assert_allclose(ready, want, rtol=0, atol=1e-9)
        st = node.statistics()
        assert st["ready_latency_max_ms"] == pytest.approx(600.0)
        assert st["sample_latency_max_ms"] == pytest.approx(600.0)   # own: the wrench only
        if sensors:   # no later sample needs these messages (stamped before its time): forgotten
            assert arrivals == ([], [])
    finally:
        node.destroy_node()
