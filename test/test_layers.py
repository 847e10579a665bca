"""Layering (DESIGN.md, Layers): the core and io import without rclpy or generated messages."""
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

BLOCKER = r"""
import importlib, pkgutil, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "rclpy" or name.startswith("rclpy.") or name.startswith("roadcalc_ros.msg") \
                or name.startswith("rcl_interfaces") or name.startswith("rosidl"):
            raise ImportError(f"blocked import of {name}")
        return None
sys.meta_path.insert(0, Block())
import roadcalc_ros.core, roadcalc_ros.io, roadcalc_ros.campaign
names = []
for pkg in (roadcalc_ros.core, roadcalc_ros.io, roadcalc_ros.campaign):
    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(m.name)
        names.append(m.name)
assert not any(k == "rclpy" or k.startswith("rclpy.") for k in sys.modules), "rclpy got imported"
print(" ".join(names))
"""


def test_core_and_io_import_with_rclpy_blocked():
    out = subprocess.run([sys.executable, "-c", BLOCKER], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    names = out.stdout.split()
    assert "roadcalc_ros.io.config" in names and "roadcalc_ros.io.stream" in names
    # every subpackage of the core is walked (issue 15: numerics, models, method, virtual, study)
    for sub in ("numerics.dae", "models.surrogates.diagonal", "method.twostep", "virtual.measure",
                "study.invariance", "metrics"):
        assert f"roadcalc_ros.core.{sub}" in names, sub


def test_core_sources_name_no_ros():
    for path in (REPO / "roadcalc_ros" / "core").rglob("*.py"):
        text = path.read_text()
        for bad in ("import rclpy", "from rclpy", "roadcalc_ros.msg", "roadcalc_ros.nodes"):
            assert bad not in text, f"{path} mentions {bad!r}"
