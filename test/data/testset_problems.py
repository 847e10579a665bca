"""Three problems of the Test Set for IVP Solvers, as ``M y' = f(t, y)``.

Source: F. Mazzia, C. Magherini, "Test Set for IVP Solvers", release 2.4,
Department of Mathematics, University of Bari (https://archimede.dm.uniba.it/~testset/),
in the form distributed with the R package deTestSet (GitHub mirror
``cran/deTestSet``): problem definitions from its Fortran sources
(``src/Ex_car.f``, the Test Set's ``transamp.f`` and ``fekete.f``), reference
values at the end time from ``R/ex_reference.R`` (transistor, car axis) and
the Test Set's ``fekete`` reference solution (``feksoln``).

Each problem is a dict with keys ``name``, ``index`` (of the DAE), ``fun``,
``mass`` ((n, n) or (n,)), ``var_index`` ((n,) per variable, RADAU5 NIND),
``y0``, ``t_span``, ``ref`` (solution at ``t_span[1]``).

Only numpy; no file access (loaded by path from the tests and the benchmark).
"""

import numpy as np


def mescd(y, ref, rtol, atol):
    """Mixed error significant correct digits (Test Set definition):
    ``-log10(max_i |y_i - ref_i| / (atol/rtol + |ref_i|))``."""
    err = np.max(np.abs(np.asarray(y) - ref) / (atol / rtol + np.abs(ref)))
    return np.inf if err == 0 else float(-np.log10(err))


# --------------------------------------------------------------------------
# Transistor amplifier, index 1, n = 8, t in [0, 0.2] (Test Set "transamp")
# --------------------------------------------------------------------------
_UB, _UF, _ALPHA, _BETA = 6.0, 0.026, 0.99, 1e-6  # V, V, -, A
_R0 = 1000.0  # Ohm
_RK = 9000.0  # R1..R9, Ohm
_C = [1e-6, 2e-6, 3e-6, 4e-6, 5e-6]  # C1..C5, F


def _transistor_f(t, y):
    ue = 0.1 * np.sin(200.0 * np.pi * t)  # input voltage, V
    fac1 = _BETA * (np.exp((y[1] - y[2]) / _UF) - 1.0)
    fac2 = _BETA * (np.exp((y[4] - y[5]) / _UF) - 1.0)
    return np.array([
        (y[0] - ue) / _R0,
        y[1] / _RK + (y[1] - _UB) / _RK + (1.0 - _ALPHA) * fac1,
        y[2] / _RK - fac1,
        (y[3] - _UB) / _RK + _ALPHA * fac1,
        y[4] / _RK + (y[4] - _UB) / _RK + (1.0 - _ALPHA) * fac2,
        y[5] / _RK - fac2,
        (y[6] - _UB) / _RK + _ALPHA * fac2,
        y[7] / _RK,
    ])


def _transistor_mass():
    c1, c2, c3, c4, c5 = _C
    M = np.zeros((8, 8))
    M[0, :2] = [-c1, c1]
    M[1, :2] = [c1, -c1]
    M[2, 2] = -c2
    M[3, 3:5] = [-c3, c3]
    M[4, 3:5] = [c3, -c3]
    M[5, 5] = -c4
    M[6, 6:8] = [-c5, c5]
    M[7, 6:8] = [c5, -c5]
    return M


def transistor():
    y2 = _UB / (_RK / _RK + 1.0)
    return dict(
        name="transistor amplifier", index=1, fun=_transistor_f, mass=_transistor_mass(),
        var_index=np.ones(8, dtype=int),
        y0=np.array([0.0, y2, y2, _UB, y2, y2, _UB, 0.0]),
        t_span=(0.0, 0.2),
        ref=np.array([
            -0.5562145012262709e-2, 0.3006522471903042e1, 0.2849958788608128e1,
            0.2926422536206241e1, 0.2704617865010554e1, 0.2761837778393145e1,
            0.4770927631616772e1, 0.1236995868091548e1,
        ]),
    )


# --------------------------------------------------------------------------
# Fekete problem, stabilised index-2 formulation, n = 160, t in [0, 1000]
# --------------------------------------------------------------------------
_NART = 20  # number of particles on the unit sphere


def _fekete_f(t, y):
    n = _NART
    p = y[: 3 * n].reshape(n, 3)
    q = y[3 * n: 6 * n].reshape(n, 3)
    lam = y[6 * n: 7 * n]
    mu = y[7 * n:]
    d = p[:, None, :] - p[None, :, :]
    rn = np.sum(d * d, axis=2)
    np.fill_diagonal(rn, np.inf)
    force = np.sum(d / rn[:, :, None], axis=1)  # sum_j (p_i - p_j) / |p_i - p_j|^2
    pp = q + 2.0 * mu[:, None] * p
    qp = -0.5 * q + 2.0 * lam[:, None] * p + force  # damping alpha = 0.5
    phi = np.sum(p * p, axis=1) - 1.0  # on the unit sphere
    gpq = 2.0 * np.sum(p * q, axis=1)  # velocity tangential
    return np.concatenate([pp.ravel(), qp.ravel(), phi, gpq])


def _fekete_jac(t, y):
    """Analytic df/dy of the Fekete problem, shape (160, 160)."""
    n = _NART
    p = y[: 3 * n].reshape(n, 3)
    q = y[3 * n: 6 * n].reshape(n, 3)
    lam = y[6 * n: 7 * n]
    mu = y[7 * n:]
    J = np.zeros((8 * n, 8 * n))
    i3 = np.arange(3)
    for i in range(n):
        rp = slice(3 * i, 3 * i + 3)  # rows / cols of p_i
        rq = slice(3 * n + 3 * i, 3 * n + 3 * i + 3)  # rows / cols of q_i
        J[3 * i + i3, 3 * i + i3] = 2.0 * mu[i]  # d pp_i / d p_i
        J[3 * i + i3, 3 * n + 3 * i + i3] = 1.0  # d pp_i / d q_i
        J[rp, 7 * n + i] = 2.0 * p[i]  # d pp_i / d mu_i
        J[3 * n + 3 * i + i3, 3 * n + 3 * i + i3] = -0.5  # d qp_i / d q_i
        J[rq, 6 * n + i] = 2.0 * p[i]  # d qp_i / d lam_i
        J[3 * n + 3 * i + i3, 3 * i + i3] = 2.0 * lam[i]
        d = p[i] - p  # (n, 3)
        r = np.sum(d * d, axis=1)
        r[i] = np.inf
        # d/dp_j of (p_i - p_j) / |p_i - p_j|^2 = -(I / r - 2 d d^T / r^2)
        blocks = np.eye(3)[None] / r[:, None, None] - 2.0 * d[:, :, None] * d[:, None, :] / (
            r[:, None, None] ** 2)
        for j in range(n):
            if j != i:
                J[rq, 3 * j: 3 * j + 3] -= blocks[j]
                J[rq, rp] += blocks[j]
        J[6 * n + i, rp] = 2.0 * p[i]  # d phi_i / d p_i
        J[7 * n + i, rp] = 2.0 * q[i]  # d gpq_i / d p_i
        J[7 * n + i, rq] = 2.0 * p[i]  # d gpq_i / d q_i
    return J


def fekete():
    n = _NART
    p = np.empty((n, 3))
    groups = [  # (particles, alpha(i), beta)
        (range(1, 4), lambda i: 2 * np.pi * i / 3 + np.pi / 13, 3 * np.pi / 8),
        (range(4, 11), lambda i: 2 * np.pi * (i - 3) / 7 + np.pi / 29, np.pi / 8),
        (range(11, 17), lambda i: 2 * np.pi * (i - 10) / 6 + np.pi / 7, -2 * np.pi / 15),
        (range(17, 21), lambda i: 2 * np.pi * (i - 17) / 4 + np.pi / 17, -3 * np.pi / 10),
    ]
    for idx, alpha, beta in groups:
        for i in idx:
            a = alpha(i)
            p[i - 1] = [np.cos(a) * np.cos(beta), np.sin(a) * np.cos(beta), np.sin(beta)]
    y0 = np.concatenate([p.ravel(), np.zeros(5 * n)])
    # consistent multiplier: lambda_i = -p_i . qdot_i(lambda = 0) / 2 (hidden constraint)
    qp = _fekete_f(0.0, y0)[3 * n: 6 * n].reshape(n, 3)
    y0[6 * n: 7 * n] = -np.sum(p * qp, axis=1) / 2.0
    mass = np.concatenate([np.ones(6 * n), np.zeros(2 * n)])
    var_index = np.concatenate([np.ones(6 * n, dtype=int), 2 * np.ones(2 * n, dtype=int)])
    ref = np.zeros(8 * n)
    ref[:60] = [
        -0.4070263380333202, 0.3463758772791802, 0.8451942450030429,
        0.7752934752521549e-1, -0.2628662719972299, 0.9617122871829146,
        0.7100577833343567, 0.1212948055586120, 0.6936177005172217,
        0.2348267744557627, 0.7449277976923311, 0.6244509285956391,
        -0.4341114738782885, 0.8785430442262876, 0.1992720444237660,
        -0.9515059600312596, 0.2203508762787005, 0.2146669498274008,
        -0.6385191643609878, -0.4310833259390688, 0.6375425027722121,
        -0.1464175087914336, -0.9380871635228862, 0.3139337298744690,
        0.5666974065069942, -0.6739221885076542, 0.4740073135462156,
        0.9843259538440293, -0.1696995357819996, -0.4800504290609090e-1,
        0.1464175087914331, 0.9380871635228875, -0.3139337298744656,
        -0.7092757549979014, 0.5264062637139616, -0.4688542938854929,
        -0.8665731819284478, -0.4813878059756024, -0.1315929352982178,
        -0.2347897778700538, -0.8594340408013130, -0.4541441287957579,
        0.5530976940074118, -0.7674370265615124, -0.3242273140037833,
        0.7711050969896927, 0.6357041816577034, 0.3573685519777001e-1,
        0.7103951209379591, 0.2403570431280519, -0.6614886725910596,
        -0.3038208738735660e-1, 0.4501923293640461, -0.8924145871442046,
        -0.5772996158107093, -0.1766763414971813, -0.7971892020969544,
        0.2414481766969039, -0.3416456818373135, -0.9082846503446250,
    ]
    # velocities q and multipliers mu are O(1e-16) in the reference: taken as 0;
    # lambda_i = -4.75 for all particles (ref. values -0.4750000000000000e+01)
    ref[120:140] = -4.75
    return dict(
        name="fekete", index=2, fun=_fekete_f, jac=_fekete_jac, mass=mass, var_index=var_index,
        y0=y0, t_span=(0.0, 1000.0), ref=ref,
    )


# --------------------------------------------------------------------------
# Car axis, index 3, n = 10, t in [0, 3] (Test Set "caraxis")
# --------------------------------------------------------------------------
_EPS, _MASS, _L, _L0, _RB, _W, _G = 1e-2, 10.0, 1.0, 0.5, 0.1, 10.0, 1.0


def _caraxis_f(t, y):
    yb = _RB * np.sin(_W * t)  # bump: height of the right wheel's road point
    xb = np.sqrt(_L * _L - yb * yb)
    xl, yl, xr, yr = y[:4]
    lam1, lam2 = y[8], y[9]
    Ll = np.sqrt(xl * xl + yl * yl)
    Lr = np.sqrt((xr - xb) ** 2 + (yr - yb) ** 2)
    mg = _MASS * _EPS * _EPS * _G / 2.0
    return np.array([
        y[4], y[5], y[6], y[7],
        (_L0 - Ll) * xl / Ll + lam1 * xb + 2.0 * lam2 * (xl - xr),
        (_L0 - Ll) * yl / Ll + lam1 * yb + 2.0 * lam2 * (yl - yr) - mg,
        (_L0 - Lr) * (xr - xb) / Lr - 2.0 * lam2 * (xl - xr),
        (_L0 - Lr) * (yr - yb) / Lr - 2.0 * lam2 * (yl - yr) - mg,
        xb * xl + yb * yl,
        (xl - xr) ** 2 + (yl - yr) ** 2 - _L * _L,
    ])


def caraxis():
    k = _MASS * _EPS * _EPS / 2.0
    return dict(
        name="car axis", index=3, fun=_caraxis_f,
        mass=np.array([1.0, 1.0, 1.0, 1.0, k, k, k, k, 0.0, 0.0]),
        var_index=np.array([1, 1, 1, 1, 2, 2, 2, 2, 3, 3]),
        y0=np.array([0.0, 0.5, 1.0, 0.5, -0.5, 0.0, -0.5, 0.0, 0.0, 0.0]),
        t_span=(0.0, 3.0),
        ref=np.array([
            0.493455784275402809122e-1, 0.496989460230171153861,
            0.104174252488542151681e1, 0.373911027265361256927,
            -0.770583684040972357970e-1, 0.744686658723778553466e-2,
            0.175568157537232222276e-1, 0.770341043779251976443,
            -0.473688659084893324729e-2, -0.110468033125734368808e-2,
        ]),
    )


PROBLEMS = {"transistor": transistor, "fekete": fekete, "caraxis": caraxis}


def caraxis_vectorized():
    """The car axis right-hand side for ``solve_dae(..., vectorized=True)``: ``y`` of shape (10,)
    or (10, k) (one point per column), the result of the same shape. The arithmetic of
    :func:`caraxis_compiled` (``x * x`` for squares) written on rows, so a column of a
    vectorised call equals a single call bit for bit; no list of rows turned into an array."""
    rb, w, L, L0 = _RB, _W, _L, _L0
    mg = _MASS * _EPS * _EPS * _G / 2.0

    def f(t, y):
        yb = rb * np.sin(w * t)
        xb = np.sqrt(L * L - yb * yb)
        xl, yl, xr, yr = y[0], y[1], y[2], y[3]
        lam1, lam2 = y[8], y[9]
        Ll = np.sqrt(xl * xl + yl * yl)
        dxr, dyr = xr - xb, yr - yb
        Lr = np.sqrt(dxr * dxr + dyr * dyr)
        dx, dy = xl - xr, yl - yr
        out = np.empty(y.shape)
        out[0:4] = y[4:8]
        out[4] = (L0 - Ll) * xl / Ll + lam1 * xb + 2.0 * lam2 * dx
        out[5] = (L0 - Ll) * yl / Ll + lam1 * yb + 2.0 * lam2 * dy - mg
        out[6] = (L0 - Lr) * dxr / Lr - 2.0 * lam2 * dx
        out[7] = (L0 - Lr) * dyr / Lr - 2.0 * lam2 * dy - mg
        out[8] = xb * xl + yb * yl
        out[9] = dx * dx + dy * dy - L * L
        return out
    return f


def caraxis_floats():
    """The car axis right-hand side in plain Python on floats (``math``; the state read once
    with ``tolist``, the result one ``np.array`` of ten floats): how a user would write a small
    Python rhs for speed - about half the cost of the Test Set's transcription
    (:func:`_caraxis_f`, numpy scalars and a list of them), the same arithmetic as
    :func:`caraxis_vectorized` (issue 12's "Python rhs" row of benchmarks/bench_speed.py)."""
    import math

    rb, w, L, L0 = _RB, _W, _L, _L0
    mg = _MASS * _EPS * _EPS * _G / 2.0
    sin, sqrt, array = math.sin, math.sqrt, np.array

    def f(t, y):
        yb = rb * sin(w * t)
        xb = sqrt(L * L - yb * yb)
        xl, yl, xr, yr, v0, v1, v2, v3, lam1, lam2 = y.tolist()
        Ll = sqrt(xl * xl + yl * yl)
        dxr, dyr = xr - xb, yr - yb
        Lr = sqrt(dxr * dxr + dyr * dyr)
        dx, dy = xl - xr, yl - yr
        return array((v0, v1, v2, v3,
                      (L0 - Ll) * xl / Ll + lam1 * xb + 2.0 * lam2 * dx,
                      (L0 - Ll) * yl / Ll + lam1 * yb + 2.0 * lam2 * dy - mg,
                      (L0 - Lr) * dxr / Lr - 2.0 * lam2 * dx,
                      (L0 - Lr) * dyr / Lr - 2.0 * lam2 * dy - mg,
                      xb * xl + yb * yl,
                      dx * dx + dy * dy - L * L))
    return f


def caraxis_compiled():
    """The car axis right-hand side as a numba ``@njit`` function (solve_dae then runs its
    compiled loop, core/kernels/dae.py); the same arithmetic as :func:`_caraxis_f` except that
    ``x ** 2`` is ``x * x`` here (numpy's scalar power calls pow(), which differs from the
    product in the last bit now and then)."""
    import numba

    eps, mass, L, L0, rb, w, g = _EPS, _MASS, _L, _L0, _RB, _W, _G

    @numba.njit(cache=False)
    def f(t, y):
        yb = rb * np.sin(w * t)
        xb = np.sqrt(L * L - yb * yb)
        xl, yl, xr, yr = y[0], y[1], y[2], y[3]
        lam1, lam2 = y[8], y[9]
        Ll = np.sqrt(xl * xl + yl * yl)
        Lr = np.sqrt((xr - xb) ** 2 + (yr - yb) ** 2)
        mg = mass * eps * eps * g / 2.0
        out = np.empty(10)
        out[0], out[1], out[2], out[3] = y[4], y[5], y[6], y[7]
        out[4] = (L0 - Ll) * xl / Ll + lam1 * xb + 2.0 * lam2 * (xl - xr)
        out[5] = (L0 - Ll) * yl / Ll + lam1 * yb + 2.0 * lam2 * (yl - yr) - mg
        out[6] = (L0 - Lr) * (xr - xb) / Lr - 2.0 * lam2 * (xl - xr)
        out[7] = (L0 - Lr) * (yr - yb) / Lr - 2.0 * lam2 * (yl - yr) - mg
        out[8] = xb * xl + yb * yl
        out[9] = (xl - xr) ** 2 + (yl - yr) ** 2 - L * L
        return out
    return f
