"""``python -m roadcalc_ros.core.kernels [--check | --aot [MODULE ...]]``: compile the kernels into
their on-disk numba cache (setup.sh runs it), with ``--check`` report whether the cache is warm
(exit 1 if not), with ``--aot`` build the ahead-of-time extensions (``_aot.py``; all of
``_aot.AOT_MODULES`` or the modules named; exit 1 if a build fails; ``--aot --check``: exit 1
if one is missing or stale)."""
import sys
import time

from . import CACHE_MODULES, _aot, _cached, available


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not available():
        print("roadcalc kernels: numba is not installed (the numpy reference path runs)")
        return 1
    if "--aot" in argv:
        names = [a for a in argv if not a.startswith("-")] or _aot.AOT_MODULES
        if "--check" in argv:
            stale = [n for n in names if _aot.find(n) is None]
            print("roadcalc kernels: AOT " + ("current" if not stale else
                                              "missing or stale: " + ", ".join(stale)))
            return 1 if stale else 0
        from . import _aot_build
        return _aot_build.main(names)
    # the numba cache of every module, through the JIT (also where an AOT extension exists:
    # the JIT is its fallback)
    if "--check" in argv:
        cold = [n for n in CACHE_MODULES if not _cached(_aot.jit_twin(n))]
        print("roadcalc kernels: cache " + ("warm" if not cold else "cold: " + ", ".join(cold)))
        return 1 if cold else 0
    t0 = time.perf_counter()
    for n in CACHE_MODULES:
        m = _aot.jit_twin(n)
        if not _cached(m):
            print(f"roadcalc: compiling the {n} kernels (first run after install, "
                  f"cached afterwards)", file=sys.stderr, flush=True)
        m.warm()
    print(f"roadcalc kernels: {', '.join(CACHE_MODULES)} ready in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
