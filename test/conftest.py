"""Shared fixtures. DDS tests run on a private domain, localhost only, with logs in a tmp dir."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Must be set before rclpy initialises any context (rcl reads them at init).
os.environ["ROS_DOMAIN_ID"] = str(os.environ.get("ROADCALC_TEST_DOMAIN_ID", 40 + os.getpid() % 60))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="roadcalc_roslog_"))
os.environ.pop("ROS_LOCALHOST_ONLY", None)
# `ros2 run`-style lookup (ament index) of the package installed into this venv's prefix
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
# The reference path's float64 elementary functions as libm's (README "Speed", bit-identical):
# on a CPU with AVX-512 numpy computes tan, exp, log, power, arctan2, ... with its own SIMD
# routines, which differ from libm (what the compiled kernels and the math module call) in the
# last bit of ~1-10 % of the values; the tests that hold the kernels to the reference bit for
# bit would then compare two libms. Set before numpy is first imported (here and in every
# process a test starts); NPY_DISABLE_CPU_FEATURES given by the caller is kept.
NPY_LIBM_FEATURES = "X86_V4 AVX512_ICL AVX512_SPR"
os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", NPY_LIBM_FEATURES)
if "numpy" in sys.modules:          # (too late for this process: imported by a plugin)
    import warnings
    warnings.warn("numpy was imported before test/conftest.py: NPY_DISABLE_CPU_FEATURES does not "
                  "apply to this process; the bit-for-bit kernel tests may fail on an AVX-512 CPU")


@pytest.fixture
def ros_context():
    """A private rclpy Context, shut down after the test."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope="session")
def synthetic_bag() -> Path:
    """The shipped synthetic drive (bags/synthetic_*)."""
    found = sorted(p for p in (REPO / "bags").glob("synthetic_*") if (p / "metadata.yaml").is_file())
    if not found:
        raise RuntimeError("no bags/synthetic_* drive shipped")
    return found[0]


@pytest.fixture(scope="session")
def ref_bag() -> Path:
    """The shipped reference drive (bags/ref_*: the only drive whose name starts with ref)."""
    found = sorted(p for p in (REPO / "bags").glob("ref_*") if (p / "metadata.yaml").is_file())
    if not found:
        raise RuntimeError("no shipped reference drive bags/ref_*")
    return found[0]


def uniq(name: str) -> str:
    """A node namespace unique to this test process (several test runs may share a machine and,
    by chance, a domain id)."""
    return f"/{name}_{os.getpid()}"


@pytest.fixture(scope="session")
def ref_inverted_truth(tmp_path_factory, ref_bag) -> Path:
    """``roadcalc invert`` of the shipped reference drive guided by its truth (the paper's
    verification run), computed once per session and shared read-only (test_golden,
    test_run_cli): a 10 s inversion is among the suite's costliest steps."""
    from roadcalc_ros.cli.invert import invert_bag

    out = tmp_path_factory.mktemp("ref_inverted_truth") / "inv"
    invert_bag(ref_bag, out, guide="truth")
    return out


@pytest.fixture(params=["jit", "aot"])
def kernels_as(request):
    """The compiled kernels from numba's JIT or from the AOT extensions (issue 12; see
    test/kernel_variants.py): kernels.get / ready return that variant's modules meanwhile."""
    from kernel_variants import Select
    from roadcalc_ros.core.kernels import _aot
    before = dict(_aot.fallbacks)
    with Select(request.param) as sel:
        yield sel
    if request.param == "aot":      # every compiled call of the test ran an AOT variant
        assert _aot.fallbacks == before, "AOT calls that fell back to numba's JIT"
