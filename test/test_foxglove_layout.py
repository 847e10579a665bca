"""config/foxglove/drive.json: every panel of the tabs exists, and every plot path names a topic
of the contract and resolves through its message definition to a number -- and to the data of a
bag written by the suite (wrenches, profiles, states, joint states, IMU)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.io import exchange
from roadcalc_ros.io.bags import (PROFILE_TYPE, STATE_TYPE, WRENCH_TYPE, BagWriter,
                                  read_topic_arrays, typestore)
from rosbags.interfaces import Nodetype

LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove" / "drive.json"
#: DESIGN.md topics -> types
TOPICS = {**{f"/spindle/{w}/wrench": WRENCH_TYPE for w in WHEELS},
          **{f"/spindle/{w}/state": STATE_TYPE for w in WHEELS},
          **{f"/road/{w}/profile": PROFILE_TYPE for w in WHEELS},
          exchange.JOINT_TOPIC: exchange.JOINT_TYPE, exchange.IMU_TOPIC: exchange.IMU_TYPE,
          "/chassis/odom": "nav_msgs/msg/Odometry"}
NUMERIC = {"float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}


def layout():
    return json.loads(LAYOUT.read_text())


def panel_ids(node):
    if isinstance(node, str):
        return [node]
    return panel_ids(node["first"]) + panel_ids(node["second"])


def plot_paths():
    return [(pid, p["value"]) for pid, cfg in layout()["configById"].items() if pid.startswith("Plot!")
            for p in cfg["paths"]]


def split(path):
    """'/road/fl/profile.displacement[2]' -> ('/road/fl/profile', [('displacement', 2)])."""
    topic, _, rest = path.partition(".")
    fields = []
    for part in rest.split("."):
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?", part)
        assert m, (path, part)
        fields.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return topic, fields


def test_tabs_reference_existing_panels_and_every_panel_is_shown():
    lay = layout()
    cfg = lay["configById"]
    root = cfg[lay["layout"]]
    shown = [pid for tab in root["tabs"] for pid in panel_ids(tab["layout"])]
    assert sorted(shown) == sorted(pid for pid in cfg if pid != lay["layout"])
    assert len(shown) == len(set(shown))
    assert [t["title"] for t in root["tabs"]] == ["Forces", "Moments", "Road profiles", "Spindle motion",
                                                   "Chassis sensors"]
    for pid in shown:
        assert pid.startswith("Plot!") and cfg[pid]["paths"], pid
        assert all(p["timestampMethod"] == "headerStamp" for p in cfg[pid]["paths"])


@pytest.mark.parametrize("pid, path", plot_paths())
def test_plot_path_resolves_against_the_message_definition(pid, path):
    store = typestore()
    topic, fields = split(path)
    assert topic in TOPICS, f"{pid}: {topic} is not a topic of the contract"
    msgtype = TOPICS[topic]
    for i, (name, index) in enumerate(fields):
        defs = dict(store.fielddefs[msgtype][1])
        assert name in defs, f"{pid}: {path}: {msgtype} has no field {name!r} ({', '.join(defs)})"
        node, detail = defs[name]
        last = i == len(fields) - 1
        if node == Nodetype.NAME:
            assert index is None and not last, f"{pid}: {path}: {name} is a message, not a number"
            msgtype = detail
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            sub, count = detail
            assert index is not None and last and sub[0] == Nodetype.BASE and sub[1][0] in NUMERIC, path
            if node == Nodetype.ARRAY:
                assert index < count, f"{pid}: {path}: index {index} beyond {count}"
            else:   # joint states: one entry per wheel, written in WHEELS order
                assert topic == exchange.JOINT_TOPIC and index < len(WHEELS)
        else:
            assert last and index is None and detail[0] in NUMERIC, f"{pid}: {path}: not a number"


def test_paths_give_the_data_of_a_suite_bag(tmp_path):
    """The paths read the values the suite writes (odometry comes from io.sensors, not here)."""
    from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord
    n = 50
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(0)
    W, U, P, V, A = (rng.standard_normal((4, n, 6)) for _ in range(5))
    angle, rate = rng.standard_normal((n, 4)), rng.standard_normal((n, 4))
    gyro, accel = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    bag = tmp_path / "bag"
    with BagWriter(bag) as bw:
        bw.write_wrenches(t, W)
        bw.write_profiles(t, U)
        bw.write_states(t, P, V, A)
        exchange.write_joint_states(bw, JointRecord(t, angle, rate))
        exchange.write_imu(bw, ImuRecord(t, gyro, accel))
    expected = {}
    for j, w in enumerate(WHEELS):
        for c, comp in enumerate("xyz"):
            expected[f"/spindle/{w}/wrench.wrench.force.{comp}"] = W[j, :, c]
            expected[f"/spindle/{w}/wrench.wrench.torque.{comp}"] = W[j, :, 3 + c]
        for k in range(6):
            expected[f"/road/{w}/profile.displacement[{k}]"] = U[j, :, k]
            expected[f"/spindle/{w}/state.position[{k}]"] = P[j, :, k]
            expected[f"/spindle/{w}/state.acceleration[{k}]"] = A[j, :, k]
        expected[f"/spindle/joint_states.velocity[{j}]"] = rate[:, j]
    for c, comp in enumerate("xyz"):
        expected[f"/chassis/imu.linear_acceleration.{comp}"] = accel[:, c]
        expected[f"/chassis/imu.angular_velocity.{comp}"] = gyro[:, c]
    checked = 0
    for pid, path in plot_paths():
        topic, fields = split(path)
        if topic == "/chassis/odom":
            continue
        _, f = read_topic_arrays(bag, topic)
        key = ".".join(name for name, _ in fields)
        got = np.asarray(f[key])
        if fields[-1][1] is not None:
            got = got[:, fields[-1][1]]
        np.testing.assert_array_equal(got, expected[path], err_msg=f"{pid}: {path}")
        checked += 1
    assert checked == sum(1 for _, p in plot_paths() if not p.startswith("/chassis/odom"))
