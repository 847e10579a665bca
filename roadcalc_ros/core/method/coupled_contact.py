"""System AB (paper eq. 38) with the contact surrogate at each wheel.

The same RK4 driver as the diagonal and nonlinear surrogates
(:func:`roadcalc_ros.core.coupled.integrate_ab`: step = sample period, ``u`` between samples
from the 8-point Lagrange interpolant the inversion uses); only the wheel terms differ
(:mod:`roadcalc_ros.core.models.surrogates.contact`):

* load on the spindle: the contact laws of the surrogate state; of the spindle acceleration
  only ``M~ aR_z`` enters (the belt mass in the vertical chain), so the algebraic loop of
  eq. 46 is the scalar ``(1 - M~/m_u) Fz = N + M~ a0_z`` per wheel (``a0`` the spindle
  acceleration under zero load), solved exactly;
* the surrogate state ``(q_b, v_b)`` (4, 6) each (slots of the contact model) moves by
  :func:`~roadcalc_ros.core.models.surrogates.contact.state_derivative`.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from ..coupled import (_N_A, _apply_load, _spindle_acc, _spindle_pos_vel, integrate_ab,
                       load_gain)
from ..models.surrogates import contact as _ct
from ..step1 import Guide, Step1Stream
from ..surrogate import WHEELS
from ..vehicle import VehicleModel

__all__ = ["simulate_coupled_contact", "contact_start", "contact_rest"]


def _params(params):
    if not isinstance(params, Mapping) or any(not isinstance(params.get(w), _ct.ContactParams)
                                              for w in WHEELS):
        raise ValueError("simulate_coupled_contact: 'params' must map each of fl, fr, rl, rr "
                         "to ContactParams")
    return [params[w] for w in WHEELS]


def contact_start(params: Mapping, q_r0, v_r0, a_r0, wrench0):
    """Surrogate start (4, 6) x2 from the first measured sample (eq. 47, as the inversion)."""
    out = [_ct.start_state(params[w], q_r0[j], v_r0[j], a_r0[j], wrench0[j])
           for j, w in enumerate(WHEELS)]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def contact_rest(params: Mapping, q_r0, v_r0, a_r0, u0):
    """Surrogate start (4, 6) x2 at rest over the road sample u0 (a variant's start)."""
    out = [_ct.rest_state(params[w], q_r0[j], v_r0[j], a_r0[j], u0[j])
           for j, w in enumerate(WHEELS)]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def simulate_coupled_contact(model: VehicleModel, params: Mapping, t, u, x0, q_b0, v_b0, *,
                             guide: Guide | None = None, stencil: int = 8, progress=None):
    """System AB with contact surrogates; arguments and result as
    :func:`roadcalc_ros.core.coupled.simulate_coupled`."""
    if not isinstance(model, VehicleModel):
        raise ValueError("simulate_coupled_contact: 'model' must be a VehicleModel")
    plist = _params(params)
    t = np.asarray(t, dtype=float)
    n = t.size
    if t.ndim != 1 or n < 2:
        raise ValueError(f"simulate_coupled_contact: 't' must have shape (n,), n >= 2")
    h = (t[-1] - t[0]) / (n - 1)
    u = np.asarray(u, dtype=float)
    if u.shape != (4, n, 6) or not np.all(np.isfinite(u)):
        raise ValueError(f"simulate_coupled_contact: 'u' must be finite of shape (4, {n}, 6), "
                         f"got {u.shape}")
    zero_w = np.zeros((4, 6))
    if guide is not None:
        s1 = Step1Stream(model, float(h), np.asarray(x0, dtype=float), guide=guide, t0=float(t[0]))
        xa0 = s1._x.copy()

        def f_a(k2, xa):
            return s1._f(k2, xa, zero_w)
    else:
        xa0 = np.asarray(x0, dtype=float).copy()

        def f_a(k2, xa):
            return model.rhs(t[0] + 0.5 * k2 * h, xa, zero_w)
    na = xa0.size
    mt = np.array([p["vertical"]["hub_mass"] for p in plist])
    mu = np.asarray(model.m_u, dtype=float)
    p0 = plist[0]
    same = all(p == p0 for p in plist)

    def f_full(k2, z, uk):
        xa = z[:na]
        x = xa[:_N_A]
        qb = z[na:na + 24].reshape(4, 6)
        vb = z[na + 24:].reshape(4, 6)
        qr, vr = _spindle_pos_vel(x)
        xd0 = f_a(k2, xa)
        a0 = _spindle_acc(x, xd0[:_N_A])
        if same:
            # one parameter set: the wheels are the leading axis of every array
            k = _ct._kinematics(p0, qr, vr, qb, vb)
            fh = _ct._contact_load(p0, k, qb)
            # eq. 46's algebraic loop, z only: Fz = N + M~ (a0_z + Fz / m_u)
            fh[:, 2] = (fh[:, 2] + mt * a0[:, 2]) / (1.0 - mt / mu)
            w = _ct._to_road(k["c"], k["s"], fh)
            dq, dv = _ct._derivative(p0, k, qr, vr, qb, vb, uk)
        else:
            w = np.empty((4, 6))
            dq = np.empty((4, 6))
            dv = np.empty((4, 6))
            for j, p in enumerate(plist):
                k = _ct._kinematics(p, qr[j], vr[j], qb[j], vb[j])
                fh = _ct._contact_load(p, k, qb[j])
                fh[2] = (fh[2] + mt[j] * a0[j, 2]) / (1.0 - mt[j] / mu[j])
                w[j] = _ct._to_road(k["c"], k["s"], fh)
                dq[j], dv[j] = _ct._derivative(p, k, qr[j], vr[j], qb[j], vb[j], uk[j])
        zd = np.empty_like(z)
        zd[:na] = xd0
        zd[:_N_A] = _apply_load(model, x, xd0[:_N_A], w)
        zd[na:na + 24] = dq.ravel()
        zd[na + 24:] = dv.ravel()
        G = load_gain(model, x)
        return zd, w, qr, vr, a0 + np.einsum("jab,jb->ja", G, w)

    def f_stage(k2, z, uk):
        return f_full(k2, z, uk)[0]

    z0 = np.concatenate((xa0, np.asarray(q_b0, dtype=float).ravel(),
                         np.asarray(v_b0, dtype=float).ravel()))
    return integrate_ab(f_full, f_stage, t, h, u, z0, n_a=na, n_state=_N_A, substeps=1,
                        stencil=stencil, progress=progress, name="simulate_coupled_contact")
