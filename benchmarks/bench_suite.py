"""Benchmarks of the node suite (issues 5 and 12); prints figures.

- live (rate 1): per-sample latency p50/p99/max, worst wheel, at windows 1, 10, 50, in one
  process and across seven processes, step 1 guided by /truth and by the drive's INS sensors,
  with rclpy's SingleThreadedExecutor (``default``) and EventsExecutor (``events``): ``own`` =
  a sample's wrench window arrives at the inversion node -> its profile sample is published;
  ``ready`` = from the arrival of sample j + look-ahead (step 1's 2 + the inverter's 3 samples:
  the last input j's profile needs; sensor-guided also the arrival of the first INS / IMU
  message stamped at or after that sample, which its guidance interpolates to: inversion
  parameter ``latency_sensors``); ``steady`` = without the start-up; ``replay lag`` = how
  late the replay published its windows against the wall-clock schedule (issue 12: the
  SingleThreadedExecutor serves the replay's timer last and hides a backlog there);
- burst (rate 0): the suite's data phase in x real time, one process (windows 50, 1000) and
  seven processes (window 50), the same guides and executors.

The data phase starts once the consumers are warm (compiled kernels loaded, warm-up threads
done; seven processes: the replay is started only then), so that it measures the drive and
not the start-up of the other processes. ``BENCH_RECORDER_PARAMS="poll_period:=0"`` (environment)
passes more parameters to the seven-process suite's recorder_node.

    .venv/bin/python benchmarks/bench_suite.py [--span 4] [--windows 1 10 50] [--guides truth ins]
        [--executors default events] [--skip-processes] [--skip-live] [--skip-burst]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_roslog_"))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import rclpy  # noqa: E402

from roadcalc_ros.io.bags import read_drive  # noqa: E402
from roadcalc_ros.nodes.entry import build_suite, make_executor  # noqa: E402


def suite_in_process(bag, out, window, rate, offset, guide="auto", executor=None):
    """(data-phase wall [s], the inversions' statistics, step-1 compute [s]); ``executor``:
    a ROADCALC_EXECUTOR value (None: the environment's, i.e. the default events)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    old = os.environ.get("ROADCALC_EXECUTOR")
    try:
        nodes = build_suite(ctx, bag=str(bag), output=str(out), namespace=f"/bench_{window}_{int(rate)}",
                            window=window, rate=rate, start_offset=offset, overwrite=True,
                            guide=guide)
        if executor is not None:
            os.environ["ROADCALC_EXECUTOR"] = executor
        ex = make_executor(ctx)
        warm_up_in_process(nodes)
        for nd in nodes:
            ex.add_node(nd)
        replay = nodes[-1]
        while replay.t_wall0 is None:
            ex.spin_once(timeout_sec=0.01)
        t0, c0 = time.perf_counter(), time.process_time()
        while not nodes[0].done.done():
            ex.spin_once(timeout_sec=0.01)
        wall = time.perf_counter() - t0
        lag = replay.lag_statistics()      # paced: how late the replay published (issue 12)
        stats = [dict(nd.last_statistics, cpu_s=time.process_time() - c0, **lag) for nd in nodes[2:6]]
        return wall, stats, nodes[1].compute_time_total
    finally:
        if executor is not None:
            if old is None:
                os.environ.pop("ROADCALC_EXECUTOR", None)
            else:
                os.environ["ROADCALC_EXECUTOR"] = old
        rclpy.try_shutdown(context=ctx)


def warm_up_in_process(nodes, timeout: float = 60.0) -> None:
    """Before the first spin: the kernels' background load and the nodes' warm-up threads done,
    so that the data phase measures the drive (the first windows of a fresh process ran on the
    numpy reference path while the kernels loaded: 0.6-1.6 s of step 1 in the first run)."""
    from roadcalc_ros.core import kernels

    t_end = time.monotonic() + timeout
    while kernels._pending and time.monotonic() < t_end:
        time.sleep(0.01)
    for nd in nodes:
        w = getattr(nd, "_warm", None)
        if w is not None:
            w.join(max(0.0, t_end - time.monotonic()))


def suite_processes(bag, out, window, offset, guide="auto", executor=None, rate=0.0,
                    stats=False):
    """Seven processes (replay, vehicle, four inversions, recorder): the replay's data-phase
    wall [s] (burst), or with ``stats`` also the inversions' per-sample latencies parsed from
    their end-of-drive log lines ({key: (p50, p99, max)}, the worst wheel)."""
    from ament_index_python.packages import get_package_prefix

    lib = Path(get_package_prefix("roadcalc_ros")) / "lib" / "roadcalc_ros"
    ns = ["-r", f"__ns:=/benchp_{os.getpid()}_{window}_{guide}_{executor}_{int(rate)}"]
    wheels = ("fl", "fr", "rl", "rr")
    topics = [f"spindle/{w}/{k}_window" for k in ("wrench", "state") for w in wheels] + \
             [f"road/{w}/profile_window" for w in wheels]
    env = dict(os.environ)
    if executor is not None:
        env["ROADCALC_EXECUTOR"] = executor
    logs = []

    def run(exe, *a):   # stderr to a file: a full pipe would block the node
        logs.append(tempfile.TemporaryFile("w+"))
        return subprocess.Popen([str(lib / exe), "--ros-args", *ns, *a], env=env,
                                stdout=subprocess.DEVNULL, stderr=logs[-1], text=True)
    # BENCH_RECORDER_PARAMS="poll_period:=0 ...": more recorder parameters (issue 12: the
    # recorder's callback per window against its polled subscriptions, side by side)
    extra = [a for kv in os.environ.get("BENCH_RECORDER_PARAMS", "").split() for a in ("-p", kv)]
    procs = [run("recorder_node", "-p", f"output:={out}", "-p", "overwrite:=true",
                 "-p", f"topics:=[{','.join(topics)}]", *extra),
             run("vehicle_node", "-p", f"reference_bag:={bag}", "-p", f"guide:={guide}")]
    from roadcalc_ros.nodes.entry import LATENCY_SENSORS
    lat = ["-p", f"latency_sensors:={LATENCY_SENSORS[guide]}"] \
        if rate > 0 and LATENCY_SENSORS.get(guide) else []
    procs += [run("inversion_node", "-r", f"__node:=inversion_{w}", "-p", f"wheel:={w}", *lat)
              for w in wheels]
    warm_up(procs, logs)
    rep = run("replay_node", "-p", f"bag:={bag}", "-p", f"window:={window}", "-p", f"rate:={rate}",
              "-p", f"start_offset:={offset}", "-p", "wait_for_subscribers:=3",
              "-p", "wait_for_consumers:=6",
              # live: the nodes' kernels and the vehicle's target-speed fit done before the drive
              "-p", f"start_delay:={3.0 if rate == 0 else 10.0}",
              "-p", "pace:=6" if rate == 0 else "pace:=0", "-p", "wait_timeout:=120.0",
              "-p", f"sensors:={'false' if guide == 'truth' else 'true'}")
    try:
        rep.wait(timeout=600)
        procs[0].wait(timeout=120)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:    # reported, not hidden: a node that ignores
                p.kill()                         # SIGTERM is a defect (seen once, issue 12)
                p.wait()
                print(f"  !! {' '.join(p.args[:1] + p.args[-4:])} did not stop within 30 s of "
                      f"SIGTERM: killed", file=sys.stderr)
    text = []
    for f in logs:
        f.seek(0)
        text.append(f.read())
        f.close()
    line = [ln for ln in text[-1].splitlines() if "replayed" in ln]
    # "... wall 1.234 s, ..." from the replay's summary: data phase only (no start-up)
    wall = float(line[-1].split("wall ")[1].split(" s")[0]) if line else float("nan")
    if not stats:
        return wall
    lat = worst([parse_latency(t) for t in text[2:6]])
    if line and "lag behind the schedule" in line[-1]:
        v = line[-1].split("p50/p99/max ")[1].split(" ms")[0]
        lat["lag"] = tuple(float(x) for x in v.split("/"))
    return wall, lat


def warm_up(procs, logs, timeout: float = 60.0) -> None:
    """Wait until the consumers have started: every log says "ready" and, with compiled
    kernels, "kernels loaded" (the recorder: "recording"), so that the replay's data phase
    measures the drive, not the other processes' start-up (under load the kernels' background
    load took 2.5-4.8 s, longer than the replay's start_delay). Reads the logs with pread: the
    children share the files' offsets."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        texts = [os.pread(f.fileno(), 1 << 20, 0).decode(errors="replace") for f in logs]
        if any(p.poll() is not None for p in procs):
            return                              # one ended early: the run reports it
        if all(("recording" in t) if i == 0 else
               ("ready" in t and ("kernels: compiled" not in t or "kernels loaded" in t))
               for i, t in enumerate(texts)):
            return
        time.sleep(0.05)


def parse_latency(log: str) -> dict:
    """{own, ready, steady_own, steady_ready: (p50, p99, max) [ms]} from an inversion node's
    end-of-drive log line (``... key=p50/p99/max ...``)."""
    line = [ln for ln in log.splitlines() if "per-sample latency" in ln]
    out = {}
    if line:
        for tok in line[-1].split("samples): ")[1].split():
            if "=" in tok:
                k, v = tok.split("=")
                out[k] = tuple(float(x) for x in v.rstrip(",").split("/")[:3])
    return out


def stats_latency(s: dict) -> dict:
    """The same from an inversion node's ``last_statistics``."""
    out = {k: tuple(s[f"{p}_{q}_ms"] for q in ("p50", "p99", "max"))
           for k, p in (("own", "sample_latency"), ("ready", "ready_latency"),
                        ("steady_own", "steady_sample_latency"),
                        ("steady_ready", "steady_ready_latency"))}
    if "lag_p50_ms" in s:
        out["lag"] = tuple(s[f"lag_{q}_ms"] for q in ("p50", "p99", "max"))
    return out


def worst(per_wheel: list) -> dict:
    """Per key the largest p50, p99 and max over the wheels."""
    per_wheel = [d for d in per_wheel if d]
    if not per_wheel:
        return {}
    return {k: tuple(max(d[k][i] for d in per_wheel) for i in range(3)) for k in per_wheel[0]
            if all(k in d for d in per_wheel)}


def fmt(lat: dict, key: str) -> str:
    v = lat.get(key)
    return "—" if v is None else "/".join(f"{x:.1f}" for x in v)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--span", type=float, default=4.0, help="seconds at the end of the reference drive")
    ap.add_argument("--windows", type=int, nargs="+", default=[1, 10, 50])
    ap.add_argument("--burst-windows", type=int, nargs="+", default=[50, 1000])
    ap.add_argument("--guides", nargs="+", default=["truth", "ins"])
    ap.add_argument("--executors", nargs="+", default=["default", "events"])
    ap.add_argument("--skip-processes", action="store_true")
    ap.add_argument("--skip-live", action="store_true")
    ap.add_argument("--skip-burst", action="store_true")
    args = ap.parse_args()
    bag = sorted(REPO.glob("bags/ref_*"))[0]
    d = read_drive(bag)
    offset = max(0.0, float(d.t[-1] - d.t[0]) - args.span)
    n = d.n - int(round(offset / d.sample_period))
    sim = n * d.sample_period
    print(f"drive: {bag.name}, last {sim:.3f} s ({n} samples x 4 wheels); load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_live:
            print("\nreal time (rate 1): per-sample latency p50/p99/max [ms], worst wheel; own = "
                  "its wrench window's arrival -> its profile's publication, ready = from the "
                  "arrival of sample j + look-ahead (the last input it needs, with sensor guidance also the "
                  "first INS/IMU message at or after it); steady = without "
                  "the start-up (samples that arrived before the first profile); replay lag = how "
                  "late the replay published its windows against the wall-clock schedule (an "
                  "executor that serves the replay's timer late hides its backlog there, not in "
                  "own/ready)")
            print(f"| where | guide | window | executor | replay lag | own | ready | steady own "
                  f"| steady ready | CPU per s of drive |")
            print("|---|---|---|---|---|---|---|---|---|---|")
            for where in ("one process", "7 processes"):
                if where == "7 processes" and args.skip_processes:
                    continue
                for g in args.guides:
                    for w in args.windows:
                        for ex in args.executors:    # innermost: side by side in time
                            cpu = "—"
                            if where == "one process":
                                _, st, _ = suite_in_process(bag, Path(tmp) / f"rt{w}{g}{ex}", w, 1.0,
                                                            offset, guide=g, executor=ex)
                                lat = worst([stats_latency(x) for x in st])
                                cpu = f"{st[0]['cpu_s'] / sim:.2f} s"
                            else:
                                _, lat = suite_processes(bag, Path(tmp) / f"prt{w}{g}{ex}", w, offset,
                                                         guide=g, executor=ex, rate=1.0, stats=True)
                            print(f"| {where} | {g} | {w} | {ex} | {fmt(lat, 'lag')} | {fmt(lat, 'own')} | "
                                  f"{fmt(lat, 'ready')} | {fmt(lat, 'steady_own')} | "
                                  f"{fmt(lat, 'steady_ready')} | {cpu} |", flush=True)
            print(f"load average {os.getloadavg()[0]:.1f}")
        if args.skip_burst:
            return
        print("\nburst (rate 0): whole suite, data phase (first window published -> bag finalised)")
        print("| where | guide | window | executor | wall [s] | x real time | CPU [s] | "
              "x real time per CPU s | step 1 [s] |")
        print("|---|---|---|---|---|---|---|---|---|")
        for g in args.guides:
            for w in args.burst_windows:
                for ex in args.executors:
                    wall, st, t1 = suite_in_process(bag, Path(tmp) / f"b{w}{g}{ex}", w, 0.0, offset,
                                                    guide=g, executor=ex)
                    cpu = st[0]["cpu_s"]
                    print(f"| one process | {g} | {w} | {ex} | {wall:.2f} | {sim / wall:.1f} | "
                          f"{cpu:.2f} | {sim / cpu:.1f} | {t1:.2f} |", flush=True)
            if not args.skip_processes:
                for ex in args.executors:
                    wall = suite_processes(bag, Path(tmp) / f"p{g}{ex}", 50, offset, guide=g,
                                           executor=ex)
                    print(f"| 7 processes | {g} | 50 | {ex} | {wall:.2f} | {sim / wall:.1f} | | | |",
                          flush=True)
        print(f"load average {os.getloadavg()[0]:.1f}")

if __name__ == "__main__":
    main()
