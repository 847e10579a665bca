"""The AOT kernels (issue 12, ``core/kernels/_aot.py``) against numba's JIT, side by side in one
run: the load of the kernel modules in a fresh process (CPU), a wrapper's per-call cost (the
argument checks) against the extension's own function and the JIT dispatcher, step 1's RTF and
the surrogate inversion with either kernels, ``roadcalc invert`` and the node ready times with
``ROADCALC_AOT=1`` / ``0``, and the extensions' sizes.

Usage: .venv/bin/python benchmarks/bench_aot.py [--span S] [--repeat N] [--skip-cli]
(the installed package's extensions: ``./setup.sh`` builds them).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_speed as B  # noqa: E402
from roadcalc_ros.core import kernels  # noqa: E402
from roadcalc_ros.core.kernels import _aot  # noqa: E402


def row(what, jit, aot, unit=""):
    print(f"  {what}: JIT {jit:.4g}{unit}, AOT {aot:.4g}{unit}", flush=True)


def load_cpu(aot: str, repeat: int) -> float:
    """CPU [s] of loading the kernel modules (get, warm) in a fresh process, minus numpy's
    import, best of ``repeat``."""
    code = ("import time, numpy; t = time.process_time(); from roadcalc_ros.core import kernels;"
            f"kernels.load({_aot.AOT_MODULES!r}); print(time.process_time() - t)")
    env = dict(B._env("compiled"), ROADCALC_AOT=aot)
    out = []
    for _ in range(repeat):
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           cwd="/", check=True)
        out.append(float(p.stdout.split()[-1]))
    return min(out)


def per_call():
    """µs per call of times_const on (2, 3) rows (3 array arguments) and of step1_advance with
    no step to take (22 arguments): the wrapper, the extension's function, the JIT."""
    km, jit = kernels.get("estimate"), _aot.jit_twin("estimate")
    x, M, out = np.ones((2, 3)), np.eye(3), np.empty((2, 3))
    n = 20000
    res = {}
    for label, f in (("wrapper", km.times_const), ("extension", km._AOT_EXT.times_const__0),
                     ("JIT", jit.times_const)):
        f(x, M, out)
        res[label] = min(timeit.repeat(lambda: f(x, M, out), number=n, repeat=5)) / n * 1e6
    print("  times_const (3 arrays), µs per call: " +
          ", ".join(f"{k} {v:.2f}" for k, v in res.items()), flush=True)
    sa, sj = kernels.get("system_a"), _aot.jit_twin("system_a")
    sc, r0, wp = np.ones(10), np.zeros((4, 3)), np.ones((4, 25))
    W, v6, v4 = np.zeros((8, 4, 6)), np.ones(6), np.ones(4)
    X, XD = np.empty((6, 69)), np.empty((6, 69))
    args = (W, np.zeros(69), 0, 0, 8, 0, 1e-3, sc, r0, wp, True, v6, v6, np.zeros((17, 12)),
            False, False, v4, v4, v4, np.zeros((17, 8)), X, XD)
    res = {}
    for label, f in (("wrapper", sa.step1_advance),
                     ("extension", sa._AOT_EXT.step1_advance__0), ("JIT", sj.step1_advance)):
        f(*args)
        res[label] = min(timeit.repeat(lambda: f(*args), number=n, repeat=5)) / n * 1e6
    print("  step1_advance (22 arguments, 0 steps), µs per call: " +
          ", ".join(f"{k} {v:.2f}" for k, v in res.items()), flush=True)


def kernel_speed(span, repeat):
    """Step 1's RTF and the surrogate inversion (ms) with the JIT and the AOT kernels."""
    from roadcalc_ros.core.method.twostep import WHEELS, make_inverter, make_step1_stream, two_step
    from roadcalc_ros.io.inputs import load_two_step_config
    t, w, ref = B.load_drive(span)
    cfg = load_two_step_config("ref")
    ref = ref.window(float(t[0]), 1e-3, t.size)
    r = two_step(cfg, t, w, reference=ref)

    def step1():
        s = make_step1_stream(cfg, float(t[0]), 1e-3, w[:, 0], ref)
        return s.push(w), s.finish()

    def inv():
        for j, wh in enumerate(WHEELS):
            iv = make_inverter(cfg, wh, 1e-3)
            iv.push(r.pos[j], r.vel[j], r.acc[j], w[j])
            iv.finish()
    res = {}
    for variant in ("jit", "aot", "jit", "aot"):          # interleaved: the load is shared
        mods = {n: (_aot.jit_twin(n) if variant == "jit" else kernels.get(n))
                for n in _aot.AOT_MODULES}
        saved = dict(kernels._loaded)
        kernels._loaded.update(mods)
        try:
            for name, fn in (("step1", step1), ("inv", inv)):
                best, _ = B.timed(fn, "compiled", repeat)
                key = (name, variant)
                res[key] = min(res.get(key, best), best)
        finally:
            kernels._loaded.clear()
            kernels._loaded.update(saved)
    row(f"step 1 alone ({span:g} s), RTF", res["step1", "jit"] / span, res["step1", "aot"] / span)
    row(f"surrogate inversion, 4 wheels × {span:g} s", 1e3 * res["inv", "jit"],
        1e3 * res["inv", "aot"], " ms")


def cli(repeat):
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    bag = str(B.BAG)
    best = {}
    with __import__("tempfile").TemporaryDirectory() as tmp:
        for i in range(repeat):
            for aot in ("0", "1"):
                env = dict(B._env("compiled"), ROADCALC_AOT=aot)
                cmd = [str(Path(sys.prefix) / "bin" / "roadcalc"), "invert", bag, "-o",
                       f"{tmp}/o{aot}", "--overwrite"]
                wall, cpu = B._timed_run(cmd, env, tmp)
                w0, c0 = best.get(aot, (wall, cpu))
                best[aot] = (min(w0, wall), min(c0, cpu))
    row(f"roadcalc invert, 10 s drive, wall, best of {repeat}", best["0"][0], best["1"][0], " s")
    row(f"roadcalc invert, 10 s drive, CPU (user+sys), best of {repeat}", best["0"][1],
        best["1"][1], " s")
    for exe, args in (("vehicle_node", ("-p", "target_speed:=13.889")),
                      ("inversion_node", ("-p", "wheel:=fl"))):
        got = {}
        for aot in ("0", "1"):
            os.environ["ROADCALC_AOT"] = aot
            got[aot] = B.node_ready(exe, "compiled", *args)
        os.environ.pop("ROADCALC_AOT", None)
        what = f"{exe} {' '.join(args[1::2])} ready after process start"
        row(what, got["0"][0], got["1"][0], " s")
        if got["0"][1] and got["1"][1]:
            row(f"{exe} kernels loaded after process start", got["0"][1], got["1"][1], " s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--span", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-cli", action="store_true")
    a = ap.parse_args()
    print(f"bench_aot: load {os.getloadavg()[0]:.1f}")
    missing = [n for n in _aot.AOT_MODULES if _aot.find(n) is None]
    if missing:
        sys.exit(f"bench_aot: no current AOT extension of {', '.join(missing)} (./setup.sh)")
    sizes = {n: os.path.getsize(_aot.find(n)) / 1e6 for n in _aot.AOT_MODULES}
    print("  extension sizes, MB: " + ", ".join(f"{k} {v:.2f}" for k, v in sizes.items()) +
          f" (total {sum(sizes.values()):.1f})")
    row(f"load of {len(_aot.AOT_MODULES)} kernel modules (get + warm), fresh process, CPU, "
        f"best of {a.repeat}", load_cpu("0", a.repeat), load_cpu("1", a.repeat), " s")
    per_call()
    kernel_speed(a.span, a.repeat)
    if not a.skip_cli:
        cli(a.repeat)


if __name__ == "__main__":
    main()
