"""Where the live latency goes (issue 12): the one-process suite at rate 1, every callback timed.

Wraps the nodes' callbacks (replay tick, vehicle wrench/sensor windows and its timer, the
inversions' windows, the recorder's windows and bag flushes) with wall-clock and CPU timers and
prints, per window of the drive, the chain replay publication -> state windows published ->
last profile window published, and per callback kind its CPU time per window (median / p99 /
max [ms]) and how often it ran between a window's publication and its last profile (on the
critical path of the single executor thread).

    .venv/bin/python benchmarks/bench_live_path.py [--window 50] [--guide truth] [--span 3]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_roslog_"))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import numpy as np  # noqa: E402
import rclpy  # noqa: E402

from roadcalc_ros.io.bags import read_drive  # noqa: E402

EVENTS: list = []      # (kind, t_start, t_end, cpu) of every wrapped call
MARKS: list = []       # (kind, t, first_sample, n) of publications


def timed(kind, fn):
    def wrapper(self, *a, **k):
        t0, c0 = time.monotonic(), time.thread_time()
        try:
            return fn(self, *a, **k)
        finally:
            EVENTS.append((kind(self, *a) if callable(kind) else kind, t0, time.monotonic(),
                           time.thread_time() - c0))
    return wrapper


def instrument():
    from roadcalc_ros.nodes import inversion, recorder, replay, vehicle
    V, I, R, P = vehicle.VehicleNode, inversion.InversionNode, recorder.RecorderNode, replay.ReplayNode
    P._tick = timed("replay tick", P._tick)
    V._on_window = timed("vehicle wrench", V._on_window)
    V._on_sensor = timed("vehicle sensor", V._on_sensor)
    V._flush_sensors = timed("vehicle sensor timer", V._flush_sensors)
    I._on_window = timed(lambda s, kind, m: f"inversion {kind}", I._on_window)
    R._on_window = timed(lambda s, topic, m: "recorder " + topic.rsplit("/", 1)[-1], R._on_window)
    R._flush = timed("recorder flush", R._flush)

    def mark(kind, pub_fn, first_n):
        def wrapper(self, out, final):
            r = pub_fn(self, out, final)
            f, n = first_n(self, out)
            if n:
                MARKS.append((kind, time.monotonic(), f, n))
            return r
        return wrapper
    V._publish = mark("state", V._publish, lambda s, o: (s.drive_first + o[0], o[1].shape[1]))
    I._publish = mark("profile", I._publish, lambda s, o: (s.drive_first + o[0], o[1].shape[0]))
    orig = P._publish

    def rep(self, k):
        orig(self, k)
        f, stop = self.windows[k]
        MARKS.append(("wrench", time.monotonic(), f, stop - f))
    P._publish = rep


def pct(a):
    a = np.asarray(a, dtype=float) * 1e3
    if not a.size:
        return "—"
    return f"{np.median(a):.2f} / {np.percentile(a, 99):.2f} / {a.max():.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--guide", default="truth")
    ap.add_argument("--span", type=float, default=3.0)
    ap.add_argument("--look", type=int, default=5, help="look-ahead samples (step 1 + inverter)")
    ap.add_argument("--show", type=int, default=0, help="print the callbacks of this many windows")
    args = ap.parse_args()
    instrument()
    from benchmarks.bench_suite import stats_latency, suite_in_process, worst
    bag = sorted(REPO.glob("bags/ref_*"))[0]
    d = read_drive(bag)
    offset = max(0.0, float(d.t[-1] - d.t[0]) - args.span)
    with tempfile.TemporaryDirectory() as tmp:
        _, st, _ = suite_in_process(bag, Path(tmp) / "out", args.window, 1.0, offset,
                                    guide=args.guide, executor="events")
    lat = worst([stats_latency(x) for x in st])
    print(f"window {args.window}, guide {args.guide}, load {os.getloadavg()[0]:.1f}: ready "
          f"p50/p99/max {'/'.join(f'{x:.1f}' for x in lat['ready'])} ms, steady ready "
          f"{'/'.join(f'{x:.1f}' for x in lat['steady_ready'])} ms")
    wr = [(t, f, n) for k, t, f, n in MARKS if k == "wrench"]
    states = [(t, f, n) for k, t, f, n in MARKS if k == "state"]
    profs = [(t, f, n) for k, t, f, n in MARKS if k == "profile"]
    # per replay window: the time its samples' state and (all four wheels') profile came out
    chain = []
    for t, f, n in wr[1:-1]:
        last = f + n - 1 - args.look          # the last profile sample this window completes
        ts = [ts for ts, fs, ns in states if fs <= last + 2 < fs + ns]
        tp = [tp for tp, fp, np_ in profs if fp <= last < fp + np_]
        if ts and len(tp) >= 4:
            chain.append((t, ts[0] - t, max(tp[:4]) - t))
    if chain:
        c = np.array(chain)
        print(f"chain per window [ms] median / p99 / max: replay publication -> state window "
              f"{pct(c[:, 1])}; -> last of the four profile windows {pct(c[:, 2])} "
              f"({len(chain)} windows)")
    if chain:
        fl = [(t0, t1) for kind, t0, t1, _ in EVENTS if kind == "recorder flush"]
        hit = np.array([any(a <= f0 < a + dp for f0, _ in fl) for a, _, dp in chain])
        for name, m in (("with", hit), ("without", ~hit)):
            print(f"  windows {name} a recorder flush on their path: {int(m.sum())}, last profile "
                  f"{pct(c[m, 2])} ms")
    by = defaultdict(list)
    on_path = defaultdict(float)
    spans = [(t, t + dp) for t, _, dp in chain]
    for kind, t0, t1, cpu in EVENTS:
        by[kind].append((t1 - t0, cpu))
    for kind, t0, t1, cpu in EVENTS:
        for a, b in spans:
            if a <= t0 < b:
                on_path[kind] += t1 - t0
                break
    nwin = max(1, len(chain))
    for t, _, dp in chain[len(chain) // 2:len(chain) // 2 + args.show]:
        seq = [(t0 - t, t1 - t0, kind) for kind, t0, t1, _ in EVENTS
               if t - 0.0005 <= t0 < t + dp and kind != "replay tick"]
        print(f"window at {t:.3f}: last profile +{dp * 1e3:.2f} ms: " + ", ".join(
            f"{kind} +{a * 1e3:.2f} ({d * 1e3:.2f})" for a, d, kind in sorted(seq)))
    print("| callback | calls | wall per call med / p99 / max [ms] | CPU per call med / p99 / max "
          "[ms] | wall on the critical path per window [ms] |")
    print("|---|---|---|---|---|")
    for kind in sorted(by):
        v = np.array(by[kind])
        print(f"| {kind} | {len(v)} | {pct(v[:, 0])} | {pct(v[:, 1])} | "
              f"{on_path[kind] / nwin * 1e3:.3f} |")


if __name__ == "__main__":
    main()
