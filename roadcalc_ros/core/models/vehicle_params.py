"""Parameters of system A, the 3-D vehicle model up to the spindles (paper §3.2, "VehicleRef").

The parameter dict is the merged content of a ``config/vehicles/*.yaml`` file (the io layer resolves
``base:`` overlays); :meth:`VehicleParams.from_dict` validates it and raises ``ValueError`` naming
the offending key.  Layout (all SI)::

    name: VehicleRef                 # optional
    chassis:  {mass, inertia[3], cg_height, cg_to_front_axle, wheelbase}
    gravity:  9.81                   # optional
    aero:     {drag_area, air_density}            # optional, default no drag
    axles:
      front: {track, unsprung_mass, carrier_inertia[3], wheel_spin_inertia, wheel_radius,
              spring_rate, spring_preload, damper_compression, damper_rebound,
              bump_stop_clearance, rebound_stop_clearance, stop_linear, stop_cubic,
              antiroll_rate, bushing_stiffness[5], bushing_damping[5]}
      rear:  {...same keys...}
    driver:   {kp, ki, torque_limit}

``bushing_*`` are ordered [x, y, rx, ry, rz] in chassis axes (the z direction is the suspension).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["AxleParams", "VehicleParams", "WHEELS"]

WHEELS = ("fl", "fr", "rl", "rr")

_AXLE_SCALARS = (
    "track",                  # m, lateral distance of the wheel centres
    "unsprung_mass",          # kg, wheel carrier + wheel, per wheel
    "wheel_spin_inertia",     # kg m^2, wheel + tire about the spin axis
    "wheel_radius",           # m, wheel-centre height over the road at design position
    "spring_rate",            # N/m, suspension spring wheel rate
    "spring_preload",         # N, spring force at design position (carries the sprung mass)
    "damper_compression",     # N s/m, damper wheel rate in bump (compression)
    "damper_rebound",         # N s/m, damper wheel rate in rebound (extension)
    "bump_stop_clearance",    # m, travel in bump before the bump stop engages
    "rebound_stop_clearance", # m, travel in rebound before the rebound stop engages
    "stop_linear",            # N/m, linear term of the progressive stop force
    "stop_cubic",             # N/m^3, cubic term of the progressive stop force
    "antiroll_rate",          # N/m, anti-roll bar rate per unit left-right travel difference
)
_AXLE_VECTORS = {
    "carrier_inertia": 3,     # kg m^2, carrier incl. the wheel's non-spin part [Ixx, Iyy, Izz]
    "bushing_stiffness": 5,   # [N/m, N/m, N m/rad, N m/rad, N m/rad] for [x, y, rx, ry, rz]
    "bushing_damping": 5,     # [N s/m, N s/m, N m s/rad, ...] for [x, y, rx, ry, rz]
}
# keys that may be zero (dampers, stops, bars, preload, ...); all others must be > 0
_AXLE_NONNEG = {"spring_preload", "damper_compression", "damper_rebound", "stop_linear",
                "stop_cubic", "antiroll_rate", "bushing_damping"}


def _num(d, key, where, *, positive=True, nonneg=False, default=None):
    if key not in d:
        if default is not None:
            return float(default)
        raise ValueError(f"vehicle parameters: missing key '{where}{key}'")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"vehicle parameters: '{where}{key}' must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"vehicle parameters: '{where}{key}' must be finite, got {v!r}")
    if positive and not nonneg and v <= 0.0:
        raise ValueError(f"vehicle parameters: '{where}{key}' must be > 0, got {v!r}")
    if nonneg and v < 0.0:
        raise ValueError(f"vehicle parameters: '{where}{key}' must be >= 0, got {v!r}")
    return v


def _vec(d, key, where, n, *, nonneg=False):
    if key not in d:
        raise ValueError(f"vehicle parameters: missing key '{where}{key}'")
    v = d[key]
    if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != n:
        raise ValueError(f"vehicle parameters: '{where}{key}' must be a list of {n} numbers, "
                         f"got {v!r}")
    out = np.empty(n)
    for i, vi in enumerate(v):
        if isinstance(vi, bool) or not isinstance(vi, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(vi)):
            raise ValueError(f"vehicle parameters: '{where}{key}[{i}]' must be a finite number, "
                             f"got {vi!r}")
        if (vi < 0.0) if nonneg else (vi <= 0.0):
            raise ValueError(f"vehicle parameters: '{where}{key}[{i}]' must be "
                             f"{'>= 0' if nonneg else '> 0'}, got {vi!r}")
        out[i] = float(vi)
    return out


def _check_keys(d, allowed, where):
    if not isinstance(d, dict):
        raise ValueError(f"vehicle parameters: '{where.rstrip('.') or 'root'}' must be a mapping, "
                         f"got {type(d).__name__}")
    for k in d:
        if k not in allowed:
            raise ValueError(f"vehicle parameters: unknown key '{where}{k}' "
                             f"(allowed: {', '.join(sorted(allowed))})")


@dataclass(frozen=True)
class AxleParams:
    """Per-axle suspension and wheel parameters (both wheels of an axle are equal)."""
    track: float
    unsprung_mass: float
    carrier_inertia: np.ndarray
    wheel_spin_inertia: float
    wheel_radius: float
    spring_rate: float
    spring_preload: float
    damper_compression: float
    damper_rebound: float
    bump_stop_clearance: float
    rebound_stop_clearance: float
    stop_linear: float
    stop_cubic: float
    antiroll_rate: float
    bushing_stiffness: np.ndarray
    bushing_damping: np.ndarray

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "AxleParams":
        _check_keys(d, set(_AXLE_SCALARS) | set(_AXLE_VECTORS), where)
        kw = {}
        for k in _AXLE_SCALARS:
            kw[k] = _num(d, k, where, nonneg=k in _AXLE_NONNEG)
        for k, n in _AXLE_VECTORS.items():
            kw[k] = _vec(d, k, where, n, nonneg=k in _AXLE_NONNEG)
        return cls(**kw)


@dataclass(frozen=True)
class VehicleParams:
    """Validated parameters of system A (see the module docstring for the dict layout).

    Attributes
    ----------
    name : str
    chassis_mass : float            # kg, sprung mass
    chassis_inertia : ndarray (3,)  # kg m^2, principal [Ixx, Iyy, Izz] about the CG
    cg_height, cg_to_front_axle, wheelbase : float   # m
    gravity : float                 # m/s^2
    drag_area, air_density : float  # m^2, kg/m^3
    front, rear : AxleParams
    kp : float                      # N m / (m/s), driver P gain (total rear drive torque)
    ki : float                      # N m / m, driver I gain
    torque_limit : float            # N m, limit of the total rear drive torque
    """
    name: str
    chassis_mass: float
    chassis_inertia: np.ndarray
    cg_height: float
    cg_to_front_axle: float
    wheelbase: float
    gravity: float
    drag_area: float
    air_density: float
    front: AxleParams
    rear: AxleParams
    kp: float
    ki: float
    torque_limit: float
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> "VehicleParams":
        """Validate a merged vehicle dict; raise ``ValueError`` naming the bad key."""
        _check_keys(d, {"name", "base", "description", "chassis", "gravity", "aero", "axles",
                        "driver", "sources",
                        "imu", "odom"}, "")   # imu/odom: sensor mounting (core.models.sensors)
        for k in ("chassis", "axles", "driver"):
            if k not in d:
                raise ValueError(f"vehicle parameters: missing key '{k}'")
        ch = d["chassis"]
        _check_keys(ch, {"mass", "inertia", "cg_height", "cg_to_front_axle", "wheelbase"},
                    "chassis.")
        ax = d["axles"]
        _check_keys(ax, {"front", "rear"}, "axles.")
        for k in ("front", "rear"):
            if k not in ax:
                raise ValueError(f"vehicle parameters: missing key 'axles.{k}'")
        aero = d.get("aero", {}) or {}
        _check_keys(aero, {"drag_area", "air_density"}, "aero.")
        dr = d["driver"]
        _check_keys(dr, {"kp", "ki", "torque_limit"}, "driver.")
        name = d.get("name", "vehicle")
        if not isinstance(name, str):
            raise ValueError(f"vehicle parameters: 'name' must be a string, got {name!r}")
        p = cls(
            name=name,
            chassis_mass=_num(ch, "mass", "chassis."),
            chassis_inertia=_vec(ch, "inertia", "chassis.", 3),
            cg_height=_num(ch, "cg_height", "chassis."),
            cg_to_front_axle=_num(ch, "cg_to_front_axle", "chassis."),
            wheelbase=_num(ch, "wheelbase", "chassis."),
            gravity=_num(d, "gravity", "", nonneg=True, default=9.81),
            drag_area=_num(aero, "drag_area", "aero.", nonneg=True, default=0.0),
            air_density=_num(aero, "air_density", "aero.", nonneg=True, default=1.2),
            front=AxleParams.from_dict(ax["front"], "axles.front."),
            rear=AxleParams.from_dict(ax["rear"], "axles.rear."),
            kp=_num(dr, "kp", "driver.", nonneg=True),
            ki=_num(dr, "ki", "driver.", nonneg=True),
            torque_limit=_num(dr, "torque_limit", "driver.", nonneg=True),
        )
        if p.cg_to_front_axle >= p.wheelbase:
            raise ValueError("vehicle parameters: 'chassis.cg_to_front_axle' must be smaller than "
                             f"'chassis.wheelbase' ({p.cg_to_front_axle} >= {p.wheelbase})")
        for axn in ("front", "rear"):
            a = getattr(p, axn)
            if a.wheel_radius >= p.cg_height:
                raise ValueError(f"vehicle parameters: 'axles.{axn}.wheel_radius' must be below "
                                 f"'chassis.cg_height' ({a.wheel_radius} >= {p.cg_height})")
        return p

    def to_dict(self) -> dict:
        """Inverse of :meth:`from_dict` (plain Python types)."""
        def axd(a: AxleParams):
            out = {k: getattr(a, k) for k in _AXLE_SCALARS}
            out.update({k: [float(v) for v in getattr(a, k)] for k in _AXLE_VECTORS})
            return out
        return {
            "name": self.name,
            "chassis": {"mass": self.chassis_mass,
                        "inertia": [float(v) for v in self.chassis_inertia],
                        "cg_height": self.cg_height, "cg_to_front_axle": self.cg_to_front_axle,
                        "wheelbase": self.wheelbase},
            "gravity": self.gravity,
            "aero": {"drag_area": self.drag_area, "air_density": self.air_density},
            "axles": {"front": axd(self.front), "rear": axd(self.rear)},
            "driver": {"kp": self.kp, "ki": self.ki, "torque_limit": self.torque_limit},
        }

    def axle(self, j: int) -> AxleParams:
        """Axle of wheel index j (0 fl, 1 fr, 2 rl, 3 rr)."""
        return self.front if j < 2 else self.rear

    @property
    def total_mass(self) -> float:
        """kg, chassis + four unsprung masses."""
        return self.chassis_mass + 2.0 * (self.front.unsprung_mass + self.rear.unsprung_mass)
