"""Peak memory and wall time of ``roadcalc invert`` on a long drive (issue 10, point 3: target
peak RSS <= 1 GB for 10 minutes at 2 kHz, 4 wheels), guided by /truth or (``--sensors``) by
the recorded sensors, as a real drive is.

The drive: the shipped reference drive (wrenches and its /truth chassis, spindle states, drive
torques, info) interpolated linearly to ``--rate`` and tiled to ``--minutes``; each tile is
shifted along x (chassis and spindles) and in the spindle ry angles so that the path and the
wheel spin go on (the other channels jump a little at the seams, every 10 s: a benchmark drive,
not physics). With ``--sensors`` the drive has no /truth but the shipped drive's recorded
sensors at their own rates (INS ``/chassis/odom`` 100 Hz, ``/chassis/imu`` 200 Hz, the
encoders' ``/spindle/joint_states`` 1 kHz), tiled the same way (odometry x and encoder angles
shifted by their advance over a tile): ``roadcalc invert`` guides step 1 by the INS (``--guide
auto`` -> ins). Written in blocks (bounded memory). Then ``roadcalc invert`` runs in a child
process (peak RSS from wait4), ``--stream`` and, with ``--compare``, ``--no-stream``.

    .venv/bin/python benchmarks/bench_invert_stream.py --minutes 10 --rate 2000
    .venv/bin/python benchmarks/bench_invert_stream.py --minutes 10 --rate 2000 --sensors
    .venv/bin/python benchmarks/bench_invert_stream.py --minutes 1 --compare

Figures depend on the machine's load (2 shared cores): CPU time is printed too.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))


def make_drive(out: Path, minutes: float, rate: float, full: bool = False) -> int:
    from roadcalc_ros import WHEELS
    from roadcalc_ros.io.bags import BagWriter, STATE_TYPE, read_drive
    from roadcalc_ros.io.truth import (CHASSIS_TOPIC, INFO_TOPIC, STRING_TYPE, VECTOR_TYPE,
                                       read_truth, truth_topic)
    import json
    ref = REPO / "bags" / "ref_isoC_50kmh_10s"
    d = read_drive(ref)
    t, tr = read_truth(ref, parts=["chassis", "state", "drive_torque"]
                       + (["road", "contact", "tire_state"] if full else []))
    h = 1.0 / rate
    tn = np.arange(d.t[0], d.t[-1], h)
    m = tn.size

    def itp(a):  # (n, k) -> (m, k)
        return np.column_stack([np.interp(tn, d.t, a[:, c]) for c in range(a.shape[1])])

    W = np.stack([itp(d.wrench[w]) for w in WHEELS])
    cp, cv, ca = itp(tr.chassis_pose), itp(tr.chassis_velocity), itp(tr.chassis_acceleration)
    sp = np.stack([itp(tr.spindle_pos[j]) for j in range(4)])
    sv = np.stack([itp(tr.spindle_vel[j]) for j in range(4)])
    sa = np.stack([itp(tr.spindle_acc[j]) for j in range(4)])
    tq = np.stack([np.interp(tn, d.t, tr.drive_torque[j]) for j in range(4)])
    dx = cp[-1, 0] - cp[0, 0] + cv[-1, 0] * h
    dry = sp[:, -1, 4] - sp[:, 0, 4] + sv[:, -1, 4] * h
    n = int(round(minutes * 60 * rate))
    with BagWriter(out) as wr:
        done, k = 0, 0
        while done < n:
            c = min(m, n - done)
            ts = (done + np.arange(c)) * h
            for j, w in enumerate(WHEELS):
                wr.append_wrenches(w, ts, W[j, :c])
            p = cp[:c].copy()
            p[:, 0] += k * dx
            wr.write_samples(CHASSIS_TOPIC, STATE_TYPE, ts, {
                "header.frame_id": "chassis", "wheel": "chassis", "position": p,
                "velocity": cv[:c], "acceleration": ca[:c]})
            for j, w in enumerate(WHEELS):
                q = sp[j, :c].copy()
                q[:, 0] += k * dx
                q[:, 4] += k * dry[j]
                wr.write_samples(truth_topic(w, "state"), STATE_TYPE, ts, {
                    "header.frame_id": f"{w}_spindle", "wheel": w, "position": q,
                    "velocity": sv[j, :c], "acceleration": sa[j, :c]})
                wr.write_samples(truth_topic(w, "drive_torque"), VECTOR_TYPE, ts, {
                    "header.frame_id": f"{w}_spindle", "vector.y": tq[j, :c]})
                if full:        # what the whole-array path wants besides (copied only)
                    for part, arr in (("road", tr.road_point), ("contact", tr.contact_point)):
                        a = itp(arr[j])[:c]
                        a[:, 0] += k * dx
                        wr.write_samples(truth_topic(w, part), "geometry_msgs/msg/PointStamped",
                                         ts, {"header.frame_id": "road", "point.x": a[:, 0],
                                              "point.y": a[:, 1], "point.z": a[:, 2]})
                    ts_ = itp(np.column_stack([tr.tire_state[j], tr.wheel_load[j]]))[:c]
                    wr.write_samples(truth_topic(w, "tire_state"), VECTOR_TYPE, ts, {
                        "header.frame_id": f"{w}_spindle", "vector.x": ts_[:, 0],
                        "vector.y": ts_[:, 1], "vector.z": ts_[:, 2]})
            if k == 0:
                wr.write_samples(INFO_TOPIC, STRING_TYPE, ts[:1], {"data": json.dumps(
                    {"speed_kmh": 50.0, "note": "bench_invert_stream tiled drive"})})
            done += c
            k += 1
    return n


def make_sensor_drive(out: Path, minutes: float, rate: float) -> int:
    """The tiled wrenches (as :func:`make_drive`) and the shipped recorded sensors, tiled at
    their own rates; no /truth (module docstring)."""
    import dataclasses

    from roadcalc_ros import WHEELS
    from roadcalc_ros.core.models.sensors import SensorRecords
    from roadcalc_ros.io.bags import BagWriter, read_drive
    from roadcalc_ros.io.sensors import read_sensors, write_sensors
    ref = REPO / "bags" / "ref_isoC_50kmh_10s"
    d = read_drive(ref)
    rec, _ = read_sensors(ref)
    h = 1.0 / rate
    tn = np.arange(d.t[0], d.t[-1], h)
    m = tn.size
    period = m * h                           # one tile [s]
    W = np.stack([np.column_stack([np.interp(tn, d.t, d.wrench[w][:, c]) for c in range(6)])
                  for w in WHEELS])

    def advance(r, name):
        """Value at the tile's end minus at its start (linear from the last two samples)."""
        a = getattr(r, name)
        end = np.array([np.interp(d.t[0] + period, r.t, a[:, c]) for c in range(a.shape[1])])
        return end - a[0]

    keep = {n: getattr(rec, n).t < d.t[0] + period - 1e-9 for n in ("odom", "imu", "joints")}
    dpos = advance(rec.odom, "position") * np.array([1.0, 1.0, 0.0])
    dang = advance(rec.joints, "angle")

    def tile(r, name, k, shifts):
        kw = {}
        for f in dataclasses.fields(r):
            v = getattr(r, f.name)
            if isinstance(v, np.ndarray):
                v = v[keep[name]]
                if f.name == "t":
                    v = v + k * period
                elif f.name in shifts:
                    v = v + k * shifts[f.name]
            kw[f.name] = v
        return type(r)(**kw)

    n = int(round(minutes * 60 * rate))
    with BagWriter(out) as wr:
        done, k = 0, 0
        while done < n:
            c = min(m, n - done)
            ts = (done + np.arange(c)) * h
            for j, w in enumerate(WHEELS):
                wr.append_wrenches(w, ts, W[j, :c])
            t_end = ts[-1] + 0.5 * h
            recs = {name: tile(getattr(rec, name), name, k, sh) for name, sh in
                    (("odom", {"position": dpos}), ("imu", {}), ("joints", {"angle": dang}))}
            for name, r in recs.items():         # the last tile may be shorter
                if r.t[-1] > t_end:
                    recs[name] = type(r)(**{f.name: (getattr(r, f.name)[r.t <= t_end]
                                                     if isinstance(getattr(r, f.name), np.ndarray)
                                                     else getattr(r, f.name))
                                            for f in dataclasses.fields(r)})
            write_sensors(wr, SensorRecords(**recs))
            done += c
            k += 1
    return n


def io_only(bag: Path, out: Path, window) -> int:
    """The streamed invert's reading and writing without the two steps (the wrenches written
    back, the truth copied): what of the peak RSS is I/O."""
    from roadcalc_ros import WHEELS
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.drive_stream import DriveStream, copy_topics
    from roadcalc_ros.io.invert_stream import DEFAULT_WINDOW
    shutil.rmtree(out, ignore_errors=True)
    ds = DriveStream(bag)
    with BagWriter(out) as wr:
        for win in ds.windows(window or DEFAULT_WINDOW):
            for j, w in enumerate(WHEELS):
                wr.append_wrenches(w, win.stamps_ns, win.wrench[j])
        truth = {t: m for t, m in ds.topics.items() if t.startswith("/truth/")}
        if truth:                # (no connections given: rosbags yields every topic)
            copy_topics(bag, wr, truth)
    shutil.rmtree(out, ignore_errors=True)
    return 0


def main(argv=None) -> int:
    from bench_exchange import peak_rss_of
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=2000.0)
    ap.add_argument("--window", type=int, default=None)
    ap.add_argument("--compare", action="store_true", help="also run --no-stream")
    ap.add_argument("--sensors", action="store_true",
                    help="a real drive: recorded sensors (INS, IMU, encoders), no /truth")
    ap.add_argument("--io-only", nargs=2, metavar=("BAG", "OUT"), default=None,
                    help="(child) only the streamed reading and writing, no steps 1/2")
    ap.add_argument("--dir", default=None, help="work directory (default: temporary, removed)")
    args = ap.parse_args(argv)
    work = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="bench_invs_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        bag = work / "drive"
        shutil.rmtree(bag, ignore_errors=True)
        t0 = time.perf_counter()
        if args.io_only:
            return io_only(Path(args.io_only[0]), Path(args.io_only[1]), args.window)
        n = (make_sensor_drive(bag, args.minutes, args.rate) if args.sensors else
             make_drive(bag, args.minutes, args.rate, full=args.compare))
        size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        dur = n / args.rate
        from roadcalc_ros.io.truth import bag_topics
        print(f"drive: {dur:g} s at {args.rate:g} Hz ({n} samples per wheel, "
              f"{len(bag_topics(bag))} topics, "
              f"{size:.0f} MB), written in {time.perf_counter() - t0:.1f} s; load "
              f"{os.getloadavg()[0]:.1f}")
        print(f"{'job':<22}{'wall [s]':>10}{'CPU [s]':>10}{'x real time (CPU)':>19}"
              f"{'(wall)':>8}{'peak RSS [MB]':>15}")
        cmd = [sys.executable, __file__, "--io-only", str(bag), str(work / "io_out")]
        wall, rss, status, cpu = peak_rss_of(cmd)
        print(f"{'I/O only (read+write)':<22}{wall:>10.1f}{cpu:>10.1f}{dur / cpu:>19.2f}"
              f"{dur / wall:>8.2f}{rss:>15.0f}"
              + ("" if status == 0 else f"   exit status {status}"), flush=True)
        shutil.rmtree(work / "io_out", ignore_errors=True)
        modes = ["--stream"] + (["--no-stream"] if args.compare else [])
        for mode in modes:
            out = work / f"out{mode}"
            shutil.rmtree(out, ignore_errors=True)
            cmd = [sys.executable, "-m", "roadcalc_ros.cli", "invert", str(bag), "-o", str(out),
                   mode] + ([] if args.window is None or mode != "--stream"
                            else ["--window", str(args.window)])
            wall, rss, status, cpu = peak_rss_of(cmd)
            print(f"{'invert ' + mode:<22}{wall:>10.1f}{cpu:>10.1f}{dur / cpu:>19.2f}"
                  f"{dur / wall:>8.2f}{rss:>15.0f}"
                  + ("" if status == 0 else f"   exit status {status}"), flush=True)
    finally:
        if not args.dir:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
