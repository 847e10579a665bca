#!/usr/bin/env python3
"""Real-time factor of the virtual measurement (roadcalc_ros.core.virtual.measure).

Drive: VehicleRef (config/vehicles/ref.yaml) with four detailed tires (config/tire.yaml) on
``iso8608:C+cleat@60:0.02x0.1+pothole@90:0.03x0.4,y=0.78,w=0.5`` (seed 0), target 50 km/h from
40 km/h, 10 s recorded at 1 kHz, 0.5 s unrecorded settle, through the measurement chain of
``roadcalc measure`` (default: RK4 at 4 substeps per sample, zero-phase anti-alias FIR with corner
``--antialias`` 150 Hz, decimation; core.virtual.measure). Prints the real-time factor (compute time /
simulated time; aim <= 0.5 on the project's 2-core machine) of that chain and, with
``--compare``, of the raw recording (1 substep, no filter) and the filter's own cost; then the
per-call cost of the model parts that make up one RK4 stage (4 stages per step).

Usage: ``python benchmarks/bench_measure.py [--duration S] [--rate HZ] [--substeps N]
[--antialias HZ|off] [--compare] [--convergence]``.
"""

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from roadcalc_ros.core.virtual import measure as M  # noqa: E402
from roadcalc_ros.core.models.road import parse_road_spec  # noqa: E402
from roadcalc_ros.core.models.tire import DetailedTire  # noqa: E402
from roadcalc_ros.core.models.vehicle import VehicleModel  # noqa: E402

SPEC = "iso8608:C+cleat@60:0.02x0.1+pothole@90:0.03x0.4,y=0.78,w=0.5"


def _per_call(fn, n=3000):
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--substeps", type=int, default=4)
    ap.add_argument("--antialias", default="150", help="corner [Hz] or 'off' (default 150)")
    ap.add_argument("--compare", action="store_true",
                    help="also the raw recording (1 substep, no filter) and the filter's cost")
    ap.add_argument("--convergence", action="store_true",
                    help="also compare 2 s drives at RK4 steps 1, 0.5, 0.25 ms")
    args = ap.parse_args()
    with open(ROOT / "config" / "vehicles" / "ref.yaml") as fh:
        vp = yaml.safe_load(fh)
    with open(ROOT / "config" / "tire.yaml") as fh:
        tp = yaml.safe_load(fh)
    road = parse_road_spec(SPEC, seed=0)

    fc = None if args.antialias.lower() == "off" else float(args.antialias)
    configs = [(args.substeps, fc)] + ([(1, None)] if args.compare else [])
    for substeps, corner in configs:
        t0 = time.perf_counter()
        res = M.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=args.duration,
                                    rate=args.rate, substeps=substeps, antialias=corner)
        wall = time.perf_counter() - t0
        chain = (f"anti-alias FIR {corner:g} Hz ({res.info['antialias']['taps']} taps)"
                 if corner else "no filter")
        print(f"virtual measurement: {SPEC}, 50 km/h, {args.duration:g} s at {args.rate:g} Hz, "
              f"RK4 step {res.info['step'] * 1e3:g} ms ({substeps} per sample), {chain}")
        print(f"  compute time            {wall:8.2f} s")
        print(f"  real-time factor        {res.real_time_factor:8.3f}   (compute / simulated; "
              f"aim <= 0.5)")
        print(f"  speed start/end         {res.speed[0] * 3.6:6.1f} / {res.speed[-1] * 3.6:6.1f} km/h")
        fz = res.wrench[:, :, 2]
        print(f"  Fz fl min/max           {fz[0].min():8.0f} / {fz[0].max():8.0f} N")
    if args.compare and fc:
        h, _ = M.antialias_filter(fc, args.rate * args.substeps, rate=args.rate)
        n = int(round(args.duration * args.rate)) + 1
        x = np.zeros(((n - 1) * args.substeps + len(h), 4 * 6 * 4 + 77 + 40))   # ~ all channels
        t0 = time.perf_counter()
        M._fir_decimate(x, h, args.substeps)
        print(f"  filter + decimation of ~{x.shape[1]} channels: {time.perf_counter() - t0:.2f} s")
    # cost breakdown of one RK4 stage
    vm = VehicleModel(vp, target_speed=50 / 3.6)
    tire = DetailedTire(tp)
    x = vm.initial_state(13.0)
    pos, vel = M._spindle_pos_vel(x)
    cache = tire.envelope_cache(road, pos[:, 1], -5.0, 50.0)
    st = np.zeros((4, 2))
    wr = tire.evaluate(0.0, pos, vel, cache, st).wrench
    us_sp = _per_call(lambda: M._spindle_pos_vel(x))
    us_tire = _per_call(lambda: tire.evaluate(0.0, pos, vel, cache, st, check=False))
    us_tire_direct = _per_call(lambda: tire.evaluate(0.0, pos, vel, road, st, check=False), 500)
    us_veh = _per_call(lambda: vm.rhs(0.0, x, wr))
    print("  per RK4 stage (us): spindle state %.1f, tire (cached road) %.1f, vehicle rhs %.1f"
          % (us_sp, us_tire, us_veh))
    print("  tire with direct tandem-cam road sampling (no cache): %.1f us" % us_tire_direct)
    stage = us_sp + us_tire + us_veh
    print("  => RK4 model cost alone %.3f x real time at %g Hz" % (4 * stage * 1e-6 * args.rate
                                                                 * args.substeps, args.rate))


    if args.convergence:
        print("step convergence, 2 s on %s (reference: step 0.25 ms):" % SPEC)
        runs = {k: M.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=2.0, substeps=k)
                for k in (1, 2, 4)}
        ref = runs[4]
        rms = np.sqrt((ref.wrench_true ** 2).mean(axis=1))
        for k in (1, 2):
            err = np.sqrt(((runs[k].wrench_true - ref.wrench_true) ** 2).mean(axis=1)) / rms
            dz = np.abs(runs[k].spindle_pos[:, :, 2] - ref.spindle_pos[:, :, 2]).max()
            print("  step %.2f ms: relative RMS error Fx..Mz (worst wheel) %s, max |dz| %.1e m"
                  % (1.0 / k, " ".join(f"{e:.1e}" for e in err.max(axis=0)), dz))


if __name__ == "__main__":
    main()
