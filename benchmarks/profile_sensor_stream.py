"""CPU time of step 1 guided live by a drive's sensors, fed as ``vehicle_node`` feeds it (issue 12).

Feeds :class:`roadcalc_ros.core.method.guided.SensorStep1Stream` the last ``--span`` s of a
drive window by window: before each wrench window of ``--window`` samples the sensor records
stamped up to the window's last sample (as ``replay_node`` publishes them: first the last
message before the span's start, then everything stamped <= the window's last sample), then
``finish``. Prints the CPU time (``time.process_time``) of the pushes per ``--span`` s of
drive, best of ``--repeat``
(``--setup truth``: the truth-guided stream on the same windows, for comparison);
``--profile`` prints cProfile's top entries of one pass;
``--save FILE.npz`` stores the spindle states (to compare two trees bit for bit).

    .venv/bin/python benchmarks/profile_sensor_stream.py [--bag bags/ref_isoC_50kmh_10s]
        [--span 4] [--window 50] [--setup ins] [--repeat 5] [--profile] [--save out.npz]
    TREE=/work/main /work/main/.venv/bin/python benchmarks/profile_sensor_stream.py   # main's code
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
#: the source tree to measure (default: this one; e.g. TREE=/work/main to time another checkout
#: with the same script)
TREE = Path(os.environ.get("TREE", REPO))
sys.path.insert(0, str(TREE))

from roadcalc_ros.core.method.guided import SensorStep1Stream  # noqa: E402
from roadcalc_ros.core.models.sensors import SensorMount  # noqa: E402
from roadcalc_ros.core.models.vehicle import VehicleModel  # noqa: E402
from roadcalc_ros.io.bags import read_drive  # noqa: E402
from roadcalc_ros.io.config import load_vehicle  # noqa: E402
from roadcalc_ros.io.guidance import SETUP_TOPICS, prepare_guidance  # noqa: E402
from roadcalc_ros.io.sensors import IMU_TOPIC, read_sensors  # noqa: E402
from roadcalc_ros.io.truth import bag_topics  # noqa: E402


def _cut(r, lo_i, hi_i):
    if r is None or hi_i <= lo_i:
        return None
    kw = {f: (None if getattr(r, f) is None else getattr(r, f)[lo_i:hi_i])
          for f in r.__dataclass_fields__}
    return type(r)(**kw)


def batches(records, t, i0, edges):
    """Per window: {odom, imu, joints} records as replay publishes them before the window."""
    sent = {}
    for a in ("odom", "imu", "joints"):
        r = getattr(records, a)
        if r is not None:
            sent[a] = max(0, int(np.searchsorted(r.t, t[i0] - 1e-12, side="left")) - 1)
    out = []
    for j, (k0, k1) in enumerate(zip(edges[:-1], edges[1:])):
        final = j == len(edges) - 2
        parts = {}
        for a in ("odom", "imu", "joints"):
            r = getattr(records, a)
            if r is None:
                parts[a] = None
                continue
            hi = r.t.size if final else int(np.searchsorted(r.t, t[k1 - 1] + 1e-12, side="right"))
            parts[a] = _cut(r, sent[a], hi)
            sent[a] = max(sent[a], hi)
        out.append(parts)
    return out


def setup_run(bag, span, window, setup):
    if setup == "truth":              # the truth-guided stream (vehicle_node's other path)
        from roadcalc_ros.io.inputs import load_reference, load_two_step_config
        drive = read_drive(bag)
        n = drive.t.size
        i0 = max(0, n - int(round(span / drive.sample_period)))
        return dict(drive=drive, W=drive.wrench_array(), i0=i0, setup=setup,
                    edges=list(range(i0, n, window)) + [n], cfg=load_two_step_config("ref", None),
                    reference=load_reference(bag))
    veh = load_vehicle("ref")
    drive = read_drive(bag)
    topics = bag_topics(bag)
    gd = prepare_guidance(bag, drive, setup, veh, topics=topics)
    records, _ = read_sensors(bag, topics=SETUP_TOPICS[setup])
    W = drive.wrench_array()
    n = drive.t.size
    i0 = max(0, n - int(round(span / drive.sample_period)))
    edges = list(range(i0, n, window)) + [n]
    model = VehicleModel({k: v for k, v in veh.items() if k not in ("imu", "odom")},
                         target_speed=0.0)
    kw = dict(mount=SensorMount.from_vehicle(veh), with_imu=IMU_TOPIC in topics)
    return dict(drive=drive, W=W, edges=edges, model=model, speed=gd.target_speed, kw=kw,
                sens=batches(records, drive.t, i0, edges), setup=setup, i0=i0)


def one_pass(r):
    d, W, edges = r["drive"], r["W"], r["edges"]
    if r["setup"] == "truth":
        from roadcalc_ros.core.method.twostep import make_step1_stream
        s = make_step1_stream(r["cfg"], float(d.t[r["i0"]]), d.sample_period, W[:, r["i0"]],
                              r["reference"])
        outs = [s.push(W[:, k0:k1]) for k0, k1 in zip(edges[:-1], edges[1:])] + [s.finish()]
        return tuple(np.concatenate([o[i] for o in outs], axis=1) for i in (1, 2, 3))
    s = SensorStep1Stream(r["model"], float(d.t[r["i0"]]), d.sample_period, r["setup"],
                          r["speed"], **r["kw"])
    outs = []
    use = {"ins": ("odom", "imu", "joints"), "imu": ("imu", "joints"),
           "wheels": ("joints",)}[r["setup"]]
    for (k0, k1), sp in zip(zip(edges[:-1], edges[1:]), r["sens"]):
        outs.append(s.push(W[:, k0:k1], **{a: (sp[a] if a in use else None)
                                            for a in ("odom", "imu", "joints")}))
    outs.append(s.finish())
    return tuple(np.concatenate([o[i] for o in outs], axis=1) for i in (1, 2, 3))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", default=str(REPO / "bags" / "ref_isoC_50kmh_10s"))
    ap.add_argument("--span", type=float, default=4.0)
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--setup", default="ins", choices=("ins", "imu", "wheels", "truth"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--save", default=None)
    a = ap.parse_args(argv)
    r = setup_run(a.bag, a.span, a.window, a.setup)
    res = one_pass(r)                    # warm-up (compiled kernels' cache, first-call costs)
    if a.save:
        np.savez(a.save, pos=res[0], vel=res[1], acc=res[2])
    times = []
    for _ in range(a.repeat):
        c0 = time.process_time()
        one_pass(r)
        times.append(time.process_time() - c0)
    n_win = len(r["edges"]) - 1
    print(f"{a.setup} window {a.window}, {a.span:g} s ({n_win} windows): CPU best "
          f"{min(times):.4f} s, median {np.median(times):.4f} s of {a.repeat} "
          f"({min(times) / n_win * 1e3:.3f} ms per window)")
    if a.profile:
        import cProfile
        import pstats
        pr = cProfile.Profile()
        pr.enable()
        one_pass(r)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(30)


if __name__ == "__main__":
    main()
