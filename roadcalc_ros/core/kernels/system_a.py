"""System A (``core/vehicle.py``) and step 1's RK4 driver (``core/step1.py``) as numba kernels.

:func:`rhs` repeats ``VehicleModel._rhs_lists`` operation for operation, :func:`step1_advance`
the loop of ``Step1Stream._advance`` with its :class:`Guide` (reference tables, spin PID), so
the results are bit-identical to the reference path.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import bind, kernel

# layout of the scalar parameter vector (pack_vehicle)
_G, _MCH, _KP, _KI, _TLIM, _VT, _AERO, _IX, _IY, _IZ = range(10)
_PARTNER = (1, 0, 3, 2)


def pack_vehicle(model):
    """(scalars (10,), r0 (4, 3), wheel parameters (4, 25)) of a VehicleModel."""
    p = model.params
    sc = np.array([model.g, p.chassis_mass, p.kp, p.ki, p.torque_limit, model.target_speed,
                   model._aero, *model._Ich], dtype=float)
    r0 = np.ascontiguousarray(np.array(model._r0l, dtype=float))
    wp = np.ascontiguousarray(np.array(model._wheel_pars, dtype=float))
    return sc, r0, wp


@kernel
def rhs(xs, wr, cw, has_cw, wt, has_wt, sc, r0, wp, out):
    """xdot (69,) into ``out`` for state xs (>= 69), wrench wr (4, 6), chassis wrench cw (6,)
    if has_cw, wheel torques wt (4,) if has_wt (VehicleModel._rhs_lists)."""
    g = sc[0]
    px, py, pz = xs[0], xs[1], xs[2]
    phi, tht, psi = xs[15], xs[16], xs[17]
    vx, vy, vz = xs[30], xs[31], xs[32]
    wx, wy, wz = xs[45], xs[46], xs[47]
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(tht), math.sin(tht),
                              math.cos(psi), math.sin(psi))
    a00 = cp * ct
    a01 = cp * st * sf - sp * cf
    a02 = cp * st * cf + sp * sf
    a10 = sp * ct
    a11 = sp * st * sf + cp * cf
    a12 = sp * st * cf - cp * sf
    a20 = -st
    a21 = ct * sf
    a22 = ct * cf
    for i in range(15):
        out[i] = xs[30 + i]
    rho = np.empty((4, 3))
    d = np.empty((4, 3))
    dd = np.empty((4, 3))
    for j in range(4):
        i = 3 + 3 * j
        ex, ey, ez = xs[i] - px, xs[i + 1] - py, xs[i + 2] - pz
        r_x = a00 * ex + a10 * ey + a20 * ez
        r_y = a01 * ex + a11 * ey + a21 * ez
        r_z = a02 * ex + a12 * ey + a22 * ez
        i = 33 + 3 * j
        ex, ey, ez = xs[i] - vx, xs[i + 1] - vy, xs[i + 2] - vz
        rho[j, 0], rho[j, 1], rho[j, 2] = r_x, r_y, r_z
        d[j, 0], d[j, 1], d[j, 2] = r_x - r0[j, 0], r_y - r0[j, 1], r_z - r0[j, 2]
        dd[j, 0] = a00 * ex + a10 * ey + a20 * ez - (wy * r_z - wz * r_y)
        dd[j, 1] = a01 * ex + a11 * ey + a21 * ez - (wz * r_x - wx * r_z)
        dd[j, 2] = a02 * ex + a12 * ey + a22 * ez - (wx * r_y - wy * r_x)
    kp, ki, tl = sc[2], sc[3], sc[4]
    e = sc[5] - (vx * cp + vy * sp)
    T_un = kp * e + ki * xs[68]
    T = min(max(T_un, -tl), tl)
    out[68] = 0.0 if (T != T_un and e * T_un > 0.0) else e
    Fcx, Fcy, Fcz = 0.0, 0.0, -g * sc[1]
    Mcx = 0.0
    Mcy = 0.0
    Mcz = 0.0
    for j in range(4):
        q = wp[j]
        kx, ky, ks, cx, cy, crb, dcb, F0 = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7]
        karb, sb, sr, k1, k3 = q[8], q[9], q[10], q[11], q[12]
        krx, kry, krz, crx, cry, crz = q[13], q[14], q[15], q[16], q[17], q[18]
        mu, Ix, Iy, Iz, Is, share = q[19], q[20], q[21], q[22], q[23], q[24]
        r_x, r_y, r_z = rho[j, 0], rho[j, 1], rho[j, 2]
        dx, dy, dz = d[j, 0], d[j, 1], d[j, 2]
        ddx, ddy, ddz = dd[j, 0], dd[j, 1], dd[j, 2]
        Fx = -kx * dx - cx * ddx
        Fy = -ky * dy - cy * ddy
        fz = F0 + ks * dz + crb * ddz + karb * (dz - d[_PARTNER[j], 2])
        if ddz > 0.0:
            fz += dcb * ddz
        ov = dz - sb
        if ov > 0.0:
            fz += ov * (k1 + k3 * ov * ov)
        ov = -dz - sr
        if ov > 0.0:
            fz -= ov * (k1 + k3 * ov * ov)
        Fz = -fz
        i = 18 + 3 * j
        f_, t_, s_ = xs[i], xs[i + 1], xs[i + 2]
        cf_, sf_, ct_, st_, cp_, sp_ = (math.cos(f_), math.sin(f_), math.cos(t_), math.sin(t_),
                                        math.cos(s_), math.sin(s_))
        cs_ = cp_ * st_
        ss_ = sp_ * st_
        b00 = cp_ * ct_
        b01 = cs_ * sf_ - sp_ * cf_
        b02 = cs_ * cf_ + sp_ * sf_
        b10 = sp_ * ct_
        b11 = ss_ * sf_ + cp_ * cf_
        b12 = ss_ * cf_ - cp_ * sf_
        b20 = -st_
        b21 = ct_ * sf_
        b22 = ct_ * cf_
        q00 = a00 * b00 + a10 * b10 + a20 * b20
        q01 = a00 * b01 + a10 * b11 + a20 * b21
        q02 = a00 * b02 + a10 * b12 + a20 * b22
        q10 = a01 * b00 + a11 * b10 + a21 * b20
        q11 = a01 * b01 + a11 * b11 + a21 * b21
        q12 = a01 * b02 + a11 * b12 + a21 * b22
        q20 = a02 * b00 + a12 * b10 + a22 * b20
        q21 = a02 * b01 + a12 * b11 + a22 * b21
        q22 = a02 * b02 + a12 * b12 + a22 * b22
        i = 48 + 3 * j
        ox, oy, oz = xs[i], xs[i + 1], xs[i + 2]
        ux = ox - (q00 * wx + q10 * wy + q20 * wz)
        uy = oy - (q01 * wx + q11 * wy + q21 * wz)
        uz = oz - (q02 * wx + q12 * wy + q22 * wz)
        tr = q00 + q11 + q22
        gx = krx * (q21 - q12) + crx * (tr * ux - (q00 * ux + q10 * uy + q20 * uz))
        gy = kry * (q02 - q20) + cry * (tr * uy - (q01 * ux + q11 * uy + q21 * uz))
        gz = krz * (q10 - q01) + crz * (tr * uz - (q02 * ux + q12 * uy + q22 * uz))
        tcx = 0.5 * (q00 * gx + q01 * gy + q02 * gz - tr * gx)
        tcy = 0.5 * (q10 * gx + q11 * gy + q12 * gz - tr * gy)
        tcz = 0.5 * (q20 * gx + q21 * gy + q22 * gz - tr * gz)
        Mcx -= r_y * Fz - r_z * Fy + q00 * tcx + q01 * tcy + q02 * tcz
        Mcy -= r_z * Fx - r_x * Fz + q10 * tcx + q11 * tcy + q12 * tcz
        Mcz -= r_x * Fy - r_y * Fx + q20 * tcx + q21 * tcy + q22 * tcz
        Frx = a00 * Fx + a01 * Fy + a02 * Fz
        Fry = a10 * Fx + a11 * Fy + a12 * Fz
        Frz = a20 * Fx + a21 * Fy + a22 * Fz
        Fcx -= Frx
        Fcy -= Fry
        Fcz -= Frz
        i = 33 + 3 * j
        out[i] = (Frx + wr[j, 0]) / mu
        out[i + 1] = (Fry + wr[j, 1]) / mu
        out[i + 2] = (Frz + wr[j, 2]) / mu - g
        mtx = b00 * wr[j, 3] + b10 * wr[j, 4] + b20 * wr[j, 5]
        mty = b01 * wr[j, 3] + b11 * wr[j, 4] + b21 * wr[j, 5]
        mtz = b02 * wr[j, 3] + b12 * wr[j, 4] + b22 * wr[j, 5]
        T_int = share * T if not has_wt else share * T + wt[j]
        tau_w = mty + T_int
        Om = xs[64 + j]
        hx, hy, hz = Ix * ox, Iy * oy + Is * (oy + Om), Iz * oz
        wdx = (mtx + tcx - (oy * hz - oz * hy)) / Ix
        wdy = (tcy - T_int - (oz * hx - ox * hz)) / Iy
        wdz = (mtz + tcz - (ox * hy - oy * hx)) / Iz
        i = 48 + 3 * j
        out[i], out[i + 1], out[i + 2] = wdx, wdy, wdz
        out[60 + j] = Om
        out[64 + j] = tau_w / Is - wdy
        sw = oy * sf_ + oz * cf_
        i = 18 + 3 * j
        out[i], out[i + 1], out[i + 2] = ox + sw * st_ / ct_, oy * cf_ - oz * sf_, sw / ct_
    aero = sc[6]
    if aero > 0.0:
        k = aero * math.sqrt(vx * vx + vy * vy + vz * vz)
        Fcx -= k * vx
        Fcy -= k * vy
        Fcz -= k * vz
    if has_cw:
        Fcx += cw[0]
        Fcy += cw[1]
        Fcz += cw[2]
        Mcx += a00 * cw[3] + a10 * cw[4] + a20 * cw[5]
        Mcy += a01 * cw[3] + a11 * cw[4] + a21 * cw[5]
        Mcz += a02 * cw[3] + a12 * cw[4] + a22 * cw[5]
    m = sc[1]
    out[30], out[31], out[32] = Fcx / m, Fcy / m, Fcz / m
    Ix, Iy, Iz = sc[7], sc[8], sc[9]
    out[45] = (Mcx - (wy * Iz * wz - wz * Iy * wy)) / Ix
    out[46] = (Mcy - (wz * Ix * wx - wx * Iz * wz)) / Iy
    out[47] = (Mcz - (wx * Iy * wy - wy * Ix * wx)) / Iz
    sw = wy * sf + wz * cf
    out[15], out[16], out[17] = wx + sw * st / ct, wy * cf - wz * sf, sw / ct


@kernel
def _f_aug(k2, x, w, sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs, Ki, stab,
           cw, wt, out):
    """Step 1's augmented rhs at half-step k2 (Step1Stream._f with _GuideForce)."""
    if guide_on:
        ir = 0 if ref_const else k2
        r = rtab[ir]
        cw[0] = -(K[0] * (x[0] - r[0]) + C[0] * (x[30] - r[6]))
        cw[1] = -(K[1] * (x[1] - r[1]) + C[1] * (x[31] - r[7]))
        cw[2] = -(K[2] * (x[2] - r[2]) + C[2] * (x[32] - r[8]))
        cw[3] = -(K[3] * (x[15] - r[3]) + C[3] * (x[45] - r[9]))
        cw[4] = -(K[4] * (x[16] - r[4]) + C[4] * (x[46] - r[10]))
        cw[5] = -(K[5] * (x[17] - r[5]) + C[5] * (x[47] - r[11]))
    if spin_on:
        s = stab[k2]
        for j in range(4):
            e = x[19 + 3 * j] + x[60 + j] - s[j]
            ed = x[49 + 3 * j] + x[64 + j] - s[4 + j]
            wt[j] = -(Ks[j] * e + Cs[j] * ed + Ki[j] * x[69 + j])
            out[69 + j] = e
    rhs(x, w, cw, guide_on, wt, spin_on, sc, r0, wp, out)


@kernel
def step1_advance(W, x0, k_start, k_stop, n, off, h, sc, r0, wp, guide_on, K, C, rtab,
                  ref_const, spin_on, Ks, Cs, Ki, stab, X, XD):
    """Step1Stream._advance's RK4 loop: states X and derivatives XD of samples
    k_start..k_stop-1 (rows 0..); returns the state at k_stop.  W (m, 4, 6) holds the samples
    from drive index ``off`` on, n samples received."""
    ns = x0.size
    x = x0.copy()
    k1 = np.empty(ns)
    k2_ = np.empty(ns)
    k3 = np.empty(ns)
    k4 = np.empty(ns)
    xt = np.empty(ns)
    wm = np.empty((4, 6))
    cw = np.zeros(6)
    wt = np.zeros(4)
    a = 0.5 * h
    b = h / 6.0
    for i in range(k_stop - k_start):
        k = k_start + i
        j = k - off
        _f_aug(2 * k, x, W[j], sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs, Ki,
               stab, cw, wt, k1)
        X[i] = x
        XD[i] = k1
        if k + 1 >= n:
            continue
        if n < 4:
            for p in range(4):
                for c in range(6):
                    wm[p, c] = 0.5 * (W[j, p, c] + W[j + 1, p, c])
        elif k == 0:
            for p in range(4):
                for c in range(6):
                    wm[p, c] = (5.0 / 16.0 * W[j, p, c] + 15.0 / 16.0 * W[j + 1, p, c]
                                + -5.0 / 16.0 * W[j + 2, p, c] + 1.0 / 16.0 * W[j + 3, p, c])
        elif k + 2 >= n:
            for p in range(4):
                for c in range(6):
                    wm[p, c] = (1.0 / 16.0 * W[j - 2, p, c] + -5.0 / 16.0 * W[j - 1, p, c]
                                + 15.0 / 16.0 * W[j, p, c] + 5.0 / 16.0 * W[j + 1, p, c])
        else:
            for p in range(4):
                for c in range(6):
                    wm[p, c] = (-1.0 / 16.0 * W[j - 1, p, c] + 9.0 / 16.0 * W[j, p, c]
                                + 9.0 / 16.0 * W[j + 1, p, c] + -1.0 / 16.0 * W[j + 2, p, c])
        for q in range(ns):
            xt[q] = x[q] + a * k1[q]
        _f_aug(2 * k + 1, xt, wm, sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs,
               Ki, stab, cw, wt, k2_)
        for q in range(ns):
            xt[q] = x[q] + a * k2_[q]
        _f_aug(2 * k + 1, xt, wm, sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on, Ks, Cs,
               Ki, stab, cw, wt, k3)
        for q in range(ns):
            xt[q] = x[q] + h * k3[q]
        _f_aug(2 * k + 2, xt, W[j + 1], sc, r0, wp, guide_on, K, C, rtab, ref_const, spin_on,
               Ks, Cs, Ki, stab, cw, wt, k4)
        for q in range(ns):
            x[q] = x[q] + b * (k1[q] + 2.0 * k2_[q] + 2.0 * k3[q] + k4[q])
    return x


@kernel
def spindle_states(X, XD, pos, vel, acc):
    """``VehicleModel.spindle_state(X[:, :69], XD[:, :69])`` into pos, vel, acc (4, n, 6): the
    same expressions as ``euler_rates`` / ``euler_accelerations`` there, element by element in
    numpy's order (issue 12: the numpy version's ~40 small array operations cost ~0.2-0.5 ms
    per step-1 push).  X, XD (n, >= 69): states and derivatives (step 1's augmented ones too)."""
    n = X.shape[0]
    for i in range(n):
        for j in range(4):
            ip = 3 + 3 * j
            ie = 18 + 3 * j
            iv = 33 + 3 * j
            iw = 48 + 3 * j
            e0 = X[i, ie]
            e1 = X[i, ie + 1]
            w0 = X[i, iw]
            w1 = X[i, iw + 1]
            w2 = X[i, iw + 2]
            pos[j, i, 0] = X[i, ip]
            pos[j, i, 1] = X[i, ip + 1]
            pos[j, i, 2] = X[i, ip + 2]
            pos[j, i, 3] = e0
            pos[j, i, 4] = e1 + X[i, 60 + j]
            pos[j, i, 5] = X[i, ie + 2]
            sf = math.sin(e0)
            cf = math.cos(e0)
            ct = math.cos(e1)
            tt = math.tan(e1)
            s = w1 * sf + w2 * cf
            phid = w0 + s * tt
            thd = w1 * cf - w2 * sf
            vel[j, i, 0] = X[i, iv]
            vel[j, i, 1] = X[i, iv + 1]
            vel[j, i, 2] = X[i, iv + 2]
            vel[j, i, 3] = phid
            vel[j, i, 4] = thd + X[i, 64 + j]
            vel[j, i, 5] = s / ct
            wd0 = XD[i, iw]
            wd1 = XD[i, iw + 1]
            wd2 = XD[i, iw + 2]
            sd = wd1 * sf + wd2 * cf + phid * thd
            acc[j, i, 0] = XD[i, iv]
            acc[j, i, 1] = XD[i, iv + 1]
            acc[j, i, 2] = XD[i, iv + 2]
            acc[j, i, 3] = wd0 + sd * tt + s * thd / (ct * ct)
            acc[j, i, 4] = (wd1 * cf - wd2 * sf - phid * s) + XD[i, 64 + j]
            acc[j, i, 5] = sd / ct + s * tt * thd / ct


ENTRIES = (step1_advance, spindle_states)   # the kernels called from Python (warm() compiles them)


# ------------------------------------------------------------------ Python side
def _table(rt):
    return np.ascontiguousarray(rt.tab, dtype=float)


def step1_setup(stream):
    """Packed arguments of a Step1Stream for :func:`step1_advance`, or None when the stream
    needs the reference path (a callable reference)."""
    cache = getattr(stream, "_kernel_args", None)
    if cache is not None:
        return cache if cache != () else None
    gf = stream._gf
    if (gf.ref is not None and gf._ref_tab.fn is not None) or \
            (gf.spin_ref is not None and gf._spin_tab.fn is not None):
        stream._kernel_args = ()
        return None
    sc, r0, wp = pack_vehicle(stream.model)
    guide_on = bool(gf.active)
    if gf.ref is None:
        rtab = np.concatenate((gf.pose0, np.zeros(6)))[None, :].astype(float)
        ref_const = True
    else:
        rtab, ref_const = _table(gf._ref_tab), False
    spin_on = gf.spin_ref is not None
    stab = _table(gf._spin_tab) if spin_on else np.zeros((1, 8))
    args = (sc, r0, wp, guide_on, np.array(gf.Kl, dtype=float), np.array(gf.Cl, dtype=float),
            rtab, ref_const, spin_on, np.array(gf._Ksl, dtype=float),
            np.array(gf._Csl, dtype=float), np.array(gf._Kil, dtype=float), stab)
    stream._kernel_args = args
    return args


def run_step1(stream, k_start, k_stop, X, XD):
    """Compiled loop of Step1Stream._advance (fills X, XD); the state at k_stop, or None if the
    stream needs the reference path."""
    args = step1_setup(stream)
    if args is None:
        return None
    gf = stream._gf
    n = stream.n_received
    # the reference tables' bounds, checked up front as _RefTable.at does while it runs
    k_last = k_stop - 1
    k2_max = 2 * k_last + 2 if k_last + 1 < n else 2 * k_last
    bad = []                  # (first half-step index out of the table, order, table)
    if gf.active and gf.ref is not None:
        bad.append((gf._ref_tab, 0))
    if gf.spin_ref is not None:
        bad.append((gf._spin_tab, 1))
    bad = sorted((max(2 * k_start, tab.tab.shape[0]), o, tab) for tab, o in bad
                 if k2_max >= tab.tab.shape[0])
    if bad:
        bad[0][2].at(bad[0][0])          # raises the reference path's error
    W = np.ascontiguousarray(stream._w, dtype=float)
    x0 = np.ascontiguousarray(stream._x, dtype=float)
    return step1_advance(W, x0, int(k_start), int(k_stop), int(n), int(stream._off),
                         float(stream.h), *args, X, XD)


def warm():
    """Compile (or load from cache) every kernel with the argument types of real calls."""
    sc, r0, wp = np.ones(10), np.zeros((4, 3)), np.ones((4, 25))
    W = np.zeros((8, 4, 6))
    v6, v4 = np.ones(6), np.ones(4)
    for ns, spin in ((69, False), (73, True)):
        X, XD = np.empty((6, ns)), np.empty((6, ns))
        step1_advance(W, np.zeros(ns), 0, 6, 8, 0, 1e-3, sc, r0, wp, True, v6, v6,
                      np.zeros((17, 12)), False, spin, v4, v4, v4, np.zeros((17, 8)), X, XD)
        spindle_states(X, XD, np.empty((4, 6, 6)), np.empty((4, 6, 6)), np.empty((4, 6, 6)))


#: the AOT build's variants of each kernel (_aot.py codes): warm()'s specialisations
AOT = {
    "step1_advance": [
        "f8[3C],f8[1C],i8,i8,i8,i8,f8,f8[1C],f8[2C],f8[2C],b1,f8[1C],f8[1C],f8[2C],b1,b1,f8[1C],"
         "f8[1C],f8[1C],f8[2C],f8[2C],f8[2C]",
    ],
    "rhs": [
        "f8[1C],f8[2C],f8[1C],b1,f8[1C],b1,f8[1C],f8[2C],f8[2C],f8[1C]",
    ],
    "spindle_states": [
        "f8[2C],f8[2C],f8[3C],f8[3C],f8[3C]",
    ],
}
bind(globals())
