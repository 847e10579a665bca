"""Step 1 (force-excited simulation of system A, paper eq. 36 / 48) on a synthetic drive.

The truth is the vehicle model itself driven over a two-track bumpy road by a linear point-contact
tire (vertical spring-damper without tension, slip dampers) and the PI driver accelerating from
12 to 14 m/s - a small "virtual measurement" made inside the test.  Its sampled spindle loads are
the input of step 1.  Acceptance figures from issue 4 §5: vertical spindle displacement error
<= 1 % of its RMS, x-position drift <= 1 cm over 10 s.  Streaming equals batch to 1e-9 for any
window sizes.  Interpolation and RK4 are O(h^4): the error against an exactly excited reference
shrinks ~16x when h halves (Hairer, Norsett, Wanner, Solving ODEs I, §II.1).
"""
import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from test_vehicle import load_vehicle  # noqa: E402

from roadcalc_ros.core.method.step1 import Guide, Step1Stream, simulate_step1  # noqa: E402
from roadcalc_ros.core.models.vehicle import VehicleModel, integrate_fixed  # noqa: E402

K_T, C_T, C_SLIP, C_LAT = 2.2e5, 300.0, 3000.0, 3000.0   # test tire [N/m, N s/m, N s/m, N s/m]
NOGUIDE = Guide(0.0, 1.0, 0.0, 1.0)                      # pure force-excited run


def make_road(seed=3):
    """Two tracks (left, right) of 15 random sines, wavelengths 1-25 m, faded in over 1.5-5.5 m."""
    rng = np.random.default_rng(seed)
    xs = np.arange(-5.0, 200.0, 0.01)
    lam = rng.uniform(1.0, 25.0, 15)
    ph = rng.uniform(0.0, 2 * np.pi, (2, 15))
    amp = 0.0025 * np.sqrt(lam)
    ramp = np.clip((xs - 1.5) / 4.0, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    tracks = [ramp * np.sum(amp[:, None] * np.sin(2 * np.pi * xs[None, :] / lam[:, None]
                                                  + ph[s][:, None]), axis=0) for s in (0, 1)]
    return xs, tracks


def tire_fn(model, xs, tracks):
    R = model.R_w
    zs = model.static_wheel_loads()[:, 2]

    def fn(t, x):
        P = x[3:15].reshape(4, 3)
        V = x[33:45].reshape(4, 3)
        zr = np.array([np.interp(P[j, 0], xs, tracks[j % 2]) for j in range(4)])
        w = np.zeros((4, 6))
        w[:, 2] = np.maximum(K_T * (zr + R - P[:, 2]) + zs - C_T * V[:, 2], 0.0)
        spin = x[49:60:3] + x[64:68]                     # absolute spin rate [rad/s]
        w[:, 0] = -C_SLIP * (V[:, 0] - spin * R)
        w[:, 1] = -C_LAT * V[:, 1]
        w[:, 4] = -R * w[:, 0]                           # contact R below the wheel centre
        w[:, 3] = R * w[:, 1]
        return w
    return fn


@pytest.fixture(scope="module")
def drive():
    """10 s at 1 kHz: truth states X, loads W (4, n, 6), spindle truth."""
    m = VehicleModel(load_vehicle("ref"), target_speed=14.0)
    xs, tracks = make_road()
    fn = tire_fn(m, xs, tracks)
    x0 = m.initial_state(12.0)
    t, X = integrate_fixed(m, 0.0, x0, 1e-3, 10000, fn)
    W = np.array([fn(tk, xk) for tk, xk in zip(t, X)]).transpose(1, 0, 2)
    Xd = np.array([m.rhs(tk, X[k], W[:, k]) for k, tk in enumerate(t)])
    pos, vel, acc = m.spindle_state(X, Xd)
    return dict(m=m, t=t, X=X, W=W, pos=pos, vel=vel, acc=acc)


def test_step1_matches_truth(drive):
    m, t, W, pos = drive["m"], drive["t"], drive["W"], drive["pos"]
    # assumed known: the drive's initial state (the measurement started from initial_state(12))
    # and the chassis pose during the drive (ref. 27); the driver state must match the drive's,
    # else the rear-wheel spin drifts (spin is neutral under prescribed torques)
    x0 = m.initial_state(12.0)
    ref = m.chassis_pose(drive["X"])                    # known chassis motion (ref. 27)
    r = simulate_step1(m, t, W, x0, guide=Guide(reference=ref))
    assert r.pos.shape == r.vel.shape == r.acc.shape == (4, t.size, 6)
    z_true = pos[:, :, 2]
    rms = np.sqrt(np.mean((z_true - z_true.mean(axis=1, keepdims=True)) ** 2, axis=1))
    err = np.sqrt(np.mean((r.pos[:, :, 2] - z_true) ** 2, axis=1))
    assert np.all(rms > 0.015)                          # a real excitation (~2 cm)
    assert np.all(err <= 0.01 * rms)                    # issue 4 §5: <= 1 % of the RMS
    assert np.abs(r.pos[:, :, 0] - pos[:, :, 0]).max() <= 0.01   # x drift <= 1 cm in 10 s
    # velocity / acceleration of the spindles follow as well
    vz, az = drive["vel"][:, :, 2], drive["acc"][:, :, 2]
    assert np.all(np.sqrt(np.mean((r.vel[:, :, 2] - vz) ** 2, axis=1)) <= 0.01 * vz.std(axis=1))
    assert np.all(np.sqrt(np.mean((r.acc[:, :, 2] - az) ** 2, axis=1)) <= 0.01 * az.std(axis=1))


def test_unguided_drift_is_unstable_in_roll(drive):
    """Without guidance the force-excited car diverges (inverted pendulum, module docstring)."""
    m, t, W, pos = drive["m"], drive["t"][:4001], drive["W"][:, :4001], drive["pos"]
    r = simulate_step1(m, t, W, drive["X"][0], guide=NOGUIDE)
    e = np.abs(r.pos[:, :, 2] - pos[:, :4001, 2]).max(axis=0)
    # error grows roughly like exp(sqrt(m_s g h / I_x) t), rigid-car estimate
    # sqrt(1350 * 9.81 * 0.24 / 600) = 2.3 1/s (suspension compliance lowers it): > 5x per second
    assert e[4000] > 5.0 * e[3000] > 0.0


@pytest.mark.parametrize("windows", ["1", "7", "1000", "random"])
def test_stream_equals_batch(drive, windows):
    m, W = drive["m"], drive["W"][:, :1200]
    t = drive["t"][:1200]
    x0 = drive["X"][0]
    ref = m.chassis_pose(drive["X"][:1200])
    spin = drive["pos"][:, :1200, 4].T
    guide = Guide(reference=ref, spin_reference=spin)      # all guidance paths
    batch = simulate_step1(m, t, W, x0, guide=guide)
    n = t.size
    if windows == "random":
        rng = np.random.default_rng(11)
        sizes = []
        while sum(sizes) < n:
            sizes.append(int(rng.integers(1, 60)))
    else:
        sizes = [int(windows)] * (n // int(windows) + 1)
    s = Step1Stream(m, 1e-3, x0, guide=guide)
    got = []
    k = 0
    for sz in sizes:
        if k >= n:
            break
        first, p, v, a = s.push(W[:, k:k + sz])
        assert first == sum(g[1].shape[1] for g in got)      # contiguous output
        got.append((first, p, v, a))
        k += sz
        assert s.n_emitted >= min(k, n) - Step1Stream.lag or k < 4
    got.append(s.finish())
    for i, name in ((1, "pos"), (2, "vel"), (3, "acc")):
        out = np.concatenate([g[i] for g in got], axis=1)
        ref_ = getattr(batch, name)
        assert out.shape == ref_.shape
        scale = np.abs(ref_).max(axis=1, keepdims=True) + 1e-30
        assert np.abs(out - ref_).max() <= 1e-9 * scale.max()


def test_integration_order_four():
    """Step 1 vs. RK4 with exact (analytic) loads: the difference is O(h^4)."""
    m = VehicleModel(load_vehicle("ref"), target_speed=10.0)
    x0 = m.initial_state(10.0)
    wl = m.static_wheel_loads()
    amp = np.array([200.0, 100.0, 800.0, 20.0, 50.0, 10.0])

    def wrench(t):
        ph = np.arange(4)[:, None] * 0.7 + np.arange(6)[None, :] * 0.3
        return wl + amp * np.sin(2 * np.pi * 3.0 * t + ph)

    errs = []
    for h in (2e-3, 1e-3):
        n = int(round(0.4 / h))
        t = h * np.arange(n + 1)
        _, X = integrate_fixed(m, 0.0, x0, h, n, lambda tt, xx: wrench(tt))
        W = np.array([wrench(tk) for tk in t]).transpose(1, 0, 2)
        r = simulate_step1(m, t, W, x0, guide=Guide(0.0, 1.0, 0.0, 1.0))
        pos, _, _ = m.spindle_state(X)
        errs.append(np.abs(r.pos[:, :, :3] - pos[:, :, :3]).max())
    assert 10.0 < errs[0] / errs[1] < 24.0             # 2^4 = 16


def test_lag_and_short_drives(drive):
    m, W, x0 = drive["m"], drive["W"], drive["X"][0]
    with pytest.warns(RuntimeWarning, match="without a reference chassis motion"):
        s = Step1Stream(m, 1e-3, x0)
    assert s.push(W[:, :3])[1].shape == (4, 0, 6)       # < 4 samples: nothing yet
    first, p, _, _ = s.push(W[:, 3:10])
    assert (first, p.shape[1]) == (0, 10 - Step1Stream.lag)
    first, p, _, _ = s.finish()
    assert (first, p.shape[1]) == (8, 2)
    # drives shorter than 4 samples use linear midpoints; batch works down to n = 2
    r = simulate_step1(m, np.array([0.0, 1e-3]), W[:, :2], x0, guide=NOGUIDE)
    assert r.pos.shape == (4, 2, 6)


def test_step1_validation(drive):
    m, W, x0 = drive["m"], drive["W"], drive["X"][0]
    t = drive["t"]
    with pytest.raises(ValueError, match="wrench_window"):
        Step1Stream(m, 1e-3, x0, guide=NOGUIDE).push(W[:, :5, :5])
    bad = W[:, :5].copy()
    bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"wheel 2, sample 3"):
        Step1Stream(m, 1e-3, x0, guide=NOGUIDE).push(bad)
    s = Step1Stream(m, 1e-3, x0, guide=NOGUIDE)
    s.finish()
    with pytest.raises(ValueError, match="finished"):
        s.push(W[:, :5])
    with pytest.raises(ValueError, match="sample_period"):
        Step1Stream(m, 0.0, x0)
    with pytest.raises(ValueError, match="'x0'"):
        Step1Stream(m, 1e-3, x0[:10])
    tt = t[:10].copy()
    tt[5] += 3e-4
    with pytest.raises(ValueError, match=r"uniform \(deviation at index 5\)"):
        simulate_step1(m, tt, W[:, :10], x0)
    with pytest.raises(ValueError, match=r"shape \(4, 10, 6\)"):
        simulate_step1(m, t[:10], W[:, :11], x0)
    with pytest.raises(ValueError, match="reference"):
        Guide(reference=np.zeros((10, 4)))
    with pytest.raises(ValueError, match="vertical_bandwidth"):
        Guide(vertical_bandwidth=-1.0)
    with pytest.raises(ValueError, match="sample 10 needed"):
        simulate_step1(m, t[:20], W[:, :20], x0, guide=Guide(reference=np.zeros((10, 6))))


def test_spin_guidance_repairs_driver_mismatch(drive):
    """x0 from the first sample gets the driver integrator wrong (the truth driver starts with
    the P torque, the first sample shows no slip yet): unguided, the rear spin drifts without
    bound; guided by the known spindle ry angles it follows the truth."""
    m, n = drive["m"], 4001
    t, W, X, pos = drive["t"][:n], drive["W"][:, :n], drive["X"][:n], drive["pos"][:, :n]
    x0 = m.initial_state(12.0, W[:, 0])
    assert abs(m.drive_torque(x0) - m.drive_torque(X[0])) > 1000.0      # N m mismatch
    ref = m.chassis_pose(X)
    bad = simulate_step1(m, t, W, x0, guide=Guide(reference=ref))
    assert np.abs(bad.pos[2:, :, 4] - pos[2:, :, 4]).max() > 100.0      # rad, rear spin drift
    good = simulate_step1(m, t, W, x0, guide=Guide(reference=ref,
                                                   spin_reference=pos[:, :, 4].T))
    err = np.abs(good.pos[:, :, 4] - pos[:, :, 4])
    assert err[:, -1000:].max() < 0.01                                  # rad, last second
    z = pos[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    late = slice(2000, None)                            # after the guidance transient (2 s)
    assert np.all(np.sqrt(np.mean((good.pos[:, late, 2] - z[:, late]) ** 2, axis=1))
                  <= 0.01 * rms)


def test_state_from_truth(drive):
    """x0 rebuilt from recorded truth (chassis pose/rate, spindle pos/vel, drive torque) at a
    quasi-static moment (1 s into the drive) is close to the true state; step 1 from it meets
    the acceptance figures."""
    from roadcalc_ros.core.method.step1 import state_from_truth
    from roadcalc_ros.core.models.vehicle import euler_rates
    m, X = drive["m"], drive["X"]
    k0, k1 = 1000, 5001
    pose = m.chassis_pose(X)
    cvel = np.concatenate((X[:, 30:33], euler_rates(X[:, 15:18], X[:, 45:48])), axis=1)
    x0 = state_from_truth(m, pose[k0], cvel[k0], drive["pos"][:, k0], drive["vel"][:, k0],
                          m.drive_torque(X[k0]))
    np.testing.assert_allclose(x0[:30], X[k0, :30], atol=2e-3)  # carrier pitch ~ wind-up
    np.testing.assert_allclose(x0[30:60], X[k0, 30:60], atol=1e-2)
    assert m.drive_torque(x0) == pytest.approx(m.drive_torque(X[k0]), abs=1e-6)
    pos = drive["pos"][:, k0:k1]
    r = simulate_step1(m, drive["t"][k0:k1], drive["W"][:, k0:k1], x0,
                       guide=Guide(reference=pose[k0:k1], spin_reference=pos[:, :, 4].T))
    z = pos[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    assert np.all(np.sqrt(np.mean((r.pos[:, :, 2] - z) ** 2, axis=1)) <= 0.01 * rms)
    assert np.abs(r.pos[:, :, 0] - pos[:, :, 0]).max() <= 0.01
    with pytest.raises(ValueError, match="spindle_vel"):
        state_from_truth(m, pose[0], cvel[0], drive["pos"][:, 0], drive["vel"][:2, 0])


def test_step1_on_virtual_measurement():
    """Step 1 on a virtual measurement (core.virtual.measure: detailed tires with lift-off and
    enveloping, ISO 8608 class C road with a cleat, 50 km/h): started from the recorded truth,
    guided by the recorded chassis pose and spindle ry, it reproduces the recorded spindle
    motion (issue 4 §5 figures)."""
    import yaml
    from roadcalc_ros.core.virtual import measure
    from roadcalc_ros.core.models.road import parse_road_spec
    from roadcalc_ros.core.method.step1 import state_from_truth
    root = pathlib.Path(__file__).resolve().parents[1]
    vp = yaml.safe_load((root / "config" / "vehicles" / "ref.yaml").read_text())
    tp = yaml.safe_load((root / "config" / "tire.yaml").read_text())
    road = parse_road_spec("iso8608:C+cleat@30:0.02x0.1", seed=0)
    res = measure.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=4.0, rate=1000.0)
    m = VehicleModel(vp, target_speed=50.0 / 3.6)
    sp = res.spindle_pos
    x0 = state_from_truth(m, res.chassis_pose[0], res.chassis_velocity[0], sp[:, 0],
                          res.spindle_vel[:, 0], res.drive_torque[0])
    r = simulate_step1(m, res.t, res.wrench_true, x0,
                       guide=Guide(reference=res.chassis_pose, spin_reference=sp[:, :, 4].T))
    z = sp[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    assert np.all(np.sqrt(np.mean((r.pos[:, :, 2] - z) ** 2, axis=1)) <= 0.01 * rms)
    assert np.abs(r.pos[:, :, 0] - sp[:, :, 0]).max() <= 0.01


def test_callable_reference_matches_samples(drive):
    """A reference given as a function of time (pose and rate, (12,)) guides like the samples."""
    m, n = drive["m"], 1001
    t, W, X = drive["t"][:n], drive["W"][:, :n], drive["X"][:n]
    pose = m.chassis_pose(X)
    rate = np.gradient(pose, t, axis=0)

    def ref_fn(tt):
        return np.concatenate([[np.interp(tt, t, c) for c in pose.T],
                               [np.interp(tt, t, c) for c in rate.T]])

    a = simulate_step1(m, t, W, X[0], guide=Guide(reference=pose))
    b = simulate_step1(m, t, W, X[0], guide=Guide(reference=ref_fn))
    assert np.abs(a.pos[:, :, 2] - b.pos[:, :, 2]).max() < 1e-5      # m
    with pytest.raises(ValueError, match=r"must return shape \(12,\)"):
        simulate_step1(m, t[:10], W[:, :10], X[0], guide=Guide(reference=lambda tt: np.zeros(6)))
