"""The per-message floor of rclpy + Fast DDS here (issue 12, burst): what one message costs
between two nodes of one process, whatever the suite does with it.

Publishes ``--count`` messages back to back from one node and takes them in another (the
suite's QoS: reliable, keep-all; one SingleThreadedExecutor, as ``roadcalc run``), for the
message types the suite moves in numbers: ``WrenchWindow`` of 1, 50 and 1000 samples (a
window), ``sensor_msgs/JointState`` of four wheels (the 1 kHz wheel-angle stream of a drive
with sensors) and ``diagnostic_msgs/KeyValue`` (the replay's progress reports).  Prints, per
type, the wall and CPU time per message of publishing, of taking (executor wait + take +
conversion to a Python message + callback) and of both, and the rate that leaves.

``roadcalc run`` of the 10 s reference drive at window 50 moves about 16.7k publications and
19.7k takes (13k of them the drive's sensor messages), so these figures times those counts are
its floor (README "Speed").

Usage: .venv/bin/python benchmarks/bench_rclpy_floor.py [--count N] [--events]
"""
from __future__ import annotations

import argparse
import array
import os
import time
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def cpu() -> float:
    t = os.times()
    return t.user + t.system


def run(kind: str, count: int, events: bool) -> tuple[float, float, float, float]:
    import rclpy
    from diagnostic_msgs.msg import KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from roadcalc_ros.msg import WrenchWindow
    from roadcalc_ros.nodes.common import WINDOW_QOS

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        pub_node = rclpy.create_node("floor_pub", context=ctx, namespace=f"/floor_{os.getpid()}")
        sub_node = rclpy.create_node("floor_sub", context=ctx, namespace=f"/floor_{os.getpid()}")
        if kind.startswith("WrenchWindow"):
            n = int(kind.split("/")[1])
            cls = WrenchWindow

            def make(i):
                m = WrenchWindow()
                m.wheel, m.first_sample, m.sample_period = "fl", i * n, 1e-3
                m.wrench = array.array("d", bytes(8 * 6 * n))
                return m
        elif kind == "JointState":
            cls = JointState

            def make(i):
                m = JointState()
                m.name = ["fl", "fr", "rl", "rr"]
                m.position = [0.1 * i, 0.2, 0.3, 0.4]
                m.velocity = [1.0, 2.0, 3.0, 4.0]
                return m
        else:
            cls = KeyValue

            def make(i):
                return KeyValue(key="inversion_fl", value=str(i))
        got = [0]
        sub_node.create_subscription(cls, "floor", lambda m: got.__setitem__(0, got[0] + 1),
                                     WINDOW_QOS)
        pub = pub_node.create_publisher(cls, "floor", WINDOW_QOS)
        if events:
            from rclpy.experimental import EventsExecutor
            ex = EventsExecutor(context=ctx)
        else:
            ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(pub_node)
        ex.add_node(sub_node)
        t_end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        msgs = [make(i) for i in range(count)]
        w0, c0 = time.perf_counter(), cpu()
        for m in msgs:
            pub.publish(m)
        w1, c1 = time.perf_counter(), cpu()
        t_end = time.monotonic() + 60.0
        while got[0] < count and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        w2, c2 = time.perf_counter(), cpu()
        if got[0] < count:
            raise RuntimeError(f"{kind}: {got[0]} of {count} received")
        ex.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
        return (w1 - w0) / count, (c1 - c0) / count, (w2 - w1) / count, (c2 - c1) / count
    finally:
        rclpy.try_shutdown(context=ctx)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=3000)
    ap.add_argument("--events", action="store_true", help="rclpy's EventsExecutor instead")
    a = ap.parse_args()
    print(f"rclpy + Fast DDS, one process, {a.count} messages each, "
          f"{'EventsExecutor' if a.events else 'SingleThreadedExecutor'}, load "
          f"{os.getloadavg()[0]:.1f}")
    print(f"  {'type':18s} {'publish us':>11s} {'(cpu)':>7s} {'take us':>9s} {'(cpu)':>7s} "
          f"{'both us':>9s} {'msgs/s':>8s}")
    for kind in ("WrenchWindow/1", "WrenchWindow/50", "WrenchWindow/1000", "JointState",
                 "KeyValue"):
        pw, pc, tw, tc = run(kind, a.count, a.events)
        print(f"  {kind:18s} {pw * 1e6:11.1f} {pc * 1e6:7.1f} {tw * 1e6:9.1f} {tc * 1e6:7.1f} "
              f"{(pw + tw) * 1e6:9.1f} {1.0 / (pw + tw):8.0f}", flush=True)


if __name__ == "__main__":
    main()
