"""``roadcalc run``: the ROS node suite in one process (replay -> vehicle -> four inversions ->
recorder), writing the same output bag as ``roadcalc invert``."""
from __future__ import annotations

import os
import sys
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
    p.add_argument("--speed", type=float, default=None, metavar="KMH",
                   help="driver target speed [km/h] (default: from the bag's /truth/info)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.add_argument("-v", "--verbose", action="store_true", help="show the nodes' log lines")
    from roadcalc_ros.cli.invert import add_guide_options
    add_guide_options(p)
    p.add_argument("--no-check", action="store_true",
                   help="skip the Theorem-2 check (system AB driven by the profiles)")
    p.set_defaults(func=run)


def preflight(args):
    """Every check of ``roadcalc run`` before any node starts (a set-up error leaves nothing at
    ``-o``): options, output path, the drive, vehicle and surrogate YAML, the step-1 reference,
    the sample rate. Returns the drive."""
    import math

    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.inputs import load_two_step_config
    from roadcalc_ros.io.outputs import check_output, config_inputs

    if args.window < 1:
        raise UsageError(f"--window must be >= 1, got {args.window}")
    if not (math.isfinite(args.rate) and args.rate >= 0):
        raise UsageError(f"--rate must be a finite number >= 0 (1.0 real time, 0 burst), got "
                         f"{args.rate:g}")
    speed = getattr(args, "speed", None)
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise UsageError(f"--speed must be a finite number > 0 [km/h], got {speed:g}")
    check_output(args.output, [args.bag, *config_inputs(args.vehicle, args.surrogate or None)],
                 overwrite=args.overwrite)
    drive = read_drive(args.bag)
    if drive.n < 8:
        raise UsageError(f"{args.bag}: {drive.n} samples, the inversion needs at least 8")
    cfg = load_two_step_config(args.vehicle, args.surrogate or None,
                               target_speed=None if speed is None else speed / 3.6)
    from roadcalc_ros.core.method.rates import check_step1_rate

    if drive.states is None:                  # step 1 runs (vehicle_node): RK4 at the sample rate
        check_step1_rate(cfg.vehicle, 1.0 / drive.sample_period, where=str(args.bag))
    if not args.no_check:                     # the Theorem-2 check runs system AB at that rate
        from roadcalc_ros.core.method.rates import check_ab_rate
        check_ab_rate(cfg.vehicle, cfg.surrogate_model, 1.0 / drive.sample_period,
                      where=str(args.bag), hint="give --no-check, or resample the drive to")
    return drive


def run(args) -> int:
    from roadcalc_ros.io.bags import shared_readers

    with shared_readers():       # the input bag opened once, not eleven times (issue 12)
        return _run(args)


def _run(args) -> int:
    from roadcalc_ros.io.resources import resolve_bag

    args.bag = resolve_bag(args.bag)
    import rclpy

    from roadcalc_ros.nodes.entry import build_suite, run_nodes

    out = Path(args.output)
    drive = preflight(args)           # bad input fails here, before any node starts
    from roadcalc_ros.cli.invert import sensor_limits
    from roadcalc_ros.io.guidance import SETUP_TOPICS, choose_setup
    from roadcalc_ros.io.sensors import read_sensors
    from roadcalc_ros.io.truth import bag_topics
    setup = choose_setup(args.guide, bag_topics(args.bag), args.bag)
    guidance = None
    if setup in SETUP_TOPICS:             # the sensors' input checks, as roadcalc invert
        if args.speed is None:
            # the checks and the driver's target speed fitted from the drive (issue 12: once
            # here, so that vehicle_node need not fit it again; also the Theorem-2 check's)
            from roadcalc_ros.io.config import load_vehicle
            from roadcalc_ros.io.guidance import prepare_guidance
            guidance = prepare_guidance(args.bag, drive, setup, load_vehicle(args.vehicle),
                                        limits=sensor_limits(args))
        else:
            read_sensors(args.bag, topics=SETUP_TOPICS[setup], limits=sensor_limits(args),
                         t=drive.t, wrench=drive.wrench_array())
    elif setup == "none" and args.speed is None:
        raise UsageError(f"{args.bag}: no sensor topics, no /truth and no --speed: the chassis "
                         f"motion is unknown (give --speed KMH to run step 1 unguided)")
    from roadcalc_ros.core import kernels
    kernels.load(("system_a", "sample_map"))   # issue 12: before the drive starts, not during it
    nodes = []

    def build(context):
        nodes[:] = build_suite(context, bag=str(args.bag), output=str(out), window=args.window,
                               rate=args.rate, vehicle=args.vehicle, surrogate=args.surrogate,
                               overwrite=args.overwrite, namespace=f"/roadcalc_{os.getpid()}",
                               guide=setup if setup != "none" else "auto",
                               target_speed=(args.speed / 3.6 if args.speed is not None else
                                             guidance.target_speed if guidance is not None
                                             else 0.0))
        return nodes

    from roadcalc_ros.nodes.dds import use_suite_profile
    use_suite_profile()      # config/fastdds.xml unless the user chose a profile
    context = rclpy.Context()
    # the nodes' INFO lines only with --verbose: the command prints its own summary
    rclpy.init(args=[PROG, "--ros-args", "--log-level", "info" if args.verbose else "warn"],
               context=context)
    t0 = time.perf_counter()
    try:
        status = run_nodes(build, prog=f"{PROG} run", context=context, fail_fast=True,
                           burst=args.rate == 0)
    finally:
        rclpy.try_shutdown(context=context)
    wall = time.perf_counter() - t0
    if status != 0:
        rec = nodes[0] if nodes else None
        if rec is not None and rec.done.done():
            print(f"{PROG} run: {rec.done.result()[1]}", file=sys.stderr)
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
        if setup in SETUP_TOPICS and guidance is None:
            # the vehicle node's guidance, computed offline from the same sensors (it is the
            # same estimator: live == offline, test_suite_sensors)
            from roadcalc_ros.io.config import load_vehicle
            from roadcalc_ros.io.guidance import prepare_guidance
            guidance = prepare_guidance(args.bag, drive, setup, load_vehicle(args.vehicle),
                                        limits=sensor_limits(args))
        print(theorem2_check(out, vehicle=args.vehicle, surrogate=args.surrogate or None,
                             reference_bag=str(args.bag), guidance=guidance))
    return 0
