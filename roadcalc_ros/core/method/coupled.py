"""System AB (paper eq. 38): the vehicle model with a tire surrogate at each wheel, driven by
the virtual road profiles u_j.

Per wheel j, any tire surrogate (:class:`~roadcalc_ros.core.models.surrogates.base.Surrogate`,
the same model and parameters as the inversion; :meth:`Surrogate.coupled_terms`):

* eq. 45: ``M qB'' = K_B (qR - qB) + D_B (vR - vB) + F_U(qB, u)`` (the paper's diagonal
  surrogate: ``F_U = -K_U (qB - u)``; the nonlinear one: progressive with lift-off in z)
* eq. 46: ``V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR``, the wrench input of system A.

Algebraic loop.  ``aR`` (the spindle acceleration) depends on the wrench ``V``.  System A has no
constraints: for a given state its derivative is affine in the spindle loads, and the load of
wheel j only accelerates carrier j and its wheel,
``aR_j = a0_j + G_j V_j`` with ``a0_j`` the spindle acceleration under zero load and

* translation ``G[:3, :3] = I / m_u`` (road axes),
* rotation ``G[3:, 3:] = (E(eta) diag(1/Ix, 0, 1/Iz) + e_y e_y^T / I_s) R_c^T``: the tire torque in
  carrier axes ``R_c^T M`` turns the carrier about x and z, its spin-axis part the wheel (the
  spindle ``ry`` holds carrier pitch + spin), ``E`` maps the carrier's body angular acceleration
  to Cardan-angle accelerations (:func:`roadcalc_ros.core.models.vehicle.euler_accelerations`).

Eq. 46 then is the 6x6 linear system ``(I - M~ G_j) V_j = -K_B (qR - qB) - D_B (vR - vB) + M~ a0_j``
per wheel, solved exactly at every stage (no iteration; a fixed-point iteration would contract
only by ``|M~ G| ~ M~_ry / I_s = 0.7`` per sweep).  The test checks ``G`` against
:meth:`VehicleModel.rhs` (it is linear in the load, so a difference quotient is exact).

Integration: classical RK4 with the step equal to the sample period h (as step 1), states and
wrench at the sample times.  ``u`` at the midpoints ``t_k + h/2`` is the Lagrange interpolant
through ``stencil`` samples (default 8: ``k-3 .. k+4``, shifted at the ends), the interpolation
the inversion uses for its inputs; at the sample times it is the sample.  The error of the
coupled run is then that of RK4, O(h^4), plus O(h^8) of the interpolation.

Speed: for a linear road force (``CoupledTerms.k_road``, the diagonal surrogate) the stage
function runs on Python floats (a scalar twin of :func:`load_gain` / ``_apply_load``, equal to
the numpy path to rounding, tested); ``_impl="numpy"`` selects the numpy path, which every other
surrogate takes (with its ``road_force``).

Guidance: the paper's system AB needs no stabilisation (the surrogates tie the car to the
virtual road).  Optionally (``guide``) the same drift guidance as step 1 is added; then AB
contains exactly the system A of step 1 (guided), which is what Theorem 2 assumes, and its
references (chassis pose, spindle ry) are those of the *reference* drive, so only use it for
the reference vehicle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roadcalc_ros.core.method.step1 import Guide, Step1Stream
from roadcalc_ros.core.models.surrogates import WHEELS, as_surrogate
from roadcalc_ros.core.models.vehicle import VehicleModel, euler_accelerations, rotation_zyx

__all__ = ["CoupledResult", "simulate_coupled", "ab_derivative", "load_gain", "surrogate_start",
           "variant_initial_state", "lagrange_weights"]

_N_A = 69                                 # length of the system-A state (vehicle.py)
_ETA_C = slice(18, 30)                    # carrier Cardan angles (4, 3)
_W_C = slice(48, 60)                      # carrier body angular velocities (4, 3)
_P_C, _V_C = slice(3, 15), slice(33, 45)  # carrier positions / velocities (4, 3)


def lagrange_weights(L: int, theta) -> np.ndarray:
    """Lagrange weights (L - 1, L): row o evaluates the polynomial through nodes 0..L-1 at
    o + theta (a point of interval o of the stencil, 0 <= theta <= 1)."""
    nodes = np.arange(L, dtype=float)
    out = np.ones((L - 1, L))
    x = nodes[:-1] + float(theta)
    for j in range(L):
        for m in range(L):
            if m != j:
                out[:, j] *= (x - nodes[m]) / (nodes[j] - nodes[m])
    return out


def _interpolate(u: np.ndarray, L: int, theta: float) -> np.ndarray:
    """u (4, n, 6) at t_k + theta h, k = 0..n-2 -> (n-1, 4, 6) (module docstring)."""
    n = u.shape[1]
    L = min(L, n)
    k = np.arange(n - 1)
    s = np.clip(k - L // 2 + 1, 0, n - L)            # first stencil node of interval k
    W = lagrange_weights(L, theta)[k - s]            # (n-1, L)
    idx = s[:, None] + np.arange(L)[None, :]         # (n-1, L)
    return np.einsum("kl,wklc->kwc", W, u[:, idx, :])


def load_gain(model: VehicleModel, x: np.ndarray) -> np.ndarray:
    """``G`` (4, 6, 6): spindle acceleration per unit spindle load, ``daR_j / dV_j``.

    Parameters
    ----------
    model : VehicleModel
    x : ndarray (n_state,)

    Returns
    -------
    G : ndarray (4, 6, 6)
        Translation ``I / m_u``; rotation ``(E D + e_y e_y^T / I_s) R_c^T`` (module docstring).
    """
    eta = x[_ETA_C].reshape(4, 3)
    Rc = rotation_zyx(eta)                                          # (4, 3, 3) carrier -> road
    Ic = model.I[1:]                                                # (4, 3) kg m^2
    sf, cf = np.sin(eta[:, 0]), np.cos(eta[:, 0])
    ct, tt = np.cos(eta[:, 1]), np.tan(eta[:, 1])
    # E D: Cardan accelerations from the body angular accelerations [wdx, 0, wdz]
    ED = np.zeros((4, 3, 3))
    ED[:, 0, 0] = 1.0 / Ic[:, 0]
    ED[:, 0, 2] = cf * tt / Ic[:, 2]
    ED[:, 1, 2] = -sf / Ic[:, 2]
    ED[:, 2, 2] = cf / ct / Ic[:, 2]
    ED[:, 1, 1] += 1.0 / model.I_s                                  # spin: Omega' = M_y / I_s
    G = np.zeros((4, 6, 6))
    G[:, 0, 0] = G[:, 1, 1] = G[:, 2, 2] = 1.0 / model.m_u
    G[:, 3:, 3:] = ED @ Rc.transpose(0, 2, 1)
    return G


def _apply_load(model, x, xd0, w):
    """xdot = xdot(zero load) + (d xdot / d load) w: the rows the spindle loads enter."""
    xd = xd0.copy()
    eta = x[_ETA_C].reshape(4, 3)
    Rc = rotation_zyx(eta)
    mt = np.einsum("jik,ji->jk", Rc, w[:, 3:])                      # R_c^T M, carrier axes
    xd[_V_C] += (w[:, :3] / model.m_u[:, None]).ravel()             # Newton, road axes
    Ic = model.I[1:]
    wd = np.zeros((4, 3))
    wd[:, 0] = mt[:, 0] / Ic[:, 0]
    wd[:, 2] = mt[:, 2] / Ic[:, 2]
    xd[_W_C] += wd.ravel()                                          # Euler, carrier x and z
    xd[64:68] += mt[:, 1] / model.I_s                               # spin-axis torque -> wheel
    return xd


def _spindle_pos_vel(x):
    """Spindle pos / vel (4, 6) (as VehicleModel.spindle_state)."""
    eta = x[_ETA_C].reshape(4, 3)
    w = x[_W_C].reshape(4, 3)
    pos = np.empty((4, 6))
    vel = np.empty((4, 6))
    pos[:, :3] = x[_P_C].reshape(4, 3)
    pos[:, 3:] = eta
    pos[:, 4] += x[60:64]
    vel[:, :3] = x[_V_C].reshape(4, 3)
    sf, cf = np.sin(eta[:, 0]), np.cos(eta[:, 0])
    ct, tt = np.cos(eta[:, 1]), np.tan(eta[:, 1])
    s = w[:, 1] * sf + w[:, 2] * cf
    vel[:, 3] = w[:, 0] + s * tt
    vel[:, 4] = w[:, 1] * cf - w[:, 2] * sf + x[64:68]
    vel[:, 5] = s / ct
    return pos, vel


def _spindle_acc(x, xd):
    """Spindle acceleration (4, 6) from state and derivative (as VehicleModel.spindle_state)."""
    acc = np.empty((4, 6))
    acc[:, :3] = xd[_V_C].reshape(4, 3)
    acc[:, 3:] = euler_accelerations(x[_ETA_C].reshape(4, 3), x[_W_C].reshape(4, 3),
                                     xd[_W_C].reshape(4, 3))
    acc[:, 4] += xd[64:68]
    return acc


def surrogate_start(surrogate, q_r0, v_r0, a_r0, *, wrench0=None, u0=None):
    """Initial surrogate state (q_b0, v_b0), each (4, 6), of a Surrogate (or its per-wheel
    parameters, :func:`~roadcalc_ros.core.models.surrogates.as_surrogate`).

    With ``wrench0`` (the measured first sample): the inversion's start, the steady state that
    sample implies (:meth:`Surrogate.start_state`: ``vB = vR``, ``qB = qR + (v_REF - M~ aR) /
    K_B``), so AB starts where step 2 started. With ``u0`` instead (a vehicle whose loads are
    unknown): ``vB = vR`` and eq. 45 at rest relative to the spindle
    (:meth:`Surrogate.rest_state`).
    """
    sur = as_surrogate(surrogate)
    if wrench0 is not None:
        return sur.start_state(q_r0, v_r0, a_r0, wrench0)
    if u0 is not None:
        return sur.rest_state(q_r0, v_r0, a_r0, u0)
    raise ValueError("surrogate_start: give 'wrench0' or 'u0'")


def variant_initial_state(model: VehicleModel, surrogate, ref_pos0, ref_vel0, u0,
                          drive_torque0: float = 0.0, *, template=None) -> np.ndarray:
    """Start state of system A for a vehicle that did not make the reference drive.

    Static equilibrium of ``model`` (:meth:`VehicleModel.initial_state`, level) at the forward
    speed of the reference spindles, moved horizontally onto the reference spindles (mean x, y)
    and vertically so that the mean spindle height is the static one over the virtual road,
    ``qR_z = u_z - sag(Fz)`` with this vehicle's static loads (``sag(Fz) = Fz c + excess``,
    :meth:`Surrogate.static_compliance` c, :meth:`Surrogate.static_sag_excess`; the diagonal
    surrogate: ``Fz (1/K_B + 1/K_U)``, zero rest-length springs, eqs. 45-46);
    spin angles and rates from the reference spindles (the surrogate's ry spring holds them),
    driver integrator set to the reference drive torque.  The remaining
    mismatch (pitch/roll, bushing preloads) is a start transient.

    Parameters
    ----------
    model : VehicleModel
    surrogate : Surrogate (or its per-wheel parameters)
    ref_pos0, ref_vel0, u0 : array (4, 6)
        Reference spindle position, velocity and profile at the first sample.
    drive_torque0 : float
        Total rear drive torque at the first sample [N m].
    template : tuple (x_ref0, ref_model), optional
        Step 1's start state of the reference vehicle and its model.  Then the start is that
        state (its posture on the road: a wheel on a bump, roll, pitch, bushing wind-up) plus the
        difference of the two vehicles' level static equilibria at the same speed (suspension
        sag), moved down by the extra tire-surrogate compression of the changed static loads
        (mean over the wheels); the rest as above.  Both models must have the same state layout.
    """
    sur = as_surrogate(surrogate)
    ref_pos0, ref_vel0, u0 = (np.asarray(a, dtype=float) for a in (ref_pos0, ref_vel0, u0))
    for name, a in (("ref_pos0", ref_pos0), ("ref_vel0", ref_vel0), ("u0", u0)):
        if a.shape != (4, 6) or not np.all(np.isfinite(a)):
            raise ValueError(f"variant_initial_state: '{name}' must be finite of shape (4, 6), "
                             f"got shape {a.shape}")
    v0 = float(np.mean(ref_vel0[:, 0]))
    x = model.initial_state(v0)
    fz = model.static_wheel_loads()[:, 2]                                   # N
    comp = sur.static_compliance()                                          # m/N
    excess = sur.static_sag_excess(fz)                                      # m (nonlinear)
    if template is not None:
        x_ref0, ref_model = template
        x_ref0 = np.asarray(x_ref0, dtype=float)
        if x_ref0.shape != (model.n_state,) or not isinstance(ref_model, VehicleModel):
            raise ValueError("variant_initial_state: 'template' must be (x_ref0 of shape "
                             f"({model.n_state},), VehicleModel)")
        xs_ref = ref_model.initial_state(v0)
        fz_ref = ref_model.static_wheel_loads()[:, 2]                       # N
        xt = x_ref0.copy()
        xt[0:60] += x[0:60] - xs_ref[0:60]          # sag difference (positions, angles, rates)
        xt[2:15:3] -= float(np.mean((fz - fz_ref) * comp))   # extra surrogate compression [m]
        if np.any(excess) or np.any(sur.static_sag_excess(fz_ref)):
            xt[2:15:3] -= float(np.mean(excess - sur.static_sag_excess(fz_ref)))
        x = xt
    else:
        pos, _ = _spindle_pos_vel(x)
        d = np.array([np.mean(ref_pos0[:, 0] - pos[:, 0]), np.mean(ref_pos0[:, 1] - pos[:, 1]),
                      np.mean(u0[:, 2] - fz * comp - pos[:, 2])])
        x[0:15] += np.tile(d, 5)
        if np.any(excess):
            x[2:15:3] -= np.mean(excess)    # z of chassis and carriers [m]
    pitch_c = x[_ETA_C].reshape(4, 3)[:, 1]
    x[60:64] = ref_pos0[:, 4] - pitch_c                                     # spin angle
    x[64:68] = ref_vel0[:, 4] - x[_W_C].reshape(4, 3)[:, 1]                 # spin rate
    p = model.params
    e = model.target_speed - v0
    x[68] = (float(drive_torque0) - p.kp * e) / p.ki if p.ki > 0.0 else 0.0
    return x


@dataclass
class CoupledResult:
    """Result of :func:`simulate_coupled` (wheel axis first).

    Attributes
    ----------
    t : (n,) sample times [s]
    wrench : (4, n, 6) spindle loads of the surrogates (eq. 46) [N, N m]
    pos, vel, acc : (4, n, 6) spindle motion
    q_b, v_b : (4, n, 6) surrogate body state
    x_final : (n_state,) system-A state at the last sample
    """
    t: np.ndarray
    wrench: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    x_final: np.ndarray


def ab_derivative(model: VehicleModel, terms, f_a, na: int):
    """The derivative of system AB (eqs. 45-46 on system A), numpy path.

    ``terms``: the surrogate's :class:`CoupledTerms`; ``f_a(k2, xa)``: system A's derivative
    at zero spindle load (with the guidance when there is one) at half-step index ``k2``;
    ``na``: the length of its state. The AB state is ``z = [xa, qB (24), vB (24)]``. Returns
    ``f(k2, z, uk) -> (zdot, wrench, qR, vR, aR)`` with ``uk`` (4, 6) the profiles.
    Used by :func:`simulate_coupled` and by the RK4 limit of system AB
    (:mod:`roadcalc_ros.core.method.rates`).
    """
    KB, DB, MB, Mt = terms.k_body, terms.d_body, terms.mass, terms.hub_mass  # eqs. 45-46
    KU = terms.k_road                      # linear road spring, or None: terms.road_force
    road_force = terms.road_force
    load_state, body_rate = terms.load_state, terms.body_rate    # None: eqs. 45-46 as printed
    eye6 = np.eye(6)
    nz = na + 48

    def f(k2, z, uk):
        """AB derivative and the loads / spindle motion at (half-step index k2, state z)."""
        xa = z[:na]
        x = xa[:_N_A]
        qb = z[na:na + 24].reshape(4, 6)
        vb = z[na + 24:].reshape(4, 6)
        qr, vr = _spindle_pos_vel(x)
        xd0 = f_a(k2, xa)                                        # zero spindle load
        a0 = _spindle_acc(x, xd0[:_N_A])
        G = load_gain(model, x)
        # eq. 46 with aR = a0 + G V: (I - M~ G) V = -K_B (qR - qB) - D_B (vR - vB) + M~ a0
        if load_state is not None:                               # a model's own load law
            c = load_state(qr, vr, qb, vb) + Mt * a0
        else:
            c = -KB * (qr - qb) - DB * (vr - vb) + Mt * a0
        w = np.linalg.solve(eye6[None] - Mt[:, :, None] * G, c[:, :, None])[:, :, 0]
        zd = np.empty(nz)
        zd[:na] = xd0
        zd[:_N_A] = _apply_load(model, x, xd0[:_N_A], w)
        zd[na:na + 24] = vb.ravel()
        # eq. 45: M qB'' = K_B (qR - qB) + D_B (vR - vB) + F_U(qB, u)
        if body_rate is not None:                                # a model's own state rate
            dq, dv = body_rate(qr, vr, qb, vb, uk)
            zd[na:na + 24] = dq.ravel()
            zd[na + 24:] = dv.ravel()
        elif KU is not None:
            zd[na + 24:] = ((KB * (qr - qb) + DB * (vr - vb) - KU * (qb - uk)) / MB).ravel()
        else:
            zd[na + 24:] = ((KB * (qr - qb) + DB * (vr - vb) + road_force(qb, uk)) / MB).ravel()
        return zd, w, qr, vr, a0 + np.einsum("jab,jb->ja", G, w)

    return f


def simulate_coupled(model: VehicleModel, surrogate, t, u, x0, q_b0, v_b0, *,
                     guide: Guide | None = None, stencil: int = 8, substeps: int = 1,
                     progress=None, _impl: str = "scalar") -> CoupledResult:
    """System AB (eq. 38): vehicle + four surrogates driven by the profiles u.

    Parameters
    ----------
    model : VehicleModel
        System A (any vehicle variant).
    surrogate : Surrogate
        The tire surrogate of all four wheels (or its per-wheel parameters,
        :func:`~roadcalc_ros.core.models.surrogates.as_surrogate`).
    t : ndarray (n,)
        Uniform sample times of the profiles [s], n >= 2.
    u : ndarray (4, n, 6)
        Virtual road profiles [m, rad] at those times.
    x0 : ndarray (n_state,)
        System-A state at t[0].
    q_b0, v_b0 : ndarray (4, 6)
        Surrogate state at t[0] (:func:`surrogate_start`).
    guide : Guide, optional
        Step 1's drift guidance (module docstring); default none (the paper's AB).
    stencil : int
        Lagrange points of the midpoint interpolation of u (even, >= 2).
    progress : callable, optional
        ``progress(fraction)`` about every 5 %.

    Returns
    -------
    CoupledResult
    """
    if not isinstance(model, VehicleModel):
        raise ValueError(f"simulate_coupled: 'model' must be a VehicleModel, got "
                         f"{type(model).__name__}")
    try:
        sur = as_surrogate(surrogate)
    except ValueError as exc:
        raise ValueError(f"simulate_coupled: 'surrogate': {exc}") from None
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ValueError(f"simulate_coupled: 't' must be finite of shape (n,), n >= 2, "
                         f"got shape {t.shape}")
    n = t.size
    h = (t[-1] - t[0]) / (n - 1)
    dev = np.abs(np.diff(t) - h)
    if not h > 0 or np.any(dev > 1e-3 * h):
        raise ValueError(f"simulate_coupled: 't' must be increasing and uniform (step at index "
                         f"{int(np.argmax(dev)) + 1})")
    u = np.asarray(u, dtype=float)
    if u.shape != (4, n, 6):
        raise ValueError(f"simulate_coupled: 'u' must have shape (4, {n}, 6), got {u.shape}")
    if not np.all(np.isfinite(u)):
        j, i, c = np.argwhere(~np.isfinite(u))[0]
        raise ValueError(f"simulate_coupled: 'u' not finite at wheel {WHEELS[j]}, sample {i}, "
                         f"channel {c}")
    if isinstance(stencil, bool) or not isinstance(stencil, (int, np.integer)) or stencil < 2 \
            or stencil % 2:
        raise ValueError(f"simulate_coupled: 'stencil' must be an even integer >= 2, "
                         f"got {stencil!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"simulate_coupled: 'substeps' must be an integer >= 1, "
                         f"got {substeps!r}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (model.n_state,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"simulate_coupled: 'x0' must be finite of shape ({model.n_state},), "
                         f"got shape {x0.shape}")
    q_b0, v_b0 = (np.asarray(a, dtype=float) for a in (q_b0, v_b0))
    for name, a in (("q_b0", q_b0), ("v_b0", v_b0)):
        if a.shape != (4, 6) or not np.all(np.isfinite(a)):
            raise ValueError(f"simulate_coupled: '{name}' must be finite of shape (4, 6), "
                             f"got shape {a.shape}")
    terms = sur.coupled_terms()
    KB, DB, MB, Mt = terms.k_body, terms.d_body, terms.mass, terms.hub_mass  # eqs. 45-46
    KU = terms.k_road                      # linear road spring, or None: terms.road_force
    zero_w = np.zeros((4, 6))

    # system A (optionally guided exactly as step 1: its right-hand side incl. the guidance)
    if guide is not None:
        if substeps != 1:
            raise ValueError("simulate_coupled: 'guide' needs substeps = 1 (the guidance "
                             "references are tabulated at half sample steps)")
        s1 = Step1Stream(model, float(h), x0, guide=guide, t0=float(t[0]))
        xa0 = s1._x.copy()                         # + spin-guidance integrator when present

        def f_a(k2, xa):
            return s1._f(k2, xa, zero_w)
    else:
        xa0 = x0.copy()
        s1 = None

        def f_a(k2, xa):
            return model.rhs(t[0] + 0.5 * k2 * h / substeps, xa, zero_w)
    na = xa0.size
    nz = na + 48

    f = ab_derivative(model, terms, f_a, na)

    # scalar twin of f (same equations on floats: several times faster for 4 small wheels)
    impl = _impl
    if KU is None:                         # a nonlinear road force: the numpy path
        impl = "numpy"
    KBl, DBl, KUl, MBl, Mtl = (a.tolist() for a in (KB, DB, np.zeros((4, 6)) if KU is None
                                                     else KU, MB, Mt))
    mul = model.m_u.tolist()
    Icl = model.I[1:].tolist()
    Isl = model.I_s.tolist()
    sin, cos = math.sin, math.cos

    def f_fast(k2, z, uk, full=False):
        xa = z[:na]
        out = f_a(k2, xa).tolist()                               # zero spindle load
        xl = xa.tolist()
        zl = z[na:].tolist()
        ul = uk.ravel().tolist()
        tail = [0.0] * 48
        if full:
            W_, Q_, V_, A_ = (np.empty((4, 6)) for _ in range(4))
        for j in range(4):
            i3 = 3 * j
            phi, th, psi = xl[18 + i3], xl[19 + i3], xl[20 + i3]
            ox, oy, oz = xl[48 + i3], xl[49 + i3], xl[50 + i3]
            sf, cf, st, ct, sp, cp = sin(phi), cos(phi), sin(th), cos(th), sin(psi), cos(psi)
            tt = st / ct
            # carrier rotation body -> road, R = Rz Ry Rx
            r00, r01, r02 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
            r10, r11, r12 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
            r20, r21, r22 = -st, ct * sf, ct * cf
            # spindle position / velocity (Cardan rates; ry includes the spin)
            sw = oy * sf + oz * cf
            thd = oy * cf - oz * sf
            phid = ox + sw * tt
            q = (xl[3 + i3], xl[4 + i3], xl[5 + i3], phi, th + xl[60 + j], psi)
            v = (xl[33 + i3], xl[34 + i3], xl[35 + i3], phid, thd + xl[64 + j], sw / ct)
            # spindle acceleration under zero load (vehicle.euler_accelerations)
            wdx, wdy, wdz = out[48 + i3], out[49 + i3], out[50 + i3]
            sd = wdy * sf + wdz * cf + phid * thd
            a0 = (out[33 + i3], out[34 + i3], out[35 + i3],
                  wdx + sd * tt + sw * thd / (ct * ct),
                  wdy * cf - wdz * sf - phid * sw + out[64 + j],
                  sd / ct + sw * tt * thd / ct)
            # rotational load gain G_r = (E D + e_y e_y^T / I_s) R^T (load_gain)
            Ix, _, Iz = Icl[j]
            Is = Isl[j]
            mu = mul[j]
            e02, e12, e22 = cf * tt / Iz, -sf / Iz, cf / (ct * Iz)
            g00, g01, g02 = r00 / Ix + e02 * r02, r10 / Ix + e02 * r12, r20 / Ix + e02 * r22
            g10, g11, g12 = r01 / Is + e12 * r02, r11 / Is + e12 * r12, r21 / Is + e12 * r22
            g20, g21, g22 = e22 * r02, e22 * r12, e22 * r22
            kb, db, ku, mb, mt = KBl[j], DBl[j], KUl[j], MBl[j], Mtl[j]
            o = 6 * j
            # eq. 46 right-hand side without the load term: -K_B (qR - qB) - D_B (vR - vB) + M~ a0
            c = [-kb[i] * (q[i] - zl[o + i]) - db[i] * (v[i] - zl[24 + o + i]) + mt[i] * a0[i]
                 for i in range(6)]
            # translation: (1 - M~ / m_u) V = c
            w0 = c[0] / (1.0 - mt[0] / mu)
            w1 = c[1] / (1.0 - mt[1] / mu)
            w2 = c[2] / (1.0 - mt[2] / mu)
            # rotation: (I - M~ G_r) V = c, Cramer's rule
            m3, m4, m5 = mt[3], mt[4], mt[5]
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
            # the load on system A (_apply_load): Newton, tire torque R^T M on carrier / wheel
            out[33 + i3] += w0 / mu
            out[34 + i3] += w1 / mu
            out[35 + i3] += w2 / mu
            mtx = r00 * w3 + r10 * w4 + r20 * w5
            mty = r01 * w3 + r11 * w4 + r21 * w5
            mtz = r02 * w3 + r12 * w4 + r22 * w5
            out[48 + i3] += mtx / Ix
            out[50 + i3] += mtz / Iz
            out[64 + j] += mty / Is
            # eq. 45: M qB'' = K_B (qR - qB) + D_B (vR - vB) - K_U (qB - u)
            for i in range(6):
                qb, vb = zl[o + i], zl[24 + o + i]
                tail[o + i] = vb
                tail[24 + o + i] = (kb[i] * (q[i] - qb) + db[i] * (v[i] - vb)
                                    - ku[i] * (qb - ul[o + i])) / mb[i]
            if full:
                W_[j] = (w0, w1, w2, w3, w4, w5)
                Q_[j] = q
                V_[j] = v
                A_[j] = (a0[0] + w0 / mu, a0[1] + w1 / mu, a0[2] + w2 / mu,
                         a0[3] + g00 * w3 + g01 * w4 + g02 * w5,
                         a0[4] + g10 * w3 + g11 * w4 + g12 * w5,
                         a0[5] + g20 * w3 + g21 * w4 + g22 * w5)
        zd = np.fromiter(out + tail, float, nz)
        if full:
            return zd, W_, Q_, V_, A_
        return zd

    if impl == "numpy":
        def f_stage(k2, z, uk):
            return f(k2, z, uk)[0]
        f_full = f
    else:
        f_stage = f_fast

        def f_full(k2, z, uk):
            return f_fast(k2, z, uk, True)

    z0 = np.concatenate((xa0, q_b0.ravel(), v_b0.ravel()))
    kind, law = _kernel_law(sur, Mt) if impl == "numpy" else (0, None)
    if _impl == "scalar" and (impl == "scalar" or kind):
        # issue 12: the compiled twin of f_fast (diagonal surrogate) or of f (nonlinear and
        # contact surrogate) + integrate_ab
        from roadcalc_ros.core import kernels
        km = kernels.ready("system_ab")
        mats = (KB, DB, sur._stack("k_road") if kind == 1 else KU, MB, Mt)
        try:
            res = None if km is None else km.simulate(
                model, s1, mats, t, h, u, z0, na, _N_A, substeps, stencil, progress,
                "simulate_coupled", CoupledResult, _interpolate, kind=kind, law=law)
        except np.linalg.LinAlgError:   # a diverging state reached the kernel's 6x6 solve (nonlinear,
            res = None                  # contact): the reference path below names the sample
        if res is not None:
            return res
    return integrate_ab(f_full, f_stage, t, h, u, z0, n_a=na, n_state=_N_A, substeps=substeps,
                        stencil=stencil, progress=progress, name="simulate_coupled")


def _kernel_law(sur, hub_mass):
    """``(kind, law)`` of a surrogate whose numpy stage function ``f`` has a compiled twin
    (kernels/system_ab.py, issue 12): ``(1, (4, 3) k0, c, lift per wheel)`` the nonlinear
    surrogate's vertical road spring, ``(2, (4, 36))`` the contact surrogate's parameters (the
    kernel's layout), ``(0, None)`` a model only the numpy path knows.  Exact classes only: a
    subclass may change the laws."""
    from roadcalc_ros.core.models.surrogates.contact import ContactSurrogate
    from roadcalc_ros.core.models.surrogates.nonlinear import NonlinearSurrogate
    if type(sur) is NonlinearSurrogate:
        ps = [sur.params[w] for w in WHEELS]
        return 1, np.array([[p.k0, p.progressive, float(p.lift_off)] for p in ps])
    if type(sur) is ContactSurrogate and not np.any(np.asarray(hub_mass)[:, [0, 1, 3, 4, 5]]):
        rows = []
        for w in WHEELS:
            p = sur.params[w]
            v = p.values
            vt, r, rd, m = v["vertical"], v["radius"], v["road"], v["moments"]
            lo, la = v["longitudinal"], v["lateral"]
            rows.append([vt["k_body"], vt["d_body"], rd["load_floor"], r["c1"], r["c1"] ** 2,
                         4.0 * r["c2"], p.r0, r["fz0"] / r["c1"], r["dreff"], r["breff"],
                         r["freff"], p.fz0, rd["speed_floor"], *lo["kx"], *la["ky"],
                         la["camber"], m["mx_fy"], m["mx_camber"], m["rolling"], m["omega_eps"],
                         m["trail"], m["trail_load"], m["mz_camber"], m["twist"], rd["filter"],
                         lo["sigma"], la["sigma"], p.vertical.k0, p.vertical.progressive,
                         float(p.vertical.lift_off), vt["mass"], vt["hub_mass"]])
        return 2, np.array(rows, dtype=float)
    return 0, None


def integrate_ab(f_full, f_stage, t, h, u, z0, *, n_a, n_state, substeps, stencil, progress=None,
                 name="system AB"):
    """Classical RK4 of system AB (eq. 38) over the sample grid ``t`` (period ``h``), ``substeps``
    steps per sample; u between samples from the ``stencil``-point Lagrange interpolant (the inversion's
    rule).

    ``f_full(k2, z, u_k) -> (zdot, wrench (4,6), pos, vel, acc)`` at the samples, ``f_stage(k2, z,
    u) -> zdot`` at the other RK4 stages; ``k2`` counts half steps of ``h / substeps``. The state
    is ``[x_A (n_a), q_B (24), v_B (24)]``; ``x_final`` keeps its first ``n_state`` entries.
    """
    n = t.size
    S = int(substeps)
    hs = h / S                                                    # RK4 step [s]
    # u at the stage times t_k + theta h, theta = (i + c) / S, c in {0, 1/2, 1}
    thetas = sorted({(i + c) / S for i in range(S) for c in (0.0, 0.5, 1.0)} - {0.0, 1.0})
    us = u.transpose(1, 0, 2)                                    # (n, 4, 6) at the samples
    ui = {th: _interpolate(u, int(stencil), th) for th in thetas}

    def u_at(k, th):
        if th == 0.0:
            return us[k]
        if th == 1.0:
            return us[k + 1]
        return ui[th][k]

    z = z0
    W, P, V, A, QB, VB = (np.empty((n, 4, 6)) for _ in range(6))
    step_report = max(1, (n - 1) // 20)
    for k in range(n):
        k1, W[k], P[k], V[k], A[k] = f_full(2 * S * k, z, us[k])
        QB[k] = z[n_a:n_a + 24].reshape(4, 6)
        VB[k] = z[n_a + 24:].reshape(4, 6)
        if k == n - 1:
            break
        for i in range(S):
            # classical RK4 step of h / S (j2 counts half steps of h / S)
            j2 = 2 * (S * k + i)
            if i:
                k1 = f_stage(j2, z, u_at(k, i / S))
            um = u_at(k, (i + 0.5) / S)
            k2 = f_stage(j2 + 1, z + 0.5 * hs * k1, um)
            k3 = f_stage(j2 + 1, z + 0.5 * hs * k2, um)
            k4 = f_stage(j2 + 2, z + hs * k3, u_at(k, (i + 1.0) / S))
            z = z + (hs / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(z)):
            raise FloatingPointError(f"{name}: state not finite at t = {t[k + 1]:.4f} s")
        if progress is not None and (k + 1) % step_report == 0:
            progress((k + 1) / (n - 1))
    tr = lambda a: np.ascontiguousarray(a.transpose(1, 0, 2))   # noqa: E731
    return CoupledResult(t=t, wrench=tr(W), pos=tr(P), vel=tr(V), acc=tr(A), q_b=tr(QB),
                         v_b=tr(VB), x_final=z[:n_state].copy())
