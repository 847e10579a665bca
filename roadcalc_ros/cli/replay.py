"""``roadcalc replay``: the replay -> recorder round trip through the nodes (one process, DDS)."""
from __future__ import annotations

import os
from pathlib import Path

from roadcalc_ros.cli.common import PROG, UsageError


def register(sub) -> None:
    p = sub.add_parser("replay", help="replay a recorded drive through the replay and recorder "
                       "nodes in one process (round trip)")
    p.add_argument("bag", help="recorded drive (rosbag2 directory)")
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--window", type=int, default=50, help="samples per window (default 50)")
    p.add_argument("--rate", type=float, default=0.0, help="1.0 real time, 0 burst (default)")
    p.add_argument("--start-offset", type=float, default=0.0, help="[s] skip the drive's start")
    p.add_argument("--duration", type=float, default=0.0, help="[s] replay this much (0 = all)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.add_argument("-v", "--verbose", action="store_true", help="show the nodes' log lines")
    p.set_defaults(func=run)


def run(args) -> int:
    """Replay a recorded drive through the replay and recorder nodes (one process, DDS)."""
    from roadcalc_ros.io.resources import resolve_bag

    args.bag = resolve_bag(args.bag)
    import rclpy
    from rclpy.parameter import Parameter

    from roadcalc_ros.nodes.entry import run_nodes
    from roadcalc_ros.nodes.recorder import RecorderNode, default_topics
    from roadcalc_ros.nodes.replay import ReplayNode

    from roadcalc_ros.io.outputs import check_output, config_inputs  # noqa: F401

    out = check_output(args.output, [args.bag], overwrite=args.overwrite)
    ns = f"/roadcalc_{os.getpid()}"  # private namespace: concurrent runs cannot cross-talk
    replay_params = [Parameter("bag", value=str(args.bag)), Parameter("window", value=args.window),
                     Parameter("rate", value=args.rate), Parameter("start_offset", value=args.start_offset),
                     Parameter("duration", value=args.duration), Parameter("pace", value=1),
                     Parameter("wait_for_sensor_subscribers", value=0)]   # no vehicle node
    rec_params = [Parameter("output", value=str(out)), Parameter("overwrite", value=args.overwrite),
                  Parameter("topics", value=default_topics(("wrench",)))]
    nodes = {}

    def build(context):
        nodes["replay"] = ReplayNode(context=context, namespace=ns, parameter_overrides=replay_params)
        nodes["recorder"] = RecorderNode(context=context, namespace=ns, parameter_overrides=rec_params)
        return [nodes["recorder"], nodes["replay"]]

    from roadcalc_ros.nodes.dds import use_suite_profile
    use_suite_profile()      # config/fastdds.xml unless the user chose a profile
    context = rclpy.Context()
    # the nodes' INFO lines only with --verbose: the command prints its own summary
    rclpy.init(args=[PROG, "--ros-args", "--log-level", "info" if args.verbose else "warn"],
               context=context)
    try:
        status = run_nodes(build, prog=f"{PROG} replay", context=context, burst=args.rate == 0)
    finally:
        rclpy.try_shutdown(context=context)
    if status == 0:
        print(nodes["replay"].summary)
        print(nodes["recorder"].done.result()[1])
    return status
