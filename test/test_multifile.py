"""Multi-file bags (rosbag2 ``relative_file_paths`` / ``files``): the shipped drives carry their
recorded sensors in a second MCAP file (scripts/add_sensors.py), their original MCAP files
untouched. Every reader of the project reads such bags: read_drive, read_topics_arrays (fast
paths), read_truth, read_sensors, bag_topics, BagWriter.copy_topics (strip-truth), and the
files stay valid MCAP for other tools (mcap with CRC checks)."""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from roadcalc_ros import WHEELS
from roadcalc_ros.cli import main
from roadcalc_ros.io.bags import BagError, BagWriter, add_bag_file, read_drive, read_topics_arrays
from roadcalc_ros.io.sensors import (IMU_TOPIC, JOINTS_TOPIC, ODOM_TOPIC, SENSOR_TOPICS,
                                     read_sensors, write_sensors)
from roadcalc_ros.io.truth import CHASSIS_TOPIC, bag_topics, read_truth, write_truth

sys.path.insert(0, str(Path(__file__).parent))
from drive_cuts import ref_cut  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
N = 1001


def _md5(p: Path) -> str:
    return hashlib.md5(p.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def parts(ref_bag, tmp_path_factory):
    from roadcalc_ros.core.models.sensors import simulate_sensors
    from roadcalc_ros.io.config import load_vehicle
    t, W, truth = ref_cut(str(ref_bag), N)
    rec = simulate_sensors(t, truth.chassis_pose, truth.chassis_velocity,
                           truth.chassis_acceleration, truth.spindle_pos, truth.spindle_vel,
                           truth.drive_torque, vehicle=load_vehicle("ref"), seed=3)
    d = tmp_path_factory.mktemp("mf")
    with BagWriter(d / "single") as wr:            # everything in one file: the reference
        wr.write_wrenches(t, W)
        write_truth(wr, t, truth)
        write_sensors(wr, rec)
    return t, W, truth, rec, d


def _two_file_bag(parts, where: Path, name="drive"):
    t, W, truth, rec, _ = parts
    bag = where / name
    with BagWriter(bag) as wr:
        wr.write_wrenches(t, W)
        write_truth(wr, t, truth)
    first = _md5(bag / f"{name}.mcap")
    with BagWriter(where / "part", compress="zstd") as wr:
        write_sensors(wr, rec)
    add_bag_file(bag, where / "part", f"{name}_sensors.mcap")
    return bag, first


def test_two_file_bag_reads_as_one(parts, tmp_path):
    t, W, truth, rec, d = parts
    bag, first = _two_file_bag(parts, tmp_path)
    assert _md5(bag / "drive.mcap") == first                 # the first file is untouched
    assert not (tmp_path / "part").exists()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == ["drive.mcap", "drive_sensors.mcap"]
    assert [f["path"] for f in meta["files"]] == meta["relative_file_paths"]
    assert meta["message_count"] == sum(f["message_count"] for f in meta["files"])
    single = d / "single"
    assert bag_topics(bag) == bag_topics(single)
    a, b = read_drive(bag), read_drive(single)
    assert np.array_equal(a.stamps_ns, b.stamps_ns)
    assert all(np.array_equal(a.wrench[w], b.wrench[w]) for w in WHEELS)
    ta, tra = read_truth(bag)
    tb, trb = read_truth(single)
    assert np.array_equal(ta, tb) and np.array_equal(tra.chassis_pose, trb.chassis_pose)
    # topics of both files in one pass, the fast paths (Imu, Odometry) included
    topics = [CHASSIS_TOPIC, IMU_TOPIC, ODOM_TOPIC, JOINTS_TOPIC, "/spindle/fl/wrench"]
    ra, rb = read_topics_arrays(bag, topics), read_topics_arrays(single, topics)
    for tp in topics:
        assert np.array_equal(ra[tp][0], rb[tp][0]), tp
        for k in rb[tp][1]:
            x, y = ra[tp][1][k], rb[tp][1][k]
            assert (np.array_equal(x, y) if not isinstance(x, list)
                    else all(np.array_equal(u, v) for u, v in zip(x, y))), (tp, k)
    sa, _ = read_sensors(bag, t=a.t, wrench=a.wrench_array())
    assert np.array_equal(sa.imu.accel, rec.imu.accel) and np.array_equal(sa.odom.position, rec.odom.position)
    assert np.array_equal(sa.joints.angle, rec.joints.angle)


def test_files_are_valid_mcap_with_zstd_chunks(parts, tmp_path):
    from mcap.reader import make_reader
    bag, _ = _two_file_bag(parts, tmp_path)
    counts = {}
    for f in ("drive.mcap", "drive_sensors.mcap"):
        with open(bag / f, "rb") as fh:
            r = make_reader(fh, validate_crcs=True)
            comp = {c.compression for c in r.get_summary().chunk_indexes}
            for _, ch, _ in r.iter_messages():
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
        assert comp == ({"zstd"} if "sensors" in f else {""}), (f, comp)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert counts == {x["topic_metadata"]["name"]: x["message_count"]
                      for x in meta["topics_with_message_count"]}


def test_adding_again_replaces_and_clashes_are_refused(parts, tmp_path):
    t, W, truth, rec, _ = parts
    bag, first = _two_file_bag(parts, tmp_path)
    before = (bag / "metadata.yaml").read_text()
    with BagWriter(tmp_path / "p2", compress="zstd") as wr:
        write_sensors(wr, rec)
    add_bag_file(bag, tmp_path / "p2", "drive_sensors.mcap")     # the same file again
    assert (bag / "metadata.yaml").read_text() == before
    assert _md5(bag / "drive.mcap") == first
    with BagWriter(tmp_path / "p3") as wr:
        wr.write_wrenches(t[:5], W[:, :5])
    with pytest.raises(BagError, match=r"topic /spindle/fl/wrench is in the bag already"):
        add_bag_file(bag, tmp_path / "p3", "more.mcap")
    assert (bag / "metadata.yaml").read_text() == before and not (bag / "more.mcap").exists()


def test_strip_truth_of_a_two_file_bag(parts, tmp_path):
    bag, _ = _two_file_bag(parts, tmp_path)
    assert main(["strip-truth", str(bag), "-o", str(tmp_path / "s")]) == 0
    topics = bag_topics(tmp_path / "s")
    assert set(SENSOR_TOPICS) <= set(topics) and not any(x.startswith("/truth/") for x in topics)
    assert np.array_equal(read_drive(tmp_path / "s").wrench["rr"], read_drive(bag).wrench["rr"])


SHIPPED = ("ref", "var1", "var2", "var3")


@pytest.mark.parametrize("vehicle", SHIPPED)
def test_shipped_drives_carry_their_sensors_in_a_second_file(vehicle):
    """scripts/add_sensors.py: one small zstd file of sensor topics next to the original MCAP;
    the sensors pass every input check against the drive (clocks within 5 ms)."""
    bag = next(p for p in (REPO / "bags").glob(f"{vehicle}_*") if (p / "metadata.yaml").is_file())
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == [f"{bag.name}.mcap", f"{bag.name}_sensors.mcap"]
    extra = bag / f"{bag.name}_sensors.mcap"
    assert extra.stat().st_size < 3e6
    key = f"roadcalc_ros.file_topics.{extra.name}"
    assert set(meta["custom_data"][key].split(",")) == set(SENSOR_TOPICS)
    assert meta["files"][0]["message_count"] == 250026           # the original file's messages
    d = read_drive(bag)
    rec, rep = read_sensors(bag, t=d.t, wrench=d.wrench_array())
    assert (rec.odom.t.size, rec.imu.t.size, rec.joints.t.size) == (1001, 2001, 10001)
    assert rep.bridged_total == 0
    assert all(abs(v) < 5e-3 for v in rep.clock_offset.values()) and len(rep.clock_offset) == 2
