"""The one numba decorator every kernel uses: on-disk cache, no fastmath (bit-identity)."""
from numba import njit as _njit


def kernel(fn):
    """``numba.njit(cache=True, nogil=True)``; fastmath off, so no FMA contraction."""
    return _njit(cache=True, nogil=True, fastmath=False, error_model="python")(fn)
