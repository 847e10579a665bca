"""Where ``roadcalc invert`` of the 10 s reference drive spends its CPU (issue 12): the main
thread's ``time.thread_time`` per phase, and the kernel loader thread's (numba import, the
cached kernels), in one process with the installed package::

    .venv/bin/python benchmarks/profile_invert.py [--bag DIR] [--repeat N]

Each repeat is a fresh process (imports included); the figures printed are the best of N per
phase.  The phases wrap the functions ``io.offline.invert_bag`` calls (nothing else changes).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "ref_isoC_50kmh_10s"

_CHILD = r"""
import json, sys, time, threading
T = {}
t_start = time.thread_time()
def acc(name, dt, tname=None):
    key = name if tname is None else f"{tname}: {name}"
    T[key] = T.get(key, 0.0) + dt

t0 = time.thread_time()
import numpy
try:
    from roadcalc_ros.lazy_numpy import defer   # as roadcalc_ros.cli.main does
    defer()
except ImportError:                             # (an older tree)
    pass
from roadcalc_ros.cli import build_parser
import roadcalc_ros.io.offline as off
import roadcalc_ros.io.bags, roadcalc_ros.io.guidance, roadcalc_ros.io.truth
import roadcalc_ros.io.inputs, roadcalc_ros.core.method.twostep
acc("imports (roadcalc, numpy, rosbags, scipy parts)", time.thread_time() - t0)

from roadcalc_ros.core import kernels
_get = kernels.get
def get(name):
    main = threading.current_thread() is threading.main_thread()
    t = time.thread_time()
    try:                                        # the AOT extension (issue 12), if current
        from roadcalc_ros.core.kernels import _aot
        aot = _aot.extension(name) is not None
        if aot:
            acc("AOT extensions (hash, load)", time.thread_time() - t, "loader")
            t = time.thread_time()
    except ImportError:                         # (an older tree)
        aot = False
    if not main and not aot and "numba" not in sys.modules:
        import roadcalc_ros.core.kernels._jit as j   # numba, as a JIT kernel module imports it
        getattr(j, "_import_numba", lambda: None)()
        acc("import numba (kernels._jit)", time.thread_time() - t, "loader")
        t = time.thread_time()
    nested = T.get("_prep", 0.0)
    m = _get(name)
    dt = time.thread_time() - t - (T.get("_prep", 0.0) - nested)   # without the target's
    if dt > 1e-4:
        acc(f"kernels {name}", dt, "main" if main else "loader")
    return m
kernels.get = get
if hasattr(kernels, "_prepare_target"):        # numba's CPU target (kernels.on_demand)
    _prep = kernels._prepare_target
    def prep():
        main = threading.current_thread() is threading.main_thread()
        t = time.thread_time()
        _prep()
        dt = time.thread_time() - t
        T["_prep"] = T.get("_prep", 0.0) + dt
        if dt > 1e-4:
            acc("numba target (registries, scipy.linalg)", dt, "main" if main else "loader")
    kernels._prepare_target = prep

def wrap(mod, name, label):
    f = getattr(mod, name)
    def w(*a, **k):
        t = time.thread_time()
        try:
            return f(*a, **k)
        finally:
            acc(label, time.thread_time() - t)
    setattr(mod, name, w)

import roadcalc_ros.io.bags as B, roadcalc_ros.io.guidance as G, roadcalc_ros.io.truth as TR
import roadcalc_ros.core.method.twostep as TS, roadcalc_ros.io.meta as ME
import roadcalc_ros.io.sensors as S
import roadcalc_ros.core.method.estimate as E
wrap(B, "read_drive", "read the drive (wrenches)")
wrap(G, "read_sensors", "read + check the sensors")
wrap(E, "guidance_from_sensors", "estimator (guidance, start state)")
wrap(TR, "read_truth", "read the truth")
wrap(G, "run_step1", "step 1")
wrap(TS, "two_step", "step 2 (two_step)")
wrap(TR, "write_truth", "write: truth")
wrap(G, "write_guide", "write: guide")
for n in ("write_wrenches", "write_states", "write_profiles"):
    wrap(B.BagWriter, n, "write: " + n)
wrap(B.BagWriter, "close", "write: close (metadata, index)")
wrap(G, "prepare_guidance", "prepare_guidance (sensors + estimator)")
wrap(off, "invert_bag", "invert_bag (total)")
args = build_parser("invert").parse_args(sys.argv[1:])
t = time.thread_time()
args.func(args)                                 # (cli.invert.run: its own start-up trims)
acc("command (total)", time.thread_time() - t)
T["main thread total"] = time.thread_time() - t_start
import resource
r = resource.getrusage(resource.RUSAGE_SELF)
T["process CPU (user+sys)"] = r.ru_utime + r.ru_stime
print("PHASES" + json.dumps(T))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", default=str(BAG))
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    best = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.repeat):
            p = subprocess.run([sys.executable, "-c", _CHILD, "invert", a.bag, "-o",
                                f"{tmp}/o{k}"], env=env, capture_output=True, text=True,
                               cwd=tmp, check=True)
            line = [x for x in p.stdout.splitlines() if x.startswith("PHASES")][0]
            for key, v in json.loads(line[6:]).items():
                if key.startswith("_"):
                    continue
                best[key] = min(v, best.get(key, v))
    print(f"roadcalc invert {a.bag}: CPU per phase [ms], best of {a.repeat} fresh processes "
          f"(load {os.getloadavg()[0]:.1f})")
    for key, v in best.items():
        print(f"  {key:<55s} {1e3 * v:8.1f}")


if __name__ == "__main__":
    main()
