"""Our Python per window in the inversion and recorder callbacks (issue 12), without DDS.

Four inversion nodes (one per wheel) and a recorder of the twelve window streams, in one
process, fed a synthetic 1 kHz drive window by window as CDR bytes straight into their
subscription callbacks (``_on_window``: nothing queued behind a window, i.e. the live pattern,
one window per callback); the profile windows the inversions publish are captured and fed to
the recorder as the suite's do (not published: rclpy's publish is not in the figures). Prints the time per callback kind (perf_counter around each
call; the inverters' own ``push`` time separately) and the process CPU time per drive, best
and median of ``--repeat`` drives.

``--tree`` runs another checkout's sources (e.g. main's, with main's venv) with the same
script, for side-by-side figures:

    .venv/bin/python benchmarks/bench_node_callbacks.py [--window 50] [--span 4] [--repeat 5]
    /work/main/.venv/bin/python benchmarks/bench_node_callbacks.py --tree /work/main
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=int, default=50, help="samples per window (default 50)")
    ap.add_argument("--span", type=float, default=4.0, help="drive length [s] (default 4)")
    ap.add_argument("--repeat", type=int, default=5, help="drives (default 5)")
    ap.add_argument("--tree", default=str(REPO), help="source tree to run (default this one)")
    ap.add_argument("--profile", action="store_true", help="cProfile one drive, top by own time")
    return ap.parse_args()


ARGS = _args()
sys.path.insert(0, str(Path(ARGS.tree).resolve()))
os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_roslog_"))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import numpy as np  # noqa: E402
import rclpy  # noqa: E402

from roadcalc_ros import WHEELS  # noqa: E402
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow  # noqa: E402
from roadcalc_ros.nodes.common import WindowEncoder  # noqa: E402
from roadcalc_ros.nodes.inversion import InversionNode  # noqa: E402
from roadcalc_ros.nodes.recorder import RecorderNode, default_topics  # noqa: E402

H = 1e-3


def drive(n, seed):
    """A smooth synthetic spindle drive of one wheel (any finite input is a valid inverter
    input): hub position/velocity/acceleration and a wrench about the static load."""
    t = np.arange(n) * H
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.5, 4.0, 6)
    ph = rng.uniform(0, 2 * np.pi, 6)
    amp = np.array([0.01, 0.005, 0.02, 0.002, 0.003, 0.001])
    w = 2 * np.pi * f
    q = amp * np.sin(w * t[:, None] + ph)
    v = amp * w * np.cos(w * t[:, None] + ph)
    a = -amp * w ** 2 * np.sin(w * t[:, None] + ph)
    wr = np.array([50.0, -20.0, 3500.0, 5.0, 30.0, 2.0]) * (1 + 0.1 * np.sin(3 * t[:, None] + ph))
    return t, q, v, a, wr


def windows(n, win):
    """Per window, per wheel: (wrench bytes, state bytes)."""
    enc_w, enc_s = WindowEncoder(WrenchWindow), WindowEncoder(SpindleStateWindow)
    data = {wh: drive(n, i) for i, wh in enumerate(WHEELS)}
    out = []
    t_base = 1.7e9
    for a in range(0, n, win):
        b = min(n, a + win)
        row = {}
        for wh in WHEELS:
            t, q, v, acc, wr = data[wh]
            kw = dict(wheel=wh, first_sample=a, sample_period=H, final=b == n,
                      t0=t_base + float(t[a]))
            row[wh] = (enc_w.encode(**kw, wrench=wr[a:b]),
                       enc_s.encode(**kw, position=q[a:b], velocity=v[a:b], acceleration=acc[a:b]))
        out.append(row)
    return out


class Timer:
    def __init__(self):
        self.t, self.n = {}, {}

    def call(self, key, fn, *a):
        t0 = time.perf_counter()
        fn(*a)
        dt = time.perf_counter() - t0
        self.t[key] = self.t.get(key, 0.0) + dt
        self.n[key] = self.n.get(key, 0) + 1

    def wrap(self, key, fn):
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.t[key] = self.t.get(key, 0.0) + time.perf_counter() - t0
                self.n[key] = self.n.get(key, 0) + 1
        return timed


def one_drive(ctx, wins, out_dir, k, prof=None):
    ns = f"/bnc_{os.getpid()}_{k}"
    invs = {wh: InversionNode(context=ctx, namespace=ns, wheel=wh,
                              parameter_overrides=[]) for wh in WHEELS}
    topics = default_topics(("wrench", "state", "profile"))
    from rclpy.parameter import Parameter
    rec = RecorderNode(context=ctx, namespace=ns, parameter_overrides=[
        Parameter("output", value=str(Path(out_dir) / f"bag{k}")),
        Parameter("topics", value=topics), Parameter("report_progress", value=False)])
    captured = {}
    for wh, node in invs.items():
        pub = node.pub

        def cap(msg, wh=wh):       # (not published: rclpy's publish is not ours)
            captured.setdefault(wh, []).append(msg)
        pub.publish = cap
    for node in invs.values():
        node.prepare(H)
    for node in invs.values():
        if node._warm is not None:
            node._warm.join()
    if rec._warm is not None:
        rec._warm.join()
    tm = Timer()
    # parts inside the callbacks (instance attributes: the nodes' own calls go through them)
    sub = Timer()
    rec._flush = sub.wrap("recorder: bag writing (_flush)", rec._flush)
    for node in invs.values():
        node._publish = sub.wrap("inversion: _publish (encode, latency runs)", node._publish)
        node.inputs.receive = sub.wrap("inversion: JoinedInputs.receive", node.inputs.receive)
        node.aligner.pop = sub.wrap("inversion: Aligner.pop", node.aligner.pop)
        node._take_queued = sub.wrap("inversion: _take_queued", node._take_queued)
        node._process = sub.wrap("inversion: _process", node._process)
    if prof is not None:
        prof.enable()
    cpu0 = time.process_time()
    w0 = time.perf_counter()
    for row in wins:
        for wh in WHEELS:
            wb, sb = row[wh]
            inv = invs[wh]
            tm.call("inversion WrenchWindow", inv._on_window, "wrench", wb)
            tm.call("recorder WrenchWindow", rec._on_window, f"spindle/{wh}/wrench_window", wb)
        for wh in WHEELS:
            wb, sb = row[wh]
            inv = invs[wh]
            tm.call("inversion SpindleStateWindow", inv._on_window, "state", sb)
            tm.call("recorder SpindleStateWindow", rec._on_window, f"spindle/{wh}/state_window", sb)
            for pm in captured.pop(wh, []):
                tm.call("recorder RoadProfileWindow", rec._on_window,
                        f"road/{wh}/profile_window", pm)
    wall = time.perf_counter() - w0
    cpu = time.process_time() - cpu0
    if prof is not None:
        prof.disable()
    solve = sum(n.solve_time_total for n in invs.values())
    ok = rec.closed
    for n in list(invs.values()) + [rec]:
        n.destroy_node()
    return dict(tm=tm, sub=sub, wall=wall, cpu=cpu, solve=solve, closed=ok)


def main():
    n = int(round(ARGS.span / H)) + 1
    wins = windows(n, ARGS.window)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    out_dir = tempfile.mkdtemp(prefix="bench_nodecb_")
    runs = []
    try:
        one_drive(ctx, wins, out_dir, "warm")
        if ARGS.profile:
            import cProfile
            import pstats
            pr = cProfile.Profile()
            one_drive(ctx, wins, out_dir, "prof", pr)
            st = pstats.Stats(pr)
            st.sort_stats("tottime").print_stats(50)
            st.sort_stats("cumulative").print_stats(50)
            return
        for k in range(ARGS.repeat):
            runs.append(one_drive(ctx, wins, out_dir, k))
    finally:
        rclpy.try_shutdown(context=ctx)
    print(f"tree {ARGS.tree}: window {ARGS.window}, {ARGS.span:g} s drive at 1 kHz, "
          f"{len(wins)} windows x 4 wheels, {ARGS.repeat} drives (bag closed: "
          f"{all(r['closed'] for r in runs)})")
    cpus = [r["cpu"] for r in runs]
    print(f"  CPU per drive [s]: best {min(cpus):.4f}, median {statistics.median(cpus):.4f}")
    keys = list(runs[0]["tm"].t)
    print(f"  {'callback':32s} {'calls':>6s} {'best us/call':>13s} {'median us/call':>15s}")
    for key in keys:
        per = [r["tm"].t[key] / r["tm"].n[key] * 1e6 for r in runs]
        print(f"  {key:32s} {runs[0]['tm'].n[key]:6d} {min(per):13.1f} "
              f"{statistics.median(per):15.1f}")
    print(f"  parts inside them, total per drive [ms] (calls): best, median")
    for key in runs[0]["sub"].t:
        tot = [r["sub"].t.get(key, 0.0) * 1e3 for r in runs]
        print(f"    {key:44s} ({runs[0]['sub'].n[key]:4d}) {min(tot):8.2f} "
              f"{statistics.median(tot):8.2f}")
    tot = [r["solve"] * 1e3 for r in runs]
    print(f"    {'inversion: the inverters (solve_time_total)':44s}        {min(tot):8.2f} "
          f"{statistics.median(tot):8.2f}")


if __name__ == "__main__":
    main()
