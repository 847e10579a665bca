"""The surrogate's fixed-step Radau IIA sample-map recursion (``surrogate._SampleMap.run``) as one
numba kernel: stencil sums of the forcing (the reference's FIR / einsum), the modal (or plain)
recursion ``x_{k+1} = Phi_S x_k + Gamma_o sigma_k`` and the algebraic outputs
``y_{k+1} = Pi x_k + Lambda_o sigma_k``, in one pass over the samples.

The sums run in a different order than numpy's convolve / lfilter, so the results agree with
the reference path to rounding (test: <= 1e-12 relative), not bit for bit.
"""
from __future__ import annotations

import numpy as np

from ._jit import kernel


@kernel
def run_map(modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p, state, x_first, g, start,
            offset, x_next, y, cur):
    """x_next (m, k, nd), y (m, k, n_alg); ``cur`` (k, nd) enters as the state, leaves as the
    new state."""
    m = start.size
    k, nd = gam.shape[1], gam.shape[2]
    na = lam_out.shape[2]
    L = gam.shape[3] // p
    b = np.empty(nd)
    xprev = x_first.copy()
    x = np.empty(nd)
    for mi in range(m):
        s0 = start[mi]
        o = offset[mi]
        for kk in range(k):
            for r in range(nd):
                acc = 0.0
                for l in range(L):
                    for ic in range(active.size):
                        c = active[ic]
                        acc += gam[o, kk, r, l * p + c] * g[s0 + l, kk, c]
                b[r] = acc
            if modal:
                for a in range(nd):
                    ca = vinv[kk, a, 0] * b[0]
                    for r in range(1, nd):
                        ca += vinv[kk, a, r] * b[r]
                    cur[kk, a] = lam[kk, a] * cur[kk, a] + ca
                for a in range(nd):
                    xa = vec[kk, a, 0] * cur[kk, 0]
                    for r in range(1, nd):
                        xa += vec[kk, a, r] * cur[kk, r]
                    x[a] = xa.real
            else:
                for a in range(nd):
                    xa = phi_s[kk, a, 0] * cur[kk, 0]
                    for r in range(1, nd):
                        xa += phi_s[kk, a, r] * cur[kk, r]
                    x[a] = (xa + b[a]).real
                for a in range(nd):
                    cur[kk, a] = x[a]
            for q in range(na):
                acc = 0.0
                for r in range(nd):
                    acc += pi[kk, q, r] * xprev[kk, r]
                for l in range(L):
                    for ic in range(active.size):
                        c = active[ic]
                        acc += lam_out[o, kk, q, l * p + c] * g[s0 + l, kk, c]
                y[mi, kk, q] = acc
            for a in range(nd):
                x_next[mi, kk, a] = x[a]
        for kk in range(k):
            for a in range(nd):
                xprev[kk, a] = x_next[mi, kk, a]


ENTRIES = (run_map,)


def _arrays(smap):
    a = getattr(smap, "_kernel_arrays", None)
    if a is None:
        if smap.modal:
            dt = np.result_type(smap.lam, smap.vec)
            lam = np.ascontiguousarray(smap.lam, dtype=dt)
            vec = np.ascontiguousarray(smap.vec, dtype=dt)
            vinv = np.ascontiguousarray(smap.vinv, dtype=dt)
        else:
            dt = np.float64
            lam = np.zeros(smap.phi_s.shape[:2])
            vec = vinv = np.zeros(smap.phi_s.shape)
        a = (bool(smap.modal), lam, vec, vinv, np.ascontiguousarray(smap.phi_s, dtype=float),
             np.ascontiguousarray(smap.pi, dtype=float), np.ascontiguousarray(smap.gam, dtype=float),
             np.ascontiguousarray(smap.lam_out, dtype=float),
             np.array(smap.active, dtype=np.int64), int(smap.p), dt)
        smap._kernel_arrays = a
    return a


def run(smap, state, x_first, g, start, offset):
    """``_SampleMap.run`` compiled: (x_next, y_alg, new state); None for an empty interval
    range (the reference path handles it)."""
    m = int(np.size(start))
    if m == 0:
        return None
    modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p, dt = _arrays(smap)
    k, nd = gam.shape[1], gam.shape[2]
    cur = np.array(state, dtype=dt)
    x_next = np.empty((m, k, nd))
    y = np.empty((m, k, lam_out.shape[2]))
    run_map(modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p, cur,
            np.ascontiguousarray(x_first, dtype=float), np.ascontiguousarray(g, dtype=float),
            np.ascontiguousarray(start, dtype=np.int64), np.ascontiguousarray(offset, dtype=np.int64),
            x_next, y, cur)
    return x_next, y, cur


def warm():
    """Compile (or load) run_map for the real and the complex modal form and the plain one."""
    k, nd, L, p = 6, 2, 8, 3
    gam, lo = np.zeros((L - 1, k, nd, L * p)), np.zeros((L - 1, k, 1, L * p))
    pi, phi = np.zeros((k, 1, nd)), np.zeros((k, nd, nd))
    g = np.zeros((L + 2, k, p))
    st, off = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)
    act = np.array([1, 2], dtype=np.int64)
    for dt, modal in ((np.complex128, True), (np.float64, True), (np.float64, False)):
        cur = np.zeros((k, nd), dtype=dt)
        run_map(modal, np.zeros((k, nd), dtype=dt), np.zeros((k, nd, nd), dtype=dt),
                np.zeros((k, nd, nd), dtype=dt), phi, pi, gam, lo, act, p, cur, np.zeros((k, nd)),
                g, st, off, np.empty((2, k, nd)), np.empty((2, k, 1)), cur)
