"""Rainflow cycle counting (ASTM E1049-85 §5.4.4) as numba kernels: the ``rainflow`` library's
(3.2.0, pinned in requirements.lock) ``reversals`` and ``extract_cycles`` line for line.

The library is the reference (``core.metrics`` counts with it in numpy mode) and the test oracle
(``test/test_cycles_kernel.py``): the same cycles, bit for bit, in the same order — range
``|x1 - x2|``, mean ``0.5 * (x1 + x2)``, count 0.5 / 1.0, and the library's start and end
indices, with its rules:

* ``reversals``: repeated values are skipped (a plateau's reversal gets the index of the
  plateau's last sample and its value); the first sample is a reversal, the last one too but
  only if the series has at least 3 samples (a 2-sample series gives one reversal, hence no
  cycle); a slope change counts when ``d_last * d_next < 0`` (the product in floating point,
  as the library computes it).
* ``extract_cycles``: the three most recent points give ``X = |x3 - x2|`` and
  ``Y = |x2 - x1|``; ``X < Y`` reads on; else with three points in the stack ``Y`` is a half
  cycle and the first point goes, with more a full cycle and ``Y``'s two points go; at the end
  the residue's ranges are half cycles from the oldest point on.

The library's deque is an array with a head and a tail index (appends only at the tail, so it
never wraps).  :func:`count` adds ``rainflow.count_cycles``' sums per equal range.
"""
from __future__ import annotations

import numpy as np

from ._jit import bind, kernel


@kernel
def reversals(x, idx, val):
    """``rainflow.reversals(x)`` into ``idx`` (int64) / ``val`` (float64), each of length
    ``>= x.size``; returns how many."""
    n = x.size
    if n < 2:
        return 0
    x_last = x[0]
    xc = x[1]
    d_last = xc - x_last
    idx[0] = 0
    val[0] = x_last
    r = 1
    for j in range(2, n):                 # enumerate(series, start=1): index j - 1
        x_next = x[j]
        if x_next == xc:
            continue
        d_next = x_next - xc
        if d_last * d_next < 0:
            idx[r] = j - 1
            val[r] = xc
            r += 1
        xc = x_next
        d_last = d_next
    if n >= 3:                            # `if index is not None: yield index + 1, x_next`
        idx[r] = n - 1
        val[r] = x[n - 1]
        r += 1
    return r


@kernel
def extract(x, rng, mean, count, i_start, i_end):
    """``rainflow.extract_cycles(x)`` into the output arrays (float64 rng / mean / count, int64
    i_start / i_end, each of length ``>= max(x.size - 1, 1)``); returns how many cycles."""
    n = x.size
    pi = np.empty(max(n, 1), dtype=np.int64)
    pv = np.empty(max(n, 1))
    nr = reversals(x, pi, pv)
    si = np.empty(max(nr, 1), dtype=np.int64)      # the deque points[head:tail]
    sv = np.empty(max(nr, 1))
    head = 0
    tail = 0
    m = 0
    for r in range(nr):
        si[tail] = pi[r]
        sv[tail] = pv[r]
        tail += 1
        while tail - head >= 3:
            x1 = sv[tail - 3]
            x2 = sv[tail - 2]
            x3 = sv[tail - 1]
            X = abs(x3 - x2)
            Y = abs(x2 - x1)
            if X < Y:
                break
            elif tail - head == 3:        # Y holds the starting point: a half cycle
                a = head
                c = 0.5
                head += 1
            else:                         # a full cycle; its peak and valley go
                a = tail - 3
                c = 1.0
            p1 = sv[a]
            p2 = sv[a + 1]
            rng[m] = abs(p1 - p2)
            mean[m] = 0.5 * (p1 + p2)
            count[m] = c
            i_start[m] = si[a]
            i_end[m] = si[a + 1]
            m += 1
            if c == 1.0:
                si[tail - 3] = si[tail - 1]
                sv[tail - 3] = sv[tail - 1]
                tail -= 2
    while tail - head > 1:                # the residue: half cycles
        p1 = sv[head]
        p2 = sv[head + 1]
        rng[m] = abs(p1 - p2)
        mean[m] = 0.5 * (p1 + p2)
        count[m] = 0.5
        i_start[m] = si[head]
        i_end[m] = si[head + 1]
        m += 1
        head += 1
    return m


ENTRIES = (reversals, extract)


def extract_cycles(x):
    """``rainflow.extract_cycles(x)`` as arrays ``(rng, mean, count, i_start, i_end)`` (x: a 1-D
    float64 array)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    k = max(a.size - 1, 1)
    rng, mean, count = np.empty(k), np.empty(k), np.empty(k)
    i0, i1 = np.empty(k, dtype=np.int64), np.empty(k, dtype=np.int64)
    m = extract(a, rng, mean, count, i0, i1)
    return rng[:m], mean[:m], count[:m], i0[:m], i1[:m]


def reversal_values(x):
    """The values of ``rainflow.reversals(x)`` (x: a 1-D float64 array)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    idx, val = np.empty(max(a.size, 1), dtype=np.int64), np.empty(max(a.size, 1))
    return val[:reversals(a, idx, val)]


def count(x):
    """``rainflow.count_cycles(x)`` as an (m, 2) array ``[range, count]`` sorted by range (the
    counts of equal ranges added: sums of halves and ones, exact in any order)."""
    rng, _mean, cnt, _i0, _i1 = extract_cycles(x)
    if rng.size == 0:
        return np.empty((0, 2))
    u, inv = np.unique(rng, return_inverse=True)
    return np.column_stack((u, np.bincount(inv.ravel(), weights=cnt, minlength=u.size)))


def warm():
    """Compile (or load) the kernels for float64 series."""
    x = np.array([0.0, 1.0, -1.0, 2.0, 2.0, -3.0])
    extract_cycles(x)
    reversal_values(x)


#: the AOT build's variants of each kernel (_aot.py codes): warm()'s specialisations
AOT = {
    "reversals": [
        "f8[1C],i8[1C],f8[1C]",
    ],
    "extract": [
        "f8[1C],f8[1C],f8[1C],f8[1C],i8[1C],i8[1C]",
    ],
}
bind(globals())
