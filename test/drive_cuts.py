"""Test helpers: short drives cut from the shipped reference drive (loads and truth), from which
the tests build sensor-equipped drives with ``core.models.sensors.simulate_sensors``."""
from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=4)
def ref_cut(bag: str, n: int):
    """First n samples of a shipped drive: (t, wrench (4, n, 6), Truth cut to n)."""
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.truth import read_truth

    d = read_drive(bag)
    _, truth = read_truth(bag)
    return d.t[:n].copy(), d.wrench_array()[:, :n].copy(), cut_truth(truth, n)


def cut_truth(truth, n):
    """A copy of a Truth with every array cut to its first n samples."""
    import copy
    out = copy.copy(truth)
    for name in ("chassis_pose", "chassis_velocity", "chassis_acceleration"):
        v = getattr(truth, name)
        if v is not None:
            setattr(out, name, v[:n])
    for name in ("spindle_pos", "spindle_vel", "spindle_acc", "road_point", "contact_point",
                 "drive_torque", "tire_state", "wheel_load", "wrench_true"):
        v = getattr(truth, name)
        if v is not None:
            setattr(out, name, v[:, :n])
    return out

