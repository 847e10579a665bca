"""``roadcalc study``'s stages in both processes (issue 12): where the wall time of ``--jobs 2``
goes, per stage wall [start, end] and CPU seconds of this process and of the forked ones.

    .venv/bin/python benchmarks/bench_study_stages.py [--jobs 2] [--python OTHER/.venv/bin/python]
        [--rounds N] [-- extra roadcalc study options]

With ``--python`` the rounds alternate between this interpreter and the other one (e.g.
main's venv: before / after on the same loaded machine); each round prints the stages and one
summary line: wall, CPU of the main process (the critical path with --jobs 2) and of the
children, the 1-minute load.  The stages are read by wrapping functions of the installed
package (it changes nothing they compute); functions an older version lacks are left out.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

#: run inside the measured interpreter: wraps the stages, runs the CLI, prints the timeline
_PROBE = r'''
import functools, os, resource, sys, time
T0 = time.perf_counter()
lines = []
def wrap(obj, name, label):
    f = getattr(obj, name, None)
    if f is None:
        return
    @functools.wraps(f)
    def g(*a, **k):
        w, c = time.perf_counter() - T0, time.process_time()
        try:
            return f(*a, **k)
        finally:
            print(f"@ {os.getpid()} {label} {w:.3f} {time.perf_counter() - T0:.3f} "
                  f"{time.process_time() - c:.3f}", file=sys.stderr, flush=True)
    setattr(obj, name, g)
import roadcalc_ros.cli as cli
from roadcalc_ros.cli import study, background
from roadcalc_ros.core.study import invariance as inv, figures as F
from roadcalc_ros.core.method import rates, coupled
wrap(study, "drive_from_bag", "read bag")
wrap(study, "sensor_step1", "step 1 (sensors)")
wrap(background.Background, "result", "wait for child")
wrap(inv, "two_step", "step 1+2 (linear)")
wrap(coupled, "simulate_coupled", "system AB run")
wrap(coupled, "variant_initial_state", "variant start state")
wrap(inv, "align_to_reference", "align variant")
wrap(inv, "compare_channels", "metrics (compare_channels)")
wrap(study, "write_study", "write files")
wrap(rates, "ab_min_rate", "RK4 limit (child)")
wrap(F, "profile_figures", "figures 3a/4 (child)")
wrap(F, "force_figure", "loads figure (child)")
if not hasattr(F, "force_figure"):
    wrap(F, "force_figures", "loads figures (child)")
rc = cli.main(sys.argv[1:])
ch = resource.getrusage(resource.RUSAGE_CHILDREN)
print(f"= {time.perf_counter() - T0:.3f} {time.process_time():.3f} {ch.ru_utime + ch.ru_stime:.3f}",
      file=sys.stderr, flush=True)
sys.exit(rc)
'''


def one(python, jobs, extra, bags):
    out = tempfile.mkdtemp(prefix="bench_study_")
    load = os.getloadavg()[0]
    cmd = [python, "-c", _PROBE, "study", "-o", f"{out}/s", "--bags", bags, *extra]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    if p.returncode != 0:
        sys.exit(f"{python}: roadcalc study failed:\n{p.stderr[-2000:]}")
    stages, total = {}, None
    main_pid = None
    for ln in p.stderr.splitlines():
        if ln.startswith("@ "):
            _, pid, rest = ln.split(" ", 2)
            label, w0, w1, cpu = rest.rsplit(" ", 3)
            if label.startswith("wait"):        # each wait on its own row
                label += f" #{sum(1 for k in stages if k[1].startswith(label)) + 1}"
            s = stages.setdefault((pid, label), [float(w0), float(w1), 0.0, 0])
            s[0], s[1] = min(s[0], float(w0)), max(s[1], float(w1))
            s[2] += float(cpu)
            s[3] += 1
            if label == "read bag":
                main_pid = pid
        elif ln.startswith("= "):
            total = [float(x) for x in ln[2:].split()]
    print(f"\n{python}  (load {load:.2f} at start)")
    print(f"  {'process':8s} {'stage':28s} {'calls':>5s} {'wall from':>9s} {'to':>7s} {'CPU s':>6s}")
    for (pid, label), (w0, w1, cpu, n) in sorted(stages.items(), key=lambda kv: kv[1][0]):
        who = "main" if pid == main_pid else f"child {pid}"
        print(f"  {who:8s} {label:28s} {n:5d} {w0:9.2f} {w1:7.2f} {cpu:6.2f}")
    print(f"  total: wall {total[0]:.2f} s, CPU main {total[1]:.2f} s, children {total[2]:.2f} s "
          f"(since the interpreter started, imports included)")
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--python", default=None, help="another interpreter to alternate with")
    ap.add_argument("--jobs", type=int, default=2, help="--jobs of the study (0: its default)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--bags", default=os.path.join(os.path.dirname(__file__), "..", "bags"))
    ap.add_argument("extra", nargs="*", help="more roadcalc study options (after --)")
    a = ap.parse_args()
    pythons = [sys.executable] + ([a.python] if a.python else [])
    res = {p: [] for p in pythons}
    for _ in range(a.rounds):
        for p in pythons[::-1]:
            res[p].append(one(p, a.jobs, a.extra, os.path.abspath(a.bags)))
    print("\nsummary (wall / CPU main / CPU children, s):")
    for p, rows in res.items():
        print(f"  {p}: " + "; ".join(f"{w:.2f} / {c:.2f} / {k:.2f}" for w, c, k in rows))


if __name__ == "__main__":
    main()
