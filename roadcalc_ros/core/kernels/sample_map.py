"""The surrogate's fixed-step Radau IIA sample-map recursion (``surrogate._SampleMap.run``) as one
numba kernel: stencil sums of the forcing (the reference's FIR / einsum), the modal (or plain)
recursion ``x_{k+1} = Phi_S x_k + Gamma_o sigma_k`` and the algebraic outputs
``y_{k+1} = Pi x_k + Lambda_o sigma_k``; plus the inverter's push helpers (forcing g, u(t0),
the finiteness check of a window).

Every value is computed with the reference's operations in the reference's order, so the result
is bit-identical for windows of any length: the interior intervals' stencil sums in
np.convolve's order (sequential per channel, channels added to 0), the modal recursion as
lfilter's, the boundary intervals as np.einsum sums them (:func:`_dot_einsum`, checked against
np.einsum once per process by :func:`_einsum_model`; where it differs, np.einsum itself runs).
Only the loop order differs (issue 12): the intervals run in chunks of :data:`CHUNK` (small
scratch arrays: no fresh memory to fault in), the stencil sums of a chunk vectorised over the
intervals (both channels' add chains in one loop, the taps in registers), then ``c = V^-1 b``,
the recursion of three DoF's six modes together (independent chains), ``x = V z`` and
``y = Pi x_prev + yl`` as separate passes.  The reference runs the interior as FIR from
``_SampleMap.fir_min`` = 1 interval on, so short live windows run compiled too.

Not bit-identical: complex modes (the forward ODE of ``simulate_surrogate``) - numpy's complex
multiply may round differently from the scalar formula (within 1e-12 relative; as before).
"""
from __future__ import annotations

import numpy as np

from ._jit import bind, kernel, _njit


@kernel
def _stencil(gt, kk, taps, c_act, L, p, o, r, n_int, out, i0):
    """``out[kk, r, i0:i0 + n_int]`` = the stencil sums of row r of DoF kk, interior intervals j (stencil
    samples ``gt[kk, ic, j:j + L]``, ic the active channels): per channel
    ``sc = 0.0; sc += g[s + l] * taps[o, kk, r, l p + c]`` for l = 0..L-1 (np.convolve's order),
    the channels added to 0.0 in order.  Every value is summed in that order; the loop over the
    intervals is the inner one (vectorised); the default L = 8 with two channels has both
    channels' add chains in one loop and the taps in registers."""
    nc = c_act.size
    if i0 < 0 or n_int <= 0:    # (never) - tells the compiler i0 + j >= 0: contiguous stores
        return
    if L == 8 and nc == 2:
        ca, cb = c_act[0], c_act[1]
        a0, a1, a2, a3 = (taps[o, kk, r, ca], taps[o, kk, r, p + ca], taps[o, kk, r, 2 * p + ca],
                          taps[o, kk, r, 3 * p + ca])
        a4, a5, a6, a7 = (taps[o, kk, r, 4 * p + ca], taps[o, kk, r, 5 * p + ca],
                          taps[o, kk, r, 6 * p + ca], taps[o, kk, r, 7 * p + ca])
        b0, b1, b2, b3 = (taps[o, kk, r, cb], taps[o, kk, r, p + cb], taps[o, kk, r, 2 * p + cb],
                          taps[o, kk, r, 3 * p + cb])
        b4, b5, b6, b7 = (taps[o, kk, r, 4 * p + cb], taps[o, kk, r, 5 * p + cb],
                          taps[o, kk, r, 6 * p + cb], taps[o, kk, r, 7 * p + cb])
        ga, gb = gt[kk, 0], gt[kk, 1]
        for j in range(n_int):
            sa = 0.0
            sb = 0.0
            sa += ga[j] * a0
            sb += gb[j] * b0
            sa += ga[j + 1] * a1
            sb += gb[j + 1] * b1
            sa += ga[j + 2] * a2
            sb += gb[j + 2] * b2
            sa += ga[j + 3] * a3
            sb += gb[j + 3] * b3
            sa += ga[j + 4] * a4
            sb += gb[j + 4] * b4
            sa += ga[j + 5] * a5
            sb += gb[j + 5] * b5
            sa += ga[j + 6] * a6
            sb += gb[j + 6] * b6
            sa += ga[j + 7] * a7
            sb += gb[j + 7] * b7
            t = 0.0
            t += sa
            t += sb
            out[kk, r, i0 + j] = t
        return
    for j in range(n_int):
        out[kk, r, i0 + j] = 0.0
    for ic in range(nc):
        c = c_act[ic]
        gc = gt[kk, ic]
        for j in range(n_int):
            sc = 0.0
            for l in range(L):
                sc += gc[j + l] * taps[o, kk, r, l * p + c]
            out[kk, r, i0 + j] += sc


@kernel
def _dot_einsum(a, s, n):
    """``sum_i a[i] s[i]`` (i < n) as numpy's einsum sums it on this machine (its
    ``sum_of_products_contig_contig_outstride0_two`` with two-lane vectors, no FMA: lanes
    i mod 2, blocks of 8 added highest first, the zero-filled tail, the lanes added, then to the
    0.0 of the output).  Used only where :func:`einsum_check` found it equal to np.einsum."""
    acc0 = 0.0
    acc1 = 0.0
    i = 0
    while n - i >= 8:
        t0 = acc0 + a[i + 6] * s[i + 6]
        t1 = acc1 + a[i + 7] * s[i + 7]
        t0 = t0 + a[i + 4] * s[i + 4]
        t1 = t1 + a[i + 5] * s[i + 5]
        t0 = t0 + a[i + 2] * s[i + 2]
        t1 = t1 + a[i + 3] * s[i + 3]
        acc0 = t0 + a[i] * s[i]
        acc1 = t1 + a[i + 1] * s[i + 1]
        i += 8
    while i < n:
        acc0 = acc0 + a[i] * s[i]
        if i + 1 < n:
            acc1 = acc1 + a[i + 1] * s[i + 1]
        else:
            acc1 = acc1 + 0.0 * 0.0
        i += 2
    return 0.0 + (acc0 + acc1)


@kernel
def einsum_check(mats, sig, out):
    """``np.einsum("kal,mkl->mka", mats, sig)`` for sig (1, k, l) by :func:`_dot_einsum`."""
    for kk in range(mats.shape[0]):
        for a in range(mats.shape[1]):
            out[0, kk, a] = _dot_einsum(mats[kk, a], sig[0, kk], mats.shape[2])


#: intervals per chunk of run_map: its scratch arrays stay small (cache, no fresh pages)
CHUNK = 256


@kernel
def _boundary_sums(gam, lam_out, g, p, L, start, offset, i0, i1, bh, bt, yh, yt):
    """Stencil sums of the boundary intervals (mi < i0 into bh/yh, mi >= i1 into bt/yt) as
    np.einsum sums them (:func:`_dot_einsum`); the stencil samples as ``_SampleMap.sigma``."""
    m = start.size
    k, nd, na = gam.shape[1], gam.shape[2], lam_out.shape[2]
    lp = L * p
    sg = np.empty(lp)
    for mi in range(m):
        if i0 <= mi < i1:
            continue
        om, sm = offset[mi], start[mi]
        for kk in range(k):
            for l in range(L):
                for c in range(p):
                    sg[l * p + c] = g[sm + l, kk, c]
            for r in range(nd):
                v = _dot_einsum(gam[om, kk, r], sg, lp)
                if mi < i0:
                    bh[kk, r, mi] = v
                else:
                    bt[kk, r, mi - i1] = v
            for q in range(na):
                v = _dot_einsum(lam_out[om, kk, q], sg, lp)
                if mi < i0:
                    yh[kk, q, mi] = v
                else:
                    yt[kk, q, mi - i1] = v


@kernel
def run_map(modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p, x_first, g, s_first,
            i0, i1, bnd, start, offset, bh, bt, yh, yt, x_next, y, cur):
    """x_next (nd, m, k), y (n_alg, m, k) (the caller's (m, k, .) transposed: per component one
    contiguous (m, k) block); ``cur`` (k, nd) enters as the state, leaves as the new state.

    Intervals i0..i1-1 are interior (stencil offset L/2 - 1, start s_first + j): their stencil
    sums are computed here in np.convolve's order (:func:`_stencil`, on the active channels of
    g (n, k, p) copied per DoF and channel into contiguous rows).  The boundary intervals' sums
    come in bh/yh (k, ., i0: intervals before i0) and bt/yt (k, ., m - i1: from i1 on), filled
    by the reference's einsum, or with ``bnd`` computed here as the einsum sums them
    (:func:`_boundary_sums`, stencils ``start``/``offset``).  Then the recursion, each value in
    the reference's order.  Chunks of :data:`CHUNK` intervals, the state carried over."""
    m = x_next.shape[1]
    k, nd = gam.shape[1], gam.shape[2]
    na = lam_out.shape[2]
    L = gam.shape[3] // p
    o = L // 2 - 1
    nc = active.size
    if bnd:
        _boundary_sums(gam, lam_out, g, p, L, start, offset, i0, i1, bh, bt, yh, yt)
    nb = min(CHUNK, m)
    b = np.empty((k, nd, nb))
    yl = np.empty((k, na, nb))
    gt = np.empty((k, nc, nb + L - 1))
    zc = np.empty((k, nd, nb), dtype=cur.dtype)
    xs = np.empty((nd, nb + 1))
    ys = np.empty(nb)
    x = np.empty(nd)
    for c0 in range(0, m, CHUNK):
        n = min(CHUNK, m - c0)
        ja, jb = max(i0, c0) - c0, min(i1, c0 + n) - c0
        for j in range(min(ja, n)):       # boundary intervals before i0
            for kk in range(k):
                for r in range(nd):
                    b[kk, r, j] = bh[kk, r, c0 + j]
                for q in range(na):
                    yl[kk, q, j] = yh[kk, q, c0 + j]
        for j in range(max(jb, 0), n):    # and from i1 on
            for kk in range(k):
                for r in range(nd):
                    b[kk, r, j] = bt[kk, r, c0 + j - i1]
                for q in range(na):
                    yl[kk, q, j] = yt[kk, q, c0 + j - i1]
        if jb > ja:     # interior intervals of the chunk: columns ja..jb-1
            s0 = s_first + c0 + ja - i0
            if s0 < 0:          # (never) - lets the compiler drop negative-index handling
                return
            nt = jb - ja + L - 1
            for kk in range(k):
                for ic in range(nc):
                    c = active[ic]
                    for t in range(nt):
                        gt[kk, ic, t] = g[s0 + t, kk, c]
            for kk in range(k):
                for r in range(nd):
                    _stencil(gt, kk, gam, active, L, p, o, r, jb - ja, b, ja)
                for q in range(na):
                    _stencil(gt, kk, lam_out, active, L, p, o, q, jb - ja, yl, ja)
        if modal and nd == 2:
            # the modal 2x2 map in three passes: c = V^-1 b (vectorised over the intervals), the
            # recursion z = lam z + c (three DoF's six modes together: independent chains),
            # x = V z and y = Pi x_prev + yl per DoF
            for kk in range(k):
                vi00, vi01 = vinv[kk, 0, 0], vinv[kk, 0, 1]
                vi10, vi11 = vinv[kk, 1, 0], vinv[kk, 1, 1]
                for j in range(n):
                    ca0 = vi00 * b[kk, 0, j]
                    zc[kk, 0, j] = ca0 + vi01 * b[kk, 1, j]
                for j in range(n):
                    ca1 = vi10 * b[kk, 0, j]
                    zc[kk, 1, j] = ca1 + vi11 * b[kk, 1, j]
            for k3 in range(k // 3):
                kk = 3 * k3
                l0, l1, l2, l3, l4, l5 = (lam[kk, 0], lam[kk, 1], lam[kk + 1, 0], lam[kk + 1, 1],
                                          lam[kk + 2, 0], lam[kk + 2, 1])
                z0, z1, z2, z3, z4, z5 = (cur[kk, 0], cur[kk, 1], cur[kk + 1, 0], cur[kk + 1, 1],
                                          cur[kk + 2, 0], cur[kk + 2, 1])
                for j in range(n):
                    z0 = l0 * z0 + zc[kk, 0, j]
                    z1 = l1 * z1 + zc[kk, 1, j]
                    z2 = l2 * z2 + zc[kk + 1, 0, j]
                    z3 = l3 * z3 + zc[kk + 1, 1, j]
                    z4 = l4 * z4 + zc[kk + 2, 0, j]
                    z5 = l5 * z5 + zc[kk + 2, 1, j]
                    zc[kk, 0, j] = z0
                    zc[kk, 1, j] = z1
                    zc[kk + 1, 0, j] = z2
                    zc[kk + 1, 1, j] = z3
                    zc[kk + 2, 0, j] = z4
                    zc[kk + 2, 1, j] = z5
                cur[kk, 0], cur[kk, 1], cur[kk + 1, 0], cur[kk + 1, 1] = z0, z1, z2, z3
                cur[kk + 2, 0], cur[kk + 2, 1] = z4, z5
            for kk in range(3 * (k // 3), k):
                l0, l1 = lam[kk, 0], lam[kk, 1]
                z0, z1 = cur[kk, 0], cur[kk, 1]
                for j in range(n):
                    z0 = l0 * z0 + zc[kk, 0, j]
                    z1 = l1 * z1 + zc[kk, 1, j]
                    zc[kk, 0, j] = z0
                    zc[kk, 1, j] = z1
                cur[kk, 0], cur[kk, 1] = z0, z1
            for kk in range(k):
                v00, v01, v10, v11 = vec[kk, 0, 0], vec[kk, 0, 1], vec[kk, 1, 0], vec[kk, 1, 1]
                if c0 == 0:
                    xs[0, 0], xs[1, 0] = x_first[kk, 0], x_first[kk, 1]
                else:
                    xs[0, 0], xs[1, 0] = x_next[0, c0 - 1, kk], x_next[1, c0 - 1, kk]
                for j in range(n):      # x = V z (vectorised), xs[:, j + 1]
                    xa = v00 * zc[kk, 0, j]
                    xs[0, j + 1] = (xa + v01 * zc[kk, 1, j]).real
                for j in range(n):
                    xb = v10 * zc[kk, 0, j]
                    xs[1, j + 1] = (xb + v11 * zc[kk, 1, j]).real
                for q in range(na):     # y = Pi x_prev + yl (vectorised)
                    p0, p1 = pi[kk, q, 0], pi[kk, q, 1]
                    for j in range(n):
                        acc = p0 * xs[0, j]
                        acc = acc + p1 * xs[1, j]
                        ys[j] = acc + yl[kk, q, j]
                    for j in range(n):
                        y[q, c0 + j, kk] = ys[j]
                for j in range(n):
                    x_next[0, c0 + j, kk] = xs[0, j + 1]
                    x_next[1, c0 + j, kk] = xs[1, j + 1]
            continue
        for j in range(n):
            mi = c0 + j
            for kk in range(k):
                if modal:
                    for a in range(nd):
                        ca = vinv[kk, a, 0] * b[kk, 0, j]
                        for r in range(1, nd):
                            ca = ca + vinv[kk, a, r] * b[kk, r, j]
                        cur[kk, a] = lam[kk, a] * cur[kk, a] + ca
                    for a in range(nd):
                        xa = vec[kk, a, 0] * cur[kk, 0]
                        for r in range(1, nd):
                            xa = xa + vec[kk, a, r] * cur[kk, r]
                        x[a] = xa.real
                else:
                    for a in range(nd):
                        xa = phi_s[kk, a, 0] * cur[kk, 0]
                        for r in range(1, nd):
                            xa = xa + phi_s[kk, a, r] * cur[kk, r]
                        x[a] = (xa + b[kk, a, j]).real
                    for a in range(nd):
                        cur[kk, a] = x[a]
                for q in range(na):
                    if nd > 0:
                        if mi == 0:
                            acc = pi[kk, q, 0] * x_first[kk, 0]
                            for r in range(1, nd):
                                acc = acc + pi[kk, q, r] * x_first[kk, r]
                        else:
                            acc = pi[kk, q, 0] * x_next[0, mi - 1, kk]
                            for r in range(1, nd):
                                acc = acc + pi[kk, q, r] * x_next[r, mi - 1, kk]
                    else:
                        acc = 0.0
                    y[q, mi, kk] = acc + yl[kk, q, j]
                for a in range(nd):
                    x_next[a, mi, kk] = x[a]


@_njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
def dae_forcing(coef, q, v, a, w, out):
    """``diagonal._dae_forcing`` into ``out`` (n, k, 3): coef (4, k) = k_body, d_body, mass,
    hub_mass; the same expressions in the same order (numpy's elementwise operations).  numpy's
    error model (the divisors are validated > 0): no zero-division branch in the loop."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            kb, db, ms, hm = coef[0, j], coef[1, j], coef[2, j], coef[3, j]
            out[i, j, 0] = 0.0
            out[i, j, 1] = (kb * q[i, j] + db * v[i, j]) / ms
            out[i, j, 2] = ((-kb) * q[i, j] - db * v[i, j] + hm * a[i, j] - w[i, j]) / db


@kernel
def initial_road(coef, dw, h, q_r0, v_r0, a_r, w, x, u0):
    """``diagonal.SurrogateInverter._initial_road`` into ``u0`` (k,): coef (5, k) = k_body,
    d_body, mass, hub_mass, k_road; dw the derivative weights (L,), a_r and w (L, k), x (k, 2)
    = (qB, vB) at t0.  numpy's operations in its order: elementwise, and the sums over the
    stencil (``add.reduce`` over axis 0) from the first row on, row by row."""
    L = dw.size
    for j in range(q_r0.size):
        kb, db, ms, hm, ku = coef[0, j], coef[1, j], coef[2, j], coef[3, j], coef[4, j]
        w_dot = (dw[0] / h) * w[0, j]
        jerk = (dw[0] / h) * a_r[0, j]
        for i in range(1, L):
            w_dot = w_dot + (dw[i] / h) * w[i, j]
            jerk = jerk + (dw[i] / h) * a_r[i, j]
        q0, v0 = x[j, 0], x[j, 1]
        a_b0 = a_r[0, j] + ((w_dot - hm * jerk) - kb * (v0 - v_r0[j])) / db
        u0[j] = q0 + ((ms * a_b0 - kb * (q_r0[j] - q0)) - db * (v_r0[j] - v0)) / ku


@kernel
def _bad_count(x):
    """Number of non-finite values of a C-contiguous array (x - x is 0 exactly for finite x;
    an integer sum, so the loop vectorises)."""
    f = x.ravel()
    s = 0
    for i in range(f.size):
        s += np.int64(not (f[i] - f[i] == 0.0))
    return s


@kernel
def all_finite(q, v, a, w):
    """True if every value of the four C-contiguous (m, k) arrays is finite."""
    return _bad_count(q) + _bad_count(v) + _bad_count(a) + _bad_count(w) == 0


ENTRIES = (run_map, dae_forcing, einsum_check, all_finite, initial_road)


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


_NO_INTERVALS = np.zeros(0, dtype=np.int64)
_model_ok = None


def _einsum_model():
    """True if :func:`_dot_einsum` sums as np.einsum does here (numpy's SIMD build: checked once
    on random operands of the surrogate maps' shapes, with zeros as the inactive channels
    have); otherwise the boundary intervals go through np.einsum itself."""
    global _model_ok
    if _model_ok is None:
        rng = np.random.default_rng(12)
        ok = True
        for t in range(200):
            k, rows, lp = 6, 1 + t % 3, 3 * (2 + 2 * (t % 5))
            mats = rng.standard_normal((k, rows, lp)) * 10.0 ** rng.integers(-8, 8, (k, rows, 1))
            sig = rng.standard_normal((1, k, lp))
            if t % 2:
                sig[..., 0::3] = 0.0
            got = np.empty((1, k, rows))
            einsum_check(mats, sig, got)
            if not np.array_equal(got, np.einsum("kal,mkl->mka", mats, sig)):
                ok = False
                break
        _model_ok = ok
    return _model_ok


def _boundary(smap, g, start, offset, rest, i0, i1, bh, bt, yh, yt):
    """The boundary intervals ``rest`` through the reference's einsum (``_SampleMap.apply``):
    the same stencil samples (``sigma``), one einsum per stencil offset on operands of the same
    shapes and values, so the same bits; into bh/yh (intervals < i0) and bt/yt (>= i1)."""
    orr = offset[rest]
    sig = smap.sigma(g, start[rest])
    na = yh.shape[1]
    for o in np.unique(orr):
        sel = np.flatnonzero(orr == o)
        s = sig[sel]
        e = np.einsum("kal,mkl->mka", smap.gam[o], s)
        ey = np.einsum("kal,mkl->mka", smap.lam_out[o], s) if na else None
        for n, row in enumerate(rest[sel].tolist()):
            tb, ty, col = (bh, yh, row) if row < i0 else (bt, yt, row - i1)
            tb[:, :, col] = e[n]
            if na:
                ty[:, :, col] = ey[n]


def run(smap, state, x_first, g, start, offset):
    """``_SampleMap.run`` compiled, bit-identical to the reference: (x_next, y_alg, new state),
    None for an empty window. The interior intervals' stencil sums (the reference's FIR from
    ``smap.fir_min`` of them on: any window that has one) are computed in np.convolve's order,
    the boundary ones as the reference's einsum sums them; the recursion as the reference's
    per-sample loop (short windows) or lfilter, the same arithmetic in the same order."""
    m = int(np.size(start))
    if m == 0:
        return None
    modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p, dt = _arrays(smap)
    k, nd, na = gam.shape[1], gam.shape[2], lam_out.shape[2]
    it = smap.interior
    bnd = False
    if offset[0] == it and offset[-1] == it and smap.fir_min <= m:
        i0, i1 = 0, m       # a streamed window: interior only (the reference's run: inner[0]..inner[-1])
        bh = bt = _no_sums(k, nd)
        yh = yt = _no_sums(k, na)
    else:
        inner = np.flatnonzero(offset == it)
        if inner.size >= smap.fir_min and inner.size:
            i0, i1 = int(inner[0]), int(inner[-1]) + 1
        else:     # no interior interval: every stencil sum by the reference's einsum
            i0 = i1 = 0
        bh, bt = np.empty((k, nd, i0)), np.empty((k, nd, m - i1))
        yh, yt = np.empty((k, na, i0)), np.empty((k, na, m - i1))
        rest = (np.arange(i1, m) if i0 == 0 else np.arange(i0) if i1 == m else
                np.concatenate([np.arange(i0), np.arange(i1, m)]))
        if rest.size:
            orr = offset[rest]
            if _einsum_model() and len(set(orr.tolist())) == orr.size:
                bnd = True      # each offset once (always, for _SampleMap.stencil): in the kernel
            else:
                _boundary(smap, g, start, offset, rest, i0, i1, bh, bt, yh, yt)
    cur = np.array(state, dtype=dt)
    x_next = np.empty((nd, m, k))
    y = np.empty((na, m, k))
    s_first = int(start[i0]) if i1 > i0 else 0
    if bnd:
        start, offset = (np.ascontiguousarray(a, dtype=np.int64) for a in (start, offset))
    else:
        start = offset = _NO_INTERVALS
    run_map(modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p,
            np.ascontiguousarray(x_first, dtype=float), np.ascontiguousarray(g, dtype=float),
            s_first, i0, i1, bnd, start, offset, bh, bt, yh, yt, x_next, y, cur)
    # (m, k, .) views: x_next[:, :, j] and y[:, :, j] are contiguous (m, k) blocks
    return x_next.transpose(1, 2, 0), y.transpose(1, 2, 0), cur


def run_range(smap, state, x_first, g, g0, first, stop, n_total, lead=0):
    """:func:`run` for the intervals ``first..stop-1`` of a grid of ``n_total`` samples with
    the stencils of ``_SampleMap.stencil`` (g from sample ``g0`` on): the interior run and the
    boundary intervals found by integer arithmetic instead of the stencil arrays (issue 12: the
    inverter's push), the same kernel call with the same operands, so the same bits as
    ``run(smap, state, x_first, g, *smap.stencil(first, stop, n_total))`` shifted by g0.  None
    where that path is not the kernel's own (no boundary model: the caller runs :func:`run`).
    ``lead`` = 1 (one algebraic output): y gets one more row in front, left for the caller
    (the inverter's u(t0): no concatenation of the window's output)."""
    m = stop - first
    if m <= 0:
        return None
    a = smap.__dict__.get("_kernel_arrays")
    if a is None:
        a = _arrays(smap)
    modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p, dt = a
    k, nd, na = gam.shape[1], gam.shape[2], lam_out.shape[2]
    it, L = smap.interior, smap.L
    # interval j is interior (offset == it) iff 0 <= j - it <= n_total - L
    klo, khi = max(first, it), min(stop, n_total - L + it + 1)
    if khi > klo and khi - klo >= smap.fir_min:
        i0, i1 = klo - first, khi - first
        s_first = klo - it - g0
    else:
        i0 = i1 = 0
        s_first = 0
    if i0 == 0 and i1 == m:
        bh = bt = _no_sums(k, nd)
        yh = yt = _no_sums(k, na)
        bnd = False
        start = offset = _NO_INTERVALS
    else:
        if not _einsum_model():
            return None
        bnd = True
        bh = np.empty((k, nd, i0)) if i0 else _no_sums(k, nd)
        yh = np.empty((k, na, i0)) if i0 else _no_sums(k, na)
        bt = np.empty((k, nd, m - i1)) if i1 < m else _no_sums(k, nd)
        yt = np.empty((k, na, m - i1)) if i1 < m else _no_sums(k, na)
        start = np.empty(m, dtype=np.int64)      # read by the kernel at the boundary only
        offset = np.empty(m, dtype=np.int64)
        hi = n_total - L
        for mi in (*range(i0), *range(i1, m)):
            j = first + mi
            s = min(max(j - it, 0), hi)
            start[mi] = s - g0
            offset[mi] = j - s
    cur = np.array(state, dtype=dt)
    x_next = np.empty((nd, m, k))
    if lead and na == 1:    # (1, m, k) slice of (1, 1 + m, k): C-contiguous, same specialisation
        yf = np.empty((1, 1 + m, k))
        y = yf[:, 1:]
    else:
        yf = y = np.empty((na, m, k))
    run_map(modal, lam, vec, vinv, phi_s, pi, gam, lam_out, active, p,
            np.ascontiguousarray(x_first, dtype=float), np.ascontiguousarray(g, dtype=float),
            s_first, i0, i1, bnd, start, offset, bh, bt, yh, yt, x_next, y, cur)
    return x_next.transpose(1, 2, 0), yf.transpose(1, 2, 0), cur


_EMPTY = {}


def _no_sums(k, rows):
    """A shared empty (k, rows, 0) array (no boundary intervals); read by the kernel only."""
    a = _EMPTY.get((k, rows))
    if a is None:
        a = _EMPTY[(k, rows)] = np.empty((k, rows, 0))
    return a


def warm():
    """Compile (or load) the kernels: run_map for the real and the complex modal form and the
    plain one (the inversion DAE with its algebraic output, the forward ODE without)."""
    k, nd, L, p = 6, 2, 8, 3
    phi = np.zeros((k, nd, nd))
    g = np.zeros((L + 4, k, p))
    x0 = np.zeros((k, nd))
    st = np.zeros(3, dtype=np.int64)
    for na, act in ((1, np.array([1, 2], dtype=np.int64)), (0, np.array([1], dtype=np.int64))):
        gam, lo = np.zeros((L - 1, k, nd, L * p)), np.zeros((L - 1, k, na, L * p))
        pi = np.zeros((k, na, nd))
        for dt, modal in ((np.complex128, True), (np.float64, True), (np.float64, False)):
            cur = np.zeros((k, nd), dtype=dt)
            run_map(modal, np.zeros((k, nd), dtype=dt), np.zeros((k, nd, nd), dtype=dt),
                    np.zeros((k, nd, nd), dtype=dt), phi, pi, gam, lo, act, p, x0, g, 0, 1, 2,
                    True, st, st, np.zeros((k, nd, 1)), np.zeros((k, nd, 1)),
                    np.zeros((k, na, 1)), np.zeros((k, na, 1)), np.empty((nd, 3, k)),
                    np.empty((na, 3, k)), cur)
    _einsum_model()                    # compiles einsum_check
    coef = np.ones((5, k))
    coef.setflags(write=False)         # as diagonal._forcing_coef shares it
    dae_forcing(coef, x0, x0, x0, x0, np.empty((k, nd, 3)))
    all_finite(x0, x0, x0, x0)
    dw = np.ones(L)
    dw.setflags(write=False)           # as diagonal._derivative_weights caches it
    coef5 = np.ones((5, k))
    coef5.setflags(write=False)
    initial_road(coef5, dw, 1e-3, x0[:, 0].copy(), x0[:, 0].copy(), np.zeros((L, k)),
                 np.zeros((L, k)), x0, np.empty(k))


#: the AOT build's variants of each kernel (_aot.py codes): warm()'s specialisations
AOT = {
    "run_map": [
        "b1,c16[2C],c16[3C],c16[3C],f8[3C],f8[3C],f8[4C],f8[4C],i8[1C],i8,f8[2C],f8[3C],i8,i8,"
         "i8,b1,i8[1C],i8[1C],f8[3C],f8[3C],f8[3C],f8[3C],f8[3C],f8[3C],c16[2C]",
        "b1,f8[2C],f8[3C],f8[3C],f8[3C],f8[3C],f8[4C],f8[4C],i8[1C],i8,f8[2C],f8[3C],i8,i8,i8,"
         "b1,i8[1C],i8[1C],f8[3C],f8[3C],f8[3C],f8[3C],f8[3C],f8[3C],f8[2C]",
    ],
    "dae_forcing": [
        "f8[2C],f8[2C],f8[2C],f8[2C],f8[2C],f8[3C]",
    ],
    "einsum_check": [
        "f8[3C],f8[3C],f8[3C]",
    ],
    "all_finite": [
        "f8[2C],f8[2C],f8[2C],f8[2C]",
    ],
    "initial_road": [
        "f8[2C],f8[1C],f8,f8[1C],f8[1C],f8[2C],f8[2C],f8[2C],f8[1C]",
    ],
}
bind(globals())
