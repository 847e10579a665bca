"""Inputs of the two-step procedure from files: configuration and what step 1 assumes known.

Shared by ``roadcalc invert`` / ``roadcalc run`` and the nodes, so all build the same
:class:`~roadcalc_ros.core.method.twostep.TwoStepConfig` and
:class:`~roadcalc_ros.core.method.twostep.Step1Reference`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from roadcalc_ros.core.method.twostep import Step1Reference, TwoStepConfig
from roadcalc_ros.io.bags import BagError
from roadcalc_ros.io.config import load_surrogate, load_vehicle

__all__ = ["load_two_step_config", "load_reference", "reference_from_truth"]


def load_two_step_config(vehicle: str = "ref", surrogate: str | None = None, *,
                         target_speed: float | None = None) -> TwoStepConfig:
    """TwoStepConfig from a vehicle (name or YAML path) and a surrogate YAML (None: shipped)."""
    veh = load_vehicle(vehicle)
    return TwoStepConfig(vehicle=veh, surrogate=load_surrogate(surrogate), target_speed=target_speed,
                         vehicle_name=str(veh.get("name", vehicle)))


def load_reference(path: str | Path) -> Step1Reference | None:
    """Step-1 reference (chassis motion, spindle motion, drive torque, target speed) from the
    ``/truth/...`` topics of a virtual measurement; None when the bag has no chassis truth.
    """
    from roadcalc_ros.io.truth import CHASSIS_TOPIC, bag_topics, read_truth

    topics = bag_topics(path)
    if CHASSIS_TOPIC not in topics:
        return None
    t, truth = read_truth(path, parts=["chassis", "state", "drive_torque"])
    if truth.chassis_pose is None or truth.chassis_velocity is None:
        raise BagError(f"{path}: {CHASSIS_TOPIC} present but incomplete")
    return reference_from_truth(t, truth)


def reference_from_truth(t, truth) -> Step1Reference:
    """Step-1 reference from an already read :class:`roadcalc_ros.io.truth.Truth` (chassis,
    spindle motion, drive torque; target speed from its info)."""
    info = truth.info or {}
    speed = info.get("target_speed")
    if speed is None and info.get("speed_kmh") is not None:
        speed = float(info["speed_kmh"]) / 3.6
    drive = None if truth.drive_torque is None else np.sum(truth.drive_torque, axis=0)
    return Step1Reference(t=t, chassis_pose=truth.chassis_pose, chassis_velocity=truth.chassis_velocity,
                          spindle_pos=truth.spindle_pos, spindle_vel=truth.spindle_vel,
                          drive_torque=drive, target_speed=speed)
