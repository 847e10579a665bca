"""``roadcalc import FILE -o BAG --map MAP.yaml [--resample HZ]``: a drive from durability tools
(RPC III, ASAM MDF4, CSV) into a bag of the DESIGN.md contract (:mod:`roadcalc_ros.io.exchange`)."""
from __future__ import annotations

import contextlib
import signal
import sys

from roadcalc_ros.cli.common import PROG


@contextlib.contextmanager
def terminated_cleanly(command: str):
    """SIGTERM and SIGINT leave through the ``finally`` blocks that delete the hidden temporary
    output, so nothing appears at ``-o``; exit status 143 / 130 and one line."""
    def on_signal(signum, frame):
        raise _Terminated(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    except _Terminated as exc:
        for s, h in old.items():
            signal.signal(s, signal.SIG_IGN)      # a second signal may not interrupt the exit
        name = "terminated" if exc.signum == signal.SIGTERM else "interrupted"
        print(f"{PROG} {command}: {name}, nothing written", file=sys.stderr)
        sys.exit(128 + exc.signum)
    finally:
        for s, h in old.items():
            if signal.getsignal(s) is on_signal:
                signal.signal(s, h)


class _Terminated(BaseException):
    """A signal as an exception (not an Exception: no handler on the way swallows it)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def register(sub) -> None:
    p = sub.add_parser("import", help="a drive from an RPC III / MDF4 / CSV file into a bag "
                       "(wrenches, wheel joint states, chassis IMU)")
    p.add_argument("file", help="RPC III (.rsp .tim .drv .rpc), MDF4 (.mf4) or CSV (.csv) file")
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--map", required=True, metavar="MAP.yaml",
                   help="which channel is which component (DESIGN.md, roadcalc import)")
    p.add_argument("--resample", type=float, default=None, metavar="HZ",
                   help="put every mapped channel on one grid of HZ (resample_poly + linear "
                   "interpolation); without it channels of one topic on different time bases are refused")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.set_defaults(func=run)


def run(args) -> int:
    from roadcalc_ros.io.exchange import import_file
    with terminated_cleanly("import"):
        s = import_file(args.file, args.output, args.map, resample=args.resample,
                        overwrite=args.overwrite)
    m = s["messages"]
    parts = [f"{len(s['wheels'])} wheel(s) x {m['wrench']} wrenches"]
    if m["joint_states"]:
        parts.append(f"{m['joint_states']} joint states")
    if m["imu"]:
        parts.append(f"{m['imu']} IMU samples")
    rt = s["duration"] / s["wall"] if s["wall"] > 0 else float("inf")
    print(f"{PROG} import: {s['input']} ({s['format']}, {s['channels']} channels) -> {s['output']}: "
          f"{', '.join(parts)}, {s['rate']:g} Hz, {s['duration']:.3f} s; in {s['wall']:.2f} s wall "
          f"({rt:.0f} x real time)")
    if s["jitter"] > 1e-9:      # below a nanosecond it is float rounding, not jitter
        print(f"{PROG} import: time stamps snapped to the uniform grid, largest shift {s['jitter']:.3g} s")
    if s["resampled"]:
        print(f"{PROG} import: resampled: {s['resampled']}")
    if s["assumed_si"]:
        print(f"{PROG} import: no unit in the file for {', '.join(s['assumed_si'])}: taken as SI")
    return 0
