"""``roadcalc compare``: durability metrics of a simulated drive against a reference drive."""
from __future__ import annotations

import json
import math
import sys

from roadcalc_ros.cli.common import PROG, UsageError


def wheel_x(path, drive):
    """(4, n) wheel-centre x of a drive: its /spindle/<w>/state, else its /truth spindle
    states; None when it holds neither."""
    import numpy as np

    if drive.states is not None:
        return np.stack([drive.states[w][0][:, 0] for w in ("fl", "fr", "rl", "rr")])
    from roadcalc_ros.io.truth import bag_topics, read_truth

    if not any(t.startswith("/truth/") for t in bag_topics(path)):
        return None
    try:
        t, truth = read_truth(path, parts=["state"])
    except (ValueError, KeyError):
        return None
    if truth.spindle_pos is None or truth.spindle_pos.shape[1] != drive.n:
        return None
    return truth.spindle_pos[:, :, 0]


def register(sub) -> None:
    p = sub.add_parser("compare", help="per wheel and channel: RMS error, correlation, lag, "
                       "rainflow pseudo-damage ratio, level crossings")
    p.add_argument("ref_bag", help="reference drive (e.g. the virtual measurement of a variant)")
    p.add_argument("sim_bag", help="simulated drive (e.g. roadcalc simulate output)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("-k", type=float, default=5.0, help="Basquin exponent for pseudo-damage (default 5)")
    p.add_argument("--max-lag", type=float, default=0.2, help="[s] largest lag searched (default 0.2)")
    p.add_argument("--align", choices=("auto", "position", "time", "none"), default="auto",
                   help="position: REF's loads resampled where its wheels were at SIM's wheel "
                        "positions (as roadcalc study; default when both bags hold wheel "
                        "positions); time: sample by sample from the first stamp both bags "
                        "hold; none: sample by sample from each bag's start")
    p.add_argument("--skip", type=float, default=0.0, metavar="S",
                   help="[s] start transient excluded from the metrics (default 0)")
    p.set_defaults(func=run)


def _json_safe(x):
    """NaN/Inf (undefined metrics, e.g. a zero reference channel) -> null: strict JSON."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def run(args) -> int:
    from roadcalc_ros.io.resources import resolve_bag

    args.ref_bag, args.sim_bag = resolve_bag(args.ref_bag), resolve_bag(args.sim_bag)
    from roadcalc_ros.core.metrics import compare_channels, format_table
    from roadcalc_ros.io.bags import read_drive

    import numpy as np

    ref = read_drive(args.ref_bag)
    sim = read_drive(args.sim_bag)
    if abs(ref.sample_period - sim.sample_period) > 1e-9 * ref.sample_period:
        raise UsageError(f"{args.sim_bag}: sample period {sim.sample_period} s differs from "
                         f"{args.ref_bag} ({ref.sample_period} s)")
    if not (math.isfinite(args.skip) and args.skip >= 0):
        raise UsageError(f"--skip must be a finite number >= 0, got {args.skip:g}")
    h = ref.sample_period
    align = args.align
    x_ref = wheel_x(args.ref_bag, ref) if align in ("auto", "position") else None
    x_sim = wheel_x(args.sim_bag, sim) if align in ("auto", "position") else None
    if align == "auto":
        align = "position" if x_ref is not None and x_sim is not None else "time"
    if align == "position" and (x_ref is None or x_sim is None):
        missing = args.ref_bag if x_ref is None else args.sim_bag
        raise UsageError(f"{missing}: --align position needs wheel positions (/spindle/<w>/state "
                         f"or /truth spindle states); use --align time")
    # offsets into each bag: time aligns equal stamps, none and position start both at sample 0
    i_ref = i_sim = 0
    if align == "time":
        t0 = max(ref.t[0], sim.t[0])
        i_ref = int(np.searchsorted(ref.t, t0 - 0.5 * h))
        i_sim = int(np.searchsorted(sim.t, t0 - 0.5 * h))
    n = min(len(ref.t) - i_ref, len(sim.t) - i_sim)
    if n < 2:
        raise UsageError(f"{args.sim_bag}: fewer than 2 samples in common with {args.ref_bag}")
    W_ref = ref.wrench_array()[:, i_ref:i_ref + n]
    W_sim = sim.wrench_array()[:, i_sim:i_sim + n]
    if align == "position":
        from roadcalc_ros.core.study.invariance import align_to_reference

        t = h * np.arange(n)
        W_ref, n = align_to_reference(t, x_sim[:, :n], x_ref[:, :n], W_ref)
        if n < 2:
            raise UsageError(f"{args.ref_bag}: its wheels never reach the positions of "
                             f"{args.sim_bag}")
    i0 = int(round(args.skip / h))
    if n - i0 < 2:
        raise UsageError(f"--skip {args.skip:g} s leaves fewer than 2 samples of the {n} compared")
    wheels = ("fl", "fr", "rl", "rr")
    result = compare_channels({w: W_ref[j, i0:n] for j, w in enumerate(wheels)},
                              {w: W_sim[j, i0:n] for j, w in enumerate(wheels)}, h, k=args.k,
                              max_lag=args.max_lag)
    how = {"position": f"position ({args.ref_bag} resampled where its wheels were at the wheel "
                       f"positions of {args.sim_bag})",
           "time": "time (equal stamps, sample by sample)",
           "none": "none (sample by sample from each bag's start)"}[align]
    note = (f"{PROG} compare: alignment {how}; compared {n - i0} samples ({(n - i0) * h:.3f} s): "
            f"{args.ref_bag} samples {i_ref + i0}..{i_ref + n - 1} of {len(ref.t)}, "
            f"{args.sim_bag} samples {i_sim + i0}..{i_sim + n - 1} of {len(sim.t)}")
    print(note, file=sys.stderr if args.json else sys.stdout)
    if args.json:
        json.dump(_json_safe(result), sys.stdout, indent=2, sort_keys=True, allow_nan=False)
        print()
    else:
        print(format_table(result))
    return 0
