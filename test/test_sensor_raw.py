"""replay_node's sensor messages published as serialised bytes (issue 12,
``nodes.sensors.serialized_batch``): deserialised, every one equals the message the replay
published before (bytes differ only in CDR padding, which rclpy leaves undefined)."""
from __future__ import annotations

import numpy as np
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.sensors import read_sensors
from roadcalc_ros.nodes.common import sec_to_stamp
from roadcalc_ros.nodes.sensors import SensorPublisher, euler_to_quat, serialized_batch


def _stamp(m, t):
    sec_to_stamp(float(t), m.header.stamp)
    return m


def _ref_odom(r, i, q):
    """The Odometry message the replay published before (per sample, from the record; q: the
    record's quaternions)."""
    m = _stamp(Odometry(), r.t[i])
    m.header.frame_id, m.child_frame_id = "odom", "base_link"
    p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    p.x, p.y, p.z = (float(v) for v in r.position[i])
    o.x, o.y, o.z, o.w = (float(v) for v in q[i])
    tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in r.linear[i])
    tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in r.angular[i])
    if r.pose_cov is not None:
        m.pose.covariance = r.pose_cov[i].tolist()
    if r.twist_cov is not None:
        m.twist.covariance = r.twist_cov[i].tolist()
    return m


def _ref_imu(r, i, q):
    """The Imu message the replay published before: no orientation (covariance[0] = -1)
    unless the record has one."""
    m = _stamp(Imu(), r.t[i])
    m.header.frame_id = "imu_link"
    if r.rpy is None:
        m.orientation.w = 0.0
        m.orientation_covariance = [-1.0] + [0.0] * 8
    else:
        o = m.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q[i])
    g, a = m.angular_velocity, m.linear_acceleration
    g.x, g.y, g.z = (float(v) for v in r.gyro[i])
    a.x, a.y, a.z = (float(v) for v in r.accel[i])
    return m


def _ref_joints(r, i, q):
    m = _stamp(JointState(), r.t[i])
    m.name = list(WHEELS)
    m.position, m.velocity = r.angle[i].tolist(), r.rate[i].tolist()
    return m


REFERENCE = {"odom": _ref_odom, "imu": _ref_imu, "joints": _ref_joints}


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
            q = euler_to_quat(r.rpy) if getattr(r, "rpy", None) is not None else None
            build = REFERENCE[attr]
            typ = type(build(r, 0, q))
            for i in range(r.t.size):
                want = build(r, i, q)
                rows, make, ns = pub._rows[attr]      # what the fallback publishes
                assert make(rows[i], int(ns[i])) == want, (attr, i)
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
