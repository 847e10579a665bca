"""Test helpers: ideal sensor records of a drive built from its ground truth, and short drives
cut from the shipped reference (what a sensor-equipped real drive looks like, without the
measurement models of ``core.models.sensors`` - those are tested on their own)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord, OdomRecord, SensorRecords
from roadcalc_ros.core.step1 import _body_rates
from roadcalc_ros.core.vehicle import rotation_zyx

G = 9.80665


def ideal_records(t, truth, *, odom_every=10, imu_every=5, joints_every=1, imu_rpy=False,
                  sensors=("ins", "imu", "wheels")) -> SensorRecords:
    """Noise-free sensors at their own rates (sub-sampled wrench times) from a Truth."""
    pose, vel, acc = truth.chassis_pose, truth.chassis_velocity, truth.chassis_acceleration
    R = rotation_zyx(pose[:, 3:])
    w_body = _body_rates(pose[:, 3:], vel[:, 3:])
    rec = SensorRecords()
    if "ins" in sensors:
        s = slice(0, None, odom_every)
        lin = np.einsum("nji,nj->ni", R, vel[:, :3])          # R^T v
        cov = np.zeros((t.size, 36))
        cov[:, ::7] = 1e-4
        rec.odom = OdomRecord(t=t[s], position=pose[s, :3], rpy=pose[s, 3:], linear=lin[s],
                              angular=w_body[s], pose_cov=cov[s], twist_cov=cov[s])
    if "imu" in sensors or "ins" in sensors:
        s = slice(0, None, imu_every)
        f = np.einsum("nji,nj->ni", R, acc[:, :3] + np.array([0.0, 0.0, G]))
        rec.imu = ImuRecord(t=t[s], gyro=w_body[s], accel=f[s], rpy=pose[s, 3:] if imu_rpy else None)
    s = slice(0, None, joints_every)
    spin = truth.spindle_pos[:, :, 4].T - pose[:, 4:5]
    rate = truth.spindle_vel[:, :, 4].T - vel[:, 4:5]
    rec.joints = JointRecord(t=t[s], angle=spin[s], rate=rate[s])
    return rec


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


def standin_guidance(records, t, wrench, vehicle, setup="auto", *, config=None):
    """Stand-in of core.method.estimate.guidance_from_sensors for the I/O tests (same signature
    and return values; crude estimates: odometry pose interpolated, else a straight drive at
    the wheels' speed, the spin reference from the encoder angles plus the chassis pitch)."""
    from roadcalc_ros.core.step1 import Guide
    from roadcalc_ros.core.vehicle import VehicleModel

    setup = records.setup if setup == "auto" else setup
    js = records.joints
    if js is None:
        raise ValueError("joint states missing")
    if setup == "ins" and records.odom is None:
        raise ValueError("setup ins without odometry")
    R = VehicleModel(vehicle, target_speed=10.0).R_w
    rate = np.stack([np.interp(t, js.t, js.rate[:, j]) for j in range(4)], axis=1)
    ang = np.stack([np.interp(t, js.t, js.angle[:, j]) for j in range(4)], axis=1)
    v = float(np.mean(rate[:, :2] * R[:2]))
    model = VehicleModel(vehicle, target_speed=v)
    x0 = model.initial_state(float(np.mean(rate[0, :2] * R[:2])), wrench[:, 0])
    pose = np.tile(model.chassis_pose(x0), (t.size, 1))
    if setup == "ins":
        o = records.odom
        for j in range(3):
            pose[:, j] = np.interp(t, o.t, o.position[:, j])
            pose[:, 3 + j] = np.interp(t, o.t, o.rpy[:, j])
        x0[0:15] += np.tile(pose[0, :3] - x0[0:3], 5)
    else:
        pose[:, 0] = x0[0] + np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:, :2] + rate[:-1, :2]).mean(1)
                                                              * np.diff(t)))) * R[:2].mean()
    spin = ang + pose[:, 4:5]
    spin = spin - spin[0] + x0[60:64] + x0[[19, 22, 25, 28]]
    g = Guide(reference=pose, spin_reference=spin, spin_bandwidth=0.6)
    return g, {"setup": setup, "target_speed": v, "model": model, "x0": x0, "reference": pose,
               "spin_reference": spin, "summary": {"standin": 1}}
