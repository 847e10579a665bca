#!/usr/bin/env python3
"""Benchmark of ``roadcalc campaign`` (issue 11): throughput in tasks per minute with 1 and 2
local Dask workers, the scheduler's overhead per task, and the cost against events x variants.

    .venv/bin/python benchmarks/bench_campaign.py [--duration 1.0] [--events 2]

Events are short virtual measurements of the reference car (``roadcalc measure``, made once into
``--work``). Every campaign runs with a fresh cache. Prints:

* per worker count: wall time of the tasks (cluster start excluded), tasks/min and system-AB
  runs/min, the speed-up of 2 workers over 1;
* overhead: wall time per no-op task (500 mapped at once) and per sequential round trip;
* linearity: CPU seconds summed over the tasks for a grid of events x variants, the
  least-squares fit T = E*t_inv + E*(V+1)*t_sim (V variants + the reference car) and its
  largest relative residual.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROADS = [("iso8608:C", 40), ("iso8608:D", 30), ("iso8608:B+cleat@5:0.02x0.1", 50),
         ("iso8608:C", 60)]
VARIANTS = ("var1", "var2", "var3")


def make_events(work: Path, n: int, duration: float) -> list[Path]:
    procs, bags = [], []
    for i in range(n):
        road, kmh = ROADS[i % len(ROADS)]
        bag = work / f"ref_event{i}"
        bags.append(bag)
        if not (bag / "metadata.yaml").is_file():
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "roadcalc_ros.cli", "measure", "-o", str(bag), "--road",
                 road, "--speed", str(kmh), "--duration", str(duration), "--seed", str(i),
                 "--no-progress"], cwd=REPO, stdout=subprocess.DEVNULL))
    for p in procs:
        if p.wait() != 0:
            raise SystemExit("roadcalc measure failed")
    return bags


def spec_for(work: Path, bags, n_var: int, name: str) -> Path:
    import json
    spec = {"campaign": {"reference": {"vehicle": "ref"},
                         "events": [{"name": b.name, "bag": str(b), "repeats": 1} for b in bags],
                         "variants": list(VARIANTS[:n_var]), "metrics": {"k": 5, "skip": 0.3}}}
    p = work / f"{name}.yaml"
    p.write_text(json.dumps(spec))
    return p


def run(spec_path: Path, cache: Path, client):
    from roadcalc_ros.campaign.engine import plan, run_tasks
    from roadcalc_ros.campaign.spec import load_campaign

    shutil.rmtree(cache, ignore_errors=True)
    tasks = plan(load_campaign(spec_path), cache)
    wall = run_tasks(tasks, client, progress=False)
    bad = [t for t in tasks if t.state != "ok"]
    if bad:
        raise SystemExit(f"{bad[0].name}: {bad[0].error}")
    return tasks, wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=1.0, help="seconds per event (default 1)")
    ap.add_argument("--events", type=int, default=2, help="events of the throughput runs")
    ap.add_argument("--work", default=None, help="folder for the events (default: a temp dir)")
    args = ap.parse_args()
    from roadcalc_ros.campaign.engine import connect, shutdown
    from roadcalc_ros.campaign.tasks import noop_task

    work = Path(args.work or tempfile.mkdtemp(prefix="bench_campaign_"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bags = make_events(work, max(args.events, 2), args.duration)
    print(f"events: {len(bags)} x {args.duration:g} s at 1 kHz, made in "
          f"{time.perf_counter() - t0:.0f} s ({work}); machine load "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    E, V = args.events, 2
    spec = spec_for(work, bags[:E], V, "throughput")
    n_sims = E * (V + 1)
    rates = {}
    for nw in (1, 2):
        client, cluster, where = connect(nw, None, say=lambda s: None)
        try:
            tasks, wall = run(spec, work / f"cache_w{nw}", client)
            if nw == 2:
                # scheduler overhead: many no-op tasks at once, and sequential round trips
                t = time.perf_counter()
                client.gather(client.map(noop_task, range(500), pure=False))
                per_task = (time.perf_counter() - t) / 500
                t = time.perf_counter()
                for i in range(50):
                    client.submit(noop_task, i, pure=False).result()
                round_trip = (time.perf_counter() - t) / 50
        finally:
            shutdown(client, cluster)
        rates[nw] = len(tasks) / wall * 60
        cpu = sum(t.record["cpu"] for t in tasks)
        print(f"{nw} worker(s): {len(tasks)} tasks ({E} inversions + {n_sims} system-AB runs) in "
              f"{wall:.1f} s wall: {rates[nw]:.1f} tasks/min, {n_sims / wall * 60:.1f} "
              f"system-AB runs/min; task CPU {cpu:.1f} s "
              f"({cpu / (len(tasks) * args.duration):.2f} CPU-s per s of drive and task)")
    print(f"speed-up 2 workers / 1: x{rates[2] / rates[1]:.2f}")
    mean_task = sum(t.record["wall"] for t in tasks) / len(tasks)
    print(f"scheduler overhead: {per_task * 1e3:.2f} ms per no-op task (500 mapped), "
          f"{round_trip * 1e3:.1f} ms per sequential round trip; "
          f"{100 * round_trip / mean_task:.2f} % of a mean task ({mean_task:.2f} s)")

    # linearity in events x variants: CPU of the tasks, in-process
    import numpy as np
    rows, T = [], []
    run(spec_for(work, bags[:1], 1, "warm_up"), work / "cache_grid", None)   # imports, caches
    for e, v in ((1, 1), (2, 1), (1, 2), (2, 2)):
        tasks, wall = run(spec_for(work, bags[:e], v, f"grid_{e}_{v}"), work / "cache_grid", None)
        cpu = sum(t.record["cpu"] for t in tasks)
        rows.append((e, e * (v + 1)))
        T.append(cpu)
        print(f"grid E={e} V={v}: {len(tasks)} tasks, CPU {cpu:.2f} s, wall {wall:.2f} s")
    A = np.array(rows, dtype=float)
    coef, *_ = np.linalg.lstsq(A, np.array(T), rcond=None)
    fit = A @ coef
    res = np.abs(fit - T) / np.array(T)
    print(f"fit T = E*t_inv + E*(V+1)*t_sim: t_inv {coef[0]:.2f} s, t_sim {coef[1]:.2f} s per "
          f"event of {args.duration:g} s; largest relative residual {res.max():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
