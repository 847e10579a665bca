"""Contact tire surrogate: forces at the contact point, slip against the spindle's spin.

An option beside the paper's diagonal surrogate (M. Burger, "Calculating road input data for
vehicle simulation", Multibody Syst. Dyn. 2013, eqs. 45-47) for the five channels the diagonal
one cannot carry to a variant (issue 13): it keeps eq. 45-47's structure (a surrogate state
driven by the spindle motion and a six-dimensional virtual road ``u``, the spindle load a
function of the state, eq. 47 as control constraint) but couples the channels as a tire does.
Per wheel, in the *heading frame* of the spindle (road axes turned by the spindle yaw
``psi = qR_rz``; the load is turned back to road axes, a known rotation that changes neither
the index nor the solution):

State ``q_b = (kappa, alpha, z_B, s_y, s_x, tau)``, ``v_b = (0, 0, v_B, 0, 0, 0)``
(the slots follow the channel each state mainly drives):

* vertical chain (the nonlinear surrogate's, :mod:`roadcalc_ros.core.models.surrogates.nonlinear`): belt of
  mass ``M`` at height ``z_B`` on the sidewall ``K_B || D_B`` to the rim and the road spring
  ``phi(u_z - z_B)`` (progressive, lift-off)::

      M z_B'' = K_B (qR_z - z_B) + D_B (vR_z - v_B) + phi(u_z - z_B)

  normal load ``N = K_B (z_B - qR_z) + D_B (v_B - vR_z)`` (what the sidewall carries),
  ``N_c = max(N, n_min)`` in every force law below (a floor: the slip and tilt laws stay
  invertible through a lift-off), deflection ``rho = rho(K_B (z_B - qR_z))`` of the static
  radial law ``N = c1 rho + c2 rho^2``, loaded radius ``r_l = r0 - rho``, effective rolling
  radius ``r_e(rho) = r0 - rho0 (D atan(B rho/rho0) + F rho/rho0)`` (MF 6.1 form [P12]);
* road plane: forward and lateral slopes ``s_x, s_y`` and a contact-patch twist ``tau``
  following the road input through a short first-order filter ``T``::

      T s_x' = -u_ry - s_x,    T s_y' = u_rx - s_y,    T tau' = u_rz - tau

* longitudinal and lateral slip against the spindle's motion, first-order relaxation
  [P12, ch. 7], the road inputs ``u_x, u_y`` acting as slips of the road surface::

      sigma_k kappa' = -(v_x - omega r_e) - V kappa + V u_x
      sigma_a alpha' = -v_y - V alpha + V u_y

  with the contact-frame velocities of the wheel centre
  ``v_x = c vR_x + s vR_y + s_x vR_z``, ``v_y = -s vR_x + c vR_y + s_y vR_z``
  (``c, s = cos psi, sin psi``), the spin ``omega = -s vR_rx + c vR_ry + s_y vR_rz`` and
  ``V = max(|v_x|, v_min)``;
* contact forces, load-dependent slip stiffnesses ``C_k(N) = N (k0 + k1 dN + k2 dN^2)``,
  ``C_a(N)`` alike, ``dN = (N_c - N0) / N0``, camber ``gamma = -qR_rx``::

      F_xc = C_k(N_c) kappa,     F_yc = C_a(N_c) alpha + c_g N_c gamma

* the load on the spindle (eq. 46's role), the contact forces acting at the contact point
  ``r_l`` below the wheel centre, the normal force normal to the road plane and through the
  centre. In DESIGN's wrench convention (load on the spindle, moments about the wheel
  centre) a force F at ``(0, 0, -r_l)`` gives ``Mx = +r_l Fy``, ``My = -r_l Fx``::

      Fx = F_xc - N_c s_x
      Fy = F_yc - N_c s_y
      Fz = N + M~ aR_z
      Mx = (r_l + m_xy N_c / N0) F_yc + m_xg N_c gamma            (+ overturning)
      My = -r_l F_xc - c_rr N_c tanh(omega / omega_eps)           (+ rolling resistance)
      Mz = -t(N_c) F_yc + m_zg N_c gamma + r_l (s_x F_yc - s_y F_xc) + K_psi (N_c/N0) tau,
           t = t0 (1 + t1 dN)

  (``r_l (s_x F_yc - s_y F_xc)``: the contact forces' lever on a tilted plane, ``-r_l n x F``;
  the twist moment scales with the load as the tire's moments do)

Index (as Theorem 1)
--------------------
Write the surrogate as ``x' = f(t, x) + B(t, x) u`` with ``x = (kappa, alpha, z_B, s_y, s_x,
tau, v_B)`` and the load ``h(t, x) = R(psi(t)) g(t, x)``. ``h`` does not contain ``u``
(``h_u = 0``), so the index is at least 2 (Theorem 1 (a) with one body and an output on
velocity level). Differentiating eq. 47 once::

    0 = d/dt h - v_REF' = h_t + h_x f + (h_x B) u - v_REF'

``u`` enters only through ``B``: ``V/sigma_k`` in kappa' (``u_x``), ``V/sigma_a`` in
alpha' (``u_y``), ``phi'(u_z - z_B)/M`` in v_B' (``u_z``, the linearisation), ``1/T, -1/T, 1/T``
in ``s_y', s_x', tau'`` (``u_rx, u_ry, u_rz``). ``z_B`` and with it ``r_l`` and ``r_e`` do not
move with ``u`` directly; ``N`` does, through ``v_B'``. With rows ordered
``(Fz | Fx, My | Fy, Mx | Mz)`` and columns ``(u_z | u_x, u_ry | u_y, u_rx | u_rz)`` the matrix
``Sigma = h_x B`` (in the heading frame) is block lower triangular::

    [ D_B phi'/M        0            0         0            0         0     ]
    [   *          C_k V/sigma_k   N_c/T       0            0         0     ]
    [   *        -r_l C_k V/sigma_k  0         0            0         0     ]
    [   *               0            0     C_a V/sigma_a  -N_c/T      0     ]
    [   *               0            0    a_m C_a V/sigma_a  0        0     ]
    [   *               *            *            *            *     K_psi N_c/(N0 T) ]

(``*`` in the u_z column: the load dependence of the laws, ``D_B phi'/M`` times ``dF/dN``;
in the Mz row: the trail ``-t C_a V/sigma_a`` and the tilt lever; ``a_m = r_l + m_xy N_c/N0``),
so::

    det Sigma = (D_B phi'/M) (r_l C_k V N_c / (sigma_k T)) (a_m C_a V N_c / (sigma_a T))
                (K_psi N_c / (N0 T))

(``det R = 1``). It is non-zero while the tire is in contact (``phi' > 0``): every other factor
is positive by construction (``N_c >= n_min > 0``, ``C_k, C_a, r_l, a_m, K_psi > 0`` checked
on the parameters). Then eq. 47 differentiated once determines ``u``, a second differentiation
``u'``: **index 2**, as the diagonal surrogate's; :func:`sigma_matrix` gives the closed form
and the tests compare it with ``C B`` of :func:`roadcalc_ros.core.numerics.analysis.linearize` and
:func:`~roadcalc_ros.core.numerics.analysis.constraint_index_at` (= 2). In lift-off (``phi' = 0``)
``u_z`` leaves the equations: no finite index; the vertical chain then keeps ``u_z`` at the
contact boundary (as the nonlinear surrogate) and the other channels stay solvable (``N_c``).

Inversion (streaming)
---------------------
The vertical chain is exactly the nonlinear surrogate's DAE in ``(z_B, v_B, u_z)`` (the
other channels do not act on it): it is solved by that model's Radau IIA inverter. The other
five channels are then *algebraic per sample*: with ``N, r_l, r_e`` known from the vertical
chain, eq. 47 in the heading frame gives in turn ``F_xc`` (from My), ``kappa``, ``s_x`` (from
Fx), ``F_yc`` (from Mx), ``alpha``, ``s_y`` (from Fy) and ``tau`` (from Mz); their state
equations solved for ``u`` with the state derivatives from the 8-point Lagrange derivative
(nodes ``k-4 .. k+3``, shifted at both ends of the record). The inverter lags 3 samples behind
the vertical chain's output, 6 behind its input; streaming equals batch to rounding.

Forward simulation (:func:`simulate_contact`): classical RK4 on the 7 states with the inputs
between samples from the same Lagrange interpolant as system AB
(:func:`roadcalc_ros.core.method.coupled.simulate_coupled`, system AB, uses the
same right-hand side :func:`state_derivative`).

.. [P12] H.B. Pacejka, Tire and Vehicle Dynamics, 3rd ed., Butterworth-Heinemann 2012.

Only numpy and the core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from roadcalc_ros.core.models.surrogates.diagonal import (DEFAULT_STENCIL, DEFAULT_SUBSTEPS, WHEELS,
                                                          SurrogateParams, _check_series, _check_window,
                                                          _check_time, _lagrange_weights)
from roadcalc_ros.core.models.surrogates.base import CoupledTerms, Inverter, Surrogate, register
from roadcalc_ros.core.models.surrogates.nonlinear import (NonlinearSurrogateInverter,
                                                           NonlinearSurrogateParams)

__all__ = ["ContactSurrogate", "ContactParams", "ContactInverter", "ContactInversionResult", "ContactSimulation",
           "invert_contact", "invert_drive_contact", "simulate_contact", "spindle_load",
           "state_derivative", "start_state", "rest_state", "sigma_matrix", "dae_functions",
           "GROUPS", "MODEL"]

MODEL = "contact"

#: parameter groups of the ``contact:`` block and their keys (config/surrogate_contact.yaml)
GROUPS = {
    "vertical": ("mass", "k_body", "d_body", "k_road", "progressive", "lift_off", "hub_mass"),
    "radius": ("r0", "c1", "c2", "fz0", "breff", "dreff", "freff"),
    "longitudinal": ("kx", "sigma"),
    "lateral": ("ky", "sigma", "camber"),
    "moments": ("mx_fy", "mx_camber", "rolling", "omega_eps", "trail", "trail_load",
                "mz_camber", "twist"),
    "road": ("filter", "load_floor", "speed_floor"),
}
_DEFAULTS = {
    "vertical": {"mass": 1.0, "k_body": 5.0e5, "d_body": 685.0, "k_road": 2.65e5,
                 "progressive": 33.0, "lift_off": True, "hub_mass": 1.0},
    "radius": {"r0": 0.316, "c1": 1.8e5, "c2": 1.5e6, "fz0": 4000.0, "breff": 8.4,
               "dreff": 0.27, "freff": 0.07},
    "longitudinal": {"kx": [25.0, -5.0, 0.5], "sigma": 0.12},
    "lateral": {"ky": [17.0, -3.0, 0.0], "sigma": 0.35, "camber": 1.0},
    "moments": {"mx_fy": 0.0158, "mx_camber": -0.19, "rolling": 0.0034, "omega_eps": 0.5,
                "trail": 0.0284, "trail_load": -0.11, "mz_camber": 0.095, "twist": 1.0e3},
    "road": {"filter": 0.002, "load_floor": 200.0, "speed_floor": 1.0},
}
_POSITIVE = {"mass", "k_body", "d_body", "k_road", "r0", "c1", "fz0", "sigma", "omega_eps",
             "twist", "filter", "load_floor", "speed_floor"}
_NONNEG = {"progressive", "c2", "breff", "dreff", "freff", "hub_mass", "trail"}


@dataclass(frozen=True)
class ContactParams:
    """One wheel's contact surrogate (module docstring); ``values[group][key]``."""

    values: dict = field(default_factory=lambda: {g: dict(v) for g, v in _DEFAULTS.items()})

    def __post_init__(self):
        vals = {g: dict(_DEFAULTS[g]) for g in GROUPS}
        for g, kv in (self.values or {}).items():
            if g not in GROUPS:
                raise ValueError(f"contact: unknown group {g!r} (expected {', '.join(GROUPS)})")
            if not isinstance(kv, Mapping):
                raise ValueError(f"contact.{g}: expected a mapping of {', '.join(GROUPS[g])}")
            for k, v in kv.items():
                if k not in GROUPS[g]:
                    raise ValueError(f"contact.{g}: unknown key {k!r} (expected "
                                     f"{', '.join(GROUPS[g])})")
                vals[g][k] = v
        for g, kv in vals.items():
            for k, v in kv.items():
                where = f"contact.{g}.{k}"
                if k == "lift_off":
                    if not isinstance(v, (bool, np.bool_)):
                        raise ValueError(f"{where}: expected true/false, got {v!r}")
                    kv[k] = bool(v)
                    continue
                if k in ("kx", "ky"):
                    try:
                        arr = [float(a) for a in v]
                    except (TypeError, ValueError):
                        raise ValueError(f"{where}: expected 3 numbers [c0, c1, c2], "
                                         f"got {v!r}") from None
                    if len(arr) != 3 or not all(math.isfinite(a) for a in arr):
                        raise ValueError(f"{where}: expected 3 finite numbers, got {v!r}")
                    kv[k] = arr
                    continue
                try:
                    f = float(v)
                except (TypeError, ValueError):
                    raise ValueError(f"{where}: expected a number, got {v!r}") from None
                if not math.isfinite(f):
                    raise ValueError(f"{where}: must be finite, got {v!r}")
                if k in _POSITIVE and f <= 0:
                    raise ValueError(f"{where}: must be > 0, got {f}")
                if k in _NONNEG and f < 0:
                    raise ValueError(f"{where}: must be >= 0, got {f}")
                kv[k] = f
        object.__setattr__(self, "values", vals)
        object.__setattr__(self, "_vertical", self._make_vertical())
        # the slip stiffnesses and the Mx arm must stay positive over the loads met
        n = np.linspace(vals["road"]["load_floor"], 3.0 * vals["radius"]["fz0"], 61)
        for g, key in (("longitudinal", "kx"), ("lateral", "ky")):
            if np.any(self._stiff(vals[g][key], n) <= 0.0):
                raise ValueError(f"contact.{g}.{key}: the slip stiffness must be > 0 for loads "
                                 f"from load_floor to 3 fz0, got {vals[g][key]}")
        if np.any(self.r0 - self.deflection(n) + vals["moments"]["mx_fy"] * n / self.fz0 <= 0):
            raise ValueError("contact.moments.mx_fy: the Mx lever arm r_l + mx_fy N/fz0 must be "
                             "> 0 for loads up to 3 fz0")

    # --- convenience --------------------------------------------------------------
    def __getitem__(self, group):
        return self.values[group]

    # the protocol's eq.-46 vectors (Surrogate._stack): the vertical chain in z
    mass = property(lambda self: self._vertical.mass)
    k_body = property(lambda self: self._vertical.k_body)
    d_body = property(lambda self: self._vertical.d_body)
    hub_mass = property(lambda self: np.array([0.0, 0.0, self.values["vertical"]["hub_mass"],
                                               0.0, 0.0, 0.0]))

    r0 = property(lambda self: self.values["radius"]["r0"])
    fz0 = property(lambda self: self.values["radius"]["fz0"])

    @property
    def vertical(self) -> NonlinearSurrogateParams:
        """The vertical chain as a nonlinear surrogate (its z DoF; the other DoFs copy it)."""
        return self._vertical

    def _make_vertical(self):
        v = self.values["vertical"]
        one = np.ones(6)
        lin = SurrogateParams(mass=v["mass"] * one, k_body=v["k_body"] * one,
                              d_body=v["d_body"] * one, k_road=v["k_road"] * one,
                              hub_mass=v["hub_mass"] * one)
        return NonlinearSurrogateParams(lin, v["progressive"], v["lift_off"])

    @classmethod
    def from_dict(cls, d: Mapping, wheel: str | None = None) -> "ContactParams":
        """From ``{"model": "contact", "contact": {group: {...}}, "wheels": {w: {group: ...}}}``."""
        if not isinstance(d, Mapping):
            raise ValueError(f"surrogate configuration: expected a mapping, got {type(d).__name__}")
        for key in d:
            if key not in ("model", "contact", "wheels", "_source", "fit"):
                raise ValueError(f"surrogate (model contact): unknown key {key!r} (expected "
                                 "model, contact, wheels)")
        if d.get("model", MODEL) != MODEL:
            raise ValueError(f"model: expected {MODEL!r}, got {d.get('model')!r}")
        base = d.get("contact")
        if not isinstance(base, Mapping):
            raise ValueError("contact: missing block (groups " + ", ".join(GROUPS) + ")")
        wheels = d.get("wheels", {}) or {}
        if not isinstance(wheels, Mapping):
            raise ValueError("wheels: expected a mapping of wheel name -> overrides")
        for name in wheels:
            if name not in WHEELS:
                raise ValueError(f"wheels: unknown wheel {name!r} (expected one of {WHEELS})")
        vals = {g: dict(kv) if isinstance(kv, Mapping) else kv for g, kv in base.items()}
        if wheel is not None:
            if wheel not in WHEELS:
                raise ValueError(f"wheel: expected one of {WHEELS}, got {wheel!r}")
            over = wheels.get(wheel) or {}
            if not isinstance(over, Mapping):
                raise ValueError(f"wheels[{wheel!r}]: expected a mapping of groups")
            for g, kv in over.items():
                if g not in GROUPS or not isinstance(kv, Mapping):
                    raise ValueError(f"wheels[{wheel!r}].{g}: expected one of the groups "
                                     f"{', '.join(GROUPS)} with a mapping")
                vals.setdefault(g, {})
                vals[g] = {**vals[g], **kv}
        try:
            return cls(vals)
        except ValueError as exc:
            raise ValueError(f"{exc}" + (f" (wheel {wheel})" if wheel else "")) from None

    def to_dict(self) -> dict:
        """``{"model": "contact", "contact": {group: {key: value}}}``."""
        return {"model": MODEL, "contact": {g: {k: (list(v) if isinstance(v, list) else v)
                                                for k, v in kv.items()}
                                            for g, kv in self.values.items()}}

    def replace(self, **groups) -> "ContactParams":
        """Copy with some groups updated, e.g. ``replace(longitudinal={"sigma": 0.1})``."""
        vals = {g: dict(kv) for g, kv in self.values.items()}
        for g, kv in groups.items():
            vals[g].update(kv)
        return ContactParams(vals)

    # --- the laws -----------------------------------------------------------------
    def _stiff(self, coef, n):
        dn = (n - self.fz0) / self.fz0
        return n * (coef[0] + coef[1] * dn + coef[2] * dn * dn)

    def deflection(self, n_s):
        """Static radial deflection rho [m] at the sidewall spring force ``n_s`` [N] (>= 0)."""
        r = self.values["radius"]
        f = np.maximum(np.asarray(n_s, dtype=float), 0.0)
        return 2.0 * f / (r["c1"] + np.sqrt(r["c1"] ** 2 + 4.0 * r["c2"] * f))

    def rolling_radius(self, rho):
        """Effective rolling radius r_e(rho) [m] (MF 6.1 form)."""
        r = self.values["radius"]
        rho0 = r["fz0"] / r["c1"]
        rd = np.maximum(np.asarray(rho, dtype=float), 0.0) / rho0
        return r["r0"] - rho0 * (r["dreff"] * np.arctan(r["breff"] * rd) + r["freff"] * rd)

    def c_kappa(self, n_c):
        """Longitudinal slip stiffness [N] at the load n_c [N]."""
        return self._stiff(self.values["longitudinal"]["kx"], n_c)

    def c_alpha(self, n_c):
        """Cornering stiffness [N/rad] at the load n_c [N]."""
        return self._stiff(self.values["lateral"]["ky"], n_c)


def _check_contact(p):
    if not isinstance(p, ContactParams):
        raise ValueError(f"params: expected ContactParams, got {type(p).__name__}")
    return p


# --------------------------------------------------------------------------
# model equations (arrays (..., 6); last axis the DoF / state slot)
# --------------------------------------------------------------------------
def _kinematics(p, q_r, v_r, q_b, v_b):
    """Heading-frame quantities shared by the load and the state derivative."""
    v = p.values
    kb, db = v["vertical"]["k_body"], v["vertical"]["d_body"]
    zb, vb = q_b[..., 2], v_b[..., 2]
    n_s = kb * (zb - q_r[..., 2])
    n = n_s + db * (vb - v_r[..., 2])
    n_c = np.maximum(n, v["road"]["load_floor"])
    rho = p.deflection(n_s)
    psi = q_r[..., 5]
    c, s = np.cos(psi), np.sin(psi)
    sx, sy = q_b[..., 4], q_b[..., 3]
    vx = c * v_r[..., 0] + s * v_r[..., 1] + sx * v_r[..., 2]
    vy = -s * v_r[..., 0] + c * v_r[..., 1] + sy * v_r[..., 2]
    om = -s * v_r[..., 3] + c * v_r[..., 4] + sy * v_r[..., 5]
    return dict(n=n, n_c=n_c, rho=rho, r_l=p.r0 - rho, r_e=p.rolling_radius(rho), c=c, s=s,
                vx=vx, vy=vy, om=om, gam=-q_r[..., 3],
                V=np.maximum(np.abs(vx), v["road"]["speed_floor"]))


def _to_road(c, s, fh):
    """Heading-frame wrench -> road axes (turn forces and moments by psi about z)."""
    out = np.array(fh, copy=True)
    out[..., 0] = c * fh[..., 0] - s * fh[..., 1]
    out[..., 1] = s * fh[..., 0] + c * fh[..., 1]
    out[..., 3] = c * fh[..., 3] - s * fh[..., 4]
    out[..., 4] = s * fh[..., 3] + c * fh[..., 4]
    return out


def _to_heading(c, s, w):
    out = np.array(w, dtype=float, copy=True)
    out[..., 0] = c * w[..., 0] + s * w[..., 1]
    out[..., 1] = -s * w[..., 0] + c * w[..., 1]
    out[..., 3] = c * w[..., 3] + s * w[..., 4]
    out[..., 4] = -s * w[..., 3] + c * w[..., 4]
    return out


def _contact_load(p, k, q_b):
    """Heading-frame load without the M~ aR_z term, ``(..., 6)``, and F_yc."""
    v = p.values
    m = v["moments"]
    n, n_c, gam, r_l = k["n"], k["n_c"], k["gam"], k["r_l"]
    dn = (n_c - p.fz0) / p.fz0
    fxc = p.c_kappa(n_c) * q_b[..., 0]
    fyc = p.c_alpha(n_c) * q_b[..., 1] + v["lateral"]["camber"] * n_c * gam
    out = np.empty(np.shape(q_b))
    out[..., 0] = fxc - n_c * q_b[..., 4]
    out[..., 1] = fyc - n_c * q_b[..., 3]
    out[..., 2] = n
    out[..., 3] = (r_l + m["mx_fy"] * n_c / p.fz0) * fyc + m["mx_camber"] * n_c * gam
    out[..., 4] = -r_l * fxc - m["rolling"] * n_c * np.tanh(k["om"] / m["omega_eps"])
    out[..., 5] = (-m["trail"] * (1.0 + m["trail_load"] * dn) * fyc + m["mz_camber"] * n_c * gam
                   + r_l * (q_b[..., 4] * fyc - q_b[..., 3] * fxc)
                   + m["twist"] * (n_c / p.fz0) * q_b[..., 5])
    return out


def spindle_load(params, q_r, v_r, a_r, q_b, v_b):
    """The load on the spindle (the role of eq. 46), road axes, ``(..., 6)`` [N, N m]."""
    p = _check_contact(params)
    q_r, v_r, a_r, q_b, v_b = (np.asarray(a, dtype=float) for a in (q_r, v_r, a_r, q_b, v_b))
    k = _kinematics(p, q_r, v_r, q_b, v_b)
    fh = _contact_load(p, k, q_b)
    fh[..., 2] += p.values["vertical"]["hub_mass"] * a_r[..., 2]
    return _to_road(k["c"], k["s"], fh)


def state_derivative(params, q_r, v_r, q_b, v_b, u):
    """``(q_b', v_b')`` of the surrogate state for the road ``u`` (module docstring)."""
    p = _check_contact(params)
    q_r, v_r, q_b, v_b, u = (np.asarray(a, dtype=float) for a in (q_r, v_r, q_b, v_b, u))
    return _derivative(p, _kinematics(p, q_r, v_r, q_b, v_b), q_r, v_r, q_b, v_b, u)


def _derivative(p, k, q_r, v_r, q_b, v_b, u):
    v = p.values
    T = v["road"]["filter"]
    vt = v["vertical"]
    dq = np.zeros(np.broadcast_shapes(q_b.shape, u.shape))
    dv = np.zeros_like(dq)
    V = k["V"]
    dq[..., 0] = (-(k["vx"] - k["om"] * k["r_e"]) - V * q_b[..., 0] + V * u[..., 0]) \
        / v["longitudinal"]["sigma"]
    dq[..., 1] = (-k["vy"] - V * q_b[..., 1] + V * u[..., 1]) / v["lateral"]["sigma"]
    dq[..., 2] = v_b[..., 2]
    dq[..., 3] = (u[..., 3] - q_b[..., 3]) / T
    dq[..., 4] = (-u[..., 4] - q_b[..., 4]) / T
    dq[..., 5] = (u[..., 5] - q_b[..., 5]) / T
    phi = p.vertical.phi(u[..., 2] - q_b[..., 2])
    dv[..., 2] = (vt["k_body"] * (q_r[..., 2] - q_b[..., 2]) + vt["d_body"] * (v_r[..., 2] - v_b[..., 2])
                  + phi) / vt["mass"]
    return dq, dv


def sigma_matrix(params, q_r, v_r, q_b, v_b, u):
    """Closed form of ``Sigma = d(load')/du`` (module docstring), road axes, (6, 6).

    Columns ``u = (x, y, z, rx, ry, rz)``, rows the load ``(Fx, Fy, Fz, Mx, My, Mz)``; valid
    where ``N > load_floor`` (else the ``*`` column entries of the load laws are 0).
    """
    p = _check_contact(params)
    v = p.values
    q_r, v_r, q_b, v_b, u = (np.asarray(a, dtype=float) for a in (q_r, v_r, q_b, v_b, u))
    k = _kinematics(p, q_r, v_r, q_b, v_b)
    T = v["road"]["filter"]
    vt = v["vertical"]
    m = v["moments"]
    n_c, r_l, gam, V = k["n_c"], k["r_l"], k["gam"], k["V"]
    ck, ca = p.c_kappa(n_c), p.c_alpha(n_c)
    bx = V / v["longitudinal"]["sigma"]
    by = V / v["lateral"]["sigma"]
    bz = vt["d_body"] * float(p.vertical.dphi(u[2] - q_b[2])) / vt["mass"]   # dN'/du_z
    a_m = r_l + m["mx_fy"] * n_c / p.fz0
    trail = m["trail"] * (1.0 + m["trail_load"] * (n_c - p.fz0) / p.fz0)
    # dF/dN of the laws (active above the floor)
    live = float(k["n"] > v["road"]["load_floor"])
    eps = 1e-6 * p.fz0

    def dload(nn):
        kk = dict(k, n=nn, n_c=max(nn, v["road"]["load_floor"]))
        return _contact_load(p, kk, q_b)

    dfdn = (dload(k["n"] + eps) - dload(k["n"] - eps)) / (2 * eps)
    dfdn[:2] *= live
    dfdn[3:] *= live
    dfdn[2] = 1.0
    S = np.zeros((6, 6))
    S[:, 2] = dfdn * bz
    S[0, 0] = ck * bx
    S[0, 4] = n_c / T            # Fx = .. - N s_x, s_x' = (-u_ry - s_x)/T
    S[4, 0] = -r_l * ck * bx
    S[1, 1] = ca * by
    S[1, 3] = -n_c / T           # Fy = .. - N s_y, s_y' = (u_rx - s_y)/T
    S[3, 1] = a_m * ca * by
    S[5, 1] = -trail * ca * by
    S[5, 5] = m["twist"] * n_c / (p.fz0 * T)
    # the tilt lever of the contact forces in Mz: r_l (s_x F_yc - s_y F_xc)
    S[5, 4] = -r_l * fyc_of(p, k, q_b) / T
    S[5, 3] = -r_l * ck * q_b[0] / T
    S[5, 0] += -r_l * q_b[3] * ck * bx
    S[5, 1] += r_l * q_b[4] * ca * by
    return _to_road(k["c"], k["s"], S.T).T


def fyc_of(p, k, q_b):
    """Lateral contact force F_yc of the state."""
    return p.c_alpha(k["n_c"]) * q_b[..., 1] + p.values["lateral"]["camber"] * k["n_c"] * k["gam"]


def sigma_determinant(params, q_r, v_r, q_b, v_b, u):
    """The product formula of the module docstring for ``det Sigma``."""
    p = _check_contact(params)
    v = p.values
    q_r, v_r, q_b, v_b, u = (np.asarray(a, dtype=float) for a in (q_r, v_r, q_b, v_b, u))
    k = _kinematics(p, q_r, v_r, q_b, v_b)
    T = v["road"]["filter"]
    vt = v["vertical"]
    n_c, r_l, V = float(k["n_c"]), float(k["r_l"]), float(k["V"])
    a_m = r_l + v["moments"]["mx_fy"] * n_c / p.fz0
    return ((vt["d_body"] * float(p.vertical.dphi(u[2] - q_b[2])) / vt["mass"])
            * (r_l * float(p.c_kappa(n_c)) * V * n_c / (v["longitudinal"]["sigma"] * T))
            * (a_m * float(p.c_alpha(n_c)) * V * n_c / (v["lateral"]["sigma"] * T))
            * (v["moments"]["twist"] * n_c / (p.fz0 * T)))


#: state slots of x = (q_b slots, v_B) in the first-order form of dae_functions
_X_SLOTS = (0, 1, 2, 3, 4, 5)


def dae_functions(params, q_r_fun, v_r_fun, a_r_fun):
    """The inversion DAE in the form of :mod:`roadcalc_ros.core.numerics.inversion` / analysis.

    ``x = (kappa, alpha, z_B, s_y, s_x, tau, v_B)`` (7,), ``u`` (6,); returns
    ``f(t, x, u) -> (7,)`` and ``h(t, x, u) -> (6,)`` (the load, road axes).
    """
    p = _check_contact(params)

    def split(x):
        q_b = np.asarray(x[:6], dtype=float)
        v_b = np.zeros(6)
        v_b[2] = x[6]
        return q_b, v_b

    def f(t, x, u):
        q_b, v_b = split(x)
        dq, dv = state_derivative(p, q_r_fun(t), v_r_fun(t), q_b, v_b, u)
        return np.concatenate([dq, dv[2:3]])

    def h(t, x, u):
        q_b, v_b = split(x)
        return spindle_load(p, q_r_fun(t), v_r_fun(t), a_r_fun(t), q_b, v_b)

    return f, h


# --------------------------------------------------------------------------
# the algebraic channels: states from the load, inputs from the states
# --------------------------------------------------------------------------
def _states_from_load(p, q_r, v_r, a_r, wrench, z_b, v_bz):
    """States (m, 6) that reproduce the load exactly, given the vertical chain (z_B, v_B)."""
    v = p.values
    m = v["moments"]
    q_b = np.zeros(q_r.shape)
    v_b = np.zeros(q_r.shape)
    q_b[:, 2], v_b[:, 2] = z_b, v_bz
    k = _kinematics(p, q_r, v_r, q_b, v_b)
    wh = _to_heading(k["c"], k["s"], wrench)
    n_c, r_l, gam = k["n_c"], k["r_l"], k["gam"]
    dn = (n_c - p.fz0) / p.fz0
    # My -> F_xc -> kappa; Fx -> s_x
    fxc = -(wh[:, 4] + m["rolling"] * n_c * np.tanh(k["om"] / m["omega_eps"])) / r_l
    q_b[:, 0] = fxc / p.c_kappa(n_c)
    q_b[:, 4] = (fxc - wh[:, 0]) / n_c
    # Mx -> F_yc -> alpha; Fy -> s_y
    fyc = (wh[:, 3] - m["mx_camber"] * n_c * gam) / (r_l + m["mx_fy"] * n_c / p.fz0)
    q_b[:, 1] = (fyc - v["lateral"]["camber"] * n_c * gam) / p.c_alpha(n_c)
    q_b[:, 3] = (fyc - wh[:, 1]) / n_c
    # Mz -> tau
    q_b[:, 5] = (wh[:, 5] + m["trail"] * (1.0 + m["trail_load"] * dn) * fyc
                 - m["mz_camber"] * n_c * gam - r_l * (q_b[:, 4] * fyc - q_b[:, 3] * fxc)) \
        / (m["twist"] * n_c / p.fz0)
    floor = k["n"] <= v["road"]["load_floor"]
    return q_b, v_b, floor


def _inputs_from_states(p, q_r, v_r, q_b, v_b, dq):
    """u of the five algebraic channels from the states and their derivatives (m, 6)."""
    v = p.values
    k = _kinematics(p, q_r, v_r, q_b, v_b)
    T = v["road"]["filter"]
    V = k["V"]
    u = np.zeros(q_r.shape)
    u[:, 0] = (v["longitudinal"]["sigma"] * dq[:, 0] + (k["vx"] - k["om"] * k["r_e"])
               + V * q_b[:, 0]) / V
    u[:, 1] = (v["lateral"]["sigma"] * dq[:, 1] + k["vy"] + V * q_b[:, 1]) / V
    u[:, 3] = T * dq[:, 3] + q_b[:, 3]
    u[:, 4] = -(T * dq[:, 4] + q_b[:, 4])
    u[:, 5] = T * dq[:, 5] + q_b[:, 5]
    return u


_DERIV_L = 8        # derivative stencil (points)
_DERIV_AHEAD = 3    # interior nodes k-4 .. k+3


def _deriv_weights():
    """(L, L): row o = weights of f'(node o) from the L nodes 0..L-1 (unit spacing)."""
    L = _DERIV_L
    nodes = np.arange(L, dtype=float)
    W = np.zeros((L, L))
    for o in range(L):
        for j in range(L):
            # derivative of the Lagrange basis l_j at node o
            if j == o:
                W[o, j] = sum(1.0 / (nodes[o] - nodes[mm]) for mm in range(L) if mm != j)
            else:
                num = 1.0
                for mm in range(L):
                    if mm not in (j, o):
                        num *= (nodes[o] - nodes[mm])
                den = 1.0
                for mm in range(L):
                    if mm != j:
                        den *= (nodes[j] - nodes[mm])
                W[o, j] = num / den
    return W


_DW = _deriv_weights()


@dataclass
class ContactInversionResult:
    """Result of :func:`invert_contact`; arrays (n, 6) unless stated.

    ``u`` the virtual road, ``q_b, v_b`` the surrogate state, ``lift_off`` (n,) samples where
    the vertical chain needed a pulling road, ``floor`` (n,) samples with ``N <= load_floor``
    (the other channels use the floor there), ``residual`` load - v_REF."""

    t: np.ndarray
    u: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    lift_off: np.ndarray
    floor: np.ndarray
    residual: np.ndarray


class ContactInverter(Inverter):
    """Streaming inversion of one wheel's contact surrogate.

    ``push(q_r, v_r, a_r, wrench)`` (arrays (m, 6)) returns ``(first_index, u (j, 6))``,
    ``finish()`` the rest; the concatenation equals :func:`invert_contact`. Lag: 6 samples.
    """

    def __init__(self, params, sample_period, *, substeps=DEFAULT_SUBSTEPS, stencil=DEFAULT_STENCIL):
        self.params = _check_contact(params)
        self._z = NonlinearSurrogateInverter(self.params.vertical, sample_period,
                                             substeps=substeps, stencil=stencil)
        self.h = self._z._inv.h
        self._inp = np.empty((0, 4, 6))      # inputs of samples not yet given states
        self._inp0 = 0                        # sample index of _inp[0]
        self._uz = np.empty((0,))             # vertical u of samples not yet output
        self._qb, self._vb, self._fl = [], [], []
        self._win = np.empty((0, 4, 6))       # (q_r, v_r, q_b, v_b) of the derivative window
        self._win0 = 0
        self._n_states = 0
        self._out = 0                         # samples output
        self._finished = False
        self._unmatched = 0

    @property
    def samples_received(self):
        return self._z.samples_received

    @property
    def min_samples(self):
        return max(self._z.min_samples, _DERIV_L)

    @property
    def lag(self):
        """Samples the output lags behind the input: the vertical chain's and the derivative
        stencil's look-ahead (3 + 3)."""
        return self._z.lag + _DERIV_AHEAD

    @property
    def lift_off(self):
        """(j,) lift-off flags of the vertical chain for the samples with states so far."""
        return self._z.lift_off

    def unmatched(self) -> np.ndarray:
        """(j,) bool for the samples returned so far: the load needed a pulling road (vertical
        lift-off) or lay below the load floor (the other channels used the floor there)."""
        lo = self._z.lift_off
        fl = np.concatenate(self._fl) if self._fl else np.zeros(0, dtype=bool)
        m = self._out
        return lo[:m] | fl[:m]

    def state(self):
        """Surrogate state ``(q_b, v_b)`` (j, 6) of the j samples returned so far."""
        q_b, v_b = self.states()
        return q_b[:self._out], v_b[:self._out]

    def push(self, q_r, v_r, a_r, wrench):
        """Feed m samples (arrays (m, 6)); return ``(first_index, u (j, 6))``."""
        if self._finished:
            raise ValueError("push: the inverter is finished; create a new one")
        arrs = _check_window(q_r, v_r, a_r, wrench, self.samples_received)
        self._inp = np.concatenate([self._inp, np.stack(arrs, axis=1)])
        first, uz = self._z.push(*arrs)
        self._take(first, uz)
        return self._emit(final=False)

    def finish(self):
        if self._finished:
            return self._out, np.empty((0, 6))
        if self.samples_received < self.min_samples:
            raise ValueError(f"finish: need at least {self.min_samples} samples, "
                             f"got {self.samples_received}")
        first, uz = self._z.finish()
        self._take(first, uz)
        out = self._emit(final=True)
        self._finished = True
        return out

    def _take(self, first, uz):
        """States of the samples the vertical chain has just finished."""
        j = uz.shape[0]
        if j == 0:
            return
        q_b, v_b = self._z.state()
        zb = q_b[first:first + j, 2]
        vbz = v_b[first:first + j, 2]
        inp = self._inp[first - self._inp0:first - self._inp0 + j]
        qb, vb, fl = _states_from_load(self.params, inp[:, 0], inp[:, 1], inp[:, 2], inp[:, 3],
                                       zb, vbz)
        self._qb.append(qb)
        self._vb.append(vb)
        self._fl.append(fl)
        self._uz = np.concatenate([self._uz, uz[:, 2]])
        self._win = np.concatenate([self._win, np.stack([inp[:, 0], inp[:, 1], qb, vb], axis=1)])
        self._n_states = first + j
        keep = first + j - self._inp0
        self._inp = self._inp[keep:]
        self._inp0 = first + j

    def _emit(self, final):
        n = self._n_states
        L = _DERIV_L
        if final:
            stop = n
        elif n >= L:
            stop = n - _DERIV_AHEAD
        else:
            stop = 0
        first = self._out
        if stop <= first:
            return first, np.empty((0, 6))
        k = np.arange(first, stop)
        if final:
            start = np.clip(k - (L - 1 - _DERIV_AHEAD), 0, n - L)
        else:
            start = np.maximum(k - (L - 1 - _DERIV_AHEAD), 0)
        off = k - start
        w = self._win
        lo = start - self._win0
        # derivative of q_b at each k: sum_j W[off, j] q_b[start + j] (elementwise, fixed order)
        dq = np.zeros((k.size, 6))
        for jj in range(L):
            dq = dq + _DW[off, jj][:, None] * w[lo + jj, 2]
        dq /= self.h
        kk = k - self._win0
        u = _inputs_from_states(self.params, w[kk, 0], w[kk, 1], w[kk, 2], w[kk, 3], dq)
        u[:, 2] = self._uz[:stop - first]
        self._uz = self._uz[stop - first:]
        self._out = stop
        keep = max(stop - L, 0)      # earliest stencil node still to come (also at the end)
        if not final:
            self._win = self._win[keep - self._win0:]
            self._win0 = keep
        return first, u

    def states(self):
        """Surrogate state ``(q_b, v_b)`` (j, 6) of the samples with states so far."""
        if not self._qb:
            return np.empty((0, 6)), np.empty((0, 6))
        return np.concatenate(self._qb), np.concatenate(self._vb)

    def floor(self):
        """(j,) samples with N <= load_floor so far."""
        return np.concatenate(self._fl) if self._fl else np.zeros(0, dtype=bool)


def invert_contact(params, t, q_r, v_r, a_r, wrench, *, substeps=DEFAULT_SUBSTEPS,
                   stencil=DEFAULT_STENCIL) -> ContactInversionResult:
    """Batch inversion of one wheel (one push of the streaming inverter)."""
    p = _check_contact(params)
    t, h = _check_time(t, max(stencil, _DERIV_L))
    n = t.size
    arrs = [_check_series(a, nm, n) for a, nm in ((q_r, "q_r"), (v_r, "v_r"), (a_r, "a_r"),
                                                  (wrench, "wrench"))]
    inv = ContactInverter(p, h, substeps=substeps, stencil=stencil)
    _, u1 = inv.push(*arrs)
    _, u2 = inv.finish()
    u = np.concatenate([u1, u2])
    q_b, v_b = inv.states()
    res = spindle_load(p, arrs[0], arrs[1], arrs[2], q_b, v_b) - arrs[3]
    return ContactInversionResult(t=t, u=u, q_b=q_b, v_b=v_b, lift_off=inv.lift_off.copy(),
                                  floor=inv.floor(), residual=res)


def invert_drive_contact(params, t, q_r, v_r, a_r, wrench, **kw):
    """Four wheels: ``{wheel: ContactInversionResult}``; params ``{wheel: ContactParams}``
    or a configuration dict."""
    if not (isinstance(params, Mapping) and all(isinstance(params.get(w), ContactParams)
                                                for w in WHEELS)):
        params = {w: ContactParams.from_dict(params, w) for w in WHEELS}
    return {w: invert_contact(params[w], t, q_r[j], v_r[j], a_r[j], wrench[j], **kw)
            for j, w in enumerate(WHEELS)}


# --------------------------------------------------------------------------
# start (eq. 47) and rest state
# --------------------------------------------------------------------------
def start_state(params, q_r0, v_r0, a_r0, wrench0):
    """State ``(q_b0, v_b0)`` (6,) each that the first sample implies (eq. 47):
    the vertical chain's start (``v_B = vR_z``, eq. 47 for ``z_B``) and the algebraic
    channels' states from the load."""
    p = _check_contact(params)
    q_r0, v_r0, a_r0, w0 = (np.asarray(a, dtype=float).reshape(1, 6)
                            for a in (q_r0, v_r0, a_r0, wrench0))
    vt = p.values["vertical"]
    zb = q_r0[0, 2] + (w0[0, 2] - vt["hub_mass"] * a_r0[0, 2]) / vt["k_body"]
    qb, vb, _ = _states_from_load(p, q_r0, v_r0, a_r0, w0, np.array([zb]),
                                  np.array([v_r0[0, 2]]))
    return qb[0], vb[0]


def rest_state(params, q_r0, v_r0, a_r0, u0):
    """State at rest relative to the spindle for a road sample ``u0`` (a variant's start):
    every filter and slip in steady state, the vertical chain in static balance."""
    p = _check_contact(params)
    q_r0, v_r0, a_r0, u0 = (np.asarray(a, dtype=float) for a in (q_r0, v_r0, a_r0, u0))
    vt = p.values["vertical"]
    ph = p.vertical
    kb, m = vt["k_body"], vt["mass"]
    q = (kb * q_r0[2] + ph.k0 * u0[2] - m * a_r0[2]) / (kb + ph.k0)
    for _ in range(60):
        r = kb * (q_r0[2] - q) + float(ph.phi(u0[2] - q)) - m * a_r0[2]
        dq = r / (kb + float(ph.dphi(u0[2] - q)))
        q += dq
        if abs(dq) < 1e-15 * (1.0 + abs(q)):
            break
    q_b = np.zeros(6)
    v_b = np.zeros(6)
    q_b[2], v_b[2] = q, v_r0[2]
    q_b[3], q_b[4], q_b[5] = u0[3], -u0[4], u0[5]
    k = _kinematics(p, q_r0, v_r0, q_b, v_b)
    q_b[0] = u0[0] - (k["vx"] - k["om"] * k["r_e"]) / k["V"]
    q_b[1] = u0[1] - k["vy"] / k["V"]
    return q_b, v_b


# --------------------------------------------------------------------------
# forward simulation (system B alone)
# --------------------------------------------------------------------------
@dataclass
class ContactSimulation:
    """Result of :func:`simulate_contact`: t (n,), wrench, q_b, v_b (n, 6)."""

    t: np.ndarray
    wrench: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray


def _interp(values, L, theta):
    """values (n, k) at t_j + theta h for j = 0..n-2 (stencil j-L/2+1.., shifted) -> (n-1, k)."""
    n = values.shape[0]
    L = min(L, n)
    j = np.arange(n - 1)
    s = np.clip(j - L // 2 + 1, 0, n - L)
    W = np.stack([_lagrange_weights(np.arange(L) - o, np.array([theta]))[0] for o in range(L - 1)])
    idx = s[:, None] + np.arange(L)[None, :]
    return np.einsum("jl,jlk->jk", W[j - s], values[idx])


def simulate_contact(params, t, q_r, v_r, a_r, u, x0=None, *, substeps=4,
                     stencil=DEFAULT_STENCIL) -> ContactSimulation:
    """Forward simulation of one wheel's contact surrogate for a given road ``u``.

    Classical RK4, ``substeps`` steps per sample, spindle motion and road between samples
    from the ``stencil``-point Lagrange interpolant; ``x0 = (q_b0, v_b0)`` default
    :func:`rest_state` at the first sample.
    """
    p = _check_contact(params)
    t, h = _check_time(t, stencil)
    n = t.size
    q_r, v_r, a_r, u = (_check_series(a, nm, n) for a, nm in
                        ((q_r, "q_r"), (v_r, "v_r"), (a_r, "a_r"), (u, "u")))
    S = int(substeps)
    if S < 1 or S != substeps:
        raise ValueError(f"substeps: expected an integer >= 1, got {substeps}")
    if x0 is None:
        x0 = rest_state(p, q_r[0], v_r[0], a_r[0], u[0])
    qb, vb = (np.asarray(a, dtype=float).copy() for a in x0)
    allv = np.concatenate([q_r, v_r, u], axis=1)
    thetas = sorted({(i + c) / S for i in range(S) for c in (0.0, 0.5, 1.0)} - {0.0, 1.0})
    ip = {th: _interp(allv, stencil, th) for th in thetas}

    def at(k, th):
        row = allv[k] if th == 0.0 else (allv[k + 1] if th == 1.0 else ip[th][k])
        return row[:6], row[6:12], row[12:]

    Q = np.empty((n, 6))
    Vb = np.empty((n, 6))
    hs = h / S
    for k in range(n):
        Q[k], Vb[k] = qb, vb
        if k == n - 1:
            break
        for i in range(S):
            a0 = at(k, i / S)
            am = at(k, (i + 0.5) / S)
            a1 = at(k, (i + 1.0) / S)
            k1q, k1v = state_derivative(p, a0[0], a0[1], qb, vb, a0[2])
            k2q, k2v = state_derivative(p, am[0], am[1], qb + 0.5 * hs * k1q, vb + 0.5 * hs * k1v, am[2])
            k3q, k3v = state_derivative(p, am[0], am[1], qb + 0.5 * hs * k2q, vb + 0.5 * hs * k2v, am[2])
            k4q, k4v = state_derivative(p, a1[0], a1[1], qb + hs * k3q, vb + hs * k3v, a1[2])
            qb = qb + hs / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
            vb = vb + hs / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    w = spindle_load(p, q_r, v_r, a_r, Q, Vb)
    return ContactSimulation(t=t, wrench=w, q_b=Q, v_b=Vb)


# --------------------------------------------------------------------------
# the Surrogate protocol (core/models/surrogates/base.py)
# --------------------------------------------------------------------------
def _wheelwise(params, fun, *arrays):
    """``fun(p, *arrays)`` over the four wheels (one call when the wheels share parameters)."""
    plist = [params[w] for w in WHEELS]
    if all(p == plist[0] for p in plist[1:]):
        return fun(plist[0], *arrays)
    outs = [fun(p, *(a[j] for a in arrays)) for j, p in enumerate(plist)]
    if isinstance(outs[0], tuple):
        return tuple(np.stack([o[i] for o in outs]) for i in range(len(outs[0])))
    return np.stack(outs)


def _load_state(p, q_r, v_r, q_b, v_b):
    k = _kinematics(p, q_r, v_r, q_b, v_b)
    return _to_road(k["c"], k["s"], _contact_load(p, k, q_b))


@register
class ContactSurrogate(Surrogate):
    """The contact surrogate (module docstring) under the Surrogate protocol: ``model: contact``
    and a ``contact:`` block in the surrogate YAML (config/surrogate_contact.yaml, the output of
    ``roadcalc fit-surrogate``); parameters :class:`ContactParams` per wheel.

    Where it leaves eq. 46's form (``V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR`` of the
    protocol): the load is :func:`spindle_load` (contact laws; of the spindle acceleration only
    ``M~ aR_z``), and system AB takes it and the state rate through
    :class:`~roadcalc_ros.core.models.surrogates.base.CoupledTerms`' ``load_state`` and
    ``body_rate``.
    """

    name = MODEL
    params_type = ContactParams
    config_blocks = ("contact",)
    diagonal_block = False          # its parameters are the named groups of `contact:`

    @classmethod
    def from_config(cls, config: Mapping) -> "ContactSurrogate":
        return cls({w: ContactParams.from_dict(config, w) for w in WHEELS})

    def to_config(self) -> dict:
        base = self.params["fl"].to_dict()
        wheels = {}
        for w in WHEELS:
            d = self.params[w].values
            over = {g: {k: v for k, v in kv.items() if base["contact"][g][k] != v}
                    for g, kv in d.items()}
            over = {g: kv for g, kv in over.items() if kv}
            if over:
                wheels[w] = over
        return {**base, "wheels": wheels}

    # --- eqs. 46 / 47 / 45 of this model ---------------------------------------------
    def spindle_load(self, wheel, q_r, v_r, a_r, q_b, v_b):
        return spindle_load(self.params[wheel], q_r, v_r, a_r, q_b, v_b)

    def start_state(self, q_r0, v_r0, a_r0, wrench0):
        out = [start_state(self.params[w], q_r0[j], v_r0[j], a_r0[j], wrench0[j])
               for j, w in enumerate(WHEELS)]
        return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])

    def rest_state(self, q_r0, v_r0, a_r0, u0):
        out = [rest_state(self.params[w], q_r0[j], v_r0[j], a_r0[j], u0[j])
               for j, w in enumerate(WHEELS)]
        return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])

    def moved_state(self, q_b, v_b, dq_r, dv_r):
        # only the vertical chain sits in spindle coordinates; slips and the road plane do not
        q_b, v_b = np.array(q_b, dtype=float), np.array(v_b, dtype=float)
        q_b[:, 2] += np.asarray(dq_r)[:, 2]
        v_b[:, 2] += np.asarray(dv_r)[:, 2]
        return q_b, v_b

    def static_compliance(self):
        return np.array([1.0 / self.params[w].k_body[2] + 1.0 / self.params[w].vertical.k0
                         for w in WHEELS])

    def static_sag_excess(self, fz):
        fz = np.asarray(fz, dtype=float)
        return np.array([float(self.params[w].vertical.phi_inverse(fz[j]))
                         - fz[j] / self.params[w].vertical.k0 for j, w in enumerate(WHEELS)])

    def road_force(self, q_b, u):
        # the vertical chain's road spring; the other slots carry no body force
        fu = np.zeros(np.shape(q_b))
        for j, w in enumerate(WHEELS):
            fu[j, 2] = float(self.params[w].vertical.phi(u[j, 2] - q_b[j, 2]))
        return fu

    def coupled_terms(self) -> CoupledTerms:
        def load_state(q_r, v_r, q_b, v_b):
            return _wheelwise(self.params, _load_state, q_r, v_r, q_b, v_b)

        def body_rate(q_r, v_r, q_b, v_b, u):
            return _wheelwise(self.params, state_derivative, q_r, v_r, q_b, v_b, u)

        return CoupledTerms(k_body=self._stack("k_body"), d_body=self._stack("d_body"),
                            hub_mass=self._stack("hub_mass"), mass=self._stack("mass"),
                            road_force=self.road_force, load_state=load_state,
                            body_rate=body_rate)

    def index(self) -> int:
        # module docstring: Sigma = h_x B non-singular in contact -> index 2
        return 2

    # --- inversion and forward simulation --------------------------------------------
    def inverter(self, wheel, sample_period, *, substeps=DEFAULT_SUBSTEPS,
                 stencil=DEFAULT_STENCIL) -> ContactInverter:
        return ContactInverter(self.params[wheel], sample_period, substeps=substeps,
                               stencil=stencil)

    def simulate(self, wheel, t, q_r, v_r, a_r, u, x0=None, *, substeps=4,
                 stencil=DEFAULT_STENCIL) -> ContactSimulation:
        return simulate_contact(self.params[wheel], t, q_r, v_r, a_r, u, x0, substeps=substeps,
                                stencil=stencil)
