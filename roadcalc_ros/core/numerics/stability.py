"""Stability limits of the fixed-step RK4 integrations: the largest stable step of the linearised
model, hence the lowest sample rate a drive may have.

Classical RK4 applied to y' = lambda y multiplies y by the stability function
R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24, z = h lambda; it is stable while |R(z)| <= 1. Its region
meets the real axis at z = -2.7853 and the imaginary axis at z = +-2 sqrt(2) (Hairer & Wanner,
Solving ODEs II, IV.2, Fig. 2.1). For each eigenvalue of the Jacobian of the linearised system
the largest step is where the ray h lambda (h > 0) leaves that region; the model's limit is the
smallest over its eigenvalues. Eigenvalues with a positive real part are physical instabilities
(e.g. the roll/pitch drift step 1 guides away, or the driver's integrator), not a step-size
limit, and are skipped.

:mod:`roadcalc_ros.core.method.rates` applies it to step 1.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rk4_amplification", "rk4_max_step", "rk4_max_steps", "jacobian", "rk4_limit",
           "REAL_AXIS", "IMAG_AXIS"]

#: where the RK4 stability region meets the negative real axis and the imaginary axis
REAL_AXIS = -2.785293563405282
IMAG_AXIS = 2.0 * np.sqrt(2.0)


def rk4_amplification(z):
    """|R(z)| of classical RK4."""
    z = np.asarray(z, dtype=complex)
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def rk4_max_step(lam: complex, *, tol: float = 1e-10) -> float:
    """Largest h with |R(s lam)| <= 1 for every 0 < s <= h (inf for lam = 0 or Re lam > 0)."""
    lam = complex(lam)
    r = abs(lam)
    if r == 0.0 or lam.real > 1e-9 * r:
        return float("inf")
    # the region lies within |z| < 2.8: scan the ray, then bisect the first exit
    s = np.linspace(0.0, 3.0 / r, 3001)[1:]
    bad = rk4_amplification(s * lam) > 1.0 + tol
    if not bad.any():
        return float(s[-1])
    i = int(np.argmax(bad))
    lo, hi = (s[i - 1] if i else 0.0), s[i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if rk4_amplification(mid * lam) > 1.0 + tol:
            hi = mid
        else:
            lo = mid
    return float(lo)


def rk4_max_steps(lams, *, tol: float = 1e-10) -> np.ndarray:
    """:func:`rk4_max_step` of each eigenvalue, vectorised (the same scan and bisection, so the
    same numbers; a model with ~100 states needs it in milliseconds, not a second)."""
    lam = np.asarray(lams, dtype=complex).ravel()
    r = np.abs(lam)
    out = np.full(lam.size, np.inf)
    ok = (r > 0.0) & ~(lam.real > 1e-9 * r)
    lam, r = lam[ok], r[ok]
    if lam.size == 0:
        return out
    s = np.linspace(0.0, 1.0, 3001)[1:][None, :] * (3.0 / r)[:, None]     # (m, 3000) as above
    bad = rk4_amplification(s * lam[:, None]) > 1.0 + tol
    anybad = bad.any(axis=1)
    i = np.argmax(bad, axis=1)
    rows = np.arange(lam.size)
    lo = np.where(i > 0, s[rows, np.maximum(i - 1, 0)], 0.0)
    hi = s[rows, i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        up = rk4_amplification(mid * lam) > 1.0 + tol
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    out[np.flatnonzero(ok)] = np.where(anybad, lo, s[:, -1])
    return out


def jacobian(f, x0, *, rel: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x0``."""
    x0 = np.asarray(x0, dtype=float)
    n = x0.size
    J = np.empty((n, n))
    for i in range(n):
        d = rel * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += d
        xm[i] -= d
        J[:, i] = (np.asarray(f(xp)) - np.asarray(f(xm))) / (2 * d)
    return J


def rk4_limit(f, x0) -> dict:
    """RK4 step limit of ``x' = f(x)`` linearised at ``x0``: ``h_max`` [s], ``min_rate``
    [Hz] = 1 / h_max, the limiting eigenvalue and all eigenvalues."""
    lam = np.linalg.eigvals(jacobian(f, x0))
    steps = rk4_max_steps(lam)
    k = int(np.argmin(steps))
    return {"h_max": float(steps[k]), "min_rate": float(1.0 / steps[k]), "eigenvalue": complex(lam[k]),
            "eigenvalues": lam}
