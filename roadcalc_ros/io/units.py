"""Unit strings of durability files (RPC III ``UNITS.CHAN_n``, MDF4 channel units, CSV headers)
-> factor to SI, checked against the dimension the channel must have.

A unit is looked up for a *dimension* (the map's component says which: a force, a moment, an
angle, ...), so that spellings that mean different things in different dimensions are read
right (``Nm`` is a moment, never nanometres) and a unit of another dimension is refused with
what it is (``mm`` for a force: "a length"). Spellings are matched after normalising: case is
ignored except where it changes the meaning (``mN`` vs ``MN`` are not accepted at all), spaces,
``*``, ``·``, ``.`` and ``-`` between unit symbols are dropped, ``^``/``**`` exponents and ``²``
become plain digits, ``°`` becomes ``deg``.

An empty unit (``''``, ``-``, ``none``) is taken as SI and reported by :func:`si_factor` as
``assumed`` (the importer records which channels that was).
"""
from __future__ import annotations

import math
import re

__all__ = ["DIMENSIONS", "UnitError", "dimension_of", "normalise", "si_factor", "SI_UNIT"]

_G = 9.80665             # standard gravity [m/s^2]
_LBF = 4.4482216152605   # [N]
_FT = 0.3048             # [m]
_IN = 0.0254             # [m]
_DEG = math.pi / 180.0


class UnitError(ValueError):
    """A unit string that is unknown or cannot be the channel's dimension."""


#: dimension -> {normalised spelling: factor to SI}
DIMENSIONS: dict[str, dict[str, float]] = {
    "force": {"n": 1.0, "kn": 1e3, "dan": 10.0, "lbf": _LBF, "lb": _LBF, "lbs": _LBF,
              "klbf": 1e3 * _LBF, "kip": 1e3 * _LBF, "kgf": _G, "kp": _G, "newton": 1.0,
              "newtons": 1.0},
    "moment": {"nm": 1.0, "mn": 1.0, "knm": 1e3, "kmn": 1e3, "ncm": 1e-2, "nmm": 1e-3,
               "danm": 10.0, "lbfft": _LBF * _FT, "ftlbf": _LBF * _FT, "ftlb": _LBF * _FT,
               "lbft": _LBF * _FT, "lbfin": _LBF * _IN, "inlbf": _LBF * _IN, "inlb": _LBF * _IN,
               "lbin": _LBF * _IN, "kgfm": _G, "mkgf": _G},
    "angle": {"rad": 1.0, "radian": 1.0, "radians": 1.0, "mrad": 1e-3, "deg": _DEG,
              "degree": _DEG, "degrees": _DEG, "grd": _DEG, "rev": 2.0 * math.pi,
              "revs": 2.0 * math.pi, "turn": 2.0 * math.pi, "turns": 2.0 * math.pi},
    "angular_velocity": {"rad/s": 1.0, "rads-1": 1.0, "rads1": 1.0, "mrad/s": 1e-3,
                         "deg/s": _DEG, "degs-1": _DEG, "degs1": _DEG, "degree/s": _DEG,
                         "degrees/s": _DEG, "dps": _DEG, "rpm": 2.0 * math.pi / 60.0,
                         "rev/min": 2.0 * math.pi / 60.0, "1/min": 2.0 * math.pi / 60.0,
                         "u/min": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi,
                         "rps": 2.0 * math.pi, "hz": 2.0 * math.pi},
    "acceleration": {"m/s2": 1.0, "ms-2": 1.0, "ms2": 1.0, "mps2": 1.0, "g": _G, "gn": _G,
                     "g0": _G, "mg": 1e-3 * _G, "ft/s2": _FT, "in/s2": _IN, "cm/s2": 1e-2,
                     "mm/s2": 1e-3, "gal": 1e-2},
    "length": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "µm": 1e-6, "km": 1e3, "in": _IN,
               "inch": _IN, "ft": _FT},
    "velocity": {"m/s": 1.0, "ms-1": 1.0, "mps": 1.0, "mm/s": 1e-3, "km/h": 1 / 3.6,
                 "kph": 1 / 3.6, "kmh": 1 / 3.6, "mph": 0.44704, "ft/s": _FT, "in/s": _IN},
    "angular_acceleration": {"rad/s2": 1.0, "rads-2": 1.0, "deg/s2": _DEG},
    "time": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9,
             "min": 60.0, "h": 3600.0},
}

#: the SI unit string written for each dimension (export)
SI_UNIT = {"force": "N", "moment": "N*m", "angle": "rad", "angular_velocity": "rad/s",
           "acceleration": "m/s^2", "length": "m", "velocity": "m/s",
           "angular_acceleration": "rad/s^2", "time": "s"}

_EMPTY = {"", "-", "none", "[]", "1"}


def normalise(unit: str) -> str:
    """The lookup form of a unit string (see the module docstring)."""
    u = str(unit).strip()
    if len(u) >= 2 and u[0] in "[(" and u[-1] in "])":
        u = u[1:-1].strip()
    u = u.replace("°", "deg").replace("²", "2").replace("³", "3").replace("μ", "µ")
    u = u.replace("**", "").replace("^", "")
    u = re.sub("sec", "s", u, flags=re.IGNORECASE)
    u = re.sub(r"[\s*·.\-](?=[A-Za-zµ])", "", u)   # N*m, N·m, N-m, N.m, "N m" -> Nm
    u = re.sub(r"\s+", "", u)
    return u.lower()


def dimension_of(unit: str) -> list[str]:
    """Every dimension in which ``unit`` is a known spelling (for error messages)."""
    key = normalise(unit)
    return [d for d, table in DIMENSIONS.items() if key in table]


def si_factor(unit: str, dimension: str, *, where: str = "") -> tuple[float, bool]:
    """Factor that converts a value in ``unit`` to SI for ``dimension``.

    Returns ``(factor, assumed)``: ``assumed`` is True for an empty unit (taken as SI).

    Raises
    ------
    UnitError
        ``unit`` unknown, or of another dimension (the message names both and ``where``).
    """
    if dimension not in DIMENSIONS:
        raise ValueError(f"unknown dimension {dimension!r}")
    prefix = f"{where}: " if where else ""
    raw = str(unit).strip()
    if raw.lower() in _EMPTY:
        return 1.0, True
    key = normalise(raw)
    if raw in ("mN", "MN", "mNm", "MNm"):
        raise UnitError(f"{prefix}unit {raw!r} is not accepted for a {dimension.replace('_', ' ')} "
                        f"(milli/mega newton: rescale the channel or override its unit in the map)")
    table = DIMENSIONS[dimension]
    if key in table:
        return table[key], False
    others = [d for d in dimension_of(raw) if d != dimension]
    if others:
        kinds = " or ".join(f"a {d.replace('_', ' ')}" for d in others)
        raise UnitError(f"{prefix}unit {raw!r} is {kinds}, it cannot be a "
                        f"{dimension.replace('_', ' ')} (expected e.g. {SI_UNIT[dimension]})")
    raise UnitError(f"{prefix}unit {raw!r} is not a known {dimension.replace('_', ' ')} unit "
                    f"(known: {', '.join(sorted(table))})")
