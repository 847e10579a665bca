"""The one numba decorator every kernel uses: on-disk cache, no fastmath (bit-identity).

numba is imported here only when a kernel module is compiled by numba's JIT: a module whose
ahead-of-time build (``_aot.py``, issue 12) is present and current gets its kernels from that
extension module, and then :func:`kernel` returns the plain Python function, :func:`bind`
puts the extension's wrappers in the module's globals, and numba stays unimported.
"""
import sys

_registry = {}           # module name -> [(name, plain function, njit options)] (AOT mode)
_numba = None


def _import_numba():
    """Import numba without ``coverage`` (issue 12: 0.1-0.2 s of a ``roadcalc invert``).

    numba's ``misc.coverage_support`` imports coverage.py, when installed, only to report the
    lines it compiles to a coverage run that is active; such a run has imported coverage before
    (pytest-cov, ``coverage run``), and then numba sees it as before."""
    global _numba
    if _numba is not None:
        return _numba
    if "numba" not in sys.modules and "coverage" not in sys.modules:
        sys.modules["coverage"] = None      # `import coverage` -> ImportError, inside numba only
        try:
            import numba  # noqa: F401
        finally:
            if "coverage" in sys.modules and sys.modules["coverage"] is None:
                del sys.modules["coverage"]
    import numba
    _numba = numba
    return numba


def aot_extension(modname):
    """The current AOT extension module of kernel module ``modname``, or None (JIT; also while
    ``_aot.FORCE_JIT``)."""
    from . import _aot
    if _aot.FORCE_JIT:
        return None
    return _aot.extension(modname.rpartition(".")[2])


def _njit(**options):
    """``numba.njit(**options)`` as a decorator; the plain function (recorded for :func:`bind`)
    when the function's module runs from its AOT build."""
    def deco(fn):
        if aot_extension(fn.__module__) is not None:
            _registry.setdefault(fn.__module__, []).append((fn.__name__, fn, options))
            return fn
        return _import_numba().njit(**options)(fn)
    return deco


def kernel(fn):
    """``numba.njit(cache=True, nogil=True)``; fastmath off, so no FMA contraction."""
    return _njit(cache=True, nogil=True, fastmath=False, error_model="python")(fn)


def _fma_exact(a, b, c):
    """a * b + c rounded once, in Python (exact rational arithmetic): the plain-function
    stand-in of :func:`fma` in a module that runs from its AOT build (never on a hot path)."""
    from fractions import Fraction
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def _make_fma():
    numba = _import_numba()
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def fma(typingctx, a, b, c):
        """a * b + c rounded once (llvm.fma), as OpenBLAS's dgemm kernel accumulates: the kernels
        that repeat a numpy matrix product bit for bit use it."""
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context, builder, signature, args):
            return builder.fma(args[0], args[1], args[2])
        return sig, codegen
    del numba
    return fma


def __getattr__(name):
    """``from ._jit import fma``: numba's intrinsic, or :func:`_fma_exact` for a module (the
    importer, one frame up) that runs from its AOT build."""
    if name != "fma":
        raise AttributeError(name)
    importer = sys._getframe(1).f_globals.get("__name__", "")
    if importer.startswith(__package__ + ".") and aot_extension(importer) is not None:
        return _fma_exact
    f = globals()["fma"] = _make_fma()
    return f


def bind(g):
    """At the end of a kernel module (``bind(globals())``): if the module runs from its AOT
    build, replace each kernel in its globals by a wrapper that calls the extension's variant
    matching the arguments (or numba's JIT where none does, ``_aot.py``), ENTRIES too.  In a
    module that runs through the JIT, the AOT wrappers it imported become the JIT kernels."""
    name = g["__name__"]
    ext = aot_extension(name)
    from . import _aot
    if ext is not None:
        _aot.bind(g, ext, _registry.pop(name, []))
        return
    # a JIT module that imported kernels of an AOT one (its own source changed since the
    # build): numba calls their JIT twins
    for k, v in list(g.items()):
        if callable(v) and hasattr(v, "aot_variants"):
            g[k] = getattr(_aot.jit_twin(v.__module__.rpartition(".")[2]), v.__name__)
