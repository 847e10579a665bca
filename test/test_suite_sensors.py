"""The node suite guided live by recorded sensors (issue 9, point 6): replay publishes
chassis/odom, chassis/imu and spindle/joint_states at their own stamps, vehicle_node subscribes
to them; window by window the spindle motion (and the profiles) equal the offline step 1 of
``roadcalc invert`` on the same truth-stripped drive to 1e-9, for the three set-ups and
different window sizes (one of them longer than the replay's max_ahead)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import uniq
from rclpy.executors import SingleThreadedExecutor

from roadcalc_ros import WHEELS
from roadcalc_ros.cli import main
from roadcalc_ros.io.bags import BagWriter, read_drive
from roadcalc_ros.io.sensors import write_sensors
from roadcalc_ros.io.truth import write_truth
from roadcalc_ros.nodes.entry import build_suite

sys.path.insert(0, str(Path(__file__).parent))
from drive_cuts import cut_truth, ref_cut  # noqa: E402

pytestmark = pytest.mark.dds
N = 1101                # 1.1 s of the reference drive (imu, wheels: the estimator emits from 1 s on)


@pytest.fixture(scope="module")
def stripped(ref_bag, tmp_path_factory):
    """A 1.1 s drive with truth and simulated sensors (seed 0), stripped of its truth."""
    from roadcalc_ros.core.models.sensors import simulate_sensors
    from roadcalc_ros.io.config import load_vehicle
    t, W, truth = ref_cut(str(ref_bag), N)
    rec = simulate_sensors(t, truth.chassis_pose, truth.chassis_velocity,
                           truth.chassis_acceleration, truth.spindle_pos, truth.spindle_vel,
                           truth.drive_torque, vehicle=load_vehicle("ref"), seed=0)
    d = tmp_path_factory.mktemp("live")
    with BagWriter(d / "full") as wr:
        wr.write_wrenches(t, W)
        write_truth(wr, t, cut_truth(truth, N))
        write_sensors(wr, rec)
    assert main(["strip-truth", str(d / "full"), "-o", str(d / "drive")]) == 0
    return d / "drive"


@pytest.fixture(scope="module")
def offline(stripped, tmp_path_factory):
    out = {}
    for setup in ("ins", "imu", "wheels"):
        o = tmp_path_factory.mktemp(f"off_{setup}") / "inv"
        assert main(["invert", str(stripped), "-o", str(o), "--guide", setup]) == 0
        out[setup] = read_drive(o)
    return out


def spin(ex, cond, timeout=300.0):
    t_end = time.monotonic() + timeout
    while not cond() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    return cond()


@pytest.mark.parametrize("setup,window,ahead", [("ins", 13, None), ("imu", 50, None),
                                                ("wheels", 1, None), ("ins", 700, 600),
                                                ("auto", 50, None)])
def test_live_sensor_guidance_equals_offline(ros_context, stripped, offline, tmp_path, setup,
                                             window, ahead):
    """(ins/700: a window longer than max_ahead, which the replay's credit once never sent;
    max_ahead above the start-state fit's 0.5 s, for which the vehicle node waits once)"""
    nodes = build_suite(ros_context, bag=str(stripped), output=str(tmp_path / "out"),
                        namespace=uniq(f"sensors_{setup}_{window}"), window=window, guide=setup,
                        max_ahead=ahead)
    vehicle, replay = nodes[1], nodes[-1]
    assert replay.sensors is not None and replay.max_ahead == (ahead or 2000)
    ex = SingleThreadedExecutor(context=ros_context)
    for nd in nodes:
        ex.add_node(nd)
    try:
        assert spin(ex, lambda: nodes[0].done.done()), "recorder did not finish"
    finally:
        ex.shutdown()
    problems = [p for nd in nodes for p in getattr(nd, "problems", [])]
    assert not problems, problems
    assert vehicle.setup == ("ins" if setup == "auto" else setup)
    ref = offline[vehicle.setup]
    back = read_drive(tmp_path / "out")
    assert back.partial is None and back.n == N
    tol = 1e-9
    for w in WHEELS:
        for a, b in zip(back.states[w], ref.states[w]):
            np.testing.assert_allclose(a, b, rtol=tol, atol=tol * np.max(np.abs(b)))
        u = ref.profiles[w]
        np.testing.assert_allclose(back.profiles[w], u, rtol=tol, atol=tol * np.max(np.abs(u)))
