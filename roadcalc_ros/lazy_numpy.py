"""numpy's rarely used submodules made lazy for a command's process (issue 12: start-up).

Any scipy subpackage (``scipy.optimize``, and ``scipy.linalg`` which numba imports to find
BLAS) imports ``scipy._lib.array_api_compat.numpy``, which copies every public attribute of
``numpy`` (``dir(numpy)`` and ``getattr``): that triggers numpy's lazy submodules, among them
``numpy.f2py`` and ``numpy.testing`` (with unittest) - some 0.15 s of CPU that an inversion never
uses.  :func:`defer` registers those submodules with :class:`importlib.util.LazyLoader`: the
module object exists, ``import numpy.f2py`` and ``numpy.f2py`` give it, and its code runs on the
first attribute access (stdlib semantics: the module is then what a plain import gives).

Called once at the start of a ``roadcalc`` command, before anything imports scipy (one thread:
the kernel loader is not started yet).  Nothing changes when a submodule is already imported.
"""
from __future__ import annotations

import importlib.util
import sys

__all__ = ["LAZY", "defer", "plain_scipy_docs"]

#: numpy submodules that the cloning imports and no roadcalc command uses (numpy.ma, .random,
#: .polynomial: scipy.optimize and .sparse use them, lazy would gain nothing)
LAZY = ("numpy.f2py", "numpy.testing")


def defer(names=LAZY) -> tuple:
    """Register each of ``names`` not yet imported as a lazy module; returns those registered."""
    done = []
    for name in names:
        if name in sys.modules:
            continue
        parent = name.rpartition(".")[0]
        if parent not in sys.modules:
            importlib.import_module(parent)
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            continue
        if spec is None or spec.loader is None:
            continue
        loader = importlib.util.LazyLoader(spec.loader)
        spec.loader = loader
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        loader.exec_module(module)
        # as the import system does for a submodule: the parent's attribute (numpy's
        # __getattr__ would otherwise import it again by attribute)
        setattr(sys.modules[parent], name.rpartition(".")[2], module)
        done.append(name)
    return tuple(done)


class _PlainDoc:
    """Stands in for scipy's ``FunctionDoc`` in ``xp_capabilities`` (:func:`plain_scipy_docs`):
    ``str()`` gives the function's own docstring back, ``["Notes"]`` a list thrown away."""

    def __init__(self, f):
        self._doc = getattr(f, "__doc__", None) or ""
        self._notes = {"Notes": []}

    def __getitem__(self, key):
        return self._notes.setdefault(key, [])

    def __str__(self):
        return "\n" + self._doc


def plain_scipy_docs() -> bool:
    """scipy's functions keep their own docstrings (issue 12: ~0.06 s of an invert's CPU).

    ``scipy._lib._array_api.xp_capabilities`` parses the docstring of each of the ~200
    functions it decorates at import (numpydoc's ``FunctionDoc``) to append an array-API
    support table for the HTML docs.  A command's process reads no docstring: here the
    decorator keeps each one as it is (its capability table, which scipy's tests read, is
    recorded as before).  Call before scipy's subpackages are imported (one thread); False
    when this scipy has no such decorator (nothing changed)."""
    try:
        import scipy._lib._array_api as api
    except ImportError:
        return False
    if not isinstance(getattr(api, "FunctionDoc", None), type):
        return False
    api.FunctionDoc = _PlainDoc
    return True
