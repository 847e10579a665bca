"""Tests of roadcalc_ros.core.virtual.measure.virtual_measurement (paper §3.2 virtual measurement).

Checks against physics: vertical equilibrium (sum of the tire normal loads = vehicle weight
when the body does not accelerate vertically), left/right symmetry on a symmetric road,
the wheelbase delay L / V between front and rear wheel on a transverse bump, seeded
reproducibility and the sensor-noise statistics.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from roadcalc_ros.core.virtual import measure as M
from roadcalc_ros.core.models.road import Bump, FlatRoad, parse_road_spec
from roadcalc_ros.core.models.tire import DetailedTire, TireParams
from roadcalc_ros.core.models.vehicle import VehicleModel

ROOT = Path(__file__).resolve().parents[1]


def _load(path):
    with open(path) as fh:
        return yaml.safe_load(fh)


@pytest.fixture(scope="module")
def params():
    return _load(ROOT / "config" / "vehicles" / "ref.yaml"), _load(ROOT / "config" / "tire.yaml")


@pytest.fixture(scope="module")
def flat_drive(params):
    vp, tp = params
    return M.virtual_measurement(vp, tp, FlatRoad(), speed_kmh=50.0, start_speed_kmh=50.0,
                                 duration=1.0, settle=0.5)


def test_flat_road_static_loads(params, flat_drive):
    vp, _ = params
    r = flat_drive
    n = 1001
    assert r.t.shape == (n,) and r.t[-1] == pytest.approx(1.0) and r.rate == 1000.0
    for name, shape in [("wrench", (4, n, 6)), ("wrench_true", (4, n, 6)), ("road_height", (4, n)),
                        ("contact_point", (4, n, 3)), ("chassis_pose", (n, 6)),
                        ("chassis_velocity", (n, 6)), ("chassis_acceleration", (n, 6)),
                        ("spindle_pos", (4, n, 6)),
                        ("spindle_vel", (4, n, 6)), ("spindle_acc", (4, n, 6)),
                        ("tire_state", (4, n, 2)), ("wheel_load", (4, n))]:
        assert getattr(r, name).shape == shape, name
    vm = VehicleModel(vp, target_speed=50 / 3.6)
    weight = vm.m.sum() * vm.g
    fz = r.wrench[:, :, 2]
    # Newton, vertical, whole car on a flat road (external vertical forces: tires, gravity and
    # the vertical part of the aerodynamic drag -k |V| V at the CG, k = rho cwA / 2):
    # sum Fz = g sum m + m_s a_z,chassis + sum m_u a_z,carrier + k |V| V_z at every sample
    k_aero = 0.5 * vp["aero"]["air_density"] * vp["aero"]["drag_area"]
    vc = r.chassis_velocity[:, :3]
    drag_z = k_aero * np.linalg.norm(vc, axis=1) * vc[:, 2]
    newton = (weight + vm.m[0] * r.chassis_acceleration[:, 2] + vm.m[1:] @ r.spindle_acc[:, :, 2]
              + drag_z)
    np.testing.assert_allclose(fz.sum(axis=0), newton, rtol=1e-9)
    # and the body is nearly at rest vertically: the mean is the weight
    assert fz.sum(axis=0).mean() == pytest.approx(weight, rel=5e-4)
    # per wheel: the static loads up to the longitudinal load transfer of driving resistance
    # (rolling resistance ~1 % of the weight + drag 81 N at 50 km/h, CG 0.55 m, L 2.7 m:
    #  ~ 0.55/2.7 * 230 N / 2 = 24 N per wheel, < 1 % of a wheel load)
    np.testing.assert_allclose(fz.mean(axis=1), vm.static_wheel_loads()[:, 2], rtol=0.01)
    # symmetric road and car: left = right
    np.testing.assert_allclose(r.wrench[0], r.wrench[1], atol=1e-6 * weight)
    np.testing.assert_allclose(r.wrench[2], r.wrench[3], atol=1e-6 * weight)
    assert np.abs(r.wrench[:, :, 1]).max() < 1e-6 * weight
    # front wheels roll freely (rolling resistance), rear wheels are driven
    assert np.all(r.wrench[:2, :, 0] < 0) and np.all(r.wrench[:2, :, 0] > -0.02 * fz[:2])
    assert r.wrench[2:, -100:, 0].mean() > 0
    # speed held, truth consistent: flat road, contact points on it
    assert r.speed == pytest.approx(50 / 3.6, abs=0.1)       # PI driver starts at zero torque
    np.testing.assert_array_equal(r.road_height, 0.0)
    assert np.abs(r.contact_point[:, :, 2]).max() < 1e-12
    np.testing.assert_allclose(r.contact_point[:, :, 0], r.spindle_pos[:, :, 0], atol=1e-9)
    np.testing.assert_array_equal(r.wrench, r.wrench_true)
    assert r.real_time_factor > 0 and r.compute_time > 0


def test_fast_spindle_state_matches_vehicle(params, flat_drive):
    vp, _ = params
    vm = VehicleModel(vp, target_speed=10.0)
    x = vm.initial_state(10.0)
    rng = np.random.default_rng(3)
    x = x + rng.normal(0.0, 0.01, x.shape)
    pos, vel, _ = vm.spindle_state(x)
    p2, v2 = M._spindle_pos_vel(x)
    np.testing.assert_allclose(p2, pos, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(v2, vel, rtol=1e-14, atol=1e-15)


def test_bump_front_before_rear(params):
    vp, tp = params
    v = 36.0 / 3.6
    road = FlatRoad() + Bump(12.0, 0.02, 0.4)
    r = M.virtual_measurement(vp, tp, road, speed_kmh=36.0, start_speed_kmh=36.0, duration=1.5,
                              settle=0.2)
    dfz = r.wrench[:, :, 2] - r.wrench[:, :1, 2]
    onset = np.array([r.t[np.argmax(np.abs(d) > 0.05 * np.abs(d).max())] for d in dfz])
    peak = r.t[np.argmax(dfz, axis=1)]
    wheelbase = r.spindle_pos[0, 0, 0] - r.spindle_pos[2, 0, 0]
    assert wheelbase == pytest.approx(2.70, abs=0.01)
    lag = wheelbase / r.speed.mean()
    assert lag == pytest.approx(wheelbase / v, rel=0.01)
    # onset is set by the geometry (tire reaching the bump): within 2 samples of L / V
    assert onset[2] - onset[0] == pytest.approx(lag, abs=0.002)
    assert onset[3] - onset[1] == pytest.approx(lag, abs=0.002)
    # force peaks also depend on the (different) front/rear suspension dynamics: +-10 ms
    assert peak[2] - peak[0] == pytest.approx(lag, abs=0.01)
    # recorded loads = the tire evaluated on the recorded spindle state (checks the inlined
    # kinematics of the integrator against VehicleModel.spindle_state and the road cache)
    tire = DetailedTire(TireParams.from_dict(tp))
    for i in (0, 300, 600, 650, 900, 1400):
        out = tire.evaluate(r.t[i], r.spindle_pos[:, i], r.spindle_vel[:, i], road,
                            r.tire_state[:, i])
        np.testing.assert_allclose(out.wrench, r.wrench_true[:, i], rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(out.contact_point, r.contact_point[:, i], atol=1e-12)
        np.testing.assert_allclose(out.road_height, r.effective_road_height[:, i], atol=1e-12)
    # the bump is in the truth: road height under the front wheel reaches 2 cm
    assert r.road_height[0].max() == pytest.approx(0.02, abs=1e-4)
    assert r.wrench[0, :, 2].max() > r.wrench[0, 0, 2] + 500.0


def test_reproducible_and_noise(params):
    vp, tp = params
    road = parse_road_spec("iso8608:C,length=200", seed=7)
    kw = dict(speed_kmh=40.0, duration=0.3, settle=0.05)
    calls = []
    a = M.virtual_measurement(vp, tp, road, seed=1, noise={"std": 10.0, "offset": [5, 0, 0, 0, 0, 0]},
                              progress=calls.append, **kw)
    b = M.virtual_measurement(vp, tp, road, seed=1, noise={"std": 10.0, "offset": [5, 0, 0, 0, 0, 0]},
                              **kw)
    c = M.virtual_measurement(vp, tp, road, seed=2, noise=10.0, **kw)
    np.testing.assert_array_equal(a.wrench, b.wrench)
    np.testing.assert_array_equal(a.spindle_pos, b.spindle_pos)
    np.testing.assert_array_equal(a.wrench_true, c.wrench_true)   # noise does not feed back
    assert np.abs(a.wrench - c.wrench).max() > 1.0
    err = a.wrench - a.wrench_true
    # 4 x 301 x 6 samples: sample std within 4 standard errors (1/sqrt(2N)) of 10
    n = err[..., 1:].size
    assert err[..., 1:].std() == pytest.approx(10.0, rel=4.0 / np.sqrt(2 * n))
    assert err[..., 0].mean() == pytest.approx(5.0, abs=4.0 * 10.0 / np.sqrt(err[..., 0].size))
    assert calls and calls[-1] == pytest.approx(1.0) and np.all(np.diff(calls) > 0)
    assert len(calls) <= 101


def test_input_errors(params):
    vp, tp = params
    road = FlatRoad()
    with pytest.raises(ValueError, match="speed_kmh"):
        M.virtual_measurement(vp, tp, road, speed_kmh=-1.0, duration=1.0)
    with pytest.raises(ValueError, match="duration"):
        M.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=float("nan"))
    with pytest.raises(ValueError, match="road"):
        M.virtual_measurement(vp, tp, "iso8608:C", speed_kmh=50.0, duration=1.0)
    with pytest.raises(ValueError, match="unknown key"):
        M.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=1.0, noise={"sd": 1})
    with pytest.raises(ValueError, match=r"noise\['std'\]"):
        M.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=1.0, noise={"std": [1, 2]})
    with pytest.raises(ValueError, match="substeps"):
        M.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=1.0, substeps=0)
    with pytest.raises(ValueError, match=r"tire\.foo"):
        M.virtual_measurement(vp, {"foo": 1}, road, speed_kmh=50.0, duration=1.0)


# --------------------------------------------------------------------------------------------
# measurement chain: anti-alias filter + decimation (issue 4 §4, issue 5 §3)
# Reference: Kaiser-window FIR design (J. F. Kaiser, "Nonrecursive digital filter design using
# the I0-sinh window function", 1974; scipy.signal.kaiserord/firwin): pass-band ripple and
# stop-band gain both ~10^(-A/20) = 1e-4 for A = 80 dB; a symmetric FIR with sum h = 1 passes
# constants and ramps exactly (its first moment about the centre is zero).
# --------------------------------------------------------------------------------------------
def test_antialias_filter_response():
    h, spec = M.antialias_filter(150.0, 4000.0, rate=1000.0)
    assert len(h) % 2 == 1 and len(h) == spec["taps"]
    np.testing.assert_array_equal(h, h[::-1])                       # zero phase when centred
    assert h.sum() == pytest.approx(1.0, abs=1e-15)
    assert (spec["passband_hz"], spec["stopband_hz"]) == pytest.approx((100.0, 200.0))
    delta = 10 ** (-M.ANTIALIAS_ATTENUATION_DB / 20)                 # 1e-4
    assert spec["passband_ripple"] <= 2 * delta and spec["stopband_gain"] <= 2 * delta
    fs, s, Mh = 4000.0, 4, (len(h) - 1) // 2
    k = np.arange(4 * 2000 + 2 * Mh + 1) - Mh                        # internal samples, k = 0 at t = 0
    t = k / fs
    ti = t[Mh::s][:2001]                                             # output sample times (1 kHz)
    # slow signal (pass band): passes unchanged within the ripple
    slow = 3.0 * np.sin(2 * np.pi * 20.0 * t) + 1.0 * np.cos(2 * np.pi * 90.0 * t + 0.3)
    y = M._fir_decimate(slow, h, s)
    assert y.shape == (2001,)
    exact = 3.0 * np.sin(2 * np.pi * 20.0 * ti) + 1.0 * np.cos(2 * np.pi * 90.0 * ti + 0.3)
    assert np.abs(y - exact).max() <= 4.0 * spec["passband_ripple"] * 1.01
    # ramp + constant: exact (2-D channels, time axis first)
    ramp = np.stack([7.0 + 13.9 * t, -2.0 * t], axis=1)
    np.testing.assert_allclose(M._fir_decimate(ramp, h, s),
                               np.stack([7.0 + 13.9 * ti, -2.0 * ti], axis=1), rtol=0, atol=1e-12)
    # above the stop-band edge: attenuated to the stop-band gain, including 700 Hz, which
    # plain decimation to 1 kHz would fold onto 300 Hz with full amplitude
    for f in (200.0, 300.0, 700.0, 1500.0):
        y = M._fir_decimate(np.sin(2 * np.pi * f * t + 0.1), h, s)
        assert np.abs(y).max() <= spec["stopband_gain"] * 1.01, f
    assert np.abs(np.sin(2 * np.pi * 700.0 * t + 0.1)[Mh::s]).max() > 0.9    # aliasing unfiltered
    with pytest.raises(ValueError, match="antialias.*output Nyquist"):
        M.antialias_filter(400.0, 4000.0, rate=1000.0)               # stop band from 533 Hz
    with pytest.raises(ValueError, match="antialias"):
        M.antialias_filter(-1.0, 4000.0)


def test_measurement_chain_on_a_drive(params):
    """The filtered 1 kHz recording of a drive is the centred FIR of the 4 kHz raw recording
    (same RK4 step), every channel alike; its spectrum above the stop-band edge is attenuated
    to the filter's stop-band gain and its slow content (DC, the chassis' forward motion)
    passes unchanged."""
    vp, tp = params
    road = parse_road_spec("iso8608:C,length=200", seed=3)
    kw = dict(speed_kmh=50.0, settle=0.1)
    raw = M.virtual_measurement(vp, tp, road, duration=0.45, rate=4000.0, **kw)
    fil = M.virtual_measurement(vp, tp, road, duration=0.4, rate=1000.0, substeps=4,
                                antialias=150.0, **kw)
    h, spec = M.antialias_filter(150.0, 4000.0, rate=1000.0)
    assert fil.info["antialias"] == spec and raw.info["antialias"] is None
    Mh, n = (len(h) - 1) // 2, fil.n_samples
    assert raw.info["step"] == fil.info["step"] == 2.5e-4
    # the raw run starts its record at t = 0, the filter needs Mh steps before: compare from the
    # first output sample whose filter window lies inside the raw record
    i0 = -(-Mh // 4)
    for name in ("wrench", "spindle_pos", "spindle_acc", "road_height", "tire_state"):
        a = np.moveaxis(getattr(raw, name), 1, 0)                  # (n_raw, 4, ...)
        ref = M._fir_decimate(a[4 * i0 - Mh:4 * (n - 1) + Mh + 1], h, 4)
        got = np.moveaxis(getattr(fil, name), 1, 0)[i0:]
        scale = np.abs(a).max() + 1e-30
        assert np.abs(got - ref).max() <= 1e-9 * scale, name
    # spectrum: band power of Fx (mean removed, Hann window) above the stop-band edge,
    # filtered (200-500 Hz at 1 kHz, including everything folded there) vs raw (200-2000 Hz)
    def band_power(x, fs, lo, hi):
        """Mean-square of x in [lo, hi] Hz and below 100 Hz (periodogram, Hann window)."""
        x = (x - x.mean()) * np.hanning(len(x))
        p = np.abs(np.fft.rfft(x)) ** 2 / len(x) ** 2           # mean-square per bin (Parseval)
        f = np.fft.rfftfreq(len(x), 1 / fs)
        return p[(f >= lo) & (f <= hi)].sum(), p[f < 100.0].sum()
    for j in range(4):
        pf_hi, pf_lo = band_power(fil.wrench[j, i0:, 0], 1000.0, 200.0, 500.0)
        pr_hi, pr_lo = band_power(raw.wrench[j, 4 * i0:4 * (n - 1) + 1, 0], 4000.0, 200.0, 2000.0)
        assert pr_hi > 1e-4 * pr_lo                           # the raw load has content there
        # power gain <= stopband_gain^2 (x2: Hann leakage of the pass-band content)
        assert pf_hi <= 2.0 * spec["stopband_gain"] ** 2 * pr_hi + 1e-6 * pf_lo, j
        # pass band 0-100 Hz: the same mean-square within the ripple (and the 1 % edge effects
        # of estimating it on 0.4 s)
        assert pf_lo == pytest.approx(pr_lo, rel=1e-2)
    # slow content: mean total vertical load and the forward motion pass unchanged
    assert fil.wrench[:, :, 2].sum(axis=0).mean() == pytest.approx(
        raw.wrench[:, 4 * np.arange(n), 2].sum(axis=0).mean(), rel=1e-3)
    np.testing.assert_allclose(fil.chassis_pose[:, 0], raw.chassis_pose[4 * np.arange(n), 0],
                               rtol=0, atol=1e-6)              # [m]; quadratic term ~1e-7 m
