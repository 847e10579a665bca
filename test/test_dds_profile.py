"""The suite's Fast DDS profile (config/fastdds.xml, roadcalc_ros.nodes.dds): chosen only when
the user named none, parsed by Fast DDS without an error, heartbeat period 50 ms (3 s default:
a sample a reader missed in a burst waited 3 s for its repair, issue 12), and KEEP_ALL
histories without Fast DDS's 5000-sample limit (beyond it a RELIABLE, KEEP_ALL, VOLATILE writer
discards its oldest unacknowledged samples: DESIGN.md's "loses nothing" broken)."""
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


@pytest.mark.parametrize("kind", ["data_writer", "data_reader"])
def test_the_shipped_profile_keeps_all_samples_of_a_keep_all_history(kind):
    root = ET.parse(profile_path()).getroot()
    ents = root.findall(f"d:profiles/d:{kind}", NS)
    assert len(ents) == 1 and ents[0].get("is_default_profile") == "true"
    lim = ents[0].find("d:topic/d:resourceLimitsQos", NS)
    assert int(lim.find("d:max_samples", NS).text) == -1            # LENGTH_UNLIMITED
    assert int(lim.find("d:max_samples_per_instance", NS).text) == -1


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


#: a burst of N raw JointState messages on the suite's sensor QoS (RELIABLE, KEEP_ALL,
#: VOLATILE) to a reader in the same process whose callback is slower than the publisher
LOSS_PROBE = """
import sys, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from roadcalc_ros.nodes.sensors import SENSOR_QOS
N = int(sys.argv[1])
rclpy.init()
a, b = rclpy.create_node('loss_pub'), rclpy.create_node('loss_sub')
got = []
b.create_subscription(JointState, 'js', lambda m: (got.append(1), time.sleep(2e-4)),
                      SENSOR_QOS, raw=True)
pub = a.create_publisher(JointState, 'js', SENSOR_QOS)
ex = SingleThreadedExecutor()
ex.add_node(b)
stop = threading.Event()
th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
th.start()
t = time.monotonic() + 10
while pub.get_subscription_count() < 1 and time.monotonic() < t:
    time.sleep(0.01)
m = JointState(name=['fl', 'fr', 'rl', 'rr'], position=[0.0] * 4, velocity=[0.0] * 4)
raw = serialize_message(m)
for i in range(N):
    pub.publish(raw)
t, seen = time.monotonic(), 0    # until all arrived or none for 2 s (a repair takes <= 3 s)
while len(got) < N and time.monotonic() - t < (2.0 if seen else 30.0):
    if len(got) > seen:
        t, seen = time.monotonic(), len(got)
    time.sleep(0.05)
stop.set(); th.join()
print('received', len(got))
"""


def _loss_probe(tmp_path, n, profile):
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(170 + os.getpid() % 50))
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    if profile is not None:
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    p = subprocess.run([sys.executable, "-c", LOSS_PROBE, str(n)], capture_output=True,
                       text=True, env=env, timeout=120, cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    return int(p.stdout.split("received")[-1])


def test_a_reader_that_falls_8000_samples_behind_gets_every_one_with_the_profile(tmp_path):
    """With the shipped profile the slow reader receives all 8000; with Fast DDS's defaults
    (no profile) the writer discards what is beyond its 5000 unacknowledged samples - the
    failure the profile's resource limits remove (the check can fail)."""
    n = 8000
    assert _loss_probe(tmp_path, n, profile_path()) == n
    assert _loss_probe(tmp_path, n, None) < n
