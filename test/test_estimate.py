"""Step 1's guidance from recorded sensors (core.method.estimate, issue 9).

* the filters: every chain of first-order Tustin lags against its discrete transfer function
  (frequency response from the impulse response, 1e-12) and closed-form impulse responses;
  complementary pairs sum to one exactly (a ramp passes unchanged);
* band errors on ideal sensors (no noise, no bias, no quantisation): the reference the INS
  gives is the true chassis motion in the load band (0.5-50 Hz) to 1e-3;
* streaming == batch bit for bit for windows 1 / 7 / 50 / whole and sensor messages split
  independently of the wrench windows;
* a truth-stripped shipped drive (sensors generated from its truth with the shipped error
  model, then only the loads and the sensors are used) inverts for ins, imu and wheels, and
  system AB with the same guidance reproduces the loads (Theorem 2: forces <= 1e-3, torques
  <= 1e-2 relative RMS); the spindle z motion in the load band stays within the set-up's bound.
"""
import math
import pathlib

import numpy as np
import pytest

from roadcalc_ros.core.method import estimate as E
from roadcalc_ros.core.metrics import band_error, rms_error
from roadcalc_ros.core.models import sensors as S

REPO = pathlib.Path(__file__).resolve().parents[1]
BAG = REPO / "bags" / "ref_isoC_50kmh_10s"
H = 1e-3


# ------------------------------------------------------------------ filters
def _impulse(filt_call, n, width=1):
    x = np.zeros((n, width))
    x[0] = 1.0
    return filt_call(x)[:, 0]


def test_lag_impulse_and_transfer_function():
    tau = 0.05
    lag = E.Lag(tau, H)
    lag.start(np.zeros(1))
    g = _impulse(lag, 4000)
    a, b = lag.a1, lag.b0
    k = np.arange(4000)
    closed = np.where(k == 0, b, b * (a ** k + a ** np.maximum(k - 1, 0)))
    np.testing.assert_allclose(g, closed, rtol=0, atol=1e-15)
    # frequency response: DFT of the (decayed) impulse response == b (1 + z^-1)/(1 - a z^-1)
    f = np.fft.rfftfreq(k.size, H)
    np.testing.assert_allclose(np.fft.rfft(g), lag.response(f), rtol=0, atol=1e-12)
    # the continuous lag's magnitude at the cut-off, Tustin-warped
    fc = 1.0 / (2 * math.pi * tau)
    wd = 2.0 / H * math.atan(math.pi * fc * H) / (2 * math.pi)      # prewarped frequency
    assert abs(lag.response(wd)) == pytest.approx(1 / math.sqrt(2), rel=1e-3)


@pytest.mark.parametrize("fc", [0.01, 0.05, 2.0])
def test_chain_equals_product_of_sections(fc):
    """Chains at very low cut-offs (0.01 Hz at 1 kHz) keep their transfer function: the
    product of the sections' responses (the expanded polynomial would lose all digits)."""
    h = H
    n = max(20000, int(30.0 / (2 * math.pi * fc) / h))      # 30 time constants
    l1, l2, l3 = (E.Lag.at(fc, h) for _ in range(3))
    for lag in (l1, l2, l3):
        lag.start(np.zeros(1))
    g = _impulse(lambda x: l3(l2(l1(x))), n)
    a, b = l1.a1, l1.b0
    # closed form of one section, convolved three times (FFT, exact to rounding)
    k = np.arange(n)
    g1 = np.where(k == 0, b, b * (a ** k + a ** np.maximum(k - 1, 0)))
    G = np.fft.rfft(g1, 2 * n) ** 3
    g3 = np.fft.irfft(G, 2 * n)[:n]
    assert np.max(np.abs(g - g3)) <= 1e-12 * np.max(np.abs(g3)) + 1e-15
    # DC gain 1 (sum of the impulse response over the decayed tail)
    assert g.sum() == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("cls", [E.Comp2, E.Comp2Steep, E.Comp3, E.Comp3Steep])
@pytest.mark.parametrize("f_sig", [1.3, 7.0])
def test_complementary_filters_pass_the_true_motion(cls, f_sig):
    """F_L + F_H = 1 (exactly, with the trapezoidal derivative): fed with a ramp plus a sine
    and the exact derivative (second derivative for the third-order ones), every complementary
    filter returns the signal from the first sample on (ramp-steady start), and once settled
    its error is the trapezoidal rule's, A (w h)^2 / 12 per integration (1 or 2 of them)."""
    t = np.arange(20000) * H
    A, w_ = 0.05, 2 * np.pi * f_sig
    p = 3.0 + 14.0 * t + A * np.sin(w_ * t)
    v = 14.0 + A * w_ * np.cos(w_ * t)
    a = -A * w_ ** 2 * np.sin(w_ * t)
    f = cls(0.2, H)
    third = cls in (E.Comp3, E.Comp3Steep)
    if third:
        f.start(p[:1], v[:1], a[:1])
        y = f(p[:, None], a[:, None])[:, 0]
    else:
        f.start(p[:1], v[:1])
        y = f(p[:, None], v[:, None])[:, 0]
    assert y[0] == pytest.approx(p[0], abs=1e-12)
    bound = (2 if third else 1) * A * (w_ * H) ** 2 / 12
    err = np.max(np.abs(y - p)[10000:])
    assert 0.8 * bound <= err <= 1.1 * bound, (err, bound)


def test_complementary_low_band_tail():
    """The steep forms' position path falls as 1/f^2 (the plain ones as 1/f): at 25 x the
    cut-off the plain second-order F_L is ~2/25, the steep one ~1/625."""
    fc, f = 0.02, 0.5
    x = 2j * np.pi * f / (2 * np.pi * fc)
    plain = abs((1 + 2 * x) / (1 + x) ** 2)
    steep = abs(1 / (1 + x) ** 2)
    # measured with the discrete filters on a sine (position path only: v = 0)
    t = np.arange(200000) * H
    p = np.sin(2 * np.pi * f * t)
    for cls, ref in ((E.Comp2, plain), (E.Comp2Steep, steep)):
        c = cls(fc, H)
        c.start(np.zeros(1), np.zeros(1))
        y = c(p[:, None], np.zeros((t.size, 1)))[:, 0]
        amp = np.sqrt(2 * np.mean(y[-50000:] ** 2))
        assert amp == pytest.approx(ref, rel=0.02)
    assert steep < plain / 10


# ------------------------------------------------------------------ the drive
@pytest.fixture(scope="module")
def drive():
    """The first 3 s of the shipped reference drive: loads and ground truth (the truth only
    generates the sensors and scores the result)."""
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.config import load_vehicle
    from roadcalc_ros.io.truth import read_truth
    n = 3001
    t, tr = read_truth(BAG, parts=["chassis", "state", "drive_torque"])
    d = read_drive(BAG)
    w = d.wrench_array()[:, :n]
    cut = dict(pose=tr.chassis_pose[:n], vel=tr.chassis_velocity[:n],
               acc=tr.chassis_acceleration[:n], sp=tr.spindle_pos[:, :n],
               sv=tr.spindle_vel[:, :n], T=tr.drive_torque[:, :n])
    return t[:n], w, cut, load_vehicle("ref")


def _sensors(drive, config=None, seed=3):
    t, w, c, veh = drive
    return S.simulate_sensors(t, c["pose"], c["vel"], c["acc"], c["sp"], c["sv"], c["T"],
                              vehicle=veh, config=config, seed=seed)


IDEAL = {"ins": {k: 0.0 for k in ("position_noise", "position_wander", "attitude_noise",
                                   "attitude_wander", "velocity_noise", "angular_noise")},
         "imu": {k: 0.0 for k in ("gyro_noise_density", "gyro_bias", "gyro_bias_instability",
                                   "accel_noise_density", "accel_bias",
                                   "accel_bias_instability")},
         "wheels": {"resolution": 2 ** 40}}


def test_ins_reference_on_ideal_sensors(drive):
    """With ideal sensors the INS set-up's chassis reference is the true motion in the load
    band: z, roll, pitch within 2e-3 of their band RMS (0.5-50 Hz, after 1.5 s; measured
    2.8e-4, 1.0e-3, 4.5e-4: what is left is the linear interpolation of the 100 Hz odometry and
    the 200 Hz gyro onto the 1 kHz samples, ~(w dt)^2/8 at the 12 Hz wheel hop); the target
    speed fitted from the drive torque is the drive's 50 km/h within 0.1 km/h (10 s: 0.006)."""
    t, w, c, veh = drive
    guide, info = E.guidance_from_sensors(_sensors(drive, IDEAL), t, w, veh, "ins")
    err = band_error(c["pose"].T, info["reference"].T, H, skip=1.5)
    assert err[2] <= 2e-3 and err[3] <= 2e-3 and err[4] <= 2e-3, err
    assert info["target_speed"] * 3.6 == pytest.approx(50.0, abs=0.1)    # 3 s: 50.06
    assert guide.reference is not None and guide.spin_reference.shape == (t.size, 4)
    assert guide.spin_bandwidth == pytest.approx(0.6)


def test_imu_attitude_on_ideal_sensors(drive):
    """IMU only, ideal sensors: roll and pitch in the load band from the gyro within 3e-3
    (measured 1.1e-3, 1.3e-3; the 200 Hz gyro's interpolation), with no height sensor the heave
    keeps its band content above its 0.1 Hz cut-off within 0.25 (F_L(0.5 Hz) ~ 0.13)."""
    t, w, c, veh = drive
    guide, info = E.guidance_from_sensors(_sensors(drive, IDEAL), t, w, veh, "imu")
    err = band_error(c["pose"].T, info["reference"].T, H, skip=1.5)
    assert err[3] <= 3e-3 and err[4] <= 3e-3, err
    assert err[2] <= 0.25, err


def _split(rec: S.SensorRecords, edges):
    """Sensor records cut at the times ``edges`` (list of windows of each sensor)."""
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        parts = {}
        for name in ("odom", "imu", "joints"):
            r = getattr(rec, name)
            if r is None:
                parts[name] = None
                continue
            sel = (r.t >= lo) & (r.t < hi)
            kw = {}
            for f in r.__dataclass_fields__:
                v = getattr(r, f)
                kw[f] = None if v is None else v[sel]
            parts[name] = type(r)(**kw) if sel.any() else None
        out.append(parts)
    return out


@pytest.mark.parametrize("setup", ["ins", "imu", "wheels"])
def test_streaming_equals_batch_bit_for_bit(drive, setup):
    t, w, c, veh = drive
    n = 1600
    t, w = t[:n], w[:, :n]
    rec = _sensors(drive)
    guide, info = E.guidance_from_sensors(rec, t, w, veh, setup)
    model = info["model"]
    for win in (1, 7, 50, n):
        s = E.SensorGuideStream(model, float(t[0]), H, setup)
        # sensor messages split at times unrelated to the wrench windows (offset 0.37 ms)
        k_edges = list(range(0, n, win)) + [n]
        t_edges = [-1.0] + [t[0] + k * H + 3.7e-4 for k in k_edges[1:-1]] + [1e9]
        sens = _split(rec, t_edges)
        refs, spins, first = [], [], []
        for (k0, k1), sp in zip(zip(k_edges[:-1], k_edges[1:]), sens):
            i, r, q = s.push(w[:, k0:k1], odom=sp["odom"] if setup == "ins" else None,
                             imu=sp["imu"] if setup != "wheels" else None, joints=sp["joints"])
            first.append(i)
            refs.append(r)
            spins.append(q)
        i, r, q = s.finish()
        refs.append(r)
        spins.append(q)
        ref, spin = np.concatenate(refs), np.concatenate(spins)
        assert ref.shape == (n, 6)
        np.testing.assert_array_equal(ref, info["reference"], err_msg=f"window {win}")
        np.testing.assert_array_equal(spin, info["spin_reference"], err_msg=f"window {win}")
        x0 = E.initial_state_from_guidance(model, w[:, 0], s.first,
                                           start=s.start_fit_input(w, ref, spin))
        np.testing.assert_array_equal(x0, info["x0"])


def test_bad_input_names_what_is_missing(drive):
    t, w, c, veh = drive
    rec = _sensors(drive)
    only_wheels = S.SensorRecords(joints=rec.joints)
    with pytest.raises(ValueError, match="odometry"):
        E.guidance_from_sensors(only_wheels, t, w, veh, "ins")
    with pytest.raises(ValueError, match="IMU"):
        E.guidance_from_sensors(only_wheels, t, w, veh, "imu")
    with pytest.raises(ValueError, match="wheel angles"):
        E.guidance_from_sensors(S.SensorRecords(odom=rec.odom, imu=rec.imu), t, w, veh, "ins")
    with pytest.raises(ValueError, match="set-up"):
        E.guidance_from_sensors(rec, t, w, veh, "gps")
    with pytest.raises(ValueError, match="estimator config: unknown key 'imu.cutoff'"):
        E.guidance_from_sensors(rec, t, w, veh, "imu", config={"imu": {"cutoff": 1.0}})
    _, info = E.guidance_from_sensors(only_wheels, t, w, veh, "auto")
    assert info["setup"] == "wheels"
    _, info = E.guidance_from_sensors(rec, t, w, veh, "auto")
    assert info["setup"] == "ins"


# ------------------------------------------------------------------ end to end
#: spindle z band error (0.5-50 Hz, t >= 1.5 s of the 3 s slice, worst wheel) per set-up:
#: measured ins 2-4 % (seeds 1-5; on the 10 s drive 2.1 % mean: the start transient of the
#: INS's first-sample noise weighs more on 3 s), imu ~11 %, wheels ~14 % (truth-guided
#: 0.01 %); bounds with margin
Z_BAND_BOUND = {"ins": 0.06, "imu": 0.2, "wheels": 0.3}


@pytest.mark.parametrize("setup", ["ins", "imu", "wheels"])
def test_truth_stripped_drive_inverts_and_theorem2_holds(drive, setup):
    from roadcalc_ros.core.method.coupled import simulate_coupled, surrogate_start
    from roadcalc_ros.core.method.step1 import Step1Stream
    from roadcalc_ros.core.method.twostep import TwoStepConfig, two_step, WHEELS
    from roadcalc_ros.io.config import load_surrogate
    t, w, c, veh = drive
    rec = _sensors(drive)
    guide, info = E.guidance_from_sensors(rec, t, w, veh, setup)
    model, x0 = info["model"], info["x0"]
    s = Step1Stream(model, H, x0, guide=guide, t0=float(t[0]))
    parts = [s.push(w), s.finish()]
    pos, vel, acc = (np.concatenate([p[i] for p in parts], axis=1) for i in (1, 2, 3))
    assert np.all(np.isfinite(pos))
    ez = band_error(c["sp"][:, :, 2], pos[:, :, 2], H, skip=1.5)
    assert ez.max() <= Z_BAND_BOUND[setup], ez
    sur = dict(load_surrogate())
    sur.pop("_source", None)
    cfg = TwoStepConfig(vehicle=veh, surrogate=sur, target_speed=info["target_speed"])
    r = two_step(cfg, t, w, states=(pos, vel, acc))
    qb0, vb0 = surrogate_start(cfg.surrogate_model, pos[:, 0], vel[:, 0], acc[:, 0],
                               wrench0=w[:, 0])
    ab = simulate_coupled(model, cfg.surrogate_model, t, r.u, x0, qb0, vb0, guide=guide)
    e = np.array([[rms_error(w[j, :, ch], ab.wrench[j, :, ch]) for ch in range(6)]
                  for j in range(4)])
    assert e[:, :3].max() <= 1e-3, (setup, e)
    assert e[:, 3:].max() <= 1e-2, (setup, e)


def test_live_step1_with_guidance_table_equals_offline(drive):
    """Guidance rows streamed into a GuidanceTable (Guide callables) give the same step 1 as
    the offline arrays, bit for bit (a live vehicle node's path)."""
    from roadcalc_ros.core.method.step1 import Guide, Step1Stream
    t, w, c, veh = drive
    n = 1300
    t, w = t[:n], w[:, :n]
    rec = _sensors(drive)
    guide, info = E.guidance_from_sensors(rec, t, w, veh, "ins")
    model, x0 = info["model"], info["x0"]
    s_off = Step1Stream(model, H, x0, guide=guide, t0=float(t[0]))
    off = [s_off.push(w), s_off.finish()]
    pos_off = np.concatenate([p[1] for p in off], axis=1)
    acc_off = np.concatenate([p[3] for p in off], axis=1)
    table = E.GuidanceTable(float(t[0]), H)
    g2 = Guide(horizontal_bandwidth=guide.horizontal_bandwidth,
               vertical_bandwidth=guide.vertical_bandwidth, spin_bandwidth=guide.spin_bandwidth,
               reference=table.pose, spin_reference=table.spin)
    s_live = Step1Stream(model, H, x0, guide=g2, t0=float(t[0]))
    out, fed = [], 0
    for k0 in range(0, n, 37):
        table.extend(info["reference"][k0:k0 + 37], info["spin_reference"][k0:k0 + 37])
        k1 = table.n_rows                     # wrench samples with guidance rows
        out.append(s_live.push(w[:, fed:k1]))
        fed = k1
        table.release(s_live.n_emitted)
    table.close()
    out.append(s_live.finish())
    pos = np.concatenate([p[1] for p in out], axis=1)
    acc = np.concatenate([p[3] for p in out], axis=1)
    np.testing.assert_array_equal(pos, pos_off)
    np.testing.assert_array_equal(acc, acc_off)
    with pytest.raises(ValueError, match="guidance row"):
        E.GuidanceTable(0.0, H).pose(0.0)


def test_band_error_metric():
    """core.metrics.band_error: a zero-phase band-pass (0.5-50 Hz) passes an in-band sine
    unchanged and removes the road's long wavelengths (0.05 Hz) and content above 50 Hz, so
    an error made only of those is not counted (the filter's end transients are trimmed)."""
    t = np.arange(20000) * H
    ref = np.sin(2 * np.pi * 5.0 * t)
    slow = 0.5 * np.sin(2 * np.pi * 0.05 * t)
    fast = 0.1 * np.sin(2 * np.pi * 200.0 * t)
    k = slice(5000, 15000)                       # away from the filter's end effects
    from roadcalc_ros.core.metrics import band_filter
    np.testing.assert_allclose(band_filter(ref, H)[k], ref[k], atol=2e-3)
    assert band_error(ref, ref + slow + fast, H, skip=5.0, trim=5.0) <= 1e-3
    assert band_error(ref, ref + slow + fast, H, trim=0.0) > 5e-3     # end transients counted
    assert band_error(ref, 1.1 * ref, H, skip=5.0, trim=5.0) == pytest.approx(0.1, rel=2e-3)


def _deflections(x):
    """Carriers' positions relative to the chassis CG in chassis axes, z (4,) [m], and their
    relative vertical velocities (4,) [m/s] (the chassis' rotation taken out)."""
    from roadcalc_ros.core.models.vehicle import rotation_zyx
    P, V = x[0:15].reshape(5, 3), x[30:45].reshape(5, 3)
    R0 = rotation_zyx(x[15:18])
    w0 = R0 @ x[45:48]
    r = (P[1:] - P[0]) @ R0
    v = (V[1:] - V[0] - np.cross(w0, P[1:] - P[0])) @ R0
    return r[:, 2], v[:, 2]


@pytest.mark.parametrize("setup", ["ins", "imu"])
@pytest.mark.parametrize("k0", [0, 700])
def test_start_state_fit_finds_the_suspension_state(drive, setup, k0):
    """The quasi-static start (carriers at rest relative to the chassis under the first loads)
    puts the dampers' share of the load into the springs; fitted to the chassis motion the
    inertial sensors see over 0.5 s, the deflections' heave, roll and pitch modes (orthonormal
    coefficients) come within 10 mm of the truth's and at least 3x closer than the
    quasi-static ones (37-52 mm off; measured 4.2-14x), from two start samples of the drive;
    the warp mode is not fitted."""
    from roadcalc_ros.core.method.step1 import state_from_truth
    t, w, c, veh = drive
    t, w = t[k0:k0 + 1500], w[:, k0:k0 + 1500]
    cut = (t, w, {k: v[..., k0:k0 + 1500, :] if k in ("sp", "sv", "T") and v.ndim == 3 else
                  (v[:, k0:k0 + 1500] if k == "T" else v[k0:k0 + 1500]) for k, v in c.items()},
           veh)
    rec = _sensors(cut)
    guide, info = E.guidance_from_sensors(rec, t, w, veh, setup)
    model = info["model"]
    s = E.SensorGuideStream(model, float(t[0]), H, setup)
    s.push(w, odom=rec.odom if setup == "ins" else None, imu=rec.imu, joints=rec.joints)
    s.finish()
    x_qs = E.initial_state_from_guidance(model, w[:, 0], s.first)
    x_fit = info["x0"]
    cc = cut[2]
    x_true = state_from_truth(model, cc["pose"][0], cc["vel"][0], cc["sp"][:, 0], cc["sv"][:, 0],
                              float(np.sum(cc["T"][:, 0])))
    d_true = _deflections(x_true)[0]
    e_qs = _deflections(x_qs)[0] - d_true
    e_fit = _deflections(x_fit)[0] - d_true
    # heave, roll, pitch modes (the fitted ones) and the warp mode (no chassis coordinate
    # moves with it: left at its quasi-static value)
    m_qs, m_fit = E._MODES @ e_qs, E._MODES @ e_fit
    warp = np.array([0.5, -0.5, -0.5, 0.5])
    assert np.max(np.abs(m_fit)) < 1e-2, (m_qs, m_fit)
    assert np.linalg.norm(m_fit) * 3.0 < np.linalg.norm(m_qs), (m_qs, m_fit)
    assert warp @ e_fit == pytest.approx(warp @ e_qs, abs=1e-9)
    # the fit off: the quasi-static start
    g2, i2 = E.guidance_from_sensors(rec, t, w, veh, setup, config={"start_fit": 0})
    np.testing.assert_allclose(i2["x0"], x_qs, rtol=0, atol=1e-9)
