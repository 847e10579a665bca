"""``roadcalc run``: the ROS node suite in one process (replay -> vehicle -> four inversions ->
recorder), writing the same output bag as ``roadcalc invert``."""
from __future__ import annotations

import os
import time
from pathlib import Path

from roadcalc_ros.cli.common import PROG, UsageError


def register(sub) -> None:
    p = sub.add_parser("run", help="the node suite in one process: replay -> vehicle -> four "
                       "inversions -> recorder (same output as invert)")
    p.add_argument("bag", help="recorded drive (rosbag2 directory)")
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--vehicle", default="ref", help="vehicle name or YAML path (default ref)")
    p.add_argument("--surrogate", default="", help="tire-surrogate YAML (default: shipped)")
    p.add_argument("--window", type=int, default=50, help="samples per window (default 50)")
    p.add_argument("--rate", type=float, default=0.0, help="1.0 real time, 0 burst (default)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.add_argument("-v", "--verbose", action="store_true", help="show the nodes' log lines")
    from roadcalc_ros.cli.invert import add_guide_options
    add_guide_options(p)
    p.add_argument("--no-check", action="store_true",
                   help="skip the Theorem-2 check (system AB driven by the profiles)")
    p.set_defaults(func=run)


def run(args) -> int:
    import rclpy

    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.nodes.entry import build_suite, run_nodes

    out = Path(args.output)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
    if args.window < 1:
        raise UsageError(f"--window must be >= 1, got {args.window}")
    drive = read_drive(args.bag)          # bad input fails here, before any node starts
    from roadcalc_ros.cli.invert import sensor_limits
    from roadcalc_ros.io.guidance import SETUP_TOPICS, choose_setup
    from roadcalc_ros.io.sensors import read_sensors
    from roadcalc_ros.io.truth import bag_topics
    setup = choose_setup(args.guide, bag_topics(args.bag), args.bag)
    if setup in SETUP_TOPICS:             # the sensors' input checks, as roadcalc invert
        read_sensors(args.bag, topics=SETUP_TOPICS[setup], limits=sensor_limits(args),
                     t=drive.t, wrench=drive.wrench_array())
    elif setup == "none":
        raise UsageError(f"{args.bag}: no sensor topics and no /truth: the chassis motion is "
                         f"unknown (roadcalc invert --speed runs step 1 unguided)")
    from roadcalc_ros.core import kernels
    kernels.load(("system_a", "sample_map"))   # issue 12: before the drive starts, not during it
    nodes = []

    def build(context):
        nodes[:] = build_suite(context, bag=str(args.bag), output=str(out), window=args.window,
                               rate=args.rate, vehicle=args.vehicle, surrogate=args.surrogate,
                               overwrite=args.overwrite, namespace=f"/roadcalc_{os.getpid()}",
                               guide=setup)
        return nodes

    context = rclpy.Context()
    # the nodes' INFO lines only with --verbose: the command prints its own summary
    rclpy.init(args=[PROG, "--ros-args", "--log-level", "info" if args.verbose else "warn"],
               context=context)
    t0 = time.perf_counter()
    try:
        status = run_nodes(build, prog=f"{PROG} run", context=context)
    finally:
        rclpy.try_shutdown(context=context)
    wall = time.perf_counter() - t0
    if status != 0:
        return status
    sim = drive.n * drive.sample_period
    rec = nodes[0]
    print(f"roadcalc run: {drive.n} samples x 4 wheels ({sim:.3f} s) in {wall:.2f} s wall, "
          f"{sim / wall:.1f} x real time, step 1 guided by "
          f"{'/truth' if setup == 'truth' else f'the {setup} sensors'} -> {out}")
    print(rec.done.result()[1])
    for n in nodes[2:6]:
        s = getattr(n, "last_statistics", None)
        if s:
            print(f"  inversion {n.wheel}: {int(s['samples'])} samples, solve "
                  f"{s['solve_ms_per_window']:.3f} ms/window, latency p50 {s['latency_p50_ms']:.1f} ms, "
                  f"p99 {s['latency_p99_ms']:.1f} ms")
    if not args.no_check:
        from roadcalc_ros.cli.invert import theorem2_check
        guidance = None
        if setup in SETUP_TOPICS:
            # the vehicle node's guidance, computed offline from the same sensors (it is the
            # same estimator: live == offline, test_suite_sensors)
            from roadcalc_ros.io.config import load_vehicle
            from roadcalc_ros.io.guidance import prepare_guidance
            guidance = prepare_guidance(args.bag, drive, setup, load_vehicle(args.vehicle),
                                        limits=sensor_limits(args))
        print(theorem2_check(out, vehicle=args.vehicle, surrogate=args.surrogate or None,
                             reference_bag=str(args.bag), guidance=guidance))
    return 0
