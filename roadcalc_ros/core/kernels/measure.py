"""The virtual measurement (``core/measure.py``): system A with four detailed tires
(``core/tire.py``), RK4, and the anti-alias FIR chain, as numba kernels.

:func:`tire` repeats ``tire._kernel`` on floats (``_SCALAR``), :func:`measure_run` the RK4
loop of ``virtual_measurement`` with its envelope-cache lookups, :func:`fir_decimate`
``measure._fir_decimate``; operation for operation, so results are bit-identical.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import bind, kernel
from .system_a import pack_vehicle, rhs


@kernel
def tire(p, x, y, z, rx, psi, vx0, vy0, vz0, wx, wy, wz, w, sx, sy, kap, alp, out):
    """tire._kernel for one wheel: the 13 results into ``out``."""
    (breff, cz1, cz2, dreff, dz, freff, fz0, omega_eps, pcx1, pcy1, pdx1, pdx2, pdy1, pdy2, pex1,
     pex2, pey1, pkx1, pkx2, pkx3, pky1, pky2, pvy3, qbz1, qcz1, qdz1, qdz2, qdz8, qsx1, qsx2,
     qsx3, qsy1, qsy3, r0, rbx1, rbx2, rby1, rby2, rcx1, rcy1, sigma_alpha, sigma_kappa,
     v0) = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12],
            p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21], p[22], p[23], p[24],
            p[25], p[26], p[27], p[28], p[29], p[30], p[31], p[32], p[33], p[34], p[35], p[36],
            p[37], p[38], p[39], p[40], p[41], p[42])
    gam = -rx
    nz = 1.0 / math.sqrt(1.0 + sx * sx + sy * sy)
    nx, ny = -sx * nz, -sy * nz
    hx, hy = math.cos(psi), math.sin(psi)
    hn = hx * nx + hy * ny
    txx, txy, txz = hx - hn * nx, hy - hn * ny, -hn * nz
    tn = 1.0 / math.sqrt(txx * txx + txy * txy + txz * txz)
    txx, txy, txz = txx * tn, txy * tn, txz * tn
    tyx = ny * txz - nz * txy
    tyy = nz * txx - nx * txz
    tyz = nx * txy - ny * txx
    d = (z - w) * nz
    rho = r0 - d
    rho_dot = -(vz0 - sx * vx0 - sy * vy0) * nz
    force = cz1 * rho + cz2 * rho * rho + dz * rho_dot
    fz = (force if force > 0.0 else 0.0) if rho > 0.0 else 0.0
    vx = vx0 * txx + vy0 * txy + vz0 * txz
    vy = vx0 * tyx + vy0 * tyy + vz0 * tyz
    omega = wx * tyx + wy * tyy + wz * tyz
    rho_fz0 = fz0 / cz1
    rho_d = (rho if rho > 0.0 else 0.0) / rho_fz0
    re = r0 - rho_fz0 * (dreff * math.atan(breff * rho_d) + freff * rho_d)
    vsx = vx - omega * re
    vsy = vy
    absvx = abs(vx)
    dkap = (-vsx - absvx * kap) / sigma_kappa
    dalp = (-vsy - absvx * alp) / sigma_alpha
    dfz = (fz - fz0) / fz0
    mux = pdx1 + pdx2 * dfz
    ex = pex1 + pex2 * dfz
    ex = ex if ex < 1.0 else 1.0
    bx = (pkx1 + pkx2 * dfz) * math.exp(pkx3 * dfz) / (pcx1 * mux)
    bk = bx * kap
    fx0 = mux * fz * math.sin(pcx1 * math.atan(bk - ex * (bk - math.atan(bk))))
    muy = pdy1 + pdy2 * dfz
    q = fz / (pky2 * fz0)
    by = 2.0 * pky1 / (pky2 * (1.0 + q * q)) / (pcy1 * muy)
    ba = by * alp
    fy0 = (muy * fz * math.sin(pcy1 * math.atan(ba - pey1 * (ba - math.atan(ba))))
           + pvy3 * fz * gam)
    fx = math.cos(rcx1 * math.atan(rbx1 * math.cos(math.atan(rbx2 * kap)) * alp)) * fx0
    fy = math.cos(rcy1 * math.atan(rby1 * math.cos(math.atan(rby2 * alp)) * kap)) * fy0
    trail = r0 * (qdz1 + qdz2 * dfz) * math.cos(qcz1 * math.atan(qbz1 * alp)) * math.cos(alp)
    mz = -trail * fy + fz * r0 * qdz8 * gam
    my = -r0 * fz * (qsy1 + qsy3 * absvx / v0) * math.tanh(omega / omega_eps)
    mx = r0 * fz * (qsx1 - qsx2 * gam + qsx3 * fy / fz0)
    fxr = fx * txx + fy * tyx + fz * nx
    fyr = fx * txy + fy * tyy + fz * ny
    fzr = fx * txz + fy * tyz + fz * nz
    rx_, ry_, rz_ = -d * nx, -d * ny, -d * nz
    out[0], out[1], out[2] = fxr, fyr, fzr
    out[3] = ry_ * fzr - rz_ * fyr + mx * txx + my * tyx + mz * nx
    out[4] = rz_ * fxr - rx_ * fzr + mx * txy + my * tyy + mz * ny
    out[5] = rx_ * fyr - ry_ * fxr + mx * txz + my * tyz + mz * nz
    out[6], out[7] = dkap, dalp
    out[8], out[9], out[10] = x + rx_, y + ry_, z + rz_
    out[11], out[12] = fz, rho


@kernel
def _f(X, nv, p, cx0, cdx, packed, sc, r0, wp, res, wrench, wl, cw, wt, xd, status):
    """virtual_measurement's coupled rhs f into xd (res (4, 13) per-wheel tire results, wl the
    effective road heights); False (status set) if a wheel leaves the envelope cache."""
    ncache = packed.shape[1]
    for i in range(4):
        xw = X[3 + 3 * i]
        s = (xw - cx0) / cdx
        j = math.floor(s)
        if j < 0 or j >= ncache - 1:
            status[0], status[1], status[2] = 2.0, i, xw
            return False
        f = s - j
        a0, b0, c0 = packed[i, j, 0], packed[i, j, 1], packed[i, j, 2]
        a1, b1, c1 = packed[i, j + 1, 0], packed[i, j + 1, 1], packed[i, j + 1, 2]
        w = a0 + (a1 - a0) * f
        sxx = b0 + (b1 - b0) * f
        syy = c0 + (c1 - c0) * f
        wl[i] = w
        jj, k = 3 + 3 * i, 18 + 3 * i
        roll, pitch, yaw = X[k], X[k + 1], X[k + 2]
        wx, wy, wz = X[48 + 3 * i], X[49 + 3 * i], X[50 + 3 * i]
        sf, cf = math.sin(roll), math.cos(roll)
        sw = wy * sf + wz * cf
        tire(p, X[jj], X[jj + 1], X[jj + 2], roll, yaw, X[33 + 3 * i], X[34 + 3 * i],
             X[35 + 3 * i], wx + sw * math.tan(pitch), wy * cf - wz * sf + X[64 + i],
             sw / math.cos(pitch), w, sxx, syy, X[nv + 2 * i], X[nv + 2 * i + 1], res[i])
        for c in range(6):
            wrench[i, c] = res[i, c]
    rhs(X, wrench, cw, False, wt, False, sc, r0, wp, xd)
    for i in range(4):
        xd[nv + 2 * i] = res[i, 6]
        xd[nv + 2 * i + 1] = res[i, 7]
    return True


@kernel
def measure_run(X, step_lo, step_hi, total, n_settle, M, h, nv, p, cx0, cdx, packed, sc, r0,
                wp, XS, XD, WR, CP, FZ, WE, status):
    """Steps step_lo..step_hi-1 of virtual_measurement's RK4 loop (X updated in place,
    recorded rows filled).  status[0]: 0 ok, 1 state not finite after step status[1], 2 wheel
    status[1] at x = status[2] outside the envelope cache."""
    ns = X.size
    k1 = np.empty(ns)
    k2 = np.empty(ns)
    k3 = np.empty(ns)
    k4 = np.empty(ns)
    xt = np.empty(ns)
    res = np.empty((4, 13))
    wrench = np.empty((4, 6))
    wl = np.empty(4)
    cw = np.zeros(6)
    wt = np.zeros(4)
    a = 0.5 * h
    b = h / 6.0
    for step in range(step_lo, step_hi):
        if not _f(X, nv, p, cx0, cdx, packed, sc, r0, wp, res, wrench, wl, cw, wt, k1, status):
            return
        i = step - n_settle + M
        if i >= 0:
            XS[i] = X
            XD[i] = k1
            for w in range(4):
                for c in range(6):
                    WR[i, w, c] = res[w, c]
                CP[i, w, 0], CP[i, w, 1], CP[i, w, 2] = res[w, 8], res[w, 9], res[w, 10]
                FZ[i, w] = res[w, 11]
                WE[i, w] = wl[w]
        if step == total:
            return
        for q in range(ns):
            xt[q] = X[q] + a * k1[q]
        if not _f(xt, nv, p, cx0, cdx, packed, sc, r0, wp, res, wrench, wl, cw, wt, k2, status):
            return
        for q in range(ns):
            xt[q] = X[q] + a * k2[q]
        if not _f(xt, nv, p, cx0, cdx, packed, sc, r0, wp, res, wrench, wl, cw, wt, k3, status):
            return
        for q in range(ns):
            xt[q] = X[q] + h * k3[q]
        if not _f(xt, nv, p, cx0, cdx, packed, sc, r0, wp, res, wrench, wl, cw, wt, k4, status):
            return
        for q in range(ns):
            X[q] = X[q] + b * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
        for q in range(ns):
            if not math.isfinite(X[q]):
                status[0], status[1] = 1.0, step
                return


@kernel
def _fir2(x, h, step, y):
    n = y.shape[0]
    for i in range(n):
        for c in range(x.shape[1]):
            acc = 0.0
            for m in range(h.size):
                acc += h[m] * x[step * i + m, c]
            y[i, c] = acc


def fir_decimate(x, h, step):
    """measure._fir_decimate (same sums in the same order: y = 0; y += h[m] x[step i + m])."""
    n = (x.shape[0] - len(h)) // step + 1
    shape = (n,) + x.shape[1:]
    x2 = np.ascontiguousarray(x, dtype=float).reshape(x.shape[0], -1)
    y = np.empty((n, x2.shape[1]))
    _fir2(x2, np.ascontiguousarray(h, dtype=float), int(step), y)
    return y.reshape(shape)


ENTRIES = (measure_run, _fir2)


def run(X, total, n_settle, M, h, nv, tire_obj, cache, vm, XS, XD, WR, CP, FZ, WE, progress):
    """The RK4 loop of virtual_measurement (same recordings, errors and progress calls)."""
    p = np.array(tire_obj._kt, dtype=float)
    sc, r0, wp = pack_vehicle(vm)
    packed = np.ascontiguousarray(cache._packed, dtype=float)
    status = np.zeros(3)
    X = np.array(X, dtype=float)
    step = 0
    next_report = 1
    while step <= total:
        if progress is None:
            stop = total + 1
        else:   # the first step after which the reference reports: 100 (step + 1) >= r total
            stop = min(total + 1, max(step + 1, -(-next_report * total // 100)))
        measure_run(X, step, stop, total, n_settle, M, float(h), int(nv), p, float(cache.x0),
                    float(cache.dx), packed, sc, r0, wp, XS, XD, WR, CP, FZ, WE, status)
        if status[0] == 2.0:
            i, x = int(status[1]), float(status[2])
            raise ValueError(f"EnvelopeCache: x[{i}]={x} outside the cached range "
                             f"[{cache.x0:.3f}, {cache.x_max:.3f}] m")
        if status[0] == 1.0:
            t = -n_settle * h + (int(status[1]) + 1) * h
            raise FloatingPointError(f"virtual_measurement: state not finite at t = {t:.4f} s")
        last = stop - 1
        if progress is not None and last < total and 100 * (last + 1) >= next_report * total:
            frac = (last + 1) / total
            progress(frac)
            next_report = math.floor(100 * frac) + 1
        step = stop
    return X


def warm():
    """Compile (or load) the kernels with the argument types of real calls."""
    sc, r0, wp = np.ones(10), np.zeros((4, 3)), np.ones((4, 25))
    p = np.ones(43)
    X = np.zeros(77)
    X[3:15:3] = 1.0
    L = 4
    XS, XD = np.empty((L, 77)), np.empty((L, 77))
    status = np.zeros(3)
    measure_run(X, 0, 2, 1, 0, 0, 1e-3, 69, p, 0.0, 1.0, np.zeros((4, 5, 3)), sc, r0, wp, XS, XD,
                np.empty((L, 4, 6)), np.empty((L, 4, 3)), np.empty((L, 4)), np.empty((L, 4)),
                status)
    fir_decimate(np.zeros((5, 2, 3)), np.ones(3), 1)


#: the AOT build's variants of each kernel (_aot.py codes): warm()'s specialisations
AOT = {
    "measure_run": [
        "f8[1C],i8,i8,i8,i8,i8,f8,i8,f8[1C],f8,f8,f8[3C],f8[1C],f8[2C],f8[2C],f8[2C],f8[2C],"
         "f8[3C],f8[3C],f8[2C],f8[2C],f8[1C]",
    ],
    "_fir2": [
        "f8[2C],f8[1C],i8,f8[2C]",
    ],
}
bind(globals())
