"""Benchmark of system A (roadcalc_ros.core.models.vehicle) and step 1 (roadcalc_ros.core.method.step1).

Prints: the cost of one rhs call (scalar and numpy-vectorised twin), one integrate_fixed step,
and the real-time factor (compute time / simulated time) and accuracy of step 1 for 10 s at
1 kHz, batch and streamed in 100-sample windows.  The spindle loads come from a synthetic drive
of the model itself (linear test tire on a bumpy two-track road, 12 -> 14 m/s) and from a
virtual measurement (core.virtual.measure, detailed tires, 50 km/h).

Usage: .venv/bin/python benchmarks/bench_vehicle.py [--duration S]
"""
import argparse
import pathlib
import sys
import time
import timeit
import warnings

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from roadcalc_ros.core.method.step1 import Guide, Step1Stream, simulate_step1  # noqa: E402
from roadcalc_ros.core.models.vehicle import VehicleModel, integrate_fixed  # noqa: E402
from test_step1 import make_road, tire_fn  # noqa: E402
from test_vehicle import load_vehicle  # noqa: E402


def vm_drive(duration, rate):
    """Step 1 on a virtual measurement (core.virtual.measure, detailed tires; bench_measure's road)."""
    import yaml
    from roadcalc_ros.core.virtual import measure
    from roadcalc_ros.core.models.road import parse_road_spec
    from roadcalc_ros.core.method.step1 import state_from_truth
    vp = yaml.safe_load((ROOT / "config" / "vehicles" / "ref.yaml").read_text())
    tp = yaml.safe_load((ROOT / "config" / "tire.yaml").read_text())
    road = parse_road_spec("iso8608:C+cleat@60:0.02x0.1+pothole@90:0.03x0.4,y=0.78,w=0.5",
                           seed=0)
    res = measure.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=duration,
                                      rate=rate)
    m = VehicleModel(vp, target_speed=50.0 / 3.6)
    sp = res.spindle_pos
    x0 = state_from_truth(m, res.chassis_pose[0], res.chassis_velocity[0], sp[:, 0],
                          res.spindle_vel[:, 0], res.drive_torque[0])
    z = sp[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    for name, g in (("pose + spin reference", Guide(reference=res.chassis_pose,
                                                    spin_reference=sp[:, :, 4].T)),
                    ("pose reference", Guide(reference=res.chassis_pose))):
        t0, c0 = time.perf_counter(), time.process_time()
        r = simulate_step1(m, res.t, res.wrench, x0, guide=g)
        el, cpu = time.perf_counter() - t0, time.process_time() - c0
        ez = np.sqrt(np.mean((r.pos[:, :, 2] - z) ** 2, axis=1)) / rms
        print(f"step 1 on a virtual measurement (50 km/h, class C + cleat + pothole), {name}: "
              f"RTF {el / duration:.3f} wall, {cpu / duration:.3f} CPU")
        print(f"    spindle z RMS error / z RMS = {np.array2string(ez, precision=4)}, "
              f"max |x error| = {np.abs(r.pos[:, :, 0] - sp[:, :, 0]).max():.3g} m, "
              f"max |ry error| = {np.abs(r.pos[:, :, 4] - sp[:, :, 4]).max():.3g} rad")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz]")
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)     # "no reference" notice of Guide()
    m = VehicleModel(load_vehicle("ref"), target_speed=14.0)
    x0 = m.initial_state(12.0)
    wl = m.static_wheel_loads()
    n_rep = 20000
    t_rhs = min(timeit.repeat(lambda: m.rhs(0.0, x0, wl), number=n_rep, repeat=3)) / n_rep
    t_vec = min(timeit.repeat(lambda: m._rhs_vectorised(0.0, x0, wl), number=2000,
                              repeat=3)) / 2000
    print(f"rhs (scalar)      : {t_rhs * 1e6:7.1f} us per call")
    print(f"rhs (vectorised)  : {t_vec * 1e6:7.1f} us per call")
    h = 1.0 / a.rate
    n = int(round(a.duration * a.rate))
    xs, tracks = make_road()
    fn = tire_fn(m, xs, tracks)
    t0 = time.perf_counter()
    t, X = integrate_fixed(m, 0.0, x0, h, n, fn)
    el = time.perf_counter() - t0
    print(f"integrate_fixed   : {el / n * 1e6:7.1f} us per RK4 step with the test tire "
          f"(RTF {el / a.duration:.3f})")
    W = np.array([fn(tk, xk) for tk, xk in zip(t, X)]).transpose(1, 0, 2)
    ref = m.chassis_pose(X)
    pos, _, _ = m.spindle_state(X)
    z = pos[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    for name, guide in (("guided by the chassis pose", Guide(reference=ref)),
                        ("default Guide(), no reference", Guide()),
                        ("no guidance", Guide(0, 1, 0, 1))):
        t0, c0 = time.perf_counter(), time.process_time()
        with np.errstate(all="ignore"):
            r = simulate_step1(m, t, W, X[0], guide=guide)
            el, cpu = time.perf_counter() - t0, time.process_time() - c0
            ez = np.sqrt(np.mean((r.pos[:, :, 2] - z) ** 2, axis=1)) / rms
            dx = np.abs(r.pos[:, :, 0] - pos[:, :, 0]).max()
        print(f"step 1 batch      : RTF {el / a.duration:.3f} wall, {cpu / a.duration:.3f} CPU  "
              f"({name}; {n} samples, {a.duration:g} s at {a.rate:g} Hz)")
        print(f"    spindle z RMS error / z RMS [fl fr rl rr] = "
              f"{np.array2string(ez, precision=4)}, max |x error| = {dx:.3g} m")
    vm_drive(a.duration, a.rate)
    t0 = time.perf_counter()
    s = Step1Stream(m, h, X[0], guide=Guide(reference=ref))
    for k in range(0, n + 1, 100):
        s.push(W[:, k:k + 100])
    s.finish()
    el = time.perf_counter() - t0
    print(f"step 1 streamed   : RTF {el / a.duration:.3f}  (100-sample windows, guided)")


if __name__ == "__main__":
    main()
