"""Plan a campaign's tasks and run them: in-process, on a local Dask cluster, or on an existing
scheduler (``dask scheduler`` / ``dask worker``).

Tasks are submitted with their dependencies as Dask futures (:class:`Task`); what passes between
them and through the scheduler are the small records of :mod:`roadcalc_ros.campaign.tasks`, the
arrays stay in bag files on the shared cache. A worker that dies (SIGKILL, lost machine) makes the
scheduler run its tasks again on another worker; since a record is written atomically at the end
of a task, a re-run either finds the finished record or computes it again, with the same result.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from roadcalc_ros.campaign import tasks as T
from roadcalc_ros.campaign.cache import code_digest, digest, write_input_yaml

__all__ = ["Task", "plan", "run_tasks", "connect"]


@dataclass
class Task:
    name: str                    # readable and unique: invert/<event>, simulate/<event>/<vehicle>
    kind: str
    fn: object
    job: dict
    deps: tuple = ()             # names of the tasks whose records it takes (in order)
    event: str = ""
    variant: str = ""
    state: str = "pending"       # ok | failed | skipped
    record: dict | None = None
    error: str | None = None
    extra: dict = field(default_factory=dict)


def plan(campaign, cache_root) -> list[Task]:
    """The task list of a campaign (inversions, then system AB runs, then validations)."""
    root = Path(cache_root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    code = code_digest()
    sur_file = write_input_yaml(root, {"surrogate": campaign.surrogate["surrogate"],
                                       **({"wheels": campaign.surrogate["wheels"]}
                                          if campaign.surrogate.get("wheels") else {})})
    common = {"cache": str(root), "code": code}
    veh_files = {v.name: (str(write_input_yaml(root, v.params)), digest(v.params))
                 for v in campaign.vehicles}
    out = []
    for ev in campaign.events:
        rf, rd = veh_files[campaign.reference.name]
        inv = Task(name=f"invert/{ev.name}", kind="invert", fn=T.invert_task, event=ev.name,
                   job={**common, "event": ev.name, "bag": str(ev.bag), "vehicle_file": rf,
                        "vehicle_digest": rd, "surrogate_file": str(sur_file),
                        "surrogate_digest": digest(campaign.surrogate),
                        "speed_kmh": ev.speed_kmh})
        out.append(inv)
    for ev in campaign.events:
        for v in campaign.vehicles:
            vf, vd = veh_files[v.name]
            out.append(Task(name=f"simulate/{ev.name}/{v.name}", kind="simulate",
                            fn=T.simulate_task, deps=(f"invert/{ev.name}",), event=ev.name,
                            variant=v.name,
                            job={**common, "event": ev.name, "variant": v.name,
                                 "vehicle_file": vf, "vehicle_digest": vd,
                                 "is_reference": v is campaign.reference,
                                 "keep": v.name in ev.validation, "k": campaign.k,
                                 "skip": campaign.skip}))
    for ev in campaign.events:
        for vname, bag in ev.validation.items():
            out.append(Task(name=f"validate/{ev.name}/{vname}", kind="validate",
                            fn=T.validate_task, deps=(f"simulate/{ev.name}/{vname}",),
                            event=ev.name, variant=vname,
                            job={**common, "event": ev.name, "variant": vname,
                                 "measured_bag": str(bag), "event_bag": str(ev.bag),
                                 "k": campaign.k, "skip": campaign.skip}))
    return out


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="task", file=sys.stderr, disable=not enabled, smoothing=0.1,
                dynamic_ncols=True, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} tasks "
                "[{elapsed}<{remaining}, {rate_fmt}]")


def _finish(task: Task, by_name: dict, bar) -> None:
    bar.update(1)
    if task.state == "failed":
        bar.write(f"failed: {task.name}: {task.error}", file=sys.stderr)


def _run_inprocess(tasks: list[Task], bar) -> None:
    by_name = {t.name: t for t in tasks}
    for t in tasks:
        deps = [by_name[d] for d in t.deps]
        bad = [d for d in deps if d.state != "ok"]
        if bad:
            t.state, t.error = "skipped", f"not run: {bad[0].name} failed"
        else:
            try:
                t.record = t.fn(t.job, *[d.record for d in deps])
                t.state = "ok"
            except Exception as exc:      # noqa: BLE001 - a task's failure is reported, the rest runs
                t.state, t.error = "failed", _one_line(exc)
        _finish(t, by_name, bar)


def _run_dask(tasks: list[Task], client, bar) -> None:
    from distributed import as_completed

    by_name = {t.name: t for t in tasks}
    futures = {}
    for t in tasks:
        key = f"{t.name.replace('/', '-')}-{digest([t.job, t.deps])[:12]}"
        futures[t.name] = client.submit(t.fn, t.job, *[futures[d] for d in t.deps], key=key,
                                        pure=False, retries=0)
    names = {f.key: n for n, f in futures.items()}
    for fut in as_completed(list(futures.values())):
        t = by_name[names[fut.key]]
        if fut.status == "finished":
            t.record, t.state = fut.result(), "ok"
        else:
            bad = [by_name[d] for d in t.deps if by_name[d].state != "ok"]
            if bad or any(futures[d].status != "finished" for d in t.deps):
                up = bad[0].name if bad else t.deps[0]
                t.state, t.error = "skipped", f"not run: {up} failed"
            else:
                exc = fut.exception()
                t.state, t.error = "failed", _one_line(exc)
        _finish(t, by_name, bar)
    # dependants may have come back before their failed dependency: make "skipped" consistent
    for t in tasks:
        if t.state == "failed" and any(by_name[d].state != "ok" for d in t.deps):
            t.state, t.error = "skipped", f"not run: {t.deps[0]} failed"


def connect(workers: int | None, scheduler: str | None, *, say=print):
    """``(client, cluster, where)``: a Client of an existing scheduler, of a new LocalCluster of
    ``workers`` single-threaded processes, or ``(None, None, 'in-process')`` for workers == 0."""
    import logging

    from roadcalc_ros.io.errors import UsageError

    if scheduler is not None:
        from distributed import Client

        try:
            client = Client(scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError, TypeError) as err:
            raise UsageError(f"--scheduler {scheduler}: cannot connect ({_one_line(err)})") \
                from None
        n = len(client.scheduler_info().get("workers", {}))
        link = _dashboard(client)
        say(f"scheduler {scheduler}: {n} worker(s)" + (f", dashboard {link}" if link else ""))
        return client, None, f"scheduler {scheduler}"
    if workers == 0:
        return None, None, "in-process"
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.CRITICAL)  # failures: our one line
    client = Client(cluster)
    client.register_plugin(_IgnoreSigint(), name="roadcalc-ignore-sigint")
    link = _dashboard(client)
    say(f"local Dask cluster: {workers} worker process(es)"
        + (f", dashboard {link}" if link else ""))
    return client, cluster, f"local cluster of {workers} worker(s)"


try:
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ImportError:                        # pragma: no cover - distributed is a dependency
    _WorkerPlugin = object


class _IgnoreSigint(_WorkerPlugin):
    """Workers of our local cluster ignore SIGINT: a Ctrl-C in the terminal reaches the whole
    process group, and the client alone decides (it closes the cluster); otherwise every worker
    prints its own KeyboardInterrupt traceback."""

    def setup(self, worker):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dashboard(client) -> str | None:
    try:
        info = client.scheduler_info()
        port = info.get("services", {}).get("dashboard")
        return client.dashboard_link if port else None
    except Exception:                      # noqa: BLE001 - no dashboard is not an error
        return None


def run_tasks(tasks: list[Task], client=None, *, progress: bool = True) -> float:
    """Run every task (in-process when ``client`` is None); returns the wall time. Failures are
    recorded on the tasks (``state``, ``error``); the others still run."""
    t0 = time.perf_counter()
    bar = _progress(len(tasks), progress)
    try:
        if client is None:
            _run_inprocess(tasks, bar)
        else:
            _run_dask(tasks, client, bar)
    finally:
        bar.close()
    return time.perf_counter() - t0


def shutdown(client, cluster) -> None:
    """Close the client and, when we started it, the local cluster (its workers end)."""
    for obj in (client, cluster):
        if obj is None:
            continue
        try:
            obj.close(timeout=10) if obj is client else obj.close(timeout=20)
        except Exception:                  # noqa: BLE001 - best effort at the end of a run
            pass
