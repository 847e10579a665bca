"""RADAU5-class solver for linearly implicit DAEs ``M y' = f(t, y)``.

Three-stage Radau IIA collocation (order 5, stage order 3) with a constant,
possibly singular mass matrix, implemented the way Hairer's RADAU5 does it:

* simplified Newton iteration on the collocation system, decoupled by the
  transformation ``T`` of ``A^{-1}`` into one real and one complex linear
  system of size ``n`` (Hairer & Wanner II, §IV.8, eqs. 8.15-8.18);
* Jacobian reuse driven by the Newton contraction rate ``theta``;
* Hairer's embedded error estimate, filtered by ``(gamma/h M - J)^{-1}``
  (§IV.8, eqs. 8.19-8.20; for DAEs as in RADAU5, §VII.8);
* error scaling of index-2 / index-3 variables by ``h`` / ``h^2`` (RADAU5's
  NIND2 / NIND3, §VII.8);
* Gustafsson's predictive step-size controller (§IV.8, eq. 8.25).

Two entry points:

``solve_dae``
    adaptive integration over an interval, scipy-``solve_ivp``-like result.
``RadauFixedStep``
    fixed step for streaming: state kept between calls, so several
    ``advance`` calls give bit for bit the result of one call.

Only numpy, scipy and the standard library are used; time is float seconds.

References
----------
.. [1] E. Hairer, G. Wanner, "Solving Ordinary Differential Equations II:
       Stiff and Differential-Algebraic Problems", 2nd ed., Springer 1996,
       §IV.8 (implementation of implicit Runge-Kutta methods) and §VII.
.. [2] E. Hairer, Ch. Lubich, M. Roche, "The Numerical Solution of
       Differential-Algebraic Systems by Runge-Kutta Methods", Lecture
       Notes in Mathematics 1409, Springer 1989.
.. [3] RADAU5 Fortran code, E. Hairer and G. Wanner, version of 1996
       (algorithmic constants below follow its defaults).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import numpy as np
import scipy.linalg

__all__ = ["solve_dae", "DaeResult", "DaeSolution", "RadauFixedStep", "DaeStepError"]

from roadcalc_ros.core.kernels.radau5 import (  # noqa: F401  (re-exported)
    A, ALPHA, BETA, C, DEFAULT_MAX_STEPS, E, EPS, FAC_MAX_QUOT, FAC_MIN_QUOT, GAMMA, MU_COMPLEX,
    NEWTON_MAXITER, P, QUOT1, QUOT2, S6, SAFE, T, THET, TI, TI_COMPLEX, TI_REAL,
)


class DaeStepError(RuntimeError):
    """A fixed step could not be completed (Newton failure, non-finite values).

    Attributes
    ----------
    t : float
        Time at the start of the failed step, s.
    reason : str
        What went wrong.
    """

    def __init__(self, t, reason):
        self.t = float(t)
        self.reason = str(reason)
        super().__init__(f"step from t = {self.t:.9g} s failed: {self.reason}")


# ============================================================================
# input validation
# ============================================================================


def _as_state(y0, name="y0"):
    y = np.asarray(y0)
    if np.iscomplexobj(y):
        raise ValueError(f"{name} must be real, got a complex array")
    try:
        y = y.astype(float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 1-D array of floats") from None
    if y.ndim != 1 or y.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {y.shape}")
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        raise ValueError(f"{name} has non-finite entries at index {bad.tolist()}")
    return y


def _as_mass(mass, n):
    """Return the mass matrix as a dense (n, n) array and a diagonal flag."""
    if mass is None:
        raise ValueError("mass is required: an (n, n) array or an (n,) diagonal")
    if hasattr(mass, "toarray"):
        mass = mass.toarray()
    m = np.asarray(mass, dtype=float)
    if m.ndim == 1:
        if m.shape != (n,):
            raise ValueError(f"mass as a diagonal must have shape ({n},), got {m.shape}")
        diag = True
        m = np.diag(m)
    elif m.ndim == 2:
        if m.shape[0] != m.shape[1]:
            raise ValueError(f"mass must be square, got shape {m.shape}")
        if m.shape != (n, n):
            raise ValueError(f"mass must have shape ({n}, {n}) to match y0, got {m.shape}")
        diag = not np.any(m - np.diag(np.diag(m)))
    else:
        raise ValueError(f"mass must be an (n, n) array or an (n,) diagonal, got ndim {m.ndim}")
    bad = np.argwhere(~np.isfinite(m))
    if bad.size:
        raise ValueError(f"mass has non-finite entries at index {[tuple(b) for b in bad.tolist()]}")
    return m, diag


def _mass_mul(M, is_diag):
    """Return x -> M x (elementwise for a diagonal M)."""
    if is_diag:
        d = np.diag(M).copy()
        return lambda x: d * x
    return lambda x: M @ x


def _as_index(index, n):
    """Differential index per variable -> exponent (index - 1) array, shape (n,)."""
    if index is None:
        return np.zeros(n, dtype=int)
    idx = np.asarray(index)
    if idx.shape != (n,):
        raise ValueError(f"index must have shape ({n},), got {idx.shape}")
    if not np.issubdtype(idx.dtype, np.integer):
        if not np.all(np.isfinite(idx)) or np.any(idx != np.round(idx)):
            raise ValueError("index must hold integers 1, 2 or 3")
        idx = idx.astype(int)
    bad = np.flatnonzero((idx < 1) | (idx > 3))
    if bad.size:
        raise ValueError(
            f"index entries must be 1, 2 or 3; got {idx[bad].tolist()} at index {bad.tolist()}"
        )
    return idx - 1


def _check_fun_output(f, n, what="fun(t0, y0)"):
    f = np.asarray(f)
    if f.shape != (n,):
        raise ValueError(f"{what} must return shape ({n},), got {f.shape}")
    return f.astype(float, copy=False)


def _vectorized_call(fun, t, Y, n):
    """``fun(t, Y)`` for the columns of Y (n, k) at once (``vectorized=True``), shape checked."""
    F = np.asarray(fun(t, Y), dtype=float)
    if F.shape != Y.shape:
        raise ValueError(f"fun(t, y) with vectorized=True must return shape {Y.shape} for y of "
                         f"shape {Y.shape} (one column per point), got {F.shape}")
    return F


def _make_jac(fun, jac, n, vectorized=False):
    """Return jac_impl(t, y, f) -> (J, nfev_used)."""
    if jac is None and vectorized:

        def jac_impl(t, y, f):
            # the same forward differences (RADAU5's increments), the n points in one call:
            # column j of P is y with y_j + delta_j
            delta = np.sqrt(EPS * np.maximum(1e-5, np.abs(y)))
            P = np.repeat(y[:, None], n, axis=1)
            P[np.arange(n), np.arange(n)] = y + delta
            dy = np.diagonal(P) - y
            return (_vectorized_call(fun, t, P, n) - f[:, None]) / dy, n

        return jac_impl
    if jac is None:

        def jac_impl(t, y, f):
            # forward differences, increment as RADAU5: sqrt(uround * max(1e-5, |y_j|))
            J = np.empty((n, n))
            delta = np.sqrt(EPS * np.maximum(1e-5, np.abs(y)))
            yp = y.copy()
            for j in range(n):
                yp[j] = y[j] + delta[j]
                dy = yp[j] - y[j]
                J[:, j] = (np.asarray(fun(t, yp), dtype=float) - f) / dy
                yp[j] = y[j]
            return J, n

        return jac_impl
    if not callable(jac):
        raise ValueError("jac must be callable jac(t, y) -> (n, n) array, or None")

    def jac_impl(t, y, f):
        J = jac(t, y)
        if hasattr(J, "toarray"):
            J = J.toarray()
        J = np.asarray(J, dtype=float)
        if J.shape != (n, n):
            raise ValueError(f"jac(t, y) must return shape ({n}, {n}), got {J.shape}")
        return J, 0

    return jac_impl


#: relative perturbation of y that an algebraic residual may correspond to
CONSISTENCY_RTOL = 1e-6


def _check_consistency(y0, f0, J, M):
    """Raise ValueError when the algebraic equations are violated at (t0, y0).

    The algebraic equations are ``N^T f(t0, y0) = 0`` with ``N`` spanning the
    left null space of ``M`` (zero rows of ``M`` in the semi-explicit case).
    Row ``i`` passes when its residual is below what a relative perturbation
    of y of CONSISTENCY_RTOL would produce:
    ``|r_i| <= 1e-6 sum_j |G_ij| s_j`` with ``G = N^T J`` and
    ``s_j = max(|y0_j|, 1e-3 max|y0|)`` (``s = 1`` when ``y0 = 0``), plus
    ``100 eps (1 + |f_i|)`` for rounding.
    """
    n = M.shape[0]
    ymax = float(np.max(np.abs(y0)))
    yscale = np.maximum(np.abs(y0), 1e-3 * ymax) if ymax > 0 else np.ones(n)

    def tolerance(G, f):
        return CONSISTENCY_RTOL * (np.abs(G) @ yscale) + 100 * EPS * (1.0 + np.abs(f))

    zero_rows = np.flatnonzero(~np.any(M, axis=1))
    diff_rows = np.setdiff1d(np.arange(n), zero_rows)
    if zero_rows.size:
        res = f0[zero_rows]
        tol = tolerance(J[zero_rows], res)
        bad = np.abs(res) > tol
        if np.any(bad):
            rows = zero_rows[bad]
            raise ValueError(
                "y0 is not consistent: algebraic rows (zero rows of mass) "
                f"{rows.tolist()} have residual f(t0, y0) = "
                f"{[float(f'{v:.3g}') for v in res[bad]]} > tolerance "
                f"{[float(f'{v:.3g}') for v in tol[bad]]}"
            )
    # rank deficiency not explained by zero rows: combinations of rows
    if diff_rows.size:
        Md = M[diff_rows]
        u, sv, _ = np.linalg.svd(Md, full_matrices=True)
        rank = int(np.sum(sv > sv[0] * n * EPS)) if sv.size and sv[0] > 0 else 0
        if rank < diff_rows.size:
            N = u[:, rank:]  # left null vectors of the nonzero rows
            res = N.T @ f0[diff_rows]
            tol = tolerance(N.T @ J[diff_rows], res)
            if np.any(np.abs(res) > tol):
                raise ValueError(
                    "y0 is not consistent: combinations of rows "
                    f"{diff_rows.tolist()} in the left null space of mass have residual "
                    f"{[float(f'{v:.3g}') for v in res]} > tolerance "
                    f"{[float(f'{v:.3g}') for v in tol]}"
                )


# ============================================================================
# result and dense output
# ============================================================================


class DaeSolution:
    """Piecewise collocation polynomial over the accepted steps (RADAU5's CONTR5).

    Call with a scalar time (returns shape (n,)) or an array of times (returns
    (n, len(t))). Times outside the integrated interval are extrapolated from
    the first / last step.
    """

    def __init__(self, t_old, h, y_old, Q):
        self.t_old = np.asarray(t_old, dtype=float)  # (k,) step start times, s
        self.h = np.asarray(h, dtype=float)  # (k,) step sizes, s
        self.y_old = np.asarray(y_old, dtype=float)  # (k, n)
        self.Q = np.asarray(Q, dtype=float)  # (k, n, 3) coefficients of x, x^2, x^3
        self.t_min = float(min(self.t_old[0], self.t_old[-1] + self.h[-1])) if self.h.size else None
        self.t_max = float(max(self.t_old[0], self.t_old[-1] + self.h[-1])) if self.h.size else None

    def __call__(self, t):
        if self.h.size == 0:
            raise ValueError("no accepted step: dense output is empty")
        t = np.asarray(t, dtype=float)
        scalar = t.ndim == 0
        tt = np.atleast_1d(t)
        t_end = self.t_old + self.h
        if self.h[0] > 0:
            k = np.searchsorted(t_end, tt, side="left")
        else:
            k = np.searchsorted(-t_end, -tt, side="left")
        k = np.clip(k, 0, self.h.size - 1)
        x = (tt - self.t_old[k]) / self.h[k]  # (m,)
        p = np.stack([x, x * x, x * x * x], axis=1)  # (m, 3)
        y = self.y_old[k] + np.einsum("mnj,mj->mn", self.Q[k], p)
        return y[0] if scalar else y.T


@dataclasses.dataclass
class DaeResult:
    """Result of :func:`solve_dae`.

    Attributes
    ----------
    t : ndarray, shape (m,)
        Output times, s (accepted step points, or ``t_eval``).
    y : ndarray, shape (n, m)
        Solution at ``t``.
    success : bool
        True when the end of ``t_span`` was reached.
    status : int
        0 success, -1 failure.
    message : str
        Human-readable reason of termination (with time on failure).
    nfev, njev, nlu : int
        Evaluations of ``fun`` (including finite-difference Jacobians, which
        RADAU5's NFCN leaves out: NFCN = nfev - n * njev then), of the
        Jacobian (NJAC), and decompositions (one real + one complex LU counts
        as one, like RADAU5's NDEC).
    nsol : int
        Simplified Newton iterations, i.e. solutions of the real and the
        complex linear system (RADAU5's NSOL).
    nsteps, naccept, nreject : int
        Attempted steps, accepted steps, rejected steps (error test or Newton).
    sol : DaeSolution or None
        Dense output from the collocation polynomials; None if no step accepted.
    t_fail : float or None
        Time where the integration stopped on failure.
    """

    t: np.ndarray
    y: np.ndarray
    success: bool
    status: int
    message: str
    nfev: int = 0
    njev: int = 0
    nlu: int = 0
    nsol: int = 0
    nsteps: int = 0
    naccept: int = 0
    nreject: int = 0
    sol: Optional[DaeSolution] = None
    t_fail: Optional[float] = None


# ============================================================================
# kernels
# ============================================================================


def _rms(x):
    return float(np.sqrt(np.mean(x * x)))


def _factor(M, J, h):
    """LU of (gamma/h M - J) and ((alpha + i beta)/h M - J) ([1], eq. IV.8.17).

    Returns (lu_real, lu_complex, ok); ok False on an exactly singular pivot.
    """
    lu_r = scipy.linalg.lu_factor(GAMMA / h * M - J, check_finite=False)
    lu_c = scipy.linalg.lu_factor(MU_COMPLEX / h * M - J, check_finite=False)
    ok = bool(np.all(np.diag(lu_r[0]) != 0) and np.all(np.diag(lu_c[0]) != 0))
    ok = ok and np.all(np.isfinite(lu_r[0])) and np.all(np.isfinite(lu_c[0]))
    return lu_r, lu_c, ok


def _newton(fun, t, y, h, Z0, mmul, scale, fnewt, lu_r, lu_c, faccon, thet=THET):
    """Simplified Newton iteration on the transformed collocation system.

    Solves ``M Z = h (A ⊗ I) F(Z)`` in the form
    ``Lambda/h (I ⊗ M) W = (T^{-1} ⊗ I) F(T W)`` ([1], eq. IV.8.15-8.18).

    Returns
    -------
    status : str
        'ok', 'slow' (predicted not to converge: h *= hfac), 'diverged'
        (theta >= 0.99 or too many iterations), 'nonfinite'.
    Z : ndarray (3, n); n_iter : int; theta : float; faccon : float;
    nfev : int; hfac : float; nsol : int (linear solves, RADAU5's NSOL)
    """
    n = y.size
    ch = h * C
    W = TI @ Z0
    Z = Z0
    F = np.empty((3, n))
    faccon = max(faccon, EPS) ** 0.8
    theta = abs(thet)  # RADAU5: THETA=ABS(THET), kept when Newton converges at once
    dyno_old = None
    thq_old = None
    nfev = 0
    for newt in range(1, NEWTON_MAXITER + 1):
        for i in range(3):
            F[i] = fun(t + ch[i], y + Z[i])
        nfev += 3
        if not np.all(np.isfinite(F)):
            return "nonfinite", Z, newt, theta, faccon, nfev, 0.5, newt - 1
        # right-hand sides of the real and complex systems; the complex one in real
        # arithmetic as RADAU5 does (so the compiled loop, kernels/dae.py, repeats it exactly)
        MW0, MW1, MW2 = mmul(W[0]), mmul(W[1]), mmul(W[2])
        ah, bh = ALPHA / h, BETA / h
        rhs_r = TI_REAL @ F - GAMMA / h * MW0
        rhs_c = np.empty(n, dtype=complex)
        rhs_c.real = TI[1] @ F - (ah * MW1 - bh * MW2)
        rhs_c.imag = TI[2] @ F - (ah * MW2 + bh * MW1)
        dW0 = scipy.linalg.lu_solve(lu_r, rhs_r, check_finite=False)
        dWc = scipy.linalg.lu_solve(lu_c, rhs_c, check_finite=False)
        dW = np.stack([dW0, dWc.real, dWc.imag])
        with np.errstate(over="ignore", invalid="ignore"):
            dyno = float(np.sqrt(np.mean((dW / scale) ** 2)))  # RMS norm of the increment
        if not np.isfinite(dyno):
            return "nonfinite", Z, newt, theta, faccon, nfev, 0.5, newt
        if dyno_old is not None and newt < NEWTON_MAXITER:
            # contraction rate theta (RADAU5: no test on the last iteration)
            thq = dyno / dyno_old
            theta = thq if newt == 2 else np.sqrt(thq * thq_old)
            thq_old = thq
            if theta < 0.99:
                faccon = theta / (1.0 - theta)
                # predicted error after the remaining iterations
                dyth = faccon * dyno * theta ** (NEWTON_MAXITER - 1 - newt) / fnewt
                if dyth >= 1.0:
                    qnewt = max(1e-4, min(20.0, dyth))
                    hfac = 0.8 * qnewt ** (-1.0 / (4.0 + NEWTON_MAXITER - 1 - newt))
                    return "slow", Z, newt, theta, faccon, nfev, hfac, newt
            else:
                return "diverged", Z, newt, theta, faccon, nfev, 0.5, newt
        dyno_old = max(dyno, EPS)
        W = W + dW
        Z = T @ W
        if faccon * dyno <= fnewt:
            return "ok", Z, newt, theta, faccon, nfev, 1.0, newt
    return "diverged", Z, NEWTON_MAXITER, theta, faccon, nfev, 0.5, NEWTON_MAXITER


def _error_estimate(fun, t, y, f0, Z, h, mmul, lu_r, scale, refine):
    """Hairer's embedded error estimate for DAEs (RADAU5's ESTRAD).

    err = (gamma/h M - J)^{-1} (f(t, y) + M (E . Z) / h); when ``refine`` and
    the norm exceeds 1, one more filtering with f(t, y + err) ([1], IV.8.21).
    Returns (err_norm, nfev).
    """
    MZE = mmul(E @ Z) / h
    err = scipy.linalg.lu_solve(lu_r, f0 + MZE, check_finite=False)
    err_norm = max(_rms(err / scale), 1e-10)
    nfev = 0
    if err_norm >= 1.0 and refine:
        f1 = np.asarray(fun(t, y + err), dtype=float)
        nfev = 1
        err = scipy.linalg.lu_solve(lu_r, f1 + MZE, check_finite=False)
        err_norm = max(_rms(err / scale), 1e-10)
    if not np.isfinite(err_norm):
        err_norm = np.inf
    return err_norm, nfev


# ============================================================================
# adaptive driver
# ============================================================================


def solve_dae(
    fun: Callable,
    t_span,
    y0,
    *,
    mass,
    index=None,
    rtol=1e-6,
    atol=1e-8,
    t_eval=None,
    jac=None,
    first_step=None,
    max_step=np.inf,
    max_steps=DEFAULT_MAX_STEPS,
    thet=THET,
    loop="auto",
    vectorized=False,
) -> DaeResult:
    """Integrate ``M y' = f(t, y)`` with the 3-stage Radau IIA method (RADAU5).

    Parameters
    ----------
    fun : callable
        ``fun(t, y) -> (n,)``, right-hand side f.
    t_span : (float, float)
        ``(t0, t_end)``, s; ``t_end < t0`` integrates backwards.
    y0 : array_like, shape (n,)
        Initial state; must satisfy the algebraic equations.
    mass : array_like, shape (n, n) or (n,)
        Constant mass matrix M (or its diagonal); may be singular.
    index : array_like of int, shape (n,), optional
        Differential index (1, 2, 3) of each variable; the error of index-2
        variables is multiplied by h, of index-3 variables by h^2 (RADAU5's
        NIND1/2/3). Default: all 1.
    rtol : float
        Relative tolerance. As in RADAU5, the tolerances are transformed
        internally to ``rtol' = 0.1 rtol^(2/3)``, ``atol' = rtol' atol/rtol``
        so that the achieved global error is roughly ``rtol`` although the
        embedded estimate is of lower order.
    atol : float or array_like, shape (n,)
        Absolute tolerance.
    t_eval : array_like, shape (m,), optional
        Output times within ``t_span`` (dense output). Default: step points.
    jac : callable, optional
        ``jac(t, y) -> (n, n)``, df/dy. Default: forward differences.
    first_step : float, optional
        Initial step size, s. Default: 1e-6 (RADAU5), capped by ``max_step``.
    max_step : float
        Largest step size, s.
    max_steps : int
        Largest number of attempted steps (RADAU5's NMAX).
    thet : float
        RADAU5's WORK(3): after an accepted step the Jacobian is kept when
        the Newton contraction rate theta was <= thet (then the step size
        and LU are kept too when 1 <= h_new/h <= 1.2, QUOT1/QUOT2), else it
        is evaluated anew. Default 0.001 as RADAU5; RADAU5's documentation
        advises 0.1 when Jacobians are costly (a finite-difference Jacobian
        costs n calls of ``fun``); negative: a new Jacobian after every
        accepted step. Must be < 1.
    loop : {'auto', 'python', 'compiled'}
        Which implementation of the integration loop runs (the same steps,
        and for n >= 2 the same numbers bit for bit: test_dae.py,
        test_dae_testset.py): 'python' the numpy reference; 'compiled' the
        numba loop (core/kernels/dae.py) asking Python for each value of a
        plain-Python ``fun``/``jac`` (cached on disk by setup.sh; a process
        loads it in ~0.4 s: worth it from a few hundred steps on); 'auto'
        the compiled loop when ``fun`` (and ``jac``) are numba ``@njit``
        functions (all compiled, once per process and rhs), else the Python
        loop. The compiled loop runs only with the compiled kernels on
        (ROADCALC_KERNELS, core/kernels); otherwise the Python loop runs.

    vectorized : bool
        ``fun(t, Y)`` also takes Y of shape (n, k) and returns (n, k), column by column as
        ``fun(t, Y[:, j])`` would (scipy.integrate.solve_ivp's ``vectorized``): the
        finite-difference Jacobian (without ``jac``) then evaluates its n points in one call
        instead of n. Same steps and numbers when the columns are computed as single calls
        would be; ``nfev`` still counts points. Worth it for a Python ``fun``: about half of
        RADAU5's evaluations are Jacobian columns at its default ``thet``.

    Returns
    -------
    DaeResult
        ``success`` False with ``message`` and ``t_fail`` on failure (Newton
        divergence after step reductions, step too small, non-finite values,
        too many steps). Only misuse raises.

    Raises
    ------
    ValueError
        Bad shapes, non-finite input, bad tolerances, inconsistent ``y0``.
    """
    if not callable(fun):
        raise ValueError("fun must be callable fun(t, y) -> (n,)")
    try:
        t0, t_end = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ValueError("t_span must be a pair of floats (t0, t_end)") from None
    if not (np.isfinite(t0) and np.isfinite(t_end)):
        raise ValueError(f"t_span must be finite, got ({t0}, {t_end})")
    if t0 == t_end:
        raise ValueError("t_span must have t0 != t_end")
    direction = 1.0 if t_end > t0 else -1.0
    y0 = _as_state(y0)
    n = y0.size
    M, is_diag = _as_mass(mass, n)
    mmul = _mass_mul(M, is_diag)
    idx_exp = _as_index(index, n)
    rtol = float(rtol)
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"rtol must be positive and finite, got {rtol}")
    if rtol < 100 * EPS:
        raise ValueError(f"rtol must be >= {100 * EPS:.3g}, got {rtol}")
    atol = np.asarray(atol, dtype=float)
    if atol.ndim > 1 or (atol.ndim == 1 and atol.shape != (n,)):
        raise ValueError(f"atol must be a scalar or shape ({n},), got {atol.shape}")
    bad = np.flatnonzero(~(np.isfinite(np.atleast_1d(atol)) & (np.atleast_1d(atol) >= 0)))
    if bad.size:
        raise ValueError(f"atol must be finite and >= 0; bad at index {bad.tolist()}")
    span = abs(t_end - t0)
    max_step = float(max_step)
    if not max_step > 0:
        raise ValueError(f"max_step must be positive, got {max_step}")
    if first_step is not None:
        first_step = float(first_step)
        if not (np.isfinite(first_step) and 0 < first_step):
            raise ValueError(f"first_step must be positive and finite, got {first_step}")
    if int(max_steps) < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    try:
        thet = float(thet)
    except (TypeError, ValueError):
        raise ValueError(f"thet must be a float < 1, got {thet!r}") from None
    if not (np.isfinite(thet) and thet < 1.0):
        raise ValueError(f"thet must be finite and < 1 (RADAU5's WORK(3)), got {thet}")
    if loop not in ("auto", "python", "compiled"):
        raise ValueError(f"loop must be 'auto', 'python' or 'compiled', got {loop!r}")
    if t_eval is not None:
        t_eval = np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1:
            raise ValueError(f"t_eval must be 1-D, got shape {t_eval.shape}")
        lo, hi = min(t0, t_end), max(t0, t_end)
        out = np.flatnonzero(~((t_eval >= lo) & (t_eval <= hi)))
        if out.size:
            raise ValueError(f"t_eval outside t_span at index {out.tolist()}")
        d = np.diff(t_eval) * direction
        if np.any(d < 0):
            raise ValueError(f"t_eval must be sorted in the direction of integration; "
                             f"violated at index {(np.flatnonzero(d < 0) + 1).tolist()}")

    # RADAU5 tolerance transformation (see docstring)
    rtol_i = 0.1 * rtol ** (2.0 / 3.0)
    atol_i = rtol_i * (atol / rtol)
    fnewt = max(10.0 * EPS / rtol_i, min(0.03, rtol_i**0.5))  # Newton stopping tolerance

    f0 = _check_fun_output(fun(t0, y0), n)
    nfev = 1
    if not np.all(np.isfinite(f0)):
        bad = np.flatnonzero(~np.isfinite(f0))
        raise ValueError(f"fun(t0, y0) is not finite at index {bad.tolist()}")
    jac_impl = _make_jac(fun, jac, n, bool(vectorized))

    h_abs = first_step if first_step is not None else 1e-6
    h_abs = min(h_abs, max_step, span)

    t, y = t0, y0.copy()
    J, nf = jac_impl(t, y, f0)
    nfev += nf
    njev, nlu = 1, 0
    _check_consistency(y0, f0, J, M)
    km = None if loop == "python" else _compiled_loop(fun, jac)
    kargs = None
    if km is not None or (loop == "compiled" and _kernels_on()):
        kargs = (np.ascontiguousarray(f0, dtype=float), np.ascontiguousarray(J, dtype=float),
                 np.ascontiguousarray(M), is_diag, np.asarray(idx_exp, dtype=np.int64), rtol_i,
                 np.ascontiguousarray(np.broadcast_to(atol_i, (n,)), dtype=float), fnewt, h_abs,
                 max_step, int(max_steps), C, T, TI, P, E, np.array([GAMMA, ALPHA, BETA]),
                 np.array([NEWTON_MAXITER, SAFE, FAC_MIN_QUOT, FAC_MAX_QUOT, thet, QUOT1, QUOT2,
                           2.0]))
    if kargs is not None:            # issue 12: the loop below as a numba kernel
        if km is not None:           # numba rhs: all compiled
            km.notice(fun, jac)
            st, t_fail, h_abs, t, y, rec_t, rec_h, rec_y, rec_Q, counts = km.radau(
                fun, km.no_jac if jac is None else jac, jac is not None, t0, t_end, y0, *kargs)
            rec_t, rec_h, rec_y, rec_Q = list(rec_t), list(rec_h), list(rec_y), list(rec_Q)
        else:                        # Python rhs called from the compiled loop
            from roadcalc_ros.core import kernels
            km = kernels.get("dae")
            st, t_fail, h_abs, t, y, rec_t, rec_h, rec_y, rec_Q, counts = _drive(
                km, fun, jac_impl, jac is not None, t0, t_end, y0, n, kargs,
                vectorized=bool(vectorized))
        nfev, njev, nlu, nsteps, naccept, nreject, nsol = (int(c) for c in counts)
        nfev += nf
        status = 0 if st == km.OK else -1
        t_fail = None if st == km.OK else float(t_fail)
        message = {km.OK: "the end of t_span was reached",
                   km.TOO_SMALL: f"step size too small (h = {h_abs:.3g} s) at t = {t:.9g} s",
                   km.MAX_STEPS: f"more than max_steps = {max_steps} steps at t = {t:.9g} s",
                   km.SINGULAR: f"iteration matrix repeatedly singular at t = {t:.9g} s",
                   km.NONFINITE: f"non-finite solution or right-hand side at t = {t:.9g} s"}[st]
        return _result(t0, t_end, y0, n, direction, t_eval, status, message, t_fail, t, y,
                       rec_t, rec_h, rec_y, rec_Q, nfev, njev, nlu, nsteps, naccept, nreject,
                       nsol)
    caljac = True
    first = True
    reject = False
    faccon = 1.0
    theta = 1.0
    h_acc = err_acc = None
    lu_r = lu_c = None
    lu_h = None  # step size of the current factorisation
    need_lu = True
    nsteps = naccept = nreject = nsol = 0
    n_singular = 0
    prev = None  # (t_old, h, y_old, Q) of the last accepted step, for extrapolation
    rec_t, rec_h, rec_y, rec_Q = [], [], [], []
    status, message, t_fail = None, "", None

    while status is None:
        # last step: hit t_end exactly (stretched by up to 10 % to avoid a sliver)
        remaining = abs(t_end - t)
        if h_abs >= remaining or 1.1 * h_abs >= remaining:
            h_abs = remaining
            last = True
        else:
            last = False
        h = direction * h_abs
        # RADAU5: 0.1 |h| <= |t| uround; floor 1e-6 |t_end - t0| for t near 0
        if h_abs < 10.0 * EPS * max(abs(t), 1e-6 * span):
            status, t_fail = -1, t
            message = f"step size too small (h = {h_abs:.3g} s) at t = {t:.9g} s"
            break
        if nsteps >= max_steps:
            status, t_fail = -1, t
            message = f"more than max_steps = {max_steps} steps at t = {t:.9g} s"
            break
        if need_lu or h != lu_h:
            lu_r, lu_c, ok = _factor(M, J, h)
            lu_h = h
            nlu += 1
            if not ok:
                n_singular += 1
                if n_singular >= 5:
                    status, t_fail = -1, t
                    message = f"iteration matrix repeatedly singular at t = {t:.9g} s"
                    break
                h_abs *= 0.5
                reject = True
                continue
            need_lu = False
        nsteps += 1
        # error / Newton scale; index-2 variables / h, index-3 / h^2 (RADAU5)
        scale = (atol_i + rtol_i * np.abs(y)) / h_abs**idx_exp
        if prev is None:
            Z0 = np.zeros((3, n))
        else:
            # start values from the previous collocation polynomial ([1], IV.8.5)
            t_o, h_o, y_o, Q_o = prev
            x = (t + h * C - t_o) / h_o
            Z0 = (y_o[:, None] + Q_o @ np.stack([x, x * x, x**3])).T - y
        st, Z, n_iter, theta, faccon, nf, hfac, ns = _newton(
            fun, t, y, h, Z0, mmul, scale, fnewt, lu_r, lu_c, faccon, thet
        )
        nfev += nf
        nsol += ns
        if st != "ok":
            # Newton failed (RADAU5's label 78, or slow convergence): smaller h, a new
            # Jacobian unless the present one is fresh (IF (CALJAC) GOTO 20; GOTO 10)
            nreject += 1
            h_abs *= hfac
            reject = True
            need_lu = True
            if not caljac:
                J, nf = jac_impl(t, y, f0)
                nfev += nf
                njev += 1
                caljac = True
            continue
        n_singular = 0
        err, nf = _error_estimate(fun, t, y, f0, Z, h, mmul, lu_r, scale, first or reject)
        nfev += nf
        # step-size proposal, safety decreasing with the Newton effort (RADAU5)
        fac = min(SAFE, SAFE * (2 * NEWTON_MAXITER + 1) / (n_iter + 2 * NEWTON_MAXITER))
        quot = max(FAC_MIN_QUOT, min(FAC_MAX_QUOT, err**0.25 / fac))
        h_new = h_abs / quot
        if err < 1.0:
            # accepted step
            first = False
            naccept += 1
            if h_acc is not None:
                # Gustafsson predictive controller ([1], eq. IV.8.25)
                facgus = (h_acc / h_abs) * (err**2 / err_acc) ** 0.25 / SAFE
                facgus = max(FAC_MIN_QUOT, min(FAC_MAX_QUOT, facgus))
                quot = max(quot, facgus)
                h_new = h_abs / quot
            h_acc = h_abs
            err_acc = max(1e-2, err)
            Q = Z.T @ P
            rec_t.append(t)
            rec_h.append(h)
            rec_y.append(y)
            rec_Q.append(Q)
            prev = (t, h, y, Q)
            y = y + Z[2]
            t = t_end if last else t + h
            f0 = np.asarray(fun(t, y), dtype=float)
            nfev += 1
            if not np.all(np.isfinite(y)) or not np.all(np.isfinite(f0)):
                status, t_fail = -1, t
                message = f"non-finite solution or right-hand side at t = {t:.9g} s"
                break
            if last:
                status = 0
                message = "the end of t_span was reached"
                break
            h_new = min(h_new, max_step)
            if reject:
                h_new = min(h_new, h_abs)
            reject = False
            caljac = False
            # RADAU5 after an accepted step: IF (THETA.LE.THET.AND.QT.GE.QUOT1.AND.QT.LE.QUOT2)
            # GOTO 30 (same h, same LU); IF (THETA.LE.THET) GOTO 20 (new LU); GOTO 10 (new J)
            if theta <= thet:
                qt = h_new / h_abs
                if QUOT1 <= qt <= QUOT2:
                    continue  # keep h and the factorisation
                h_abs = h_new
                need_lu = True
            else:
                J, nf = jac_impl(t, y, f0)
                nfev += nf
                njev += 1
                caljac = True
                h_abs = h_new
                need_lu = True
        else:
            # rejected step: IF (CALJAC) GOTO 20; GOTO 10
            reject = True
            nreject += 1
            h_abs = 0.1 * h_abs if first else h_new
            need_lu = True
            if not caljac:
                J, nf = jac_impl(t, y, f0)
                nfev += nf
                njev += 1
                caljac = True

    return _result(t0, t_end, y0, n, direction, t_eval, status, message, t_fail, t, y, rec_t,
                   rec_h, rec_y, rec_Q, nfev, njev, nlu, nsteps, naccept, nreject, nsol)


def _compiled_loop(fun, jac):
    """The kernel module of solve_dae's loop when ``fun`` (and ``jac``, if given) are numba
    ``@njit`` functions and the compiled kernels are on; else None (the Python loop)."""
    def jitted(f):
        return type(f).__module__.startswith("numba") and hasattr(f, "py_func")
    if not jitted(fun) or (jac is not None and not jitted(jac)):
        return None
    from roadcalc_ros.core import kernels
    return kernels.ready("dae")


def _kernels_on():
    from roadcalc_ros.core import kernels
    return kernels.enabled()


def _drive(km, fun, jac_impl, use_jac, t0, t_end, y0, n, kargs, vectorized=False):
    """Run the compiled loop (``kernels/dae.py``'s generator ``steps``) with a Python ``fun``:
    it stops at every right-hand side it needs, Python evaluates it into the exchange arrays
    and resumes it.  ``fun`` gets a row of the exchange array as ``y`` (valid during the call,
    like RADAU5's work arrays: a rhs that keeps y must copy it).  Same returns as
    ``km.radau``."""
    bufs = km.buffers(n)
    io_t, io_Y, io_F, io_J, io_yold, io_Q, io_P, io_FP, out, counts = bufs
    Y0, Y1, Y2 = io_Y
    F0, F1, F2 = io_F
    fd_rows = list(zip(io_P, io_FP))
    EVAL3, EVAL1, ACCEPT, JACFD = km.EVAL3, km.EVAL1, km.ACCEPT, km.JACFD
    rec_t, rec_h, rec_y, rec_Q = [], [], [], []
    for code in km.steps(use_jac, t0, t_end, y0, *kargs, *bufs):
        if code == EVAL3:
            t1, t2, t3 = io_t.tolist()
            F0[:] = fun(t1, Y0)
            F1[:] = fun(t2, Y1)
            F2[:] = fun(t3, Y2)
        elif code == JACFD:                     # the n points of a difference Jacobian
            tj = io_t.item(0)
            if vectorized:                      # point j is row j of io_P: columns of io_P.T
                io_FP[:] = _vectorized_call(fun, tj, io_P.T, n).T
            else:
                for p, fp in fd_rows:
                    fp[:] = fun(tj, p)
        elif code == EVAL1:
            F0[:] = fun(io_t.item(0), Y0)
        elif code == ACCEPT:
            rec_t.append(out.item(4))
            rec_h.append(out.item(5))
            rec_y.append(io_yold.copy())
            rec_Q.append(io_Q.copy())
            F0[:] = fun(io_t.item(0), Y0)
        else:                                   # JAC
            io_J[:] = jac_impl(io_t.item(0), Y0.copy(), None)[0]
    return (int(out[0]), out.item(1), out.item(2), out.item(3), io_yold.copy(), rec_t, rec_h,
            rec_y, rec_Q, counts)


def _result(t0, t_end, y0, n, direction, t_eval, status, message, t_fail, t, y, rec_t, rec_h,
            rec_y, rec_Q, nfev, njev, nlu, nsteps, naccept, nreject, nsol):
    """DaeResult from the accepted steps (both loops)."""
    sol = DaeSolution(rec_t, rec_h, np.array(rec_y).reshape(-1, n),
                      np.array(rec_Q).reshape(-1, n, 3)) if rec_h else None
    if t_eval is None:
        # step points: rec_y[k] is the state at the start of step k
        t_out = np.array(rec_t + [t])
        y_out = np.column_stack(rec_y + [y])
    else:
        reached = t if status == 0 else (t_fail if t_fail is not None else t0)
        mask = (t_eval - reached) * direction <= 0 if status != 0 else np.ones(t_eval.size, bool)
        t_out = t_eval[mask]
        if sol is not None and t_out.size:
            y_out = sol(t_out)
            # exact values at t0 and t_end
            y_out[:, t_out == t0] = y0[:, None]
            if status == 0:
                y_out[:, t_out == t_end] = y[:, None]
        else:
            y_out = np.repeat(y0[:, None], t_out.size, axis=1)
    return DaeResult(
        t=t_out, y=y_out, success=status == 0, status=status, message=message,
        nfev=nfev, njev=njev, nlu=nlu, nsol=nsol, nsteps=nsteps, naccept=naccept, nreject=nreject,
        sol=sol, t_fail=t_fail,
    )


# ============================================================================
# fixed-step stepper
# ============================================================================


class RadauFixedStep:
    """Radau IIA (s = 3) with a fixed step for streaming use.

    Keeps the state, the Jacobian and its factorisation between calls, so
    that ``advance(n1); advance(n2)`` gives bit for bit ``advance(n1 + n2)``.
    The Jacobian is evaluated once at the start and re-evaluated only when
    the simplified Newton iteration fails; a linear problem (constant
    Jacobian) is therefore factorised exactly once.

    Parameters
    ----------
    fun : callable
        ``fun(t, y) -> (n,)``.
    mass : array_like, shape (n, n) or (n,)
        Constant mass matrix (or its diagonal), may be singular.
    t0 : float
        Initial time, s.
    y0 : array_like, shape (n,)
        Consistent initial state.
    h : float
        Step size, s (> 0). Grid points are ``t0 + k h`` (no accumulation).
    jac : callable, optional
        ``jac(t, y) -> (n, n)``; default forward differences.
    index : array_like of int, shape (n,), optional
        Differential index per variable; Newton increments of index-k
        variables are measured relative to ``(1 + |y|) / h^(k-1)``.
    newton_tol : float
        Newton stops when ``max |dZ| / scale <= newton_tol``.
    max_newton : int
        Newton iterations per attempt (two attempts: the second with a fresh
        Jacobian).

    Attributes
    ----------
    t : float
        Current time, s.
    y : ndarray, shape (n,)
        Current state.
    nfev, njev, nlu, nsteps : int
        Counters (nlu counts real + complex factorisation pairs).
    """

    def __init__(self, fun, mass, t0, y0, h, *, jac=None, index=None, newton_tol=1e-10,
                 max_newton=20):
        if not callable(fun):
            raise ValueError("fun must be callable fun(t, y) -> (n,)")
        self._y = _as_state(y0)
        n = self._y.size
        self._M, is_diag = _as_mass(mass, n)
        self._mmul = _mass_mul(self._M, is_diag)
        self._idx_exp = _as_index(index, n)
        t0 = float(t0)
        h = float(h)
        if not np.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0}")
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"h must be positive and finite, got {h}")
        newton_tol = float(newton_tol)
        if not (np.isfinite(newton_tol) and newton_tol > 0):
            raise ValueError(f"newton_tol must be positive, got {newton_tol}")
        if int(max_newton) < 1:
            raise ValueError(f"max_newton must be >= 1, got {max_newton}")
        self._fun = fun
        self._jac_impl = _make_jac(fun, jac, n)
        self._t0 = t0
        self._h = h
        self._k = 0
        self._newton_tol = newton_tol
        self._max_newton = int(max_newton)
        f0 = _check_fun_output(fun(t0, self._y), n)
        self.nfev = 1
        if not np.all(np.isfinite(f0)):
            bad = np.flatnonzero(~np.isfinite(f0))
            raise ValueError(f"fun(t0, y0) is not finite at index {bad.tolist()}")
        self._f0 = f0
        self.njev = 0
        self.nlu = 0
        self.nsteps = 0
        self._inv_r = self._inv_c = None
        self._Q_prev = None  # collocation coefficients of the last step (n, 3)
        self._y_prev = None
        self._jac_fresh = False
        # step-size powers per variable for the Newton scale
        self._hpow = h ** self._idx_exp
        J, nf = self._jac_impl(t0, self._y, f0)
        self.nfev += nf
        self.njev += 1
        _check_consistency(self._y, f0, J, self._M)
        try:
            self._factorise(J)
        except DaeStepError as exc:
            raise ValueError(f"at t0 = {t0}: {exc.reason}; check mass, jac and the index "
                             "of the DAE (at most 3)") from None

    @property
    def t(self):
        """Current time, s."""
        return self._t0 + self._k * self._h

    @property
    def y(self):
        """Current state, shape (n,) (a copy)."""
        return self._y.copy()

    @property
    def h(self):
        """Step size, s."""
        return self._h

    def _update_jacobian(self):
        t = self.t
        f = np.asarray(self._fun(t, self._y), dtype=float)
        self.nfev += 1
        J, nf = self._jac_impl(t, self._y, f)
        self.nfev += nf
        self.njev += 1
        self._factorise(J)

    def _factorise(self, J):
        t = self.t
        h, M = self._h, self._M
        # explicit inverses of the two iteration matrices ([1], eq. IV.8.17):
        # for the small systems used here a matmul is cheaper than lu_solve and
        # the simplified Newton iteration tolerates the rounding of inv().
        Er = GAMMA / h * M - J
        Ec = MU_COMPLEX / h * M - J
        if not (np.all(np.isfinite(Er)) and np.all(np.isfinite(Ec))):
            raise DaeStepError(t, "non-finite Jacobian")
        try:
            self._inv_r = np.linalg.inv(Er)
            self._inv_c = np.linalg.inv(Ec)
        except np.linalg.LinAlgError:
            raise DaeStepError(t, "singular iteration matrix (gamma/h M - J)") from None
        self.nlu += 1
        self._jac_fresh = True

    def _attempt(self, Z0):
        fun, M, h = self._fun, self._M, self._h
        t, y = self.t, self._y
        n = y.size
        ch = h * C
        W = TI @ Z0
        Z = Z0
        F = np.empty((3, n))
        scale = (1.0 + np.abs(y)) / self._hpow
        d_old = None
        for _ in range(self._max_newton):
            for i in range(3):
                F[i] = fun(t + ch[i], y + Z[i])
            self.nfev += 3
            if not np.all(np.isfinite(F)):
                return None, "non-finite right-hand side in the Newton iteration"
            rhs_r = TI_REAL @ F - (GAMMA / h) * self._mmul(W[0])
            rhs_c = TI_COMPLEX @ F - (MU_COMPLEX / h) * self._mmul(W[1] + 1j * W[2])
            dW0 = self._inv_r @ rhs_r
            dWc = self._inv_c @ rhs_c
            dW = np.stack([dW0, dWc.real, dWc.imag])
            W = W + dW
            Z = T @ W
            d = float(np.max(np.abs(T @ dW) / scale))
            if not np.isfinite(d):
                return None, "non-finite Newton increment"
            if d <= self._newton_tol:
                return Z, None
            if d_old is not None and d >= d_old and d_old < 1e3 * self._newton_tol:
                # stagnation at rounding level just above the tolerance
                return Z, None
            if d_old is not None and d > 2.0 * d_old and d > 1.0:
                return None, f"Newton iteration diverges (increment {d:.3g})"
            d_old = d
        return None, f"Newton did not converge in {self._max_newton} iterations (increment {d:.3g})"

    def step(self):
        """Advance one step of size h.

        Raises
        ------
        DaeStepError
            When Newton fails also with a fresh Jacobian; the state is unchanged.
        """
        y = self._y
        n = y.size
        if self._Q_prev is None:
            Z0 = np.zeros((3, n))
        else:
            # extrapolate the last collocation polynomial to x = 1 + c_i
            x = 1.0 + C
            Z0 = (self._y_prev[:, None] + self._Q_prev @ np.stack([x, x * x, x**3])).T - y
        Z, why = self._attempt(Z0)
        if Z is None and not self._jac_fresh:
            self._update_jacobian()
            Z, why = self._attempt(np.zeros((3, n)))
        if Z is None:
            raise DaeStepError(self.t, why)
        y_new = y + Z[2]
        if not np.all(np.isfinite(y_new)):
            raise DaeStepError(self.t, "non-finite state")
        self._Q_prev = Z.T @ P
        self._y_prev = y
        self._y = y_new
        self._k += 1
        self.nsteps += 1
        self._jac_fresh = False

    def advance(self, n):
        """Advance ``n`` steps.

        Parameters
        ----------
        n : int
            Number of steps (>= 0).

        Returns
        -------
        t : ndarray, shape (n,)
            The new grid points, s.
        y : ndarray, shape (n_y, n)
            States at those points.
        """
        if isinstance(n, bool) or int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        n = int(n)
        ts = np.empty(n)
        ys = np.empty((self._y.size, n))
        for k in range(n):
            self.step()
            ts[k] = self.t
            ys[:, k] = self._y
        return ts, ys
