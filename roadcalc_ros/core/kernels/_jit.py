"""The one numba decorator every kernel uses: on-disk cache, no fastmath (bit-identity)."""
import sys


def _import_numba():
    """Import numba without ``coverage`` (issue 12: 0.1-0.2 s of a ``roadcalc invert``).

    numba's ``misc.coverage_support`` imports coverage.py, when installed, only to report the
    lines it compiles to a coverage run that is active; such a run has imported coverage before
    (pytest-cov, ``coverage run``), and then numba sees it as before."""
    if "numba" in sys.modules or "coverage" in sys.modules:
        return
    sys.modules["coverage"] = None          # `import coverage` -> ImportError, inside numba only
    try:
        import numba  # noqa: F401
    finally:
        if "coverage" in sys.modules and sys.modules["coverage"] is None:
            del sys.modules["coverage"]


_import_numba()
from numba import njit as _njit, types  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


def kernel(fn):
    """``numba.njit(cache=True, nogil=True)``; fastmath off, so no FMA contraction."""
    return _njit(cache=True, nogil=True, fastmath=False, error_model="python")(fn)


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma), as OpenBLAS's dgemm kernel accumulates: the kernels
    that repeat a numpy matrix product bit for bit use it."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(args[0], args[1], args[2])
    return sig, codegen
