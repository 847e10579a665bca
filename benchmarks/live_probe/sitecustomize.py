"""Benchmark-only probe (issue 12, bench_live_hops.py): imported at start-up by every Python
process whose PYTHONPATH holds this directory and whose environment sets ROADCALC_PROBE_DIR.
Appends to ROADCALC_PROBE_DIR/<pid>.txt, one line per event, CLOCK_MONOTONIC seconds (shared by
the processes): ``pub topic first_sample t`` per window message published, ``sub topic
first_sample t0 t1`` per subscription callback (taken .. returned), ``take topic first_sample
t rx`` per window message taken from a polled subscription (nodes.common.PolledSubscription.
take_all, issue 12: taken at t, received by DDS at rx - its reception stamp on the monotonic
clock, -1 if none), ``timer period t0 t1``, ``gc gen t0 t1`` per collection longer than
0.2 ms, ``subscribe topic`` per window subscription made, ``cpu t user+system`` every 0.2 s at a
window's arrival or a publication. No effect on what the nodes compute."""
import os

_DIR = os.environ.get("ROADCALC_PROBE_DIR")
if _DIR:
    import gc
    import struct
    import time

    _fd = os.open(os.path.join(_DIR, f"{os.getpid()}.txt"), os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    _mono = time.monotonic

    def _w(s):
        os.write(_fd, (s + "\n").encode())

    def _first(b):
        """first_sample of a window message's CDR bytes (header, 2 strings, uint64), or -1."""
        try:
            off = 4 + 8
            (n,) = struct.unpack_from("<I", b, off)
            off += 4 + n
            off += (-(off - 4)) % 4
            (n,) = struct.unpack_from("<I", b, off)
            off += 4 + n
            off += (-(off - 4)) % 8
            return struct.unpack_from("<Q", b, off)[0]
        except Exception:
            return -1

    _gc0 = [0.0]

    def _gc(phase, info):
        if phase == "start":
            _gc0[0] = _mono()
        else:
            t = _mono()
            if t - _gc0[0] > 2e-4:
                _w(f"gc {info['generation']} {_gc0[0]:.6f} {t:.6f}")
    gc.callbacks.append(_gc)

    import rclpy.node
    import rclpy.publisher

    _pub = rclpy.publisher.Publisher.publish
    _cpu_t = [0.0]
    _names = {}

    def publish(self, msg):
        _pub(self, msg)
        t = _mono()
        if t - _cpu_t[0] > 0.2:
            _cpu_t[0] = t
            c = os.times()
            _w(f"cpu {t:.6f} {c.user + c.system:.3f}")
        name = _names.get(id(self))
        if name is None:
            name = _names[id(self)] = self.topic_name
        if name.endswith("_window"):
            if not isinstance(msg, (bytes, bytearray, memoryview)):
                fs = getattr(msg, "first_sample", -1)
            else:
                fs = _first(bytes(msg[:64]))
            _w(f"pub {name} {fs} {t:.6f}")
    rclpy.publisher.Publisher.publish = publish

    _cs = rclpy.node.Node.create_subscription

    def create_subscription(self, msg_type, topic, callback, *a, **k):
        if not topic.endswith("_window"):
            return _cs(self, msg_type, topic, callback, *a, **k)
        _w(f"subscribe {topic}")       # (a polled subscription's callback never runs)
        full = []

        def cb(m):
            t0 = _mono()
            if t0 - _cpu_t[0] > 0.2:
                _cpu_t[0] = t0
                c = os.times()
                _w(f"cpu {t0:.6f} {c.user + c.system:.3f}")
            try:
                return callback(m)
            finally:
                fs = _first(m[:64]) if isinstance(m, bytes) else getattr(m, "first_sample", -1)
                _w(f"sub {full[0] if full else topic} {fs} {t0:.6f} {_mono():.6f}")
        sub = _cs(self, msg_type, topic, cb, *a, **k)
        full.append(sub.topic_name)
        return sub
    rclpy.node.Node.create_subscription = create_subscription

    try:        # polled subscriptions (issue 12): no callback, their takes are logged instead
        from roadcalc_ros.nodes import common as _common

        _take_all = _common.PolledSubscription.take_all

        def take_all(self, limit=100_000, *, info=False):
            got = _take_all(self, limit, info=True)
            name = self.sub.topic_name
            if got and name.endswith("_window"):
                t = _mono()
                off = time.time_ns() - time.monotonic_ns()
                for m, i in got:
                    rx = (i or {}).get("received_timestamp") or 0
                    r = (rx - off) * 1e-9 if rx > 0 else -1.0
                    fs = _first(m[:64]) if isinstance(m, bytes) else getattr(m, "first_sample", -1)
                    _w(f"take {name} {fs} {t:.6f} {r:.6f}")
            return got if info else [m for m, _ in got]
        _common.PolledSubscription.take_all = take_all
    except Exception:
        pass

    _ct = rclpy.node.Node.create_timer

    def create_timer(self, period, callback, *a, **k):
        def cb():
            t0 = _mono()
            try:
                return callback()
            finally:
                t1 = _mono()
                if t1 - t0 > 1e-4:
                    _w(f"timer {period} {t0:.6f} {t1:.6f}")
        return _ct(self, period, cb, *a, **k)
    rclpy.node.Node.create_timer = create_timer
