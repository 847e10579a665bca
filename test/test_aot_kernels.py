"""The AOT kernels' boundary (issue 12, core/kernels/_aot.py): numba's AOT unboxing does not
check an array's dtype, ndim or layout, so the wrappers must call an extension variant only for
arguments of its exact types and give every other call to numba's JIT - with the JIT's result;
an extension of another source is never loaded; ``roadcalc invert`` runs without numba.

(The kernels' results through the extensions are held to the reference path by the kernel
tests, which run their compiled cases with the JIT and the AOT modules: ``kernels_as``.)
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros.core.kernels import _aot

from kernel_variants import module

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "ref_isoC_50kmh_10s"


def _calls(km, jit, name, *args):
    """(kernel ``name`` of the AOT module km, of its JIT twin) on copies of the writable
    args: (result and args of each, whether the AOT call fell back to the JIT)."""
    n0 = _aot.fallbacks.get((km.__name__.rpartition(".")[2], name), 0)
    def cp(a):      # writable arrays copied with their layout; read-only ones as they are
        return a.copy(order="K") if isinstance(a, np.ndarray) and a.flags.writeable else a
    a1 = [cp(a) for a in args]
    a2 = [cp(a) for a in args]
    r1 = getattr(km, name)(*a1)
    r2 = getattr(jit, name)(*a2)
    fell = _aot.fallbacks.get((km.__name__.rpartition(".")[2], name), 0) > n0
    return (r1, a1), (r2, a2), fell


def _same(x, y):
    (r1, a1), (r2, a2) = x, y
    assert (r1 is None and r2 is None) or np.array_equal(r1, r2)
    for p, q in zip(a1, a2):
        if isinstance(p, np.ndarray):
            assert p.dtype == q.dtype and np.array_equal(p, q, equal_nan=True)


def test_wrappers_take_exact_types_else_the_jit():
    """Matching arguments (also read-only arrays) run the extension; another dtype, ndim,
    layout (declared 'C'), alignment, an int for a float, a bool for an int go to the JIT
    kernel: the JIT's numbers each time."""
    km, jit = module("estimate", "aot"), module("estimate", "jit")
    rng = np.random.default_rng(1)
    x, M = rng.standard_normal((5, 3)), rng.standard_normal((3, 3))
    a, b, fell = _calls(km, jit, "times_const", x, M, np.empty((5, 3)))
    _same(a, b)
    assert not fell
    assert np.array_equal(a[1][2], x @ M.T) or np.allclose(a[1][2], x @ M.T, rtol=1e-14)
    ro = M.copy()
    ro.setflags(write=False)
    a, b, fell = _calls(km, jit, "times_const", x, ro, np.empty((5, 3)))
    _same(a, b)
    assert not fell                                   # read-only: the same variant
    f = np.asfortranarray(x)                          # layout: 'C' declared
    a, b, fell = _calls(km, jit, "times_const", f, M, np.empty((5, 3)))
    _same(a, b)
    assert fell
    a, b, fell = _calls(km, jit, "times_const", x.astype(np.float32), M, np.empty((5, 3)))
    _same(a, b)                                       # dtype
    assert fell
    raw = b"\0" + x.tobytes()                         # an unaligned float64 array
    ua = np.frombuffer(raw, dtype=np.float64, count=15, offset=1).reshape(5, 3)
    if not ua.flags.aligned:
        a, b, fell = _calls(km, jit, "times_const", ua, M, np.empty((5, 3)))
        _same(a, b)
        assert fell
    # scalars: lag(x, b0, b1, a1, z, y) with an int b0 (JIT: int64), a numpy float32
    xs, z = rng.standard_normal((7, 2)), np.zeros(2)
    for b0, want_fall in ((0.4, False), (np.float64(0.4), False), (1, True),
                          (np.float32(0.4), True)):
        a, b, fell = _calls(km, jit, "lag", xs, b0, 0.4, -0.2, z, np.empty((7, 2)))
        _same(a, b)
        assert fell == want_fall, b0
    # ndim: all_finite takes arrays of any ndim (declared 2-d)
    sm, smj = module("sample_map", "aot"), module("sample_map", "jit")
    q = rng.standard_normal((4, 6))
    q3 = q.reshape(2, 2, 6).copy()
    q3[1, 1, 3] = np.nan
    for arrs, want_fall in (((q, q, q, q), False), ((q3, q3, q3, q3), True),
                            ((q.ravel(), q.ravel(), q.ravel(), q.ravel()), True)):
        a, b, fell = _calls(sm, smj, "all_finite", *arrs)
        assert a[0] == b[0] == bool(np.isfinite(arrs[0]).all())
        assert fell == want_fall
    # a bool where an int64 is declared (comp's kind): the JIT types it as boolean
    xa = rng.standard_normal((6, 2))
    args = (xa, xa, 2, 0.5, 0.5, -0.5, np.zeros((2, 2)), np.zeros((2, 2)), 0.1, np.zeros(2),
            np.empty((6, 2)))
    a, b, fell = _calls(km, jit, "comp", 1, *args)
    _same(a, b)
    assert not fell
    a, b, fell = _calls(km, jit, "comp", True, *args)
    _same(a, b)
    assert fell


def _run(code, cwd=ROOT, **env):
    e = dict(os.environ, OPENBLAS_NUM_THREADS="1", **env)
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=e, cwd=cwd,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def test_every_warmed_specialisation_is_declared():
    """The AOT tables cover every specialisation warm() compiles (the argument types of real
    calls), module by module (the build refuses otherwise); in a fresh process (this one's
    JIT twins have compiled more)."""
    p = _run("""
        from roadcalc_ros.core.kernels import _aot, _aot_build
        for name in _aot.AOT_MODULES:
            m = _aot.jit_twin(name)
            m.warm()
            kernels = {n for n, v in vars(m).items() if hasattr(v, "py_func")}
            print(name, _aot_build.missing_variants(m), set(m.AOT) <= kernels)
    """)
    assert p.stdout.split("\n")[:-1] == [f"{n} {{}} True" for n in _aot.AOT_MODULES]


def test_stale_extension_is_not_loaded(tmp_path):
    """A changed kernel source (here: a comment appended to system_a.py) is not run from the
    extension built for the old one: that module and those importing it (estimate) run
    through the JIT (with the compile notice on a cold cache); unchanged ones (cycles) still
    load their extension, and numba is not imported for them."""
    for n in ("system_a", "estimate", "cycles"):
        module(n, "aot")                              # the current extensions exist
    src = tmp_path / "src"
    shutil.copytree(ROOT / "roadcalc_ros", src / "roadcalc_ros",
                    ignore=shutil.ignore_patterns("__pycache__"))
    with open(src / "roadcalc_ros" / "core" / "kernels" / "system_a.py", "a") as f:
        f.write("\n# changed after the build\n")
    env = dict(PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    aot_dir = os.path.dirname(_aot.find("cycles"))
    env["ROADCALC_AOT_DIR"] = aot_dir                 # where the current extensions are
    p = _run("""
        import sys
        from roadcalc_ros.core import kernels
        from roadcalc_ros.core.kernels import _aot
        c = kernels.get("cycles")
        print(_aot.is_aot(c), "numba" in sys.modules)
        a = kernels.get("system_a")
        import roadcalc_ros.core.kernels.estimate as e     # (not warmed: no compiling)
        print(_aot.is_aot(a), _aot.is_aot(e), "numba" in sys.modules, a.__file__)
    """, cwd=tmp_path, **env)
    lines = p.stdout.split("\n")
    assert lines[0] == "True False"
    assert lines[1].startswith("False False True " + str(src))
    assert "compiling the system_a kernels" in p.stderr


def test_invert_leaves_numba_unimported(tmp_path):
    """``roadcalc invert`` of the reference drive (the command's own main, as the console
    script runs it) with the AOT kernels: numba never imported, the invert written."""
    for n in ("system_a", "sample_map", "estimate"):
        module(n, "aot")
    out = tmp_path / "o"
    p = _run(f"""
        import sys
        from roadcalc_ros.cli import main
        rc = main(["invert", {str(BAG)!r}, "-o", {str(out)!r}])
        print(rc, "numba" in sys.modules, "llvmlite" in sys.modules)
    """)
    assert p.stdout.split("\n")[-2] == "0 False False"
    assert (out / "metadata.yaml").is_file()
