"""Where the seven-process live latency goes (issue 12): the suite as seven processes at rate 1
(bench_suite.suite_processes) with a benchmark-only probe in every process
(benchmarks/live_probe/sitecustomize.py: stamps of window publications and subscription
callbacks on the shared monotonic clock, timer callbacks, garbage-collector pauses, CPU), then
per hop p50/p99/max [ms] over the windows:

- replay -> vehicle: a wrench window's publication -> the vehicle's callback for it starts
  (DDS + the vehicle's wake-up);  vehicle cb: that callback's duration;
- vehicle -> inversion: a state window's publication -> the inversion's callback starts;
- inversion cb: the state callback (the one that publishes the profile) duration;
- replay -> inversion (wrench): the wrench's publication -> the inversion's wrench callback;
  with poll_inputs (issue 12: no wrench callback) ``received``: -> its DDS reception, and
  ``taken``: -> the inversion took it (at a state window);
- chain: the replay's publication of wrench window k -> the first profile publication after
  the arrival of the state window that step 1 published for it (starts STEP1_LAG samples
  earlier), all wheels;

and per process: CPU per second of drive, GC pauses (count, sum, max, generation 2 count) and
timer callbacks > 0.1 ms during the drive; ready/steady latencies as bench_suite prints them.

    .venv/bin/python benchmarks/bench_live_hops.py [--window 50] [--guide truth] [--span 3] [--repeat 1]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

import bench_suite as bs  # noqa: E402
from roadcalc_ros.nodes.inversion import STEP1_LAG  # noqa: E402


def q(a):
    a = np.asarray(a) * 1e3
    return "—" if not a.size else f"{np.median(a):.2f}/{np.percentile(a, 99):.2f}/{a.max():.2f}"


def load(probe: Path) -> dict:
    procs = {}
    for f in probe.glob("*.txt"):
        ev = [ln.split() for ln in f.read_text().splitlines()]
        subs = {e[1] for e in ev if e[0] == "sub"}
        pubs = {e[1] for e in ev if e[0] == "pub"}
        if any("profile_window" in t for t in pubs):
            name = "inversion " + next(t for t in pubs if "profile_window" in t).split("/")[-2]
        elif any("state_window" in t for t in pubs):
            name = "vehicle"
        elif any("wrench_window" in t for t in pubs):
            name = "replay"
        elif subs or any(e[0] in ("subscribe", "take") for e in ev):   # (polled: no callbacks)
            name = "recorder"
        else:
            continue
        procs[name] = ev
    return procs


def analyse(procs: dict, sim: float) -> None:
    rp, vh = procs.get("replay", []), procs.get("vehicle", [])
    pub_w = {(e[1].split("/")[-2], int(e[2])): float(e[3]) for e in rp if e[0] == "pub"}
    t_lo, t_hi = min(pub_w.values()), max(pub_w.values())
    hops = defaultdict(list)
    for e in vh:
        if e[0] == "sub" and "wrench_window" in e[1]:
            k = (e[1].split("/")[-2], int(e[2]))
            if k in pub_w:
                hops["replay -> vehicle"].append(float(e[3]) - pub_w[k])
                hops["vehicle cb"].append(float(e[4]) - float(e[3]))
    pub_s = {(e[1].split("/")[-2], int(e[2])): float(e[3]) for e in vh if e[0] == "pub"
             and "state_window" in e[1]}
    for name, ev in procs.items():
        if not name.startswith("inversion"):
            continue
        w = name.split()[1]
        prof = sorted(float(e[3]) for e in ev if e[0] == "pub")
        for e in ev:
            if e[0] != "sub":
                continue
            k = (w, int(e[2]))
            if "state_window" in e[1] and k in pub_s:
                hops["vehicle -> inversion"].append(float(e[3]) - pub_s[k])
                hops["inversion state cb"].append(float(e[4]) - float(e[3]))
                i = np.searchsorted(prof, float(e[3]))
                kw = (w, k[1] + STEP1_LAG)     # the wrench window whose step-1 push published it
                if i < len(prof) and kw in pub_w:
                    hops["chain: replay pub -> profile pub"].append(prof[i] - pub_w[kw])
            if "wrench_window" in e[1] and k in pub_w:
                hops["replay -> inversion (wrench)"].append(float(e[3]) - pub_w[k])
        for e in ev:
            if e[0] == "take" and "wrench_window" in e[1] and (w, int(e[2])) in pub_w:
                t_pub = pub_w[(w, int(e[2]))]
                if float(e[4]) > 0:
                    hops["replay -> inversion (wrench received)"].append(float(e[4]) - t_pub)
                hops["replay -> inversion (wrench taken)"].append(float(e[3]) - t_pub)
    print("| hop | p50/p99/max [ms] | n |\n|---|---|---|")
    for k, v in hops.items():
        print(f"| {k} | {q(v)} | {len(v)} |")
    print("\n| process | CPU per s of drive | GC pauses in the drive (n, sum, max ms, gen-2 n) | "
          "timer callbacks > 0.1 ms (n, max ms) |\n|---|---|---|---|")
    for name, ev in sorted(procs.items()):
        cpu = [(float(e[1]), float(e[2])) for e in ev if e[0] == "cpu" and t_lo - 0.3 <= float(e[1]) <= t_hi + 0.3]
        c = (cpu[-1][1] - cpu[0][1]) / (cpu[-1][0] - cpu[0][0]) if len(cpu) > 1 else float("nan")
        g = [(int(e[1]), float(e[3]) - float(e[2])) for e in ev if e[0] == "gc" and t_lo <= float(e[2]) <= t_hi]
        tm = [float(e[3]) - float(e[2]) for e in ev if e[0] == "timer" and t_lo <= float(e[2]) <= t_hi]
        gs = f"{len(g)}, {sum(d for _, d in g) * 1e3:.1f}, {max((d for _, d in g), default=0) * 1e3:.1f}, " \
             f"{sum(1 for gen, _ in g if gen == 2)}"
        print(f"| {name} | {c:.2f} s | {gs} | {len(tm)}, {max(tm, default=0) * 1e3:.1f} |")


def timeline(procs: dict, at: float, span: float = 0.06) -> None:
    """Every probe event in [at, at + span) of all processes, in time order [ms from at]."""
    rows = []
    for name, ev in procs.items():
        for e in ev:
            if e[0] in ("pub", "sub") and at <= float(e[3]) < at + span:
                end = f"..{(float(e[4]) - at) * 1e3:.2f}" if e[0] == "sub" else ""
                rows.append((float(e[3]), f"{(float(e[3]) - at) * 1e3:7.2f}{end:9s} {name:13s} "
                                          f"{e[0]} {'/'.join(e[1].split('/')[-3:])} {e[2]}"))
            elif e[0] in ("gc", "timer") and at <= float(e[2]) < at + span:
                rows.append((float(e[2]), f"{(float(e[2]) - at) * 1e3:7.2f}..{(float(e[3]) - at) * 1e3:.2f} "
                                          f"{name:13s} {e[0]} {e[1]}"))
    for _, r in sorted(rows):
        print("    " + r)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--guide", default="truth")
    ap.add_argument("--span", type=float, default=3.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--timeline", type=float, default=0.0,
                    help="also print every event of this long [s] from the drive's middle")
    args = ap.parse_args()
    from roadcalc_ros.io.bags import read_drive
    bag = sorted(bs.REPO.glob("bags/ref_*"))[0]
    d = read_drive(bag)
    offset = max(0.0, float(d.t[-1] - d.t[0]) - args.span)
    sim = (d.n - int(round(offset / d.sample_period))) * d.sample_period
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(HERE / "live_probe")] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    for r in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            probe = Path(tmp) / "probe"
            probe.mkdir()
            os.environ["ROADCALC_PROBE_DIR"] = str(probe)
            print(f"\n## {args.guide}, window {args.window}, run {r + 1}; load average "
                  f"{os.getloadavg()[0]:.1f}")
            _, lat = bs.suite_processes(bag, Path(tmp) / "out", args.window, offset, guide=args.guide,
                                        executor="events", rate=1.0, stats=True)
            os.environ.pop("ROADCALC_PROBE_DIR")
            print("latency p50/p99/max [ms], worst wheel: " + ", ".join(
                f"{k} {bs.fmt(lat, k)}" for k in ("lag", "own", "ready", "steady_ready")))
            procs = load(probe)
            analyse(procs, sim)
            if args.timeline:
                pw = sorted(float(e[3]) for e in procs.get("replay", []) if e[0] == "pub")
                print("\ntimeline [ms]:")
                timeline(procs, pw[len(pw) // 2], args.timeline)


if __name__ == "__main__":
    main()
