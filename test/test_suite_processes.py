"""Issue 5, point 5: replay_node, vehicle_node, four inversion_nodes and recorder_node as seven
separate processes, found the way `ros2 run` finds them, replaying the reference drive in burst
mode and at real time: the output bag equals the offline two-step result."""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.core.method.twostep import two_step
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.inputs import load_reference, load_two_step_config
from test_processes import finish, ros2_run_argv, start

pytestmark = [pytest.mark.dds, pytest.mark.processes]
SPAN = 1.0  # s at the end of the reference drive (see test_suite.py for why the end)


@pytest.fixture(scope="module")
def offline(ref_bag):
    d = read_drive(ref_bag)
    i0 = d.n - int(round(SPAN / d.sample_period))
    res = two_step(load_two_step_config("ref"), d.t[i0:], d.wrench_array()[:, i0:],
                   reference=load_reference(ref_bag))
    return d, i0, res


@pytest.fixture
def env(tmp_path):
    e = dict(os.environ)
    e["AMENT_PREFIX_PATH"] = e.get("AMENT_PREFIX_PATH") or sys.prefix
    e["ROS_LOG_DIR"] = str(tmp_path / "roslog")
    return e


@pytest.mark.parametrize("rate", [0.0, 1.0])
def test_seven_processes_reproduce_offline(ref_bag, offline, tmp_path, env, rate):
    d, i0, ref = offline
    out = tmp_path / "out"
    ns = ["-r", f"__ns:=/procs_{os.getpid()}_{int(rate)}"]
    topics = [f"spindle/{w}/{k}_window" for k in ("wrench", "state") for w in WHEELS] + \
             [f"road/{w}/profile_window" for w in WHEELS]
    procs = [start(ros2_run_argv("recorder_node", *ns, "-p", f"output:={out}",
                                 "-p", f"topics:=[{','.join(topics)}]"), env),
             start(ros2_run_argv("vehicle_node", *ns, "-p", f"reference_bag:={ref_bag}",
                                   "-p", "guide:=truth"), env)]
    procs += [start(ros2_run_argv("inversion_node", *ns, "-r", f"__node:=inversion_{w}",
                                  "-p", f"wheel:={w}"), env) for w in WHEELS]
    offset = float(d.t[i0] - d.t[0])
    replay = start(ros2_run_argv("replay_node", *ns, "-p", f"bag:={ref_bag}", "-p", "window:=50",
                                 "-p", "sensors:=false",
                                 "-p", f"rate:={rate}", "-p", f"start_offset:={offset}",
                                 "-p", "wait_for_subscribers:=3", "-p", "wait_for_consumers:=6",
                                 "-p", "start_delay:=1.5",
                                 "-p", "pace:=6", "-p", "wait_timeout:=180.0"), env)
    try:
        rc, _, err = finish(replay, timeout=300)
        assert rc == 0, err
        rc, _, err = finish(procs[0], timeout=60)
        assert rc == 0, err
    finally:
        for p in procs[1:]:
            p.terminate()
        for p in procs[1:]:
            finish(p, timeout=30)
    back = read_drive(out)
    assert back.partial is None, back.partial
    np.testing.assert_array_equal(back.stamps_ns, d.stamps_ns[i0:])
    for j, w in enumerate(WHEELS):
        np.testing.assert_array_equal(back.wrench[w], d.wrench[w][i0:])
        np.testing.assert_allclose(back.states[w][0], ref.pos[j], rtol=1e-9, atol=1e-9)
        u = ref.u[j]
        np.testing.assert_allclose(back.profiles[w], u, rtol=1e-9, atol=1e-9 * np.abs(u).max())


def test_pipeline_executable(ref_bag, offline, tmp_path, env):
    """The composed `pipeline` executable (one process) gives the same bag."""
    d, i0, ref = offline
    out = tmp_path / "pipe"
    offset = float(d.t[i0] - d.t[0])
    rc, _, err = finish(start(ros2_run_argv("pipeline", "-r", f"__ns:=/pipe_{os.getpid()}",
                                            "-p", f"bag:={ref_bag}", "-p", f"output:={out}",
                                            "-p", "rate:=0.0", "-p", f"start_offset:={offset}",
                                            "-p", "guide:=truth"), env),
                        timeout=300)
    assert rc == 0, err
    back = read_drive(out)
    assert back.partial is None
    for j, w in enumerate(WHEELS):
        u = ref.u[j]
        np.testing.assert_allclose(back.profiles[w], u, rtol=1e-9, atol=1e-9 * np.abs(u).max())
