"""``roadcalc strip-truth``: a virtual measurement as a real drive looks - every ``/truth/...``
topic removed, everything else (spindle loads, recorded sensors, ...) copied byte for byte.

The copy is written into a hidden temporary directory next to ``-o`` and moved there only when
complete (nothing half-written on an interruption or an error).
"""
from __future__ import annotations

import shutil
from pathlib import Path

from roadcalc_ros.cli.common import PROG, UsageError

TRUTH_PREFIX = "/truth/"


def register(sub) -> None:
    p = sub.add_parser("strip-truth", help="copy a drive without its /truth topics (what a real "
                       "drive holds: loads and recorded sensors)")
    p.add_argument("bag", help="drive (rosbag2 directory)")
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.set_defaults(func=run)


def strip_truth(bag, output, *, overwrite=False) -> dict:
    """``roadcalc strip-truth`` as a function; returns ``{"kept": {topic: n}, "dropped": [...]}``."""
    from roadcalc_ros.cli.common import move_into_place, tmp_dir
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.truth import bag_topics

    src, out = Path(bag), Path(output)
    topics = bag_topics(src)                      # a bad input bag fails here
    a, b = src.resolve(), out.absolute().resolve()
    if a == b or a in b.parents:
        raise UsageError(f"{out}: the output must not be the input bag {src} or inside it")
    if out.exists() and not overwrite:
        raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
    keep = [t for t in topics if not t.startswith(TRUTH_PREFIX)]
    dropped = sorted(t for t in topics if t.startswith(TRUTH_PREFIX))
    tmp = tmp_dir(out)
    try:
        tmp_bag = tmp / out.name
        with BagWriter(tmp_bag) as wr:
            kept = wr.copy_topics(src, keep)
        move_into_place(tmp_bag, out, overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"kept": kept, "dropped": dropped, "output": str(out)}


def run(args) -> int:
    s = strip_truth(args.bag, args.output, overwrite=args.overwrite)
    n = sum(s["kept"].values())
    print(f"{PROG} strip-truth: kept {len(s['kept'])} topics ({n} messages), dropped "
          f"{len(s['dropped'])} /truth topics -> {s['output']}")
    return 0
