"""Rainflow counting (``core/metrics.py``) as a numba kernel.

:func:`cycles` repeats the ``rainflow`` library's (3.2) ``reversals`` and ``extract_cycles``
(ASTM E1049-85 §5.4.4, the three-point method) on a float array, step for step, so the
ranges and counts are the library's exactly (the ranges are differences of input values, the
counts 0.5 and 1.0); ``metrics.rainflow_cycles`` then sums the counts per range as
``rainflow.count_cycles`` does.
"""
from __future__ import annotations

import numpy as np

from ._jit import kernel


@kernel
def cycles(series, rng, cnt):
    """Cycles of ``series`` into ``rng`` / ``cnt`` (each at least ``series.size`` long) in the
    library's order; returns their number."""
    n = series.size
    m = 0
    if n < 2:
        return 0
    stk = np.empty(n)
    lo = 0
    hi = 0
    # reversals(): first point, every point where the slope changes sign, last point
    x_last = series[0]
    x = series[1]
    d_last = x - x_last
    npts = 0
    last_i = n - 1
    for step in range(n):
        if step == 0:
            v = x_last
        elif step < n - 1:
            x_next = series[step + 1]
            if x_next == x:
                continue
            d_next = x_next - x
            turn = d_last * d_next < 0
            v = x
            x_last = x
            x = x_next
            d_last = d_next
            if not turn:
                continue
        else:
            if n < 3:
                break                      # the library yields no last point for 2 samples
            v = series[last_i]
        npts += 1
        # extract_cycles(): push, then count while the newest range is not smaller
        stk[hi] = v
        hi += 1
        while hi - lo >= 3:
            x1, x2, x3 = stk[hi - 3], stk[hi - 2], stk[hi - 1]
            X = abs(x3 - x2)
            Y = abs(x2 - x1)
            if X < Y:
                break
            elif hi - lo == 3:
                rng[m] = abs(stk[lo] - stk[lo + 1])
                cnt[m] = 0.5
                m += 1
                lo += 1
            else:
                rng[m] = abs(x1 - x2)
                cnt[m] = 1.0
                m += 1
                top = stk[hi - 1]
                hi -= 3
                stk[hi] = top
                hi += 1
    while hi - lo > 1:                     # the residue: half cycles
        rng[m] = abs(stk[lo] - stk[lo + 1])
        cnt[m] = 0.5
        m += 1
        lo += 1
    return m


ENTRIES = (cycles,)


def warm():
    """Compile (or load) :func:`cycles`."""
    x = np.array([-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0])
    cycles(x, np.empty(x.size), np.empty(x.size))
