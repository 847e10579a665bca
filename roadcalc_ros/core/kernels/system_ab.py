"""System AB with the diagonal surrogate (``core/coupled.py``) as numba kernels.

:func:`_f_ab` repeats ``simulate_coupled``'s scalar stage function ``f_fast`` (eq. 46 solved
exactly per wheel, eq. 45), :func:`ab_run` the RK4 driver ``integrate_ab``, operation for
operation, so the result is bit-identical to the reference path.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .system_a import _f_aug, pack_vehicle, step1_setup


@kernel
def _f_ab(k2, z, uk, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, full, out, Wk, Qk, Vk, Ak, wz,
          cw, wt):
    """zdot (na + 48) of AB into ``out``; with ``full`` also the wrench, spindle pos, vel, acc
    (4, 6) of the sample (coupled.simulate_coupled.f_fast)."""
    (sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs, Ki, stab) = A
    _f_aug(k2, z[:na], wz, sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs, Ki,
           stab, cw, wt, out)                       # zero spindle load
    q = np.empty(6)
    v = np.empty(6)
    a0 = np.empty(6)
    c = np.empty(6)
    for j in range(4):
        i3 = 3 * j
        phi, th, psi = z[18 + i3], z[19 + i3], z[20 + i3]
        ox, oy, oz = z[48 + i3], z[49 + i3], z[50 + i3]
        sf, cf, st, ct, sp, cp = (math.sin(phi), math.cos(phi), math.sin(th), math.cos(th),
                                  math.sin(psi), math.cos(psi))
        tt = st / ct
        r00, r01, r02 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
        r10, r11, r12 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
        r20, r21, r22 = -st, ct * sf, ct * cf
        sw = oy * sf + oz * cf
        thd = oy * cf - oz * sf
        phid = ox + sw * tt
        q[0], q[1], q[2], q[3], q[4], q[5] = z[3 + i3], z[4 + i3], z[5 + i3], phi, th + z[60 + j], psi
        v[0], v[1], v[2] = z[33 + i3], z[34 + i3], z[35 + i3]
        v[3], v[4], v[5] = phid, thd + z[64 + j], sw / ct
        wdx, wdy, wdz = out[48 + i3], out[49 + i3], out[50 + i3]
        sd = wdy * sf + wdz * cf + phid * thd
        a0[0], a0[1], a0[2] = out[33 + i3], out[34 + i3], out[35 + i3]
        a0[3] = wdx + sd * tt + sw * thd / (ct * ct)
        a0[4] = wdy * cf - wdz * sf - phid * sw + out[64 + j]
        a0[5] = sd / ct + sw * tt * thd / ct
        Ix, Iz = Ic[j, 0], Ic[j, 2]
        Isj = Is[j]
        m_u = mu[j]
        e02, e12, e22 = cf * tt / Iz, -sf / Iz, cf / (ct * Iz)
        g00, g01, g02 = r00 / Ix + e02 * r02, r10 / Ix + e02 * r12, r20 / Ix + e02 * r22
        g10, g11, g12 = r01 / Isj + e12 * r02, r11 / Isj + e12 * r12, r21 / Isj + e12 * r22
        g20, g21, g22 = e22 * r02, e22 * r12, e22 * r22
        o = na + 6 * j
        for i in range(6):
            c[i] = (-KB[j, i] * (q[i] - z[o + i]) - DB[j, i] * (v[i] - z[24 + o + i])
                    + Mt[j, i] * a0[i])
        w0 = c[0] / (1.0 - Mt[j, 0] / m_u)
        w1 = c[1] / (1.0 - Mt[j, 1] / m_u)
        w2 = c[2] / (1.0 - Mt[j, 2] / m_u)
        m3, m4, m5 = Mt[j, 3], Mt[j, 4], Mt[j, 5]
        a00, a01, a02 = 1.0 - m3 * g00, -m3 * g01, -m3 * g02
        a10, a11, a12 = -m4 * g10, 1.0 - m4 * g11, -m4 * g12
        a20, a21, a22 = -m5 * g20, -m5 * g21, 1.0 - m5 * g22
        c3, c4, c5 = c[3], c[4], c[5]
        det = (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
               + a02 * (a10 * a21 - a11 * a20))
        w3 = (c3 * (a11 * a22 - a12 * a21) - a01 * (c4 * a22 - a12 * c5)
              + a02 * (c4 * a21 - a11 * c5)) / det
        w4 = (a00 * (c4 * a22 - a12 * c5) - c3 * (a10 * a22 - a12 * a20)
              + a02 * (a10 * c5 - c4 * a20)) / det
        w5 = (a00 * (a11 * c5 - c4 * a21) - a01 * (a10 * c5 - c4 * a20)
              + c3 * (a10 * a21 - a11 * a20)) / det
        out[33 + i3] += w0 / m_u
        out[34 + i3] += w1 / m_u
        out[35 + i3] += w2 / m_u
        mtx = r00 * w3 + r10 * w4 + r20 * w5
        mty = r01 * w3 + r11 * w4 + r21 * w5
        mtz = r02 * w3 + r12 * w4 + r22 * w5
        out[48 + i3] += mtx / Ix
        out[50 + i3] += mtz / Iz
        out[64 + j] += mty / Isj
        for i in range(6):
            qb, vb = z[o + i], z[24 + o + i]
            out[o + i] = vb
            out[24 + o + i] = (KB[j, i] * (q[i] - qb) + DB[j, i] * (v[i] - vb)
                               - KU[j, i] * (qb - uk[j, i])) / MB[j, i]
        if full:
            Wk[j, 0], Wk[j, 1], Wk[j, 2], Wk[j, 3], Wk[j, 4], Wk[j, 5] = w0, w1, w2, w3, w4, w5
            for i in range(6):
                Qk[j, i] = q[i]
                Vk[j, i] = v[i]
            Ak[j, 0] = a0[0] + w0 / m_u
            Ak[j, 1] = a0[1] + w1 / m_u
            Ak[j, 2] = a0[2] + w2 / m_u
            Ak[j, 3] = a0[3] + g00 * w3 + g01 * w4 + g02 * w5
            Ak[j, 4] = a0[4] + g10 * w3 + g11 * w4 + g12 * w5
            Ak[j, 5] = a0[5] + g20 * w3 + g21 * w4 + g22 * w5


@kernel
def ab_run(z, k_lo, k_hi, n, S, hs, us, UI, sel, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is,
           W, P, V, Acc, QB, VB):
    """integrate_ab's loop for samples k_lo..k_hi-1 (z updated in place).  ``sel[i, s]`` says
    where u of substep i's stage s (start, mid, end) comes from: -1 us[k], -2 us[k + 1], else
    UI[sel, k].  Returns -1, or the sample k after which the state is not finite."""
    nz = z.size
    k1 = np.empty(nz)
    k2_ = np.empty(nz)
    k3 = np.empty(nz)
    k4 = np.empty(nz)
    zt = np.empty(nz)
    wz = np.zeros((4, 6))
    cw = np.zeros(6)
    wt = np.zeros(4)
    dummy = np.empty((4, 6))
    a = 0.5 * hs
    b = hs / 6.0
    for k in range(k_lo, k_hi):
        _f_ab(2 * S * k, z, us[k], na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, True, k1, W[k], P[k],
              V[k], Acc[k], wz, cw, wt)
        for jj in range(4):
            for i in range(6):
                QB[k, jj, i] = z[na + 6 * jj + i]
                VB[k, jj, i] = z[na + 24 + 6 * jj + i]
        if k == n - 1:
            break
        for i in range(S):
            j2 = 2 * (S * k + i)
            if i:
                s0 = sel[i, 0]
                u0 = us[k] if s0 == -1 else (us[k + 1] if s0 == -2 else UI[s0, k])
                _f_ab(j2, z, u0, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, False, k1, dummy,
                      dummy, dummy, dummy, wz, cw, wt)
            s1 = sel[i, 1]
            um = us[k] if s1 == -1 else (us[k + 1] if s1 == -2 else UI[s1, k])
            s2 = sel[i, 2]
            ue = us[k] if s2 == -1 else (us[k + 1] if s2 == -2 else UI[s2, k])
            for q in range(nz):
                zt[q] = z[q] + a * k1[q]
            _f_ab(j2 + 1, zt, um, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, False, k2_, dummy,
                  dummy, dummy, dummy, wz, cw, wt)
            for q in range(nz):
                zt[q] = z[q] + a * k2_[q]
            _f_ab(j2 + 1, zt, um, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, False, k3, dummy,
                  dummy, dummy, dummy, wz, cw, wt)
            for q in range(nz):
                zt[q] = z[q] + hs * k3[q]
            _f_ab(j2 + 2, zt, ue, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, False, k4, dummy,
                  dummy, dummy, dummy, wz, cw, wt)
            for q in range(nz):
                z[q] = z[q] + b * (k1[q] + 2.0 * k2_[q] + 2.0 * k3[q] + k4[q])
        for q in range(nz):
            if not math.isfinite(z[q]):
                return k
    return -1


ENTRIES = (ab_run,)


def simulate(model, s1, mats, t, h, u, z0, n_a, n_state, substeps, stencil, progress, name,
             CoupledResult, _interpolate):
    """The compiled twin of ``integrate_ab`` with simulate_coupled's scalar stage function;
    returns a ``CoupledResult``, or None when the reference path must run (callable
    references).  ``_interpolate`` is coupled's midpoint interpolation of u."""
    if s1 is not None:
        args = step1_setup(s1)
        if args is None:
            return None
    else:
        sc, r0, wp = pack_vehicle(model)
        z6, z4, z1 = np.zeros(6), np.zeros(4), np.zeros((1, 12))
        args = (sc, r0, wp, False, z6, z6, z1, True, False, z4, z4, z4, np.zeros((1, 8)))
    n = t.size
    S = int(substeps)
    thetas = sorted({(i + c) / S for i in range(S) for c in (0.0, 0.5, 1.0)} - {0.0, 1.0})
    index = {th: m for m, th in enumerate(thetas)}
    us = np.ascontiguousarray(u.transpose(1, 0, 2))
    UI = np.empty((max(len(thetas), 1), max(n - 1, 1), 4, 6))
    for m, th in enumerate(thetas):
        UI[m] = _interpolate(u, int(stencil), th)
    sel = np.empty((S, 3), dtype=np.int64)
    for i in range(S):
        for s, th in enumerate((i / S, (i + 0.5) / S, (i + 1.0) / S)):
            sel[i, s] = -1 if th == 0.0 else (-2 if th == 1.0 else index[th])
    KB, DB, KU, MB, Mt = (np.ascontiguousarray(a, dtype=float) for a in mats)
    mu = np.ascontiguousarray(model.m_u, dtype=float)
    Ic = np.ascontiguousarray(model.I[1:], dtype=float)
    Is = np.ascontiguousarray(model.I_s, dtype=float)
    z = np.array(z0, dtype=float)
    W, P, V, A, QB, VB = (np.empty((n, 4, 6)) for _ in range(6))
    sr = max(1, (n - 1) // 20)
    k_lo = 0
    while k_lo < n:
        k_hi = n if progress is None else min(n, (k_lo // sr + 1) * sr)
        bad = ab_run(z, k_lo, k_hi, n, S, float(h) / S, us, UI, sel, int(n_a), args, KB, DB, KU,
                     MB, Mt, mu, Ic, Is, W, P, V, A, QB, VB)
        if bad >= 0:
            raise FloatingPointError(f"{name}: state not finite at t = {t[bad + 1]:.4f} s")
        if progress is not None and k_hi < n and k_hi % sr == 0:
            progress(k_hi / (n - 1))
        k_lo = k_hi
    tr = lambda a: np.ascontiguousarray(a.transpose(1, 0, 2))   # noqa: E731
    return CoupledResult(t=t, wrench=tr(W), pos=tr(P), vel=tr(V), acc=tr(A), q_b=tr(QB),
                         v_b=tr(VB), x_final=z[:n_state].copy())


def warm():
    """Compile (or load) :func:`ab_run` with the argument types of real calls."""
    sc, r0, wp = np.ones(10), np.zeros((4, 3)), np.ones((4, 25))
    v6, v4 = np.ones(6), np.ones(4)
    m = np.ones((4, 6))
    n = 4
    for na, spin, guide in ((69, False, False), (73, True, True)):
        args = (sc, r0, wp, guide, v6, v6, np.zeros((2 * n, 12)), False, spin, v4, v4, v4,
                np.zeros((2 * n, 8)))
        z = np.zeros(na + 48)
        out = [np.empty((n, 4, 6)) for _ in range(6)]
        ab_run(z, 0, n, n, 1, 1e-3, np.zeros((n, 4, 6)), np.zeros((1, n - 1, 4, 6)),
               np.array([[-1, 0, -2]], dtype=np.int64), na, args, m, m, m, m, 0.5 * m, v4,
               np.ones((4, 3)), v4, *out)
