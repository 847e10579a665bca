"""Where the wall time of a one-process burst goes (issue 12: ``roadcalc run``, window 50).

Runs the suite in one process (``build_suite``: replay -> vehicle -> four inversions ->
recorder, one executor, as ``bench_suite.py``'s one-process burst) on the last ``--span`` s of
the reference drive and times, around every callback the executor calls and every publish the
nodes make (``time.perf_counter``, ~1 us per call added):

- ``numerics``: step 1 (the vehicle node's ``compute_time``: RK4 + the sensor guidance's
  estimator, whose per-sample Python is in core) and the inverters' ``push`` (their
  ``solve_times``, with the surrogate's own input checks);
- ``publish``: rclpy's ``Publisher.publish`` (conversion of the Python message + Fast DDS
  write, one process: the reader's copy too);
- ``bag close``: the recorder's finalisation (MCAP summary, metadata.yaml), inside the data phase;
- ``our Python``: the rest of the callbacks (validation, alignment, bookkeeping, messages);
- ``executor + take``: the rest of the wall (rclpy's EventsExecutor: wait, take - the
  nodes take windows and sensor messages as CDR bytes, progress reports as Python
  messages -, the call, this script's spin loop).

and then the floor: a bare publisher -> subscriber pair in one process (the suite's QoS of
each type, its executor, messages published in batches of a replay tick and taken after each,
sensor messages drained in the callback as vehicle_node does) moving the same number of
messages of each type as the suite moves them (raw where it is raw; and, for comparison, all
as Python messages), i.e. what rclpy + Fast DDS alone cost
for the run's messages, and the bound that leaves: floor + numerics + bag close, the wall with
none of our Python. All figures per window (of all four wheels) and in total.

    .venv/bin/python benchmarks/bench_burst_breakdown.py [--span 4] [--window 50]
        [--guides truth ins] [--repeat 3] [--floor-count 2000]
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
os.environ.setdefault("ROS_DOMAIN_ID", str(170 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_roslog_"))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import rclpy  # noqa: E402

from roadcalc_ros.io.bags import read_drive  # noqa: E402
from roadcalc_ros.nodes.entry import build_suite, make_executor  # noqa: E402


class Meter:
    """Accumulated perf_counter time and calls per key; nested meters subtract (callback time
    is net of the publishes made inside it)."""

    def __init__(self):
        self.t = collections.Counter()
        self.n = collections.Counter()
        self.stack = []

    def wrap(self, key, fn):
        def timed(*a, **k):
            t0 = time.perf_counter()
            self.stack.append(0.0)
            try:
                return fn(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                inner = self.stack.pop()
                self.t[key] += dt - inner
                self.n[key] += 1
                if self.stack:
                    self.stack[-1] += dt
        return timed


def kind_of(msg_type) -> str:
    return msg_type.__name__


def no_args(fn):
    """A timer callback without parameters (rclpy passes TimerInfo to one that takes any)."""
    import inspect

    def call():
        return fn()
    call.__signature__ = inspect.Signature()   # (rclpy inspects it at every call otherwise)
    return call


def instrument(nodes, meter, only_new=False):
    """Wrap every subscription's and timer's callback and every publisher's publish
    (``only_new``: the timers made since, e.g. the progress reporters' at their first report)."""
    for nd in nodes:
        name = type(nd).__name__.replace("Node", "").lower()
        for tm in nd.timers:
            if not getattr(tm, "_bd_wrapped", False):
                tm.callback = no_args(meter.wrap(("timer", name, ""), tm.callback))
                tm._bd_wrapped = True
        if only_new:
            continue
        for sub in nd.subscriptions:
            sub.callback = meter.wrap(("cb", name, kind_of(sub.msg_type)), sub.callback)
        for pub in nd.publishers:
            typ = kind_of(pub.msg_type)
            pub.publish = meter.wrap(("pub", name, typ), pub.publish)
        close = getattr(nd, "close", None)
        if close is not None:
            nd.close = meter.wrap(("close", name, ""), close)
        sensors = getattr(nd, "sensors", None)
        if sensors is not None and hasattr(sensors, "publish_many"):
            # the replay's sensor messages: published a batch per call (timed as publishes,
            # counted per message)
            sensors.publish_many = _wrap_many(meter, name, sensors.publish_many)


def _wrap_many(meter, name, fn):
    def many(pub, items):
        key = ("pub", name, kind_of(pub.msg_type))
        timed = meter.wrap(key, fn)
        timed(pub, items)
        meter.n[key] += len(items) - 1
    return many


def run_suite(bag, out, window, offset, guide):
    from bench_suite import warm_up_in_process

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        nodes = build_suite(ctx, bag=str(bag), output=str(out), namespace=f"/bd_{os.getpid()}",
                            window=window, rate=0.0, start_offset=offset, overwrite=True,
                            guide=guide)
        ex = make_executor(ctx)
        warm_up_in_process(nodes)
        meter = Meter()
        for nd in nodes:
            ex.add_node(nd)
        replay = nodes[-1]
        while replay.t_wall0 is None:
            ex.spin_once(timeout_sec=0.01)
        instrument(nodes, meter)
        n_timers = sum(len(list(nd.timers)) for nd in nodes)
        t0, c0 = time.perf_counter(), time.process_time()
        while not nodes[0].done.done():
            ex.spin_once(timeout_sec=0.01)
            if sum(len(list(nd.timers)) for nd in nodes) != n_timers:   # made since: wrap them too
                instrument(nodes, meter, only_new=True)
                n_timers = sum(len(list(nd.timers)) for nd in nodes)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        num_step1 = nodes[1].compute_time_total
        num_inv = sum(nd.solve_time_total if hasattr(nd, "solve_time_total") else   # (older trees)
                      nd.last_statistics["solve_ms_per_window"] * 1e-3
                      * nd.last_statistics["windows"] for nd in nodes[2:6])
        sensors = dict(getattr(getattr(nodes[1], "inbox", None), "received", {}) or {})
        return dict(wall=wall, cpu=cpu, step1=num_step1, inv=num_inv, meter=meter,
                    windows=len(replay.windows), sensors=sensors)
    finally:
        rclpy.try_shutdown(context=ctx)


def takes_from(meter):
    """Messages taken per type (one callback each) and published per type."""
    takes, pubs = collections.Counter(), collections.Counter()
    for (what, _node, typ), n in meter.n.items():
        if what == "cb":
            takes[typ] += n
        elif what == "pub":
            pubs[typ] += n
    return takes, pubs


def sample_message(typ: str, n: int):
    """A message of the type as the suite sends it (window of n samples)."""
    import array

    from diagnostic_msgs.msg import KeyValue
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState

    from roadcalc_ros import msg as rmsg

    if typ in ("WrenchWindow", "SpindleStateWindow", "RoadProfileWindow"):
        m = getattr(rmsg, typ)()
        m.wheel, m.first_sample, m.sample_period = "fl", 1000, 1e-3
        m.header.frame_id = "fl_spindle"
        for f in {"WrenchWindow": ("wrench",), "RoadProfileWindow": ("displacement",),
                  "SpindleStateWindow": ("position", "velocity", "acceleration")}[typ]:
            setattr(m, f, array.array("d", bytes(8 * 6 * n)))
        return m
    if typ == "JointState":
        return JointState(name=["fl", "fr", "rl", "rr"], position=[0.1] * 4, velocity=[1.0] * 4)
    if typ == "Imu":
        m = Imu()
        m.header.frame_id = "imu_link"
        return m
    if typ == "Odometry":
        m = Odometry()
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        return m
    if typ == "KeyValue":
        return KeyValue(key="/bd/inversion_fl", value="123456")
    return None


#: messages published back to back in the floor pair before they are taken (about what one
#: replay tick of a window-50 burst publishes of the 1 kHz joint states)
BATCH = 250


def floor_per_message(kinds, window, count, raw=True):
    """{type: (publish s, take s)} per message of a bare publisher -> subscriber pair in one
    process: the suite's QoS of the type, the run's executor, ``count`` messages published
    back to back in batches of :data:`BATCH`, each batch taken (executor wait + take + an empty
    callback) before the next, each as the suite moves it: ``raw``
    (the default): sensor messages published as CDR bytes (the replay's serialized batch),
    windows and sensors taken as bytes (the nodes' raw subscriptions), progress reports as
    Python messages; ``raw=False``: everything as Python messages (the suite before issue 12's
    raw subscriptions)."""
    from rclpy.serialization import serialize_message

    from roadcalc_ros.nodes.common import WINDOW_QOS
    from roadcalc_ros.nodes.sensors import SENSOR_QOS, SensorPublisher

    out = {}
    for typ in kinds:
        msg = sample_message(typ, window)
        if msg is None:
            continue
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        try:
            a = rclpy.create_node("floor_pub", context=ctx, namespace=f"/floor_{os.getpid()}")
            b = rclpy.create_node("floor_sub", context=ctx, namespace=f"/floor_{os.getpid()}")
            got = [0]
            subs = []
            sensor = typ in ("JointState", "Imu", "Odometry")

            def cb(m):
                got[0] += 1
                if sensor and raw:   # as vehicle_node._drain_sensor: the queued ones taken too
                    sub = subs[0]
                    with sub.handle:
                        take = sub.handle.take_message
                        while take(sub.msg_type, True) is not None:
                            got[0] += 1
            # the suite's QoS of the type: sensors SENSOR_QOS (KEEP_ALL, depth 20000), the rest
            # WINDOW_QOS (depth 1000)
            qos = SENSOR_QOS if sensor else WINDOW_QOS
            subs.append(b.create_subscription(type(msg), "floor", cb, qos,
                                              raw=raw and typ != "KeyValue"))
            pub = a.create_publisher(type(msg), "floor", qos)
            if raw and sensor:        # CDR bytes, published as the replay does (publish_many)
                msg = serialize_message(msg)
            ex = make_executor(ctx)
            ex.add_node(a)
            ex.add_node(b)
            t_end = time.monotonic() + 10
            while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.05)
            best = None
            # in batches of at most BATCH messages, each taken before the next is published, as
            # the suite's replay publishes a tick's messages and the consumers take them: all
            # ``count`` back to back kept them all in the writer's and the reader's histories,
            # which costs Fast DDS more per message the longer they are (2000 joint states:
            # ~20-30 us per publish against ~5-9 us for 250, and the suite's publish_raw ~6-8 us)
            for _ in range(2):
                got[0] = 0
                t_pub = t_take = 0.0
                for lo in range(0, count, BATCH):
                    k = min(BATCH, count - lo)
                    w0 = time.perf_counter()
                    if raw and sensor:
                        SensorPublisher.publish_many(pub, [msg] * k)
                    else:
                        for _ in range(k):
                            pub.publish(msg)
                    w1 = time.perf_counter()
                    t_end = time.monotonic() + 60
                    while got[0] < lo + k and time.monotonic() < t_end:
                        ex.spin_once(timeout_sec=0.1)
                    w2 = time.perf_counter()
                    t_pub += w1 - w0
                    t_take += w2 - w1
                r = (t_pub / count, t_take / count)
                best = r if best is None or sum(r) < sum(best) else best
            # one at a time, as in the suite (publish, then the executor takes it): the
            # per-message wake-up of the executor (Fast DDS's listener thread -> the
            # EventsExecutor's queue) that a back-to-back batch does not pay
            got[0] = 0
            w0 = time.perf_counter()
            for i in range(count // 2):
                if raw and sensor:
                    SensorPublisher.publish_many(pub, [msg])
                else:
                    pub.publish(msg)
                while got[0] <= i:
                    ex.spin_once(timeout_sec=0.1)
            one = (time.perf_counter() - w0) / (count // 2)
            out[typ] = (*best, one)
            ex.shutdown()
        finally:
            rclpy.try_shutdown(context=ctx)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--span", type=float, default=4.0)
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--guides", nargs="+", default=["truth", "ins"])
    ap.add_argument("--repeat", type=int, default=3, help="runs per guide (the fastest is shown)")
    ap.add_argument("--floor-count", type=int, default=2000)
    args = ap.parse_args()
    bag = sorted(REPO.glob("bags/ref_*"))[0]
    d = read_drive(bag)
    offset = max(0.0, float(d.t[-1] - d.t[0]) - args.span)
    n = d.n - int(round(offset / d.sample_period))
    sim = n * d.sample_period
    print(f"drive {bag.name}, last {sim:.3f} s, window {args.window}, executor "
          f"{os.environ.get('ROADCALC_EXECUTOR', 'auto')}, load {os.getloadavg()[0]:.1f}")
    floors, floors_py = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for g in args.guides:
            runs = [run_suite(bag, Path(tmp) / f"{g}{i}", args.window, offset, g)
                    for i in range(args.repeat)]
            r = min(runs, key=lambda x: x["wall"])
            m = r["meter"]
            W = r["windows"]
            pub = sum(v for k, v in m.t.items() if k[0] == "pub")
            close = sum(v for k, v in m.t.items() if k[0] == "close")
            cbs = sum(v for k, v in m.t.items() if k[0] in ("cb", "timer"))
            numer = r["step1"] + r["inv"]
            ours = cbs - numer
            execu = r["wall"] - cbs - pub - close
            print(f"\nguide {g}: data phase wall {r['wall']:.3f} s = {sim / r['wall']:.1f} x real "
                  f"time (CPU {r['cpu']:.3f} s; best of {args.repeat}: "
                  f"{', '.join(format(x['wall'], '.3f') for x in runs)}), {W} windows x 4 wheels")
            print(f"  {'part':34s} {'total [s]':>9s} {'per window [ms]':>15s} {'share':>6s}")
            for label, v in (("numerics: step 1", r["step1"]), ("numerics: 4 inverters", r["inv"]),
                             ("our Python in callbacks", ours), ("rclpy publish", pub),
                             ("bag close (recorder)", close),
                             ("executor + take (rest of wall)", execu)):
                print(f"  {label:34s} {v:9.3f} {v / W * 1e3:15.3f} {v / r['wall']:6.1%}")
            print("  our Python per callback kind [us per call] (calls):")
            for k in sorted(m.t, key=lambda k: -m.t[k]):
                if k[0] in ("cb", "timer"):
                    extra = 0.0
                    if k[1] == "vehicle" and k[2] == "WrenchWindow":
                        extra = r["step1"]       # (step 1 runs in these, and in the timer)
                    if k[1] == "inversion" and k[0] == "cb":
                        extra = 0.0
                    print(f"    {k[0]:5s} {k[1]:9s} {k[2]:19s} {m.t[k] / m.n[k] * 1e6:8.1f} "
                          f"({m.n[k]}; total {m.t[k]:.3f} s incl. numerics)")
            takes, pubs = takes_from(m)
            for attr, typ in (("joints", "JointState"), ("imu", "Imu"), ("odom", "Odometry")):
                if r["sensors"].get(attr):   # taken inside the vehicle's callbacks too
                    takes[typ] = r["sensors"][attr]
            print("  messages: taken " + ", ".join(f"{t} {c}" for t, c in takes.items())
                  + "; published " + ", ".join(f"{t} {c}" for t, c in pubs.items()))
            kinds = sorted((set(takes) | set(pubs)) - set(floors))
            floors.update(floor_per_message(kinds, args.window, args.floor_count))
            floors_py.update(floor_per_message(kinds, args.window, args.floor_count, raw=False))
            fl = sum(pubs[t] * floors[t][0] + takes[t] * floors[t][1] for t in floors)
            # one at a time: publish + take of each delivery (a window published once and
            # taken by three nodes: one publish + three takes; counted as takes x the pair's
            # round trip, the publishes beyond the takes as publishes)
            fl_one = sum(takes[t] * floors[t][2] + max(0, pubs[t] - takes[t]) * floors[t][0]
                         for t in floors)
            fl_py = sum(pubs[t] * floors_py[t][0] + takes[t] * floors_py[t][1] for t in floors_py)
            unknown = [t for t in set(takes) | set(pubs) if t not in floors]
            print(f"  floor (bare pair, same messages): {fl:.3f} s = {fl / W * 1e3:.3f} ms per "
                  f"window, {fl / r['wall']:.0%} of the wall"
                  + (f" (not measured: {', '.join(unknown)})" if unknown else ""))
            print(f"  floor one message at a time (publish, then take: a paced run's case): "
                  f"{fl_one:.3f} s = {fl_one / W * 1e3:.3f} ms per window")
            print(f"  floor with every message a Python message (no raw publish or take): "
                  f"{fl_py:.3f} s = {fl_py / W * 1e3:.3f} ms per window")
            # (the batched floor: a burst's replay publishes a tick's messages, the consumers
            # take them after it - the one-at-a-time round trip is the paced run's, not this)
            bound = fl + numer + close
            print(f"  bound with none of our Python: floor + numerics + bag close = {bound:.3f} s "
                  f"-> at most {sim / bound:.1f} x real time (now {sim / r['wall']:.1f})")
            print("    per message [us] publish/take: " + ", ".join(
                f"{t} {floors[t][0] * 1e6:.0f}/{floors[t][1] * 1e6:.0f} "
                f"(one at a time {floors[t][2] * 1e6:.0f})" for t in floors)
                  + "; as Python messages " + ", ".join(
                f"{t} {floors_py[t][0] * 1e6:.0f}/{floors_py[t][1] * 1e6:.0f}" for t in floors_py))


if __name__ == "__main__":
    main()
