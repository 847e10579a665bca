"""Ahead-of-time compiled kernels (issue 12): loading them without numba, and the dispatch.

``python -m roadcalc_ros.core.kernels --aot`` (setup.sh step 3b; :mod:`._aot_build`) compiles
each module of :data:`AOT_MODULES` with ``numba.pycc`` into an extension module
``_rcaot_<module>_<hash>``: the variants its ``AOT`` table declares, exported as
``<kernel>__<k>``.  ``numba.pycc`` is deprecated upstream but present in the pinned numba
0.68.1; it is numba's own code generation (the same LLVM passes as the JIT, no fastmath, host
CPU), so the results are bit for bit the JIT's, and the extension imports in about a
millisecond without numba (``import numba`` and its CPU target cost ~0.6 s of CPU that the
kernel loader thread could not overlap, all under the GIL).

The hash covers the module's source, the kernel sources it imports, ``_jit.py``,
``_aot_build.py``, numba's version and this CPU's feature flags: an extension of a changed
source (``pip install .`` without the build), another numba or another CPU is never loaded, and
the module then runs through numba's JIT as before.  Searched in ``ROADCALC_AOT_DIR`` (if set),
the kernels' ``__pycache__``, the installed package's (a source tree whose kernels equal it)
and ``$NUMBA_CACHE_DIR/roadcalc_aot`` (a read-only install).  ``ROADCALC_AOT=0`` turns the
AOT path off (numba's JIT only).

numba's AOT unboxing does not check an array argument's dtype, ndim or layout (a wrong one
reads beyond the array struct or reinterprets memory), so each kernel is replaced by a
generated wrapper (:func:`_wrapper`) that calls the variant matching its arguments exactly as
numba's typing would type them (arrays: ndarray, dtype, ndim, aligned, C-contiguous where
declared 'C'; Python/numpy ints as int64, floats as float64, bools as boolean) and else calls
the JIT kernel (:func:`jit_twin`: the module imported afresh for numba's JIT - correct, only
slower, and numba is imported then).

Signature codes (``AOT`` tables): ``f8`` float64, ``i8`` int64, ``b1`` boolean, ``c16``
complex128 scalars; ``f8[2]`` a 2-d array of any layout ('A'), ``f8[2C]`` C-contiguous;
``(f8[1C],b1)`` a tuple of those.
"""
from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import re
import sys
import threading
import types

import numpy as np

#: the kernel modules with an AOT build (dae stays JIT: its loop calls user right-hand sides)
AOT_MODULES = ("system_a", "sample_map", "estimate", "system_ab", "measure", "cycles")
HERE = os.path.dirname(os.path.abspath(__file__))
_PKG = __name__.rpartition(".")[0]
from . import _lock        # the kernels' lock: the JIT twins are imported under it
_ext = {}                 # module -> loaded extension or None
_twins = {}               # module -> its JIT twin
_hash = {}
#: the extensions' own lock: taken inside a kernel module's import (its decorators), so not the
#: kernels' lock, which kernels.get holds while it imports (no lock-order inversion with the
#: import system's module locks)
_ext_lock = threading.RLock()
#: > 0 while a module is imported for numba's JIT regardless of its AOT build (the JIT twin of
#: a module, the cache warm-up and the AOT build itself)
FORCE_JIT = 0
#: {(module, kernel): calls that no variant took (numba's JIT ran them)}
fallbacks = {}


def enabled() -> bool:
    return os.environ.get("ROADCALC_AOT", "1").strip().lower() not in ("0", "off", "no", "false")


# ------------------------------------------------------------------ artefact: name, place
def _deps(short, seen):
    if short in seen:
        return
    seen.add(short)
    try:
        with open(os.path.join(HERE, short + ".py"), encoding="utf-8") as f:
            src = f.read()
    except OSError:
        return
    for d in re.findall(r"^from \.(\w+) import", src, re.M):
        _deps(d, seen)


def _cpu_tag() -> bytes:
    """The CPU's feature flags (the extension is built for the host CPU)."""
    try:
        with open("/proc/cpuinfo", "rb") as f:
            for line in f:
                if line.startswith((b"flags", b"Features")):
                    return line
    except OSError:
        pass
    import platform
    return (platform.machine() + platform.processor()).encode()


def _numba_version() -> bytes:
    spec = importlib.util.find_spec("numba")
    if spec is None or not spec.origin:
        return b""
    try:
        with open(os.path.join(os.path.dirname(spec.origin), "_version.py"), "rb") as f:
            return f.read()
    except OSError:
        return b""


def source_hash(short: str) -> str | None:
    """Hash of what module ``short``'s extension is built from (None: numba not installed)."""
    h = _hash.get(short)
    if h is not None:
        return h
    nv = _numba_version()
    if not nv:
        return None
    files = set()
    _deps(short, files)
    files.update(("_jit", "_aot_build"))
    d = hashlib.sha256()
    for f in sorted(files):
        d.update(f.encode() + b"\0")
        with open(os.path.join(HERE, f + ".py"), "rb") as fh:
            d.update(fh.read())
    d.update(nv)
    d.update(_cpu_tag())
    d.update(sys.version.encode())
    h = _hash[short] = d.hexdigest()[:16]
    return h


def ext_name(short: str, h: str) -> str:
    return f"_rcaot_{short}_{h}"


def ext_filename(short: str, h: str) -> str:
    return ext_name(short, h) + importlib.machinery.EXTENSION_SUFFIXES[0]


def search_dirs():
    """Where extensions are looked for, in order (the first also where they are built)."""
    out = []
    env = os.environ.get("ROADCALC_AOT_DIR")
    if env:
        out.append(env)
    out.append(os.path.join(HERE, "__pycache__"))
    if os.environ.get("NUMBA_CACHE_DIR"):
        out.append(os.path.join(os.environ["NUMBA_CACHE_DIR"], "roadcalc_aot"))
    return out


def _installed_dir():
    """The installed package's kernels/__pycache__ when this is a source tree (tests)."""
    import sysconfig
    d = os.path.join(sysconfig.get_path("purelib"), *_PKG.split("."), "__pycache__")
    return None if os.path.realpath(d) == os.path.realpath(os.path.join(HERE, "__pycache__")) \
        else d


def find(short: str):
    """Path of the current extension of module ``short``, or None."""
    h = source_hash(short)
    if h is None:
        return None
    fn = ext_filename(short, h)
    for d in search_dirs():
        p = os.path.join(d, fn)
        if os.path.isfile(p):
            return p
    d = _installed_dir()
    if d is not None and os.path.isfile(os.path.join(d, fn)):
        return os.path.join(d, fn)
    return None


def extension(short: str):
    """The loaded current extension of module ``short``, or None (then the JIT runs)."""
    try:
        return _ext[short]
    except KeyError:
        pass
    with _ext_lock:
        if short in _ext:
            return _ext[short]
        m = None
        if short in AOT_MODULES and enabled():
            p = find(short)
            if p is not None:
                name = ext_name(short, source_hash(short))
                spec = importlib.util.spec_from_file_location(name, p)
                m = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(m)
        _ext[short] = m
        return m


# ------------------------------------------------------------------ signatures and dispatch
_SCALARS = {"f8", "i8", "b1", "c16"}
_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "b1": np.dtype(np.bool_),
           "c16": np.dtype(np.complex128)}
_CODE = re.compile(r"^(f8|i8|b1|c16)(?:\[(\d+)(C?)\])?$")


def _split(sig: str):
    """Top-level comma-separated items of ``sig`` (tuples in parentheses kept whole)."""
    out, depth, cur = [], 0, ""
    for ch in sig.replace(" ", ""):
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        depth += (ch == "(") - (ch == ")")
        cur += ch
    if cur:
        out.append(cur)
    return out


def parse(sig: str):
    """[(dtype code, ndim or None for a scalar, 'C' or 'A') or ('tuple', [items])] of a
    signature string."""
    out = []
    for c in _split(sig):
        if c.startswith("(") and c.endswith(")"):
            out.append(("tuple", parse(c[1:-1]), None))
            continue
        m = _CODE.match(c)
        if m is None:
            raise ValueError(f"AOT signature {sig!r}: bad argument code {c!r}")
        code, nd, lay = m.groups()
        out.append((code, None if nd is None else int(nd), "C" if lay else "A"))
    return out


def _check(a, spec):
    """Source of the test that argument ``a`` (an expression) has numba type ``spec``."""
    code, nd, lay = spec
    if code == "tuple":
        items = " and ".join(_check(f"{a}[{i}]", s) for i, s in enumerate(nd))
        return f"(type({a}) is tuple and len({a}) == {len(nd)} and {items or 'True'})"
    if nd is None:
        return {"f8": f"(type({a}) is float or type({a}) is _F64)",
                "i8": f"((type({a}) is int and -9223372036854775808 <= {a} <= "
                      f"9223372036854775807) or type({a}) is _I64)",
                "b1": f"(type({a}) is bool or type({a}) is _B)",
                "c16": f"(type({a}) is complex or type({a}) is _C128)"}[code]
    dt = f"_D_{code}"
    fl = (f"(_f := {a}.flags).aligned and _f.c_contiguous" if lay == "C"
          else f"{a}.flags.aligned")
    return (f"(type({a}) is _nd and {a}.ndim == {nd} and ({a}.dtype is {dt} or "
            f"{a}.dtype == {dt}) and {fl})")


def _wrapper(modname, name, fn, variants, calls, fallback):
    """A function with ``fn``'s parameters that calls ``calls[i]`` for the first variant whose
    argument types the arguments have, else ``fallback()`` (the JIT kernel)."""
    import inspect
    params = list(inspect.signature(fn).parameters)
    args = ", ".join(params)
    src = [f"def {name}({args}):"]
    for i, spec in enumerate(variants):
        if len(spec) != len(params):
            raise ValueError(f"{modname}.{name}: AOT variant {i} has {len(spec)} arguments, "
                             f"the kernel {len(params)}")
        cond = " and ".join(_check(p, s) for p, s in zip(params, spec)) or "True"
        src.append(f"    if {cond}:\n        return _v{i}({args})")
    src.append(f"    return _fallback()({args})")
    ns = {"_nd": np.ndarray, "_F64": np.float64, "_I64": np.int64, "_B": np.bool_,
          "_C128": np.complex128, "_fallback": fallback,
          **{f"_D_{c}": d for c, d in _DTYPES.items()},
          **{f"_v{i}": c for i, c in enumerate(calls)}}
    exec(compile("\n".join(src), f"<aot wrapper {modname}.{name}>", "exec"), ns)
    w = ns[name]
    w.__defaults__ = fn.__defaults__
    w.__doc__ = fn.__doc__
    w.__module__ = modname
    w.__qualname__ = name
    w.__wrapped__ = w.py_func = fn     # (py_func: as a numba dispatcher names its function)
    w.aot_variants = tuple(variants)
    return w


def _fallback_for(short, name):
    cell = []

    def get():
        fallbacks[(short, name)] = fallbacks.get((short, name), 0) + 1
        if not cell:
            twin = jit_twin(short)
            from . import _cached
            if not _cached(twin):
                print(f"roadcalc: compiling the {short} kernels (first run after install, "
                      f"cached afterwards)", file=sys.stderr, flush=True)
            cell.append(getattr(twin, name))
        return cell[0]
    return get


def bind(g, ext, kernels):
    """Replace the module's kernels (``kernels``: [(name, plain function, options)]) in its
    globals ``g`` by wrappers of the extension's variants (declared in ``g['AOT']``); a kernel
    without variants calls numba's JIT (:func:`jit_twin`).  ENTRIES follows."""
    modname = g["__name__"]
    short = modname.rpartition(".")[2]
    table = g.get("AOT", {})
    for name, fn, _ in kernels:
        sigs = table.get(name, ())
        variants = [parse(s) for s in sigs]
        calls = [getattr(ext, f"{name}__{k}") for k in range(len(sigs))]
        g[name] = _wrapper(modname, name, fn, variants, calls, _fallback_for(short, name))
    if "ENTRIES" in g:
        g["ENTRIES"] = tuple(g[f.__name__] for f in g["ENTRIES"])
    g["_AOT_EXT"] = ext


def is_aot(mod) -> bool:
    """True if kernel module ``mod`` runs from its AOT extension."""
    return getattr(mod, "_AOT_EXT", None) is not None


# ------------------------------------------------------------------ the JIT twin
def _kernel_module(n: str) -> bool:
    if not n.startswith(_PKG + "."):
        return False
    short = n[len(_PKG) + 1:]
    return "." not in short and not short.startswith("_") and short != "radau5"


def jit_twin(short: str):
    """Kernel module ``short`` compiled by numba's JIT: the module itself if it runs so, else a
    fresh import of it (and of the kernel modules it imports) for the JIT, kept beside the AOT
    one (``sys.modules`` keeps the AOT modules)."""
    t = _twins.get(short)
    if t is not None:
        return t
    global FORCE_JIT
    with _lock:
        t = _twins.get(short)
        if t is not None:
            return t
        cur = sys.modules.get(f"{_PKG}.{short}")
        if cur is not None and not is_aot(cur):
            _twins[short] = cur
            return cur
        pkg = sys.modules[_PKG]
        saved = {n: sys.modules.pop(n) for n in list(sys.modules) if _kernel_module(n)}
        attrs = {s: v for s, v in vars(pkg).items()
                 if isinstance(v, types.ModuleType) and _kernel_module(f"{_PKG}.{s}")}
        FORCE_JIT += 1
        try:
            mod = importlib.import_module(f"{_PKG}.{short}")
        finally:
            FORCE_JIT -= 1
            for n in [n for n in list(sys.modules) if _kernel_module(n)]:
                fresh = sys.modules.pop(n)
                s = n.rpartition(".")[2]
                if s not in _twins and not is_aot(fresh):
                    _twins[s] = fresh
            sys.modules.update(saved)
            for s, v in list(vars(pkg).items()):
                if isinstance(v, types.ModuleType) and _kernel_module(f"{_PKG}.{s}"):
                    if s in attrs:
                        setattr(pkg, s, attrs[s])
                    else:
                        delattr(pkg, s)
        return _twins.get(short, mod)
