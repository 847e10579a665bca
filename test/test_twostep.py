"""The two-step procedure offline (core/method/twostep.py; paper §3.1, eqs. 36, 45-47).

References: the streaming pieces the node suite runs (Step1Stream, SurrogateInverter) must give
the offline result to rounding for any window size (issue 5 §2: <= 1e-9 relative); eq. 47 holds
at the samples to the inversion's accuracy (Radau IIA, Hairer & Wanner, Solving ODEs II, §VII.4);
a virtual measurement (core.virtual.measure) is the drive, its /truth the step-1 reference.
"""
import numpy as np
import pytest

from roadcalc_ros.core.virtual import measure
from roadcalc_ros.core.models.road import parse_road_spec
from roadcalc_ros.core.models.surrogates.diagonal import invert_surrogate
from roadcalc_ros.core.method.twostep import (Step1Reference, TwoStepConfig, make_inverter,
                                       make_step1_stream, two_step, WHEELS)
from roadcalc_ros.io.config import load_config_file, load_surrogate, load_vehicle


def _surrogate():
    s = dict(load_surrogate())
    s.pop("_source", None)
    return s


@pytest.fixture(scope="module")
def drive():
    """1.2 s virtual measurement of VehicleRef on an ISO 8608 class C road at 50 km/h."""
    vp = load_vehicle("ref")
    res = measure.virtual_measurement(vp, load_config_file("tire.yaml"),
                                      parse_road_spec("iso8608:C", seed=2), speed_kmh=50.0,
                                      duration=1.2, rate=1000.0)
    ref = Step1Reference(t=res.t, chassis_pose=res.chassis_pose,
                         chassis_velocity=res.chassis_velocity, spindle_pos=res.spindle_pos,
                         spindle_vel=res.spindle_vel, drive_torque=res.drive_torque,
                         target_speed=50.0 / 3.6)
    cfg = TwoStepConfig(vehicle=vp, surrogate=_surrogate())
    return dict(res=res, ref=ref, cfg=cfg, out=two_step(cfg, res.t, res.wrench, reference=ref))


def test_shapes_and_eq47_residual(drive):
    r, res = drive["out"], drive["res"]
    n = res.t.size
    for a in (r.pos, r.vel, r.acc, r.u, r.q_b, r.v_b, r.residual):
        assert a.shape == (4, n, 6)
    # eq. 47 at the samples: V - v_REF ~ 0 (1e-8 N on ~4 kN loads)
    assert np.abs(r.residual).max() <= 1e-6 * np.abs(res.wrench).max()
    assert r.x0.shape == (69,) and r.target_speed == pytest.approx(50.0 / 3.6)
    assert not r.step1_skipped


def test_step1_follows_the_truth(drive):
    """Step 1 from the truth start state, guided by the truth: vertical spindle motion within
    2 % of its RMS (issue 4 §5 asks 1 % on long drives, test_step1.py; this 1.2 s drive is
    mostly the start transient, measured 1.3 % at most)."""
    r, res = drive["out"], drive["res"]
    z = res.spindle_pos[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    assert np.all(np.sqrt(np.mean((r.pos[:, :, 2] - z) ** 2, axis=1)) <= 0.02 * rms)


@pytest.mark.parametrize("window", [1, 7, 50, "random"])
def test_streams_equal_offline(drive, window):
    """The node suite's pieces, fed window by window, reproduce two_step to <= 1e-9."""
    r, res, cfg, ref = drive["out"], drive["res"], drive["cfg"], drive["ref"]
    n = res.t.size
    if window == "random":
        rng = np.random.default_rng(5)
        sizes = list(rng.integers(1, 40, size=n))
    else:
        sizes = [window] * n
    s = make_step1_stream(cfg, float(res.t[0]), 1e-3, res.wrench[:, 0], ref)
    invs = [make_inverter(cfg, w, 1e-3) for w in WHEELS]
    u_parts = [[] for _ in WHEELS]
    pos_parts = []

    def feed(out):
        first, p, v, a = out
        if p.shape[1] == 0:
            return
        pos_parts.append(p)
        k = first
        for j, inv in enumerate(invs):
            u_parts[j].append(inv.push(p[j], v[j], a[j], res.wrench[j, k:k + p.shape[1]])[1])

    k = 0
    for sz in sizes:
        if k >= n:
            break
        feed(s.push(res.wrench[:, k:k + sz]))
        k += sz
    feed(s.finish())
    for j, inv in enumerate(invs):
        u_parts[j].append(inv.finish()[1])
    pos = np.concatenate(pos_parts, axis=1)
    u = np.stack([np.concatenate(p) for p in u_parts])
    scale_p = np.abs(r.pos).max()
    assert np.abs(pos - r.pos).max() <= 1e-9 * scale_p
    scale_u = np.abs(r.u).max(axis=1, keepdims=True)
    assert np.all(np.abs(u - r.u) <= 1e-9 * scale_u + 1e-15)


def test_states_given_skips_step1(drive):
    r, res, cfg = drive["out"], drive["res"], drive["cfg"]
    again = two_step(cfg, res.t, res.wrench, states=(r.pos, r.vel, r.acc))
    assert again.step1_skipped and again.x0 is None
    np.testing.assert_array_equal(again.u, r.u)
    one = invert_surrogate(cfg.surrogate_model.params["rl"], res.t, r.pos[2], r.vel[2], r.acc[2],
                           res.wrench[2])
    np.testing.assert_allclose(one.u, r.u[2], rtol=0, atol=1e-12 * np.abs(r.u[2]).max())


def test_without_reference_needs_speed(drive):
    res, cfg = drive["res"], drive["cfg"]
    with pytest.raises(ValueError, match="target speed"):
        two_step(cfg, res.t, res.wrench)
    cfg2 = TwoStepConfig(vehicle=cfg.vehicle, surrogate=cfg.surrogate, target_speed=50 / 3.6,
                         initial_speed=40 / 3.6)
    r = two_step(cfg2, res.t[:200], res.wrench[:, :200])
    assert np.all(np.isfinite(r.u))


def test_validation(drive):
    res, cfg, ref = drive["res"], drive["cfg"], drive["ref"]
    with pytest.raises(ValueError, match=r"'wrench' must have shape \(4, 10, 6\)"):
        two_step(cfg, res.t[:10], res.wrench[:, :11])
    bad = res.wrench[:, :20].copy()
    bad[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match="wheel fr, sample 4, channel 2"):
        two_step(cfg, res.t[:20], bad, reference=ref)
    t = res.t[:20].copy()
    t[7] += 5e-4
    with pytest.raises(ValueError, match="uniform"):
        two_step(cfg, t, res.wrench[:, :20], reference=ref)
    with pytest.raises(ValueError, match="states.vel"):
        two_step(cfg, res.t[:20], res.wrench[:, :20],
                 states=(np.zeros((4, 20, 6)), np.zeros((4, 19, 6)), np.zeros((4, 20, 6))))
    with pytest.raises(ValueError, match="no sample at t0"):
        two_step(cfg, res.t[:20] + 5.0, res.wrench[:, :20], reference=ref)
    with pytest.raises(ValueError, match="target_speed"):
        TwoStepConfig(vehicle=cfg.vehicle, surrogate=cfg.surrogate, target_speed=-1.0)
    with pytest.raises(ValueError, match="k_body"):
        TwoStepConfig(vehicle=cfg.vehicle, surrogate={"surrogate": {"mass": [1] * 6}})
    with pytest.raises(ValueError, match="wheel"):
        make_inverter(cfg, "xx", 1e-3)
    with pytest.raises(ValueError, match="chassis_pose"):
        Step1Reference(t=res.t, chassis_pose=res.chassis_pose[:, :5],
                       chassis_velocity=res.chassis_velocity)
