"""Import speed and memory of a long wheel-force-transducer drive (issue 10, point 3).

Builds a drive of ``--minutes`` at ``--rate`` Hz with 34 channels, as a lab delivers it: the
four wheels' six loads (kN, kN*m, from the shipped reference drive resampled to the rate and
repeated forwards/backwards so that it stays continuous), four encoder angles (deg, wrapped
at 360) and a 6-channel IMU (g, deg/s); writes it as RPC III (16 bit), MDF4 and/or CSV, then
runs ``roadcalc import`` on each in its own process and reports wall time, x real time and the
process's peak RSS (``wait4``). Optionally ``--invert`` also runs ``roadcalc invert`` on the
imported bag (``--speed 50``) and reports its peak RSS.

    .venv/bin/python benchmarks/bench_exchange.py                 # 10 min at 2 kHz, RPC III + MDF4
    .venv/bin/python benchmarks/bench_exchange.py --minutes 1 --formats rsp,mf4,csv
    .venv/bin/python benchmarks/bench_exchange.py --invert        # + invert of the imported bag

Targets: peak RSS <= 1 GB, import >= 20x real time. Figures depend on the machine's load.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

G = 9.80665
LOADS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
WHEELS = ("fl", "fr", "rl", "rr")


def reference_loads(rate: float) -> np.ndarray:
    """(n, 24) loads of the shipped reference drive at ``rate`` (resample_poly)."""
    from fractions import Fraction

    from scipy.signal import resample_poly

    from roadcalc_ros.io.bags import read_drive
    ref = sorted((REPO / "bags").glob("ref_*"))[0]
    d = read_drive(ref)
    W = d.wrench_array()                                    # (4, n, 6)
    X = np.concatenate([W[j] for j in range(4)], axis=1)   # (n, 24)
    r = Fraction(rate * d.sample_period).limit_denominator(1000)
    return resample_poly(X, r.numerator, r.denominator, axis=0) if r != 1 else X


def channel_names():
    names = [f"{w.upper()}_{c.upper()}" for w in WHEELS for c in LOADS]
    names += [f"{w.upper()}_ANGLE" for w in WHEELS]
    names += ["ACC_X", "ACC_Y", "ACC_Z", "GYR_X", "GYR_Y", "GYR_Z"]
    units = (["kN"] * 3 + ["kNm"] * 3) * 4 + ["deg"] * 4 + ["g"] * 3 + ["deg/s"] * 3
    return names, units


def drive_blocks(minutes: float, rate: float, block: int = 65536):
    """Yield (start, (m, 34) values in the file's units) of the whole drive."""
    base = reference_loads(rate) / 1e3
    period = np.concatenate([base, base[::-1]])            # forwards, backwards: continuous
    n = int(round(minutes * 60 * rate))
    rng = np.random.default_rng(0)
    omega = 50 / 3.6 / 0.31                                  # rad/s at 50 km/h
    for start in range(0, n, block):
        k = np.arange(start, min(n, start + block))
        t = k / rate
        loads = period[k % period.shape[0]]
        angle = np.mod(np.degrees(omega * t[:, None] + 0.01 * np.arange(4)), 360.0)
        acc = np.column_stack([0.02 * np.sin(0.5 * t), 0.01 * np.cos(0.3 * t),
                               1.0 + 0.05 * np.sin(2 * np.pi * 1.2 * t)]) + 1e-3 * rng.standard_normal((k.size, 3))
        gyr = np.column_stack([0.5 * np.sin(2 * np.pi * 1.1 * t), 0.4 * np.sin(2 * np.pi * 0.9 * t),
                               0.2 * np.sin(0.1 * t)])
        yield start, np.hstack([loads, angle, acc, gyr])


def write_files(d: Path, minutes: float, rate: float, formats) -> dict[str, Path]:
    from roadcalc_ros.io.rpc3 import INT_FULL_SCALE, Rpc3Writer
    names, units = channel_names()
    out = {}
    # scales from a first pass (max |x| per channel)
    peak = np.zeros(len(names))
    for _, X in drive_blocks(minutes, rate):
        peak = np.maximum(peak, np.abs(X).max(axis=0))
    if "rsp" in formats:
        p = d / "drive.rsp"
        with Rpc3Writer(p, names, units, 1.0 / rate, scales=np.where(peak > 0, peak / INT_FULL_SCALE, 1.0),
                        pts_per_frame=1024, frames_per_group=1) as w:
            for _, X in drive_blocks(minutes, rate):
                w.write(X)
        out["rsp"] = p
    if "mf4" in formats or "csv" in formats:
        X = np.vstack([b for _, b in drive_blocks(minutes, rate)])
        t = np.arange(X.shape[0]) / rate
        if "mf4" in formats:
            from asammdf import MDF, Signal
            mdf = MDF(version="4.10")
            mdf.append([Signal(X[:, k], t, name=n, unit=u) for k, (n, u) in enumerate(zip(names, units))])
            mdf.save(str(d / "drive.mf4"), overwrite=True)
            mdf.close()
            out["mf4"] = d / "drive.mf4"
        if "csv" in formats:
            with open(d / "drive.csv", "w") as f:
                f.write(",".join(["time [s]"] + [f"{n} [{u}]" for n, u in zip(names, units)]) + "\n")
                for s in range(0, X.shape[0], 65536):
                    np.savetxt(f, np.column_stack([t[s:s + 65536], X[s:s + 65536]]), fmt="%.10g", delimiter=",")
            out["csv"] = d / "drive.csv"
        del X
    return out


def write_map(d: Path) -> Path:
    import yaml
    m = {"wheels": {w: {**{c: f"{w.upper()}_{c.upper()}" for c in LOADS}, "angle": f"{w.upper()}_ANGLE"}
                    for w in WHEELS},
         "imu": {"ax": "ACC_X", "ay": "ACC_Y", "az": "ACC_Z", "wx": "GYR_X", "wy": "GYR_Y", "wz": "GYR_Z"}}
    (d / "map.yaml").write_text(yaml.safe_dump(m))
    return d / "map.yaml"


def peak_rss_of(cmd) -> tuple[float, float, int, float]:
    """(wall [s], peak RSS [MB], exit status, CPU user+sys [s]) of the command in a child
    process (wait4)."""
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # child: exec the command, stdout discarded (stderr shows errors)
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, 1)
        env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
        os.chdir(REPO)
        os.execve(cmd[0], cmd, env)
    _, status, ru = os.wait4(pid, 0)
    wall = time.perf_counter() - t0
    return wall, ru.ru_maxrss / 1024.0, os.waitstatus_to_exitcode(status), ru.ru_utime + ru.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=2000.0)
    ap.add_argument("--formats", default="rsp,mf4", help="comma-separated: rsp, mf4, csv")
    ap.add_argument("--invert", action="store_true", help="also run roadcalc invert on the imported bag")
    ap.add_argument("--dir", default=None, help="work directory (default: a temporary one, removed)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    work = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="bench_exchange_"))
    work.mkdir(parents=True, exist_ok=True)
    duration = args.minutes * 60
    results = []
    try:
        t0 = time.perf_counter()
        files = write_files(work, args.minutes, args.rate, formats)
        mp = write_map(work)
        print(f"drive: {args.minutes:g} min at {args.rate:g} Hz, 34 channels "
              f"({int(duration * args.rate)} samples each); files written in {time.perf_counter() - t0:.1f} s: "
              + ", ".join(f"{k} {p.stat().st_size / 1e6:.0f} MB" for k, p in files.items()))
        print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores shared: wall time depends on it; "
              f"CPU time much less)")
        print(f"{'job':<28}{'wall [s]':>10}{'x real time':>13}{'CPU [s]':>10}{'x real time/CPU':>17}"
              f"{'peak RSS [MB]':>15}")
        for fmt, path in files.items():
            bag = work / f"bag_{fmt}"
            shutil.rmtree(bag, ignore_errors=True)
            cmd = [sys.executable, "-m", "roadcalc_ros.cli", "import", str(path), "-o", str(bag), "--map", str(mp)]
            wall, rss, status, cpu = peak_rss_of(cmd)
            if status != 0:
                print(f"import {fmt}: exit status {status}")
                return 1
            results.append({"job": f"import {fmt}", "wall_s": wall, "x_real_time": duration / wall,
                            "cpu_s": cpu, "peak_rss_mb": rss})
            print(f"{'import ' + fmt:<28}{wall:>10.1f}{duration / wall:>13.1f}{cpu:>10.1f}"
                  f"{duration / cpu:>17.1f}{rss:>15.0f}")
        if args.invert:
            bag = work / f"bag_{next(iter(files))}"
            out = work / "inverted"
            shutil.rmtree(out, ignore_errors=True)
            cmd = [sys.executable, "-m", "roadcalc_ros.cli", "invert", str(bag), "-o", str(out), "--speed", "50"]
            wall, rss, status, cpu = peak_rss_of(cmd)
            results.append({"job": "invert", "wall_s": wall, "x_real_time": duration / wall,
                            "cpu_s": cpu, "peak_rss_mb": rss, "exit_status": status})
            print(f"{'invert (--speed 50)':<28}{wall:>10.1f}{duration / wall:>13.1f}{cpu:>10.1f}"
                  f"{duration / cpu:>17.1f}{rss:>15.0f}"
                  + ("" if status == 0 else f"   exit status {status}"))
        if args.json:
            Path(args.json).write_text(json.dumps({"minutes": args.minutes, "rate": args.rate,
                                                   "results": results}, indent=2))
    finally:
        if not args.dir:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
