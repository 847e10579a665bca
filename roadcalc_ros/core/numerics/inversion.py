"""Method of control constraints (Burger 2013, SS 2.2, eqs. 13-15).

The inverse control problem "find u with h(t, x, u) = y_ref(t)" for
``x' = f(t, x, u)`` is solved as the DAE

    x' = f(t, x, u)                        (eq. 13)
    0  = h(t, x, u) - y_ref(t)             (eq. 14)
    (x, u)(t0) = (x0, u0)                  (eq. 15)

in ``z = (x, u)`` with the mass matrix ``diag(I, 0)``, integrated by the
RADAU5-class solver :func:`roadcalc_ros.core.numerics.dae.solve_dae`.

* ``y_ref`` is given at sample times and interpolated by a quintic
  interpolating B-spline (``scipy.interpolate.make_interp_spline``, k = 5,
  not-a-knot): C^4, so that the up to two derivatives an index-3 problem
  needs are continuous; error O(h^6) in the value and O(h^(6-j)) in the j-th
  derivative for smooth data (h: sample spacing).
* The index is determined at ``(t0, x0, u0)`` by
  :func:`roadcalc_ros.core.numerics.analysis.constraint_index_at` (structure algorithm
  on the linearisation); index > 3 is refused with a ValueError naming the
  index found (Radau IIA is reliable up to index 3, paper SS 2.2.1).
  The per-variable index (``analysis.variable_index``) is passed to the
  solver (RADAU5's NIND1/2/3 error scaling).
* Consistent initial values (eq. 15): ``x0`` is given. Index 1: ``u0`` solves
  ``h(t0, x0, u0) = y_ref(t0)`` (Newton from the guess ``u0``). Index >= 2:
  the constraint does not contain u; ``x0`` must satisfy it and its hidden
  derivatives up to the rows' relative degree minus one (checked, ValueError
  otherwise), and ``u0`` solves the ``r_i``-th derivative of row ``i``,
  ``h_i^(r_i)(t0, x0, u0) = y_ref_i^(r_i)(t0)``, where the derivatives of h
  along the flow are nested central differences in the direction
  ``(1, f(t, x, u))`` (exact for linear h up to rounding). If the decoupling
  matrix is singular (rows combine), the guess ``u0`` is used as is; Radau
  IIA does not need it (the algebraic stage values do not depend on it).

The tire surrogates have dedicated fast paths (:mod:`roadcalc_ros.core.models.surrogates`);
this general method is their reference in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.optimize import root

from roadcalc_ros.core.numerics.analysis import constraint_index_at, linearize, variable_index
from roadcalc_ros.core.numerics.dae import DaeResult, solve_dae

__all__ = [
    "solve_control_constraint",
    "ControlConstraintResult",
    "MAX_INDEX",
]

#: largest index the method accepts (paper SS 2.2.1: "up to three ... robust")
MAX_INDEX = 3


@dataclass
class ControlConstraintResult:
    """Result of :func:`solve_control_constraint`.

    Attributes
    ----------
    t : (n,) sample times [s]
    x : (n, n_x) states ; u : (n, n_u) computed input
    index : int, differentiation index found at t0
    variable_index : (n_x + n_u,) per-variable index passed to the solver
    u0 : (n_u,) consistent initial input used
    success : bool ; message : str
    dae : DaeResult of the solver (counters, dense output)
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    index: int
    variable_index: np.ndarray
    u0: np.ndarray
    success: bool
    message: str
    dae: DaeResult


def _vector(a, name):
    arr = np.atleast_1d(np.asarray(a, dtype=float))
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] is not finite")
    return arr


def _relative_degrees(A, B, C, D, tol=1e-7):
    """Row relative degrees r_i (0 if D_i != 0, else min j with C_i A^(j-1) B != 0)
    and whether the decoupling matrix (rows D_i or C_i A^(r_i-1) B) is nonsingular."""
    n_x = A.shape[0]
    b_norm = max(np.abs(B).max(initial=0.0), 1e-300)
    r = np.full(C.shape[0], -1)
    rows = np.zeros_like(D)
    for i in range(C.shape[0]):
        c, d = C[i], D[i]
        norm = max(np.abs(c).max(initial=0.0), np.abs(d).max(initial=0.0), 1e-300)
        if np.abs(d).max(initial=0.0) > tol * norm:
            r[i], rows[i] = 0, d
            continue
        for j in range(1, n_x + 1):
            c = c / max(np.abs(c).max(initial=0.0), 1e-300)
            cb = c @ B
            if np.abs(cb).max(initial=0.0) > tol * b_norm:
                r[i], rows[i] = j, cb
                break
            c = c @ A
    if np.any(r < 0):
        return r, False
    s = np.linalg.svd(rows / np.abs(rows).max(axis=1, keepdims=True), compute_uv=False)
    return r, bool(s[-1] > 1e-8 * s[0])


def solve_control_constraint(f, h, t, y_ref, x0, u0=None, *, dfdx=None, dfdu=None, dhdx=None,
                             dhdu=None, rtol=1e-6, atol=1e-8, max_step=None):
    """Solve the inverse control problem by the method of control constraints.

    Parameters
    ----------
    f : callable ``f(t, x, u) -> (n_x,)`` (eq. 13)
    h : callable ``h(t, x, u) -> (n_y,)`` (eq. 14), ``n_y = n_u``
    t : (n,) increasing sample times [s], n >= 6
    y_ref : (n, n_y) reference outputs at ``t``
    x0 : (n_x,) initial state (must satisfy the constraint and, for index >= 3,
        its hidden derivatives)
    u0 : (n_u,), optional; guess for the consistent initial input (zeros)
    dfdx, dfdu, dhdx, dhdu : callables ``(t, x, u) -> matrix``, optional
        Jacobians; missing ones come from finite differences.
    rtol, atol : float ; solver tolerances (see ``solve_dae``)
    max_step : float, optional ; default: the sample spacing

    Returns
    -------
    ControlConstraintResult
        ``x`` and ``u`` at the sample times. If the solver fails (Newton
        divergence, step too small) ``success`` is False, ``message`` says why
        and where, and the samples after the failure are NaN.

    Raises
    ------
    ValueError
        Bad shapes or non-finite values (naming argument and index), index > 3
        (the message states the index found) or no finite index, inconsistent
        ``x0``.
    """
    if not callable(f) or not callable(h):
        raise ValueError("f, h: expected callables f(t, x, u), h(t, x, u)")
    t = _vector(t, "t")
    if t.size < 6:
        raise ValueError(f"t: need at least 6 samples (quintic spline), got {t.size}")
    if np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValueError(f"t: must be strictly increasing (t[{i + 1}] <= t[{i}])")
    y_ref = np.asarray(y_ref, dtype=float)
    if y_ref.ndim == 1:
        y_ref = y_ref[:, None]
    if y_ref.ndim != 2 or y_ref.shape[0] != t.size:
        raise ValueError(f"y_ref: expected shape ({t.size}, n_y), got {y_ref.shape}")
    bad = np.argwhere(~np.isfinite(y_ref))
    if bad.size:
        raise ValueError(f"y_ref[{bad[0][0]}, {bad[0][1]}] (sample {bad[0][0]}) is not finite")
    x0 = _vector(x0, "x0")
    n_x, n_y = x0.size, y_ref.shape[1]
    u0 = np.zeros(n_y) if u0 is None else _vector(u0, "u0")
    if u0.size != n_y:
        raise ValueError(f"u0: expected {n_y} values (n_u = n_y), got {u0.size}")
    f0 = np.asarray(f(t[0], x0, u0), dtype=float)
    h0 = np.asarray(h(t[0], x0, u0), dtype=float)
    if f0.shape != (n_x,):
        raise ValueError(f"f(t0, x0, u0): expected shape ({n_x},), got {f0.shape}")
    if h0.shape != (n_y,):
        raise ValueError(f"h(t0, x0, u0): expected shape ({n_y},) like y_ref[0], got {h0.shape}")

    # quintic interpolating spline of y_ref (C^4, O(h^6))
    spline = make_interp_spline(t, y_ref, k=5)
    jacs = dict(dfdx=dfdx, dfdu=dfdu, dhdx=dhdx, dhdu=dhdu)
    index = constraint_index_at(f, h, t[0], x0, u0, **jacs)
    if index > MAX_INDEX:
        raise ValueError(
            f"the control-constraint DAE has index {index} at t0 = {t[0]} (> {MAX_INDEX}): "
            "Radau IIA is not reliable beyond index 3 and the noise in y_ref is amplified by "
            f"its first {index - 1} derivatives (eq. 20); choose outputs nearer to the input")
    A, B, C, D = linearize(f, h, t[0], x0, u0, **jacs)
    _, per = variable_index(A, B, C, D, tol=1e-6)
    u0 = _consistent_u0(f, h, spline, t, x0, u0, index, (A, B, C, D))

    def fun(tt, z):
        x, u = z[:n_x], z[n_x:]
        return np.concatenate([f(tt, x, u), np.asarray(h(tt, x, u), dtype=float) - spline(tt)])

    jac = None
    if all(j is not None for j in jacs.values()):
        def jac(tt, z):
            x, u = z[:n_x], z[n_x:]
            return np.block([[dfdx(tt, x, u), dfdu(tt, x, u)], [dhdx(tt, x, u), dhdu(tt, x, u)]])

    mass = np.concatenate([np.ones(n_x), np.zeros(n_y)])
    h_min = float(np.min(np.diff(t)))
    res = solve_dae(fun, (t[0], t[-1]), np.concatenate([x0, u0]), mass=mass, index=per, rtol=rtol,
                    atol=atol, t_eval=t, jac=jac, max_step=h_min if max_step is None else max_step,
                    first_step=min(1e-3 * h_min, 1e-6))
    m = res.y.shape[1]
    z = np.full((t.size, n_x + n_y), np.nan)
    z[:m] = res.y.T
    z[0, n_x:] = u0
    return ControlConstraintResult(t=t, x=z[:, :n_x], u=z[:, n_x:], index=index, variable_index=per,
                                   u0=u0, success=bool(res.success), message=res.message, dae=res)


def _flow_derivative(f, h_j, delta):
    """h_{j+1}(t, x, u) = d/dt h_j along (1, f(t, x, u)) by a central difference."""
    def h_next(tt, x, u):
        dx = f(tt, x, u)
        return (np.asarray(h_j(tt + delta, x + delta * dx, u), dtype=float)
                - np.asarray(h_j(tt - delta, x - delta * dx, u), dtype=float)) / (2 * delta)
    return h_next


def _consistent_u0(f, h, spline, t, x0, u_guess, index, lin):
    """Eq. 15: consistent u0 (module docstring)."""
    t0 = t[0]
    if index == 1:
        sol = root(lambda u: np.asarray(h(t0, x0, u), dtype=float) - spline(t0), u_guess, method="hybr")
        if not _solved(sol, 1.0 + float(np.abs(spline(t0)).max()), 1e-10):
            raise ValueError(f"u0: h(t0, x0, u0) = y_ref(t0) has no solution near the guess ({sol.message})")
        return sol.x
    r, ok = _relative_degrees(*lin)
    if not ok:
        return u_guess
    # central-difference step: rounding ~ eps / delta^j against truncation ~ delta^2
    delta = (1e-3 if r.max() <= 1 else 3e-2) * float(np.min(np.diff(t)))
    derivs = [h]
    for _ in range(int(r.max())):
        derivs.append(_flow_derivative(f, derivs[-1], delta))
    # hidden constraints: h_i^(j)(t0, x0) = y_ref_i^(j)(t0) for j < r_i
    for j in range(int(r.max())):
        rows = np.flatnonzero(r > j)
        val = np.asarray(derivs[j](t0, x0, u_guess), dtype=float)[rows]
        ref = spline(t0, nu=j)[rows]
        scale = np.abs(ref).max(initial=0.0) + np.abs(val).max(initial=0.0) + 1.0
        tol = (1e-8 if j == 0 else 1e-5) * scale
        if np.any(np.abs(val - ref) > tol):
            i = rows[int(np.argmax(np.abs(val - ref)))]
            what = "the constraint eq. 14" if j == 0 else f"its hidden derivative of order {j}"
            raise ValueError(f"x0 is not consistent: output {i} violates {what} at t0 "
                             f"(residual {float(np.abs(val - ref).max()):.3g}); eq. 15 needs "
                             "x0 on the constraint manifold")

    def resid(u):
        out = np.empty(r.size)
        for i, ri in enumerate(r):
            out[i] = np.asarray(derivs[ri](t0, x0, u), dtype=float)[i] - spline(t0, nu=int(ri))[i]
        return out

    sol = root(resid, u_guess, method="hybr")
    scale = 1.0 + max(float(np.abs(spline(t0, nu=int(ri))[i])) for i, ri in enumerate(r))
    return sol.x if _solved(sol, scale, 1e-6) else u_guess


def _solved(sol, scale, tol):
    """Accept a root also when hybr stalls at the rounding floor of a difference quotient."""
    return bool(sol.success or np.abs(sol.fun).max() <= tol * scale)
