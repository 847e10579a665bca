"""roadcalc campaign (issue 11): numbers against references, the same results in-process, on a
local Dask cluster and on an external scheduler with two workers, and the faults (a worker
SIGKILLed mid-task, a corrupt event bag, Ctrl-C, a changed variant). Short drives (1.2 s at
1 kHz) keep it to about a minute on an idle machine."""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
       "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
DURATION = "1.2"
N_TASKS = 9          # 2 inversions + 2 events x 3 vehicles (ref, var1, var2) + 1 validation


def roadcalc(*args, timeout=300, **kw):
    return subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", *map(str, args)], cwd=REPO,
                          env=ENV, capture_output=True, text=True, timeout=timeout, **kw)


def spawn(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "roadcalc_ros.cli", *map(str, args)],
                            cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """Two events of the reference car and one var1 drive on the first event's road."""
    d = tmp_path_factory.mktemp("drives")
    runs = {"ref_rough": ("ref", "iso8608:C", 40), "ref_cobble": ("ref", "iso8608:D", 30),
            "var1_rough": ("var1", "iso8608:C", 40)}
    procs = [spawn("measure", "-o", d / name, "--vehicle", veh, "--road", road, "--speed", kmh,
                   "--duration", DURATION, "--no-progress") for name, (veh, road, kmh) in
             runs.items()]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    shutil.copy(REPO / "config" / "vehicles" / "var2.yaml", d / "var2.yaml")
    return d


def write_spec(path: Path, drives: Path, events=("rough", "cobble"), variant2="var2.yaml"):
    ev = {"rough": {"name": "rough", "bag": str(drives / "ref_rough"), "repeats": 200,
                    "validation": {"var1": str(drives / "var1_rough")}},
          "cobble": {"name": "cobble", "bag": str(drives / "ref_cobble"), "repeats": 50},
          "bad": {"name": "bad", "bag": str(drives / "ref_bad"), "repeats": 10}}
    spec = {"campaign": {"reference": {"vehicle": "ref", "surrogate": "config/surrogate.yaml"},
                         "events": [ev[e] for e in events],
                         "variants": ["var1", str(drives / variant2)],
                         "metrics": {"k": 5, "skip": 0.3}}}
    path.write_text(json.dumps(spec))       # JSON is YAML
    return path


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def counts(out: Path) -> dict:
    return json.loads((out / "campaign.json").read_text())["counts"]


@pytest.fixture(scope="module")
def base(drives, tmp_path_factory):
    """The campaign in-process (--workers 0): the reference for every other run."""
    d = tmp_path_factory.mktemp("base")
    spec = write_spec(d / "spec.yaml", drives)
    r = roadcalc("campaign", spec, "-o", d / "out", "--workers", 0)
    assert r.returncode == 0, r.stderr
    return {"spec": spec, "out": d / "out", "cache": d / "out" / "cache", "stdout": r.stdout}


def test_results_against_references(base, drives):
    import rainflow

    out = base["out"]
    rows = read_csv(out / "results.csv")
    assert len(rows) == 2 * 3 * 24
    assert counts(out) == {"tasks": N_TASKS, "ran": N_TASKS, "cached": 0, "failed": 0,
                           "skipped": 0}
    # pseudo-damage of the kept var1 run on 'rough' recomputed with the rainflow library itself
    from roadcalc_ros.io.bags import read_drive
    sim_bags = [p for p in (base["cache"] / "simulate").iterdir() if p.is_dir()]
    assert len(sim_bags) == 1                 # only the validated run keeps its loads
    W = read_drive(sim_bags[0]).wrench_array()
    i0 = 300                                  # skip 0.3 s at 1 kHz
    got = {(r["wheel"], r["channel"]): (float(r["pseudo_damage"]), float(r["rms"]))
           for r in rows if r["event"] == "rough" and r["variant"] == "var1"}
    for j, w in enumerate(("fl", "fr", "rl", "rr")):
        for c, ch in enumerate(("Fx", "Fy", "Fz", "Mx", "My", "Mz")):
            x = W[j, i0:, c]
            d_ref = sum(n * rng ** 5 for rng, n in rainflow.count_cycles(x))
            assert got[(w, ch)][0] == pytest.approx(d_ref, rel=1e-9)
            assert got[(w, ch)][1] == pytest.approx(np.sqrt(np.mean(x ** 2)), rel=1e-12)
    # totals = sum of repeats x D
    rep = {"rough": 200, "cobble": 50}
    tot = {}
    for r in rows:
        key = (r["variant"], r["wheel"], r["channel"])
        tot[key] = tot.get(key, 0.0) + rep[r["event"]] * float(r["pseudo_damage"])
    summ = read_csv(out / "summary.csv")
    assert len(summ) == 3 * 24
    for s in summ:
        assert float(s["total_damage"]) == pytest.approx(
            tot[(s["variant"], s["wheel"], s["channel"])], rel=1e-12)
    # Theorem 2 per event: the reference car's AB run reproduces its measured damage; bounds =
    # k x the Theorem-2 RMS bounds (1e-3 forces, 1e-2 torques): D ~ amplitude^k
    t2 = json.loads((out / "campaign.json").read_text())["theorem2"]
    assert set(t2) == {"rough", "cobble"}
    for ev in t2.values():
        assert ev["forces"] < 5e-3 and ev["torques"] < 5e-2
    # validation: the virtual road predicts var1's vertical loads better than the reference's
    # loads reused (paper SS 3.3), on every wheel
    report = (out / "report.md").read_text()
    assert "### var1 on rough" in report and "damage_ratio.png" in report
    assert (out / "damage_ratio.png").stat().st_size > 10_000
    val = [p for p in (base["cache"] / "validate").glob("*.json")]
    m = json.loads(val[0].read_text())["metrics"]
    for j in range(4):
        assert m["rms_error_prediction"][j][2] < 0.5 * m["rms_error_baseline"][j][2]


def test_rerun_computes_only_what_changed(base, drives, tmp_path):
    out = tmp_path / "out"
    cache = tmp_path / "cache"
    shutil.copytree(base["cache"], cache)
    r = roadcalc("campaign", base["spec"], "-o", out, "--workers", 0, "--cache", cache)
    assert r.returncode == 0, r.stderr
    assert counts(out)["ran"] == 0 and counts(out)["cached"] == N_TASKS
    assert (out / "results.csv").read_bytes() == (base["out"] / "results.csv").read_bytes()
    # a changed variant: only its two system-AB runs (one per event) run again
    v2 = drives / "var2_changed.yaml"
    v2.write_text((drives / "var2.yaml").read_text().replace("36000.0", "30000.0"))
    spec = write_spec(tmp_path / "spec.yaml", drives, variant2="var2_changed.yaml")
    r = roadcalc("campaign", spec, "-o", out, "--workers", 0, "--cache", cache)
    assert r.returncode == 0, r.stderr
    c = counts(out)
    assert (c["ran"], c["cached"]) == (2, N_TASKS - 2)
    ran = [t["name"] for t in json.loads((out / "campaign.json").read_text())["tasks"] if t["ran"]]
    assert sorted(ran) == ["simulate/cobble/var2_changed", "simulate/rough/var2_changed"]
    new = {(r["event"], r["variant"], r["wheel"], r["channel"]): r["pseudo_damage"]
           for r in read_csv(out / "results.csv")}
    old = {(r["event"], r["variant"], r["wheel"], r["channel"]): r["pseudo_damage"]
           for r in read_csv(base["out"] / "results.csv")}
    for key, v in old.items():
        if key[1] != "var2":
            assert new[key] == v
    assert any(new[(e, "var2_changed", w, "Fz")] != old[(e, "var2", w, "Fz")]
               for e in ("rough", "cobble") for w in ("fl", "rl"))


def test_local_cluster_gives_identical_results(base, tmp_path):
    out = tmp_path / "out"
    r = roadcalc("campaign", base["spec"], "-o", out, "--workers", 2)
    assert r.returncode == 0, r.stderr
    assert "dashboard http://127.0.0.1:" in r.stderr and "/9 tasks" in r.stderr
    assert counts(out)["ran"] == N_TASKS
    assert (out / "results.csv").read_bytes() == (base["out"] / "results.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (base["out"] / "summary.csv").read_bytes()


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass


def test_external_scheduler_two_workers_one_killed(base, tmp_path):
    """`dask scheduler` + two `dask worker` processes on 127.0.0.1; one worker is SIGKILLed while
    it runs a task: the scheduler runs its tasks on the other, the results are complete and
    identical."""
    from distributed import Client

    dask = str(Path(sys.executable).parent / "dask")
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      env=ENV, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.is_file(), "scheduler did not start"
        address = json.loads(sched_file.read_text())["address"]
        workers = [subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--no-nanny",
                                     "--no-dashboard", "--host", "127.0.0.1"], env=ENV,
                                    cwd=tmp_path, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL) for _ in range(2)]
        procs += workers
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
            out = tmp_path / "out"
            camp = spawn("campaign", base["spec"], "-o", out, "--scheduler", address,
                         "--no-progress")
            procs.append(camp)
            victim = next(a for a, pid in client.run(os.getpid).items()
                          if pid == workers[0].pid)
            killed = False
            deadline = time.monotonic() + 240
            while not killed and camp.poll() is None and time.monotonic() < deadline:
                done = list((tmp_path / "out" / "cache").glob("*/*.json"))
                if done and client.processing().get(victim):
                    workers[0].send_signal(signal.SIGKILL)
                    killed = True
                time.sleep(0.1)
            assert killed, "the campaign ended before a worker could be killed mid-task"
            stdout, stderr = camp.communicate(timeout=300)
        assert camp.returncode == 0, stderr
        assert f"scheduler {address}: 2 worker(s)" in stderr
        c = counts(out)
        # a task of the killed worker may have written its record just before the kill: its
        # re-run then finds it in the cache
        assert c["ran"] + c["cached"] == N_TASKS and c["failed"] == 0
        assert (out / "results.csv").read_bytes() == (base["out"] / "results.csv").read_bytes()
    finally:
        _stop(procs)


def test_ctrl_c_keeps_finished_tasks_and_rerun_computes_the_rest(base, tmp_path):
    import psutil

    out = tmp_path / "out"
    camp = spawn("campaign", base["spec"], "-o", out, "--workers", 1, "--no-progress")
    try:
        deadline = time.monotonic() + 240
        while camp.poll() is None and time.monotonic() < deadline:
            if len(list((out / "cache").glob("*/*.json"))) >= 2:
                break
            time.sleep(0.1)
        assert camp.poll() is None, "the campaign ended before Ctrl-C"
        children = psutil.Process(camp.pid).children(recursive=True)
        assert children, "no worker processes"
        camp.send_signal(signal.SIGINT)
        _, stderr = camp.communicate(timeout=90)
    finally:
        _stop([camp])
    assert camp.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    gone, alive = psutil.wait_procs(children, timeout=30)
    assert not alive, f"worker processes left: {alive}"
    done = len(list((out / "cache").glob("*/*.json")))
    assert 2 <= done < N_TASKS
    r = roadcalc("campaign", base["spec"], "-o", out, "--workers", 0)
    assert r.returncode == 0, r.stderr
    c = counts(out)
    assert (c["ran"], c["cached"]) == (N_TASKS - done, done)
    assert (out / "results.csv").read_bytes() == (base["out"] / "results.csv").read_bytes()


def test_corrupt_event_bag_is_named_and_the_rest_written(base, drives, tmp_path):
    bad = drives / "ref_bad"
    if not bad.exists():
        shutil.copytree(drives / "ref_cobble", bad)
        mcap = next(bad.glob("*.mcap"))
        data = mcap.read_bytes()
        mcap.write_bytes(data[: len(data) // 2])
    cache = tmp_path / "cache"
    shutil.copytree(base["cache"], cache)
    spec = write_spec(tmp_path / "spec.yaml", drives, events=("rough", "bad"))
    out = tmp_path / "out"
    r = roadcalc("campaign", spec, "-o", out, "--workers", 0, "--cache", cache)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and "failed: invert/bad" in r.stderr
    report = (out / "report.md").read_text()
    assert "**event bad**" in report
    rows = read_csv(out / "results.csv")
    assert {r["event"] for r in rows} == {"rough"} and len(rows) == 3 * 24
    c = counts(out)
    assert (c["failed"], c["skipped"], c["cached"]) == (1, 3, 5)


@pytest.mark.parametrize("edit, needle", [
    (lambda s: s["campaign"].pop("events"), "campaign.events"),
    (lambda s: s["campaign"]["events"][0].update(repeats=-1), "campaign.events[0].repeats"),
    (lambda s: s["campaign"]["events"][0].update(bag="/nonexistent/bag"),
     "campaign.events[0].bag"),
    (lambda s: s["campaign"]["events"][0]["validation"].update(var7="x"),
     "campaign.events[0].validation.var7"),
    (lambda s: s["campaign"]["variants"].append("ref"), "campaign.variants[2]"),
    (lambda s: s["campaign"]["metrics"].update(kk=3), "campaign.metrics"),
])
def test_bad_spec_is_one_line_exit_2(base, tmp_path, edit, needle):
    spec = json.loads(base["spec"].read_text())
    edit(spec)
    p = tmp_path / "spec.yaml"
    p.write_text(json.dumps(spec))
    r = roadcalc("campaign", p, "-o", tmp_path / "out", "--workers", 0)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and str(p) in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_unreachable_scheduler_is_exit_2(base, tmp_path):
    r = roadcalc("campaign", base["spec"], "-o", tmp_path / "out", "--scheduler",
                 "tcp://127.0.0.1:9")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduler tcp://127.0.0.1:9: cannot connect" in lines[0]


def test_cache_writes_are_atomic_and_a_second_writer_keeps_the_first(tmp_path):
    from roadcalc_ros.campaign.cache import (bag_digest, publish_dir, read_record, scratch_path,
                                             write_json_atomic)

    rec = tmp_path / "invert" / "k.json"
    write_json_atomic(rec, {"a": 1.5})
    assert read_record(rec) == {"a": 1.5}
    assert [p.name for p in rec.parent.iterdir()] == ["k.json"]      # no temporary left
    rec.write_text('{"a": ')                  # a torn file (not by us) counts as missing
    assert read_record(rec) is None
    final = tmp_path / "invert" / "k"
    for content in ("first", "second"):
        part = scratch_path(final)
        part.mkdir()
        (part / "x.mcap").write_text(content)
        publish_dir(part, final)
        assert not part.exists()
    assert (final / "x.mcap").read_text() == "first"
    # the bag digest follows the content, not the path or the time stamps
    other = tmp_path / "copy"
    shutil.copytree(final, other)
    assert bag_digest(other, tmp_path / "c") == bag_digest(final, tmp_path / "c") == \
        bag_digest(final)
    (other / "x.mcap").write_text("changed")
    assert bag_digest(other, tmp_path / "c") != bag_digest(final)


def test_a_worker_with_other_code_refuses_the_task(tmp_path):
    from roadcalc_ros.campaign.tasks import CodeMismatch, invert_task

    with pytest.raises(CodeMismatch, match="install the same version on every worker"):
        invert_task({"code": "0" * 64, "cache": str(tmp_path), "bag": str(tmp_path)})
    assert not any(tmp_path.iterdir())
