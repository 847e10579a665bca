"""Compiled hot loops (issue 12): numba kernels beside their numpy/Python references.

Tool: numba 0.68.1 + llvmlite 0.50.0 with ``cache=True`` (README "Speed").  They install from
PyPI wheels on Python 3.11 and 3.12 and need no compiler; the machine code is cached on disk
(``__pycache__`` beside these files, or ``NUMBA_CACHE_DIR`` for a read-only install), so only
the first run after an install compiles (it says so on stderr).

Every kernel repeats its reference's operations in the same order (no fastmath, no FMA
contraction, no reordered sums), so the compiled path is bit-identical to the reference path
(``test/test_kernels.py``).

Switch: environment ``ROADCALC_KERNELS=numpy|compiled`` (default ``compiled``; ``numpy`` runs
the reference path), or :func:`use` inside a process.  Without numba installed the reference
path runs.

``python -m roadcalc_ros.core.kernels [--check]`` compiles (or checks) the cache;
``--aot`` builds the ahead-of-time extensions (``_aot.py``: numba.pycc, loaded without
importing numba; a module whose extension is missing or stale runs through the JIT as above).
"""
from __future__ import annotations

import contextlib
import importlib
import os
import sys
import threading

__all__ = ["enabled", "use", "using", "mode", "get", "ready", "load", "load_in_background",
           "on_demand", "KERNEL_MODULES", "CACHE_MODULES"]

KERNEL_MODULES = ("system_a", "system_ab", "measure", "sample_map", "estimate")
#: what setup.sh compiles into the cache: the nodes' kernels, solve_dae's loop and the rainflow
#: counting of core.metrics (issue 12)
CACHE_MODULES = KERNEL_MODULES + ("dae", "cycles")
_VALID = ("numpy", "compiled")
_lock = threading.RLock()
_mode = None
_loaded = {}
_pending = set()          # modules a background load (node start-up) has not finished yet
_available = None
_on_demand = 0            # > 0 inside on_demand(): get() leaves warm() out


def _env_mode():
    m = os.environ.get("ROADCALC_KERNELS", "compiled").strip().lower() or "compiled"
    if m not in _VALID:
        raise ValueError(f"ROADCALC_KERNELS must be one of {'|'.join(_VALID)}, got {m!r}")
    return m


def mode() -> str:
    """'compiled' or 'numpy' (the reference path)."""
    global _mode
    if _mode is None:
        _mode = _env_mode()
    return _mode


def use(m: str) -> str:
    """Select 'numpy' or 'compiled' for this process; returns the previous mode."""
    global _mode
    if m not in _VALID:
        raise ValueError(f"kernels.use: mode must be one of {'|'.join(_VALID)}, got {m!r}")
    old = mode()
    _mode = m
    return old


@contextlib.contextmanager
def using(m: str):
    """:func:`use` for a ``with`` block: the previous mode comes back on leaving it."""
    old = use(m)
    try:
        yield
    finally:
        use(old)


def available() -> bool:
    """True if numba is installed."""
    global _available
    if _available is None:   # found, not imported: importing numba takes ~0.5 s (node start-up)
        import importlib.util
        _available = importlib.util.find_spec("numba") is not None
    return _available


def enabled() -> bool:
    """True if the compiled path runs (mode 'compiled' and numba installed)."""
    return mode() == "compiled" and available()


def _cached(mod) -> bool:
    """True if every kernel of module ``mod`` has an on-disk cache index (or the module runs
    from its AOT extension)."""
    if getattr(mod, "_AOT_EXT", None) is not None:
        return True
    ok = True
    for f in getattr(mod, "ENTRIES", ()):
        try:   # the index is empty when missing or stale (source changed since)
            if not f._cache._cache_file._load_index():
                ok = False
        except Exception:               # another numba version's layout: assume compiling
            return False
    return ok


def get(name: str):
    """The kernel module ``name`` with its kernels compiled (from cache if present)."""
    m = _loaded.get(name)
    if m is not None:
        return m
    with _lock:
        m = _loaded.get(name)
        if m is not None:
            return m
        m = importlib.import_module(f"{__name__}.{name}")
        aot = getattr(m, "_AOT_EXT", None) is not None
        if not _cached(m):
            print(f"roadcalc: compiling the {name} kernels (first run after install, "
                  f"cached afterwards)", file=sys.stderr, flush=True)
        if not _on_demand:
            m.warm()
        elif not aot:
            _prepare_target()
        _loaded[name] = m
        return m


_target_ready = False


def _prepare_target():
    """numba's CPU target initialised as the first load from its cache does it (``refresh``:
    its registries; numpy's linalg finds BLAS through scipy.linalg) - under its compiler lock,
    in the thread that loads (``io.offline.preload_kernels``: beside the bag's reading)."""
    global _target_ready
    if _target_ready:
        return
    from numba.core.compiler_lock import global_compiler_lock
    from numba.core.registry import cpu_target
    with global_compiler_lock:
        cpu_target.target_context.refresh()
    _target_ready = True


class on_demand:
    """``with kernels.on_demand():`` modules loaded meanwhile (:func:`get`) skip ``warm()``:
    each kernel is loaded from numba's cache at its first call, with the argument types of that
    call - the same machine code (bit-identical results), but only the specialisations the run
    uses.  For a one-shot command (``roadcalc invert``: 16 of the 31 warmed specialisations,
    ~0.1 s of CPU); a node keeps ``warm()`` (no loading inside a callback)."""

    def __enter__(self):
        global _on_demand
        with _lock:
            _on_demand += 1
        return self

    def __exit__(self, *exc):
        global _on_demand
        with _lock:
            _on_demand -= 1
        return False


def ready(name: str):
    """The kernel module ``name`` for a hot loop, or None for the reference path.

    None in numpy mode, and while a background load (:func:`load_in_background`, node start-up)
    has not finished it: the reference path runs meanwhile (the kernels are bit-identical to
    it, so a stream switches over seamlessly).  Otherwise loaded (compiled) here.
    """
    if not enabled():
        return None
    m = _loaded.get(name)
    if m is not None:
        return m
    if name in _pending:
        return None
    return get(name)


def load(names=KERNEL_MODULES):
    """Compile or load every kernel module; returns the names loaded (none in numpy mode)."""
    if not enabled():
        return ()
    for n in names:
        get(n)
    return tuple(names)


def load_in_background(names=KERNEL_MODULES, done=None):
    """Start :func:`load` in a daemon thread (node start-up); ``done(names)`` when loaded."""
    names = tuple(names)
    if enabled():
        _pending.update(names)

    def run():
        try:
            for n in names:
                if enabled():
                    get(n)
                _pending.discard(n)
        finally:
            _pending.difference_update(names)
        if done is not None:
            done(names if enabled() else ())
    t = threading.Thread(target=run, name="roadcalc-kernels", daemon=True)
    t.start()
    return t
