"""``roadcalc export BAG -o FILE [--topics T ...] [--float]``: a bag's wrenches, profiles (and on
request states, joint states, IMU) to RPC III, ASAM MDF4 or CSV by FILE's extension
(:mod:`roadcalc_ros.io.exchange`)."""
from __future__ import annotations

from roadcalc_ros.cli.common import PROG


def register(sub) -> None:
    p = sub.add_parser("export", help="a bag's loads and profiles to RPC III (.rsp), MDF4 (.mf4) "
                       "or CSV (.csv)")
    p.add_argument("bag", help="bag directory (a drive, an inversion or a simulation output)")
    p.add_argument("-o", "--output", required=True,
                   help="output file; its extension chooses the format (.rsp .tim .drv .rpc, .mf4, .csv)")
    p.add_argument("--topics", nargs="+", default=None, metavar="T",
                   help="topics to export (default: /spindle/<w>/wrench and /road/<w>/profile); "
                   "also /spindle/<w>/state, /spindle/joint_states, /chassis/imu")
    p.add_argument("--float", action="store_true",
                   help="RPC III as FLOATING_POINT (float32) instead of 16-bit scaled integers")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.set_defaults(func=run)


def run(args) -> int:
    from roadcalc_ros.cli.import_ import terminated_cleanly
    from roadcalc_ros.io.exchange import export_bag
    with terminated_cleanly("export"):
        s = export_bag(args.bag, args.output, topics=args.topics, float32=args.float,
                       overwrite=args.overwrite)
    print(f"{PROG} export: {s['input']} -> {s['output']} ({s['format']}): {s['channels']} channels "
          f"x {s['samples']} samples from {len(s['topics'])} topic(s) in {s['wall']:.2f} s wall")
    return 0
