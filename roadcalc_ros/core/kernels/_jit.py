"""The one numba decorator every kernel uses: on-disk cache, no fastmath (bit-identity)."""
from numba import njit as _njit, types
from numba.extending import intrinsic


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
