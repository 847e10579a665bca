"""Measurement equations and error model of the recorded chassis and wheel sensors
(core.models.sensors, issue 9).

* kinematics: a rigid body spinning at a constant body rate with a constant CG acceleration has
  a closed-form orientation and point acceleration; the IMU equations (with a mounting position
  and orientation) and the body-rate derivative match it to 1e-12; the truth-array path (Cardan
  angles and their derivatives) and the system-A state path (body rates, rhs) agree to 1e-12
  on a simulated manoeuvre;
* at rest the accelerometer reads +g cos(pitch) on z (REP 145: specific force, z up);
* error model: Allan deviation of the gyro's white noise equals density / sqrt(2 tau) (one-sided
  density), the constant biases scatter with their configured std, the Gauss-Markov wander has
  its std and correlation time - each within 4 sigma of the estimator's sampling error for the
  n used; encoders are quantised to 2 pi / resolution; the random stream is seeded, per sensor,
  and independent of which other sensors are recorded.
"""
import math
import pathlib

import numpy as np
import pytest
import yaml

from roadcalc_ros.core.models import sensors as S
from roadcalc_ros.core.models.vehicle import (VehicleModel, euler_accelerations, euler_rates,
                                       rotation_zyx)

REPO = pathlib.Path(__file__).resolve().parents[1]
QUIET_IMU = {k: 0.0 for k in ("gyro_noise_density", "gyro_bias", "gyro_bias_instability",
                               "accel_noise_density", "accel_bias", "accel_bias_instability")}


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _expm_so3(w, t):
    """exp([w] t) by Rodrigues."""
    th = np.linalg.norm(w) * t
    k = _skew(w / np.linalg.norm(w))
    return np.eye(3) + math.sin(th) * k + (1.0 - math.cos(th)) * (k @ k)


def test_imu_equations_against_closed_form_rigid_body():
    w = np.array([0.3, -0.2, 0.5])                 # constant body rate [rad/s]
    a_cg = np.array([1.2, -0.4, 0.7])              # constant CG acceleration, road [m/s^2]
    R0 = rotation_zyx(np.array([0.05, -0.03, 0.4]))
    t = np.linspace(0.0, 2.0, 201)
    R = np.array([R0 @ _expm_so3(w, tk) for tk in t])
    eta = S.cardan_from_matrix(R)
    np.testing.assert_allclose(rotation_zyx(eta), R, atol=1e-13)
    W = np.tile(w, (t.size, 1))
    eta_d = euler_rates(eta, W)
    eta_dd = euler_accelerations(eta, W, np.zeros_like(W))
    # body rates and their derivative from the Cardan angles' derivatives (the truth path)
    np.testing.assert_allclose(S.body_rates(eta, eta_d), W, atol=1e-12)
    np.testing.assert_allclose(S.body_rates_dot(eta, eta_d, eta_dd), 0.0, atol=1e-12)
    # IMU 0.4 m ahead, 0.3 left, 0.1 up of the CG, rotated 90 deg about z (x_imu = chassis y)
    mount = S.SensorMount(imu_position=(0.4, 0.3, 0.1), imu_rpy=(0.0, 0.0, math.pi / 2))
    gyro, accel, rpy = S.imu_kinematics(eta, W, np.zeros_like(W), np.tile(a_cg, (t.size, 1)),
                                        mount, gravity=9.81)
    r = np.array(mount.imu_position)
    Rm = rotation_zyx(np.array(mount.imu_rpy))
    for k in range(t.size):
        # point acceleration: d2/dt2 (r_cg + R r) = a_cg + R [w]^2 r (constant body rate)
        a_pt = a_cg + R[k] @ (_skew(w) @ _skew(w) @ r)
        f_body = R[k].T @ (a_pt + np.array([0.0, 0.0, 9.81]))
        np.testing.assert_allclose(accel[k], Rm.T @ f_body, atol=1e-12)
        np.testing.assert_allclose(gyro[k], Rm.T @ w, atol=1e-12)
        np.testing.assert_allclose(rotation_zyx(rpy[k]), R[k] @ Rm, atol=1e-12)


def test_truth_path_equals_state_path_on_a_manoeuvre():
    """Sensors from truth arrays (Cardan angles, their derivatives, as the /truth topics hold
    them) equal the sensors from system-A states and rhs (body rates) to 1e-12."""
    from roadcalc_ros.io.config import load_vehicle
    veh = load_vehicle("ref")
    model = VehicleModel(veh, target_speed=12.0)
    x0 = model.initial_state(12.0)
    x0[45:48] = [0.05, -0.08, 0.1]                  # chassis spinning, off equilibrium
    x0[32] = 0.3
    wl = model.static_wheel_loads()

    def loads(t, x):
        out = wl.copy()
        out[:, 2] *= 1.0 + 0.2 * math.sin(9.0 * t) * np.array([1, -1, 0.5, -0.5])
        out[:, 0] = 300.0 * math.cos(5.0 * t)
        return out

    from roadcalc_ros.core.models.vehicle import integrate_fixed
    t, X = integrate_fixed(model, 0.0, x0, 1e-3, 300, loads)
    XD = np.array([model.rhs(tk, x, loads(tk, x)) for tk, x in zip(t, X)])
    pose = model.chassis_pose(X)
    vel = np.concatenate((X[:, 30:33], euler_rates(X[:, 15:18], X[:, 45:48])), axis=1)
    acc = np.concatenate((XD[:, 30:33], euler_accelerations(X[:, 15:18], X[:, 45:48],
                                                            XD[:, 45:48])), axis=1)
    sp, sv, _ = model.spindle_state(X, XD)
    mount = S.SensorMount(imu_position=(0.5, -0.2, 0.15), imu_rpy=(0.01, -0.02, 0.03),
                          odom_position=(-0.3, 0.0, 0.4))
    a = S.sensors_from_state(model, X, XD, mount)
    b = S.sensors_from_truth(pose, vel, acc, sp, sv, None, vehicle=model, mount=mount)
    for k in ("gyro", "accel", "imu_rpy", "position", "rpy", "linear", "angular"):
        np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-12, err_msg=k)
    # encoders: the truth path knows the carrier pitch only as chassis pitch + static wind-up
    # (no drive torque here): what is left is the carriers' bushing deflection in pitch
    defl = np.abs(X[:, 19:30:3] - X[:, 16:17]).max()
    assert np.abs(b["angle"] - a["angle"]).max() <= defl + 1e-12


@pytest.mark.parametrize("pitch,roll", [(0.0, 0.0), (0.1, 0.0), (-0.05, 0.08)])
def test_accelerometer_at_rest_reads_plus_g(pitch, roll):
    n = 11
    t = np.arange(n) * 0.005
    pose = np.zeros((n, 6))
    pose[:, 3], pose[:, 4] = roll, pitch
    z = np.zeros((n, 6))
    sp = np.zeros((4, n, 6))
    rec = S.simulate_sensors(t, pose, z, z, sp, sp, config={"imu": QUIET_IMU}, sensors=("imu",))
    g = 9.81
    np.testing.assert_allclose(rec.imu.accel[:, 2], g * math.cos(pitch) * math.cos(roll),
                               atol=1e-12)
    np.testing.assert_allclose(rec.imu.accel[:, 0], -g * math.sin(pitch), atol=1e-12)
    np.testing.assert_allclose(rec.imu.gyro, 0.0, atol=1e-15)
    assert rec.imu.rpy is None                     # no orientation (REP 145, covariance -1)


def _rest(n, rate):
    t = np.arange(n) / rate
    z = np.zeros((n, 6))
    sp = np.zeros((4, n, 6))
    return t, z, sp


def _allan(y, m):
    k = y.size // m
    means = y[:k * m].reshape(k, m).mean(axis=1)
    return math.sqrt(0.5 * np.mean(np.diff(means) ** 2)), k


def test_gyro_white_noise_allan_deviation():
    rate, dur = 1000.0, 100.0
    dens = 3.5e-5
    t, z, sp = _rest(int(rate * dur), rate)
    cfg = {"imu": dict(QUIET_IMU, gyro_noise_density=dens, rate=rate)}
    rec = S.simulate_sensors(t, z, z, z, sp, sp, config=cfg, seed=11, sensors=("imu",))
    for tau in (0.01, 0.1, 1.0):
        m = int(round(tau * rate))
        for ax in range(3):
            ad, k = _allan(rec.imu.gyro[:, ax], m)
            expect = dens / math.sqrt(2.0 * tau)        # one-sided density
            sigma = 1.0 / math.sqrt(2.0 * (k - 1))       # relative sampling error of the ADEV
            assert abs(ad / expect - 1.0) <= 4.0 * sigma, (tau, ax, ad, expect)


def test_constant_bias_spread_over_seeds():
    n_seeds = 300
    t, z, sp = _rest(5, 200.0)
    cfg = {"imu": dict(QUIET_IMU, gyro_bias=1e-4, accel_bias=0.01)}
    gb, ab = [], []
    for seed in range(n_seeds):
        rec = S.simulate_sensors(t, z, z, z, sp, sp, config=cfg, seed=seed, sensors=("imu",))
        gb.append(rec.imu.gyro[0])
        ab.append(rec.imu.accel[0] - np.array([0.0, 0.0, 9.81]))
        np.testing.assert_array_equal(rec.imu.gyro, np.tile(rec.imu.gyro[0], (t.size, 1)))
    gb, ab = np.array(gb).ravel(), np.array(ab).ravel()
    tol = 4.0 / math.sqrt(2.0 * gb.size)               # relative sampling error of a std
    assert abs(np.std(gb) / 1e-4 - 1.0) <= tol
    assert abs(np.std(ab) / 0.01 - 1.0) <= tol
    assert abs(np.mean(gb)) <= 4.0 * 1e-4 / math.sqrt(gb.size)


def test_gauss_markov_wander_std_and_correlation_time():
    rng = np.random.default_rng(5)
    sigma, tau, dt = 0.01, 30.0, 0.5
    n_real, n = 400, 121                               # 60 s per realisation
    x = np.stack([S.gauss_markov(rng, n, dt, sigma, tau, width=1)[:, 0] for _ in range(n_real)])
    # stationary from the start: the same std at t = 0 and t = 60 s
    for k in (0, n - 1):
        assert abs(np.std(x[:, k]) / sigma - 1.0) <= 4.0 / math.sqrt(2.0 * n_real)
    # correlation over one correlation time: exp(-1)
    lag = int(tau / dt)
    r = np.mean(x[:, 0] * x[:, lag]) / sigma ** 2
    assert abs(r - math.exp(-1.0)) <= 4.0 * math.sqrt((1 + math.exp(-2.0)) / n_real)
    # the INS position wander of simulate_sensors is that process (about a centimetre)
    t, z, sp = _rest(2001, 100.0)
    cfg = {"ins": {"position_noise": 0.0, "attitude_noise": 0.0, "velocity_noise": 0.0,
                   "angular_noise": 0.0, "attitude_wander": 0.0}}
    rec = S.simulate_sensors(t, z, z, z, sp, sp, config=cfg, seed=2, sensors=("ins",))
    assert 1e-4 < np.abs(rec.odom.position).max() < 0.05
    assert np.max(np.abs(np.diff(rec.odom.position, axis=0))) < 1e-3     # slow, no jumps
    np.testing.assert_array_equal(rec.odom.rpy, 0.0)


def test_encoder_quantisation_and_rate():
    n = 2001
    t = np.arange(n) * 1e-3
    z = np.zeros((n, 6))
    sp = np.zeros((4, n, 6))
    sp[:, :, 4] = (40.0 * t + 0.3 * np.sin(7 * t))[None, :] + np.arange(4)[:, None] * 0.1
    sv = np.zeros((4, n, 6))
    sv[:, :, 4] = (40.0 + 2.1 * np.cos(7 * t))[None, :]
    res = 1024
    rec = S.simulate_sensors(t, z, z, z, sp, sv, config={"wheels": {"resolution": res}},
                             sensors=("wheels",))
    q = 2 * math.pi / res
    counts = rec.joints.angle / q
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    err = rec.joints.angle - sp[:, :, 4].T
    assert np.abs(err).max() <= q / 2 + 1e-12
    assert np.abs(err).max() > 0.4 * q                 # really quantised
    # rate: central difference of the quantised angle over the stamps
    np.testing.assert_allclose(rec.joints.rate[1:-1],
                               (rec.joints.angle[2:] - rec.joints.angle[:-2]) / 2e-3, rtol=1e-12)
    assert np.abs(rec.joints.rate[1:-1] - sv[:, 1:-1, 4].T).max() <= q / 2e-3 + 0.01


def test_rates_offsets_seeds_and_independent_streams():
    n = 3001
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(0)
    pose = np.cumsum(rng.normal(size=(n, 6)) * 1e-4, axis=0)
    z = np.zeros((n, 6))
    sp = np.zeros((4, n, 6))
    cfg = {"imu": {"rate": 200.0, "time_offset": 0.004}, "ins": {"rate": 100.0},
           "wheels": {"rate": 1000.0, "time_offset": -0.001}}
    a = S.simulate_sensors(t, pose, z, z, sp, sp, config=cfg, seed=7)
    b = S.simulate_sensors(t, pose, z, z, sp, sp, config=cfg, seed=7)
    c = S.simulate_sensors(t, pose, z, z, sp, sp, config=cfg, seed=8)
    only_ins = S.simulate_sensors(t, pose, z, z, sp, sp, config=cfg, seed=7, sensors=("ins",))
    assert a.imu.t.size == 601 and a.odom.t.size == 301 and a.joints.t.size == 3001
    np.testing.assert_allclose(a.imu.t, np.arange(601) / 200.0 + 0.004, atol=1e-12)
    np.testing.assert_allclose(a.joints.t, t - 0.001, atol=1e-12)
    for name in ("gyro", "accel"):
        np.testing.assert_array_equal(getattr(a.imu, name), getattr(b.imu, name))
        assert not np.array_equal(getattr(a.imu, name), getattr(c.imu, name))
    np.testing.assert_array_equal(a.odom.position, only_ins.odom.position)
    np.testing.assert_array_equal(a.odom.pose_cov, only_ins.odom.pose_cov)
    assert a.setup == "ins" and only_ins.imu is None
    # a non-integer ratio of rates interpolates the truth linearly
    d = S.simulate_sensors(t, pose, z, z, sp, sp, config={"imu": dict(QUIET_IMU, rate=300.0)},
                           sensors=("imu",))
    assert d.imu.t.size == 901


def test_config_file_equals_defaults_and_bad_keys():
    shipped = yaml.safe_load((REPO / "config" / "sensors.yaml").read_text())
    assert S.sensor_error_model(shipped) == S.sensor_error_model(None)
    assert S.sensor_error_model(shipped) == S.DEFAULT_ERROR_MODEL
    with pytest.raises(ValueError, match="unknown key 'imu.gyro_noise'"):
        S.sensor_error_model({"imu": {"gyro_noise": 1.0}})
    with pytest.raises(ValueError, match="'wheels.resolution' must be an integer"):
        S.sensor_error_model({"wheels": {"resolution": 100.5}})
    with pytest.raises(ValueError, match="'ins.rate' must be > 0"):
        S.sensor_error_model({"ins": {"rate": 0}})
    with pytest.raises(ValueError, match="unknown sensor 'gps'"):
        S.sensor_error_model({"gps": {}})


def test_mounting_from_the_vehicle_yaml():
    from roadcalc_ros.core.models.vehicle_params import VehicleParams
    from roadcalc_ros.io.config import load_vehicle
    veh = dict(load_vehicle("ref"))
    veh["imu"] = {"position": [0.2, 0.0, 0.3], "rpy": [0.0, 0.0, 0.1]}
    VehicleParams.from_dict(veh)                       # the vehicle YAML may carry it
    m = S.SensorMount.from_vehicle(veh)
    assert m.imu_position == (0.2, 0.0, 0.3) and m.imu_rpy == (0.0, 0.0, 0.1)
    assert m.odom_position == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="'imu.position' must be 3 finite numbers"):
        S.SensorMount.from_vehicle({"imu": {"position": [0.1, 0.2]}})
    with pytest.raises(ValueError, match="unknown key 'imu.offset'"):
        S.SensorMount.from_vehicle({"imu": {"offset": [0, 0, 0]}})
