"""``roadcalc campaign SPEC.yaml -o DIR``: a durability campaign (many drives x many variants) on
Dask (:mod:`roadcalc_ros.campaign`).

``--workers N`` starts a local cluster of N single-threaded worker processes (default: the
number of cores; 0 runs every task in this process), ``--scheduler tcp://HOST:PORT`` uses an
existing ``dask scheduler`` with its ``dask worker`` processes (any machines that see the bags
and the cache at the same paths). ``--cache PATH`` puts the content-addressed cache elsewhere
than ``DIR/cache`` (e.g. on the cluster's shared storage). Exit status 0 when every task
finished, 1 when some failed (named in report.md, every other result written), 2 on bad input,
130 on Ctrl-C (finished tasks stay in the cache: the rerun computes only the rest).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from roadcalc_ros.cli.common import PROG, UsageError


def register(sub) -> None:
    p = sub.add_parser("campaign", help="many drives x many variants on Dask: inversions, system "
                       "AB runs, pseudo-damage totals, report.md with a heat map")
    p.add_argument("spec", metavar="SPEC.yaml", help="campaign specification (DESIGN.md)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of a local Dask cluster (default: the cores, "
                        f"{os.cpu_count()} here; 0: in this process, no cluster)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of a running `dask scheduler` (tcp://HOST:PORT) whose "
                        "`dask worker` processes see the bags and the cache at the same paths")
    p.add_argument("--cache", default=None, metavar="PATH",
                   help="cache directory (default DIR/cache); shared storage for a cluster")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(args) -> int:
    # one BLAS thread per process: the workers are the parallelism (and results do not depend on
    # the thread count); the local cluster's workers get the same from Dask's nanny
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from roadcalc_ros.campaign.cache import code_digest
    from roadcalc_ros.campaign.engine import connect, plan, run_tasks, shutdown
    from roadcalc_ros.campaign.report import write_outputs
    from roadcalc_ros.campaign.spec import load_campaign

    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers: must be >= 0, got {args.workers}")
    spec = load_campaign(args.spec)
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a directory")
    cache = Path(args.cache) if args.cache else out / "cache"
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    t0 = time.perf_counter()
    client = cluster = None
    try:
        client, cluster, where = connect(None if args.scheduler else workers, args.scheduler,
                                         say=_say)
        tasks = plan(spec, cache)
        wall = run_tasks(tasks, client, progress=not args.no_progress)
    finally:
        shutdown(client, cluster)
    info = {"where": where, "wall": wall, "cache": str(cache.resolve()), "code": code_digest()}
    names = write_outputs(spec, tasks, out, info)
    ran = sum(1 for t in tasks if t.record and t.record.get("ran"))
    cached = sum(1 for t in tasks if t.state == "ok" and not t.record.get("ran"))
    failed = [t for t in tasks if t.state == "failed"]
    skipped = sum(1 for t in tasks if t.state == "skipped")
    print(f"{PROG} campaign: {len(tasks)} tasks on {where} (ran {ran}, cached {cached}, "
          f"failed {len(failed)}, not run {skipped}) in {time.perf_counter() - t0:.1f} s -> "
          f"{out}: {', '.join(names)}")
    if failed:
        for t in failed:
            _say(f"{PROG} campaign: failed: {t.name}: {t.error}")
        return 1
    return 1 if skipped else 0
