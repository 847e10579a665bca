"""What a wake-up costs (issue 12, polled subscriptions): two processes, a publisher sending
--rate JointState messages per second (CDR bytes, RELIABLE/KEEP_ALL as the suite's sensors) and a
subscriber that either gets a callback per message (EventsExecutor) or leaves the
subscription to no executor and takes what is queued on a timer (``--period``,
``nodes.common.PolledSubscriptions``); prints the subscriber's CPU per second of messages for
each mode, alternated ``--repeat`` times.

    .venv/bin/python benchmarks/bench_wakeups.py [--rate 1000] [--seconds 5] [--period 0.02] [--repeat 2]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def publisher(rate: float, seconds: float) -> None:
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from roadcalc_ros.nodes.sensors import SENSOR_QOS

    rclpy.init()
    node = Node("wake_pub")
    pub = node.create_publisher(JointState, "wake/joint_states", SENSOR_QOS)
    m = JointState(name=["fl", "fr", "rl", "rr"], position=[0.0] * 4, velocity=[0.0] * 4)
    b = serialize_message(m)
    t_end = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < t_end:
        time.sleep(0.01)
    time.sleep(1.0)
    t0, n = time.monotonic(), int(rate * (seconds + 1.0))
    for k in range(1, n + 1):
        pub.publish(b)
        dt = t0 + k / rate - time.monotonic()
        if dt > 0:
            time.sleep(dt)
    time.sleep(1.0)
    rclpy.shutdown()


def subscriber(mode: str, rate: float, seconds: float) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from roadcalc_ros.nodes.common import PolledSubscriptions
    from roadcalc_ros.nodes.sensors import SENSOR_QOS

    class Sub(PolledSubscriptions, Node):
        pass
    rclpy.init()
    node = Sub("wake_sub")
    got = [0]
    if mode == "callback":
        node.create_subscription(JointState, "wake/joint_states",
                                 lambda m: got.__setitem__(0, got[0] + 1), SENSOR_QOS, raw=True)
    else:
        polled = node.create_polled_subscription(JointState, "wake/joint_states", SENSOR_QOS,
                                                 raw=True)
        node.create_timer(float(mode), lambda: got.__setitem__(0, got[0] + len(polled.take_all())))
    ex = EventsExecutor()
    ex.add_node(node)
    n_start, n_end = int(rate * 0.5), int(rate * (seconds + 0.5))
    c0 = t0 = g0 = None
    t_end = time.monotonic() + seconds + 60
    while got[0] < n_end and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
        if c0 is None and got[0] >= n_start:
            c0, t0, g0 = os.times(), time.monotonic(), got[0]
    c1, t1 = os.times(), time.monotonic()
    cpu = (c1.user + c1.system) - (c0.user + c0.system)
    print(f"{got[0] - g0} {t1 - t0:.3f} {cpu:.3f}", flush=True)
    rclpy.shutdown()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--period", type=float, default=0.02)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--role", default="", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role == "pub":
        return publisher(a.rate, a.seconds)
    if a.role == "sub":
        return subscriber(a.mode, a.rate, a.seconds)
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=os.environ.get("ROS_LOG_DIR") or tempfile.mkdtemp(prefix="bench_roslog_"),
               PYTHONPATH=os.pathsep.join([str(REPO)] + [p for p in os.environ.get(
                   "PYTHONPATH", "").split(os.pathsep) if p]))
    args = [sys.executable, __file__, "--rate", str(a.rate), "--seconds", str(a.seconds)]
    print(f"subscriber CPU, {a.rate:g} JointState messages per s, {a.seconds:g} s per run "
          f"(load average {os.getloadavg()[0]:.1f}):")
    for _ in range(a.repeat):
        for mode in ("callback", str(a.period)):
            sub = subprocess.Popen(args + ["--role", "sub", "--mode", mode], env=env,
                                   stdout=subprocess.PIPE, text=True)
            pub = subprocess.Popen(args + ["--role", "pub"], env=env)
            out, _ = sub.communicate(timeout=120)
            pub.wait(timeout=60)
            n, dt, cpu = out.split()[-3:]
            what = "a callback per message" if mode == "callback" else f"polled every {mode} s"
            print(f"  {what:26s}: {int(n)} messages, {float(cpu) / float(dt):.3f} core-s per s, "
                  f"{1e6 * float(cpu) / int(n):.0f} us per message")


if __name__ == "__main__":
    main()
