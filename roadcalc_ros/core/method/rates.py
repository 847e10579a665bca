"""Lowest sample rates of step 1: the largest stable RK4 step of system A linearised at its
static equilibrium (:mod:`roadcalc_ros.core.numerics.stability`).

Step 1 (system A force-excited by the measured spindle loads) runs one RK4 step per sample, so
its minimum sample rate is 1 / h_max; the virtual measurement runs ``substeps`` RK4 steps per
sample of system A with tires, at least as stiff. Measured on the shipped vehicles: 136.5 Hz
(ref, var2, var3), 136.2 Hz (var1); the nonlinear model integrated with the same RK4 diverges
at 125 and 135 Hz and works at 137 and 140 Hz (test/test_failures.py).
"""
from __future__ import annotations

import numpy as np

from roadcalc_ros.core.models.vehicle import VehicleModel
from roadcalc_ros.core.numerics.stability import rk4_limit

__all__ = ["step1_limit", "step1_min_rate", "check_step1_rate"]


def step1_limit(vehicle_params: dict, speed: float = 13.9) -> dict:
    """RK4 step limit of step 1: system A at ``speed`` [m/s] in static equilibrium, spindle loads
    held at the static wheel loads. Returns ``h_max`` [s], ``min_rate`` [Hz] and the limiting
    eigenvalue."""
    model = VehicleModel(vehicle_params, target_speed=speed)
    x0 = model.initial_state(speed)
    W = np.asarray(model.static_wheel_loads(), dtype=float)
    return rk4_limit(lambda x: model.rhs(0.0, x, W), x0)


_CACHE: dict = {}


def step1_min_rate(vehicle_params: dict) -> dict:
    """:func:`step1_limit`, cached per parameter set (a Jacobian costs ~0.2 s)."""
    import json

    key = json.dumps(vehicle_params, sort_keys=True, default=str)
    if key not in _CACHE:
        _CACHE[key] = step1_limit(vehicle_params)
    return _CACHE[key]


def check_step1_rate(vehicle_params: dict, rate: float, *, where: str, what: str = "sample rate",
                     margin: float = 1.0) -> None:
    """ValueError (one line, ``where`` first) when ``rate`` [Hz] is below the lowest rate at
    which RK4 integrates system A stably (``margin`` > 1 demands more)."""
    lim = step1_min_rate(vehicle_params)
    need = lim["min_rate"] * margin
    if rate < need:
        lam = lim["eigenvalue"]
        name = vehicle_params.get("name", "the vehicle")
        raise ValueError(
            f"{where}: {what} {rate:g} Hz is below the minimum {need:.1f} Hz of {name}: RK4 of "
            f"system A is stable only for steps up to "
            f"{lim['h_max'] * 1e3:.3f} ms (stiffest mode {abs(lam) / (2 * np.pi):.0f} Hz, damping "
            f"ratio {-lam.real / abs(lam):.2f}); resample the drive to >= {np.ceil(need):.0f} Hz")
