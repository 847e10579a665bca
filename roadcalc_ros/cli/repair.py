"""``roadcalc repair BAG [-o OUT]``: recover the complete messages of a truncated bag (a killed
recorder, a logger that lost power) or of one without metadata.yaml (:mod:`roadcalc_ros.io.repair`)."""
from __future__ import annotations

from pathlib import Path

from roadcalc_ros.cli.common import PROG


def register(sub) -> None:
    p = sub.add_parser("repair", help="recover a truncated bag (or one without metadata.yaml): "
                       "every complete message kept, counts rewritten, marked partial")
    p.add_argument("bag", help="bag directory (or its .mcap file), e.g. the temporary a killed "
                   "recorder left")
    p.add_argument("-o", "--output", default=None,
                   help="repaired bag directory (default: BAG_repaired beside BAG)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.set_defaults(func=run)


def run(args) -> int:
    from roadcalc_ros.io.repair import repair_bag

    bag = Path(args.bag)
    out = args.output or str(bag.with_name(f"{bag.name.removesuffix('.mcap')}_repaired"))
    s = repair_bag(bag, out, overwrite=args.overwrite)
    topics = ", ".join(f"{t} {n}" for t, n in sorted(s["counts"].items()))
    print(f"{PROG} repair: {s['messages']} messages kept -> {s['output']} (marked partial)")
    print(f"  reason: {s['reason']}")
    print(f"  per topic: {topics}")
    return 0
