"""MINPACK's ``lmder`` (Levenberg-Marquardt with a user Jacobian) as ``scipy.optimize.leastsq``
calls it, without importing the package ``scipy.optimize`` (issue 12).

``import scipy.optimize`` runs its ``__init__``, which imports every optimiser, scipy.sparse,
scipy.special and scipy.fft: ~0.2 s of CPU, ~13 % of a ``roadcalc invert`` of a 10 s drive,
which needs only the quasi-static start (25 unknowns, one lmder run).  The solver itself is
scipy's compiled extension ``scipy.optimize._minpack`` (the MINPACK Fortran translated to C);
this module loads that extension from scipy's installation directly (it needs numpy only) and
calls ``_lmder`` with the arguments ``leastsq`` passes it - so the iterates and the result are
the same bit for bit (``test/test_minpack.py`` holds them to ``leastsq``).

When the extension cannot be loaded that way (another scipy layout) or does not take the
arguments, ``scipy.optimize.leastsq`` itself runs.  ``leastsq``'s input checks (one extra call
of each function at x0, shapes) are repeated here, so errors read the same.
"""
from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys

import numpy as np

__all__ = ["lmder"]

_EXT = "scipy.optimize._minpack"
_ext = None            # the loaded extension, False when it cannot be loaded


def _extension():
    """``scipy.optimize._minpack``: the one already imported, else loaded from its file."""
    global _ext
    if _ext is not None:
        return _ext or None
    mod = sys.modules.get(_EXT)
    if mod is None:
        try:
            import scipy
            base = os.path.join(os.path.dirname(scipy.__file__), "optimize")
            path = next((os.path.join(base, "_minpack" + s)
                         for s in importlib.machinery.EXTENSION_SUFFIXES
                         if os.path.isfile(os.path.join(base, "_minpack" + s))), None)
            if path is not None:
                spec = importlib.util.spec_from_file_location(_EXT, path)
                mod = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(mod)      # not put in sys.modules: scipy's own import
        except Exception:                         # of it stays as it would be
            mod = None
    _ext = mod if mod is not None and hasattr(mod, "_lmder") else False
    return _ext or None


def _check(name, f, x0, shape):
    out = np.asarray(f(x0))
    if out.shape != shape:
        raise TypeError(f"lmder: {name} returned shape {out.shape} at x0, expected {shape}")
    return out


def lmder(fun, jac, x0, *, ftol=1.49012e-8, xtol=1.49012e-8, gtol=0.0, maxfev=0,
          factor=100.0, diag=None):
    """``scipy.optimize.leastsq(fun, x0, Dfun=jac, col_deriv=False, ...)``: minimise
    ``sum(fun(x)**2)`` by MINPACK lmder with the Jacobian ``jac(x)`` (m, n) of ``fun(x)`` (m,).

    Returns ``(x, info)`` with MINPACK's info (1-4 converged, 5-8 stopped: leastsq's
    meanings); raises ``TypeError`` on inconsistent shapes as leastsq does."""
    x0 = np.asarray(x0, dtype=float).flatten()
    ext = _extension()
    if ext is None:
        from scipy.optimize import leastsq
        return leastsq(fun, x0, Dfun=jac, full_output=False, col_deriv=False, ftol=ftol,
                       xtol=xtol, gtol=gtol, maxfev=maxfev, factor=factor, diag=diag)
    n = x0.size
    f0 = np.asarray(fun(x0))
    if f0.ndim != 1 or f0.size < n:
        raise TypeError(f"lmder: fun must return a vector of at least {n} values at x0, "
                        f"got shape {f0.shape}")
    _check("jac", jac, x0, (f0.size, n))
    if maxfev == 0:
        maxfev = 100 * (n + 1)
    x, info = ext._lmder(fun, jac, x0, (), False, False, ftol, xtol, gtol, maxfev, factor, diag)
    return x, int(info)
