"""The suite's Fast DDS profile (config/fastdds.xml, roadcalc_ros.nodes.dds): chosen only when
the user named none, parsed by Fast DDS without an error, heartbeat period 50 ms (3 s default:
a sample a reader missed in a burst waited 3 s for its repair, issue 12)."""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from roadcalc_ros.nodes.dds import profile_path, use_suite_profile

NS = {"d": "http://www.eprosima.com"}


def test_the_shipped_profile_sets_a_50_ms_default_writer_heartbeat():
    p = profile_path()
    assert p is not None and p.name == "fastdds.xml"
    root = ET.parse(p).getroot()
    writers = root.findall("d:profiles/d:data_writer", NS)
    assert len(writers) == 1 and writers[0].get("is_default_profile") == "true"
    hb = writers[0].find("d:times/d:heartbeat_period", NS)
    period = int(hb.find("d:sec", NS).text) + int(hb.find("d:nanosec", NS).text) * 1e-9
    assert period == pytest.approx(0.05, abs=1e-12)


@pytest.mark.parametrize("env, files, chosen", [
    ({}, (), True),
    ({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}, (), True),
    ({"RMW_IMPLEMENTATION": "rmw_fastrtps_dynamic_cpp"}, (), True),
    ({"FASTDDS_DEFAULT_PROFILES_FILE": "/somewhere/mine.xml"}, (), False),
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, (), False),
    ({"ROADCALC_DDS_PROFILE": "0"}, (), False),
    ({}, ("DEFAULT_FASTDDS_PROFILES.xml",), False),
    ({}, ("DEFAULT_FASTRTPS_PROFILES.xml",), False),
])
def test_the_profile_is_chosen_only_when_the_user_chose_none(tmp_path, env, files, chosen):
    for f in files:
        (tmp_path / f).write_text("<dds/>")
    environ = dict(env)
    got = use_suite_profile(environ, cwd=tmp_path)
    if chosen:
        assert got == str(profile_path()) and environ["FASTDDS_DEFAULT_PROFILES_FILE"] == got
    else:
        assert got is None
        assert environ == env          # nothing changed (the user's file kept)


PROBE = ("import rclpy\nfrom std_msgs.msg import String\nrclpy.init()\n"
         "n = rclpy.create_node('dds_profile_probe')\np = n.create_publisher(String, 'x', 10)\n"
         "n.destroy_node()\nrclpy.shutdown()\nprint('created')\n")


def _probe(profile, tmp_path):
    env = dict(os.environ, FASTDDS_DEFAULT_PROFILES_FILE=str(profile),
               ROS_LOG_DIR=str(tmp_path / "log"), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(120 + os.getpid() % 50))
    p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                       env=env, timeout=60, cwd=tmp_path)
    return p.returncode, p.stdout + p.stderr


def test_fast_dds_reads_the_shipped_profile_without_an_error(tmp_path):
    rc, out = _probe(profile_path(), tmp_path)
    assert rc == 0 and "created" in out, out
    assert "XMLPARSER" not in out and "Error" not in out, out
    # the check can fail: a malformed duration is reported by Fast DDS's XML parser
    bad = tmp_path / "bad.xml"
    bad.write_text(profile_path().read_text().replace("<sec>0</sec>", "<sec>zero</sec>"))
    rc, out = _probe(bad, tmp_path)
    assert "XMLPARSER" in out and "heartbeat_period" in out, out
