#!/usr/bin/env python3
"""Cost of the surrogate inversion (step 2, eqs. 45-47) as bench_speed.py's row measures it
(issue 12): per wheel ``make_inverter(cfg, wheel, 1e-3)``, one ``push`` of the whole span,
``finish``, for the 4 wheels of the reference drive; plus the streamed case (pushes of 1, 10
and 50 samples, the inversion node's windows): CPU per push.

Prints best-of-N ``time.process_time`` figures (ms) for the compiled path and the numpy
reference path (and the minor page faults per call: fresh memory costs ~3 us a page on this
machine's VM, so the allocator's state matters), and with ``--profile`` the cProfile table of 20 compiled calls.  ``--root DIR``
runs another source tree (e.g. ``git archive main roadcalc_ros | tar -x -C DIR``) with the same
inputs, so two trees can be compared side by side, alternately, on a shared machine::

    .venv/bin/python benchmarks/profile_inversion.py [--span 2] [--repeat 30] [--profile]
        [--root DIR] [--inputs FILE.npz]

``--inputs`` caches step 1's spindle motion (computed once with this tree) in FILE.npz.
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def best(fn, repeat, clock=time.process_time):
    b = None
    for _ in range(repeat):
        t0 = clock()
        fn()
        dt = clock() - t0
        b = dt if b is None else min(b, dt)
    return b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--span", type=float, default=2.0, help="seconds of the drive (default 2)")
    ap.add_argument("--repeat", type=int, default=30, help="best of N (default 30)")
    ap.add_argument("--root", type=Path, default=ROOT, help="source tree to run (default: this one)")
    ap.add_argument("--inputs", type=Path, default=None, help="npz cache of the inputs")
    ap.add_argument("--windows", default="1,10,50", help="streamed push sizes (default 1,10,50)")
    ap.add_argument("--stream-span", type=float, default=1.0,
                    help="seconds streamed per window size (default 1)")
    ap.add_argument("--profile", action="store_true", help="cProfile of 20 compiled calls")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(args.root.resolve()))
    from roadcalc_ros.core import kernels
    from roadcalc_ros.core.method.twostep import WHEELS, make_inverter, two_step
    from roadcalc_ros.io.inputs import load_two_step_config
    cfg = load_two_step_config("ref")
    if args.inputs is not None and args.inputs.exists():
        z = np.load(args.inputs)
        pos, vel, acc, w = z["pos"], z["vel"], z["acc"], z["w"]
    else:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        import bench_speed
        t, w, ref = bench_speed.load_drive(args.span)
        ref = ref.window(float(t[0]), 1e-3, t.size)
        r = two_step(cfg, t, w, reference=ref)
        pos, vel, acc = r.pos, r.vel, r.acc
        if args.inputs is not None:
            np.savez(args.inputs, pos=pos, vel=vel, acc=acc, w=w)
    kernels.load(("sample_map",))
    print(f"tree {args.root.resolve()}: 4 wheels x {pos.shape[1]} samples")

    def inv():
        out = []
        for j, wh in enumerate(WHEELS):
            iv = make_inverter(cfg, wh, 1e-3)
            out.append(iv.push(pos[j], vel[j], acc[j], w[j])[1])
            out.append(iv.finish()[1])
        return out

    def faults(fn, n=10):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(n):
            fn()
        return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / n

    with kernels.using("compiled"):
        a = inv()
        tc = best(inv, args.repeat)
        fc = faults(inv)
    with kernels.using("numpy"):
        b = inv()
        tn = best(inv, max(args.repeat // 3, 3))
        fn_ = faults(inv, 3)
    same = all(np.array_equal(x, y) for x, y in zip(a, b))
    print(f"  inversion, one push per wheel: compiled {1e3 * tc:.3f} ms, numpy {1e3 * tn:.3f} ms"
          f" (bit-identical: {same}; minor page faults per call {fc:.0f} / {fn_:.0f})")

    ns = min(int(round(args.stream_span * 1000)) + 1, pos.shape[1])
    for win in (int(s) for s in args.windows.split(",")):
        def stream():
            for j, wh in enumerate(WHEELS):
                iv = make_inverter(cfg, wh, 1e-3)
                for i in range(0, ns, win):
                    iv.push(pos[j, i:i + win], vel[j, i:i + win], acc[j, i:i + win],
                            w[j, i:i + win])
                iv.finish()
        pushes = 4 * -(-ns // win)
        with kernels.using("compiled"):
            ts = best(stream, max(args.repeat // 5, 3))
        print(f"  streamed, window {win}: {1e6 * ts / pushes:.1f} us per push "
              f"({pushes} pushes, {1e3 * ts:.2f} ms for 4 wheels x {ns} samples)")

    if args.profile:
        import cProfile
        import pstats
        pr = cProfile.Profile()
        with kernels.using("compiled"):
            pr.enable()
            for _ in range(20):
                inv()
            pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
