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

__all__ = ["ImuRecord", "JointRecord", "OdomRecord", "SensorRecords", "SensorRecordError",
           "DEFAULT_ERROR_MODEL", "SENSOR_KINDS", "SensorMount", "sensor_error_model",
           "body_rates", "body_rates_dot", "cardan_from_matrix", "imu_kinematics",
           "odom_kinematics", "sensors_from_state", "sensors_from_truth", "gauss_markov",
           "simulate_sensors"]


class SensorRecordError(ValueError):
    """A sensor record with a wrong shape, a non-finite value or non-increasing stamps."""


def _times(name: str, t) -> np.ndarray:
    t = np.ascontiguousarray(t, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise SensorRecordError(f"{name}: stamps must be a non-empty 1-D array, got shape {t.shape}")
    # (the index searches only when something is wrong: a live stream builds small records
    # per window, issue 12)
    if not np.isfinite(t).all():
        bad = np.flatnonzero(~np.isfinite(t))
        raise SensorRecordError(f"{name}: stamp {int(bad[0])} is not finite")
    if t.size > 1 and not (t[1:] > t[:-1]).all():
        back = np.flatnonzero(np.diff(t) <= 0.0)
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
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))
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


# ============================================================================ measurement models
#
# The sensors' measurement equations from system-A states or from the ground-truth arrays of a
# virtual measurement (``roadcalc_ros.io.truth.Truth``), and a seeded error model.  Conventions
# (REP 103 / 145): chassis axes x forward, y left, z up; R = Rz(yaw) Ry(pitch) Rx(roll) maps
# chassis to road axes; gravity is (0, 0, -g) in the road frame, so an accelerometer at rest reads
# the specific force f = R^T (a - g_vec) = +g on z.
#
# * IMU at ``r`` (chassis axes, from the CG), its frame ``imu_link`` rotated by ``R_m`` (rpy) from
#   the chassis axes:  gyro = R_m^T w,  accel = R_m^T (R^T (a_cg + g e_z) + w' x r + w x (w x r)),
#   w the chassis body angular velocity, w' its derivative, a_cg the CG's road-frame acceleration.
# * INS (``base_link`` at ``r_o`` from the CG, chassis axes): position p_cg + R r_o, rpy = chassis
#   Cardan angles, linear twist R^T v_cg + w x r_o, angular twist w (base_link axes).
# * Encoders: wheel spin angle relative to the carrier (system-A state alpha, its rate Omega).
#   From truth arrays (which hold the spindle ry = carrier pitch + spin angle, not the carrier
#   pitch itself) the carrier pitch is taken as chassis pitch + quasi-static bushing wind-up
#   -share T / k_ry (as ``step1.state_from_truth``); what that leaves out is the carrier's dynamic
#   pitch wind-up, of the order (My fluctuation / k_ry) ~ 1e-4..1e-3 rad, below one count of the
#   default 4096-count encoder (1.5e-3 rad).
#
# Error model (``config/sensors.yaml`` = :data:`DEFAULT_ERROR_MODEL`), per sensor its own rate
# [Hz] (samples at t0 + k / rate of the true motion) and time offset [s] (stamp = true sampling
# time + offset).  Random numbers come from their own generator,
# ``numpy.random.Generator(PCG64(SeedSequence([seed, 0x5E45])))`` with one spawned child stream per
# sensor (ins, imu, wheels): the loads of a virtual measurement are bit-identical with and without
# sensors, and enabling one sensor does not change another's errors.
#
# * white noise given as a ONE-SIDED noise density N [unit/sqrt(Hz)] (PSD N^2 over 0..rate/2):
#   sample standard deviation N sqrt(rate / 2); its Allan deviation is N / sqrt(2 tau);
# * constant bias per axis and drive, drawn N(0, bias^2);
# * bias instability: first-order Gauss-Markov process, stationary std ``bias_instability``,
#   correlation time ``bias_time``: b_k = phi b_{k-1} + s sqrt(1 - phi^2) w_k, phi = exp(-dt/T),
#   started from its stationary distribution;
# * INS: white position / attitude / velocity / angular-rate noise (std per sample) plus a
#   Gauss-Markov wander of position (~1 cm) and attitude;
# * encoders: angle rounded to the nearest of ``resolution`` counts per revolution
#   (|error| <= pi / resolution), rate = central difference of the quantised angle over the
#   stamps (one-sided at the ends).

import math as _math

#: default error model (the values of config/sensors.yaml)
DEFAULT_ERROR_MODEL = {
    "ins": {
        "rate": 100.0, "time_offset": 0.0,
        "position_noise": 0.002, "position_wander": 0.01, "position_wander_time": 30.0,
        "attitude_noise": 2.0e-4, "attitude_wander": 5.0e-4, "attitude_wander_time": 30.0,
        "velocity_noise": 0.01, "angular_noise": 1.0e-3,
    },
    "imu": {
        "rate": 200.0, "time_offset": 0.0,
        "gyro_noise_density": 3.5e-5, "gyro_bias": 1.0e-4,
        "gyro_bias_instability": 1.0e-5, "gyro_bias_time": 100.0,
        "accel_noise_density": 6.0e-4, "accel_bias": 0.01,
        "accel_bias_instability": 2.0e-4, "accel_bias_time": 100.0,
    },
    "wheels": {"rate": 1000.0, "time_offset": 0.0, "resolution": 4096},
}
SENSOR_KINDS = ("ins", "imu", "wheels")
_POSITIVE_KEYS = {"rate", "position_wander_time", "attitude_wander_time", "gyro_bias_time",
                  "accel_bias_time", "resolution"}


def sensor_error_model(config=None) -> dict:
    """The error model: :data:`DEFAULT_ERROR_MODEL` overlaid with ``config`` (validated).

    Parameters
    ----------
    config : dict or None
        ``{"ins": {...}, "imu": {...}, "wheels": {...}}`` with any subset of the default keys.

    Returns
    -------
    dict
        Complete, validated copy (floats; ``resolution`` int).  ValueError names a bad key.
    """
    out = {k: dict(v) for k, v in DEFAULT_ERROR_MODEL.items()}
    if config is None:
        return out
    if not isinstance(config, dict):
        raise ValueError(f"sensor error model: must be a mapping, got {type(config).__name__}")
    for kind, block in config.items():
        if kind not in out:
            raise ValueError(f"sensor error model: unknown sensor '{kind}' "
                             f"(allowed: {', '.join(SENSOR_KINDS)})")
        if not isinstance(block, dict):
            raise ValueError(f"sensor error model: '{kind}' must be a mapping")
        for key, val in block.items():
            if key not in out[kind]:
                raise ValueError(f"sensor error model: unknown key '{kind}.{key}' "
                                 f"(allowed: {', '.join(sorted(out[kind]))})")
            if isinstance(val, bool) or not isinstance(val, (int, float)) \
                    or not _math.isfinite(val):
                raise ValueError(f"sensor error model: '{kind}.{key}' must be a finite number, "
                                 f"got {val!r}")
            if key == "time_offset":
                pass
            elif key in _POSITIVE_KEYS and val <= 0:
                raise ValueError(f"sensor error model: '{kind}.{key}' must be > 0, got {val!r}")
            elif val < 0:
                raise ValueError(f"sensor error model: '{kind}.{key}' must be >= 0, got {val!r}")
            if key == "resolution":
                if int(val) != val:
                    raise ValueError(f"sensor error model: '{kind}.resolution' must be an "
                                     f"integer (counts per revolution), got {val!r}")
                val = int(val)
            else:
                val = float(val)
            out[kind][key] = val
    return out


@dataclass(frozen=True)
class SensorMount:
    """Where the chassis sensors sit (chassis axes, from the CG) [m, rad].

    ``imu_position`` / ``imu_rpy``: the IMU (``imu_link``), vehicle YAML ``imu: {position, rpy}``;
    ``odom_position``: the INS's ``base_link`` point, vehicle YAML ``odom: {position}``
    (DESIGN.md: both at the CG with chassis axes unless the vehicle YAML says otherwise).
    """
    imu_position: tuple = (0.0, 0.0, 0.0)
    imu_rpy: tuple = (0.0, 0.0, 0.0)
    odom_position: tuple = (0.0, 0.0, 0.0)

    @classmethod
    def from_vehicle(cls, vehicle) -> "SensorMount":
        """From a merged vehicle dict (keys ``imu``, ``odom``; absent: at the CG)."""
        vehicle = vehicle or {}
        kw = {}
        for key, allowed in (("imu", ("position", "rpy")), ("odom", ("position",))):
            block = vehicle.get(key)
            if block is None:
                continue
            if not isinstance(block, dict):
                raise ValueError(f"vehicle parameters: '{key}' must be a mapping with "
                                 f"{' and '.join(allowed)}")
            for k, v in block.items():
                if k not in allowed:
                    raise ValueError(f"vehicle parameters: unknown key '{key}.{k}' "
                                     f"(allowed: {', '.join(allowed)})")
                try:
                    a = np.asarray(v, dtype=float)
                except (TypeError, ValueError):
                    a = np.empty(0)
                if a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise ValueError(f"vehicle parameters: '{key}.{k}' must be 3 finite "
                                     f"numbers, got {v!r}")
                kw[f"{key}_{k}"] = tuple(float(x) for x in a)
        return cls(**kw)

    def as_dict(self) -> dict:
        return {"imu": {"position": list(self.imu_position), "rpy": list(self.imu_rpy)},
                "odom": {"position": list(self.odom_position)}}


def _rot(eta):
    from roadcalc_ros.core.models.vehicle import rotation_zyx
    return rotation_zyx(np.asarray(eta, dtype=float))


def _cross(a, b):
    return np.cross(a, b)


def body_rates(eta, eta_dot):
    """Chassis body angular velocity (..., 3) from ZYX Cardan angles and their rates.

    w = [phi' - psi' s(theta), theta' c(phi) + psi' c(theta) s(phi),
    -theta' s(phi) + psi' c(theta) c(phi)] (inverse of ``vehicle.euler_rates``).
    """
    eta, eta_dot = np.asarray(eta, dtype=float), np.asarray(eta_dot, dtype=float)
    f, t = eta[..., 0], eta[..., 1]
    fd, td, pd = eta_dot[..., 0], eta_dot[..., 1], eta_dot[..., 2]
    sf, cf, st, ct = np.sin(f), np.cos(f), np.sin(t), np.cos(t)
    return np.stack((fd - pd * st, td * cf + pd * ct * sf, -td * sf + pd * ct * cf), axis=-1)


def body_rates_dot(eta, eta_dot, eta_ddot):
    """Time derivative (..., 3) of :func:`body_rates` (inverse of ``euler_accelerations``)."""
    eta, eta_dot = np.asarray(eta, dtype=float), np.asarray(eta_dot, dtype=float)
    eta_ddot = np.asarray(eta_ddot, dtype=float)
    f, t = eta[..., 0], eta[..., 1]
    fd, td, pd = eta_dot[..., 0], eta_dot[..., 1], eta_dot[..., 2]
    fdd, tdd, pdd = eta_ddot[..., 0], eta_ddot[..., 1], eta_ddot[..., 2]
    sf, cf, st, ct = np.sin(f), np.cos(f), np.sin(t), np.cos(t)
    return np.stack((
        fdd - pdd * st - pd * td * ct,
        tdd * cf - td * fd * sf + pdd * ct * sf - pd * td * st * sf + pd * fd * ct * cf,
        -tdd * sf - td * fd * cf + pdd * ct * cf - pd * td * st * cf - pd * fd * ct * sf),
        axis=-1)


def cardan_from_matrix(R):
    """ZYX Cardan angles (..., 3) [roll, pitch, yaw] of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    return np.stack((np.arctan2(R[..., 2, 1], R[..., 2, 2]),
                     np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0)),
                     np.arctan2(R[..., 1, 0], R[..., 0, 0])), axis=-1)


def _mount(mount):
    if mount is None:
        return SensorMount()
    if isinstance(mount, SensorMount):
        return mount
    if isinstance(mount, dict):
        return SensorMount.from_vehicle(mount)
    raise ValueError(f"sensor mount must be a SensorMount or a vehicle dict, got "
                     f"{type(mount).__name__}")


def imu_kinematics(eta, w, w_dot, a_cg, mount=None, gravity=9.81):
    """IMU measurement equations (noise-free) from the chassis motion.

    Parameters
    ----------
    eta : (n, 3) chassis Cardan angles [rad]
    w, w_dot : (n, 3) chassis body angular velocity [rad/s] and its derivative [rad/s^2]
    a_cg : (n, 3) road-frame acceleration of the chassis CG [m/s^2]
    mount : SensorMount or vehicle dict, optional (default: at the CG, chassis axes)
    gravity : float [m/s^2]

    Returns
    -------
    gyro, accel, rpy : (n, 3) angular velocity and specific force in ``imu_link`` axes, and the
        Cardan angles of ``imu_link`` in the road frame.
    """
    m = _mount(mount)
    R = _rot(eta)
    Rm = _rot(m.imu_rpy)
    r = np.asarray(m.imu_position, dtype=float)
    w = np.asarray(w, dtype=float)
    a = np.asarray(a_cg, dtype=float) + np.array([0.0, 0.0, gravity])
    f_body = np.einsum("...ji,...j->...i", R, a) + _cross(w_dot, r) + _cross(w, _cross(w, r))
    gyro = w @ Rm            # Rm^T w for row vectors
    accel = f_body @ Rm
    rpy = cardan_from_matrix(R @ Rm)
    return gyro, accel, rpy


def odom_kinematics(pose, v_cg, w, mount=None):
    """INS measurement equations (noise-free): position, rpy, linear and angular twist of
    ``base_link`` (see module section above); pose (n, 6), v_cg (n, 3) road frame, w (n, 3)."""
    m = _mount(mount)
    pose = np.asarray(pose, dtype=float)
    R = _rot(pose[:, 3:])
    ro = np.asarray(m.odom_position, dtype=float)
    pos = pose[:, :3] + R @ ro
    lin = np.einsum("...ji,...j->...i", R, np.asarray(v_cg, dtype=float)) + _cross(w, ro)
    return pos, pose[:, 3:].copy(), lin, np.asarray(w, dtype=float).copy()


def sensors_from_state(model, x, xdot, mount=None):
    """Noise-free sensor values from system-A states (n, 69) and their derivatives.

    Returns a dict with ``gyro, accel, imu_rpy`` (IMU), ``position, rpy, linear, angular``
    (INS) and ``angle, rate`` (encoders: the wheel spin relative to the carrier, x[60:64],
    x[64:68]), each (n, 3) or (n, 4).
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    xd = np.atleast_2d(np.asarray(xdot, dtype=float))
    eta, w, wd = x[:, 15:18], x[:, 45:48], xd[:, 45:48]
    gyro, accel, irpy = imu_kinematics(eta, w, wd, xd[:, 30:33], mount, model.g)
    pose = np.concatenate((x[:, 0:3], eta), axis=1)
    pos, rpy, lin, ang = odom_kinematics(pose, x[:, 30:33], w, mount)
    return dict(gyro=gyro, accel=accel, imu_rpy=irpy, position=pos, rpy=rpy, linear=lin,
                angular=ang, angle=x[:, 60:64].copy(), rate=x[:, 64:68].copy())


def _carrier_params(vehicle):
    """(share (4,), k_ry (4,)) of a vehicle dict / VehicleModel / None (defaults of ref.yaml)."""
    from roadcalc_ros.core.models.vehicle import VehicleModel
    if vehicle is None:
        return np.array([0.0, 0.0, 0.5, 0.5]), np.full(4, 5.0e4)
    model = vehicle if isinstance(vehicle, VehicleModel) else \
        VehicleModel({k: v for k, v in vehicle.items() if k not in ("imu", "odom")},
                     target_speed=0.0)
    return model.drive_share.copy(), model.k_rot[:, 1].copy()


def sensors_from_truth(chassis_pose, chassis_velocity, chassis_acceleration, spindle_pos,
                       spindle_vel, drive_torque=None, *, vehicle=None, mount=None,
                       gravity=None):
    """Noise-free sensor values at the truth samples (arrays of ``io.truth.Truth``).

    Parameters
    ----------
    chassis_pose, chassis_velocity, chassis_acceleration : (n, 6)
        CG pose [x, y, z, roll, pitch, yaw] and its 1st, 2nd time derivatives.
    spindle_pos, spindle_vel : (4, n, 6)
        Spindle motion (ry = carrier pitch + spin angle) and its rate.
    drive_torque : (4, n) per wheel, (n,) total, or None (0)
        For the carriers' bushing wind-up.
    vehicle : dict or VehicleModel, optional
        Drive shares, bushing k_ry, gravity and (dict) the sensor mounting.
    mount : SensorMount, optional
        Overrides the vehicle dict's mounting.

    Returns
    -------
    dict as :func:`sensors_from_state`.
    """
    pose = np.asarray(chassis_pose, dtype=float)
    vel = np.asarray(chassis_velocity, dtype=float)
    acc = np.asarray(chassis_acceleration, dtype=float)
    n = pose.shape[0]
    for name, a in (("chassis_pose", pose), ("chassis_velocity", vel),
                    ("chassis_acceleration", acc)):
        if a.shape != (n, 6) or not np.all(np.isfinite(a)):
            raise ValueError(f"sensors_from_truth: '{name}' must be finite of shape ({n}, 6), "
                             f"got {a.shape}")
    sp = np.asarray(spindle_pos, dtype=float)
    sv = np.asarray(spindle_vel, dtype=float)
    for name, a in (("spindle_pos", sp), ("spindle_vel", sv)):
        if a.shape != (4, n, 6) or not np.all(np.isfinite(a)):
            raise ValueError(f"sensors_from_truth: '{name}' must be finite of shape (4, {n}, 6),"
                             f" got {a.shape}")
    if mount is None:
        mount = SensorMount.from_vehicle(vehicle) if isinstance(vehicle, dict) else SensorMount()
    if gravity is None:
        if isinstance(vehicle, dict):
            gravity = float(vehicle.get("gravity", 9.81))
        elif vehicle is not None:
            gravity = float(vehicle.g)
        else:
            gravity = 9.81
    share, k_ry = _carrier_params(vehicle)
    if drive_torque is None:
        T = np.zeros((4, n))
    else:
        T = np.asarray(drive_torque, dtype=float)
        if T.shape == (n,):
            T = share[:, None] * T[None, :]
        if T.shape != (4, n):
            raise ValueError(f"sensors_from_truth: 'drive_torque' must have shape (4, {n}) or "
                             f"({n},), got {T.shape}")
    eta, etad, etadd = pose[:, 3:], vel[:, 3:], acc[:, 3:]
    w = body_rates(eta, etad)
    wd = body_rates_dot(eta, etad, etadd)
    gyro, accel, irpy = imu_kinematics(eta, w, wd, acc[:, :3], mount, gravity)
    pos, rpy, lin, ang = odom_kinematics(pose, vel[:, :3], w, mount)
    # carrier pitch = chassis pitch + wind-up; the wheel applies -T to its carrier (module text)
    carrier_pitch = pose[None, :, 4] - T / k_ry[:, None]
    angle = (sp[:, :, 4] - carrier_pitch).T
    rate = (sv[:, :, 4] - vel[None, :, 4]).T
    return dict(gyro=gyro, accel=accel, imu_rpy=irpy, position=pos, rpy=rpy, linear=lin,
                angular=ang, angle=np.ascontiguousarray(angle), rate=np.ascontiguousarray(rate))


def _sample_grid(t, rate, time_offset):
    """Indices or interpolation of the truth grid t at a sensor's rate: (true times, stamps,
    index array or None, interpolation weights)."""
    t = np.asarray(t, dtype=float)
    h = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 1.0
    stride = 1.0 / (rate * h)
    if t.size > 1 and abs(stride - round(stride)) < 1e-9 * stride and round(stride) >= 1:
        idx = np.arange(0, t.size, int(round(stride)))
        ts = t[idx]
        return ts, ts + time_offset, idx, None
    m = int(np.floor((t[-1] - t[0]) * rate * (1 + 1e-12))) + 1
    ts = t[0] + np.arange(m) / rate
    j = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 2)
    wgt = (ts - t[j]) / (t[j + 1] - t[j])
    return ts, ts + time_offset, j, wgt


def _take(a, idx, wgt, axis=0):
    a = np.asarray(a)
    if wgt is None:
        return np.take(a, idx, axis=axis)
    a0, a1 = np.take(a, idx, axis=axis), np.take(a, idx + 1, axis=axis)
    shape = [1] * a.ndim
    shape[axis] = -1
    return a0 + (a1 - a0) * wgt.reshape(shape)


def gauss_markov(rng, n, dt, sigma, tau, width=3):
    """Stationary first-order Gauss-Markov process (n, width): std ``sigma``, correlation time
    ``tau`` (see the error model above); zeros when sigma = 0."""
    if sigma <= 0.0:
        return np.zeros((n, width))
    from scipy.signal import lfilter
    phi = _math.exp(-dt / tau)
    w = rng.standard_normal((n, width))
    x0 = sigma * rng.standard_normal(width)
    drive = sigma * _math.sqrt(1.0 - phi * phi) * w
    drive[0] = x0                       # x_0 from the stationary distribution
    return lfilter([1.0], [1.0, -phi], drive, axis=0)


def _noise_rngs(seed):
    ss = np.random.SeedSequence([int(seed), 0x5E45])
    return {k: np.random.Generator(np.random.PCG64(c)) for k, c in zip(SENSOR_KINDS,
                                                                         ss.spawn(3))}


def _diag_cov(var6, n):
    c = np.zeros((n, 36))
    for i, v in enumerate(var6):
        c[:, 7 * i] = v
    return c


def simulate_sensors(t, chassis_pose, chassis_velocity, chassis_acceleration, spindle_pos,
                     spindle_vel, drive_torque=None, *, vehicle=None, config=None, seed=0,
                     sensors=SENSOR_KINDS, mount=None) -> SensorRecords:
    """Recorded sensors of a drive from its ground truth (no re-simulation).

    Parameters
    ----------
    t : (n,) uniform truth sample times [s]
    chassis_pose, chassis_velocity, chassis_acceleration, spindle_pos, spindle_vel, drive_torque
        As :func:`sensors_from_truth` (the arrays of ``io.truth.Truth``).
    vehicle : dict or VehicleModel, optional
        Vehicle (mounting from its ``imu`` / ``odom`` keys, drive shares, bushings, gravity).
    config : dict, optional
        Error model overlay (:func:`sensor_error_model`); ``{}``/None: the defaults.
    seed : int
        Seed of the sensors' own random stream (module text).
    sensors : iterable of "ins", "imu", "wheels"
        Which sensors to record ("ins" = ``/chassis/odom``; DESIGN set-up (a) also has the IMU:
        ask for both).
    mount : SensorMount, optional

    Returns
    -------
    SensorRecords
        ``meta`` holds the error model, the seed, the mounting and the true constant biases.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"simulate_sensors: 't' must be finite, increasing, shape (n,), n >= 2")
    sensors = tuple(sensors)
    for s in sensors:
        if s not in SENSOR_KINDS:
            raise ValueError(f"simulate_sensors: unknown sensor {s!r} (allowed: "
                             f"{', '.join(SENSOR_KINDS)})")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"simulate_sensors: 'seed' must be an integer >= 0, got {seed!r}")
    em = sensor_error_model(config)
    if mount is None:
        mount = SensorMount.from_vehicle(vehicle) if isinstance(vehicle, dict) else SensorMount()
    clean = sensors_from_truth(chassis_pose, chassis_velocity, chassis_acceleration, spindle_pos,
                               spindle_vel, drive_torque, vehicle=vehicle, mount=mount)
    rngs = _noise_rngs(seed)
    meta = {"error_model": em, "seed": int(seed), "mount": mount.as_dict(), "true_bias": {}}
    odom = imu = joints = None
    if "ins" in sensors:
        c, rng = em["ins"], rngs["ins"]
        ts, stamps, idx, wgt = _sample_grid(t, c["rate"], c["time_offset"])
        m, dt = ts.size, 1.0 / c["rate"]
        pos = _take(clean["position"], idx, wgt)
        rpy = _take(clean["rpy"], idx, wgt)
        lin = _take(clean["linear"], idx, wgt)
        ang = _take(clean["angular"], idx, wgt)
        pos = pos + gauss_markov(rng, m, dt, c["position_wander"], c["position_wander_time"]) \
            + c["position_noise"] * rng.standard_normal((m, 3))
        rpy = rpy + gauss_markov(rng, m, dt, c["attitude_wander"], c["attitude_wander_time"]) \
            + c["attitude_noise"] * rng.standard_normal((m, 3))
        lin = lin + c["velocity_noise"] * rng.standard_normal((m, 3))
        ang = ang + c["angular_noise"] * rng.standard_normal((m, 3))
        pv = c["position_noise"] ** 2 + c["position_wander"] ** 2
        av = c["attitude_noise"] ** 2 + c["attitude_wander"] ** 2
        odom = OdomRecord(t=stamps, position=pos, rpy=rpy, linear=lin, angular=ang,
                          pose_cov=_diag_cov([pv] * 3 + [av] * 3, m),
                          twist_cov=_diag_cov([c["velocity_noise"] ** 2] * 3
                                              + [c["angular_noise"] ** 2] * 3, m))
    if "imu" in sensors:
        c, rng = em["imu"], rngs["imu"]
        ts, stamps, idx, wgt = _sample_grid(t, c["rate"], c["time_offset"])
        m, dt = ts.size, 1.0 / c["rate"]
        out = {}
        for name in ("gyro", "accel"):
            b = c[f"{name}_bias"] * rng.standard_normal(3)
            meta["true_bias"][name] = b.tolist()
            sd = c[f"{name}_noise_density"] * _math.sqrt(c["rate"] / 2.0)
            out[name] = (_take(clean[name], idx, wgt) + b
                         + gauss_markov(rng, m, dt, c[f"{name}_bias_instability"],
                                        c[f"{name}_bias_time"])
                         + sd * rng.standard_normal((m, 3)))
        imu = ImuRecord(t=stamps, gyro=out["gyro"], accel=out["accel"], rpy=None)
    if "wheels" in sensors:
        c = em["wheels"]
        ts, stamps, idx, wgt = _sample_grid(t, c["rate"], c["time_offset"])
        q = 2.0 * _math.pi / c["resolution"]
        angle = q * np.round(_take(clean["angle"], idx, wgt) / q)
        rate = np.empty_like(angle)
        if ts.size > 2:
            rate[1:-1] = (angle[2:] - angle[:-2]) / (stamps[2:] - stamps[:-2])[:, None]
        rate[0] = (angle[1] - angle[0]) / (stamps[1] - stamps[0])
        rate[-1] = (angle[-1] - angle[-2]) / (stamps[-1] - stamps[-2])
        joints = JointRecord(t=stamps, angle=angle, rate=rate)
    return SensorRecords(odom=odom, imu=imu, joints=joints, meta=meta)
