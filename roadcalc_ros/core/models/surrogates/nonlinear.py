"""Nonlinear six-dimensional tire surrogate: radial lift-off and progressive stiffness.

Extends the linear surrogate of :mod:`roadcalc_ros.core.models.surrogates.diagonal` (M. Burger, "Calculating
road input data for vehicle simulation", Multibody Syst. Dyn. 2013, eqs. 45-47) in the
vertical DoF only, as the paper's conclusion suggests ("a more physical tire model"):

* eq. 45 (per DoF, diagonal): ``M qB'' = K_B (qR - qB) + D_B (vR - vB) + F_U``
  with the road force on the surrogate body
  ``F_U = K_U (u - qB)`` in x, y, rx, ry, rz (linear, as before) and in z
  ``F_U = phi(delta)``, ``delta = u_z - qB_z`` [m] (the road spring's compression; the springs
  have zero rest length, as printed in the paper), where

      phi(delta) = k0 delta (1 + c delta)   for delta > 0       [N]
      phi(delta) = 0                        for delta <= 0      (lift-off: the road cannot pull)

  ``k0 = k_road[2]`` [N/m] is the stiffness at zero load, ``c = progressive`` [1/m] its
  progressivity (tangent stiffness ``k0 (1 + 2 c delta)``). With ``lift_off: false`` the
  spring is the odd extension ``k0 delta (1 + c |delta|)``; ``c = 0`` and no lift-off is the
  linear surrogate exactly.
* eq. 46 (load on the spindle) and eq. 47 (``0 = V - v_REF``) are unchanged.

Inversion (index, method)
-------------------------
The control-constraint DAE eqs. 45 + 47 in ``(qB, vB, u)`` has, while in contact
(``phi' > 0``), index 2 in every DoF: eq. 47 contains ``(qB, vB)``, its first derivative
contains ``u`` through ``D_B phi'(delta) / M`` (checked by
:func:`roadcalc_ros.core.numerics.analysis.constraint_index_at` in the tests). In lift-off
``phi' = 0``: ``u_z`` does not enter the equations at all, it is not observable from the load
(no finite index), and a load that would need a pulling road (``F_U < 0``) cannot be
reproduced by any ``u_z``.

``u`` enters eq. 45 only through ``F_U``, and ``phi`` is a bijection of ``delta > 0`` onto
``F_U > 0``. The DAE is therefore solved in the algebraic variable ``F_U`` instead of ``u``:
in ``(qB, vB, F_U)`` it is *linear*, the Hessenberg index-2 DAE of the linear surrogate with
``F_U = K_U (u_lin - qB)``. Radau IIA collocation is invariant under such a pointwise change
of an algebraic variable (the stage equations are the same equations with
``F_i = phi(u_i - qB_i)`` at every stage, and the method is stiffly accurate), so the
3-stage Radau IIA solution of the nonlinear DAE is, exactly, the linear fast path of
:func:`~roadcalc_ros.core.models.surrogates.diagonal.invert_surrogate` (same substeps and stencil) followed by

    u_z = qB_z + phi^-1(F_U),   F_U = K_U,z (u_lin,z - qB_z).

The tests confirm this against the general Radau IIA solver
(:class:`roadcalc_ros.core.numerics.dae.RadauFixedStep` on the ``(qB, vB, u)`` form with the Newton
iteration on ``phi``) and against :func:`roadcalc_ros.core.numerics.inversion.solve_control_constraint`.
Where the constraint would need ``F_U < 0`` (lift-off) the inversion keeps ``u_z`` at the
contact boundary ``u_z = qB_z`` (``delta = 0``), flags the samples (``lift_off``) and
reports the force deficit ``min(F_U, 0)``; the surrogate state stays on the constraint
manifold, so the profile after the lift-off is the same as without it.

Forward simulation (:func:`simulate_surrogate_nl`) integrates eq. 45 with a fixed-step
3-stage Radau IIA method and a Newton iteration on the three vertical stage positions (the
five linear DoFs use the linear fast path), inputs between samples from the same Lagrange
stencil as the inversion. Measured on the synthetic drive of the tests (analytic spindle motion
and road, 1 kHz, no lift-off): ``u_z`` recovered to 4e-12 m, the forward model against DOP853
to 6e-13 relative RMS, ``forward(invert(load))`` reproduces the load to 1e-8 ... 1.4e-7
relative RMS per channel after the 0.25 s start transient.

Only numpy/scipy and the core.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from roadcalc_ros.core.models.surrogates.base import Inverter, Surrogate, register
from roadcalc_ros.core.models.surrogates.diagonal import (
    DEFAULT_STENCIL,
    DEFAULT_SUBSTEPS,
    RADAU_A,
    RADAU_C,
    WHEELS,
    DiagonalSurrogate,
    SurrogateInverter,
    SurrogateParams,
    _check_series,
    _check_time,
    _lagrange_weights,
    invert_surrogate,
    simulate_surrogate,
)
from roadcalc_ros.core.models.surrogates import diagonal as _lin

__all__ = [
    "NonlinearSurrogateParams",
    "NonlinearInversionResult",
    "NonlinearSimulationResult",
    "NonlinearSurrogateInverter",
    "NonlinearSurrogate",
    "invert_surrogate_nl",
    "simulate_surrogate_nl",
    "spindle_load",
    "body_acceleration",
    "road_force",
    "nl_dae_functions",
    "NL_KEYS",
]

#: keys of the ``nonlinear:`` block of config/surrogate_nl.yaml
NL_KEYS = ("progressive", "lift_off")


@dataclass(frozen=True)
class NonlinearSurrogateParams:
    """One wheel's nonlinear surrogate (module docstring).

    Attributes
    ----------
    linear : SurrogateParams
        The linear parameters (eqs. 45-46); ``linear.k_road[2]`` is ``k0`` [N/m].
    progressive : float
        ``c`` [1/m], >= 0: ``phi(delta) = k0 delta (1 + c delta)``.
    lift_off : bool
        Radial lift-off (``phi = 0`` for ``delta <= 0``); False: odd extension.

    The attributes ``mass, k_body, d_body, k_road, hub_mass`` ((6,) each) are those of
    ``linear``, so code that reads them (e.g. eq. 46) works unchanged; use the methods
    :meth:`body_acceleration` / :meth:`road_force` for eq. 45.
    """

    linear: SurrogateParams
    progressive: float = 0.0
    lift_off: bool = True

    def __post_init__(self):
        if not isinstance(self.linear, SurrogateParams):
            raise ValueError(f"linear: expected SurrogateParams, got {type(self.linear).__name__}")
        try:
            c = float(self.progressive)
        except (TypeError, ValueError):
            raise ValueError(f"progressive: expected a number [1/m], got {self.progressive!r}") from None
        if not np.isfinite(c) or c < 0:
            raise ValueError(f"progressive: must be finite and >= 0 [1/m], got {self.progressive}")
        if not isinstance(self.lift_off, (bool, np.bool_)):
            raise ValueError(f"lift_off: expected true/false, got {self.lift_off!r}")
        object.__setattr__(self, "progressive", c)
        object.__setattr__(self, "lift_off", bool(self.lift_off))

    # the linear parameter vectors, read-only
    mass = property(lambda self: self.linear.mass)
    k_body = property(lambda self: self.linear.k_body)
    d_body = property(lambda self: self.linear.d_body)
    k_road = property(lambda self: self.linear.k_road)
    hub_mass = property(lambda self: self.linear.hub_mass)

    @property
    def k0(self) -> float:
        """Vertical road-spring stiffness at zero load [N/m]."""
        return float(self.linear.k_road[2])

    @classmethod
    def from_dict(cls, d: Mapping, wheel: str | None = None) -> "NonlinearSurrogateParams":
        """Build from ``{"surrogate": {...}, "nonlinear": {...}, "wheels": {...}}``.

        ``surrogate`` / ``wheels`` as for :meth:`SurrogateParams.from_dict`; ``nonlinear``
        holds ``progressive`` [1/m] (default 0) and ``lift_off`` (default true). A wheel's
        entry under ``wheels`` may override ``progressive`` and ``lift_off`` too.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"d: expected a mapping, got {type(d).__name__}")
        nl = d.get("nonlinear", {}) or {}
        if not isinstance(nl, Mapping):
            raise ValueError("d['nonlinear']: expected a mapping (keys progressive, lift_off)")
        for key in nl:
            if key not in NL_KEYS:
                raise ValueError(f"nonlinear: unknown key {key!r} (expected {', '.join(NL_KEYS)})")
        wheels = d.get("wheels", {}) or {}
        over = dict(wheels.get(wheel) or {}) if (wheel is not None and isinstance(wheels, Mapping)) else {}
        nl_over = {k: over.pop(k) for k in NL_KEYS if k in over}
        lin_d = {k: v for k, v in d.items() if k not in ("nonlinear", "_source")}
        if wheel is not None and isinstance(wheels, Mapping):
            lin_d["wheels"] = {**wheels, wheel: over}
        lin = SurrogateParams.from_dict(lin_d, wheel)
        vals = {**{"progressive": 0.0, "lift_off": True}, **nl, **nl_over}
        try:
            return cls(lin, vals["progressive"], vals["lift_off"])
        except ValueError as exc:
            where = f"wheels[{wheel!r}]" if nl_over else "nonlinear"
            raise ValueError(f"{where}.{exc}") from None

    def to_dict(self) -> dict:
        """``{"surrogate": {...}, "nonlinear": {...}}``."""
        return {"surrogate": self.linear.to_dict(),
                "nonlinear": {"progressive": self.progressive, "lift_off": self.lift_off}}

    # --- the vertical road spring ---------------------------------------------------
    def phi(self, delta):
        """Vertical road force ``phi(delta)`` [N] for compression ``delta = u_z - qB_z`` [m]."""
        d = np.asarray(delta, dtype=float)
        k0, c = self.k0, self.progressive
        if self.lift_off:
            dp = np.maximum(d, 0.0)
            return k0 * dp * (1.0 + c * dp)
        return k0 * d * (1.0 + c * np.abs(d))

    def dphi(self, delta):
        """``phi'(delta)`` [N/m] (0 in lift-off)."""
        d = np.asarray(delta, dtype=float)
        k0, c = self.k0, self.progressive
        if self.lift_off:
            return np.where(d > 0.0, k0 * (1.0 + 2.0 * c * d), 0.0)
        return k0 * (1.0 + 2.0 * c * np.abs(d))

    def phi_inverse(self, force):
        """``delta = phi^-1(F)`` [m]; ``F <= 0`` gives 0 with lift-off (contact boundary).

        Root of ``c d^2 + d - F/k0 = 0`` in the cancellation-free form
        ``d = 2 (F/k0) / (1 + sqrt(1 + 4 c F/k0))`` (exact also for c = 0).
        """
        f = np.asarray(force, dtype=float) / self.k0
        if self.lift_off:
            fp = np.maximum(f, 0.0)
            return 2.0 * fp / (1.0 + np.sqrt(1.0 + 4.0 * self.progressive * fp))
        fa = np.abs(f)
        return np.sign(f) * 2.0 * fa / (1.0 + np.sqrt(1.0 + 4.0 * self.progressive * fa))

    # --- eqs. 45-46 -------------------------------------------------------------------
    def road_force(self, q_b, u):
        """Force of the road spring on the surrogate body, ``(..., 6)`` [N, N m]."""
        return road_force(self, q_b, u)

    def spindle_load(self, q_r, v_r, a_r, q_b, v_b):
        """Eq. 46 (unchanged), ``(..., 6)``."""
        return spindle_load(self, q_r, v_r, a_r, q_b, v_b)

    def body_acceleration(self, q_r, v_r, q_b, v_b, u):
        """Eq. 45 with the nonlinear vertical road spring, ``(..., 6)``."""
        return body_acceleration(self, q_r, v_r, q_b, v_b, u)


def _check_nl(params):
    if not isinstance(params, NonlinearSurrogateParams):
        raise ValueError(f"params: expected NonlinearSurrogateParams, got {type(params).__name__}")
    return params


def road_force(params, q_b, u):
    """Road force on the body: ``K_U (u - qB)``, in z ``phi(u_z - qB_z)``; ``(..., 6)``."""
    p = params
    q_b = np.asarray(q_b, dtype=float)
    u = np.asarray(u, dtype=float)
    f = p.k_road * (u - q_b)
    if isinstance(p, NonlinearSurrogateParams):
        f = np.array(f, copy=True)
        f[..., 2] = p.phi(u[..., 2] - q_b[..., 2])
    return f


def spindle_load(params, q_r, v_r, a_r, q_b, v_b):
    """Eq. 46: ``V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR``, ``(..., 6)`` [N, N m].

    Same signature as :func:`roadcalc_ros.core.models.surrogates.diagonal.spindle_load`; accepts linear
    or nonlinear parameters (eq. 46 does not contain the road spring).
    """
    return _lin.spindle_load(params, q_r, v_r, a_r, q_b, v_b)


def body_acceleration(params, q_r, v_r, q_b, v_b, u):
    """Eq. 45: ``qB'' = (K_B (qR - qB) + D_B (vR - vB) + F_U(qB, u)) / M``, ``(..., 6)``.

    Same signature as :func:`roadcalc_ros.core.models.surrogates.diagonal.body_acceleration`; with
    :class:`NonlinearSurrogateParams` the vertical road force is ``phi`` (lift-off).
    """
    p = params
    return (p.k_body * (np.asarray(q_r) - q_b) + p.d_body * (np.asarray(v_r) - v_b)
            + road_force(p, q_b, u)) / p.mass


def nl_dae_functions(params, q_r_fun, v_r_fun, a_r_fun, dof=2):
    """The inversion DAE of one DoF in the general form of :mod:`roadcalc_ros.core.numerics.inversion`.

    Parameters
    ----------
    params : NonlinearSurrogateParams
    q_r_fun, v_r_fun, a_r_fun : callables ``t -> (6,)`` spindle motion
    dof : int, DoF index (2 = z, the nonlinear one)

    Returns
    -------
    f, h : callables ``f(t, x, u) -> (2,)`` (eq. 45, ``x = (qB, vB)``) and
        ``h(t, x, u) -> (1,)`` (eq. 46), for ``solve_control_constraint(f, h, t, v_REF, x0)``
        and ``analysis.constraint_index_at``.
    """
    p = _check_nl(params)
    i = int(dof)
    m, kb, db, mt = p.mass[i], p.k_body[i], p.d_body[i], p.hub_mass[i]

    def force(x, u):
        if i == 2:
            return float(p.phi(u[0] - x[0]))
        return p.k_road[i] * (u[0] - x[0])

    def f(t, x, u):
        qr, vr = q_r_fun(t)[i], v_r_fun(t)[i]
        # eq. 45
        return np.array([x[1], (kb * (qr - x[0]) + db * (vr - x[1]) + force(x, u)) / m])

    def h(t, x, u):
        qr, vr, ar = q_r_fun(t)[i], v_r_fun(t)[i], a_r_fun(t)[i]
        # eq. 46
        return np.array([-kb * (qr - x[0]) - db * (vr - x[1]) + mt * ar])

    return f, h


# --------------------------------------------------------------------------
# inversion
# --------------------------------------------------------------------------
@dataclass
class NonlinearInversionResult:
    """Result of :func:`invert_surrogate_nl`; arrays (n, 6) unless stated.

    Attributes
    ----------
    t : (n,) sample times [s]
    u : virtual road profile [m, rad]
    q_b, v_b : surrogate body position and velocity
    road_force : F_U, force of the road spring on the body demanded by eq. 47 [N, N m]
    lift_off : (n,) bool, samples where eq. 47 needs a pulling road (F_U,z < 0); there
        ``u_z = qB_z`` (contact boundary)
    force_deficit : (n,) ``min(F_U,z, 0)`` [N], the part of the load the surrogate cannot
        reproduce
    residual : eq. 47 residual of the surrogate state [N, N m]
    """

    t: np.ndarray
    u: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    road_force: np.ndarray
    lift_off: np.ndarray
    force_deficit: np.ndarray
    residual: np.ndarray


def _road_from_force(p, q_b, u_lin):
    """u from the linear-path solution: F_U = K_U (u_lin - qB); u_z = qB_z + phi^-1(F_U,z)."""
    f_u = p.k_road * (u_lin - q_b)
    u = np.array(u_lin, copy=True)
    u[:, 2] = q_b[:, 2] + p.phi_inverse(f_u[:, 2])
    lift = (f_u[:, 2] < 0.0) if p.lift_off else np.zeros(len(u), dtype=bool)
    return u, f_u, lift


def invert_surrogate_nl(params, t, q_r, v_r, a_r, wrench, *, substeps=DEFAULT_SUBSTEPS,
                        stencil=DEFAULT_STENCIL):
    """Solve eqs. 45-47 of the nonlinear surrogate for one wheel's virtual road (batch).

    Parameters
    ----------
    params : NonlinearSurrogateParams
    t : (n,) uniform sample times [s], n >= stencil
    q_r, v_r, a_r : (n, 6) spindle position [m, rad], velocity, acceleration
    wrench : (n, 6) measured spindle load v_REF [N, N m]
    substeps, stencil : int
        Radau IIA steps per sample interval, Lagrange stencil length (as the linear path).

    Returns
    -------
    NonlinearInversionResult
        The 3-stage Radau IIA solution (module docstring: solved in the algebraic variable
        F_U, exact for the nonlinear DAE); lift-off samples flagged.
    """
    p = _check_nl(params)
    lin = invert_surrogate(p.linear, t, q_r, v_r, a_r, wrench, substeps=substeps, stencil=stencil)
    u, f_u, lift = _road_from_force(p, lin.q_b, lin.u)
    return NonlinearInversionResult(t=lin.t, u=u, q_b=lin.q_b, v_b=lin.v_b, road_force=f_u,
                                    lift_off=lift, force_deficit=np.minimum(f_u[:, 2], 0.0),
                                    residual=lin.residual)


class NonlinearSurrogateInverter(Inverter):
    """Streaming inversion of the nonlinear surrogate (same interface as
    :class:`roadcalc_ros.core.models.surrogates.diagonal.SurrogateInverter`).

    ``push(q_r, v_r, a_r, wrench)`` with arrays (m, 6) returns ``(first_index, u (j, 6))``,
    ``finish()`` flushes the rest; the concatenation equals :func:`invert_surrogate_nl`.
    ``lift_off`` (property) holds the flags of the samples returned so far.
    """

    def __init__(self, params, sample_period, *, substeps=DEFAULT_SUBSTEPS, stencil=DEFAULT_STENCIL):
        self.params = _check_nl(params)
        self._inv = SurrogateInverter(self.params.linear, sample_period, substeps=substeps,
                                      stencil=stencil)
        self._out = 0
        self._lift = []

    @property
    def samples_received(self):
        """Number of samples pushed so far."""
        return self._inv.samples_received

    @property
    def min_samples(self):
        """Samples a drive needs at least (the stencil length)."""
        return self._inv.min_samples

    @property
    def lag(self):
        """Samples the output lags behind the input (as the linear inverter)."""
        return self._inv.lag

    @property
    def lift_off(self):
        """(j,) bool lift-off flags of the samples returned so far."""
        return np.concatenate(self._lift) if self._lift else np.zeros(0, dtype=bool)

    def unmatched(self):
        """The lift-off flags (:meth:`Inverter.unmatched`): there eq. 47 needs a pulling road."""
        return self.lift_off

    def _convert(self, first, u_lin):
        if u_lin.shape[0] == 0:
            return first, u_lin
        q_b, _ = self._inv.state()
        o = first - self._inv.state_offset
        qb = q_b[o:o + u_lin.shape[0]]
        u, _, lift = _road_from_force(self.params, qb, u_lin)
        self._lift.append(lift)
        self._out = first + u.shape[0]
        return first, u

    def push(self, q_r, v_r, a_r, wrench):
        """Feed m samples (arrays (m, 6)); return ``(first_index, u (j, 6))``."""
        return self._convert(*self._inv.push(q_r, v_r, a_r, wrench))

    def finish(self):
        """Integrate the remaining intervals; return ``(first_index, u (j, 6))``."""
        return self._convert(*self._inv.finish())

    def state(self):
        """Surrogate state ``(q_b, v_b)`` (j, 6) of the samples done so far (from sample
        :attr:`state_offset` on)."""
        return self._inv.state()

    @property
    def state_offset(self):
        """Sample index of ``state()[0]`` and ``lift_off[0]``."""
        return self._inv.state_offset

    def release_states(self):
        """Forget states and lift-off flags of the samples returned so far."""
        self._inv.release_states()
        self._lift = []


# --------------------------------------------------------------------------
# forward simulation
# --------------------------------------------------------------------------
@dataclass
class NonlinearSimulationResult:
    """Result of :func:`simulate_surrogate_nl`; arrays (n, 6): wrench (eq. 46), q_b, v_b;
    ``lift_off`` (n,) bool where ``u_z <= qB_z`` (no contact), ``newton_iterations`` total."""

    t: np.ndarray
    wrench: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    lift_off: np.ndarray
    newton_iterations: int


def _stage_inputs(values, substeps, stencil):
    """Lagrange-interpolated values at the Radau stage times of every substep.

    values (n, k) at the samples -> (n-1, S, 3, k), the stencil of interval j being samples
    ``clip(j - L/2 + 1, 0, n - L) ..`` (as in the linear surrogate).
    """
    n = values.shape[0]
    S, L = substeps, stencil
    j = np.arange(n - 1)
    start = np.clip(j - (L // 2 - 1), 0, n - L)
    off = j - start
    theta = ((np.arange(S)[:, None] + RADAU_C[None, :]) / S).ravel()  # (3S,) / h
    w = np.stack([_lagrange_weights(np.arange(L) - o, theta) for o in range(L - 1)])  # (L-1, 3S, L)
    idx = start[:, None] + np.arange(L)[None, :]  # (n-1, L)
    out = np.einsum("msl,mlk->msk", w[off], values[idx])  # (n-1, 3S, k)
    return out.reshape(n - 1, S, 3, values.shape[1])


def simulate_surrogate_nl(params, t, q_r, v_r, a_r, u, x0=None, *, substeps=DEFAULT_SUBSTEPS,
                          stencil=DEFAULT_STENCIL, newton_tol=1e-13, max_newton=30):
    """Forward simulation of the nonlinear surrogate (eq. 45) for a given road ``u``.

    Parameters
    ----------
    params : NonlinearSurrogateParams
    t : (n,) uniform sample times [s], n >= stencil
    q_r, v_r, a_r : (n, 6) spindle motion ; u : (n, 6) virtual road [m, rad]
    x0 : tuple (q_b0, v_b0) of (6,), optional
        Default: the steady state ``vB = vR, aB = aR`` at t0 (vertical: root of eq. 45 with
        the nonlinear spring, by Newton).
    substeps, stencil : int
        Radau IIA steps per sample interval and Lagrange stencil (as the inversion).
    newton_tol : float
        Newton tolerance on the vertical stage positions, relative to ``1e-3 + |qB|`` [m].
    max_newton : int

    Returns
    -------
    NonlinearSimulationResult

    Notes
    -----
    x, y, rx, ry, rz: :func:`roadcalc_ros.core.models.surrogates.diagonal.simulate_surrogate` (linear, exact
    per-sample maps). z: one 3-stage Radau IIA step ``Y = 1 y + hs (A (x) I) f(Y)`` per
    substep; the linear part of f is eliminated, leaving the three stage positions ``Q`` in
    ``Q = P y + R g + T phi(u - Q) / M`` (Newton with ``phi'``; semismooth at the lift-off
    kink). Error O(hs^5) in the state for smooth ``u`` (order 5), plus the interpolation.
    """
    p = _check_nl(params)
    t, h = _check_time(t, stencil)
    n = t.size
    q_r, v_r, a_r, u = (_check_series(a, nm, n) for a, nm in
                        ((q_r, "q_r"), (v_r, "v_r"), (a_r, "a_r"), (u, "u")))
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps: expected an integer >= 1, got {substeps}")
    S = int(substeps)
    m, kb, db = p.mass[2], p.k_body[2], p.d_body[2]
    # initial state
    if x0 is None:
        # eq. 45 static: K_B (qR - q) + phi(u - q) = M aR, vB = vR (Newton on q)
        qr0, ur0, ar0 = q_r[0, 2], u[0, 2], a_r[0, 2]
        q = (kb * qr0 + p.k0 * ur0 - m * ar0) / (kb + p.k0)
        for _ in range(60):
            r = kb * (qr0 - q) + float(p.phi(ur0 - q)) - m * ar0
            dq = r / (kb + float(p.dphi(ur0 - q)))
            q += dq
            if abs(dq) < 1e-15 * (1.0 + abs(q)):
                break
        lin0 = ((p.k_body * q_r[0] + p.k_road * u[0] - p.mass * a_r[0]) / (p.k_body + p.k_road),
                v_r[0].copy())
        lin0[0][2] = q
        x0 = lin0
    else:
        try:
            q0, v0 = x0
        except (TypeError, ValueError):
            raise ValueError("x0: expected a pair (q_b0, v_b0)") from None
        x0 = (_lin._vec6(q0, "x0[0] (q_b0)"), _lin._vec6(v0, "x0[1] (v_b0)"))
    lin = simulate_surrogate(p.linear, t, q_r, v_r, a_r, u, x0=x0, substeps=S, stencil=stencil)
    q_b, v_b = lin.q_b.copy(), lin.v_b.copy()

    # vertical DoF: y = (q, v), f(y) = A y + g + e2 phi(u - q) / M,  g = (0, (K_B qR + D_B vR)/M)
    hs = h / S
    A = np.array([[0.0, 1.0], [-kb / m, -db / m]])
    big = np.eye(6) - hs * np.kron(RADAU_A, A)  # stage unknowns (q1, v1, q2, v2, q3, v3)
    inv = np.linalg.inv(big)
    ones_y = np.kron(np.ones((3, 1)), np.eye(2))  # (6, 2)
    e2 = np.kron(RADAU_A, np.array([[0.0], [1.0]]))  # (6, 3): hs * A_ij * e2 psi_j
    P = inv @ ones_y  # Y = P y + hs inv (RA (x) I) G + hs inv e2' psi
    Rg = hs * inv @ np.kron(RADAU_A, np.eye(2))  # (6, 6) times stacked g
    Tp = hs * inv @ e2  # (6, 3) times psi = phi(u - Q) / M
    iq = [0, 2, 4]
    Pq, Rq, Tq = P[iq], Rg[iq], Tp[iq]
    qi = _stage_inputs(np.stack([q_r[:, 2], v_r[:, 2], u[:, 2]], axis=1), S, stencil)
    gst = np.zeros(qi.shape[:3] + (2,))
    gst[..., 1] = (kb * qi[..., 0] + db * qi[..., 1]) / m  # (n-1, S, 3, 2)
    gst = gst.reshape(n - 1, S, 6)
    ust = qi[..., 2]  # (n-1, S, 3)
    y = np.array([x0[0][2], x0[1][2]])
    q_b[0, 2], v_b[0, 2] = y
    eye3 = np.eye(3)
    iters = 0
    phi, dphi = p.phi, p.dphi
    for k in range(n - 1):
        for s in range(S):
            g, us = gst[k, s], ust[k, s]
            base = Pq @ y + Rq @ g
            Q = base + Tq @ (phi(us - base) / m)  # predictor: road force at the base point
            for _ in range(max_newton):
                iters += 1
                res = Q - base - Tq @ (phi(us - Q) / m)
                jac = eye3 + Tq * (dphi(us - Q) / m)[None, :]
                dq = np.linalg.solve(jac, res)
                Q = Q - dq
                if np.max(np.abs(dq)) <= newton_tol * (1e-3 + np.max(np.abs(Q))):
                    break
            else:
                raise FloatingPointError(
                    f"simulate_surrogate_nl: Newton did not converge at t = {t[k] + s * hs:.6f} s")
            Y = P @ y + Rg @ g + Tp @ (phi(us - Q) / m)
            y = Y[4:6]  # stiffly accurate: y_{n+1} = last stage
        q_b[k + 1, 2], v_b[k + 1, 2] = y
    wrench = spindle_load(p, q_r, v_r, a_r, q_b, v_b)
    lift = (u[:, 2] - q_b[:, 2] <= 0.0) if p.lift_off else np.zeros(n, dtype=bool)
    return NonlinearSimulationResult(t=t, wrench=wrench, q_b=q_b, v_b=v_b, lift_off=lift,
                                     newton_iterations=iters)


# --------------------------------------------------------------------------
# the Surrogate protocol (base.py)
# --------------------------------------------------------------------------
@register
class NonlinearSurrogate(Surrogate):
    """The surrogate with the progressive vertical road spring and lift-off (module docstring).

    ``model: nonlinear`` in the surrogate YAML (a file with a ``nonlinear:`` block and no
    ``model:`` key selects it too, as config/surrogate_nl.yaml); parameters
    :class:`NonlinearSurrogateParams` per wheel.
    """

    name = "nonlinear"
    params_type = NonlinearSurrogateParams
    config_blocks = ("nonlinear",)

    @classmethod
    def from_config(cls, config: Mapping) -> "NonlinearSurrogate":
        return cls({w: NonlinearSurrogateParams.from_dict(config, w) for w in WHEELS})

    def to_config(self) -> dict:
        per = {}
        for w in WHEELS:
            d = self.params[w].to_dict()
            per[w] = {**d["surrogate"], **d["nonlinear"]}
        base = per["fl"]
        return {"model": self.name,
                "surrogate": {k: v for k, v in base.items() if k not in NL_KEYS},
                "nonlinear": {k: base[k] for k in NL_KEYS},
                "wheels": _lin._wheel_overrides(per, base)}

    def rest_state(self, q_r0, v_r0, a_r0, u0):
        # eq. 45 at rest: K_B (qR - qB) + F_U(qB, u) = M aR, vB = vR; z by Newton on phi
        q_r0, v_r0, a_r0, u0 = (np.asarray(a, dtype=float) for a in (q_r0, v_r0, a_r0, u0))
        qb = np.empty((4, 6))
        for j, w in enumerate(WHEELS):
            p = self.params[w]
            qb[j] = (p.k_body * q_r0[j] + p.k_road * u0[j] - p.mass * a_r0[j]) / (p.k_body
                                                                                 + p.k_road)
            q = qb[j, 2]
            for _ in range(60):
                r = p.k_body[2] * (q_r0[j, 2] - q) + float(p.phi(u0[j, 2] - q)) \
                    - p.mass[2] * a_r0[j, 2]
                dq = r / (p.k_body[2] + float(p.dphi(u0[j, 2] - q)))
                q += dq
                if abs(dq) < 1e-15 * (1.0 + abs(q)):
                    break
            qb[j, 2] = q
        return qb, v_r0.copy()

    def static_compliance(self):
        # at zero load: K_B in series with the road spring's k0 (= k_road z)
        return DiagonalSurrogate({w: self.params[w].linear for w in WHEELS}).static_compliance()

    def static_sag_excess(self, fz):
        # K_B in series with phi: Fz / K_B + phi^-1(Fz) = Fz (1/K_B + 1/k0) + this
        fz = np.asarray(fz, dtype=float)
        return np.array([float(self.params[w].phi_inverse(fz[j])) - fz[j] / self.params[w].k0
                         for j, w in enumerate(WHEELS)])

    @functools.cached_property
    def _road_force(self):
        # the four wheels' constants once (system AB calls this at every RK4 stage)
        ku = self._stack("k_road")
        k0 = ku[:, 2].copy()
        lift = np.array([self.params[w].lift_off for w in WHEELS])
        c = np.array([self.params[w].progressive for w in WHEELS])  # 1/m

        def road_force(q_b, u):
            fu = ku * (u - q_b)
            d = u[:, 2] - q_b[:, 2]  # compression of the vertical road spring [m]
            dp = np.where(lift, np.maximum(d, 0.0), d)
            fu[:, 2] = k0 * dp * (1.0 + c * np.abs(dp))  # phi (lift-off: 0 for d <= 0)
            return fu
        return road_force

    def road_force(self, q_b, u):
        return self._road_force(np.asarray(q_b, dtype=float), np.asarray(u, dtype=float))

    def coupled_terms(self):
        return dataclasses.replace(super().coupled_terms(), road_force=self._road_force)

    def index(self) -> int:
        # in contact (phi' > 0) the index of the linear surrogate (module docstring)
        return DiagonalSurrogate({w: self.params[w].linear for w in WHEELS}).index()

    def inverter(self, wheel, sample_period, *, substeps=DEFAULT_SUBSTEPS,
                 stencil=DEFAULT_STENCIL) -> "NonlinearSurrogateInverter":
        return NonlinearSurrogateInverter(self.params[wheel], sample_period, substeps=substeps,
                                          stencil=stencil)

    def simulate(self, wheel, t, q_r, v_r, a_r, u, x0=None, *, substeps=DEFAULT_SUBSTEPS,
                 stencil=DEFAULT_STENCIL) -> NonlinearSimulationResult:
        return simulate_surrogate_nl(self.params[wheel], t, q_r, v_r, a_r, u, x0,
                                     substeps=substeps, stencil=stencil)
