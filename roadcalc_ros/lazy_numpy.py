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

__all__ = ["LAZY", "defer"]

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
