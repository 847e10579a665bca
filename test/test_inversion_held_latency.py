"""The inversion node's latency bookkeeping (issue 12).

Windows that JoinedInputs holds back (a stream's windows after a gap until the other stream
caught up; the next drive's windows until the drive ends) count in the part they belong to,
from their own arrival: on a clock of the test's own (arrival times set by hand), wrench
0..49 at T, wrench 100..149 (after a gap) at T + 0.1 s (held: the state stream is behind),
state 0..49 at T + 0.2 s (the first part ends and is flushed), state 100..149 at T + 0.3 s:
the second part's samples were ready 0.2 s before their publication (before: their arrivals
were recorded under the first part and cleared with it, the figures NaN). The same for the
next drive's wrench window that arrives before the drive ended. And the statistics' one-sort
p50/p99/max equal numpy's median, percentile(99) and max bit for bit.
"""
from __future__ import annotations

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


from test_inversion_ready_sensors import Clock  # noqa: E402  (the fake clock)


def _send(node, clock, d, kind, first, at, final=False, n=M):
    clock.now = at
    h = d.sample_period
    t0 = float(d.t[0]) + first * h
    if kind == "wrench":
        m = fill_window_msg(WrenchWindow(), wheel="fl", first_sample=first, sample_period=h,
                            final=final, t0=t0, wrench=d.wrench["fl"][first:first + n])
    else:
        z = np.zeros((n, 6))
        m = fill_window_msg(SpindleStateWindow(), wheel="fl", first_sample=first, sample_period=h,
                            final=final, t0=t0, position=z, velocity=z, acceleration=z)
    node._on_window(kind, serialize_message(m))


def _latencies(runs):
    return np.concatenate([np.full(c, v) for v, c in runs]) if runs else np.empty(0)


@pytest.fixture
def node(ros_context, monkeypatch):
    from roadcalc_ros.nodes import inversion
    from roadcalc_ros.nodes.inversion import InversionNode
    clock = Clock()
    monkeypatch.setattr(inversion, "time", clock)
    nd = InversionNode(context=ros_context, namespace=uniq("held_latency"), wheel="fl",
                       parameter_overrides=[Parameter("report_progress", value=False)])
    nd.clock = clock
    try:
        yield nd
    finally:
        nd.destroy_node()


def _check_part(node, n, own, ready):
    assert node.samples_out == n
    np.testing.assert_allclose(_latencies(node.lat_own), own, rtol=0, atol=1e-9)
    np.testing.assert_allclose(_latencies(node.lat_ready), ready, rtol=0, atol=1e-9)
    st = node.statistics()
    for key, want in (("sample_latency", own), ("ready_latency", ready)):
        for q in ("p50", "p99", "max"):
            assert st[f"{key}_{q}_ms"] == pytest.approx(want * 1e3, abs=1e-6), (key, q)
    assert st["startup_samples"] == n    # all arrived before the part's first publication


def test_windows_held_after_a_gap_count_in_the_part_after_it(node, ref_bag):
    d = read_drive(ref_bag)
    c = node.clock
    _send(node, c, d, "wrench", 0, T)
    _send(node, c, d, "wrench", 2 * M, T + 0.1)          # after the gap 50..99: held
    assert node.inputs.waiting["wrench"] and node.samples_out == 0
    _send(node, c, d, "state", 0, T + 0.2)               # caught up: the first part ends
    first = node.last_statistics
    assert first["samples"] == M                         # flushed at the gap
    for key in ("sample_latency", "ready_latency"):      # all its samples: 0.2 s
        for q in ("p50", "p99", "max"):
            assert first[f"{key}_{q}_ms"] == pytest.approx(200.0, abs=1e-6)
    assert node.samples_out == 0
    _send(node, c, d, "state", 2 * M, T + 0.3)
    lag = node.inverter.lag
    assert node.drive_first == 2 * M
    _check_part(node, M - lag, 0.2, 0.2)                 # from T + 0.1, not NaN


def test_the_next_drives_window_held_until_the_drive_ended(node, ref_bag):
    d = read_drive(ref_bag)
    c = node.clock
    _send(node, c, d, "wrench", 0, T, final=True)
    _send(node, c, d, "wrench", 0, T + 0.1)              # the next drive's: held
    _send(node, c, d, "state", 0, T + 0.2, final=True)   # the drive ends
    first = node.last_statistics
    assert first["samples"] == M
    assert first["sample_latency_max_ms"] == pytest.approx(200.0, abs=1e-6)
    _send(node, c, d, "state", 0, T + 0.5)
    _check_part(node, M - node.inverter.lag, 0.4, 0.4)   # from T + 0.1


def test_a_window_across_the_other_streams_gap_keeps_its_arrival(node, ref_bag):
    """State has the gap (50..99 missing); wrench delivered 0..74 at T and 75..149 at
    T + 0.05, state 0..49 at T + 0.1 and 100..149 at T + 0.15: the first part ends at 50, the
    wrench window across the gap goes on into the second part (100..149) and counts from its
    own arrival, 0.1 s before the publication (before: cleared with the first part, NaN)."""
    d = read_drive(ref_bag)
    c = node.clock
    _send(node, c, d, "wrench", 0, T, n=75)
    _send(node, c, d, "wrench", 75, T + 0.05, n=75)
    _send(node, c, d, "state", 0, T + 0.1)
    assert node.samples_out == M - node.inverter.lag
    _send(node, c, d, "state", 2 * M, T + 0.15)          # the gap: part one ends, part two runs
    assert node.last_statistics["samples"] == M
    assert node.drive_first == 2 * M
    _check_part(node, M - node.inverter.lag, 0.1, 0.1)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 100, 101, 999, 4000, 4001])
def test_one_sort_percentiles_equal_numpys(n):
    from roadcalc_ros.nodes.inversion import _p50_p99_max
    rng = np.random.default_rng(n)
    for k in range(30):
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3)
        if k % 3 == 0:
            a = np.round(a, 1)                           # ties
        want = (float(np.median(a)), float(np.percentile(a, 99)), float(np.max(a)))
        assert _p50_p99_max(a) == want
    assert all(np.isnan(_p50_p99_max(np.empty(0))))
