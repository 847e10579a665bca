"""Compiled kernels (core/kernels, issue 12) against the numpy/Python reference path.

The kernels repeat the reference's operations in the same order (no fastmath, no FMA), so on a
drive the compiled path must give the reference's numbers bit for bit; the issue's bound is
1e-12 relative, we assert equality where the kernel is a line-for-line copy.
"""

import os

import numpy as np
import pytest

from roadcalc_ros.core import kernels
from roadcalc_ros.core.virtual import measure
from roadcalc_ros.core.models.road import parse_road_spec
from roadcalc_ros.core.method.step1 import Guide, Step1Stream
from roadcalc_ros.core.method.twostep import Step1Reference, TwoStepConfig, make_step1_stream, two_step
from roadcalc_ros.io.config import load_config_file, load_surrogate, load_vehicle


def _surrogate():
    s = dict(load_surrogate())
    s.pop("_source", None)
    return s


@pytest.fixture(scope="module")
def drive():
    """0.8 s virtual measurement of VehicleRef, ISO 8608 class C, 50 km/h (reference path)."""
    vp = load_vehicle("ref")
    with kernels.using("numpy"):
        res = measure.virtual_measurement(vp, load_config_file("tire.yaml"),
                                          parse_road_spec("iso8608:C", seed=4), speed_kmh=50.0,
                                          duration=0.8, rate=1000.0)
    ref = Step1Reference(t=res.t, chassis_pose=res.chassis_pose,
                         chassis_velocity=res.chassis_velocity, spindle_pos=res.spindle_pos,
                         spindle_vel=res.spindle_vel, drive_torque=res.drive_torque,
                         target_speed=50.0 / 3.6)
    return dict(res=res, ref=ref, cfg=TwoStepConfig(vehicle=vp, surrogate=_surrogate()))


def test_the_reference_paths_elementary_functions_are_libms():
    """The precondition of the bit-for-bit tests below: numpy's float64 elementary functions,
    which the reference path calls on arrays, give libm's values (the math module's, what the
    compiled kernels call) - on a CPU with AVX-512 only without numpy's AVX-512 routines
    (test/conftest.py sets NPY_DISABLE_CPU_FEATURES; README "Speed")."""
    import math
    rng = np.random.default_rng(7)
    x = rng.uniform(-3.0, 3.0, 20000)
    y = rng.uniform(-3.0, 3.0, 20000)
    xp = np.abs(x) + 1e-3
    cases = {"sin": (np.sin(x), map(math.sin, x)), "cos": (np.cos(x), map(math.cos, x)),
             "tan": (np.tan(x), map(math.tan, x)), "exp": (np.exp(x), map(math.exp, x)),
             "log": (np.log(xp), map(math.log, xp)), "arctan": (np.arctan(x), map(math.atan, x)),
             "arcsin": (np.arcsin(x / 3), map(math.asin, x / 3)),
             "arctan2": (np.arctan2(x, y), map(math.atan2, x, y)),
             "power": (np.power(xp, 0.25), (math.pow(v, 0.25) for v in xp))}
    differ = {k: int(np.count_nonzero(a != np.fromiter(b, float))) for k, (a, b) in cases.items()}
    assert not any(differ.values()), (
        f"numpy's float64 functions differ from libm in the last bit (values of 20000): {differ}; "
        f"NPY_DISABLE_CPU_FEATURES={os.environ.get('NPY_DISABLE_CPU_FEATURES')!r}")


def test_mode_switch_and_environment(monkeypatch):
    with kernels.using("numpy"):
        assert not kernels.enabled()
    with kernels.using("compiled"):
        assert kernels.enabled()
    with pytest.raises(ValueError, match="numpy|compiled"):
        kernels.use("fast")
    before = kernels.mode()
    with pytest.raises(RuntimeError, match="inside"):
        with kernels.using("numpy" if before == "compiled" else "compiled"):
            assert kernels.mode() != before
            raise RuntimeError("inside")
    assert kernels.mode() == before          # using() restores the mode on an exception
    monkeypatch.setenv("ROADCALC_KERNELS", "bogus")
    with pytest.raises(ValueError, match="ROADCALC_KERNELS"):
        kernels._env_mode()
    monkeypatch.setenv("ROADCALC_KERNELS", "numpy")
    assert kernels._env_mode() == "numpy"


def test_vehicle_rhs_kernel_equals_reference(drive, kernels_as):
    """The compiled rhs of system A equals VehicleModel._rhs_lists bit for bit on drive states,
    with and without the guidance wrench and wheel torques."""
    from roadcalc_ros.core.method.twostep import make_model
    sa = kernels.get("system_a")              # the kernels_as variant (JIT or AOT)
    assert sa is kernels_as.module("system_a")
    model = make_model(drive["cfg"], drive["ref"])
    sc, r0, wp = sa.pack_vehicle(model)
    rng = np.random.default_rng(0)
    x0 = make_step1_stream(drive["cfg"], 0.0, 1e-3, drive["res"].wrench[:, 0], drive["ref"]).state
    for k in range(0, 800, 97):
        x = x0 + 1e-3 * rng.standard_normal(69) * (k > 0)
        w = np.ascontiguousarray(drive["res"].wrench[:, k])
        cw, wt = rng.standard_normal(6) * 100.0, rng.standard_normal(4) * 10.0
        for use_cw, use_wt in ((False, False), (True, False), (True, True)):
            want = model._rhs_lists(x.tolist(), w.tolist(), cw.tolist() if use_cw else None,
                                    wt.tolist() if use_wt else None)
            got = np.empty(69)
            sa.rhs(x, w, cw, use_cw, wt, use_wt, sc, r0, wp, got)
            np.testing.assert_array_equal(got, want)


def test_spindle_states_kernel_equals_reference(drive, kernels_as):
    """The compiled spindle states (issue 12: step 1's output per push) equal
    VehicleModel.spindle_state bit for bit: on the drive's step-1 states and derivatives
    (augmented, 73 columns, as Step1Stream passes them, and plain 69), and on states with
    large carrier attitudes (every branch of the Cardan rates' sines, cosines, tangents)."""
    from roadcalc_ros.core.method.twostep import make_model
    sa = kernels.get("system_a")
    model = make_model(drive["cfg"], drive["ref"])
    res = drive["res"]
    with kernels.using("numpy"):
        s = make_step1_stream(drive["cfg"], float(res.t[0]), 1e-3, res.wrench[:, 0], drive["ref"])
        s.record = []
        s.push(res.wrench)
    X = np.concatenate(s.record)                       # (n, 69) states of the drive
    XD = np.gradient(X, 1e-3, axis=0)                  # derivative-like rows
    rng = np.random.default_rng(3)
    wild = rng.uniform(-1.5, 1.5, (64, 73)) * rng.choice([1e-6, 1.0, 3.0], (64, 73))
    cases = [(X, XD), (np.hstack((X, X[:, :4])), np.hstack((XD, XD[:, :4]))),
             (wild, rng.standard_normal((64, 73)) * 50.0)]
    assert np.abs(X[:, 18:30]).max() > 1e-3             # the carriers do rotate on the drive
    for A, AD in cases:
        A, AD = np.ascontiguousarray(A), np.ascontiguousarray(AD)
        n = A.shape[0]
        got = [np.empty((4, n, 6)) for _ in range(3)]
        sa.spindle_states(A, AD, *got)
        want = model.spindle_state(A[:, :69], AD[:, :69])
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("spin", [True, False])
def test_step1_compiled_equals_reference_streamed(drive, spin, kernels_as):
    """Step 1 (RK4 + Guide with chassis and spin references) on the drive: compiled == numpy
    bit for bit, for the batch call and for windows of 1, 7 and 250 samples."""
    res, ref, cfg = drive["res"], drive["ref"], drive["cfg"]
    if not spin:
        ref = Step1Reference(t=ref.t, chassis_pose=ref.chassis_pose,
                             chassis_velocity=ref.chassis_velocity, spindle_pos=ref.spindle_pos,
                             spindle_vel=ref.spindle_vel, drive_torque=ref.drive_torque,
                             target_speed=ref.target_speed)
    w = res.wrench

    def run(mode, window):
        with kernels.using(mode):
            s = make_step1_stream(cfg, float(res.t[0]), 1e-3, w[:, 0], ref)
            if not spin:
                s = Step1Stream(s.model, 1e-3, s.state,
                                guide=Guide(reference=s.guide.reference), t0=float(res.t[0]))
            parts = [s.push(w[:, i:i + window]) for i in range(0, w.shape[1], window)]
            parts.append(s.finish())
            out = [np.concatenate([p[i] for p in parts], axis=1) for i in (1, 2, 3)]
            return out, s.state

    (pos0, vel0, acc0), x0 = run("numpy", w.shape[1])
    assert np.abs(pos0[:, :, 2]).max() > 0.2            # a real drive, not zeros
    for window in (w.shape[1], 1, 7, 250):
        (pos, vel, acc), x = run("compiled", window)
        np.testing.assert_array_equal(pos, pos0)
        np.testing.assert_array_equal(vel, vel0)
        np.testing.assert_array_equal(acc, acc0)
        np.testing.assert_array_equal(x, x0)


def assert_close(got, want, rtol=1e-12, what=""):
    """|got - want| <= rtol * max |want| (the issue's 1e-12 relative, scaled by the array's
    largest value as test_surrogate holds streaming to batch)."""
    want = np.asarray(want)
    err = np.abs(np.asarray(got) - want).max()
    assert err <= rtol * np.abs(want).max(), (what, err / np.abs(want).max())


def test_two_step_compiled_equals_reference(drive, kernels_as):
    """two_step (step 1 + surrogate inversion): states, profiles and surrogate states bit for
    bit (the sample-map kernel sums in np.convolve's and lfilter's order)."""
    res, ref, cfg = drive["res"], drive["ref"], drive["cfg"]
    with kernels.using("numpy"):
        a = two_step(cfg, res.t, res.wrench, reference=ref)
    with kernels.using("compiled"):
        b = two_step(cfg, res.t, res.wrench, reference=ref)
    for k in ("pos", "vel", "acc", "u", "q_b", "v_b"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k), err_msg=k)
    assert np.abs(a.u[:, :, 2]).max() > 1e-3            # a real profile (m)


@pytest.mark.parametrize("window", [1, 7, 50, 1000])
def test_inverter_compiled_streamed_equals_reference(drive, window, kernels_as):
    """The streaming inversion (diagonal surrogate; modal recursion) in windows of any size:
    compiled == the reference path for the same windows bit for bit, and == the batch
    inversion to 1e-12 of the largest value (as test_surrogate holds the reference)."""
    from roadcalc_ros.core.method.twostep import make_inverter
    res, ref, cfg = drive["res"], drive["ref"], drive["cfg"]
    st = (ref.spindle_pos, ref.spindle_vel)
    acc = np.gradient(ref.spindle_vel, res.t, axis=1)

    def run(mode, j, win):
        with kernels.using(mode):
            inv = make_inverter(cfg, "fl" if j == 0 else "rr", 1e-3)
            n = res.t.size
            parts = [inv.push(st[0][j, i:i + win], st[1][j, i:i + win], acc[j, i:i + win],
                              res.wrench[j, i:i + win])[1] for i in range(0, n, win)]
            parts.append(inv.finish()[1])
            return np.concatenate(parts), inv.state()
    for j in (0, 3):
        u0, (qb0, vb0) = run("numpy", j, 10 ** 6)
        ub, (qbb, vbb) = run("compiled", j, 10 ** 6)
        np.testing.assert_array_equal(ub, u0)
        np.testing.assert_array_equal(qbb, qb0)
        u1, (qb1, vb1) = run("compiled", j, window)
        u2, (qb2, vb2) = run("numpy", j, window)
        np.testing.assert_array_equal(u1, u2)
        np.testing.assert_array_equal(vb1, vb2)
        assert u1.shape == u0.shape == (res.t.size, 6)
        assert_close(u1, u0, what="u")
        assert_close(qb1, qb0, what="q_b")
        assert_close(vb1, vb0, what="v_b")


@pytest.mark.parametrize("guided,substeps", [(True, 1), (False, 1), (False, 2)])
def test_system_ab_compiled_equals_reference(drive, guided, substeps, kernels_as):
    """System AB with the diagonal surrogate on the drive's profiles (guided as in Theorem 2, and
    the paper's unguided AB with 1 and 2 substeps): compiled == scalar reference bit for bit,
    progress reported at the same fractions."""
    from roadcalc_ros.core.method.coupled import simulate_coupled, surrogate_start
    from roadcalc_ros.core.method.twostep import make_guide, make_model
    res, ref, cfg = drive["res"], drive["ref"], drive["cfg"]
    with kernels.using("numpy"):
        r = two_step(cfg, res.t, res.wrench, reference=ref)
    m = make_model(cfg, ref)
    qb0, vb0 = surrogate_start(cfg.surrogate_model, r.pos[:, 0], r.vel[:, 0], r.acc[:, 0],
                               wrench0=res.wrench[:, 0])
    out = {}
    for mode in ("numpy", "compiled"):
        seen = []
        with kernels.using(mode):
            out[mode] = (simulate_coupled(m, cfg.surrogate_model, res.t, r.u, r.x0, qb0, vb0,
                                          guide=make_guide(cfg, ref) if guided else None,
                                          substeps=substeps, progress=seen.append), seen)
    (a, pa), (b, pb) = out["numpy"], out["compiled"]
    assert pb == pa and len(pa) >= 19
    # the drive is reproduced (Theorem 2 when guided): a real run, not a trivial one
    assert np.abs(a.wrench[:, :, 2]).min() > 1000.0
    for k in ("wrench", "pos", "vel", "acc", "q_b", "v_b", "x_final"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k), err_msg=k)


@pytest.mark.parametrize("substeps,antialias", [(1, None), (4, 150.0)])
def test_measurement_compiled_equals_reference(substeps, antialias, kernels_as):
    """The virtual measurement (system A + four detailed tires, RK4, FIR chain and decimation):
    compiled == reference bit for bit on every recorded channel, same progress reports."""
    vp, tp = load_vehicle("ref"), load_config_file("tire.yaml")
    road = parse_road_spec("iso8608:D", seed=7)
    out = {}
    for mode in ("numpy", "compiled"):
        seen = []
        with kernels.using(mode):
            out[mode] = (measure.virtual_measurement(vp, tp, road, speed_kmh=50.0, duration=0.3,
                                                     substeps=substeps, antialias=antialias,
                                                     settle=0.1, progress=seen.append), seen)
    (a, pa), (b, pb) = out["numpy"], out["compiled"]
    assert pb == pa and len(pa) >= 99
    assert a.wrench_true[:, :, 2].mean() > 2000.0 and a.wrench_true[:, :, 2].std() > 100.0
    for k in ("wrench", "wrench_true", "road_height", "effective_road_height", "contact_point",
              "chassis_pose", "chassis_velocity", "chassis_acceleration", "spindle_pos",
              "spindle_vel", "spindle_acc", "tire_state", "wheel_load", "drive_torque", "speed"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k), err_msg=k)


def test_fir_decimate_compiled_equals_reference(kernels_as):
    from roadcalc_ros.core.virtual.measure import _fir_decimate, antialias_filter
    h, _ = antialias_filter(150.0, 4000.0, rate=1000.0)
    x = np.random.default_rng(3).standard_normal((4 * 50 + len(h), 4, 6))
    with kernels.using("numpy"):
        a = _fir_decimate(x, h, 4)
    with kernels.using("compiled"):
        b = _fir_decimate(x, h, 4)
    assert a.shape == (51, 4, 6)
    np.testing.assert_array_equal(b, a)


def test_cold_cache_says_compiling_then_loads_quietly(tmp_path):
    """First use with an empty cache (NUMBA_CACHE_DIR, as for a read-only install) prints the
    compile notice on stderr; the second process loads the cache and prints nothing."""
    import os
    import subprocess
    import sys
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), ROADCALC_KERNELS="compiled",
               ROADCALC_AOT="0")     # the JIT path (an AOT build loads quietly anyway)
    code = "from roadcalc_ros.core import kernels; kernels.get('sample_map')"
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           timeout=600) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[0].stderr
    assert "compiling the sample_map kernels" in runs[0].stderr
    assert runs[1].stderr == ""
    assert any((tmp_path / "cache").rglob("*.nbi"))


def test_background_load_runs_the_reference_meanwhile(drive):
    """While a node's background load of a kernel module is pending, ready() gives None (the
    reference path runs); a stream that starts on the reference and continues compiled gives
    the same numbers as one run compiled throughout (bit-identity makes the switch seamless)."""
    res, ref, cfg = drive["res"], drive["ref"], drive["cfg"]
    w = res.wrench
    with kernels.using("compiled"):
        loaded = kernels._loaded.pop("system_a", None)   # as in a node before its load ends
        kernels._pending.add("system_a")
        try:
            assert kernels.ready("system_a") is None
            s = make_step1_stream(cfg, float(res.t[0]), 1e-3, w[:, 0], ref)
            head = s.push(w[:, :300])               # reference path
        finally:
            kernels._pending.discard("system_a")
            if loaded is not None:
                kernels._loaded["system_a"] = loaded
        assert kernels.ready("system_a") is not None
        parts = [head, s.push(w[:, 300:]), s.finish()]   # compiled from here on
        s2 = make_step1_stream(cfg, float(res.t[0]), 1e-3, w[:, 0], ref)
        whole = [s2.push(w), s2.finish()]
    for i in (1, 2, 3):
        np.testing.assert_array_equal(np.concatenate([p[i] for p in parts], axis=1),
                                      np.concatenate([p[i] for p in whole], axis=1))
    with kernels.using("numpy"):
        assert kernels.ready("system_a") is None


@pytest.mark.parametrize("config,guided", [("surrogate_nl.yaml", False),
                                           ("surrogate_nl.yaml", True),
                                           ("surrogate_contact.yaml", False)])
def test_system_ab_nonlinear_and_contact_compiled_equals_reference(drive, config, guided, kernels_as):
    """System AB with the nonlinear and the contact surrogate (the study's, `roadcalc study`) on
    the drive's profiles of that model: the compiled stage function == coupled's numpy stage
    function ``f`` bit for bit (OpenBLAS's dgemm and dgesv repeated), every output, and the
    variants' start (variant_initial_state + rest_state) as the study runs it."""
    from roadcalc_ros.core.method.coupled import (_spindle_pos_vel, simulate_coupled,
                                                  variant_initial_state)
    from roadcalc_ros.core.method.twostep import make_guide, make_model
    from roadcalc_ros.core.models.surrogates import from_config
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.io.config import config_dir
    res, ref, cfg = drive["res"], drive["ref"], drive["cfg"]
    c = dict(load_surrogate(config_dir() / config))
    c.pop("_source", None)
    sur = from_config(c)
    with kernels.using("numpy"):
        r = two_step(cfg, res.t, res.wrench, reference=ref)
        inv = sur.invert(res.t, r.pos, r.vel, r.acc, res.wrench, substeps=cfg.substeps,
                         stencil=cfg.stencil)
    runs = [(make_model(cfg, ref), r.x0, inv.q_b[:, 0], inv.v_b[:, 0])]
    if not guided:                      # a variant as the study starts it
        var = VehicleModel(load_vehicle("var2"), target_speed=50.0 / 3.6)
        x0 = variant_initial_state(var, sur, r.pos[:, 0], r.vel[:, 0], inv.u[:, 0], 0.0)
        q0, v0 = sur.rest_state(*_spindle_pos_vel(x0), np.zeros((4, 6)), inv.u[:, 0])
        runs.append((var, x0, q0, v0))
    for m, x0, q0, v0 in runs:
        out = {}
        for mode in ("numpy", "compiled"):
            seen = []
            with kernels.using(mode):
                out[mode] = (simulate_coupled(m, sur, res.t, inv.u, x0, q0, v0,
                                              guide=make_guide(cfg, ref) if guided else None,
                                              progress=seen.append), seen)
        (a, pa), (b, pb) = out["numpy"], out["compiled"]
        assert pb == pa and len(pa) >= 19
        # a real run (the variant's start transient reaches the lift-off branch)
        assert a.wrench[:, :, 2].mean() > 2000.0 and np.abs(a.wrench[:, :, 0]).max() > 10.0
        for k in ("wrench", "pos", "vel", "acc", "q_b", "v_b", "x_final"):
            np.testing.assert_array_equal(getattr(b, k), getattr(a, k), err_msg=k)

