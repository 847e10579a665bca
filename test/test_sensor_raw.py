"""replay_node's sensor messages published as serialised bytes (issue 12,
``nodes.sensors.serialized_batch``): deserialised, every one equals the message the replay
published before (bytes differ only in CDR padding, which rclpy leaves undefined)."""
from __future__ import annotations

import numpy as np
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.sensors import read_sensors
from roadcalc_ros.nodes.sensors import SensorPublisher, serialized_batch


def test_every_sensor_message_equals_rclpy_serialisation(ros_context, ref_bag):
    d = read_drive(ref_bag)
    records, _ = read_sensors(ref_bag, t=d.t, wrench=d.wrench_array())
    node = rclpy.create_node("raw_probe", context=ros_context)
    try:
        pub = SensorPublisher(node, records)
        assert set(pub._raw) == {"odom", "imu", "joints"}
        for attr, raw in pub._raw.items():
            r = getattr(records, attr)
            assert raw is not None and len(raw) == r.t.size
            build = getattr(pub, f"_{attr}")
            typ = type(build(r, 0))
            for i in range(r.t.size):
                want = build(r, i)
                assert deserialize_message(raw[i], typ) == want, (attr, i)
                assert len(raw[i]) == len(serialize_message(want)), (attr, i)
    finally:
        node.destroy_node()


def test_layout_not_as_assumed_gives_none():
    """A value that does not reach its own float64 field (here: two values into one field):
    no template, the caller publishes messages."""
    def make(row, ns):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
        m.position = [float(row[0])]         # row[1] is dropped
        return m
    rows = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert serialized_batch(make, rows, np.array([0, 1_000_000], dtype=np.int64)) is None

    def good(row, ns):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
        m.position = [float(v) for v in row]
        return m
    out = serialized_batch(good, rows, np.array([5, 1_000_000_007], dtype=np.int64))
    assert [deserialize_message(b, JointState) for b in out] == \
        [good(rows[i], s) for i, s in enumerate((5, 1_000_000_007))]
