"""Profile of the one-process burst (issue 12): cProfile over the data phase of
``build_suite`` (replay -> vehicle -> four inversions -> recorder, rate 0), i.e. what the
Python of the callbacks costs per function; prints the top entries by own time and by
cumulative time, and the run's wall and CPU time (``time.process_time``).

    .venv/bin/python benchmarks/profile_burst.py [--span 4] [--window 50] [--guide truth]
        [--top 40] [--repeat 1] [--no-profile]
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_roslog_"))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import rclpy  # noqa: E402

from roadcalc_ros.io.bags import read_drive  # noqa: E402
from roadcalc_ros.nodes.entry import build_suite, make_executor  # noqa: E402


def run(bag, out, window, offset, guide, profile):
    from bench_suite import warm_up_in_process

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        nodes = build_suite(ctx, bag=str(bag), output=str(out), namespace=f"/pb_{os.getpid()}",
                            window=window, rate=0.0, start_offset=offset, overwrite=True,
                            guide=guide)
        ex = make_executor(ctx)
        warm_up_in_process(nodes)
        for nd in nodes:
            ex.add_node(nd)
        replay = nodes[-1]
        while replay.t_wall0 is None:
            ex.spin_once(timeout_sec=0.01)
        prof = cProfile.Profile() if profile else None
        t0, c0 = time.perf_counter(), time.process_time()
        if prof is not None:
            prof.enable()
        while not nodes[0].done.done():
            ex.spin_once(timeout_sec=0.01)
        if prof is not None:
            prof.disable()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return wall, cpu, prof
    finally:
        rclpy.try_shutdown(context=ctx)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--span", type=float, default=4.0)
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--guide", default="truth")
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--sort", default="tottime")
    args = ap.parse_args()
    bag = sorted(REPO.glob("bags/ref_*"))[0]
    d = read_drive(bag)
    offset = max(0.0, float(d.t[-1] - d.t[0]) - args.span)
    sim = (d.n - int(round(offset / d.sample_period))) * d.sample_period
    with tempfile.TemporaryDirectory() as tmp:
        res = []
        for i in range(args.repeat):
            wall, cpu, prof = run(bag, Path(tmp) / f"o{i}", args.window, offset, args.guide,
                                  not args.no_profile)
            res.append((wall, cpu))
            print(f"run {i}: wall {wall:.3f} s = {sim / wall:.1f} x real time, CPU {cpu:.3f} s "
                  f"= {sim / cpu:.1f} x", flush=True)
        if prof is not None:
            st = pstats.Stats(prof)
            st.sort_stats(args.sort).print_stats(args.top)
        print(f"tree {REPO}, window {args.window}, guide {args.guide}, {sim:.3f} s drive: "
              f"best wall {min(w for w, _ in res):.3f} s, best CPU {min(c for _, c in res):.3f} s "
              f"({'profiled' if not args.no_profile else 'not profiled'})")


if __name__ == "__main__":
    main()
