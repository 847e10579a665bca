"""Recorded chassis and wheel sensors of a real drive, as plain arrays (no ROS, no bags).

These records are the interface between the bag layer (``roadcalc_ros.io.sensors`` reads and
writes the DESIGN.md topics ``/chassis/odom``, ``/chassis/imu``, ``/spindle/joint_states``) and
the method (the sensor models that produce them from a simulated chassis, and the estimator
that turns them into step 1's guidance).  Each sensor has its own time base (its own stamps and
rate, same clock as the spindle wrenches); frames and units as DESIGN.md, section "Recorded
sensors of a real drive" (REP 103/105/145):

* :class:`OdomRecord` — INS (``nav_msgs/Odometry``): ``position`` [m] and ``rpy`` (roll, pitch,
  yaw Cardan angles, road frame ``odom``) [rad] of ``base_link`` (chassis CG unless the vehicle
  YAML mounts it elsewhere); ``linear`` / ``angular`` twist in ``base_link`` axes [m/s, rad/s];
  ``pose_cov`` / ``twist_cov`` the 6x6 covariances per message (optional).
* :class:`ImuRecord` — IMU (``sensor_msgs/Imu``, frame ``imu_link``): ``gyro`` angular velocity
  [rad/s] and ``accel`` specific force [m/s^2] (reads +9.81 on z at rest) in ``imu_link`` axes;
  ``rpy`` orientation [rad] or None when the IMU gives none (``orientation_covariance[0] = -1``).
* :class:`JointRecord` — wheel-force-transducer encoders (``sensor_msgs/JointState``):
  ``angle`` spin angle relative to the wheel carrier [rad], positive rolling forward, and
  ``rate`` [rad/s], columns in the DESIGN wheel order fl, fr, rl, rr.

:class:`SensorRecords` bundles whichever of the three a drive has.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ImuRecord", "JointRecord", "OdomRecord", "SensorRecords", "SensorRecordError"]


class SensorRecordError(ValueError):
    """A sensor record with a wrong shape, a non-finite value or non-increasing stamps."""


def _times(name: str, t) -> np.ndarray:
    t = np.ascontiguousarray(t, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise SensorRecordError(f"{name}: stamps must be a non-empty 1-D array, got shape {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise SensorRecordError(f"{name}: stamp {int(bad[0])} is not finite")
    back = np.flatnonzero(np.diff(t) <= 0.0)
    if back.size:
        k = int(back[0]) + 1
        raise SensorRecordError(f"{name}: stamps not increasing at sample {k} "
                                f"({float(t[k - 1])!r} -> {float(t[k])!r} s)")
    return t


def _cols(name: str, what: str, a, n: int, k: int, *, optional: bool = False):
    if a is None:
        if optional:
            return None
        raise SensorRecordError(f"{name}: '{what}' is missing")
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape != (n, k):
        raise SensorRecordError(f"{name}: '{what}' must have shape ({n}, {k}), got {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise SensorRecordError(f"{name}: '{what}' is not finite at sample {i}, column {j}")
    return a


@dataclass
class OdomRecord:
    t: np.ndarray                       # (n,) [s]
    position: np.ndarray                # (n, 3) [m], road frame
    rpy: np.ndarray                     # (n, 3) [rad], roll, pitch, yaw
    linear: np.ndarray                  # (n, 3) [m/s], base_link axes
    angular: np.ndarray                 # (n, 3) [rad/s], base_link axes
    pose_cov: np.ndarray | None = None  # (n, 36) row-major 6x6
    twist_cov: np.ndarray | None = None  # (n, 36)

    def __post_init__(self):
        self.t = _times("odometry", self.t)
        n = self.t.size
        self.position = _cols("odometry", "position", self.position, n, 3)
        self.rpy = _cols("odometry", "rpy", self.rpy, n, 3)
        self.linear = _cols("odometry", "linear", self.linear, n, 3)
        self.angular = _cols("odometry", "angular", self.angular, n, 3)
        self.pose_cov = _cols("odometry", "pose_cov", self.pose_cov, n, 36, optional=True)
        self.twist_cov = _cols("odometry", "twist_cov", self.twist_cov, n, 36, optional=True)


@dataclass
class ImuRecord:
    t: np.ndarray                       # (n,) [s]
    gyro: np.ndarray                    # (n, 3) [rad/s], imu_link axes
    accel: np.ndarray                   # (n, 3) [m/s^2] specific force, imu_link axes
    rpy: np.ndarray | None = None       # (n, 3) [rad] or None (no orientation)

    def __post_init__(self):
        self.t = _times("imu", self.t)
        n = self.t.size
        self.gyro = _cols("imu", "gyro", self.gyro, n, 3)
        self.accel = _cols("imu", "accel", self.accel, n, 3)
        self.rpy = _cols("imu", "rpy", self.rpy, n, 3, optional=True)


@dataclass
class JointRecord:
    t: np.ndarray                       # (n,) [s]
    angle: np.ndarray                   # (n, 4) [rad], fl fr rl rr
    rate: np.ndarray                    # (n, 4) [rad/s]

    def __post_init__(self):
        self.t = _times("joint states", self.t)
        n = self.t.size
        self.angle = _cols("joint states", "angle", self.angle, n, 4)
        self.rate = _cols("joint states", "rate", self.rate, n, 4)


@dataclass
class SensorRecords:
    """Whatever chassis/wheel sensors a drive holds (each None when absent)."""
    odom: OdomRecord | None = None
    imu: ImuRecord | None = None
    joints: JointRecord | None = None
    meta: dict = field(default_factory=dict)   # e.g. imu mounting, error model, seeds

    @property
    def setup(self) -> str:
        """The richest sensor set-up present: 'ins' (odometry), 'imu', 'wheels' or 'none'."""
        if self.odom is not None:
            return "ins"
        if self.imu is not None:
            return "imu"
        if self.joints is not None:
            return "wheels"
        return "none"
