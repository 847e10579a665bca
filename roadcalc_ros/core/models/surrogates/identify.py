"""Identification of the contact surrogate from virtual rig tests of the detailed tire.

``roadcalc fit-surrogate`` (issue 13): the parameters of
:mod:`roadcalc_ros.core.models.surrogates.contact` from tests of
:class:`roadcalc_ros.core.models.tire.DetailedTire` at the drive's speed ``V`` and wheel load ``Fz``,
each a least-squares fit with its parameters' standard errors
(``sqrt(diag(s^2 (J^T J)^-1))``, ``s^2`` the residual variance) and its residual (relative RMS
of the fitted surrogate against the tire over the test):

=====================  ==================================================  ======================
test                   tire on a flat rig road                             parameters
=====================  ==================================================  ======================
vertical static        deflection 0.5 .. 35 mm, Fz                          c1, c2 (radius law);
                       loads 0.4 .. 1.7 Fz, tangent stiffness of the chain k_road, progressive
vertical dynamic       deflection sine 1 .. 20 Hz at Fz, 1st harmonic      d_body
rolling radius         free rolling (Fx = 0) at 0.5 .. 1.5 Fz: V / omega   breff, dreff, freff
longitudinal sweep     slip -0.4 .. 0.4 % at 0.5 .. 1.5 Fz: Fx, My             kx, rolling
lateral sweep          slip angle -0.6 .. 0.6 deg at 0.5 .. 1.5 Fz: Fy,    ky, mx_fy, trail,
                       Mx, Mz                                              trail_load
camber                 camber -2 .. 2 deg at 0.5 .. 1.5 Fz: Fy, Mx, Mz     camber, mx_camber,
                                                                           mz_camber
relaxation steps       step of slip angle / slip ratio at V: Fy(t), Fx(t)  sigma (lat., long.)
cleat                  rolling over a 10 mm x 50 mm cleat at V, axle       (validation: the
                       height fixed; inverted with the fitted surrogate    inverted road plane
                                                                           against the tire's)
=====================  ==================================================  ======================

Not identifiable from the massless detailed tire (set, with the reason in the YAML): the belt
mass ``M = M~`` (1 kg: the tire has no belt inertia; small keeps the belt mode at ~150 Hz,
above the measured band), the sidewall stiffness ``K_B`` (only its series combination with the
road spring is seen; 5e5 N/m as config/surrogate.yaml), the twist stiffness ``K_psi`` (the tire
has no patch twist; any value, it only scales ``u_rz``), the road filter ``T`` (2 ms: short
against the band, long against the 1 ms step of system AB) and the floors.

Only numpy/scipy and the core.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from roadcalc_ros.core.models.road import Cleat, CompositeRoad, FlatRoad
from roadcalc_ros.core.models.surrogates.contact import ContactParams, invert_contact
from roadcalc_ros.core.models.tire import DetailedTire, TireParams

__all__ = ["fit_contact", "FitReport", "yaml_text", "TANGENT_RANGE"]

#: loads (x the operating point's) over which the vertical chain's tangent stiffness is fitted
TANGENT_RANGE = (0.4, 1.7)


class FitReport:
    """Per test: ``tests[name] = {"residual": {channel: rel. RMS}, "params": {key: (value,
    standard error)}}`` plus ``operating_point``."""

    def __init__(self, speed, load):
        self.operating_point = {"speed": float(speed), "load": float(load)}
        self.tests = {}

    def add(self, name, residual, params):
        self.tests[name] = {"residual": {k: float(v) for k, v in residual.items()},
                            "params": {k: (float(v), float(s)) for k, (v, s) in params.items()}}

    def lines(self):
        out = [f"operating point: V = {self.operating_point['speed']:.3f} m/s, "
               f"Fz = {self.operating_point['load']:.0f} N"]
        for name, t in self.tests.items():
            res = ", ".join(f"{c} {v:.2e}" for c, v in t["residual"].items())
            out.append(f"{name}: residual {res}")
            for k, (v, s) in t["params"].items():
                rel = abs(s / v) if v else float("nan")
                out.append(f"    {k} = {v:.6g} +- {s:.2g} ({rel:.1e} rel.)")
        return out


def _lsq_linear(X, y):
    """Least squares y ~ X b: (b, standard errors, residual vector)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    y = np.asarray(y, dtype=float)
    b, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ b
    dof = max(len(y) - X.shape[1], 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(X.T @ X)
    return b, np.sqrt(np.maximum(np.diag(cov), 0.0)), r


def _lsq(fun, x0, **kw):
    """scipy least_squares with standard errors from the Jacobian at the solution."""
    res = least_squares(fun, x0, **kw)
    J = res.jac
    dof = max(len(res.fun) - len(x0), 1)
    s2 = float(res.fun @ res.fun) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    return res.x, np.sqrt(np.maximum(np.diag(cov), 0.0)), res.fun


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    den = np.sqrt(np.mean(b * b))
    return float(np.sqrt(np.mean((a - b) ** 2)) / den) if den > 0 else float("nan")


class _Rig:
    """The detailed tire on a flat rig road at speed V (wheel centre over x = 0)."""

    def __init__(self, tire: DetailedTire, speed):
        self.tire = tire
        self.V = float(speed)
        self.road = FlatRoad()

    def rho(self, fz):
        return float(self.tire.static_deflection(fz))

    def pose(self, rho, gamma=0.0):
        pos = np.zeros(6)
        pos[2] = self.tire.p.r0 - rho
        pos[3] = -gamma
        vel = np.zeros(6)
        vel[0] = self.V
        vel[4] = self.V / float(self.tire.effective_rolling_radius(rho))   # free rolling
        return pos, vel

    def steady(self, fz, kappa=0.0, alpha=0.0, gamma=0.0):
        rho = self.rho(fz)
        pos, vel = self.pose(rho, gamma)
        out = self.tire.evaluate(0.0, pos, vel, self.road, np.array([kappa, alpha]))
        return out.wrench, rho


def fit_contact(tire_params, speed, load, *, k_body=5.0e5, belt_mass=1.0, base=None,
                cleat=True):
    """Fit the contact surrogate to the detailed tire at speed [m/s] and wheel load [N].

    Returns ``(ContactParams, FitReport)``.
    """
    if isinstance(tire_params, dict):
        tire_params = TireParams.from_dict(tire_params)
    tire = DetailedTire(tire_params)
    tp = tire.p
    V, F0 = float(speed), float(load)
    if not (math.isfinite(V) and V > 1.0):
        raise ValueError(f"fit-surrogate: speed must be > 1 m/s, got {speed}")
    if not (math.isfinite(F0) and F0 > 100.0):
        raise ValueError(f"fit-surrogate: load must be > 100 N, got {load}")
    rig = _Rig(tire, V)
    rep = FitReport(V, F0)
    base = ContactParams() if base is None else base
    vals = {g: dict(kv) for g, kv in base.values.items()}
    vals["radius"]["r0"] = tp.r0
    vals["radius"]["fz0"] = F0

    # --- vertical static: the radius law, then the chain's road spring -------------------
    rho = np.linspace(0.5e-3, 35e-3, 40)
    fz = np.array([rig.tire.evaluate(0.0, *rig.pose(r), rig.road, np.zeros(2)).fz for r in rho])
    b, se, r = _lsq_linear(np.stack([rho, rho * rho], axis=1), fz)
    vals["radius"]["c1"], vals["radius"]["c2"] = float(b[0]), float(max(b[1], 0.0))
    res_static = _rel(fz - r, fz)
    # the chain's road spring: fitted on the *tangent* stiffness over the loads the drive's
    # large cycles span (TANGENT_RANGE x Fz; the shipped drives' Fz reaches 0.41-1.69 x the
    # static load). Every load change and the rainflow damage see the tangent; the absolute
    # deflection does not matter (the springs have zero rest length, u_z absorbs it). The
    # series K_B makes the chain less progressive than the tire: fitted on the deflection over
    # 0.25-2.25 Fz the tangent was +1.4 % at 0.5 Fz and -2.2 % at 1.6 Fz, where the peaks of
    # the few cycles that carry most of the Fz damage lie (issue 13: var1's Fz damage 0.98-0.99
    # on every wheel, var7's front over and rear under).
    loads = np.linspace(TANGENT_RANGE[0], TANGENT_RANGE[1], 27) * F0
    rho_t = np.array([rig.rho(f) for f in loads])
    kt_t = tp.cz1 + 2.0 * tp.cz2 * rho_t

    def tangent(x):
        k0, c = x
        f = loads / k0
        d = 2 * f / (1 + np.sqrt(1 + 4 * c * f))
        return 1.0 / (1.0 / k_body + 1.0 / (k0 * (1.0 + 2.0 * c * d)))

    x, sx, rr = _lsq(lambda x: tangent(x) / kt_t - 1.0, [2.6e5, 30.0],
                     bounds=([1e4, 0.0], [1e7, 1e4]), x_scale=[1e5, 10.0])
    vals["vertical"].update(k_body=float(k_body), k_road=float(x[0]), progressive=float(x[1]),
                            mass=float(belt_mass), hub_mass=float(belt_mass))
    rep.add("vertical static", {"Fz (radius law)": res_static,
                                "tangent stiffness of the chain": float(np.sqrt(np.mean(rr ** 2)))},
            {"radius.c1": (b[0], se[0]), "radius.c2": (b[1], se[1]),
             "vertical.k_road": (x[0], sx[0]), "vertical.progressive": (x[1], sx[1])})

    # --- vertical dynamic: first harmonic of Fz for a deflection sine ----------------------
    rho_s = rig.rho(F0)
    freqs = np.array([1.0, 2.0, 4.0, 8.0, 13.0, 20.0])
    amp = 0.2e-3
    kt = []
    for f in freqs:
        w = 2 * np.pi * f
        tt = np.arange(64) / (64 * f)
        F = []
        for ti in tt:
            pos, vel = rig.pose(rho_s + amp * math.sin(w * ti))
            vel[2] = -amp * w * math.cos(w * ti)          # rho' = -z'
            F.append(rig.tire.evaluate(0.0, pos, vel, rig.road, np.zeros(2)).fz)
        F = np.asarray(F)
        c1 = 2 * np.mean(F * np.sin(w * tt))             # in phase with rho
        c2 = 2 * np.mean(F * np.cos(w * tt))             # with rho'
        kt.append((c1 + 1j * c2) / amp)
    kt = np.asarray(kt)
    pv = ContactParams(vals).vertical
    delta = float(pv.phi_inverse(F0))
    ku = float(pv.dphi(delta))
    m = belt_mass

    def k_sur(db):
        w = 2 * np.pi * freqs
        zb = k_body + 1j * w * db
        return zb * (ku - m * w * w) / (zb + ku - m * w * w) + m * w * w

    def resid(x):
        e = (k_sur(x[0]) - kt) / np.abs(kt)
        return np.concatenate([e.real, e.imag])

    x, sx, rr = _lsq(resid, [600.0], bounds=([1.0], [1e5]))
    vals["vertical"]["d_body"] = float(x[0])
    e = np.abs(k_sur(x[0]) - kt) / np.abs(kt)
    rep.add("vertical dynamic", {"|K| 1-20 Hz (max)": float(e.max())},
            {"vertical.d_body": (x[0], sx[0])})

    # --- rolling radius: free rolling ---------------------------------------------------
    lo = np.linspace(0.5, 1.5, 11) * F0
    rr_rho = np.array([rig.rho(f) for f in lo])
    r_e = []
    for rh in rr_rho:
        pos, vel = rig.pose(rh)
        # slip speed is linear in the spin: the spin of zero slip speed from two evaluations
        d0 = rig.tire.evaluate(0.0, pos, vel, rig.road, np.zeros(2)).state_dot[0]
        vel2 = vel.copy()
        vel2[4] *= 1.001
        d1 = rig.tire.evaluate(0.0, pos, vel2, rig.road, np.zeros(2)).state_dot[0]
        om = vel[4] - d0 * (vel2[4] - vel[4]) / (d1 - d0)
        r_e.append(V / om)
    r_e = np.asarray(r_e)
    c1v = vals["radius"]["c1"]

    def re_model(x):
        rho0 = F0 / c1v
        rd = rr_rho / rho0
        return tp.r0 - rho0 * (x[1] * np.arctan(x[0] * rd) + x[2] * rd)

    x, sx, rr = _lsq(lambda x: (re_model(x) - r_e) / tp.r0, [8.0, 0.25, 0.07],
                     bounds=([0.0, 0.0, 0.0], [100.0, 5.0, 5.0]))
    vals["radius"].update(breff=float(x[0]), dreff=float(x[1]), freff=float(x[2]))
    rep.add("rolling radius", {"r_e": _rel(re_model(x), r_e)},
            {"radius.breff": (x[0], sx[0]), "radius.dreff": (x[1], sx[1]),
             "radius.freff": (x[2], sx[2])})

    cp = ContactParams(vals)
    sweep_loads = np.linspace(0.5, 1.5, 5) * F0
    dn = (sweep_loads - F0) / F0

    # --- longitudinal slip sweep ---------------------------------------------------------
    kap = np.linspace(-0.004, 0.004, 9)      # the drive's slips: within the linear range
    ck, fx_all, my_all, rl_all, n_all = [], [], [], [], []
    for N in sweep_loads:
        W = np.array([rig.steady(N, kappa=k)[0] for k in kap])
        rl = tp.r0 - rig.rho(N)
        b, _, _ = _lsq_linear(kap[:, None], W[:, 0])
        ck.append(b[0] / N)
        fx_all.append(W[:, 0]), my_all.append(W[:, 4]), rl_all.append(rl), n_all.append(N)
    b, se, _ = _lsq_linear(np.stack([np.ones(5), dn, dn * dn], axis=1), np.asarray(ck))
    vals["longitudinal"]["kx"] = [float(v) for v in b]
    # rolling resistance: My + r_l Fx = -c_rr N (tanh ~ 1 at the drive's spin)
    yy = np.concatenate([my + rl * fx for my, fx, rl in zip(my_all, fx_all, rl_all)])
    xx = np.concatenate([np.full(kap.size, -N) for N in n_all])
    brr, serr, _ = _lsq_linear(xx[:, None], yy)
    vals["moments"]["rolling"] = float(brr[0])
    cp = ContactParams(vals)
    pred_fx = np.concatenate([cp.c_kappa(N) * kap for N in n_all])
    pred_my = np.concatenate([-rl * cp.c_kappa(N) * kap - brr[0] * N
                              for N, rl in zip(n_all, rl_all)])
    rep.add("longitudinal slip", {"Fx": _rel(pred_fx, np.concatenate(fx_all)),
                                  "My": _rel(pred_my, np.concatenate(my_all))},
            {"longitudinal.kx[0]": (b[0], se[0]), "longitudinal.kx[1]": (b[1], se[1]),
             "longitudinal.kx[2]": (b[2], se[2]), "moments.rolling": (brr[0], serr[0])})

    # --- lateral slip sweep ----------------------------------------------------------------
    alp = np.linspace(-0.01, 0.01, 9)
    ca, fy_all, mx_all, mz_all, trail = [], [], [], [], []
    for N in sweep_loads:
        W = np.array([rig.steady(N, alpha=a)[0] for a in alp])
        b1, _, _ = _lsq_linear(alp[:, None], W[:, 1])
        ca.append(b1[0] / N)
        b2, _, _ = _lsq_linear(W[:, 1:2], W[:, 5])
        trail.append(-b2[0])
        fy_all.append(W[:, 1]), mx_all.append(W[:, 3]), mz_all.append(W[:, 5])
    b, se, _ = _lsq_linear(np.stack([np.ones(5), dn, dn * dn], axis=1), np.asarray(ca))
    vals["lateral"]["ky"] = [float(v) for v in b]
    bt, set_, _ = _lsq_linear(np.stack([np.ones(5), dn], axis=1), np.asarray(trail))
    vals["moments"]["trail"] = float(bt[0])
    vals["moments"]["trail_load"] = float(bt[1] / bt[0])
    # Mx = (r_l + mx_fy N / N0) Fy
    yy = np.concatenate([mx - (tp.r0 - rig.rho(N)) * fy for mx, fy, N in
                         zip(mx_all, fy_all, sweep_loads)])
    xx = np.concatenate([N / F0 * fy for fy, N in zip(fy_all, sweep_loads)])
    bm, sem, _ = _lsq_linear(xx[:, None], yy)
    vals["moments"]["mx_fy"] = float(bm[0])
    cp = ContactParams(vals)
    pfy = [cp.c_alpha(N) * alp for N in sweep_loads]
    pmx = [(tp.r0 - rig.rho(N) + bm[0] * N / F0) * f for f, N in zip(pfy, sweep_loads)]
    pmz = [-bt[0] * (1 + bt[1] / bt[0] * d) * f for f, d in zip(pfy, dn)]
    rep.add("lateral slip", {"Fy": _rel(np.concatenate(pfy), np.concatenate(fy_all)),
                             "Mx": _rel(np.concatenate(pmx), np.concatenate(mx_all)),
                             "Mz": _rel(np.concatenate(pmz), np.concatenate(mz_all))},
            {"lateral.ky[0]": (b[0], se[0]), "lateral.ky[1]": (b[1], se[1]),
             "lateral.ky[2]": (b[2], se[2]), "moments.trail": (bt[0], set_[0]),
             "moments.trail_load": (bt[1] / bt[0], set_[1] / abs(bt[0])),
             "moments.mx_fy": (bm[0], sem[0])})

    # --- camber ---------------------------------------------------------------------------
    gam = np.linspace(-0.035, 0.035, 9)
    rows = []
    for N in sweep_loads:
        W = np.array([rig.steady(N, gamma=g)[0] for g in gam])
        rl = tp.r0 - rig.rho(N)
        for g, w in zip(gam, W):
            rows.append((N, g, rl, w[1], w[3], w[5]))
    rows = np.asarray(rows)
    Nn, G, RL, FY, MX, MZ = rows.T
    bc, sec, _ = _lsq_linear((Nn * G)[:, None], FY)
    bmx, semx, _ = _lsq_linear((Nn * G)[:, None], MX - (RL + bm[0] * Nn / F0) * FY)
    tN = bt[0] * (1 + bt[1] / bt[0] * (Nn - F0) / F0)
    bmz, semz, _ = _lsq_linear((Nn * G)[:, None], MZ + tN * FY)
    vals["lateral"]["camber"] = float(bc[0])
    vals["moments"]["mx_camber"] = float(bmx[0])
    vals["moments"]["mz_camber"] = float(bmz[0])
    pfy = bc[0] * Nn * G
    rep.add("camber", {"Fy": _rel(pfy, FY),
                       "Mx": _rel((RL + bm[0] * Nn / F0) * pfy + bmx[0] * Nn * G, MX),
                       "Mz": _rel(-tN * pfy + bmz[0] * Nn * G, MZ)},
            {"lateral.camber": (bc[0], sec[0]), "moments.mx_camber": (bmx[0], semx[0]),
             "moments.mz_camber": (bmz[0], semz[0])})

    # --- relaxation steps -----------------------------------------------------------------
    cp = ContactParams(vals)
    dt = 2e-4
    tt = np.arange(0, 0.08, dt)
    rho_s = rig.rho(F0)
    steps = {}
    for name, slot in (("lateral", 1), ("longitudinal", 0)):
        pos, vel = rig.pose(rho_s)
        if slot == 1:
            vel[1] = -V * 0.004                       # slip angle step 0.004 rad
        else:
            vel[4] *= 1.004                           # slip ratio step ~0.004
        st = np.zeros(2)
        F = []
        for _ in tt:
            def rhs(s):
                return rig.tire.evaluate(0.0, pos, vel, rig.road, s).state_dot
            out = rig.tire.evaluate(0.0, pos, vel, rig.road, st)
            F.append(out.wrench[slot])
            k1 = rhs(st)
            k2 = rhs(st + 0.5 * dt * k1)
            k3 = rhs(st + 0.5 * dt * k2)
            k4 = rhs(st + dt * k3)
            st = st + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = np.asarray(F)
        steps[name] = (F, F[-1] / (1 - math.exp(-V * tt[-1] / 0.1)))

        def resid(x, F=F):
            finf, sig = x
            return (finf * (1 - np.exp(-V * tt / sig)) - F) / np.abs(F).max()

        x, sx, rr = _lsq(resid, [F[-1], 0.2], bounds=([-1e5, 1e-3], [1e5, 5.0]))
        vals[name]["sigma"] = float(x[1])
        rep.add(f"relaxation ({name})",
                {("Fy" if slot == 1 else "Fx"): float(np.sqrt(np.mean(rr ** 2)))},
                {f"{name}.sigma": (x[1], sx[1])})
    cp = ContactParams(vals)

    # --- cleat: invert the tire's loads with the fitted surrogate ---------------------------
    if cleat:
        cp_val = _cleat_check(tire, cp, V, F0)
        rep.add("cleat (validation)", cp_val, {})
    return cp, rep


def _cleat_check(tire, cp, V, F0):
    """Roll the tire over a cleat (axle height fixed, free-rolling spin), invert its loads with
    the surrogate: the recovered forward slope against the tire's effective road plane."""
    road = CompositeRoad([FlatRoad(), Cleat(1.0, 0.01, 0.05)])
    h = 1e-3
    x = np.arange(-2.5, 1.8, V * h)     # 0.3 s of flat road before the cleat at x = 1 m
    n = x.size
    t = np.arange(n) * h
    rho_s = float(tire.static_deflection(F0))
    q_r = np.zeros((n, 6))
    v_r = np.zeros((n, 6))
    q_r[:, 0], q_r[:, 2] = x, tire.p.r0 - rho_s
    v_r[:, 0] = V
    v_r[:, 4] = V / float(tire.effective_rolling_radius(rho_s))
    q_r[:, 4] = v_r[:, 4] * t
    a_r = np.zeros((n, 6))
    W = np.empty((n, 6))
    sx_t = np.empty(n)
    cache = tire.envelope_cache(road, np.zeros(1), x[0] - 0.5, x[-1] + 0.5)
    st = np.zeros(2)
    sub = 8
    for k in range(n):
        out = tire.evaluate(t[k], q_r[k], v_r[k], cache, st)
        W[k] = out.wrench
        sx_t[k] = cache.lookup(np.array([x[k]]))[1][0]
        for i in range(sub):                          # RK4 of the slip states
            hs = h / sub
            pk = q_r[k].copy()
            def rhs(s, dtau):
                pp = pk.copy()
                pp[0] += V * dtau
                return tire.evaluate(0.0, pp, v_r[k], cache, s).state_dot
            tau = i * hs
            k1 = rhs(st, tau)
            k2 = rhs(st + 0.5 * hs * k1, tau + 0.5 * hs)
            k3 = rhs(st + 0.5 * hs * k2, tau + 0.5 * hs)
            k4 = rhs(st + hs * k3, tau + hs)
            st = st + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    inv = invert_contact(cp, t, q_r, v_r, a_r, W)
    sl = slice(150, n - 10)
    return {"slope max |s_x - tire| [rad]": float(np.abs(inv.q_b[sl, 4] - sx_t[sl]).max()),
            "slope peak tire [rad]": float(np.abs(sx_t).max()),
            "Fx peak tire [N]": float(np.abs(W[:, 0]).max())}


_EXPLAIN = {
    "vertical": [
        "vertical chain (nonlinear surrogate's): belt mass on sidewall K_B || D_B, road spring",
        "phi(d) = k_road d (1 + progressive d), lift-off. k_road, progressive: vertical static",
        "test (chain tangent stiffness vs the tire's over 0.4..1.7 Fz); d_body: vertical dynamic",
        "(|K| 1..20 Hz). NOT identifiable from the massless tire: mass = hub_mass (1 kg: no belt",
        "inertia in the tire; small keeps the belt mode ~150 Hz above the band) and k_body (only",
        "its series combination with the road spring is seen; 5e5 N/m as config/surrogate.yaml).",
    ],
    "radius": [
        "r0: the tire's unloaded radius; deflection law N = c1 rho + c2 rho^2 (vertical static);",
        "effective rolling radius r_e(rho) = r0 - rho0 (dreff atan(breff rho/rho0) + freff",
        "rho/rho0), rho0 = fz0/c1 (rolling-radius test: V/omega of free rolling); fz0 = the",
        "drive's wheel load (the operating point).",
    ],
    "longitudinal": [
        "slip stiffness C_k(N) = N (kx0 + kx1 dN + kx2 dN^2), dN = (N - fz0)/fz0 [-]",
        "(slip sweeps at 0.5..1.5 fz0); sigma: relaxation length [m] (slip-ratio step).",
    ],
    "lateral": [
        "cornering stiffness C_a(N) = N (ky0 + ky1 dN + ky2 dN^2) [1/rad] (slip-angle sweeps);",
        "sigma [m] (slip-angle step); camber: camber thrust Fy = camber N gamma (camber sweep).",
    ],
    "moments": [
        "Mx = (r_l + mx_fy N/fz0) F_yc + mx_camber N gamma; My = -r_l F_xc - rolling N",
        "tanh(omega/omega_eps); Mz = -trail (1 + trail_load dN) F_yc + mz_camber N gamma +",
        "twist tau. twist [N m/rad] is NOT identifiable (the tire has no patch twist): it only",
        "scales u_rz. omega_eps: the detailed tire's.",
    ],
    "road": [
        "filter T [s] of the road plane and twist: 2 ms, short against the measured band",
        "(150 Hz), long enough against the 1 ms RK4 step of system AB (h/T = 0.5); load_floor",
        "[N]: the force laws use max(N, load_floor) (invertible through a lift-off);",
        "speed_floor [m/s] of the slip laws. Set, not fitted.",
    ],
}


def yaml_text(cp: ContactParams, rep: FitReport, *, source="") -> str:
    """The commented YAML that ``--surrogate`` takes (model: contact)."""
    lines = ["# Contact tire surrogate (roadcalc_ros/core/models/surrogates/contact.py), written by",
             "# `roadcalc fit-surrogate`" + (f" {source}" if source else "") + ": fitted to the",
             "# detailed tire (core/tire.py) in virtual rig tests at the drive's operating point.",
             "# SI units, angles in rad. Fit report (residual = relative RMS of the fitted",
             "# surrogate against the tire over the test; parameter +- standard error):"]
    lines += ["#   " + ln for ln in rep.lines()]
    lines += ["model: contact", "contact:"]
    for g, kv in cp.values.items():
        lines += [f"  # {ln}" for ln in _EXPLAIN[g]]
        lines.append(f"  {g}:")
        for k, v in kv.items():
            if isinstance(v, bool):
                s = "true" if v else "false"
            elif isinstance(v, list):
                s = "[" + ", ".join(f"{a:.8g}" for a in v) + "]"
            else:
                s = f"{v:.8g}"
            lines.append(f"    {k}: {s}")
    lines += ["# Optional per-wheel overrides of any group above, e.g.",
              "# wheels:", "#   rl: {vertical: {d_body: 700.0}}", "wheels: {}", ""]
    return "\n".join(lines)
