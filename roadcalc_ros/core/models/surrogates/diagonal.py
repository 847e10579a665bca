"""Six-dimensional linear tire surrogate (system B) and its inversion.

Implements M. Burger, "Calculating road input data for vehicle simulation",
Multibody Syst. Dyn. 2013, eqs. 45-47, per wheel and diagonal per DoF
(DoF order ``[x, y, z, rx, ry, rz]``):

* eq. 45: ``M qB'' = K_B (qR - qB) + D_B (vR - vB) - K_U (qB - u)``
* eq. 46: ``V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR``  (load on the spindle)
* eq. 47: ``0 = V - v_REF``

The inverse control problem (eqs. 45 + 47, unknown ``u``) is a linear,
constant-coefficient DAE of index 2 in Hessenberg form (the constraint
depends on ``(qB, vB)``, its first derivative on ``u`` through
``D_B K_U / M``). It is solved with the 3-stage Radau IIA method (order 5
for ``qB, vB``, order 3 for the index-2 variable ``u``; Hairer & Wanner,
Solving ODEs II, SS VII.4) with a fixed step ``h / S`` (``S = substeps``,
default 16) on the uniform sample grid. The six DoF decouple and the
coefficients are constant, so the 9x9 stage system of every DoF is inverted
once, and the S steps of one sample interval together with the input
interpolation compose exactly into an affine per-sample map
``x_{k+1} = Phi_S x_k + Gamma sigma_k``, ``u_{k+1} = Pi x_k + Lambda sigma_k``
(``sigma_k``: the stencil samples). The recursion runs for all samples at
once through a modal decomposition of the 2x2 ``Phi_S`` and
``scipy.signal.lfilter``; the cost does not depend on S.

Inputs between samples (the Radau stage times) come from the Lagrange
polynomial through ``L = stencil`` samples (default 8: samples
``k-3 .. k+4`` for the interval [t_k, t_k+1], shifted at both ends of the
record). Its error is O(h^L) in the value and O(h^(L-1)) in the derivative;
``u`` depends on ``v_REF'``, so the road error is
O((h/S)^3) (Radau) + O(h^7) (interpolation) -- measured 4e-6 of the road
amplitude at 1 kHz on the synthetic drive of the tests, where the
wrench reproduced by :func:`simulate_surrogate` matches to 1e-7 relative RMS.
The stencil looks ``L/2`` samples ahead, so :class:`SurrogateInverter`
lags ``L/2 - 1`` samples behind its input (``L/2`` before the end).

Initial condition ("steady state that the first sample implies"): the
surrogate body moves with the spindle, ``vB(t0) = vR(t0)``; eq. 47 at ``t0``
then gives ``qB(t0) = qR(t0) + (v_REF(t0) - M~ aR(t0)) / K_B``. Only
``(qB, vB)`` enter the Radau steps (singular mass matrix); a mismatch to the
true state decays like ``exp(-K_B t / D_B)`` (the zero dynamics
``qB' = -(K_B/D_B) qB + ...`` of the inversion). ``u(t0)`` is the value the
hidden constraint (eq. 47 differentiated once) gives for that state,
``aB(t0) = aR(t0) + (v_REF'(t0) - M~ aR'(t0)) / D_B`` in eq. 45, with the
derivatives from the 8-point one-sided Lagrange stencil; so ``u`` is smooth
from the first sample on. (:func:`steady_state` returns the fully static
``aB = aR`` variant.)

The springs have zero rest length, as printed: a load ``V`` on the spindle
puts the virtual road at ``qR + V (1/K_B + 1/K_U)`` in steady state, so
``u_z`` carries an offset of ~ +14 mm per 3.5 kN; compare profiles mean-free
as the paper does (Fig. 3a).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping

import numpy as np

from roadcalc_ros.core.models.surrogates.base import CoupledTerms, Inverter, Surrogate, register
from roadcalc_ros.core import kernels as _kernels

__all__ = [
    "WHEELS",
    "DOF_NAMES",
    "PARAM_KEYS",
    "SurrogateParams",
    "spindle_load",
    "body_acceleration",
    "steady_state",
    "simulate_surrogate",
    "SimulationResult",
    "invert_surrogate",
    "InversionResult",
    "SurrogateInverter",
    "DiagonalSurrogate",
    "RADAU_A",
    "RADAU_C",
]

WHEELS = ("fl", "fr", "rl", "rr")
DOF_NAMES = ("x", "y", "z", "rx", "ry", "rz")
PARAM_KEYS = ("mass", "k_body", "d_body", "k_road", "hub_mass")

# Radau IIA, s = 3 (Hairer & Wanner, Solving ODEs II, Table IV.5.6):
# nodes c_i are the zeros of d^2/dx^2 (x^2 (x-1)^3); order 5, stiffly accurate.
_S6 = np.sqrt(6.0)
RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
RADAU_A = np.array(
    [
        [(88.0 - 7.0 * _S6) / 360.0, (296.0 - 169.0 * _S6) / 1800.0, (-2.0 + 3.0 * _S6) / 225.0],
        [(296.0 + 169.0 * _S6) / 1800.0, (88.0 + 7.0 * _S6) / 360.0, (-2.0 - 3.0 * _S6) / 225.0],
        [(16.0 - _S6) / 36.0, (16.0 + _S6) / 36.0, 1.0 / 9.0],
    ]
)


def _lagrange_weights(nodes, x):
    """Lagrange basis of ``nodes`` evaluated at each ``x`` -> (len(x), len(nodes))."""
    nodes = np.asarray(nodes, dtype=float)
    w = np.ones((len(x), len(nodes)))
    for j, xj in enumerate(nodes):
        for m, xm in enumerate(nodes):
            if m != j:
                w[:, j] *= (np.asarray(x) - xm) / (xj - xm)
    return w


# Defaults of the discretisation (see module docstring): Radau IIA substeps per
# sample interval and the number of samples of the Lagrange input stencil.
DEFAULT_SUBSTEPS = 16
DEFAULT_STENCIL = 8


@lru_cache(maxsize=8)
def _derivative_weights(npts):
    """Weights w with sum_j w_j f(j) = f'(0) for polynomials of degree < npts (cached, read-only:
    one solve per stencil length, issue 12)."""
    x = np.arange(npts, dtype=float)
    van = np.vander(x, npts, increasing=True).T  # row i: x_j ** i
    rhs = np.zeros(npts)
    rhs[1] = 1.0
    w = np.linalg.solve(van, rhs)
    w.setflags(write=False)
    return w


# --------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------
def _vec6(value, name):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 6 numbers, got {value!r}") from None
    if arr.shape != (6,):
        raise ValueError(f"{name}: expected 6 values [x, y, z, rx, ry, rz], got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] ({DOF_NAMES[bad[0]]}) is not finite: {arr[bad[0]]}")
    return arr


def _validate(values, where):
    """Check the five 6-vectors; ``where[key]`` names the source in messages."""
    out = {}
    for key in PARAM_KEYS:
        out[key] = arr = _vec6(values[key], where[key])
        if key == "hub_mass":
            continue
        bad = np.flatnonzero(arr <= 0.0)
        if bad.size:
            i = bad[0]
            msg = f"{where[key]}[{i}] ({DOF_NAMES[i]}) must be > 0, got {arr[i]}"
            if key == "d_body":
                msg += (
                    "; without the damper D_B the constraint eq. 47 depends on qB only and "
                    "the inversion DAE has index 3 instead of 2 (not supported by the fast path)"
                )
            raise ValueError(msg)
    return out


@dataclass(frozen=True)
class SurrogateParams:
    """Parameters of one wheel's surrogate (eqs. 45-46), diagonal per DoF.

    Attributes (each shape (6,), DoF order ``[x, y, z, rx, ry, rz]``)
    ----------
    mass : M_j [kg, kg m^2], > 0
    k_body : K_B [N/m, N m/rad], spindle <-> surrogate body, > 0
    d_body : D_B [N s/m, N m s/rad], > 0 (D_B = 0 raises the index from 2 to 3)
    k_road : K_U [N/m, N m/rad], surrogate body <-> virtual road, > 0
    hub_mass : M~_j [kg, kg m^2] of eq. 46, finite
    """

    mass: np.ndarray
    k_body: np.ndarray
    d_body: np.ndarray
    k_road: np.ndarray
    hub_mass: np.ndarray

    def __post_init__(self):
        _validate({k: getattr(self, k) for k in PARAM_KEYS}, {k: k for k in PARAM_KEYS})
        for key in PARAM_KEYS:
            arr = _vec6(getattr(self, key), key)
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)

    @classmethod
    def from_dict(cls, d: Mapping, wheel: str | None = None) -> "SurrogateParams":
        """Build from the ``surrogate:`` configuration of DESIGN.md.

        Parameters
        ----------
        d : mapping
            Either the whole file content ``{"surrogate": {...}, "wheels": {...}}``
            or the ``surrogate`` block itself (``wheels`` may then sit inside it).
        wheel : {"fl", "fr", "rl", "rr"}, optional
            Apply that wheel's overrides from ``wheels:``.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"d: expected a mapping, got {type(d).__name__}")
        base = d.get("surrogate", d)
        if not isinstance(base, Mapping):
            raise ValueError("d['surrogate']: expected a mapping")
        wheels = d.get("wheels", base.get("wheels", {})) or {}
        if not isinstance(wheels, Mapping):
            raise ValueError("d['wheels']: expected a mapping of wheel name -> overrides")
        for key in base:
            if key not in PARAM_KEYS and key != "wheels":
                raise ValueError(f"surrogate: unknown key {key!r} (expected {', '.join(PARAM_KEYS)})")
        for name in wheels:
            if name not in WHEELS:
                raise ValueError(f"wheels: unknown wheel {name!r} (expected one of {WHEELS})")
        if wheel is not None and wheel not in WHEELS:
            raise ValueError(f"wheel: expected one of {WHEELS}, got {wheel!r}")
        values = {}
        over = (wheels.get(wheel) or {}) if wheel is not None else {}
        if not isinstance(over, Mapping):
            raise ValueError(f"wheels[{wheel!r}]: expected a mapping")
        for key in over:
            if key not in PARAM_KEYS:
                raise ValueError(f"wheels[{wheel!r}]: unknown key {key!r}")
        where = {}
        for key in PARAM_KEYS:
            where[key] = f"wheels[{wheel!r}].{key}" if key in over else f"surrogate.{key}"
            if key not in over and key not in base:
                raise ValueError(f"surrogate: missing key {key!r}")
            values[key] = over.get(key, base.get(key))
        return cls(**_validate(values, where))

    def state_space(self):
        """Eqs. 45-46 as ``x' = A x + B u``, ``V = C x + D u + (spindle terms)``.

        ``x = (qB, vB)`` (12,), ``u`` (6,). Returns ``A (12, 12), B (12, 6),
        C (6, 12), D (6, 6)`` for :func:`roadcalc_ros.core.numerics.analysis.constraint_index`
        (index 2; 3 for a DoF without damper).
        """
        z, eye = np.zeros((6, 6)), np.eye(6)
        a = np.block([[z, eye], [np.diag(-(self.k_body + self.k_road) / self.mass),
                                 np.diag(-self.d_body / self.mass)]])  # eq. 45
        b = np.vstack([z, np.diag(self.k_road / self.mass)])
        c = np.hstack([np.diag(self.k_body), np.diag(self.d_body)])  # eq. 46
        return a, b, c, z.copy()

    def to_dict(self) -> dict:
        """``{key: list of 6 floats}`` (the ``surrogate:`` block)."""
        return {k: [float(v) for v in getattr(self, k)] for k in PARAM_KEYS}


# --------------------------------------------------------------------------
# input checking
# --------------------------------------------------------------------------
def _check_time(t, n_min):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (n,), got {t.shape}")
    if t.size < n_min:
        raise ValueError(f"t: need at least {n_min} samples (the interpolation stencil), got {t.size}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"t[{bad[0]}] is not finite")
    dt = np.diff(t)
    h = (t[-1] - t[0]) / (t.size - 1)
    if not h > 0:
        raise ValueError("t: must be increasing")
    dev = np.abs(dt - h)
    # 1e-3 h admits float rounding of absolute (epoch) stamps, e.g. 2.4e-7 s at 1.7e9 s
    if np.any(dev > 1e-3 * h):
        i = int(np.argmax(dev))
        raise ValueError(f"t: samples must be uniform; step t[{i + 1}]-t[{i}] = {dt[i]} differs from {h}")
    return t, h


def _check_series(x, name, n):
    x = np.asarray(x, dtype=float)
    if x.shape != (n, 6):
        raise ValueError(f"{name}: expected shape ({n}, 6), got {x.shape}")
    if not np.isfinite(x).all():   # the search for the first bad value only on failure
        i, j = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(f"{name}[{i}, {j}] (sample {i}, DoF {DOF_NAMES[j]}) is not finite")
    return x


def _check_window(q_r, v_r, a_r, wrench, first_sample):
    """The four (m, 6) input series of an inverter's ``push``; errors name the window's first
    sample in the drive."""
    q_r = np.asarray(q_r, dtype=float)
    if q_r.ndim != 2:
        raise ValueError(f"q_r: expected shape (m, 6), got {q_r.shape}")
    m = q_r.shape[0]
    arrs = []
    for name, arr in (("q_r", q_r), ("v_r", v_r), ("a_r", a_r), ("wrench", wrench)):
        try:
            arrs.append(_check_series(arr, name, m))
        except ValueError as exc:
            raise ValueError(f"{exc} (window starting at sample {first_sample})") from None
    return arrs


def _fast_window(q_r, v_r, a_r, wrench):
    """The four window arrays as :func:`_check_window` returns them when they pass its checks,
    with the finiteness checked by one compiled pass (issue 12: a push of a live window); None
    when something is wrong or the compiled path is off (then _check_window checks, and
    raises its message)."""
    km = _kernels.ready("sample_map")
    if km is None:
        return None
    try:
        arrs = [np.asarray(a, dtype=float) for a in (q_r, v_r, a_r, wrench)]
    except (TypeError, ValueError):
        return None
    shape = arrs[0].shape
    if len(shape) != 2 or shape[1] != 6:
        return None
    for a in arrs:   # (read-only or strided arrays: another specialisation of the kernels)
        if a.shape != shape or not (a.flags.c_contiguous and a.flags.writeable):
            return None
    return arrs if km.all_finite(*arrs) else None


def _check_params(params):
    if not isinstance(params, SurrogateParams):
        raise ValueError(f"params: expected SurrogateParams, got {type(params).__name__}")
    return params


# --------------------------------------------------------------------------
# model equations
# --------------------------------------------------------------------------
def spindle_load(params, q_r, v_r, a_r, q_b, v_b):
    """Eq. 46: load of the surrogate on the spindle, ``(..., 6)`` [N, N m].

    ``V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR`` (as printed, signs included).
    """
    p = params
    return -p.k_body * (q_r - q_b) - p.d_body * (v_r - v_b) + p.hub_mass * a_r


def body_acceleration(params, q_r, v_r, q_b, v_b, u):
    """Eq. 45: ``qB'' = (K_B (qR - qB) + D_B (vR - vB) - K_U (qB - u)) / M``, ``(..., 6)``.

    For coupled simulations (system AB, eq. 38) that integrate the surrogate state
    together with the vehicle; the load on the spindle is :func:`spindle_load`.
    """
    p = params
    return (p.k_body * (q_r - q_b) + p.d_body * (v_r - v_b) - p.k_road * (q_b - u)) / p.mass


def steady_state(params, q_r0, v_r0, a_r0, wrench0):
    """Static state implied by one sample: ``vB = vR``, ``aB = aR`` (eqs. 45, 47).

    Returns
    -------
    q_b0, v_b0, u0 : ndarray (6,)
    """
    p = params
    q_r0, v_r0, a_r0, w0 = (np.asarray(a, dtype=float) for a in (q_r0, v_r0, a_r0, wrench0))
    # eq. 47 with vB = vR: -K_B (qR - qB) + M~ aR = v_REF
    q_b0 = q_r0 + (w0 - p.hub_mass * a_r0) / p.k_body
    v_b0 = v_r0.copy()
    # eq. 45 with aB = aR, vB = vR: M aR = K_B (qR - qB) - K_U (qB - u)
    u0 = q_b0 + (p.mass * a_r0 - p.k_body * (q_r0 - q_b0)) / p.k_road
    return q_b0, v_b0, u0


# --------------------------------------------------------------------------
# fixed-step Radau IIA for linear constant-coefficient M y' = A y + g(t)
# --------------------------------------------------------------------------
def _mv(mat, vec):
    """Per-DoF matrix-vector products: mat (k, r, c), vec (..., k, c) -> (..., k, r)."""
    out = mat[..., 0] * vec[..., None, 0]
    for j in range(1, mat.shape[-1]):
        out = out + mat[..., j] * vec[..., None, j]
    return out


class _SampleMap:
    """Fixed-step Radau IIA for ``M y' = A y + g(t)`` collapsed to per-sample maps.

    ``mass`` (p,) diagonal (0 = algebraic row), ``amat`` (k, p, p) for k
    decoupled DoF, sample period ``h``, ``substeps`` Radau steps of
    ``h / substeps`` per sample interval, and ``g`` interpolated by the
    Lagrange polynomial through ``npts`` samples (interior stencil
    ``k - npts/2 + 1 .. k + npts/2`` for interval [t_k, t_k+1], shifted at
    the ends; offset ``o`` = position of t_k in the stencil).

    Stage equations of one substep (one factorisation per DoF):
    ``M (Y_i - y_n) = hs sum_j a_ij (A Y_j + g(t_n + c_j hs))``, i.e.
    ``(I3 (x) M - hs RA (x) A) Y = (1 (x) M) y_n + hs (RA (x) I) G``.
    Linear with constant coefficients, so the substeps of one interval and
    the interpolation compose exactly into
    ``x_{k+1} = Phi_S x_k + Gamma_o sigma_k`` and
    ``y_{k+1} = Pi x_k + Lambda_o sigma_k`` (sigma_k: the stencil samples of
    g), evaluated for all samples at once.
    """

    #: interior intervals from which :meth:`apply` runs them as FIR filters (np.convolve)
    #: instead of one einsum each; the compiled kernel (core.kernels.sample_map) computes them
    #: in the same order, so 1 (issue 12): a live window of any length runs compiled,
    #: bit-identical
    fir_min = 1

    def __init__(self, mass, amat, h, substeps, npts, active):
        mass = np.asarray(mass, dtype=float)
        self.active = tuple(active)  # components of g that can be non-zero
        k, p, _ = amat.shape
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps: expected an integer >= 1, got {substeps}")
        if int(npts) != npts or npts < 2 or npts % 2:
            raise ValueError(f"stencil: expected an even integer >= 2, got {npts}")
        S, L = int(substeps), int(npts)
        self.p, self.L, self.S = p, L, S
        self.interior = L // 2 - 1
        diff = np.flatnonzero(mass != 0.0)
        alg = np.flatnonzero(mass == 0.0)
        hs = h / S
        big_m = np.kron(np.eye(3), np.diag(mass))
        lhs = big_m[None] - hs * np.einsum("ij,kab->kiajb", RADAU_A, amat).reshape(k, 3 * p, 3 * p)
        inv = np.linalg.inv(lhs)
        P = inv @ np.kron(np.ones((3, 1)), np.diag(mass))[:, diff]  # (k, 3p, nd)
        Q = hs * inv @ np.kron(RADAU_A, np.eye(p))  # (k, 3p, 3p)
        phi, psi = P[:, 2 * p + diff, :], Q[:, 2 * p + diff, :]
        p_last, q_last = P[:, 2 * p + alg, :], Q[:, 2 * p + alg, :]  # y_{k+1} = Y_3
        theta = ((np.arange(S)[:, None] + RADAU_C[None, :]) / S).ravel()  # stage times / h
        nd = diff.size
        gam, lam_ = [], []
        for o in range(L - 1):
            w = _lagrange_weights(np.arange(L) - o, theta)  # (3S, L)
            e = [np.kron(w[3 * s:3 * s + 3], np.eye(p)) for s in range(S)]  # (3p, Lp)
            f = np.zeros((k, nd, L * p))
            pw = np.broadcast_to(np.eye(nd), (k, nd, nd)).copy()
            for s in range(S - 1):  # x^{s+1} = phi x^s + psi E_s sigma
                f = phi @ f + psi @ e[s]
                pw = phi @ pw
            gam.append(phi @ f + psi @ e[-1])
            lam_.append(p_last @ f + q_last @ e[-1])
        self.phi_s = phi @ pw  # (k, nd, nd)
        self.pi = p_last @ pw  # (k, n_alg, nd)
        self.gam = np.stack(gam)  # (L-1, k, nd, Lp)
        self.lam_out = np.stack(lam_)  # (L-1, k, n_alg, Lp)
        lam, vec = np.linalg.eig(self.phi_s)
        self.modal = bool(np.all(np.linalg.cond(vec) < 1e8))
        if self.modal:
            if np.all(lam.imag == 0):
                lam, vec = lam.real, vec.real
            self.lam, self.vec, self.vinv = lam, vec, np.linalg.inv(vec)

    def stencil(self, first, stop, n_total):
        """Stencil start and offset of intervals first..stop-1 (grid of n_total samples)."""
        k = np.arange(first, stop)
        if first - self.interior >= 0 and stop - 1 - self.interior <= n_total - self.L:
            start = k - self.interior     # all interior: the clip would change nothing
        else:   # np.clip's value (lo <= hi: the record has >= L samples) without its overhead
            start = np.minimum(np.maximum(k - self.interior, 0), n_total - self.L)
        return start, k - start

    def sigma(self, g, start):
        """Stencil samples: g (n, k, p), start (m,) -> (m, k, L p)."""
        idx = start[:, None] + np.arange(self.L)[None, :]
        sg = g[idx]  # (m, L, k, p)
        return sg.transpose(0, 2, 1, 3).reshape(start.size, g.shape[1], self.L * self.p)

    def apply(self, mats, g, start, offset):
        """``mats[o_m] @ sigma_m`` for every interval m -> (m, k, rows).

        The interior intervals (one contiguous run) are FIR filters of each
        forcing channel with the stencil taps (``np.convolve``); the few
        boundary intervals use the stencil samples directly.
        """
        m = start.size
        k, rows = mats.shape[1], mats.shape[2]
        out = np.zeros((m, k, rows))
        if rows == 0 or m == 0:
            return out
        inner = np.flatnonzero(offset == self.interior)
        if inner.size >= self.fir_min:
            i0, i1 = inner[0], inner[-1] + 1
            seg = g[start[i0]:start[i1 - 1] + self.L]
            taps = mats[self.interior].reshape(k, rows, self.L, self.p)
            for kk in range(k):
                for r in range(rows):
                    for c in self.active:
                        out[i0:i1, kk, r] += np.convolve(seg[:, kk, c], taps[kk, r, ::-1, c], "valid")
            rest = np.concatenate([np.arange(i0), np.arange(i1, m)])
        else:
            rest = np.arange(m)
        if rest.size:
            sig = self.sigma(g, start[rest])
            for o in np.unique(offset[rest]):
                sel = offset[rest] == o
                out[rest[sel]] = np.einsum("kal,mkl->mka", mats[o], sig[sel])
        return out

    def initial_state(self, x0):
        x0 = np.array(x0, dtype=float)
        return _mv(self.vinv, x0) if self.modal else x0

    def recur(self, state, b):
        """``x_{k+1} = Phi_S x_k + b_k``; b (m, k, nd) -> (x (m, k, nd), new state)."""
        if self.modal:
            c = _mv(self.vinv, b).astype(self.lam.dtype, copy=False)
            z = np.empty(c.shape, self.lam.dtype)
            if c.shape[0] <= 32:  # short windows: one vectorised step per sample
                cur = state
                for n in range(c.shape[0]):
                    cur = self.lam * cur + c[n]
                    z[n] = cur
                return _mv(self.vec, z).real, z[-1].copy()
            from scipy.signal import lfilter   # here: importing scipy.signal costs ~1 s at start-up
            for i in range(self.lam.shape[0]):
                for j in range(self.lam.shape[1]):
                    lam = self.lam[i, j]
                    # one mode: z_{k+1} = lam z_k + c_k
                    z[:, i, j], _ = lfilter([1.0], [1.0, -lam], c[:, i, j], zi=[lam * state[i, j]])
            x = _mv(self.vec, z).real
            return x, z[-1].copy()
        x = np.empty_like(b)
        cur = state
        for n in range(b.shape[0]):
            cur = _mv(self.phi_s, cur) + b[n]
            x[n] = cur
        return x, cur.copy()

    def run(self, state, x_first, g, start, offset):
        """Advance over intervals with stencils ``start``/``offset`` of samples g.

        Returns ``(x_next (m, k, nd), y_alg (m, k, n_alg), new state)``:
        differential and algebraic components at the interval ends.
        """
        # issue 12: compiled twin (equal to rounding)
        km = _kernels.ready("sample_map") if np.size(start) else None   # short windows too
        out = None if km is None else km.run(self, state, x_first, g, start, offset)
        if out is not None:
            return out
        x_next, state = self.recur(state, self.apply(self.gam, g, start, offset))
        if self.pi.shape[1] == 0:
            return x_next, np.empty(x_next.shape[:2] + (0,)), state
        x_prev = np.concatenate([x_first[None], x_next[:-1]])
        y = _mv(self.pi, x_prev) + self.apply(self.lam_out, g, start, offset)
        return x_next, y, state


# --------------------------------------------------------------------------
# the inversion DAE (eqs. 45 + 47), scaled: eq. 45 / M, eq. 47 / D_B
# --------------------------------------------------------------------------
def _dae_matrices(p):
    m, kb, db, ku = p.mass, p.k_body, p.d_body, p.k_road
    a = np.zeros((6, 3, 3))
    a[:, 0, 1] = 1.0  # qB' = vB
    a[:, 1, 0] = -(kb + ku) / m  # eq. 45 / M
    a[:, 1, 1] = -db / m
    a[:, 1, 2] = ku / m
    a[:, 2, 0] = kb / db  # eq. 47 / D_B
    a[:, 2, 1] = 1.0
    return a


def _dae_forcing(p, q_r, v_r, a_r, w):
    """g(t) of the scaled DAE at samples -> (n, 6, 3)."""
    g = np.zeros(q_r.shape + (3,))
    g[..., 1] = (p.k_body * q_r + p.d_body * v_r) / p.mass
    g[..., 2] = (-p.k_body * q_r - p.d_body * v_r + p.hub_mass * a_r - w) / p.d_body
    return g


@lru_cache(maxsize=32)
def _forcing_coef(key):
    """(5, 6) k_body, d_body, mass, hub_mass, k_road of a parameter set (:func:`_key`), for the
    compiled :func:`_dae_forcing` and u(t0) (core.kernels.sample_map.dae_forcing,
    initial_road); read-only, shared."""
    c = np.array([key[PARAM_KEYS.index(k)]
                  for k in ("k_body", "d_body", "mass", "hub_mass", "k_road")])
    c.setflags(write=False)
    return c


def _ode_matrices(p):
    m, kb, db, ku = p.mass, p.k_body, p.d_body, p.k_road
    a = np.zeros((6, 2, 2))
    a[:, 0, 1] = 1.0
    a[:, 1, 0] = -(kb + ku) / m  # eq. 45 / M
    a[:, 1, 1] = -db / m
    return a


def _ode_forcing(p, q_r, v_r, u):
    g = np.zeros(q_r.shape + (2,))
    g[..., 1] = (p.k_body * q_r + p.d_body * v_r + p.k_road * u) / p.mass
    return g


def _key(p):
    """The parameters as a hashable tuple (the maps' cache key); kept on the (frozen, read-only)
    parameter object after the first call (issue 12: one per inverter)."""
    key = p.__dict__.get("_cache_key")
    if key is None:
        key = tuple(tuple(float(v) for v in getattr(p, k)) for k in PARAM_KEYS)
        object.__setattr__(p, "_cache_key", key)
    return key


def _dae_map(p, h, substeps, stencil):
    """``(_sample_map("dae", ...), _forcing_coef(...))`` of a parameter set, remembered on the
    (frozen, read-only) parameter object per (h, substeps, stencil) (issue 12: one lookup per
    inverter instead of hashing the parameter tuple twice).  Both are read-only / immutable
    for the inverters: their state lives in the inverter."""
    memo = p.__dict__.get("_dae_maps")
    if memo is None:
        memo = {}
        object.__setattr__(p, "_dae_maps", memo)
    ck = (h, substeps, stencil)
    v = memo.get(ck)
    if v is None:
        key = _key(p)
        v = (_sample_map("dae", key, h, substeps, stencil), _forcing_coef(key))
        if len(memo) < 8:
            memo[ck] = v
    return v


@lru_cache(maxsize=32)
def _sample_map(kind, key, h, substeps, stencil):
    """Precomputed maps, cached: the four wheels of a drive share one per parameter set."""
    p = SurrogateParams(*key)
    if kind == "dae":
        return _SampleMap([1.0, 1.0, 0.0], _dae_matrices(p), h, substeps, stencil, (1, 2))
    return _SampleMap([1.0, 1.0], _ode_matrices(p), h, substeps, stencil, (1,))


#: pushes of _SCRATCH_MIN.._SCRATCH_MAX samples compute their forcing in a per-thread scratch
#: buffer (SurrogateInverter._append_forcing), reused from push to push
_SCRATCH_MIN, _SCRATCH_MAX = 256, 20000
_scratch = threading.local()


def _g_scratch(rows):
    """This thread's forcing scratch buffer, at least ``rows`` rows (n, 6, 3)."""
    buf = getattr(_scratch, "g", None)
    if buf is None or buf.shape[0] < rows:
        buf = _scratch.g = np.empty((max(rows, 2 * _SCRATCH_MIN), 6, 3))
    return buf


@dataclass
class InversionResult:
    """Result of :func:`invert_surrogate`; arrays (n, 6).

    Attributes
    ----------
    t : (n,) sample times [s]
    u : virtual road profile [m, rad]
    q_b, v_b : surrogate body position [m, rad] and velocity [m/s, rad/s]
    residual : eq. 47 residual ``V - v_REF`` at the samples [N, N m]
    """

    t: np.ndarray
    u: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    residual: np.ndarray


@dataclass
class SimulationResult:
    """Result of :func:`simulate_surrogate`; arrays (n, 6): wrench (eq. 46), q_b, v_b."""

    t: np.ndarray
    wrench: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray


class SurrogateInverter(Inverter):
    """Streaming inversion of one wheel's surrogate (eqs. 45-47): the
    :class:`~roadcalc_ros.core.models.surrogates.base.Inverter` of the diagonal model.

    Parameters
    ----------
    params : SurrogateParams
    sample_period : float
        Uniform sample period h [s].
    substeps : int, optional
        Radau IIA steps per sample interval (default 16).
    stencil : int, optional
        Samples of the Lagrange input interpolant, even (default 8).

    Notes
    -----
    ``push`` accepts windows of any length m >= 0 (arrays (m, 6)) and returns
    ``(first_index, u)`` with the profile samples that are now final. It lags
    ``stencil/2`` samples behind its input (the interpolant looks ahead);
    ``finish`` flushes the rest. The concatenated output equals
    :func:`invert_surrogate` on the whole series to rounding.
    """

    def __init__(self, params, sample_period, *, substeps=DEFAULT_SUBSTEPS, stencil=DEFAULT_STENCIL):
        self.params = _check_params(params)
        try:
            h = float(sample_period)
        except (TypeError, ValueError):
            raise ValueError(f"sample_period: expected a number, got {sample_period!r}") from None
        if not math.isfinite(h) or h <= 0:
            raise ValueError(f"sample_period: must be finite and > 0, got {sample_period}")
        self.h = h
        self._map, self._coef = _dae_map(params, h, substeps, stencil)
        self._gbuf = np.empty((0, 6, 3))  # buffer of the forcing samples: rows _glo.._ghi
        self._glo = self._ghi = 0
        self._g = self._gbuf  # forcing samples still needed by a stencil (a view of _gbuf)
        self._g0 = 0  # sample index of self._g[0]
        self._n = 0  # samples received
        self._done = 0  # intervals integrated
        self._x = None  # (qB, vB) at sample self._done, (6, 2)
        self._state = None
        self._finished = False
        self._q_b, self._v_b = [], []
        self._released = 0  # samples of state() forgotten by release_states
        self._head = None  # first samples, for u(t0)

    @property
    def samples_received(self):
        """Number of samples pushed so far."""
        return self._n

    @property
    def lag(self):
        """Samples the output lags behind the input: ``stencil/2 - 1`` (the look-ahead)."""
        return self._map.L // 2 - 1

    @property
    def min_samples(self):
        """Samples a drive needs at least (the stencil length)."""
        return self._map.L

    def push(self, q_r, v_r, a_r, wrench):
        """Feed m samples (arrays (m, 6)); return ``(first_index, u (j, 6))``."""
        if self._finished:
            raise ValueError("push: the inverter is finished; create a new one")
        arrs = _fast_window(q_r, v_r, a_r, wrench)
        if arrs is None:   # the reference's checks: they raise the first problem's message
            arrs = _check_window(q_r, v_r, a_r, wrench, self._n)
        return self._push(*arrs)

    def _push(self, q_r, v_r, a_r, w):
        m = q_r.shape[0]
        out = []
        first = self._done + 1 if self._done else 0
        L = self._map.L
        if m and self._n == 0:
            # steady_state's (q_b0, v_b0), the same expressions (its u0 is not needed here)
            p = self.params
            x = self._x = np.empty((6, 2))
            x[:, 0] = q_r[0] + (w[0] - p.hub_mass * a_r[0]) / p.k_body
            x[:, 1] = v_r[0]
            self._state = self._map.initial_state(x)
            self._q_b.append(x[None, :, 0].copy())
            self._v_b.append(x[None, :, 1].copy())
            if m >= L:      # the whole stencil of u(t0) in this window (no concatenation)
                self._head = [q_r[:1], v_r[:1], a_r[:L], w[:L]]
            else:
                self._head = [q_r[:1], v_r[:1], np.empty((0, 6)), np.empty((0, 6))]
        if self._head is not None and len(self._head[2]) < L:
            self._head[2] = np.concatenate([self._head[2], a_r[:self._map.L]])[:self._map.L]
            self._head[3] = np.concatenate([self._head[3], w[:self._map.L]])[:self._map.L]
        scratch = self._append_forcing(q_r, v_r, a_r, w)
        try:
            self._n += m
            # interior interval k needs samples up to k + L/2; the first ones 0..L-1
            stop = self._n - self._map.L // 2 if self._n >= self._map.L else 0
            u_new = self._advance(stop, self._n)
        finally:
            if scratch:     # keep only the rows still needed, in a buffer of our own
                own = self._gbuf[self._glo:self._ghi].copy()
                self._gbuf, self._glo, self._ghi, self._g = own, 0, own.shape[0], own
        if u_new is not None:
            out.append(u_new)
        return first, (out[0] if len(out) == 1 else np.concatenate(out) if out else
                       np.empty((0, 6)))

    def _append_forcing(self, q_r, v_r, a_r, w):
        """g of the new samples after the ones kept (``_g``), in a buffer that grows by doubling
        instead of a concatenation per push (issue 12); compiled when the kernels are.  A long
        push (compiled) uses the thread's scratch buffer instead (no fresh memory to fault in):
        returns True then, and the caller moves the rows still needed to a buffer of its own
        before returning."""
        m = q_r.shape[0]
        km = _kernels.ready("sample_map") if m else None
        if km is not None and not all(x.flags.writeable for x in (q_r, v_r, a_r, w)):
            km = None     # read-only input: the reference's forcing (same bits, no new compile)
        lo, hi = self._glo, self._ghi
        scratch = km is not None and _SCRATCH_MIN <= m and hi - lo + m <= _SCRATCH_MAX
        if scratch:
            buf = _g_scratch(hi - lo + m)
            buf[:hi - lo] = self._gbuf[lo:hi]
            self._gbuf, lo, hi = buf, 0, hi - lo
        elif hi + m > self._gbuf.shape[0]:   # move the kept rows to the front of a (new) buffer
            kept = hi - lo
            buf = self._gbuf
            if kept + m > buf.shape[0] // 2:
                buf = np.empty((max(2 * (kept + m), 64), 6, 3))
            buf[:kept] = self._gbuf[lo:hi]
            self._gbuf, lo, hi = buf, 0, kept
        if km is None:
            self._gbuf[hi:hi + m] = _dae_forcing(self.params, q_r, v_r, a_r, w)
        else:
            km.dae_forcing(self._coef, *(np.ascontiguousarray(x) for x in (q_r, v_r, a_r, w)),
                           self._gbuf[hi:hi + m])
        self._glo, self._ghi = lo, hi + m
        self._g = self._gbuf[lo:hi + m]
        return scratch

    def finish(self):
        """Integrate the remaining intervals; return ``(first_index, u (j, 6))``."""
        if self._finished:
            return self._done + 1, np.empty((0, 6))
        if self._n < self._map.L:
            raise ValueError(f"finish: need at least {self._map.L} samples, got {self._n}")
        first = self._done + 1 if self._done else 0
        u_new = self._advance(self._n - 1, self._n)
        self._finished = True
        return first, (u_new if u_new is not None else np.empty((0, 6)))

    def _initial_road(self):
        """u(t0) from eq. 45 with aB(t0) from the differentiated eq. 47 (module docstring)."""
        p = self.params
        q_r0, v_r0, a_r, w = self._head
        self._head = None
        km = _kernels.ready("sample_map")
        if km is not None:      # the same expressions, compiled (issue 12)
            u0 = np.empty((1, 6))
            km.initial_road(self._coef, _derivative_weights(self._map.L), self.h,
                            *(x if x.flags.c_contiguous and x.flags.writeable else
                              np.array(x, dtype=float, order="C") for x in
                              (q_r0[0], v_r0[0], a_r, w, self._x)), u0[0])
            return u0
        dw = _derivative_weights(self._map.L) / self.h
        w_dot = np.add.reduce(dw[:, None] * w, 0)  # v_REF'(t0) (= .sum(0), without its wrapper)
        jerk = np.add.reduce(dw[:, None] * a_r, 0)  # aR'(t0)
        q0, v0 = self._x[:, 0], self._x[:, 1]
        # d/dt eq. 47: K_B (vB - vR) + D_B (aB - aR) + M~ aR' - v_REF' = 0
        a_b0 = a_r[0] + (w_dot - p.hub_mass * jerk - p.k_body * (v0 - v_r0[0])) / p.d_body
        # eq. 45 solved for u
        u0 = q0 + (p.mass * a_b0 - p.k_body * (q_r0[0] - q0) - p.d_body * (v_r0[0] - v0)) / p.k_road
        return u0[None]

    def _advance(self, stop, n_total):
        if stop <= self._done:
            return None
        u0 = self._initial_road() if self._done == 0 else None
        km = _kernels.ready("sample_map")
        lead = 0 if u0 is None else 1
        out = None if km is None else km.run_range(self._map, self._state, self._x, self._g,
                                                   self._g0, self._done, stop, n_total, lead)
        if out is None:
            start, off = self._map.stencil(self._done, stop, n_total)
            out = self._map.run(self._state, self._x, self._g, start - self._g0, off)
        x_next, y, self._state = out
        if lead and y.shape[0] == x_next.shape[0] + 1:     # run_range left row 0 for u(t0)
            u = y[:, :, 0]
            u[0] = u0[0]
            u0 = None
        else:
            u = y[:, :, 0] if u0 is None else None
        self._x = x_next[-1]
        self._q_b.append(x_next[:, :, 0])
        self._v_b.append(x_next[:, :, 1])
        self._done = stop
        keep = max(self._done - (self._map.L - 2), 0)  # earliest stencil start still to come
        self._glo += keep - self._g0
        self._g = self._gbuf[self._glo:self._ghi]
        self._g0 = keep
        return u if u0 is None else np.concatenate([u0, y[:, :, 0]])

    def state(self):
        """Surrogate state of the samples done so far: ``(q_b, v_b)`` (j, 6) each (from sample
        :attr:`state_offset` on)."""
        if not self._q_b:
            return np.empty((0, 6)), np.empty((0, 6))
        if len(self._q_b) > 1:  # keep one block: later calls do not concatenate again
            self._q_b, self._v_b = [np.concatenate(self._q_b)], [np.concatenate(self._v_b)]
        return self._q_b[0], self._v_b[0]

    @property
    def state_offset(self):
        """Sample index of ``state()[0]``."""
        return self._released

    def release_states(self):
        """Forget the states of the samples done so far (:meth:`Inverter.release_states`)."""
        n = sum(q.shape[0] for q in self._q_b)
        self._q_b, self._v_b = [], []
        self._released += n


def invert_surrogate(params, t, q_r, v_r, a_r, wrench, *, substeps=DEFAULT_SUBSTEPS,
                     stencil=DEFAULT_STENCIL):
    """Solve eqs. 45-47 for the virtual road of one wheel (batch).

    Parameters
    ----------
    params : SurrogateParams
    t : (n,) uniform sample times [s], n >= stencil
    q_r, v_r, a_r : (n, 6) spindle position [m, rad], velocity, acceleration
    wrench : (n, 6) measured spindle load v_REF [N, N m]
    substeps, stencil : int, optional
        Radau IIA steps per sample interval, Lagrange stencil length.

    Returns
    -------
    InversionResult
        ``u`` (n, 6) and the surrogate state, which starts in the steady state
        of the module docstring. Error: Radau O((h/S)^3) in ``u`` and
        O((h/S)^5) in ``qB, vB``, plus the interpolation O(h^L) (O(h^(L-1))
        in ``u``, which depends on the derivative of v_REF).
    """
    params = _check_params(params)
    t, h = _check_time(t, stencil)
    n = t.size
    arrs = [_check_series(a, nm, n) for a, nm in
            ((q_r, "q_r"), (v_r, "v_r"), (a_r, "a_r"), (wrench, "wrench"))]
    inv = SurrogateInverter(params, h, substeps=substeps, stencil=stencil)
    _, u_head = inv._push(*arrs)
    _, u_tail = inv.finish()
    u = np.concatenate([u_head, u_tail])
    q_b, v_b = inv.state()
    res = spindle_load(params, arrs[0], arrs[1], arrs[2], q_b, v_b) - arrs[3]
    return InversionResult(t=t, u=u, q_b=q_b, v_b=v_b, residual=res)


def simulate_surrogate(params, t, q_r, v_r, a_r, u, x0=None, *, substeps=DEFAULT_SUBSTEPS,
                       stencil=DEFAULT_STENCIL):
    """Forward simulation of system B (eqs. 37, 45) with the spindle motion given.

    Parameters
    ----------
    params : SurrogateParams
    t : (n,) uniform sample times [s], n >= stencil
    q_r, v_r, a_r : (n, 6) spindle motion
    u : (n, 6) virtual road [m, rad]
    x0 : tuple (q_b0, v_b0) of (6,) arrays, optional
        Default: steady state ``vB = vR``, ``aB = aR`` at t0, i.e.
        ``qB = (K_B qR + K_U u - M aR) / (K_B + K_U)``.
    substeps, stencil : int, optional
        As in :func:`invert_surrogate` (same discretisation).

    Returns
    -------
    SimulationResult
        ``wrench`` (n, 6) by eq. 46 and the state ``q_b, v_b`` (n, 6).
    """
    p = _check_params(params)
    t, h = _check_time(t, stencil)
    n = t.size
    q_r, v_r, a_r, u = (_check_series(a, nm, n) for a, nm in
                        ((q_r, "q_r"), (v_r, "v_r"), (a_r, "a_r"), (u, "u")))
    if x0 is None:
        q0 = (p.k_body * q_r[0] + p.k_road * u[0] - p.mass * a_r[0]) / (p.k_body + p.k_road)
        v0 = v_r[0].copy()
    else:
        try:
            q0, v0 = x0
        except (TypeError, ValueError):
            raise ValueError("x0: expected a pair (q_b0, v_b0)") from None
        q0, v0 = _vec6(q0, "x0[0] (q_b0)"), _vec6(v0, "x0[1] (v_b0)")
    smap = _sample_map("ode", _key(p), h, substeps, stencil)
    g = _ode_forcing(p, q_r, v_r, u)
    start, off = smap.stencil(0, n - 1, n)
    x_start = np.stack([q0, v0], axis=-1)
    x_next, _, _ = smap.run(smap.initial_state(x_start), x_start, g, start, off)
    x = np.concatenate([x_start[None], x_next])
    q_b, v_b = x[:, :, 0], x[:, :, 1]
    return SimulationResult(t=t, wrench=spindle_load(p, q_r, v_r, a_r, q_b, v_b), q_b=q_b, v_b=v_b)


# --------------------------------------------------------------------------
# the Surrogate protocol (base.py)
# --------------------------------------------------------------------------
def _wheel_overrides(per_wheel: Mapping, base: dict) -> dict:
    """``wheels:`` entries: each wheel's values that differ from ``base``."""
    out = {}
    for w in WHEELS:
        d = {k: v for k, v in per_wheel[w].items() if v != base[k]}
        if d:
            out[w] = d
    return out


@register
class DiagonalSurrogate(Surrogate):
    """The paper's surrogate (eqs. 45-47), diagonal per DoF: ``F_U = -K_U (qB - u)``.

    ``model: diagonal`` (the default) in the surrogate YAML; parameters
    :class:`SurrogateParams` per wheel. The inversion is the fast path of this module
    (:class:`SurrogateInverter`), the forward model :func:`simulate_surrogate`.
    """

    name = "diagonal"
    params_type = SurrogateParams

    @classmethod
    def from_config(cls, config: Mapping) -> "DiagonalSurrogate":
        return cls({w: SurrogateParams.from_dict(config, w) for w in WHEELS})

    def to_config(self) -> dict:
        per = {w: self.params[w].to_dict() for w in WHEELS}
        return {"model": self.name, "surrogate": per["fl"],
                "wheels": _wheel_overrides(per, per["fl"])}

    def rest_state(self, q_r0, v_r0, a_r0, u0):
        q_r0, v_r0, a_r0, u0 = (np.asarray(a, dtype=float) for a in (q_r0, v_r0, a_r0, u0))
        kb, ku, m = self._stack("k_body"), self._stack("k_road"), self._stack("mass")
        return (kb * q_r0 + ku * u0 - m * a_r0) / (kb + ku), v_r0.copy()

    def static_compliance(self):
        # zero rest-length springs K_B and K_U in series
        return 1.0 / self._stack("k_body")[:, 2] + 1.0 / self._stack("k_road")[:, 2]

    def road_force(self, q_b, u):
        return self._stack("k_road") * (np.asarray(u, dtype=float) - q_b)

    def coupled_terms(self) -> CoupledTerms:
        terms = super().coupled_terms()
        return CoupledTerms(k_body=terms.k_body, d_body=terms.d_body, hub_mass=terms.hub_mass,
                            mass=terms.mass, road_force=terms.road_force,
                            k_road=self._stack("k_road"))

    def index(self) -> int:
        from roadcalc_ros.core.numerics.analysis import constraint_index
        return max(constraint_index(*self.params[w].state_space()) for w in WHEELS)

    def inverter(self, wheel, sample_period, *, substeps=DEFAULT_SUBSTEPS,
                 stencil=DEFAULT_STENCIL) -> "SurrogateInverter":
        return SurrogateInverter(self.params[wheel], sample_period, substeps=substeps,
                                 stencil=stencil)

    def simulate(self, wheel, t, q_r, v_r, a_r, u, x0=None, *, substeps=DEFAULT_SUBSTEPS,
                 stencil=DEFAULT_STENCIL) -> SimulationResult:
        return simulate_surrogate(self.params[wheel], t, q_r, v_r, a_r, u, x0,
                                  substeps=substeps, stencil=stencil)
