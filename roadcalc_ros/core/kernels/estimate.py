"""Step 1's sensor guidance (``core/method/estimate.py``, issue 9 "cost") as numba kernels.

* :func:`lag`, :func:`chain`, :func:`comp` - the first-order Tustin lags, trapezoidal
  integrators and running sums of the estimator's filters, a chain of equal lags, a whole
  complementary filter, each lag as ``scipy.signal.lfilter`` runs it (direct form II
  transposed: ``y = z + b0 x; z = x b1 - y a1``, column by column), so bit-identical to it;
* :func:`rotation`, :func:`euler_rates`, :func:`rotation_rates`, :func:`mat_vec`,
  :func:`times_const`, :func:`attitude_project`, :func:`ins_pose`, :func:`ins_attitude`,
  :func:`attitude_yaw`, :func:`spin_inputs`, :func:`drive_torque`, :func:`odometry` - the
  estimator's row-wise rotations, Cardan rates and products, fused into few passes with the
  products and filters next to them; the same expressions as ``vehicle.rotation_zyx`` /
  ``euler_rates`` and ``estimate._mat_vec`` etc.
  (libm's sin / cos / tan / atan2 are numpy's here: bit-identical, test/test_estimate_kernels.py);
* :func:`interp` - ``_Buffer.at``'s linear interpolation of a sensor's samples at grid times
  (fused with the first row-wise pass in :func:`interp_imu` and :func:`ins_pose`);
* :func:`qs_resid` / :func:`qs_jac` - the quasi-static start solve of
  ``VehicleModel.initial_state`` (residual of the carriers at rest relative to the chassis, on
  the compiled system-A right-hand side, and its forward-difference Jacobian with the steps of
  ``scipy.optimize``'s ``'2-point'`` scheme): handed to the same Levenberg-Marquardt
  (MINPACK's lmder with the arguments of ``least_squares(method='lm')``, called through
  ``leastsq``), the solve takes the same iterates bit for bit.

Per-sample work stays in each kernel's loop: helpers take and return scalars (a row view
``out[i]`` or an array argument per sample cost 2-4x the interpolation's own time).

No scipy.signal here (the compiled path of ``roadcalc invert`` does not import it).
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import bind, kernel
from .system_a import pack_vehicle, rhs as _rhs

_SQRT_EPS = math.sqrt(float(np.finfo(np.float64).eps))    # scipy's '2-point' relative step


@kernel
def lag(x, b0, b1, a1, z, y):
    """lfilter([b0, b1], [1, a1], x, axis=0, zi=z[None]) on x (m, c): y (m, c), z (c,) updated."""
    m, nc = x.shape
    for k in range(m):
        for c in range(nc):
            xk = x[k, c]
            yk = z[c] + b0 * xk
            z[c] = xk * b1 - yk * a1
            y[k, c] = yk


@kernel
def chain(x, b0, b1, a1, z, Y):
    """A chain of nl = z.shape[0] <= 3 equal lags (:func:`lag`), each fed the previous one's
    output: Y[i] (m, c) the i-th lag's output, z (nl, c) updated.  The same operations as nl
    calls of :func:`lag`, sample by sample (the lags' recursions overlap in the pipeline)."""
    m, nc = x.shape
    nl = z.shape[0]
    for c in range(nc):
        z0 = z[0, c]
        z1 = z[1, c] if nl > 1 else 0.0
        z2 = z[2, c] if nl > 2 else 0.0
        for k in range(m):
            u = x[k, c]
            y = z0 + b0 * u
            z0 = u * b1 - y * a1
            Y[0, k, c] = y
            if nl > 1:
                u = y
                y = z1 + b0 * u
                z1 = u * b1 - y * a1
                Y[1, k, c] = y
                if nl > 2:
                    u = y
                    y = z2 + b0 * u
                    z2 = u * b1 - y * a1
                    Y[2, k, c] = y
        z[0, c] = z0
        if nl > 1:
            z[1, c] = z1
        if nl > 2:
            z[2, c] = z2


@kernel
def comp(kind, xp, xa, nl, b0, b1, a1, zp, za, tau, pconst, out):
    """The complementary filters of ``core.method.estimate`` in one pass: the position input
    xp (m, c) through nl equal lags (states zp (nl, c)), the rate / acceleration input xa
    through nl more (za), combined as the classes do (the same operations and order):

    kind 0 Comp2 (2 q1 - q2) + tau (m1 - m2); 1 Comp2Steep q2 + tau (m1 + m2); 2 Comp3
    ((3 q1 - 3 q2) + q3) + tau^2 (m2 - m3); 3 Comp3 without position pconst + tau^2 (m2 - m3)
    (xp, zp unused); 4 Comp3Steep (3 q2 - 2 q3) + tau^2 (m2 + 2 m3)."""
    m, nc = xa.shape
    tt = tau * tau
    for c in range(nc):
        p0 = zp[0, c] if kind != 3 else 0.0
        p1 = zp[1, c] if kind != 3 else 0.0
        p2 = zp[2, c] if (kind != 3 and nl > 2) else 0.0
        s0 = za[0, c]
        s1 = za[1, c]
        s2 = za[2, c] if nl > 2 else 0.0
        pc = pconst[c] if kind == 3 else 0.0
        for k in range(m):
            u = xa[k, c]
            m1 = s0 + b0 * u
            s0 = u * b1 - m1 * a1
            m2 = s1 + b0 * m1
            s1 = m1 * b1 - m2 * a1
            m3 = 0.0
            if nl > 2:
                m3 = s2 + b0 * m2
                s2 = m2 * b1 - m3 * a1
            q1 = q2 = q3 = 0.0
            if kind != 3:
                u = xp[k, c]
                q1 = p0 + b0 * u
                p0 = u * b1 - q1 * a1
                q2 = p1 + b0 * q1
                p1 = q1 * b1 - q2 * a1
                if nl > 2:
                    q3 = p2 + b0 * q2
                    p2 = q2 * b1 - q3 * a1
            if kind == 0:
                out[k, c] = (2.0 * q1 - q2) + tau * (m1 - m2)
            elif kind == 1:
                out[k, c] = q2 + tau * (m1 + m2)
            elif kind == 2:
                out[k, c] = ((3.0 * q1 - 3.0 * q2) + q3) + tt * (m2 - m3)
            elif kind == 3:
                out[k, c] = pc + tt * (m2 - m3)
            else:
                out[k, c] = (3.0 * q2 - 2.0 * q3) + tt * (m2 + 2.0 * m3)
        if kind != 3:
            zp[0, c] = p0
            zp[1, c] = p1
            if nl > 2:
                zp[2, c] = p2
        za[0, c] = s0
        za[1, c] = s1
        if nl > 2:
            za[2, c] = s2


@kernel
def interp(ts, vs, tk, out):
    """Linear interpolation of samples vs (p, c) at stamps ts (p,) at times tk (m,), held
    constant outside (``_Buffer.at``; searchsorted side 'right').

    Each row's bracket j (the number of stamps <= tk[i], minus 1) is continued from the
    previous row's while tk ascends, else found by bisection; the rows are written in place
    here, as in :func:`interp_imu` and :func:`ins_pose` (the same loop spelled out in each:
    a helper taking the arrays, or a row view per sample, cost 2-4x the loop's time)."""
    p = ts.size
    nc = vs.shape[1]
    j = 0
    for i in range(tk.size):
        t = tk[i]
        if i == 0 or t < tk[i - 1]:
            lo, hi = 0, p
            while lo < hi:
                mid = (lo + hi) // 2
                if ts[mid] <= t:
                    lo = mid + 1
                else:
                    hi = mid
            j = lo - 1
        else:
            while j + 1 < p and ts[j + 1] <= t:
                j += 1
        if j < 0:
            for c in range(nc):
                out[i, c] = vs[0, c]
        elif j >= p - 1:
            for c in range(nc):
                out[i, c] = vs[p - 1, c]
        else:
            w = (t - ts[j]) / (ts[j + 1] - ts[j])
            for c in range(nc):
                out[i, c] = vs[j, c] + (vs[j + 1, c] - vs[j, c]) * w


@kernel
def interp_imu(ts, vs, tk, M, om, fb):
    """:func:`interp` of the IMU samples vs (p, 6: gyro, accelerometer) at tk and both
    triples mapped by the mount's M (:func:`times_const`) into om, fb (m, 3) in one pass, the
    interpolated rows not stored (the same operations)."""
    p = ts.size
    v = np.empty(6)
    j = 0
    for i in range(tk.size):
        t = tk[i]                            # interp's bracket and row
        if i == 0 or t < tk[i - 1]:
            lo, hi = 0, p
            while lo < hi:
                mid = (lo + hi) // 2
                if ts[mid] <= t:
                    lo = mid + 1
                else:
                    hi = mid
            j = lo - 1
        else:
            while j + 1 < p and ts[j + 1] <= t:
                j += 1
        if j < 0:
            for c in range(6):
                v[c] = vs[0, c]
        elif j >= p - 1:
            for c in range(6):
                v[c] = vs[p - 1, c]
        else:
            w = (t - ts[j]) / (ts[j + 1] - ts[j])
            for c in range(6):
                v[c] = vs[j, c] + (vs[j + 1, c] - vs[j, c]) * w
        g0, g1, g2, a0, a1, a2 = v[0], v[1], v[2], v[3], v[4], v[5]
        for r in range(3):
            om[i, r] = g0 * M[r, 0] + g1 * M[r, 1] + g2 * M[r, 2]
            fb[i, r] = a0 * M[r, 0] + a1 * M[r, 1] + a2 * M[r, 2]


@kernel
def qs_resid(qc, base, z_wc, wl, sc, r0, wp, x, xd, out):
    """Residual (25,) of ``VehicleModel.initial_state`` at qc (25,): ``base`` the design state
    (zi = 1), ``z_wc`` the design mean wheel-centre height, wl (4, 6) the loads, (sc, r0, wp)
    the packed vehicle with the driver override; x, xd (69,) scratch."""
    for i in range(x.size):
        x[i] = base[i]
    # build(q): chassis level (roll = pitch = yaw = 0: R0 = identity), CG at cg_height + q0
    x[0] = 0.0
    x[1] = 0.0
    x[2] = sc[10] + qc[0]
    for i in range(15, 18):
        x[i] = 0.0
    for j in range(4):
        for c in range(3):
            x[3 + 3 * j + c] = x[c] + (r0[j, c] + qc[1 + 3 * j + c])
            x[18 + 3 * j + c] = 0.0 + qc[13 + 3 * j + c]
    cw = np.zeros(6)
    wt = np.zeros(4)
    _rhs(x, wl, cw, False, wt, False, sc, r0, wp, xd)
    al0, al1, al2 = xd[45], xd[46], xd[47]
    zc = (((0.0 + x[5]) + x[8]) + x[11]) + x[14]
    out[0] = 100.0 * (zc / 4.0 - z_wc)
    for j in range(4):
        rx = x[3 + 3 * j] - x[0]
        ry = x[4 + 3 * j] - x[1]
        rz = x[5 + 3 * j] - x[2]
        out[1 + 3 * j] = xd[33 + 3 * j] - (xd[30] + (al1 * rz - al2 * ry))
        out[2 + 3 * j] = xd[34 + 3 * j] - (xd[31] + (al2 * rx - al0 * rz))
        out[3 + 3 * j] = xd[35 + 3 * j] - (xd[32] + (al0 * ry - al1 * rx))
        for c in range(3):
            out[13 + 3 * j + c] = xd[48 + 3 * j + c] - xd[45 + c]


@kernel
def qs_jac(qc, base, z_wc, wl, sc, r0, wp, jac):
    """Forward-difference Jacobian (25, 25) of :func:`qs_resid` at qc as scipy's
    ``approx_derivative(method='2-point')`` forms it (step sqrt(eps) sign(q) max(1, |q|),
    ``dx = (q + h) - q``, column = (f(q + dx) - f(q)) / dx)."""
    n = qc.size
    x = np.empty(base.size)
    xd = np.empty(base.size)
    f0 = np.empty(n)
    f1 = np.empty(n)
    qs_resid(qc, base, z_wc, wl, sc, r0, wp, x, xd, f0)
    q1 = qc.copy()
    for i in range(n):
        sgn = 1.0 if qc[i] >= 0.0 else -1.0
        h = (_SQRT_EPS * sgn) * max(1.0, abs(qc[i]))
        q1[i] = qc[i] + h
        dx = (qc[i] + h) - qc[i]
        qs_resid(q1, base, z_wc, wl, sc, r0, wp, x, xd, f1)
        for r in range(n):
            jac[r, i] = (f1[r] - f0[r]) / dx
        q1[i] = qc[i]


@kernel
def rot_zyx(cf, ct, cp, sf, st, sp):
    """The nine entries (row by row) of ``vehicle.rotation_zyx`` from the cosines and sines of
    roll, pitch, yaw, the same products."""
    return (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf,
            sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf,
            -st, ct * sf, ct * cf)


@kernel
def rotation(eta, R):
    """``vehicle.rotation_zyx`` of rows eta (n, 3) into R (n, 3, 3), the same products."""
    for k in range(eta.shape[0]):
        cf, ct, cp = math.cos(eta[k, 0]), math.cos(eta[k, 1]), math.cos(eta[k, 2])
        sf, st, sp = math.sin(eta[k, 0]), math.sin(eta[k, 1]), math.sin(eta[k, 2])
        (R[k, 0, 0], R[k, 0, 1], R[k, 0, 2], R[k, 1, 0], R[k, 1, 1], R[k, 1, 2],
         R[k, 2, 0], R[k, 2, 1], R[k, 2, 2]) = rot_zyx(cf, ct, cp, sf, st, sp)


@kernel
def euler_rates(eta, w, out):
    """``vehicle.euler_rates`` of rows eta, w (n, 3) into out (n, 3)."""
    for k in range(eta.shape[0]):
        sf, cf = math.sin(eta[k, 0]), math.cos(eta[k, 0])
        ct, tt = math.cos(eta[k, 1]), math.tan(eta[k, 1])
        s = w[k, 1] * sf + w[k, 2] * cf
        out[k, 0] = w[k, 0] + s * tt
        out[k, 1] = w[k, 1] * cf - w[k, 2] * sf
        out[k, 2] = s / ct


@kernel
def rotation_rates(eta, w, R, out):
    """:func:`rotation` of eta into R and :func:`euler_rates` of (eta, w) into out, the sines
    and cosines computed once (the same values)."""
    for k in range(eta.shape[0]):
        cf, ct, cp = math.cos(eta[k, 0]), math.cos(eta[k, 1]), math.cos(eta[k, 2])
        sf, st, sp = math.sin(eta[k, 0]), math.sin(eta[k, 1]), math.sin(eta[k, 2])
        (R[k, 0, 0], R[k, 0, 1], R[k, 0, 2], R[k, 1, 0], R[k, 1, 1], R[k, 1, 2],
         R[k, 2, 0], R[k, 2, 1], R[k, 2, 2]) = rot_zyx(cf, ct, cp, sf, st, sp)
        tt = math.tan(eta[k, 1])
        s = w[k, 1] * sf + w[k, 2] * cf
        out[k, 0] = w[k, 0] + s * tt
        out[k, 1] = w[k, 1] * cf - w[k, 2] * sf
        out[k, 2] = s / ct


@kernel
def gravity_tilt(fb, om, vw, vs, tau, tilt, rates):
    """The IMU set-up's gravity reference (``estimate.SensorGuideStream._compute``): specific
    force fb minus the forward (vw - vs) / tau and centripetal vs om_z accelerations, its roll
    atan2(g_y, g_z) and pitch atan2(-g_x, hypot(g_y, g_z)) into tilt (m, 3) (yaw 0), and
    :func:`euler_rates` of (tilt, om) into rates; the same operations."""
    for k in range(fb.shape[0]):
        g0 = fb[k, 0] - (vw[k] - vs[k]) / tau
        g1 = fb[k, 1] - vs[k] * om[k, 2]
        g2 = fb[k, 2] - 0.0
        f = math.atan2(g1, g2)
        t = math.atan2(-g0, math.hypot(g1, g2))
        tilt[k, 0] = f
        tilt[k, 1] = t
        tilt[k, 2] = 0.0
        sf, cf = math.sin(f), math.cos(f)
        ct, tt = math.cos(t), math.tan(t)
        s = om[k, 1] * sf + om[k, 2] * cf
        rates[k, 0] = om[k, 0] + s * tt
        rates[k, 1] = om[k, 1] * cf - om[k, 2] * sf
        rates[k, 2] = s / ct


@kernel
def project_row(f, t, ps, b0, b1, b2, r0, r1, r2, g):
    """One row of :func:`attitude_project` from the attitude (f, t, ps), specific force
    (b0, b1, b2) and lever (r0, r1, r2): returns (ax, az, lever, cos(yaw), sin(yaw)) (scalars
    in and out: no arrays passed per row)."""
    cf, ct, cp = math.cos(f), math.cos(t), math.cos(ps)
    sf, st, sp = math.sin(f), math.sin(t), math.sin(ps)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot_zyx(cf, ct, cp, sf, st, sp)
    a0 = r00 * b0 + r01 * b1 + r02 * b2
    a1 = r10 * b0 + r11 * b1 + r12 * b2
    return (a0 * cp + a1 * sp, (r20 * b0 + r21 * b1 + r22 * b2) - g,
            r20 * r0 + r21 * r1 + r22 * r2, cp, sp)


@kernel
def attitude_project(att, fb, r, g, ax, az, lever):
    """With R = :func:`rotation` of att (n, 3) row by row (not stored): the forward specific
    force ax = (R fb)_x cos(yaw) + (R fb)_y sin(yaw), the vertical az = (R fb)_z - g and the
    lever's height lever = (R r)_z (r (3,)) into (n,) arrays, the same products as
    ``estimate._mat_vec`` / ``_row3`` on the stored matrices (``estimate._attitude_project``)."""
    for k in range(att.shape[0]):
        ax[k], az[k], lever[k], _, _ = project_row(att[k, 0], att[k, 1], att[k, 2], fb[k, 0],
                                                   fb[k, 1], fb[k, 2], r[0], r[1], r[2], g)


@kernel
def ins_pose(ts, vs, tk, w, r_odom, r_imu, rpy, rates, pcg, v_road, zp_o):
    """The INS set-up's first pass (``estimate.SensorGuideStream._compute``): the odometry
    samples vs (p, 12: position, roll pitch yaw, linear, angular velocity) at stamps ts
    interpolated at tk (:func:`interp`, rows O not stored, the attitude into rpy (m, 3)) and
    with R = :func:`rotation` of the attitude row by row (not stored): :func:`euler_rates` of
    (rpy, w) into rates, the CG position pcg = pos - R r_odom, its velocity
    v_road = R (lin - angular x r_odom) (``np.cross``'s products) and the IMU's height
    zp_o = pcg_z + (R r_imu)_z; the same operations as ``_Buffer.at`` / ``_rot_rates`` /
    ``_mat_vec`` / ``np.cross`` / ``_row3`` there."""
    ro0, ro1, ro2 = r_odom[0], r_odom[1], r_odom[2]
    p = ts.size
    v = np.empty(12)
    j = 0
    for k in range(tk.size):
        tq = tk[k]                           # interp's bracket and row
        if k == 0 or tq < tk[k - 1]:
            lo, hi = 0, p
            while lo < hi:
                mid = (lo + hi) // 2
                if ts[mid] <= tq:
                    lo = mid + 1
                else:
                    hi = mid
            j = lo - 1
        else:
            while j + 1 < p and ts[j + 1] <= tq:
                j += 1
        if j < 0:
            for c in range(12):
                v[c] = vs[0, c]
        elif j >= p - 1:
            for c in range(12):
                v[c] = vs[p - 1, c]
        else:
            wq = (tq - ts[j]) / (ts[j + 1] - ts[j])
            for c in range(12):
                v[c] = vs[j, c] + (vs[j + 1, c] - vs[j, c]) * wq
        f, t, ps = v[3], v[4], v[5]
        rpy[k, 0] = f
        rpy[k, 1] = t
        rpy[k, 2] = ps
        cf, ct, cp = math.cos(f), math.cos(t), math.cos(ps)
        sf, st, sp = math.sin(f), math.sin(t), math.sin(ps)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot_zyx(cf, ct, cp, sf, st, sp)
        tt = math.tan(t)
        s = w[k, 1] * sf + w[k, 2] * cf
        rates[k, 0] = w[k, 0] + s * tt
        rates[k, 1] = w[k, 1] * cf - w[k, 2] * sf
        rates[k, 2] = s / ct
        pcg[k, 0] = v[0] - (r00 * ro0 + r01 * ro1 + r02 * ro2)
        pcg[k, 1] = v[1] - (r10 * ro0 + r11 * ro1 + r12 * ro2)
        pz = v[2] - (r20 * ro0 + r21 * ro1 + r22 * ro2)
        pcg[k, 2] = pz
        a0, a1, a2 = v[9], v[10], v[11]
        v0 = v[6] - (a1 * ro2 - a2 * ro1)
        v1 = v[7] - (a2 * ro0 - a0 * ro2)
        v2 = v[8] - (a0 * ro1 - a1 * ro0)
        v_road[k, 0] = r00 * v0 + r01 * v1 + r02 * v2
        v_road[k, 1] = r10 * v0 + r11 * v1 + r12 * v2
        v_road[k, 2] = r20 * v0 + r21 * v1 + r22 * v2
        zp_o[k] = pz + (r20 * r_imu[0] + r21 * r_imu[1] + r22 * r_imu[2])


@kernel
def ins_attitude(att, fb, r, g, v_road, ax, az, lever, speed):
    """:func:`attitude_project` of (att, fb, r, g) into ax, az, lever and the forward speed
    speed = v_road_x cos(yaw) + v_road_y sin(yaw) (m,), the same operations, the yaw's cosine
    and sine computed once (the same values as ``np.cos`` / ``np.sin`` there)."""
    for k in range(att.shape[0]):
        ax[k], az[k], lever[k], cp, sp = project_row(att[k, 0], att[k, 1], att[k, 2], fb[k, 0],
                                                     fb[k, 1], fb[k, 2], r[0], r[1], r[2], g)
        speed[k] = v_road[k, 0] * cp + v_road[k, 1] * sp


@kernel
def attitude_yaw(att, fb, r, g, ax, az, lever, cpsi, spsi):
    """:func:`attitude_project` of (att, fb, r, g) into ax, az, lever and the yaw's cosine and
    sine into cpsi, spsi (m,) (the same values as ``np.cos`` / ``np.sin`` of it)."""
    for k in range(att.shape[0]):
        ax[k], az[k], lever[k], cpsi[k], spsi[k] = project_row(
            att[k, 0], att[k, 1], att[k, 2], fb[k, 0], fb[k, 1], fb[k, 2], r[0], r[1], r[2], g)


@kernel
def spin_inputs(ref, Td, J, My, sk, share, I_s, ry, ry_acc):
    """The spin reference's inputs (``estimate.SensorGuideStream._compute``) in one pass: the
    carrier pitch cp = pitch - sk Td (ref (m, 6) column 4, Td (m, 1), sk = share / k_ry (4,)),
    ry = angle + cp (J (m, 8) columns 0-3) and ry_acc = (My + share Td) / I_s into (m, 4)
    arrays; the same operations as the numpy expressions there."""
    for k in range(ref.shape[0]):
        pitch = ref[k, 4]
        td = Td[k, 0]
        for c in range(4):
            ry[k, c] = J[k, c] + (pitch - sk[c] * td)
            ry_acc[k, c] = (My[k, c] + share[c] * td) / I_s[c]


@kernel
def drive_torque(T, v, b0, a1, zs, bl, al, zl, kp, Td):
    """``estimate.SensorGuideStream._drive_torque`` in one pass: the columns (T, v) (m,) each
    through the ramp-preserving smoother 2 L1 - L2 (two equal lags (b0, a1), states zs (2, 2):
    [lag, column]) and a lag (bl, al, states zl (2,)), then Td = y_T - kp (v - y_v) into
    Td (m, 1); the same operations as :func:`chain` / :func:`lag` and the numpy there (a1, al
    as the kernels take them: minus the Lag's a)."""
    for k in range(T.size):
        y0 = 0.0
        y1 = 0.0
        for c in range(2):
            u = T[k] if c == 0 else v[k]
            q1 = zs[0, c] + b0 * u
            zs[0, c] = u * b0 - q1 * a1
            q2 = zs[1, c] + b0 * q1
            zs[1, c] = q1 * b0 - q2 * a1
            x = 2.0 * q1 - q2
            y = zl[c] + bl * x
            zl[c] = x * bl - y * al
            if c == 0:
                y0 = y
            else:
                y1 = y
        Td[k, 0] = y0 - kp * (v[k] - y1)


@kernel
def odometry(S, s_last, cpsi, spsi, b0, b1, a1, z, xy):
    """``estimate.SensorGuideStream._odometry`` in one pass: the rolled distance's increments
    dS (S (m,) after s_last, ``np.diff``) along (cos, sin) of the yaw summed by the
    accumulator's lag (b0, b1, a1 as :func:`lag` takes them, states z (2,)) into xy (m, 2);
    the same operations."""
    prev = s_last
    for k in range(S.size):
        d = S[k] - prev
        prev = S[k]
        u = cpsi[k] * d
        y = z[0] + b0 * u
        z[0] = u * b1 - y * a1
        xy[k, 0] = y
        u = spsi[k] * d
        y = z[1] + b0 * u
        z[1] = u * b1 - y * a1
        xy[k, 1] = y


@kernel
def target_speed_terms(t, v, T, lim, kp, ki, ok, x, b):
    """The target-speed fit's per-sample terms (``estimate.fit_target_speed``) in one pass:
    ok = |T| < lim, the conditional integrals tau = cumsum(ok dt) and
    Iv = cumsum(ok (0.5 (v_k + v_{k-1})) dt) (dt_0 = 0, v_{-1} = v_0; np.cumsum's sequential
    sums), x = kp + ki tau, b = (T + kp v) + ki Iv; the same operations as the numpy there."""
    tau = 0.0
    iv = 0.0
    for k in range(t.size):
        okk = abs(T[k]) < lim
        ok[k] = okk
        dt = t[k] - t[k - 1] if k > 0 else t[0] - t[0]
        vp = v[k - 1] if k > 0 else v[0]
        tau = tau + (dt if okk else 0.0)
        iv = iv + ((0.5 * (v[k] + vp)) * dt if okk else 0.0)
        x[k] = kp + ki * tau
        b[k] = (T[k] + kp * v[k]) + ki * iv


@kernel
def mat_vec(R, v, out):
    """Rows R (n, 3, 3) times v (n, 3), or (1, 3) for every row, into out (n, 3)
    (``estimate._mat_vec``: (R0 v0 + R1 v1) + R2 v2)."""
    one = v.shape[0] == 1
    for k in range(R.shape[0]):
        q = 0 if one else k
        for r in range(3):
            out[k, r] = R[k, r, 0] * v[q, 0] + R[k, r, 1] * v[q, 1] + R[k, r, 2] * v[q, 2]


@kernel
def times_const(x, M, out):
    """Rows x (n, 3) mapped by a constant M (3, 3) into out (n, 3) (``estimate._times_const``)."""
    for k in range(x.shape[0]):
        for r in range(3):
            out[k, r] = x[k, 0] * M[r, 0] + x[k, 1] * M[r, 1] + x[k, 2] * M[r, 2]


@kernel
def table_rows(a, off, n, closed, lo, hi, hh, out):
    """``GuidanceTable._rows`` (``core.method.estimate``) of the table's rows a (held from row
    ``off`` on, n rows in all) at the half steps k2 = lo..hi into out (hi - lo + 1, 2 w): odd
    k2 = 2k + 1 the mean of rows k, k + 1 and their difference over hh, even k2 = 2k row k and
    its central difference (one-sided at the first row and, ``closed``, the last); the same
    expressions in the same order, row by row (the caller has checked every row is held)."""
    w = a.shape[1]
    h2 = 2.0 * hh
    for k2 in range(lo, hi + 1):
        r = k2 - lo
        k = k2 // 2
        j = k - off
        if k2 % 2 == 1:
            for c in range(w):
                x0 = a[j, c]
                x1 = a[j + 1, c]
                out[r, c] = 0.5 * (x0 + x1)
                out[r, w + c] = (x1 - x0) / hh
        else:
            for c in range(w):
                out[r, c] = a[j, c]
            if k == 0:
                for c in range(w):
                    out[r, w + c] = (a[j + 1, c] - a[j, c]) / hh
            elif closed and k == n - 1:
                for c in range(w):
                    out[r, w + c] = (a[j, c] - a[j - 1, c]) / hh
            else:
                for c in range(w):
                    out[r, w + c] = (a[j + 1, c] - a[j - 1, c]) / h2


ENTRIES = (table_rows, lag, chain, comp, interp, qs_resid, qs_jac, rotation, euler_rates,
           rotation_rates,
           gravity_tilt, attitude_project, interp_imu, ins_pose, ins_attitude, attitude_yaw,
           spin_inputs, drive_torque, odometry, target_speed_terms,
           mat_vec, times_const)


# ------------------------------------------------------------------ Python side
def qs_setup(model):
    """Packed vehicle (sc with the CG's design height appended as sc[10], r0, wp) for
    :func:`qs_resid` / :func:`qs_jac`; call with the driver override set (the solve's drive
    torque)."""
    sc, r0, wp = pack_vehicle(model)
    return np.concatenate((sc, [model.params.cg_height])), r0, wp


def warm():
    """Compile (or load) every kernel with the argument types of real calls."""
    table_rows(np.zeros((4, 6)), 0, 4, True, 0, 6, 1e-3, np.empty((7, 12)))
    x, z, y = np.zeros((3, 2)), np.zeros(2), np.empty((3, 2))
    lag(x, 0.5, 0.5, -0.5, z, y)
    chain(x, 0.5, 0.5, -0.5, np.zeros((2, 2)), np.empty((2, 3, 2)))
    for kind, nl in ((0, 2), (3, 3), (4, 3)):
        comp(kind, x, x, nl, 0.5, 0.5, -0.5, np.zeros((nl, 2)), np.zeros((nl, 2)), 0.1,
             np.zeros(2), np.empty((3, 2)))
    # the estimator's column views (strided: read and written in place, estimate._comp /
    # _filter): output into the reference's columns, inputs too
    xs, ref = np.zeros((3, 6)), np.empty((3, 6))
    comp(1, x, x, 2, 0.5, 0.5, -0.5, np.zeros((2, 2)), np.zeros((2, 2)), 0.1, np.zeros(2),
         ref[:, 0:2])
    comp(1, xs[:, :2], xs[:, 3:5], 2, 0.5, 0.5, -0.5, np.zeros((2, 2)), np.zeros((2, 2)), 0.1,
         np.zeros(2), ref[:, 0:2])
    lag(xs[:, 2:3], 0.5, 0.5, -0.5, np.zeros(1), np.empty((3, 1)))
    e3, R = np.zeros((2, 3)), np.empty((2, 3, 3))
    rotation(e3, R)
    euler_rates(e3, e3, np.empty((2, 3)))
    rotation_rates(e3, e3, R, np.empty((2, 3)))
    gravity_tilt(e3, e3, np.ones(2), np.ones(2), 0.5, np.empty((2, 3)), np.empty((2, 3)))
    mat_vec(R, e3, np.empty((2, 3)))
    attitude_project(e3, e3, np.zeros(3), 9.81, np.empty(2), np.empty(2), np.empty(2))
    times_const(e3, np.eye(3), np.empty((2, 3)))
    ins_pose(np.arange(3.0), np.zeros((3, 12)), np.arange(2.0), e3, np.zeros(3), np.zeros(3),
             np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty(2))
    odometry(np.zeros(2), 0.0, np.ones(2), np.zeros(2), 1.0, 0.0, -1.0, np.zeros(2),
             np.empty((2, 2)))
    drive_torque(np.zeros(2), np.zeros(2), 0.5, -0.5, np.zeros((2, 2)), 0.5, -0.5, np.zeros(2),
                 1.0, np.empty((2, 1)))
    W = np.zeros((4, 2, 6)).transpose(1, 0, 2)        # (the stream's sample-major view)
    spin_inputs(np.zeros((2, 6)), np.zeros((2, 1)), np.zeros((2, 8)), W[:, :, 4], np.ones(4),
                np.ones(4), np.ones(4), np.empty((2, 4)), np.empty((2, 4)))
    interp_imu(np.arange(3.0), np.zeros((3, 6)), np.arange(2.0), np.eye(3), np.empty((2, 3)),
               np.empty((2, 3)))
    ins_attitude(e3, e3, np.zeros(3), 9.81, e3, np.empty(2), np.empty(2), np.empty(2),
                 np.empty(2))
    attitude_yaw(e3, e3, np.zeros(3), 9.81, np.empty(2), np.empty(2), np.empty(2), np.empty(2),
                 np.empty(2))
    a3 = np.zeros((2, 6))[:, 3:6]                     # (the attitude columns of a reference)
    ins_attitude(a3, e3, np.zeros(3), 9.81, e3, np.empty(2), np.empty(2), np.empty(2),
                 np.empty(2))
    attitude_yaw(a3, e3, np.zeros(3), 9.81, np.empty(2), np.empty(2), np.empty(2), np.empty(2),
                 np.empty(2))
    interp(np.arange(3.0), np.zeros((3, 2)), np.arange(2.0), np.empty((2, 2)))
    target_speed_terms(np.arange(3.0), np.ones(3), np.zeros(3), 1.0, 1.0, 1.0,
                       np.empty(3, dtype=np.bool_), np.empty(3), np.empty(3))
    sc, r0, wp = np.ones(11), np.zeros((4, 3)), np.ones((4, 25))
    qs_resid(np.zeros(25), np.zeros(69), 0.3, np.zeros((4, 6)), sc, r0, wp, np.empty(69),
             np.empty(69), np.empty(25))
    qs_jac(np.zeros(25), np.zeros(69), 0.3, np.zeros((4, 6)), sc, r0, wp, np.empty((25, 25)))


#: the AOT build's variants of each kernel (_aot.py codes): warm()'s specialisations
AOT = {
    "lag": [
        "f8[2C],f8,f8,f8,f8[1C],f8[2C]",
        "f8[2],f8,f8,f8,f8[1C],f8[2C]",
    ],
    "chain": [
        "f8[2C],f8,f8,f8,f8[2C],f8[3C]",
    ],
    "comp": [
        "i8,f8[2C],f8[2C],i8,f8,f8,f8,f8[2C],f8[2C],f8,f8[1C],f8[2C]",
        "i8,f8[2C],f8[2C],i8,f8,f8,f8,f8[2C],f8[2C],f8,f8[1C],f8[2]",
        "i8,f8[2],f8[2],i8,f8,f8,f8,f8[2C],f8[2C],f8,f8[1C],f8[2]",
    ],
    "interp": [
        "f8[1C],f8[2C],f8[1C],f8[2C]",
    ],
    "qs_resid": [
        "f8[1C],f8[1C],f8,f8[2C],f8[1C],f8[2C],f8[2C],f8[1C],f8[1C],f8[1C]",
    ],
    "qs_jac": [
        "f8[1C],f8[1C],f8,f8[2C],f8[1C],f8[2C],f8[2C],f8[2C]",
    ],
    "rotation": [
        "f8[2C],f8[3C]",
    ],
    "euler_rates": [
        "f8[2C],f8[2C],f8[2C]",
    ],
    "rotation_rates": [
        "f8[2C],f8[2C],f8[3C],f8[2C]",
    ],
    "gravity_tilt": [
        "f8[2C],f8[2C],f8[1C],f8[1C],f8,f8[2C],f8[2C]",
    ],
    "attitude_project": [
        "f8[2C],f8[2C],f8[1C],f8,f8[1C],f8[1C],f8[1C]",
    ],
    "interp_imu": [
        "f8[1C],f8[2C],f8[1C],f8[2C],f8[2C],f8[2C]",
    ],
    "ins_pose": [
        "f8[1C],f8[2C],f8[1C],f8[2C],f8[1C],f8[1C],f8[2C],f8[2C],f8[2C],f8[2C],f8[1C]",
    ],
    "ins_attitude": [
        "f8[2C],f8[2C],f8[1C],f8,f8[2C],f8[1C],f8[1C],f8[1C],f8[1C]",
        "f8[2],f8[2C],f8[1C],f8,f8[2C],f8[1C],f8[1C],f8[1C],f8[1C]",
    ],
    "attitude_yaw": [
        "f8[2C],f8[2C],f8[1C],f8,f8[1C],f8[1C],f8[1C],f8[1C],f8[1C]",
        "f8[2],f8[2C],f8[1C],f8,f8[1C],f8[1C],f8[1C],f8[1C],f8[1C]",
    ],
    "spin_inputs": [
        "f8[2C],f8[2C],f8[2C],f8[2],f8[1C],f8[1C],f8[1C],f8[2C],f8[2C]",
    ],
    "drive_torque": [
        "f8[1C],f8[1C],f8,f8,f8[2C],f8,f8,f8[1C],f8,f8[2C]",
    ],
    "odometry": [
        "f8[1C],f8,f8[1C],f8[1C],f8,f8,f8,f8[1C],f8[2C]",
    ],
    "target_speed_terms": [
        "f8[1C],f8[1C],f8[1C],f8,f8,f8,b1[1C],f8[1C],f8[1C]",
    ],
    "mat_vec": [
        "f8[3C],f8[2C],f8[2C]",
    ],
    "table_rows": [
        "f8[2C],i8,i8,b1,i8,i8,f8,f8[2C]",
    ],
    "times_const": [
        "f8[2C],f8[2C],f8[2C]",
    ],
}
bind(globals())
