"""Wall time of the two-step procedure and of system AB on the shipped 10 s reference drive.

Prints: two_step (step 1 + four inversions) and system AB (reference vehicle with step 1's
guidance; var1 unguided) wall times and x real time, plus the Theorem-2 figure (largest relative
RMS error of AB's loads against the measured ones, forces and torques).

Run: .venv/bin/python benchmarks/bench_twostep.py [BAG]
"""
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from roadcalc_ros.core.method.coupled import (_spindle_pos_vel, simulate_coupled,  # noqa: E402
                                       surrogate_start, variant_initial_state)
from roadcalc_ros.core.metrics import rms_error  # noqa: E402
from roadcalc_ros.core.method.twostep import make_guide, make_model, two_step  # noqa: E402
from roadcalc_ros.core.models.vehicle import VehicleModel  # noqa: E402
from roadcalc_ros.io.bags import read_drive  # noqa: E402
from roadcalc_ros.io.config import load_vehicle  # noqa: E402
from roadcalc_ros.io.inputs import load_reference, load_two_step_config  # noqa: E402


def main():
    bag = Path(sys.argv[1]) if len(sys.argv) > 1 else \
        sorted((REPO / "bags").glob("ref_*"))[0]
    d = read_drive(bag)
    W = d.wrench_array()
    ref = load_reference(bag)
    cfg = load_two_step_config("ref")
    dur = d.n * d.sample_period
    print(f"drive {bag.name}: {d.n} samples, {dur:.2f} s")
    t0 = time.perf_counter()
    r = two_step(cfg, d.t, W, reference=ref)
    wall = time.perf_counter() - t0
    print(f"two_step (step 1 + 4 inversions): {wall:.2f} s wall, {dur / wall:.1f} x real time")
    m = make_model(cfg, ref)
    qb0, vb0 = surrogate_start(cfg.surrogate_model, r.pos[:, 0], r.vel[:, 0], r.acc[:, 0],
                               wrench0=W[:, 0])
    for guided in (True, False):
        t0 = time.perf_counter()
        ab = simulate_coupled(m, cfg.surrogate_model, d.t, r.u, r.x0, qb0, vb0,
                              guide=make_guide(cfg, ref) if guided else None)
        wall = time.perf_counter() - t0
        e = np.array([[rms_error(W[j, :, c], ab.wrench[j, :, c]) for c in range(6)]
                      for j in range(4)])
        print(f"system AB ref ({'guided as step 1' if guided else 'unguided'}): {wall:.2f} s "
              f"wall, {dur / wall:.2f} x real time; Theorem 2 max rel. RMS error forces "
              f"{e[:, :3].max():.2e} (per channel x,y,z: {np.array2string(e[:, :3].max(0), precision=4)}), "
              f"torques {e[:, 3:].max():.2e} ({np.array2string(e[:, 3:].max(0), precision=4)})")
    mv = VehicleModel(load_vehicle("var1"), target_speed=m.target_speed)
    x0 = variant_initial_state(mv, cfg.surrogate_model, r.pos[:, 0], r.vel[:, 0], r.u[:, 0],
                               -float(W[2, 0, 4] + W[3, 0, 4]))
    q0, v0 = surrogate_start(cfg.surrogate_model, *_spindle_pos_vel(x0), np.zeros((4, 6)),
                             u0=r.u[:, 0])
    t0 = time.perf_counter()
    simulate_coupled(mv, cfg.surrogate_model, d.t, r.u, x0, q0, v0)
    wall = time.perf_counter() - t0
    print(f"system AB var1 (unguided): {wall:.2f} s wall, {dur / wall:.2f} x real time")


if __name__ == "__main__":
    main()
