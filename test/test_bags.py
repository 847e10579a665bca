"""Tests of roadcalc_ros.io.bags: round trips read back three ways, and every failure path.

References
----------
- Bag layout and units: /work/shared/DESIGN.md ("Bags", "Messages").
- CDR float64 is IEEE 754 binary64 copied byte for byte (OMG DDS-XTypes 1.3, §7.4.3), so
  values round-trip exactly; stamps are integer ns, rounded to the nearest ns on writing, so
  a float time round-trips to within 0.5 ns (plus the float64 spacing of t, ~2e-16 t).
- Round-trip pattern: rosbags tests/rosbags/rosbag2/test_roundtrip.py (write in tmp_path, read
  back); counts asserted as in ros2/rosbag2 rosbag2_py/test/resources.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from roadcalc_ros.io import bags
from roadcalc_ros.io.bags import (
    PARTIAL_KEY,
    PROFILE_TYPE,
    STATE_TYPE,
    WHEELS,
    WRENCH_TYPE,
    BagError,
    BagWriter,
    profile_topic,
    read_drive,
    read_topic_arrays,
    state_topic,
    wrench_topic,
)

# mcap_ros2.reader and its lark parser warn about their own deprecated imports
pytestmark = [
    pytest.mark.filterwarnings("ignore::DeprecationWarning:mcap_ros2.*"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning:lark.*"),
]

REPO = Path(__file__).resolve().parents[1]
N = 300
DT = 1e-3
T0 = 12.3456789  # s, a start that is not a whole second


def _times(n=N, t0=T0, dt=DT):
    return t0 + dt * np.arange(n)


def _vec(seed, n=N):
    """Deterministic per-wheel (n, 6) arrays with a different scale per channel."""
    rng = np.random.default_rng(seed)
    scale = np.array([1e3, 1e3, 4e3, 1e2, 5e2, 1e2])
    return {w: rng.standard_normal((n, 6)) * scale for w in WHEELS}


def _full_bag(path, n=N):
    t = _times(n)
    wr, p, v, a, u = (_vec(s, n) for s in range(5))
    with BagWriter(path) as bw:
        bw.write_wrenches(t, wr)
        bw.write_states(t, p, v, a)
        bw.write_profiles(t, u)
    return t, wr, (p, v, a), u


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------
def test_roundtrip_read_drive(tmp_path):
    bag = tmp_path / "drive"
    t, wr, (p, v, a), u = _full_bag(bag)
    drive = read_drive(bag)
    assert drive.n == N
    # stamps: nearest ns -> |t_read - t| <= 0.5 ns + float spacing
    assert np.max(np.abs(drive.t - t)) <= 0.5e-9 + 4 * np.spacing(t[-1])
    assert drive.sample_period == pytest.approx(DT, rel=1e-9)
    assert drive.partial is None
    for w in WHEELS:
        np.testing.assert_array_equal(drive.wrench[w], wr[w])  # CDR float64 is exact
        for got, ref in zip(drive.states[w], (p[w], v[w], a[w])):
            np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(drive.profiles[w], u[w])
    arr = drive.wrench_array()
    assert arr.shape == (4, N, 6)
    np.testing.assert_array_equal(arr[3], wr["rr"])
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 12 * N
    counts = {x["topic_metadata"]["name"]: x["message_count"] for x in meta["topics_with_message_count"]}
    assert counts == {tp(w): N for w in WHEELS for tp in (wrench_topic, state_topic, profile_topic)}


def test_stamp_rounding_to_nearest_ns(tmp_path):
    # 0.4 ns rounds down, 0.6 ns up; a float t of 3.0000000006 is within 1e-15 s of the decimal
    t = np.array([0.0000000004, 1.0, 2.0000000006, 3.999999999, 4.9999999996])
    bag = tmp_path / "b"
    with BagWriter(bag) as bw:
        bw.write_samples("/truth/stamps", "geometry_msgs/msg/PointStamped", t, {})
    from mcap.reader import make_reader

    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import PointStamped

    with open(next(bag.glob("*.mcap")), "rb") as f:
        msgs = [(m.log_time, deserialize_message(m.data, PointStamped)) for _, _, m in make_reader(f).iter_messages()]
    got = [(s.header.stamp.sec, s.header.stamp.nanosec) for _, s in msgs]
    assert got == [(0, 0), (1, 0), (2, 1), (3, 999999999), (5, 0)]
    assert [lt for lt, _ in msgs] == [0, 1_000_000_000, 2_000_000_001, 3_999_999_999, 5_000_000_000]


def _read_mcap_ros2(bag, topic):
    from mcap_ros2.reader import read_ros2_messages

    return list(read_ros2_messages(str(next(bag.glob("*.mcap"))), topics=[topic]))


def _read_raw_mcap(bag, topic):
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        # validate_crcs: the chunks carry CRC-32s (BagWriter) and they are right
        return [(m.log_time, m.data) for _, ch, m in make_reader(f, validate_crcs=True).iter_messages(topics=[topic])]


def _stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@pytest.mark.parametrize("kind", ["wrench", "state", "profile"])
def test_three_way_readback(tmp_path, kind):
    """Every message type written is readable by rosbags, mcap_ros2 and rclpy.serialization."""
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import WrenchStamped
    from roadcalc_ros.msg import RoadProfile, SpindleState
    from rosbags.rosbag2 import Reader

    bag = tmp_path / kind
    t, wr, (p, v, a), u = _full_bag(bag, n=50)
    ns = bags._seconds_to_ns(t)
    w = "rl"
    topic, msgtype, cls = {
        "wrench": (wrench_topic(w), WRENCH_TYPE, WrenchStamped),
        "state": (state_topic(w), STATE_TYPE, SpindleState),
        "profile": (profile_topic(w), PROFILE_TYPE, RoadProfile),
    }[kind]

    def values(m):
        if kind == "wrench":
            f, q = m.wrench.force, m.wrench.torque
            return [np.array([f.x, f.y, f.z, q.x, q.y, q.z])]
        if kind == "state":
            return [np.asarray(m.position), np.asarray(m.velocity), np.asarray(m.acceleration)]
        return [np.asarray(m.displacement)]

    refs = {"wrench": [wr[w]], "state": [p[w], v[w], a[w]], "profile": [u[w]]}[kind]

    def check(msgs):
        assert len(msgs) == 50
        for i, m in enumerate(msgs):
            assert _stamp_ns(m.header) == ns[i]
            assert m.header.frame_id == f"{w}_spindle"
            if kind != "wrench":
                assert m.wheel == w
            for got, ref in zip(values(m), refs):
                np.testing.assert_array_equal(got, ref[i])

    # 1. rosbags
    store = bags.typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns[0].msgtype == msgtype
        check([store.deserialize_cdr(raw, msgtype) for _, _, raw in reader.messages(connections=conns)])
    # 2. mcap + mcap_ros2 (decodes with the schema text stored in the file)
    dec = _read_mcap_ros2(bag, topic)
    assert all(d.schema.name == msgtype for d in dec)
    check([d.ros_msg for d in dec])
    # 3. rclpy.serialization with the generated classes
    raws = _read_raw_mcap(bag, topic)
    assert [lt for lt, _ in raws] == ns.tolist()  # log time = stamp
    check([deserialize_message(raw, cls) for _, raw in raws])


def test_type_hashes_match_generated_package():
    """RIHS01 hashes of the registered types equal those rosidl generated (installed json)."""
    share = Path(sys.prefix) / "share" / "roadcalc_ros" / "msg"
    store = bags.typestore()
    for name in ("SpindleState", "RoadProfile", "WrenchWindow", "SpindleStateWindow", "RoadProfileWindow"):
        desc = json.loads((share / f"{name}.json").read_text())
        assert store.hash_rihs01(f"roadcalc_ros/msg/{name}") == desc["type_hashes"][0]["hash_string"]


def test_generic_samples_roundtrip_three_ways(tmp_path):
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import PointStamped
    from std_msgs.msg import Float64MultiArray

    bag = tmp_path / "truth"
    t = _times(40)
    z = np.sin(t)
    data = np.arange(40 * 3, dtype=float).reshape(40, 3)
    with BagWriter(bag) as bw:
        bw.write_samples("/truth/fl/road_height", "geometry_msgs/msg/PointStamped", t,
                         {"header.frame_id": "road", "point.x": t * 10.0, "point.z": z})
        bw.write_samples("/truth/chassis", "std_msgs/msg/Float64MultiArray", t[:20], {"data": data[:20]})
        bw.append_samples("/truth/chassis", "std_msgs/msg/Float64MultiArray", t[20:], {"data": data[20:]})
    tt, f = read_topic_arrays(bag, "/truth/fl/road_height", msgtype="geometry_msgs/msg/PointStamped")
    assert np.max(np.abs(tt - t)) < 1e-9
    np.testing.assert_array_equal(f["point.z"], z)
    np.testing.assert_array_equal(f["point.x"], t * 10.0)
    np.testing.assert_array_equal(f["point.y"], 0.0)
    assert set(f["header.frame_id"]) == {"road"}
    tt, f = read_topic_arrays(bag, "/truth/chassis")  # no header: t is the log time
    assert np.max(np.abs(tt - t)) < 1e-9
    np.testing.assert_array_equal(f["data"], data)
    dec = _read_mcap_ros2(bag, "/truth/fl/road_height")
    np.testing.assert_array_equal([d.ros_msg.point.z for d in dec], z)
    raws = _read_raw_mcap(bag, "/truth/chassis")
    np.testing.assert_array_equal([deserialize_message(r, Float64MultiArray).data for _, r in raws], data)
    raws = _read_raw_mcap(bag, "/truth/fl/road_height")
    assert deserialize_message(raws[3][1], PointStamped).point.z == z[3]


@pytest.mark.parametrize("name,arrays", [
    ("WrenchWindow", ("wrench",)),
    ("SpindleStateWindow", ("position", "velocity", "acceleration")),
    ("RoadProfileWindow", ("displacement",)),
])
def test_window_types_roundtrip_three_ways(tmp_path, name, arrays):
    """The window types (float64[] sequences of 6N values) through write_samples, read back by
    read_topic_arrays (rosbags), mcap_ros2 and rclpy with the generated classes."""
    import roadcalc_ros.msg as generated
    from rclpy.serialization import deserialize_message

    msgtype = f"roadcalc_ros/msg/{name}"
    topic = "/spindle/fr/window"
    bag = tmp_path / "win"
    t = _times(5, dt=7 * DT)  # 5 windows of 7 samples
    rng = np.random.default_rng(7)
    data = {a: rng.standard_normal((5, 42)) for a in arrays}
    fields = {"header.frame_id": "fr_spindle", "wheel": "fr", "first_sample": np.arange(5) * 7,
              "sample_period": DT, "final": np.arange(5) == 4, **data}
    with BagWriter(bag) as bw:
        bw.write_samples(topic, msgtype, t, fields)
    tt, f = read_topic_arrays(bag, topic, msgtype=msgtype)
    assert np.max(np.abs(tt - t)) < 1e-9
    np.testing.assert_array_equal(f["first_sample"], [0, 7, 14, 21, 28])
    np.testing.assert_array_equal(f["final"], [False, False, False, False, True])
    assert set(f["wheel"]) == {"fr"} and set(f["sample_period"]) == {DT}
    for a in arrays:
        np.testing.assert_array_equal(f[a], data[a])
    dec = _read_mcap_ros2(bag, topic)
    cls = getattr(generated, name)
    raws = _read_raw_mcap(bag, topic)
    for i in range(5):
        m2, m3 = dec[i].ros_msg, deserialize_message(raws[i][1], cls)
        for m in (m2, m3):
            assert m.first_sample == 7 * i and m.final == (i == 4) and m.wheel == "fr"
            assert _stamp_ns(m.header) == bags._seconds_to_ns(t)[i]
            for a in arrays:
                np.testing.assert_array_equal(np.asarray(getattr(m, a)), data[a][i])


def test_append_windows_equals_write(tmp_path):
    """A recorder appending windows per wheel writes the same drive as one write_* call."""
    t = _times()
    wr, p, v, a, u = (_vec(s) for s in range(5))
    bag = tmp_path / "rec"
    with BagWriter(bag) as bw:
        for start in range(0, N, 7):  # windows of 7, the wheels interleaved
            sl = slice(start, start + 7)
            for w in WHEELS:
                bw.append_wrenches(w, t[sl], wr[w][sl])
                bw.append_states(w, t[sl], p[w][sl], v[w][sl], a[w][sl])
                bw.append_profiles(w, t[sl], u[w][sl])
        assert bw.message_counts()[wrench_topic("fr")] == N
    drive = read_drive(bag)
    for w in WHEELS:
        np.testing.assert_array_equal(drive.wrench[w], wr[w])
        np.testing.assert_array_equal(drive.states[w][1], v[w])
        np.testing.assert_array_equal(drive.profiles[w], u[w])


def test_array_input_and_profile_only_bag(tmp_path):
    bag = tmp_path / "profiles"
    t = _times()
    u = np.stack([_vec(9)[w] for w in WHEELS])  # (4, n, 6)
    with BagWriter(bag) as bw:
        bw.write_profiles(t, u)
    with pytest.raises(BagError, match=r"topic /spindle/fl/wrench missing"):
        read_drive(bag)
    drive = read_drive(bag, require_wrench=False)
    assert drive.wrench is None and drive.states is None
    np.testing.assert_array_equal(drive.profiles["rl"], u[2])
    with pytest.raises(BagError, match="no /spindle/<wheel>/wrench"):
        drive.wrench_array()


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_exception_leaves_valid_partial_bag(tmp_path, exc):
    bag = tmp_path / "partial"
    t = _times()
    wr = _vec(1)
    with pytest.raises(exc, match="boom"):
        with BagWriter(bag) as bw:
            bw.write_wrenches(t[:100], {w: x[:100] for w, x in wr.items()})
            raise exc("boom")
    drive = read_drive(bag)
    assert drive.n == 100
    assert f"{exc.__name__}: boom" in drive.partial
    np.testing.assert_array_equal(drive.wrench["fl"], wr["fl"][:100])


def test_mark_partial_and_close_idempotent(tmp_path):
    bag = tmp_path / "sig"
    bw = BagWriter(bag)
    bw.write_wrenches(_times(), _vec(2))
    bw.mark_partial("SIGINT after 300 samples")
    bw.close()
    bw.close()
    assert bw.closed
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["custom_data"][PARTIAL_KEY] == "SIGINT after 300 samples"
    assert read_drive(bag).partial == "SIGINT after 300 samples"
    with pytest.raises(BagError, match="writer is closed"):
        bw.write_wrenches(_times() + 1, _vec(2))


def test_overwrite(tmp_path):
    bag = tmp_path / "ow"
    _full_bag(bag, n=10)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(bag)
    with BagWriter(bag, overwrite=True) as bw:
        bw.write_wrenches(_times(20), _vec(3, 20))
    assert read_drive(bag).n == 20
    precious = tmp_path / "notabag"
    precious.mkdir()
    (precious / "thesis.tex").write_text("x")
    with pytest.raises(BagError, match="not a bag directory; refusing"):
        BagWriter(precious, overwrite=True)
    assert (precious / "thesis.tex").exists()


# ------------------------------------------------------------------------------------------
# writer input errors
# ------------------------------------------------------------------------------------------
def test_writer_rejects_bad_input(tmp_path):
    t = _times(10)
    wr = _vec(4, 10)
    with BagWriter(tmp_path / "w") as bw:
        bad = {w: x.copy() for w, x in wr.items()}
        bad["fr"][6, 4] = np.nan
        with pytest.raises(BagError, match=r"/spindle/fr/wrench: non-finite wrench nan at sample 6 \(wheel fr, channel My\)"):
            bw.write_wrenches(t, bad)
        with pytest.raises(BagError, match=r"wheels must be exactly.*missing \['rr'\]"):
            bw.write_wrenches(t, {w: wr[w] for w in WHEELS[:3]})
        with pytest.raises(BagError, match=r"wrench of wheel fl must have shape \(10, 6\), got \(10, 5\)"):
            bw.append_wrenches("fl", t, wr["fl"][:, :5])
        with pytest.raises(BagError, match=r"wheel 'xx' not one of"):
            bw.append_profiles("xx", t, wr["fl"])
        with pytest.raises(BagError, match=r"/road/fl/profile: t\[3\] = .* not after the previous"):
            bw.append_profiles("fl", t[[0, 1, 2, 2, 4, 5, 6, 7, 8, 9]], wr["fl"])
        bw.append_states("rl", t, wr["rl"], wr["rl"], wr["rl"])
        with pytest.raises(BagError, match=r"/spindle/rl/state: t\[0\] = .* not after the previous"):
            bw.append_states("rl", t, wr["rl"], wr["rl"], wr["rl"])  # same window twice
        with pytest.raises(BagError, match=r"t\[1\] = -1.0 not a time"):
            bw.append_wrenches("rr", np.array([0.0, -1.0]), wr["rr"][:2])
        with pytest.raises(BagError, match=r"fields\['point.w'\] is not a leaf field"):
            bw.write_samples("/truth/p", "geometry_msgs/msg/PointStamped", t, {"point.w": t})
        with pytest.raises(BagError, match=r"message type 'nope/msg/X' unknown"):
            bw.write_samples("/truth/p", "nope/msg/X", t, {})
        with pytest.raises(BagError, match=r"fields\['point.z'\]: shape \(9,\), expected \(10,\)"):
            bw.write_samples("/truth/p", "geometry_msgs/msg/PointStamped", t, {"point.z": t[:9]})
        bw.write_samples("/truth/q", "geometry_msgs/msg/PointStamped", t, {})
        with pytest.raises(BagError, match=r"/truth/q already written as geometry_msgs/msg/PointStamped"):
            bw.write_samples("/truth/q", "std_msgs/msg/Float64MultiArray", t + 1, {})


# ------------------------------------------------------------------------------------------
# reader failure paths (bad bags built in tmp_path)
# ------------------------------------------------------------------------------------------
def _raw_writer_bag(path, topics):
    """Bag written with rosbags directly: topics = {topic: (msgtype, [(logtime_ns, msg)])}."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = bags.typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for topic, (msgtype, msgs) in topics.items():
            conn = w.add_connection(topic, msgtype, typestore=store)
            for lt, msg in msgs:
                w.write(conn, lt, store.serialize_cdr(msg, msgtype))


def _wrench_msg(ns, frame="fl_spindle"):
    T = bags.typestore().types
    V = T["geometry_msgs/msg/Vector3"]
    return T[WRENCH_TYPE](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                        frame_id=frame),
        wrench=T["geometry_msgs/msg/Wrench"](force=V(x=0.0, y=0.0, z=3700.0), torque=V(x=0.0, y=0.0, z=0.0)),
    )


def _unvalidated(path, t, wr):
    with BagWriter(path, validate=False) as bw:
        bw.write_wrenches(t, wr)


def test_missing_directory_and_metadata(tmp_path):
    with pytest.raises(BagError, match=r"nothere: bag directory does not exist"):
        read_drive(tmp_path / "nothere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"empty: metadata.yaml missing"):
        read_drive(tmp_path / "empty")
    with pytest.raises(BagError, match=r"metadata.yaml missing"):
        read_topic_arrays(tmp_path / "empty", "/x")
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagError, match=r"file: not a directory"):
        read_drive(tmp_path / "file")


def test_corrupt_metadata(tmp_path):
    bag = tmp_path / "b"
    _full_bag(bag, n=10)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    with pytest.raises(BagError, match=r"b: cannot open bag \(metadata.yaml, b.mcap\): .*metadata key is missing"):
        read_drive(bag)


@pytest.mark.parametrize("keep", [0.5, 0.97])
def test_truncated_mcap(tmp_path, keep):
    bag = tmp_path / "b"
    _full_bag(bag, n=100)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(BagError, match=r"b: (cannot open bag \(metadata.yaml, b.mcap\)|corrupt or truncated storage"
                                       r"|topic .*metadata.yaml counts)"):
        read_drive(bag)


@pytest.mark.parametrize("where", [0.1, 0.5, 0.8])
def test_corrupted_chunk_detected_by_crc(tmp_path, where):
    """A flipped byte inside the message data is caught by the chunk CRC (rosbags writes none;
    BagWriter adds them), not returned as altered values."""
    bag = tmp_path / "b"
    _full_bag(bag, n=100)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[int(len(data) * where)] ^= 0x10
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"b: corrupt or truncated storage \(b.mcap\) .*Chunk checksum mismatch"):
        read_drive(bag)


def test_garbage_mcap(tmp_path):
    bag = tmp_path / "b"
    _full_bag(bag, n=10)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)
    with pytest.raises(BagError, match=r"b: cannot open bag \(metadata.yaml, b.mcap\)"):
        read_drive(bag)


def test_missing_mcap_file(tmp_path):
    bag = tmp_path / "b"
    _full_bag(bag, n=10)
    next(bag.glob("*.mcap")).unlink()
    with pytest.raises(BagError, match=r"cannot open bag \(metadata.yaml, no storage file\): .*missing"):
        read_drive(bag)


def test_missing_wheel_topic(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    wr = _vec(0)
    with BagWriter(bag) as bw:
        for w in ("fl", "fr", "rr"):
            bw.append_wrenches(w, t, wr[w])
    with pytest.raises(BagError, match=r"b: topic /spindle/rl/wrench missing \(wheels present: fl, fr, rr"):
        read_drive(bag)
    with pytest.raises(BagError, match=r"topic /truth/x missing"):
        read_topic_arrays(bag, "/truth/x")


def test_incomplete_state_group(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    wr = _vec(0)
    with BagWriter(bag) as bw:
        bw.write_wrenches(t, wr)
        bw.append_states("fl", t, wr["fl"], wr["fl"], wr["fl"])
    with pytest.raises(BagError, match=r"topic /spindle/fr/state missing \(wheels present: fl;"):
        read_drive(bag)


def test_wrong_message_type(tmp_path):
    bag = tmp_path / "b"
    t = _times(10)
    with BagWriter(bag) as bw:
        for w in WHEELS:
            bw.write_samples(wrench_topic(w), "geometry_msgs/msg/PointStamped", t, {})
    with pytest.raises(BagError, match=r"topic /spindle/fl/wrench has type geometry_msgs/msg/PointStamped, "
                                       r"expected geometry_msgs/msg/WrenchStamped"):
        read_drive(bag)
    with pytest.raises(BagError, match=r"/spindle/fr/wrench has type geometry_msgs/msg/PointStamped"):
        read_topic_arrays(bag, "/spindle/fr/wrench", msgtype=WRENCH_TYPE)


def test_type_hash_mismatch(tmp_path):
    """A bag written with another definition of a type (hash in metadata.yaml differs) is refused."""
    bag = tmp_path / "b"
    _full_bag(bag, n=10)
    meta_path = bag / "metadata.yaml"
    text = meta_path.read_text()
    ours = bags.typestore().hash_rihs01(STATE_TYPE)
    assert ours in text
    meta_path.write_text(text.replace(ours, "RIHS01_" + "0" * 64))
    with pytest.raises(BagError, match=r"topic /spindle/fl/state: type roadcalc_ros/msg/SpindleState was written "
                                       r"with another definition \(hash RIHS01_0+ in the bag"):
        read_drive(bag)


def test_unknown_type_registered_from_bag(tmp_path):
    """read_topic_arrays reads a type this package does not know from the bag's own definition."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS2_KILTED)
    store.register(get_types_from_msg("std_msgs/Header header\nfloat64 height  # m\n", "truthpkg/msg/Height"))
    Height = store.types["truthpkg/msg/Height"]
    T = store.types
    bag = tmp_path / "b"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/truth/fl/height", "truthpkg/msg/Height", typestore=store)
        for k in range(5):
            msg = Height(header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=5),
                                                          frame_id="road"), height=0.25 * k)
            w.write(conn, k * 10**9 + 5, store.serialize_cdr(msg, "truthpkg/msg/Height"))
    t, f = read_topic_arrays(bag, "/truth/fl/height")
    np.testing.assert_array_equal(f["height"], 0.25 * np.arange(5))
    np.testing.assert_allclose(t, np.arange(5) + 5e-9, rtol=0, atol=1e-15 * 5)


def test_wrong_wheel_field(tmp_path):
    bag = tmp_path / "b"
    t = _times(10)
    u = _vec(0, 10)
    with BagWriter(bag) as bw:
        for w in WHEELS:
            bw.write_samples(profile_topic(w), PROFILE_TYPE, t, {"wheel": "fl", "displacement": u[w]})
    with pytest.raises(BagError, match=r"topic /road/fr/profile sample 0: field wheel is 'fl', expected 'fr'"):
        read_drive(bag, require_wrench=False)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_nonfinite_values(tmp_path, value):
    bag = tmp_path / "b"
    wr = _vec(0)
    wr["rl"][123, 2] = value
    _unvalidated(bag, _times(), wr)
    with pytest.raises(BagError, match=rf"topic /spindle/rl/wrench: non-finite wrench {value} at sample 123 "
                                       r"\(wheel rl, channel Fz\)"):
        read_drive(bag)


def test_nonfinite_state(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    wr, p = _vec(0), _vec(1)
    v = {w: x.copy() for w, x in p.items()}
    v["fr"][7, 4] = np.nan
    with BagWriter(bag, validate=False) as bw:
        bw.write_wrenches(t, wr)
        bw.write_states(t, p, v, p)
    with pytest.raises(BagError, match=r"/spindle/fr/state: non-finite velocity nan at sample 7 \(wheel fr, channel ry\)"):
        read_drive(bag)


def test_repeated_stamp(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    t[40] = t[39]
    _unvalidated(bag, t, _vec(0))
    with pytest.raises(BagError, match=r"/spindle/fl/wrench: stamps not increasing at sample 40"):
        read_drive(bag)


def test_decreasing_header_stamp(tmp_path):
    """Log time (receive order) increasing, header stamp going back: reported at that sample."""
    bag = tmp_path / "b"
    ns = [10**9 + k * 10**6 for k in range(20)]
    stamps = list(ns)
    stamps[11], stamps[12] = stamps[12], stamps[11]
    _raw_writer_bag(bag, {wrench_topic(w): (WRENCH_TYPE, [(lt, _wrench_msg(s, f"{w}_spindle"))
                                                          for lt, s in zip(ns, stamps)]) for w in WHEELS})
    with pytest.raises(BagError, match=r"/spindle/fl/wrench: stamps not increasing at sample 12"):
        read_drive(bag)


def test_nonuniform_stamps(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    t[200:] += 0.5e-3  # one step of 1.5 ms
    _unvalidated(bag, t, _vec(0))
    with pytest.raises(BagError, match=r"/spindle/fl/wrench: non-uniform stamps at sample 200"):
        read_drive(bag)


def test_uniform_tolerance_accepts_ns_rounding(tmp_path):
    """3 kHz: the period 333333.33 ns is not a whole ns; rounded stamps must still pass."""
    bag = tmp_path / "b"
    t = np.arange(3000) / 3000.0
    with BagWriter(bag) as bw:
        bw.write_wrenches(t, _vec(0, 3000))
    drive = read_drive(bag)
    assert drive.sample_period == pytest.approx(1 / 3000, rel=1e-9)


def test_wheels_with_different_stamps(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    wr = _vec(0)
    with BagWriter(bag) as bw:
        for w in WHEELS:
            tw = t + (1e-4 if w == "rr" else 0.0) * (np.arange(N) >= 250)
            bw.append_wrenches(w, tw, wr[w])
    with pytest.raises(BagError, match=r"topic /spindle/rr/wrench sample 250: stamp .* differs from /spindle/fl/wrench"):
        read_drive(bag)


def test_wheels_with_different_counts(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    wr = _vec(0)
    with BagWriter(bag) as bw:
        for w in WHEELS:
            m = N - 1 if w == "fr" else N
            bw.append_wrenches(w, t[:m], wr[w][:m])
    with pytest.raises(BagError, match=r"topic /spindle/fr/wrench has 299 samples, topic /spindle/fl/wrench has 300"):
        read_drive(bag)


def test_states_stamps_differ_from_wrench(tmp_path):
    bag = tmp_path / "b"
    t = _times()
    wr = _vec(0)
    with BagWriter(bag) as bw:
        bw.write_wrenches(t, wr)
        bw.write_states(t + 1.0, wr, wr, wr)
    with pytest.raises(BagError, match=r"topic /spindle/fl/state sample 0: stamp .* differs from /spindle/fl/wrench"):
        read_drive(bag)


def test_empty_bag(tmp_path):
    bag = tmp_path / "b"
    with BagWriter(bag):
        pass
    with pytest.raises(BagError, match=r"b: topic /spindle/fl/wrench missing \(wheels present: none; topics in bag: none\)"):
        read_drive(bag)
    with pytest.raises(BagError, match=r"b: no drive topics"):
        read_drive(bag, require_wrench=False)


def test_empty_topics(tmp_path):
    bag = tmp_path / "b"
    _raw_writer_bag(bag, {wrench_topic(w): (WRENCH_TYPE, []) for w in WHEELS})
    with pytest.raises(BagError, match=r"topic /spindle/fl/wrench is empty \(0 messages\)"):
        read_drive(bag)


def test_single_sample(tmp_path):
    bag = tmp_path / "b"
    with BagWriter(bag) as bw:
        bw.write_wrenches(np.array([0.0]), _vec(0, 1))
    with pytest.raises(BagError, match=r"/spindle/fl/wrench: 1 sample\(s\); a drive needs at least 2"):
        read_drive(bag)


def test_metadata_count_mismatch(tmp_path):
    """metadata.yaml claiming more messages than the storage holds is reported, not ignored."""
    bag = tmp_path / "b"
    _full_bag(bag, n=20)
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    for x in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if x["topic_metadata"]["name"] == "/spindle/rr/wrench":
            x["message_count"] = 25
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match=r"topic /spindle/rr/wrench: metadata.yaml counts 25 messages but the storage yielded 20"):
        read_drive(bag)


def test_metadata_qos_differing_from_channel(tmp_path):
    """The rosbags failure mode (0 messages when metadata QoS differs from the MCAP channel's)
    surfaces as a count mismatch."""
    bag = tmp_path / "b"
    _full_bag(bag, n=20)
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    for x in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if x["topic_metadata"]["name"] == "/spindle/fl/wrench":
            x["topic_metadata"]["offered_qos_profiles"] = [{
                "history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile",
                "deadline": {"sec": 0, "nsec": 0}, "lifespan": {"sec": 0, "nsec": 0},
                "liveliness": "automatic", "liveliness_lease_duration": {"sec": 0, "nsec": 0},
                "avoid_ros_namespace_conventions": False,
            }]
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match=r"(/spindle/fl/wrench: metadata.yaml counts 20 messages but the storage yielded 0|cannot open bag)"):
        read_drive(bag)


def test_find_msg_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("ROADCALC_MSG_DIR", str(tmp_path))
    assert bags.find_msg_dir() == REPO / "msg"  # an empty override falls through to the source tree
    (tmp_path / "SpindleState.msg").write_text("")
    assert bags.find_msg_dir() == tmp_path
    # installed layout: no source tree, <prefix>/share/roadcalc_ros/msg
    monkeypatch.delenv("ROADCALC_MSG_DIR")
    monkeypatch.setattr(bags, "__file__", str(tmp_path / "site" / "roadcalc_ros" / "io" / "bags.py"))
    monkeypatch.setattr(bags.sys, "prefix", str(tmp_path / "prefix"))
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "ament"))
    with pytest.raises(FileNotFoundError, match=r"roadcalc_ros message definitions not found.*searched: .*"
                                                r"site/msg, .*prefix/share/roadcalc_ros/msg, .*ament/share/roadcalc_ros/msg"):
        bags.find_msg_dir()
    share = tmp_path / "ament" / "share" / "roadcalc_ros" / "msg"
    share.mkdir(parents=True)
    (share / "SpindleState.msg").write_text("")
    assert bags.find_msg_dir() == share


# ------------------------------------------------------------------------------------------
# the shipped synthetic drive
# ------------------------------------------------------------------------------------------
def _load_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_synthetic_bag", REPO / "scripts" / "make_synthetic_bag.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_synthetic_drive():
    """bags/synthetic_sine_2s: 4 x 2000 samples at 1 kHz, as bags/README.md says."""
    mod = _load_script()
    drive = read_drive(REPO / "bags" / "synthetic_sine_2s")
    assert drive.n == 2000 and drive.partial is None
    assert drive.sample_period == pytest.approx(1e-3, rel=1e-12)
    assert drive.t[0] == 0.0 and drive.duration == pytest.approx(1.999, abs=1e-12)
    assert sorted(drive.topics) == sorted(wrench_topic(w) for w in WHEELS)
    ref = mod.synthetic_wrenches(mod.sample_times())
    fz_sum = 0.0
    for w in WHEELS:
        x = drive.wrench[w]
        np.testing.assert_array_equal(x, ref[w])  # the script reproduces the bag exactly
        # whole periods over the drive -> sample mean = static value (discrete orthogonality);
        # tolerance: rounding of 2000 terms of ~4e3 N, ~2000 * 1e-16 * 4e3
        assert x[:, 2].mean() == pytest.approx(mod.FZ0[w], abs=1e-9)
        assert x[:, 0].mean() == pytest.approx(mod.FX0[w], abs=1e-9)
        assert (x[:, 2] > 0).all()  # DESIGN: the tire pushes the spindle up
        # M = r_c x F, r_c = (0, 0, -R): Mx = R Fy, My = -R Fx
        np.testing.assert_allclose(x[:, 3], mod.RADIUS * x[:, 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(x[:, 4], -mod.RADIUS * x[:, 0], rtol=0, atol=1e-12)
        fz_sum += x[:, 2].mean()
    assert fz_sum == pytest.approx(mod.MASS * mod.G, rel=1e-6)  # statics: sum Fz = m g (MASS to 7 digits)


def test_make_synthetic_bag_cli(tmp_path):
    mod = _load_script()
    out = tmp_path / "syn"
    assert mod.main(["-o", str(out), "--duration", "0.05"]) == 0
    assert read_drive(out).n == 50
    assert mod.main(["-o", str(out)]) == 2  # exists: refused with exit status 2
    assert mod.main(["-o", str(out), "--overwrite"]) == 0
    assert read_drive(out).n == 2000


# ------------------------------------------------------------------------------------------
# the vectorised CDR path equals the typestore, byte for byte
# ------------------------------------------------------------------------------------------
def test_multi_chunk_bag_crcs(tmp_path):
    """A bag larger than one MCAP chunk (1 MiB): every chunk's CRC is set and valid."""
    from mcap.reader import make_reader

    bag = tmp_path / "big"
    n = 4000  # 16k wrench messages of 76 bytes + record overhead: about 2 MiB
    with BagWriter(bag) as bw:
        bw.write_wrenches(np.arange(n) * DT, _vec(5, n))
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        chunks = reader.get_summary().chunk_indexes
        assert len(chunks) >= 2
        assert sum(1 for _ in reader.iter_messages()) == 4 * n
    import zlib

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        recs = [r for r in StreamReader(f, skip_magic=False, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(recs) == len(chunks)
    for r in recs:  # MCAP spec: uncompressed_crc = CRC-32 of the chunk's records, 0 = none
        assert r.compression == "" and r.uncompressed_crc == zlib.crc32(r.data) != 0
    assert read_drive(bag).n == n


def test_fast_path_bytes_equal_typestore(tmp_path, monkeypatch):
    _full_bag(tmp_path / "fast" / "x", n=64)
    fast = read_drive(tmp_path / "fast" / "x")
    monkeypatch.setattr(bags, "_FAST_PATH", False)
    _full_bag(tmp_path / "slow" / "x", n=64)
    slow = read_drive(tmp_path / "slow" / "x")
    assert (tmp_path / "fast/x/x.mcap").read_bytes() == (tmp_path / "slow/x/x.mcap").read_bytes()
    np.testing.assert_array_equal(fast.stamps_ns, slow.stamps_ns)
    for w in WHEELS:
        np.testing.assert_array_equal(fast.wrench[w], slow.wrench[w])
        np.testing.assert_array_equal(fast.states[w][2], slow.states[w][2])
        np.testing.assert_array_equal(fast.profiles[w], slow.profiles[w])


def test_reader_falls_back_for_varying_layout(tmp_path):
    """frame_id changing length between messages: the per-message path reads it correctly."""
    bag = tmp_path / "b"
    ns = [k * 10**6 for k in range(30)]
    _raw_writer_bag(bag, {wrench_topic(w): (WRENCH_TYPE, [(s, _wrench_msg(s, "x" * (k % 3)))
                                                          for k, s in enumerate(ns)]) for w in WHEELS})
    drive = read_drive(bag)
    np.testing.assert_array_equal(drive.stamps_ns, ns)
    np.testing.assert_array_equal(drive.wrench["rr"][:, 2], 3700.0)


def test_read_topic_arrays_fast_path_equals_message_by_message(tmp_path, monkeypatch):
    """The vectorised reader of the package's per-sample types (SpindleState, RoadProfile,
    WrenchStamped, PointStamped, Vector3Stamped) returns exactly what rosbags' per-message
    deserialisation gives."""
    import roadcalc_ros.io.bags as bags_mod

    n = 50
    t = np.arange(n) * 1e-3 + 1.5
    rng = np.random.default_rng(7)
    path = tmp_path / "fast"
    with BagWriter(path) as bw:
        bw.write_states(t, *(rng.standard_normal((4, n, 6)) for _ in range(3)))
        bw.write_profiles(t, rng.standard_normal((4, n, 6)))
        bw.write_wrenches(t, rng.standard_normal((4, n, 6)))
        bw.write_samples("/truth/fl/road", "geometry_msgs/msg/PointStamped", t,
                         {"header.frame_id": "road", "point.x": rng.standard_normal(n),
                          "point.y": rng.standard_normal(n), "point.z": rng.standard_normal(n)})
        bw.write_samples("/truth/fl/drive_torque", "geometry_msgs/msg/Vector3Stamped", t,
                         {"vector.y": rng.standard_normal(n)})
    for topic in ("/spindle/rr/state", "/road/fl/profile", "/spindle/fr/wrench", "/truth/fl/road",
                  "/truth/fl/drive_torque"):
        t_fast, f_fast = read_topic_arrays(path, topic)
        monkeypatch.setattr(bags_mod, "_FAST_PATH", False)
        t_slow, f_slow = read_topic_arrays(path, topic)
        monkeypatch.setattr(bags_mod, "_FAST_PATH", True)
        np.testing.assert_array_equal(t_fast, t_slow)
        assert sorted(f_fast) == sorted(f_slow), topic
        for k in f_slow:
            np.testing.assert_array_equal(np.asarray(f_fast[k]), np.asarray(f_slow[k]), err_msg=f"{topic} {k}")


def test_write_samples_fast_path_writes_the_same_bytes(tmp_path, monkeypatch):
    """write_samples of the fixed-layout types (PointStamped, Vector3Stamped, SpindleState)
    fills a serialised template with numpy; every message must be byte-identical to rosbags'
    own serialisation. A per-sample string field falls back to message-by-message writing."""
    import roadcalc_ros.io.bags as bags_mod
    from rosbags.rosbag2 import Reader

    n = 40
    t = np.arange(n) * 1e-3 + 3.25
    rng = np.random.default_rng(11)
    samples = [
        ("/truth/fl/road", "geometry_msgs/msg/PointStamped",
         {"header.frame_id": "road", "point.x": rng.standard_normal(n), "point.z": rng.standard_normal(n)}),
        ("/truth/fl/drive_torque", "geometry_msgs/msg/Vector3Stamped",
         {"header.frame_id": "fl_spindle", "vector.y": rng.standard_normal(n)}),
        ("/truth/chassis/state", "roadcalc_ros/msg/SpindleState",
         {"header.frame_id": "chassis", "wheel": "chassis", "position": rng.standard_normal((n, 6)),
          "velocity": rng.standard_normal((n, 6)), "acceleration": rng.standard_normal((n, 6))}),
        ("/truth/fr/road", "geometry_msgs/msg/PointStamped",   # varying frame_id: slow path
         {"header.frame_id": np.array([f"f{i % 3}" for i in range(n)]), "point.y": rng.standard_normal(n)}),
    ]

    def write(path, fast):
        monkeypatch.setattr(bags_mod, "_FAST_PATH", fast)
        with BagWriter(path) as bw:
            for topic, msgtype, fields in samples:
                bw.write_samples(topic, msgtype, t, fields)
        with Reader(path) as r:
            return [(c.topic, ts, bytes(raw)) for c, ts, raw in r.messages()]

    fast, slow = write(tmp_path / "fast", True), write(tmp_path / "slow", False)
    assert len(fast) == 4 * n
    assert fast == slow


_TRICKY = ["0o17", "1e3", "1E-3", "yes", "no", "on", "off", "~", "null", "Null", "1:20", "0x1F",
           ".inf", "-.inf", ".nan", "true", "False", "12", "0755", "", " lead", "a: b", "x\ny",
           "≥ 3 µs", "2001-01-01", "=", "<<", "-", "1_000", "+1", "0b101", "#", "'q'", '"d"']


def test_plain_yaml_dump_reads_back_with_ruamel():
    """metadata.yaml by libyaml's emitter (bags._dump_plain): YAML 1.2 (ruamel, as rosbags
    reads it) gives back every value, strings that YAML 1.2 reads as numbers included."""
    from ruamel.yaml import YAML

    from roadcalc_ros.io.bags import _dump_plain
    data = {"s": _TRICKY, "n": [0, -1, 2.5, 1e300, None, True, False], "m": {"b": 1, "a": [{}]}}
    text = _dump_plain(data)
    assert YAML(typ="safe").load(text) == data
    assert text.index("  a:") < text.index("  b:")           # sorted keys, as ruamel's


def test_metadata_written_by_libyaml_equals_ruamels(tmp_path, monkeypatch):
    """A bag's metadata.yaml (a partial reason of 300 characters in custom_data) reads back as
    the one ruamel writes; the long reason stays on one line (a grep finds it)."""
    from ruamel.yaml import YAML

    from roadcalc_ros.io import bags
    reason = "stall_timeout 3 s: " + " ".join(["word"] * 60) + " 1e3"

    def write(path):
        t = _times(30)
        with BagWriter(path) as bw:
            bw.write_wrenches(t, _vec(0, 30))
            bw.mark_partial(reason)
    write(tmp_path / "lib")
    monkeypatch.setattr(bags, "_dump_plain", lambda data: None)  # ruamel itself
    write(tmp_path / "ruamel")
    y = YAML(typ="safe")
    a = y.load((tmp_path / "lib" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    b = y.load((tmp_path / "ruamel" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for m in (a, b):
        m["relative_file_paths"] = [p.split(".")[-1] for p in m["relative_file_paths"]]
        m["files"][0]["path"] = "x"
    assert a == b and a["custom_data"]["roadcalc_ros.partial"] == reason
    assert any(reason in line for line in (tmp_path / "lib" / "metadata.yaml").read_text().splitlines())
    assert read_drive(tmp_path / "lib").partial == reason


def test_metadata_parsed_by_libyaml_only_where_yaml_11_and_12_agree():
    """bags._load_plain: libyaml's result where it equals ruamel's (YAML 1.2, rosbags'
    loader); None (ruamel parses) for every plain scalar the two versions may read
    differently, quoted forms of them parsed as strings by both."""
    from ruamel.yaml import YAML

    from roadcalc_ros.io.bags import _load_plain
    y = YAML(typ="safe")
    ok = {"a": [1, -2, 2.5, ".5", None, True, False, "x y", "/spindle/fl/wrench", "RIHS01_ab",
                "ref_isoC_50kmh_10s.mcap"], "q": "'yes'", "num": 1798081206508196316}
    text = "a: [1, -2, 2.5, '.5', null, true, false, x y, /spindle/fl/wrench, RIHS01_ab, " \
           "ref_isoC_50kmh_10s.mcap]\nq: \"'yes'\"\nnum: 1798081206508196316\n"
    assert _load_plain(text) == y.load(text) == ok
    for v in ["yes", "No", "on", "OFF", "y", "n", "1_000", "1:20", "0755", "0o17", "0x1F",
              "0b101", "1e3", "1.5e3", "2001-01-01", "~", "=", "<<"]:
        t = f"k: {v}\n"
        assert _load_plain(t) is None, v
        assert _load_plain(f"k: '{v}'\n") == y.load(f"k: '{v}'\n") == {"k": v}
    assert _load_plain("k: [unclosed\n") is None                  # ruamel says what is wrong
    for d in sorted((Path(__file__).resolve().parents[1] / "bags").glob("*/metadata.yaml")):
        text = d.read_text()
        assert _load_plain(text) == y.load(text), d


def test_connections_carry_the_typestores_definitions(tmp_path):
    """Issue 12: the connection definitions memoised per process (``connection_defs``, made
    beforehand by ``warm_bag_types`` in a recorder's warm-up) are what rosbags' own
    ``add_connection`` makes from the typestore: every topic's schema text, RIHS01 hash and
    QoS text in the MCAP file read back equal to those of a bag written through rosbags'
    writer directly."""
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.rosbag2.enums import StoragePlugin

    bags.warm_bag_types([WRENCH_TYPE, STATE_TYPE, PROFILE_TYPE])
    _full_bag(tmp_path / "ours", n=8)
    store = bags.typestore()
    with Reader(tmp_path / "ours") as r:
        ours = sorted((c.topic, c.msgtype, c.msgdef.data, c.digest,
                       str(c.ext.offered_qos_profiles)) for c in r.connections)
    ref = Writer(tmp_path / "ref", version=9, storage_plugin=StoragePlugin.MCAP)
    ref.open()
    for topic, msgtype, *_ in ours:
        ref.add_connection(topic, msgtype, typestore=store)
    ref.close()
    with Reader(tmp_path / "ref") as r:
        theirs = sorted((c.topic, c.msgtype, c.msgdef.data, c.digest,
                         str(c.ext.offered_qos_profiles)) for c in r.connections)
    assert len(ours) == 12 and ours == theirs
