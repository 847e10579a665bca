"""Live sensor topics (DESIGN.md "Recorded sensors of a real drive"): records <-> messages.

``replay_node`` publishes a drive's recorded sensors on ``chassis/odom``
(``nav_msgs/Odometry``), ``chassis/imu`` (``sensor_msgs/Imu``) and ``spindle/joint_states``
(``sensor_msgs/JointState``) at their own stamps (:class:`SensorPublisher`); ``vehicle_node``
collects them into records for the estimator (:class:`SensorInbox`).  Frames and units as in
the bags (:mod:`roadcalc_ros.io.sensors`).
"""
from __future__ import annotations

import struct

import numpy as np
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState

from roadcalc_ros import WHEELS
from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord, OdomRecord
from roadcalc_ros.io.sensors import euler_to_quat, quat_to_euler
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from roadcalc_ros.nodes.common import stamp_to_sec

#: sensor topics: RELIABLE + KEEP_ALL like the windows, with a deeper history: one message per
#: sensor sample (1 kHz joint states) puts many more messages in flight than the windows do;
#: with the windows' depth (1000) a burst of joint states overran the reader's history and the
#: rest came only with the reliable writer's next heartbeat
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=20000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

#: live topic (relative) -> (message type, SensorRecords attribute)
LIVE_TOPICS = {"chassis/odom": (Odometry, "odom"), "chassis/imu": (Imu, "imu"),
               "spindle/joint_states": (JointState, "joints")}


def _stamps_ns(t: np.ndarray) -> np.ndarray:
    """Exact integer ns of float stamps, as :func:`~roadcalc_ros.nodes.common.sec_to_stamp`
    rounds them."""
    return np.array([int(round(float(v) * 1e9)) for v in t], dtype=np.int64)


def _sentinels(k: int) -> np.ndarray:
    """k distinct finite doubles whose bytes occur nowhere else in a message (templates)."""
    bits = np.uint64(0x7FEC_A5A5_0000_0000) + np.arange(1, k + 1, dtype=np.uint64) * np.uint64(0x1_0001)
    return bits.view(np.float64)


_SENTINEL_SEC, _SENTINEL_NSEC = 0x5A5A_1234, 987_654_321
_U32 = struct.Struct("<I")
_D4 = struct.Struct("<4d")
_STAMP = struct.Struct("<iI")


def serialized_batch(make, rows: np.ndarray, stamps_ns: np.ndarray) -> list[bytes] | None:
    """CDR bytes of ``make(rows[i], stamps_ns[i])`` for every i (issue 12: publishing bytes
    skips rclpy's conversion of a Python message, most of a sensor message's ~80 us).

    ``make(row, stamp_ns)`` builds the message from the k float64 values of ``row`` (each
    written to one float64 field) and the stamp; everything else must not depend on the row.
    The message of sentinel values is serialised once; every message is that template with
    its stamp and floats put in place (numpy). The first, a middle and the last are checked:
    deserialised they equal the messages ``make`` builds; None when the layout is not as
    assumed (the caller publishes messages then)."""
    import sys

    from rclpy.serialization import deserialize_message, serialize_message

    n, k = rows.shape
    if n == 0 or sys.byteorder != "little":
        return None
    sent = _sentinels(k)
    tmpl = serialize_message(make(sent, _SENTINEL_SEC * 1_000_000_000 + _SENTINEL_NSEC))
    if tmpl[:2] != b"\x00\x01":              # CDR little endian
        return None

    def where(pattern: bytes) -> int | None:
        i = tmpl.find(pattern)
        return None if i < 0 or tmpl.find(pattern, i + 1) >= 0 else i

    at_stamp = where(np.array([_SENTINEL_SEC], "<i4").tobytes() + np.array([_SENTINEL_NSEC], "<u4").tobytes())
    at = [where(v.tobytes()) for v in sent.astype("<f8")]
    if at_stamp is None or None in at:
        return None
    buf = np.tile(np.frombuffer(tmpl, dtype=np.uint8), (n, 1))
    sec, nsec = np.divmod(stamps_ns, 1_000_000_000)
    buf[:, at_stamp:at_stamp + 4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    buf[:, at_stamp + 4:at_stamp + 8] = nsec.astype("<u4").view(np.uint8).reshape(n, 4)
    vals = np.ascontiguousarray(rows, dtype="<f8").view(np.uint8).reshape(n, k, 8)
    for j, a in enumerate(at):
        buf[:, a:a + 8] = vals[:, j]
    out = [r.tobytes() for r in buf]
    typ = type(make(rows[0], int(stamps_ns[0])))
    for i in sorted({0, n // 2, n - 1}):    # (not bytes: CDR's padding bytes are undefined)
        if deserialize_message(out[i], typ) != make(rows[i], int(stamps_ns[i])):
            return None
    return out


class SensorPublisher:
    """Publishes the records' messages with stamps in (t_from, t_to] (one call per window).

    Issue 12: the messages are serialised once, for the whole drive, and published as bytes
    (:func:`serialized_batch`: the same messages, less CPU per message)."""

    def __init__(self, node, records, *, imu_frame="imu_link", odom_frame="odom",
                 base_frame="base_link"):
        self.records = records
        self.frames = (imu_frame, odom_frame, base_frame)
        self.pubs = {}
        self.sent = {}
        for topic, (typ, attr) in LIVE_TOPICS.items():
            if getattr(records, attr) is not None:
                self.pubs[attr] = node.create_publisher(typ, topic, SENSOR_QOS)
                self.sent[attr] = 0
        self._q = {}
        if records.odom is not None:
            self._q["odom"] = euler_to_quat(records.odom.rpy)
        if records.imu is not None and records.imu.rpy is not None:
            self._q["imu"] = euler_to_quat(records.imu.rpy)
        self._rows = {}     # attr -> (rows, make, stamps [ns]): the messages, one builder each
        self._raw = {}
        for attr in self.pubs:
            r = getattr(records, attr)
            rows, make = getattr(self, f"_{attr}_rows")(r)
            ns = _stamps_ns(r.t)
            self._rows[attr] = (rows, make, ns)
            self._raw[attr] = serialized_batch(make, rows, ns) if len(rows) else None
        self.records_t = {attr: getattr(records, attr).t for attr in self.pubs}

    def reset(self) -> None:
        for k in self.sent:
            self.sent[k] = 0

    def skip_before(self, t0: float) -> None:
        """Start a pass at the drive time t0 (a replay with start_offset): of the older messages
        only the last one is sent (what an estimator interpolating at t0 needs)."""
        for attr in self.sent:
            r = getattr(self.records, attr)
            self.sent[attr] = max(0, int(np.searchsorted(r.t, t0 - 1e-12, side="left")) - 1)

    def publish_until(self, t_to: float | None) -> int:
        """Publish every not yet sent message with stamp <= t_to (None: all); returns count."""
        n = 0
        for attr, pub in self.pubs.items():
            r = getattr(self.records, attr)
            i0 = self.sent[attr]
            i1 = r.t.size if t_to is None else int(np.searchsorted(r.t, t_to + 1e-12, side="right"))
            raw = self._raw.get(attr)
            if raw is not None:
                if i1 > i0:
                    self.publish_many(pub, raw[i0:i1])
            else:
                rows, make, ns = self._rows[attr]
                for i in range(i0, i1):
                    pub.publish(make(rows[i], int(ns[i])))
            self.sent[attr] = max(i0, i1)
            n += max(0, i1 - i0)
        return n

    def _next_after(self, attr: str, t_last: float) -> int | None:
        """Index of the stream's next message if it has sent nothing stamped after ``t_last``
        (the last window's last sample) and has one left, else None.

        A message stamped at ``t_last`` (to 1e-12 s) does not count: the guidance row at the
        window's last sample, ``t0 + k h`` in its own arithmetic, can be an ulp later than that
        stamp, and then needs the stream's next message (without the rounding it would have
        interpolated with weight 0 to the same value, bit for bit). Issue 12: at window 10 the
        1 kHz joint states, batched with the windows, made that row - and the profile samples
        that need it - wait for the next window in ~10 % of the windows (the live one-process
        p99 of ~9.7 ms); sent when due, the message they need comes 1 ms after the window."""
        t = self.records_t[attr]
        i = self.sent[attr]
        if i >= t.size or (i > 0 and t[i - 1] > t_last + 1e-12):
            return None
        return i

    def next_due(self, t_last: float) -> float | None:
        """The stamp of the next message :meth:`publish_next_due` with this ``t_last`` would
        send once it is due (the earliest over the streams; None: none), so that a paced
        replay wakes when it is due instead of polling (issue 12)."""
        due = None
        for attr in self.pubs:
            i = self._next_after(attr, t_last)
            if i is not None:
                ti = float(self.records_t[attr][i])
                if due is None or ti < due:
                    due = ti
        return due

    def publish_next_due(self, t_last: float, t_now: float) -> int:
        """Issue 12 (paced replay, between windows): of each stream that has sent nothing
        stamped after ``t_last`` (the last window's last sample; :meth:`_next_after`), its next
        message if its stamp is <= ``t_now`` (due); returns the count."""
        n = 0
        # (joint states, IMU, odometry: the stream that wakes the vehicle - odometry with INS
        # guidance, the IMU with IMU guidance - after the ones it polls, so that their messages
        # of the same due time are queued already when it wakes)
        for attr, pub in reversed(self.pubs.items()):
            i = self._next_after(attr, t_last)
            if i is None or self.records_t[attr][i] > t_now + 1e-12:
                continue
            raw = self._raw.get(attr)
            if raw is not None:
                self.publish_many(pub, raw[i:i + 1])
            else:
                rows, make, ns = self._rows[attr]
                pub.publish(make(rows[i], int(ns[i])))
            self.sent[attr] = i + 1
            n += 1
        return n

    @staticmethod
    def publish_many(pub, items: list) -> None:
        """Publish each of ``items`` (CDR bytes) in order, one message each, as
        ``pub.publish`` does (issue 12: inside one ``with`` of the publisher's handle, without
        Publisher.publish's type dispatch per message, ~1 us of each of a drive's ~1300
        messages per second; rclpy without the raw call: Publisher.publish)."""
        handle = pub.handle
        send = getattr(handle, "publish_raw", None)
        if send is None:
            for b in items:
                pub.publish(b)
            return
        with handle:
            for b in items:
                send(b)

    # -- the float rows of each record and the message of a row (serialized_batch) ---------
    def _odom_rows(self, r: OdomRecord):
        parts = [r.position, self._q["odom"], r.linear, r.angular]
        if r.pose_cov is not None:
            parts.append(r.pose_cov)
        if r.twist_cov is not None:
            parts.append(r.twist_cov)
        rows = np.hstack([np.asarray(p, dtype=float).reshape(len(r.t), -1) for p in parts])
        pose_cov, twist_cov = r.pose_cov is not None, r.twist_cov is not None

        def make(row, ns):
            m = Odometry()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
            m.header.frame_id, m.child_frame_id = self.frames[1], self.frames[2]
            v = [float(x) for x in row]
            p, o = m.pose.pose.position, m.pose.pose.orientation
            p.x, p.y, p.z = v[0:3]
            o.x, o.y, o.z, o.w = v[3:7]
            tw = m.twist.twist
            tw.linear.x, tw.linear.y, tw.linear.z = v[7:10]
            tw.angular.x, tw.angular.y, tw.angular.z = v[10:13]
            j = 13
            if pose_cov:
                m.pose.covariance = v[j:j + 36]
                j += 36
            if twist_cov:
                m.twist.covariance = v[j:j + 36]
            return m
        return rows, make

    def _imu_rows(self, r: ImuRecord):
        has_q = r.rpy is not None
        parts = ([self._q["imu"]] if has_q else []) + [r.gyro, r.accel]
        rows = np.hstack([np.asarray(p, dtype=float).reshape(len(r.t), -1) for p in parts])

        def make(row, ns):
            m = Imu()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
            m.header.frame_id = self.frames[0]
            v = [float(x) for x in row]
            if has_q:
                o = m.orientation
                o.x, o.y, o.z, o.w = v[:4]
                v = v[4:]
            else:
                m.orientation.w = 0.0
                cov = [0.0] * 9
                cov[0] = -1.0
                m.orientation_covariance = cov
            g, a = m.angular_velocity, m.linear_acceleration
            g.x, g.y, g.z = v[0:3]
            a.x, a.y, a.z = v[3:6]
            return m
        return rows, make

    def _joints_rows(self, r: JointRecord):
        rows = np.hstack([np.asarray(r.angle, dtype=float), np.asarray(r.rate, dtype=float)])

        def make(row, ns):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
            m.name = list(WHEELS)
            v = [float(x) for x in row]
            m.position, m.velocity = v[:4], v[4:8]
            return m
        return rows, make


def _cdr_string(b: bytes, o: int) -> tuple[str, int]:
    """(string, offset after it) of a CDR string at ``o`` (aligned to 4 first)."""
    o += -o % 4
    (n,) = _U32.unpack_from(b, o)
    if n < 1 or o + 4 + n > len(b):
        raise ValueError("string out of bounds")
    return b[o + 4:o + 3 + n].decode(), o + 4 + n


def _cdr_doubles(b: bytes, o: int, n: int) -> tuple[np.ndarray, int]:
    """n float64 at ``o`` (aligned to 8 first; little endian)."""
    o += -o % 8
    if o + 8 * n > len(b):
        raise ValueError("doubles out of bounds")
    return np.frombuffer(b, dtype="<f8", count=n, offset=o), o + 8 * n


def _cdr_header(b: bytes) -> tuple[int, int, str, int]:
    """(sec, nanosec, frame_id, offset) of a std_msgs/Header at the start of the CDR body."""
    sec, nsec = _STAMP.unpack_from(b, 0)
    frame, o = _cdr_string(b, 8)
    return sec, nsec, frame, o


def parse_raw(attr: str, data: bytes):
    """Issue 12: the fields :meth:`SensorInbox.add` reads from a serialised (CDR, little
    endian) Odometry / Imu / JointState, without rclpy's conversion into a Python message
    (~25-35 us of each of a drive's ~1000 messages per second); None when the bytes are not in
    the layout expected (the caller deserialises them then). The body's offsets count from
    after the 4-byte encapsulation header (CDR alignment)."""
    if len(data) < 16 or data[:2] != b"\x00\x01":
        return None
    b = data[4:]
    try:
        sec, nsec, frame, o = _cdr_header(b)
        t = sec + nsec * 1e-9
        if attr == "joints":
            o += -o % 4
            (k,) = _U32.unpack_from(b, o)
            o += 4
            if k > 64:
                return None
            names = []
            for _ in range(k):
                s, o = _cdr_string(b, o)
                names.append(s)
            out = [t, frame, names]
            for _ in range(2):           # position, velocity
                o += -o % 4
                (m,) = _U32.unpack_from(b, o)
                o += 4
                if m > 64:
                    return None
                if m == 0:             # (its alignment: rclpy's reading, rare)
                    return None
                if m == 4:             # the usual four wheels: Python floats, no numpy
                    o += -o % 8
                    out.append(_D4.unpack_from(b, o))
                    o += 32
                else:
                    v, o = _cdr_doubles(b, o, m)
                    out.append(v)
            return out
        if attr == "imu":
            d, o = _cdr_doubles(b, o, 37)   # orientation 4 + cov 9, gyro 3 + 9, accel 3 + 9
            return [t, frame, d]
        if attr == "odom":
            child, o = _cdr_string(b, o)
            d, o = _cdr_doubles(b, o, 85)   # pose 7 + cov 36, twist 6 + cov 36
            return [t, frame, child, d]
    except (ValueError, UnicodeDecodeError, struct.error):
        return None
    return None


def raw_layout(attr: str, data: bytes):
    """Issue 12: where :func:`parse_raw` reads in these CDR bytes: ``(fixed, doubles)`` with
    ``fixed`` the byte indices (of ``data``) that decide the layout and its strings - the
    encapsulation header, every string and sequence length, every string's bytes - and
    ``doubles`` the offsets of the float64 runs parse_raw reads (joints: position and velocity,
    4 each; imu: 37; odom: 85). Another message whose ``fixed`` bytes are the same and whose
    length is the same is parsed by parse_raw at the same offsets, i.e. gives the same frames
    and names and its doubles at ``doubles`` (what :meth:`SensorInbox.add_raw_batch` reads for
    a whole batch at once). None when parse_raw would not parse it or the layout is not the
    usual one (joints: other than 4 positions and 4 velocities)."""
    if len(data) < 16 or data[:2] != b"\x00\x01":
        return None
    b = data[4:]
    spans = [(0, 4)]

    def string(o):
        o += -o % 4
        (n,) = _U32.unpack_from(b, o)
        if n < 1 or o + 4 + n > len(b):
            raise ValueError("string out of bounds")
        spans.append((4 + o, 8 + o + n))
        return o + 4 + n

    def doubles(o, n):
        o += -o % 8
        if o + 8 * n > len(b):
            raise ValueError("doubles out of bounds")
        return 4 + o, o + 8 * n

    try:
        o = string(8)
        at = []
        if attr == "joints":
            o += -o % 4
            (k,) = _U32.unpack_from(b, o)
            spans.append((4 + o, 8 + o))
            o += 4
            if k > 64:
                return None
            for _ in range(k):
                o = string(o)
            for _ in range(2):           # position, velocity
                o += -o % 4
                (m,) = _U32.unpack_from(b, o)
                spans.append((4 + o, 8 + o))
                o += 4
                if m != 4:
                    return None
                a, o = doubles(o, 4)
                at.append(a)
        elif attr == "imu":
            a, o = doubles(o, 37)
            at.append(a)
        elif attr == "odom":
            o = string(o)
            a, o = doubles(o, 85)
            at.append(a)
        else:
            return None
    except (ValueError, struct.error):
        return None
    fixed = np.concatenate([np.arange(lo, hi) for lo, hi in spans])
    return fixed, tuple(at)


class _Bulk(tuple):
    """A batch of rows of one sensor stream in :attr:`SensorInbox.rows`: the arrays that
    :meth:`SensorInbox.take` stacks, as from the rows of its messages one by one."""


class SensorInbox:
    """Collects live sensor messages; :meth:`take` returns the new ones as records (or None).

    A message that breaks the contract (frame, joint names) is reported through ``report`` and
    dropped."""

    def __init__(self, report, *, imu_frame="imu_link", odom_frame="odom", base_frame="base_link"):
        self.report = report
        self.frames = (imu_frame, odom_frame, base_frame)
        self.rows = {"odom": [], "imu": [], "joints": []}
        self.received = {"odom": 0, "imu": 0, "joints": 0}
        self._order = None
        self.last_t = {"odom": -np.inf, "imu": -np.inf, "joints": -np.inf}
        self._layout = {}     # attr -> layout of an accepted message (add_raw_batch)

    def add(self, attr: str, msg) -> None:
        if attr == "odom":
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            tw = msg.twist.twist
            self._add(attr, [stamp_to_sec(msg.header.stamp), msg.header.frame_id,
                             msg.child_frame_id,
                             [p.x, p.y, p.z, o.x, o.y, o.z, o.w] + list(msg.pose.covariance)
                             + [tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x,
                                tw.angular.y, tw.angular.z] + list(msg.twist.covariance)])
        elif attr == "imu":
            o, g, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
            self._add(attr, [stamp_to_sec(msg.header.stamp), msg.header.frame_id,
                             [o.x, o.y, o.z, o.w, msg.orientation_covariance[0], 0, 0, 0, 0, 0,
                              0, 0, 0, g.x, g.y, g.z, 0, 0, 0, 0, 0, 0, 0, 0, 0, a.x, a.y, a.z]])
        else:
            self._add(attr, [stamp_to_sec(msg.header.stamp), msg.header.frame_id,
                             list(msg.name), msg.position, msg.velocity])

    def add_raw(self, attr: str, data: bytes) -> bool:
        """:meth:`add` of a serialised message (issue 12: :func:`parse_raw`); False when the
        bytes are not in the expected layout (nothing added: deserialise and :meth:`add`)."""
        f = parse_raw(attr, data)
        if f is None:
            return False
        if attr == "odom":
            f[3] = f[3].tolist()
        elif attr == "imu":
            f[2] = f[2].tolist()
        self._add(attr, f)
        return True

    def add_raw_batch(self, attr: str, batch: list, refused=None) -> None:
        """:meth:`add_raw` of each of the CDR byte strings in ``batch``, in order (what a raw
        subscription had queued), with ``refused(data)`` called in its place for one that
        add_raw refuses (default: deserialised and :meth:`add`).

        Issue 12: the batch is read at once (numpy, no Python per message) when every message
        has the layout of one the inbox accepted before (:func:`raw_layout`: the same length,
        frames, names and sequence lengths; the replay's messages all have), and its stamps
        increase; otherwise, and for the first message of a layout, one by one. Either way the
        rows, reports and counts are those of add_raw message by message."""
        i = 0
        n = len(batch)
        while i < n:
            if self._bulk(attr, batch, i):
                return
            data = batch[i]
            i += 1
            before = len(self.rows[attr])
            if not self.add_raw(attr, data):
                (refused or self._deserialise_add)(attr, data)
            elif len(self.rows[attr]) > before and type(data) is bytes:   # accepted: its layout
                lay = raw_layout(attr, data)
                if lay is not None:
                    fixed, at = lay
                    tmpl = np.frombuffer(data, dtype=np.uint8)
                    perm = self._order[1] if attr == "joints" else None   # its joint order
                    self._layout[attr] = (len(data), fixed, tmpl[fixed].copy(), at, perm)

    def _deserialise_add(self, attr: str, data: bytes) -> None:
        from rclpy.serialization import deserialize_message
        typ = next(t for t, a in LIVE_TOPICS.values() if a == attr)
        self.add(attr, deserialize_message(data, typ))

    def _bulk(self, attr: str, batch: list, i: int) -> bool:
        """Rows of batch[i:] at once (:meth:`add_raw_batch`), or False (nothing added)."""
        lay = self._layout.get(attr)
        n = len(batch) - i
        if lay is None or n < 2:
            return False
        size, fixed, want, at, perm = lay
        part = batch[i:] if i else batch
        # every one bytes of the layout's length (checked in C: map/set, no Python per message)
        if set(map(type, part)) != {bytes} or set(map(len, part)) != {size}:
            return False
        a = np.frombuffer(b"".join(part), dtype=np.uint8).reshape(n, size)
        if not (a[:, fixed] == want).all():
            return False
        sec = a[:, 4:8].view("<i4")[:, 0]
        nsec = a[:, 8:12].view("<u4")[:, 0]
        t = sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9     # = stamp_to_sec's
        if not t[0] > self.last_t[attr] or (n > 1 and not (t[1:] > t[:-1]).all()):
            return False                       # reported one by one
        if attr == "joints":
            p = a[:, at[0]:at[0] + 32].view("<f8")
            v = a[:, at[1]:at[1] + 32].view("<f8")
            self.rows[attr].append(_Bulk((np.column_stack((t, p[:, perm], v[:, perm])),)))
        elif attr == "imu":
            d = a[:, at[0]:at[0] + 8 * 37].view("<f8")
            self.rows[attr].append(_Bulk((np.column_stack(
                (t, d[:, 13:16], d[:, 25:28], d[:, 0:4], d[:, 4] != -1.0)).astype(float),)))
        else:
            d = a[:, at[0]:at[0] + 8 * 85].view("<f8")
            self.rows[attr].append(_Bulk((np.column_stack((t, d[:, 0:7], d[:, 43:49])),
                                          d[:, 7:43].copy(), d[:, 49:85].copy())))
        self.received[attr] += n
        self.last_t[attr] = float(t[-1])
        return True

    def _add(self, attr: str, f: list) -> None:
        """One message's fields: [t, frame_id, ...]; odom: child_frame_id, the 85 doubles of
        pose (position, orientation, covariance) and twist (linear, angular, covariance); imu:
        the 37 doubles (orientation, its covariance, angular velocity, its covariance, linear
        acceleration, ...: only the first of each covariance is read); joints: names,
        positions, velocities."""
        t = f[0]
        n = self.received[attr]
        self.received[attr] += 1
        if t <= self.last_t[attr]:
            self.report(f"{attr}: message {n} at t = {t:.6f} s not after the previous one; dropped")
            return
        if attr == "odom":
            frame, child, d = f[1], f[2], f[3]
            if frame != self.frames[1] or child != self.frames[2]:
                self.report(f"chassis/odom message {n}: frames {frame!r} -> "
                            f"{child!r}, expected {self.frames[1]!r} -> "
                            f"{self.frames[2]!r}; dropped")
                return
            row = [t] + d[0:7] + d[43:49]
            self.rows["odom"].append((row, d[7:43], d[49:85]))
        elif attr == "imu":
            frame, d = f[1], f[2]
            if frame != self.frames[0]:
                self.report(f"chassis/imu message {n}: frame {frame!r}, expected "
                            f"{self.frames[0]!r}; dropped")
                return
            has_q = d[4] != -1.0
            self.rows["imu"].append([t] + d[13:16] + d[25:28] + d[0:4] + [has_q])
        else:
            names, position, velocity = f[2], f[3], f[4]
            if self._order is None or self._order[0] != names:
                if sorted(names) != sorted(WHEELS):
                    self.report(f"spindle/joint_states message {n}: joint names {names}, expected "
                                f"fl, fr, rl, rr; dropped")
                    return
                self._order = (names, [names.index(w) for w in WHEELS])
            k = self._order[1]
            if len(position) != 4 or len(velocity) != 4:
                self.report(f"spindle/joint_states message {n}: {len(position)} positions, "
                            f"{len(velocity)} velocities for 4 names; dropped")
                return
            if type(position) is tuple and type(velocity) is tuple:    # add_raw: floats
                self.rows["joints"].append([t] + [position[i] for i in k]
                                           + [velocity[i] for i in k])
            else:
                pos, vel = np.asarray(position), np.asarray(velocity)
                self.rows["joints"].append(np.concatenate(([t], pos[k], vel[k])))
        self.last_t[attr] = t

    def take(self, imu_rpy: bool = True):
        """(odom, imu, joints) records of the messages added since the last call (or None);
        ``imu_rpy=False``: the IMU record without its orientation (``rpy`` None: the guidance
        reads the gyro and accelerometer only; issue 12, one conversion less per push)."""
        out = []
        for attr in ("odom", "imu", "joints"):
            rows = self.rows[attr]
            self.rows[attr] = []
            if not rows:
                out.append(None)
                continue
            if attr == "odom":
                a, pc, tc = self._stacked(attr, rows)
                out.append(OdomRecord(t=a[:, 0], position=a[:, 1:4], rpy=quat_to_euler(a[:, 4:8]),
                                      linear=a[:, 8:11], angular=a[:, 11:14],
                                      pose_cov=pc, twist_cov=tc))
            elif attr == "imu":
                (a,) = self._stacked(attr, rows)
                rpy = quat_to_euler(a[:, 7:11]) if imu_rpy and a[:, 11].all() else None
                out.append(ImuRecord(t=a[:, 0], gyro=a[:, 1:4], accel=a[:, 4:7], rpy=rpy))
            else:
                (a,) = self._stacked(attr, rows)
                out.append(JointRecord(t=a[:, 0], angle=a[:, 1:5], rate=a[:, 5:9]))
        return tuple(out)

    @staticmethod
    def _arrays(attr: str, rows: list) -> tuple:
        """The arrays of rows added one by one (what take reads)."""
        if attr == "odom":
            return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                    np.array([r[2] for r in rows]))
        if attr == "imu":
            return (np.array(rows, dtype=float),)
        return (np.array(rows),)

    def _stacked(self, attr: str, rows: list) -> tuple:
        """The arrays of every row in ``rows``: one by one (_add) and batches (_Bulk) alike."""
        if not any(type(r) is _Bulk for r in rows):
            return self._arrays(attr, rows)
        parts, run = [], []
        for r in rows:
            if type(r) is _Bulk:
                if run:
                    parts.append(self._arrays(attr, run))
                    run = []
                parts.append(r)
            else:
                run.append(r)
        if run:
            parts.append(self._arrays(attr, run))
        if len(parts) == 1:
            return tuple(parts[0])
        return tuple(np.concatenate(x) for x in zip(*parts))

    def reset(self) -> None:
        for k in self.rows:
            self.rows[k] = []
            self.last_t[k] = -np.inf
