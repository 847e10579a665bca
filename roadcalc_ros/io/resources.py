"""Where the shipped data are: the drives (``bags/``), the configuration (``config/``) and the
message definitions (``msg/``), from a source checkout or an installed package, whatever the
working directory.

Search order: ``$ROADCALC_<KIND>_DIR`` (e.g. ``ROADCALC_BAGS_DIR``), the source checkout beside
the package (``<repo>/<kind>``), ``<sys.prefix>/share/roadcalc_ros/<kind>`` (``./setup.sh``,
``pip install .``) and each ``$AMENT_PREFIX_PATH`` entry's ``share/roadcalc_ros/<kind>``
(``colcon build``). CMakeLists.txt and setup.py install the three directories there.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["ResourceError", "candidates", "share_dir", "bags_dir"]

_PKG = "roadcalc_ros"


class ResourceError(FileNotFoundError):
    """A shipped directory was not found (every place looked in is named)."""


def candidates(kind: str) -> list[Path]:
    """Places searched for the shipped directory ``kind`` (``bags``, ``config``, ``msg``)."""
    out = []
    env = os.environ.get(f"ROADCALC_{kind.upper()}_DIR")
    if env:
        out.append(Path(env))
    here = Path(__file__).resolve()
    out.append(here.parents[2] / kind)                       # source checkout
    # the prefix this package is installed in (<prefix>/lib/pythonX.Y/site-packages/roadcalc_ros)
    if len(here.parents) > 5 and here.parents[2].name in ("site-packages", "dist-packages"):
        out.append(here.parents[5] / "share" / _PKG / kind)
    out.append(Path(sys.prefix) / "share" / _PKG / kind)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / "share" / _PKG / kind)
    return out


def share_dir(kind: str, probe=None) -> Path:
    """The first existing candidate directory of ``kind`` (``probe(path)`` may demand more,
    e.g. a file inside)."""
    cands = candidates(kind)
    for c in cands:
        if c.is_dir() and (probe is None or probe(c)):
            return c
    raise ResourceError(f"roadcalc_ros {kind}/ directory not found (looked in: "
                        + ", ".join(str(c) for c in cands) + f"); set ROADCALC_{kind.upper()}_DIR")


def bags_dir() -> Path:
    """Directory of the shipped drives (``bags/``)."""
    return share_dir("bags", lambda p: any(p.glob("*/metadata.yaml")))


def resolve_bag(arg):
    """A bag argument: the path as given when it exists, else a shipped drive of that name
    (``roadcalc invert ref_isoC_50kmh_10s ...`` from any directory), else the path as given
    (the reader reports it)."""
    p = Path(arg)
    if p.exists() or os.sep in str(arg) or str(arg) in ("", ".", ".."):
        return p
    try:
        cand = bags_dir() / str(arg)
    except ResourceError:
        return p
    return cand if (cand / "metadata.yaml").is_file() else p
