"""Issue 12's table: every hot path on the numpy reference path (before) and compiled (after),
side by side in one run, plus a roofline estimate of the compiled kernels.

Rows: step 1 alone, system AB (diagonal, nonlinear and contact surrogate), the virtual
measurement (default chain: 4 substeps, 150 Hz FIR), the surrogate inversion (4 wheels),
``solve_dae`` on the Test Set car axis (Python loop and rhs vs compiled loop and numba rhs),
``roadcalc study`` and ``roadcalc invert`` of the 10 s reference drive (wall incl. process
start), ``roadcalc run`` burst (one process), node ready times.  "before" runs with ``ROADCALC_KERNELS=numpy``, "after" with the compiled kernels (cache
warm: ./setup.sh warms it).  On a shared machine compare the two columns of one row.

Roofline: flops per sample counted from the kernels' source (arithmetic operators, each libm
call counted as 20 flops, loops with constant trip counts unrolled), bytes per sample from the
arrays each step reads and writes, against this machine's measured scalar peak (a kernel of 8
independent multiply-add chains, no fastmath, as the kernels are compiled).

Usage: .venv/bin/python benchmarks/bench_speed.py [--span S] [--skip-cli] [--invert-repeat N]
       .venv/bin/python benchmarks/bench_speed.py --invert-only   (the invert rows and the import
       floor: ``python -c 'import numpy, numba, rosbags.rosbag2, rosbags.typesys, yaml'``)
       .venv/bin/python benchmarks/bench_speed.py --study-only [--study-repeat N]   (the study rows)
"""
from __future__ import annotations

import argparse
import ast
import inspect
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from roadcalc_ros.core import kernels  # noqa: E402

BAG = ROOT / "bags" / "ref_isoC_50kmh_10s"
ROWS = []


def row(what, before, after, aim, unit=""):
    ROWS.append((what, before, after, aim, unit))
    b = "—" if before is None else f"{before:.4g}"
    print(f"  {what}: before {b}{unit}, after {after:.4g}{unit} (aim {aim})", flush=True)


def timed(fn, mode, repeat=1):
    old = kernels.use(mode)
    try:
        best = None
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = fn()
            dt = time.perf_counter() - t0
            best = dt if best is None else min(best, dt)
        return best, out
    finally:
        kernels.use(old)


def load_drive(span):
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.inputs import load_reference
    d = read_drive(BAG)
    ref = load_reference(BAG)
    n = int(round(span * 1000)) + 1
    from roadcalc_ros.core.method.twostep import WHEELS
    w = np.stack([d.wrench[wh][:n] for wh in WHEELS])
    return d.t[:n], np.ascontiguousarray(w), ref


def bench_core(span):
    from roadcalc_ros.core.method.coupled import simulate_coupled, surrogate_start
    from roadcalc_ros.core.method.twostep import (WHEELS, make_guide, make_inverter, make_model,
                                           make_step1_stream, two_step)
    from roadcalc_ros.io.inputs import load_two_step_config
    t, w, ref = load_drive(span)
    cfg = load_two_step_config("ref")
    ref = ref.window(float(t[0]), 1e-3, t.size)

    def step1():
        s = make_step1_stream(cfg, float(t[0]), 1e-3, w[:, 0], ref)
        return s.push(w), s.finish()
    kernels.load()
    tb, _ = timed(step1, "numpy")
    ta, _ = timed(step1, "compiled", 3)
    row(f"step 1 alone ({span:g} s of the reference drive), RTF", tb / span, ta / span, "≤ 0.01")
    r = two_step(cfg, t, w, reference=ref)
    m = make_model(cfg, ref)
    qb0, vb0 = surrogate_start(cfg.surrogate_model, r.pos[:, 0], r.vel[:, 0], r.acc[:, 0],
                               wrench0=w[:, 0])
    ab = lambda: simulate_coupled(m, cfg.surrogate_model, t, r.u, r.x0, qb0, vb0)  # noqa: E731
    tb, _ = timed(ab, "numpy")
    ta, _ = timed(ab, "compiled", 3)
    row("system AB, diagonal surrogate, RTF", tb / span, ta / span, "(study ≤ 8 s)")

    # the study's nonlinear and contact surrogates (their numpy stage function is the reference)
    from roadcalc_ros.core.models.surrogates import from_config
    from roadcalc_ros.io.config import config_dir, load_surrogate
    for label, name in (("nonlinear", "surrogate_nl.yaml"), ("contact", "surrogate_contact.yaml")):
        c = dict(load_surrogate(config_dir() / name))
        c.pop("_source", None)
        sur = from_config(c)
        iv = sur.invert(t, r.pos, r.vel, r.acc, w, substeps=cfg.substeps, stencil=cfg.stencil)
        ab = lambda: simulate_coupled(m, sur, t, iv.u, r.x0, iv.q_b[:, 0], iv.v_b[:, 0])  # noqa: E731
        tb, a = timed(ab, "numpy")
        ta, b = timed(ab, "compiled", 3)
        # bit-identical where numpy's float64 elementary functions are libm's (test_kernels;
        # on an AVX-512 CPU numpy's own SIMD routines differ in the last bit: README "Speed"),
        # always within the 1e-12 relative
        rel = float(np.max(np.abs(a.wrench - b.wrench)) / np.max(np.abs(a.wrench)))
        assert rel <= 1e-12, f"system AB {label}: compiled vs numpy {rel:.3g} relative"
        print(f"  (system AB, {label}: compiled vs numpy path "
              f"{'bit-identical' if rel == 0 else f'{rel:.2g} relative'})")
        row(f"system AB, {label} surrogate, RTF", tb / span, ta / span, "(study ≤ 8 s)")

    def inv():
        for j, wh in enumerate(WHEELS):
            iv = make_inverter(cfg, wh, 1e-3)
            iv.push(r.pos[j], r.vel[j], r.acc[j], w[j])
            iv.finish()
    tb, _ = timed(inv, "numpy", 2)
    ta, _ = timed(inv, "compiled", 3)
    row(f"surrogate inversion, 4 wheels × {span:g} s, ms", 1e3 * tb, 1e3 * ta,
        f"≤ {5 * span / 10:g} ms (5 ms per 10 s)", " ms")


def bench_measure(duration):
    from roadcalc_ros.core.virtual import measure
    from roadcalc_ros.core.models.road import parse_road_spec
    from roadcalc_ros.io.config import load_config_file, load_vehicle
    vp, tp = load_vehicle("ref"), load_config_file("tire.yaml")
    road = parse_road_spec("iso8608:C", seed=1)
    f = lambda: measure.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=duration,  # noqa: E731
                                            substeps=4, antialias=150.0, settle=0.1)
    tb, _ = timed(f, "numpy")
    ta, _ = timed(f, "compiled", 2)
    row(f"virtual measurement, 4 substeps + FIR ({duration:g} s), RTF", tb / duration,
        ta / duration, "≤ 0.2")


def bench_dae():
    """solve_dae on the Test Set car axis, rtol = atol = 1e-8 (Hairer's RADAU5: 416 steps here
    with this Python rhs, 418 in the issue's run; 1.1 ms with a Fortran rhs, issue 12), best of
    5 after a warm-up call: the Python loop (before) vs the compiled loop (after), with the
    numpy rhs (``loop="compiled"``: the rhs called from Python) and with a numba rhs
    (test/data/testset_problems.py); the Python rhs also at THET = 0.03 (RADAU5's WORK(3),
    fewer Jacobians).  Statistics next to RADAU5's: benchmarks/bench_dae.py --caraxis-only."""
    import importlib.util
    from roadcalc_ros.core.numerics.dae import solve_dae
    spec = importlib.util.spec_from_file_location("testset_problems",
                                                  ROOT / "test" / "data" / "testset_problems.py")
    tp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tp)
    pr = tp.caraxis()
    fc = tp.caraxis_compiled()

    def run(f, **kw):
        return solve_dae(f, pr["t_span"], pr["y0"], mass=pr["mass"], index=pr["var_index"],
                         rtol=1e-8, atol=1e-8, **kw)
    t0 = time.perf_counter()
    run(fc)                                                   # compiles the loop for fc
    run(pr["fun"], loop="compiled")                           # loads the cached loop
    print(f"  (solve_dae: compiling the loop for a new rhs {time.perf_counter() - t0:.1f} s)")
    fortran = 1.1e-3
    for thet in (0.001, 0.03):
        tb, rb = timed(lambda: run(pr["fun"], thet=thet, loop="python"), "numpy", 3)
        ta, ra = timed(lambda: run(pr["fun"], thet=thet, loop="compiled"), "compiled", 5)
        row(f"solve_dae, car axis, 1e-8, Python rhs, THET {thet:g} ({ra.nsteps} steps, "
            f"{ra.nfev} rhs calls), ms (× Fortran RADAU5 1.1 ms: {tb / fortran:.0f} / "
            f"{ta / fortran:.0f})", 1e3 * tb, 1e3 * ta, "≤ 50× Fortran (55 ms)", " ms")
    # a Python rhs written on floats (test/data/testset_problems.caraxis_floats: math, tolist,
    # one np.array): how a user writes a small rhs for speed; the Test Set transcription above
    # builds its result from numpy scalars (its calls alone cost ~47x Fortran's whole solve)
    ff = tp.caraxis_floats()
    run(ff, loop="compiled")
    tb, rb = timed(lambda: run(ff, loop="python"), "numpy", 3)
    ta, ra = timed(lambda: run(ff, loop="compiled"), "compiled", 5)
    row(f"solve_dae, car axis, 1e-8, Python rhs on floats, THET 0.001 ({ra.nsteps} steps, "
        f"{ra.nfev} rhs calls), ms (× Fortran RADAU5 1.1 ms: {tb / fortran:.0f} / "
        f"{ta / fortran:.0f})", 1e3 * tb, 1e3 * ta, "≤ 50× Fortran (55 ms)", " ms")
    # a Python rhs written on rows (test/data/testset_problems.caraxis_vectorized): the same
    # arithmetic as the numba one, the difference Jacobian's 10 points in one call
    fv = tp.caraxis_vectorized()
    tb, rb = timed(lambda: run(fv, loop="python", vectorized=True), "numpy", 3)
    ta, ra = timed(lambda: run(fv, loop="compiled", vectorized=True), "compiled", 5)
    row(f"solve_dae, car axis, 1e-8, Python rhs on rows, vectorized=True ({ra.nsteps} steps, "
        f"{ra.njev} block calls for {10 * ra.njev} Jacobian points), ms (× Fortran RADAU5 "
        f"1.1 ms: {tb / fortran:.0f} / {ta / fortran:.0f})", 1e3 * tb, 1e3 * ta,
        "≤ 50× Fortran (55 ms)", " ms")
    tb, rb = timed(lambda: run(pr["fun"]), "numpy", 3)
    ta, ra = timed(lambda: run(fc), "compiled", 5)
    row(f"solve_dae, car axis, 1e-8, compiled rhs ({ra.nsteps} steps), ms "
        f"(× Fortran RADAU5 1.1 ms: {tb / fortran:.0f} / {ta / fortran:.1f})", 1e3 * tb,
        1e3 * ta, "≤ 10× Fortran (11 ms)", " ms")


def bench_study(duration, repeat=3):
    """``roadcalc study`` on the shipped bags: the numpy reference path once (before), the
    compiled path best of ``repeat`` (after), with ``--jobs 1`` and ``--jobs 2`` (the RK4
    limits and the figures in a second process, the default unless loaded); CPU user+sys of the
    best run (both processes) besides the wall time."""
    exe = Path(sys.prefix) / "bin" / "roadcalc"
    with tempfile.TemporaryDirectory() as tmp:
        def run(mode, jobs, i):
            return _timed_run([str(exe), "study", "-o", f"{tmp}/st_{mode}_{jobs}_{i}", "--bags",
                               str(ROOT / "bags"), "--duration", f"{duration:g}", "--jobs",
                               str(jobs)], _env(mode), tmp)
        before = run("numpy", 2, 0)
        for jobs in (1, 2):
            runs = [run("compiled", jobs, i) for i in range(repeat)]
            wall, cpu = min(runs)
            row(f"roadcalc study ({duration:g} s drives, --jobs {jobs}), wall incl. process "
                f"start, best of {repeat} (CPU {cpu:.1f} s; load {os.getloadavg()[0]:.1f})",
                before[0] if jobs == 2 else None, wall, "≤ 8 s", " s")


def _env(mode):
    e = dict(os.environ, ROADCALC_KERNELS=mode, OPENBLAS_NUM_THREADS="1")
    e["AMENT_PREFIX_PATH"] = e.get("AMENT_PREFIX_PATH") or sys.prefix
    e.pop("PYTHONPATH", None)
    return e


def _child_cpu() -> float:
    import resource
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed_run(cmd, env, cwd):
    """(wall, CPU user+sys) of a subprocess [s]: on a shared machine the CPU time is the
    figure that the load does not inflate much."""
    t0, c0 = time.perf_counter(), _child_cpu()
    subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=cwd)
    return time.perf_counter() - t0, _child_cpu() - c0


#: what ``roadcalc invert`` cannot do without: the interpreter, numpy, numba (the kernels),
#: rosbags' reader/writer (ruamel.yaml inside) and PyYAML (the configuration)
INVERT_FLOOR = "import numpy, numba, rosbags.rosbag2, rosbags.typesys, yaml"


def bench_invert(repeat=3):
    """``roadcalc invert`` of the 10 s reference drive, wall and CPU incl. process start, best
    of ``repeat`` (numpy vs compiled), and the import floor (best of ``repeat``)."""
    exe = Path(sys.prefix) / "bin" / "roadcalc"
    with tempfile.TemporaryDirectory() as tmp:
        res = {}
        for mode in ("numpy", "compiled"):
            runs = [_timed_run([str(exe), "invert", str(BAG), "-o", f"{tmp}/inv_{mode}_{k}"],
                               _env(mode), tmp) for k in range(repeat)]
            res[mode] = (min(w for w, _ in runs), min(c for _, c in runs))
        row(f"roadcalc invert, 10 s drive, wall incl. process start, best of {repeat}, s",
            res["numpy"][0], res["compiled"][0], "≤ 1.0 s", " s")
        row(f"roadcalc invert, 10 s drive, CPU (user+sys) incl. process start, best of "
            f"{repeat}, s", res["numpy"][1], res["compiled"][1], "≤ 1.0 s", " s")
        py = str(Path(sys.prefix) / "bin" / "python")
        floor = {}
        for what, code in (("python -c pass", "pass"), (INVERT_FLOOR, INVERT_FLOOR)):
            runs = [_timed_run([py, "-c", code], _env("compiled"), tmp) for _ in range(repeat)]
            floor[what] = (min(w for w, _ in runs), min(c for _, c in runs))
        row(f"import floor of invert (python -c '{INVERT_FLOOR}'), wall, best of {repeat}, s "
            f"(before: python -c pass)", floor["python -c pass"][0], floor[INVERT_FLOOR][0],
            "—", " s")
        row(f"import floor of invert, CPU (user+sys), best of {repeat}, s (before: python -c "
            f"pass)", floor["python -c pass"][1], floor[INVERT_FLOOR][1], "—", " s")


def bench_cli(invert_repeat=3):
    exe = Path(sys.prefix) / "bin" / "roadcalc"
    bench_invert(invert_repeat)
    with tempfile.TemporaryDirectory() as tmp:
        for window in (50, 1000):
            res = {}
            for mode in ("numpy", "compiled", "stexec"):
                # numpy / compiled: the default executor (rclpy's EventsExecutor since issue
                # 12); stexec: compiled with ROADCALC_EXECUTOR=default (SingleThreadedExecutor)
                env = _env("compiled" if mode == "stexec" else mode)
                if mode == "stexec":
                    env["ROADCALC_EXECUTOR"] = "default"
                wall, cpu = _timed_run([str(exe), "run", str(BAG), "-o",
                                        f"{tmp}/run_{mode}_{window}", "--window", str(window),
                                        "--rate", "0", "--no-check"], env, tmp)
                res[mode] = (10.0 / wall, 10.0 / cpu)
            row(f"roadcalc run, burst, one process, window {window}, × real time "
                f"(wall incl. start-up)", res["numpy"][0], res["compiled"][0], "≥ 20×", "×")
            row(f"roadcalc run, burst, one process, window {window}, × real time "
                f"(per CPU second incl. start-up)", res["numpy"][1], res["compiled"][1], "≥ 20×",
                "×")
            # before = ROADCALC_EXECUTOR=default (SingleThreadedExecutor), after = the default
            row(f"roadcalc run, burst, window {window}, compiled: SingleThreadedExecutor vs "
                f"EventsExecutor (default), × real time (wall)", res["stexec"][0],
                res["compiled"][0], "≥ 20×", "×")
            row(f"roadcalc run, burst, window {window}, compiled: SingleThreadedExecutor vs "
                f"EventsExecutor (default), × real time per CPU second", res["stexec"][1],
                res["compiled"][1], "≥ 20×", "×")


def node_ready(exe, mode, *args):
    """Seconds from process start to the node's "ready" log line."""
    from ament_index_python.packages import get_package_prefix
    path = Path(get_package_prefix("roadcalc_ros")) / "lib" / "roadcalc_ros" / exe
    with tempfile.TemporaryDirectory() as tmp:
        env = _env(mode)
        env["ROS_LOG_DIR"] = tmp
        env["ROS_DOMAIN_ID"] = "199"
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        t0 = time.perf_counter()
        p = subprocess.Popen([str(path), "--ros-args", *args], env=env, stderr=subprocess.PIPE,
                             stdout=subprocess.DEVNULL, text=True, cwd=BAG.parent)
        ready = loaded = None
        try:
            for line in p.stderr:
                if ready is None and "ready (kernels" in line:
                    ready = time.perf_counter() - t0
                if "kernels loaded" in line:
                    loaded = time.perf_counter() - t0
                if ready is not None and (loaded is not None or mode == "numpy"
                                          or exe != "vehicle_node"):
                    break
        finally:
            p.terminate()
            p.wait(10)
        return ready, loaded


def bench_nodes():
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    for exe, args in (("vehicle_node", ("-p", "target_speed:=13.889")),
                      ("vehicle_node", ("-p", f"reference_bag:={BAG.name}")),
                      ("inversion_node", ("-p", "wheel:=fl"))):
        rb, _ = node_ready(exe, "numpy", *args)
        ra, la = node_ready(exe, "compiled", *args)
        what = f"{exe} {' '.join(args[1::2])}"
        row(f"{what} ready after process start, s" + (f" (kernels loaded at {la:.2f} s)" if la else ""),
            rb, ra, "≤ 1.5 s", " s")


# ---------------------------------------------------------------- live latency
def _bench_env():
    os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_roslog_"))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


def live_in_process(window, span, guide, executor):
    """Per-sample latencies at rate 1, one process, worst wheel: {own, ready, steady_own,
    steady_ready: (p50, p99, max) [ms]} (bench_suite: what the keys mean)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_suite import stats_latency, suite_in_process, worst
    with tempfile.TemporaryDirectory() as tmp:
        _, stats, _ = suite_in_process(BAG, Path(tmp) / "o", window, 1.0, 10.0 - span,
                                       guide=guide, executor=executor)
    return worst([stats_latency(s) for s in stats])


def live_processes(window, span, guide, executor):
    """The same across seven processes (replay, vehicle, 4 inversions, recorder), parsed from
    the inversion nodes' end-of-drive log lines."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_suite import suite_processes
    with tempfile.TemporaryDirectory() as tmp:
        return suite_processes(BAG, Path(tmp) / "o", window, 10.0 - span, guide=guide,
                               executor=executor, rate=1.0, stats=True)[1]


def bench_live(span, windows, guides=("truth", "ins")):
    """before = rclpy's SingleThreadedExecutor (ROADCALC_EXECUTOR=default), after = its
    EventsExecutor (the default since issue 12); compiled kernels both."""
    _bench_env()
    nan = (float("nan"),) * 3
    for where, fn in (("one process", live_in_process), ("seven processes", live_processes)):
        for g in guides:
            for w in windows:
                b = fn(w, span, g, "default")
                a = fn(w, span, g, "events")
                for key, what in (("own", "own wrench"), ("ready", "last input (+look-ahead)"),
                                  ("steady_own", "own wrench, after start-up")):
                    bb, aa = b.get(key, nan), a.get(key, nan)
                    print(f"  live, {where}, guide {g}, window {w}, from the {what}: per-sample "
                          f"latency p50/p99/max default executor {bb[0]:.2f}/{bb[1]:.2f}/{bb[2]:.2f}"
                          f" ms, events {aa[0]:.2f}/{aa[1]:.2f}/{aa[2]:.2f} ms", flush=True)
                    ROWS.append((f"live (rate 1), {where}, guide {g}, window {w}: per-sample "
                                 f"latency p99 from the {what}, executor default → events (p50 "
                                 f"{bb[0]:.1f} → {aa[0]:.1f}, max {bb[2]:.1f} → {aa[2]:.1f})",
                                 bb[1], aa[1], "≤ 10 ms (windows 10, 50)", " ms"))


# ---------------------------------------------------------------- roofline
MATH_FLOPS = 20


class _Count(ast.NodeVisitor):
    def __init__(self, calls):
        self.n, self.mult, self.calls = 0, 1, calls

    def visit_BinOp(self, node):
        self.n += self.mult
        self.generic_visit(node)

    def visit_AugAssign(self, node):
        self.n += self.mult
        self.generic_visit(node)

    def visit_UnaryOp(self, node):
        if isinstance(node.op, ast.USub):
            self.n += self.mult
        self.generic_visit(node)

    def visit_Call(self, node):
        f = node.func
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "math":
            self.n += self.mult * MATH_FLOPS
        elif isinstance(f, ast.Name) and f.id in self.calls:
            self.n += self.mult * self.calls[f.id]
        self.generic_visit(node)

    def visit_For(self, node):
        trip = 1
        it = node.iter
        if isinstance(it, ast.Call) and getattr(it.func, "id", "") == "range" and it.args and \
                all(isinstance(a, ast.Constant) for a in it.args):
            trip = len(range(*[a.value for a in it.args]))
        elif isinstance(it, ast.Call) and getattr(it.func, "id", "") == "range":
            trip = 69          # loops over the state vector (ns) or channels
        old = self.mult
        self.mult *= trip
        for s in node.body:
            self.visit(s)
        self.mult = old


def flops_of(fn, calls=None):
    """Flops of one call of a kernel (its Python source), callees by name in ``calls``."""
    src = textwrap.dedent(inspect.getsource(fn.py_func))
    c = _Count(calls or {})
    c.visit(ast.parse(src))
    return c.n


def measured_peak():
    from numba import njit

    @njit(cache=False, fastmath=False)
    def chains(n, b, c):
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 1.0
        for _ in range(n):
            a0 = a0 * b + c
            a1 = a1 * b + c
            a2 = a2 * b + c
            a3 = a3 * b + c
            a4 = a4 * b + c
            a5 = a5 * b + c
            a6 = a6 * b + c
            a7 = a7 * b + c
        return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7

    chains(10, 0.999, 1e-3)
    n = 20_000_000
    best = None
    for _ in range(3):
        t0 = time.perf_counter()
        chains(n, 0.999999, 1e-6)
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
    return 16 * n / best


def roofline(step1_rtf, ab_rtf, meas_rtf):
    from roadcalc_ros.core.kernels import measure as km, system_a as sa, system_ab as sab
    rhs = flops_of(sa.rhs)
    faug = flops_of(sa._f_aug, {"rhs": rhs})
    # per sample: 4 stage calls + the RK4 vector updates (5 flops x 73 states) + midpoint (4x24x7)
    s1_sample = 4 * faug + 5 * 73 + 24 * 7
    fab = flops_of(sab._f_ab, {"_f_aug": faug})
    ab_sample = 4 * fab + 5 * 117
    tire = flops_of(km.tire)
    fm = flops_of(km._f, {"tire": tire, "rhs": rhs})
    meas_sample = 4 * (4 * fm + 5 * 77) + 2 * 203 * 150   # 4 substeps; FIR 203 taps, ~150 channels
    peak = measured_peak()
    print(f"\nroofline: measured scalar peak {peak / 1e9:.2f} GFLOP/s (8 mul-add chains, one core)")
    print(f"  rhs of system A: {rhs} flops per call (libm calls as {MATH_FLOPS})")
    out = []
    for name, fl, by, rtf in (("step 1", s1_sample, 8 * (24 + 2 * 73 + 12 + 8), step1_rtf),
                              ("system AB", ab_sample, 8 * (24 + 2 * 117 + 4 * 24), ab_rtf),
                              ("virtual measurement", meas_sample, 8 * (4 * 2 * 77 + 200), meas_rtf)):
        t_sample = rtf * 1e-3                      # s per 1 kHz sample
        achieved = fl / t_sample
        print(f"  {name}: {fl} flops and ~{by} bytes per sample (intensity {fl / by:.1f} "
              f"flop/byte: compute-bound), {achieved / 1e9:.2f} GFLOP/s = "
              f"{100 * achieved / peak:.0f} % of peak, floor {1e6 * fl / peak:.1f} µs/sample "
              f"(RTF {fl / peak / 1e-3:.4f})")
        out.append((name, fl, by, achieved / peak))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--span", type=float, default=2.0, help="seconds of the reference drive")
    ap.add_argument("--measure-duration", type=float, default=0.5)
    ap.add_argument("--skip-cli", action="store_true", help="skip the roadcalc subprocess rows")
    ap.add_argument("--study-duration", type=float, default=10.0,
                    help="seconds of the drives of the roadcalc study row (0: skip it)")
    ap.add_argument("--study-repeat", type=int, default=3, help="runs of the study row (best)")
    ap.add_argument("--study-only", action="store_true", help="the roadcalc study rows only")
    ap.add_argument("--live-span", type=float, default=2.0, help="seconds of live (rate 1) replay")
    ap.add_argument("--live-windows", type=int, nargs="*", default=[1, 10, 50])
    ap.add_argument("--invert-repeat", type=int, default=3,
                    help="runs of roadcalc invert (and of the import floor) per mode: best of N")
    ap.add_argument("--invert-only", action="store_true",
                    help="only the roadcalc invert rows and the import floor")
    ap.add_argument("--dae-only", action="store_true", help="only the solve_dae rows")
    args = ap.parse_args()
    if args.dae_only:
        print(f"bench_speed: load {os.getloadavg()[0]:.1f}", flush=True)
        bench_dae()
        for what, b, a, aim, unit in ROWS:
            print(f"| {what} | {b:.4g}{unit} | {a:.4g}{unit} | {aim} |")
        return
    if args.invert_only:
        print(f"bench_speed: load {os.getloadavg()[0]:.1f}", flush=True)
        bench_invert(args.invert_repeat)
        for what, b, a, aim, unit in ROWS:
            print(f"| {what} | {b:.4g}{unit} | {a:.4g}{unit} | {aim} |")
        return
    if not kernels.available():
        sys.exit("bench_speed: numba is not installed")
    print(f"bench_speed: load {os.getloadavg()[0]:.1f}, numba kernels "
          f"{', '.join(kernels.load())}", flush=True)
    if args.study_only:
        bench_study(args.study_duration or 10.0, args.study_repeat)
        return
    bench_core(args.span)
    bench_measure(args.measure_duration)
    bench_dae()
    if not args.skip_cli:
        if args.study_duration > 0:
            bench_study(args.study_duration, args.study_repeat)
        bench_cli(args.invert_repeat)
        bench_nodes()
    if args.live_windows:
        bench_live(args.live_span, args.live_windows)
    rtf = {w: a for w, b, a, _, _ in ROWS}
    step1 = next(a for w, b, a, _, _ in ROWS if w.startswith("step 1"))
    ab = next(a for w, b, a, _, _ in ROWS if w.startswith("system AB"))
    meas = next(a for w, b, a, _, _ in ROWS if w.startswith("virtual"))
    del rtf
    roofline(step1, ab, meas)
    print("\n| what | numpy (before) | compiled (after) | ratio | aim |")
    print("|---|---|---|---|---|")
    for what, b, a, aim, unit in ROWS:
        ratio = "" if b is None or not a else f"{b / a:.1f}" if "×" not in unit else f"{a / b:.1f}"
        bs = "—" if b is None else f"{b:.4g}{unit}"
        print(f"| {what} | {bs} | {a:.4g}{unit} | {ratio} | {aim} |")
    print(f"\nload at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
