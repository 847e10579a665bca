"""System AB (``core/method/coupled.py``) as numba kernels: the diagonal, the nonlinear and
the contact surrogate.

:func:`_f_ab` repeats ``simulate_coupled``'s scalar stage function ``f_fast`` (eq. 46 solved
exactly per wheel, eq. 45; with the nonlinear surrogate's progressive vertical road spring),
:func:`_f_ab_contact` its numpy stage function ``f`` with the contact surrogate's load and
state rate (``surrogates/contact.py``), :func:`ab_run` the RK4 driver ``integrate_ab``,
operation for operation, so the result is bit-identical to the reference path (the contact
surrogate's spindle acceleration output: to the rounding of numpy's matmul in ``load_gain``).
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import bind, fma as _fma, kernel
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


# layout of a wheel's row of the contact surrogate's parameters (coupled._kernel_law)
(_C_KB, _C_DB, _C_FLOOR, _C_C1, _C_C1SQ, _C_4C2, _C_R0, _C_RHO0, _C_DREFF, _C_BREFF, _C_FREFF,
 _C_FZ0, _C_VMIN, _C_KX0, _C_KX1, _C_KX2, _C_KY0, _C_KY1, _C_KY2, _C_CAMBER, _C_MXFY, _C_MXG,
 _C_ROLL, _C_OMEPS, _C_TRAIL, _C_TRAILN, _C_MZG, _C_TWIST, _C_T, _C_SIGK, _C_SIGA, _C_K0,
 _C_PROG, _C_LIFT, _C_MASS, _C_HUB) = range(36)
N_CONTACT = 36


@kernel
def _contact_wheel(P, qr, vr, qb, vb, u, load, rate):
    """One wheel of the contact surrogate (``surrogates/contact.py``): its load without the
    ``M~ aR`` term in road axes into ``load`` (``_load_state``: ``_kinematics``,
    ``_contact_load``, ``_to_road``) and the state rate ``(q_b', v_b')`` into ``rate`` (12,)
    (``_derivative``), operation for operation as the numpy functions."""
    kb, db = P[_C_KB], P[_C_DB]
    floor = P[_C_FLOOR]
    n_s = kb * (qb[2] - qr[2])
    n = n_s + db * (vb[2] - vr[2])
    n_c = n if not n < floor else floor                     # np.maximum(n, floor)
    f = n_s if not n_s < 0.0 else 0.0
    rho = 2.0 * f / (P[_C_C1] + math.sqrt(P[_C_C1SQ] + P[_C_4C2] * f))
    psi = qr[5]
    c, s = math.cos(psi), math.sin(psi)
    sx, sy = qb[4], qb[3]
    vx = c * vr[0] + s * vr[1] + sx * vr[2]
    vy = -s * vr[0] + c * vr[1] + sy * vr[2]
    om = -s * vr[3] + c * vr[4] + sy * vr[5]
    r0 = P[_C_R0]
    r_l = r0 - rho
    rho0 = P[_C_RHO0]
    rd = (rho if not rho < 0.0 else 0.0) / rho0
    r_e = r0 - rho0 * (P[_C_DREFF] * math.atan(P[_C_BREFF] * rd) + P[_C_FREFF] * rd)
    gam = -qr[3]
    avx = abs(vx)
    V = avx if not avx < P[_C_VMIN] else P[_C_VMIN]
    fz0 = P[_C_FZ0]
    dn = (n_c - fz0) / fz0
    ck = n_c * (P[_C_KX0] + P[_C_KX1] * dn + P[_C_KX2] * dn * dn)
    ca = n_c * (P[_C_KY0] + P[_C_KY1] * dn + P[_C_KY2] * dn * dn)
    fxc = ck * qb[0]
    fyc = ca * qb[1] + P[_C_CAMBER] * n_c * gam
    h0 = fxc - n_c * qb[4]
    h1 = fyc - n_c * qb[3]
    h3 = (r_l + P[_C_MXFY] * n_c / fz0) * fyc + P[_C_MXG] * n_c * gam
    h4 = -r_l * fxc - P[_C_ROLL] * n_c * math.tanh(om / P[_C_OMEPS])
    h5 = (-P[_C_TRAIL] * (1.0 + P[_C_TRAILN] * dn) * fyc + P[_C_MZG] * n_c * gam
          + r_l * (qb[4] * fyc - qb[3] * fxc) + P[_C_TWIST] * (n_c / fz0) * qb[5])
    load[0] = c * h0 - s * h1
    load[1] = s * h0 + c * h1
    load[2] = n
    load[3] = c * h3 - s * h4
    load[4] = s * h3 + c * h4
    load[5] = h5
    T = P[_C_T]
    rate[0] = (-(vx - om * r_e) - V * qb[0] + V * u[0]) / P[_C_SIGK]
    rate[1] = (-vy - V * qb[1] + V * u[1]) / P[_C_SIGA]
    rate[2] = vb[2]
    rate[3] = (u[3] - qb[3]) / T
    rate[4] = (-u[4] - qb[4]) / T
    rate[5] = (u[5] - qb[5]) / T
    d = u[2] - qb[2]
    k0, cp = P[_C_K0], P[_C_PROG]
    if P[_C_LIFT] != 0.0:                 # NonlinearSurrogateParams.phi
        dp = d if not d < 0.0 else 0.0
        phi = k0 * dp * (1.0 + cp * dp)
    else:
        phi = k0 * d * (1.0 + cp * abs(d))
    for i in range(6):
        rate[6 + i] = 0.0
    rate[8] = (kb * (qr[2] - qb[2]) + db * (vr[2] - vb[2]) + phi) / P[_C_MASS]



@kernel
def _f_ab_np(kind, k2, z, uk, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, LAW, full, out, Wk, Qk,
             Vk, Ak, wz, cw, wt, lw, rw, M6, c6):
    """zdot of AB as coupled.simulate_coupled's numpy stage function ``f``, kind 1 the nonlinear
    surrogate's road force (``LAW`` (4, 3) ``k0, c, lift``), kind 2 the contact surrogate's
    ``load_state`` / ``body_rate`` (``LAW`` its parameters (4, N_CONTACT)).

    Operation for operation as numpy does it: ``_spindle_pos_vel`` / ``euler_accelerations``
    with ``tan``; ``load_gain``'s ``E D @ R_c^T`` as OpenBLAS's dgemm (one fused multiply-add
    per term, in order); eq. 46's ``(I - M~ G) V = c`` by LAPACK's dgesv (``np.linalg.solve``,
    the same OpenBLAS getrf/getrs; for the contact surrogate ``M~ = diag(0, 0, m~, 0, 0, 0)``
    makes it diagonal: ``V_z = c_z / (1 - m~ (1 / m_u))``, the others ``V = c``);
    ``_apply_load``'s einsum summing in order; the output ``a0 + G V`` as einsum's two-lane sum."""
    (sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs, Ki, stab) = A
    _f_aug(k2, z[:na], wz, sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs, Ki,
           stab, cw, wt, out)                       # zero spindle load
    q = np.empty(6)
    v = np.empty(6)
    a0 = np.empty(6)
    w = np.empty(6)
    G = np.zeros((6, 6))
    for j in range(4):
        i3 = 3 * j
        phi, th, psi = z[18 + i3], z[19 + i3], z[20 + i3]
        ox, oy, oz = z[48 + i3], z[49 + i3], z[50 + i3]
        sf, cf, st, ct, sp, cp = (math.sin(phi), math.cos(phi), math.sin(th), math.cos(th),
                                  math.sin(psi), math.cos(psi))
        tt = math.tan(th)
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
        iu = 1.0 / m_u
        o = na + 6 * j
        if kind == 1 or full:
            # load_gain: G = [I / m_u, 0; 0, E D @ R_c^T]
            e00, e02 = 1.0 / Ix, cf * tt / Iz
            e11, e12 = 1.0 / Isj, -sf / Iz
            e22 = cf / ct / Iz
            G[0, 0] = iu
            G[1, 1] = iu
            G[2, 2] = iu
            G[3, 3] = _fma(e02, r02, _fma(0.0, r01, e00 * r00))
            G[3, 4] = _fma(e02, r12, _fma(0.0, r11, e00 * r10))
            G[3, 5] = _fma(e02, r22, _fma(0.0, r21, e00 * r20))
            G[4, 3] = _fma(e12, r02, _fma(e11, r01, 0.0 * r00))
            G[4, 4] = _fma(e12, r12, _fma(e11, r11, 0.0 * r10))
            G[4, 5] = _fma(e12, r22, _fma(e11, r21, 0.0 * r20))
            G[5, 3] = _fma(e22, r02, _fma(0.0, r01, 0.0 * r00))
            G[5, 4] = _fma(e22, r12, _fma(0.0, r11, 0.0 * r10))
            G[5, 5] = _fma(e22, r22, _fma(0.0, r21, 0.0 * r20))
        if kind == 1:
            for i in range(6):
                c6[i] = (-KB[j, i] * (q[i] - z[o + i]) - DB[j, i] * (v[i] - z[o + 24 + i])
                         + Mt[j, i] * a0[i])
                for k in range(6):
                    M6[i, k] = (1.0 if i == k else 0.0) - Mt[j, i] * G[i, k]
            ws = np.linalg.solve(M6, c6)
            for i in range(6):
                w[i] = ws[i]
        else:
            _contact_wheel(LAW[j], q, v, z[o:o + 6], z[o + 24:o + 30], uk[j], lw, rw)
            for i in range(6):
                w[i] = (lw[i] + Mt[j, i] * a0[i]) / (1.0 - Mt[j, i] * (iu if i == 2 else 0.0))
        # _apply_load
        out[33 + i3] += w[0] / m_u
        out[34 + i3] += w[1] / m_u
        out[35 + i3] += w[2] / m_u
        mtx = r00 * w[3] + r10 * w[4] + r20 * w[5]
        mty = r01 * w[3] + r11 * w[4] + r21 * w[5]
        mtz = r02 * w[3] + r12 * w[4] + r22 * w[5]
        out[48 + i3] += mtx / Ix
        out[49 + i3] += 0.0
        out[50 + i3] += mtz / Iz
        out[64 + j] += mty / Isj
        if kind == 1:
            # eq. 45 with the road force: K_U (u - qB), in z phi(u_z - qB_z)
            for i in range(6):
                qb, vb = z[o + i], z[o + 24 + i]
                fu = KU[j, i] * (uk[j, i] - qb)
                if i == 2:
                    d = uk[j, 2] - qb
                    dp = (d if not d < 0.0 else 0.0) if LAW[j, 2] != 0.0 else d
                    fu = LAW[j, 0] * dp * (1.0 + LAW[j, 1] * abs(dp))
                out[o + i] = vb
                out[o + 24 + i] = (KB[j, i] * (q[i] - qb) + DB[j, i] * (v[i] - vb) + fu) / MB[j, i]
        else:
            for i in range(6):
                out[o + i] = rw[i]
                out[o + 24 + i] = rw[6 + i]
        if full:
            for i in range(6):
                Wk[j, i] = w[i]
                Qk[j, i] = q[i]
                Vk[j, i] = v[i]
                Ak[j, i] = a0[i] + (((G[i, 0] * w[0] + G[i, 2] * w[2]) + G[i, 4] * w[4])
                                    + ((G[i, 1] * w[1] + G[i, 3] * w[3]) + G[i, 5] * w[5]))


@kernel
def _stage(kind, k2, z, uk, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, LAW, full, out, Wk, Qk, Vk,
           Ak, wz, cw, wt, lw, rw, M6, c6):
    if kind == 0:
        _f_ab(k2, z, uk, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, full, out, Wk, Qk, Vk, Ak, wz,
              cw, wt)
    else:
        _f_ab_np(kind, k2, z, uk, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, LAW, full, out, Wk, Qk,
                 Vk, Ak, wz, cw, wt, lw, rw, M6, c6)


@kernel
def ab_run(z, k_lo, k_hi, n, S, hs, us, UI, sel, na, A, kind, KB, DB, KU, MB, Mt, mu, Ic, Is,
           NL, W, P, V, Acc, QB, VB):
    """integrate_ab's loop for samples k_lo..k_hi-1 (z updated in place).  ``sel[i, s]`` says
    where u of substep i's stage s (start, mid, end) comes from: -1 us[k], -2 us[k + 1], else
    UI[sel, k].  ``kind`` 0 the diagonal surrogate, 1 the nonlinear one (``NL`` its road
    springs), 2 the contact surrogate (``NL`` its parameters (4, N_CONTACT)).  Returns -1, or
    the sample k after which the state is not finite."""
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
    lw = np.empty(6)
    rw = np.empty(12)
    M6 = np.empty((6, 6))
    c6 = np.empty(6)
    a = 0.5 * hs
    b = hs / 6.0
    for k in range(k_lo, k_hi):
        _stage(kind, 2 * S * k, z, us[k], na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, NL, True, k1,
               W[k], P[k], V[k], Acc[k], wz, cw, wt, lw, rw, M6, c6)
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
                _stage(kind, j2, z, u0, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, NL, False, k1,
                       dummy, dummy, dummy, dummy, wz, cw, wt, lw, rw, M6, c6)
            s1 = sel[i, 1]
            um = us[k] if s1 == -1 else (us[k + 1] if s1 == -2 else UI[s1, k])
            s2 = sel[i, 2]
            ue = us[k] if s2 == -1 else (us[k + 1] if s2 == -2 else UI[s2, k])
            for q in range(nz):
                zt[q] = z[q] + a * k1[q]
            _stage(kind, j2 + 1, zt, um, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, NL, False, k2_,
                   dummy, dummy, dummy, dummy, wz, cw, wt, lw, rw, M6, c6)
            for q in range(nz):
                zt[q] = z[q] + a * k2_[q]
            _stage(kind, j2 + 1, zt, um, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, NL, False, k3,
                   dummy, dummy, dummy, dummy, wz, cw, wt, lw, rw, M6, c6)
            for q in range(nz):
                zt[q] = z[q] + hs * k3[q]
            _stage(kind, j2 + 2, zt, ue, na, A, KB, DB, KU, MB, Mt, mu, Ic, Is, NL, False, k4,
                   dummy, dummy, dummy, dummy, wz, cw, wt, lw, rw, M6, c6)
            for q in range(nz):
                z[q] = z[q] + b * (k1[q] + 2.0 * k2_[q] + 2.0 * k3[q] + k4[q])
        for q in range(nz):
            if not math.isfinite(z[q]):
                return k
    return -1


ENTRIES = (ab_run,)


def simulate(model, s1, mats, t, h, u, z0, n_a, n_state, substeps, stencil, progress, name,
             CoupledResult, _interpolate, kind=0, law=None):
    """The compiled twin of ``integrate_ab`` with simulate_coupled's stage function (``kind`` 0
    and 1: the scalar one ``f_fast``, ``law`` the nonlinear road springs (4, 3); ``kind`` 2:
    the numpy one ``f`` with the contact surrogate, ``law`` its parameters (4, N_CONTACT));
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
    KB, DB, KU, MB, Mt = (np.zeros((4, 6)) if a is None else np.ascontiguousarray(a, dtype=float)
                          for a in mats)
    NL = np.zeros((4, 3)) if law is None else np.ascontiguousarray(law, dtype=float)
    mu = np.ascontiguousarray(model.m_u, dtype=float)
    Ic = np.ascontiguousarray(model.I[1:], dtype=float)
    Is = np.ascontiguousarray(model.I_s, dtype=float)
    z = np.array(z0, dtype=float)
    W, P, V, A, QB, VB = (np.empty((n, 4, 6)) for _ in range(6))
    sr = max(1, (n - 1) // 20)
    k_lo = 0
    while k_lo < n:
        k_hi = n if progress is None else min(n, (k_lo // sr + 1) * sr)
        bad = ab_run(z, k_lo, k_hi, n, S, float(h) / S, us, UI, sel, int(n_a), args, int(kind),
                     KB, DB, KU, MB, Mt, mu, Ic, Is, NL, W, P, V, A, QB, VB)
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
    for na, spin, guide, kind in ((69, False, False, 0), (73, True, True, 1),
                                  (69, False, False, 2)):
        args = (sc, r0, wp, guide, v6, v6, np.zeros((2 * n, 12)), False, spin, v4, v4, v4,
                np.zeros((2 * n, 8)))
        z = np.zeros(na + 48)
        out = [np.empty((n, 4, 6)) for _ in range(6)]
        law = np.ones((4, N_CONTACT)) if kind == 2 else np.ones((4, 3)) * (kind == 1)
        ab_run(z, 0, n, n, 1, 1e-3, np.zeros((n, 4, 6)), np.zeros((1, n - 1, 4, 6)),
               np.array([[-1, 0, -2]], dtype=np.int64), na, args, kind, m, m, m, m, 0.5 * m, v4,
               np.ones((4, 3)), v4, law, *out)


#: the AOT build's variants of each kernel (_aot.py codes): warm()'s specialisations
AOT = {
    "ab_run": [
        "f8[1C],i8,i8,i8,i8,f8,f8[3C],f8[4C],i8[2C],i8,(f8[1C],f8[2C],f8[2C],b1,f8[1C],f8[1C],"
         "f8[2C],b1,b1,f8[1C],f8[1C],f8[1C],f8[2C]),i8,f8[2C],f8[2C],f8[2C],f8[2C],f8[2C],f8[1C],"
         "f8[2C],f8[1C],f8[2C],f8[3C],f8[3C],f8[3C],f8[3C],f8[3C],f8[3C]",
    ],
}
bind(globals())
