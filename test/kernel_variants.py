"""The compiled kernels from numba's JIT or from their AOT extensions (issue 12): the kernel
tests run their compiled cases with both (``kernels_as`` fixture in conftest.py).

``aot`` needs the current extensions (setup.sh builds them for the installed package, whose
kernels the source tree's equal): missing ones fail the test under CI=true (setup.sh has
built them there), elsewhere they skip it with the reason (not counted as passing)."""
from __future__ import annotations

import importlib
import os

import pytest

from roadcalc_ros.core import kernels
from roadcalc_ros.core.kernels import _aot

VARIANTS = ("jit", "aot")


def module(name: str, variant: str):
    """Kernel module ``name`` compiled by numba's JIT (``jit``) or from its extension (``aot``)."""
    if variant == "jit":
        return _aot.jit_twin(name)
    m = importlib.import_module(f"{kernels.__name__}.{name}")
    if not _aot.is_aot(m):
        why = (f"no current AOT extension of kernels.{name} (run ./setup.sh --no-run, or "
               f"python -m roadcalc_ros.core.kernels --aot)")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(why)
        pytest.skip(why)
    return m


class Select:
    """``kernels.get`` / ``ready`` return the ``variant`` modules meanwhile."""

    def __init__(self, variant: str, names=_aot.AOT_MODULES):
        self.variant = variant
        self.mods = {n: module(n, variant) for n in names}

    def module(self, name: str):
        return self.mods[name]

    def __enter__(self):
        self.saved = {n: kernels._loaded.get(n) for n in self.mods}
        kernels._loaded.update(self.mods)
        return self

    def __exit__(self, *exc):
        for n, m in self.saved.items():
            if m is None:
                kernels._loaded.pop(n, None)
            else:
                kernels._loaded[n] = m
        return False
