"""The sensor guidance's compiled path (core/kernels/estimate.py, issue 9 "cost") against its
numpy/scipy reference, and the start-state fit's coarse Jacobian against the fine one.

* every filter (lag, integrator, running sum, the complementary pairs, the smoother) compiled
  equals ``scipy.signal.lfilter`` lag by lag bit for bit, streamed in uneven windows;
* the linear interpolation of a sensor's samples equals the reference formula bit for bit;
* the quasi-static start solve (compiled residual and Jacobian, the same Levenberg-Marquardt)
  returns ``VehicleModel.initial_state``'s state bit for bit;
* on the shipped drive's first 3 s with sensors from its truth (shipped error model), the
  whole guidance (reference, spin reference, speed, target speed, fitted start state) of each
  set-up is the same compiled and in numpy mode, bit for bit;
* the compiled path does not import scipy.signal (the numpy path does: the test can fail);
* the start fit with the Jacobian at a 4 ms step finds the start of the fit at the drive's
  step within 1 % (measured 0.2-0.35 %).
"""
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from roadcalc_ros.core import kernels
from roadcalc_ros.core.method import estimate as E
from roadcalc_ros.core.models import sensors as S
from roadcalc_ros.core.models.vehicle import VehicleModel

REPO = pathlib.Path(__file__).resolve().parents[1]
BAG = REPO / "bags" / "ref_isoC_50kmh_10s"
H = 1e-3

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba not installed")


@pytest.fixture(scope="module")
def drive():
    """The first 3 s of the shipped reference drive and sensors from its truth (shipped error
    model, seed 3)."""
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.config import load_vehicle
    from roadcalc_ros.io.truth import read_truth
    n = 3001
    t, tr = read_truth(BAG, parts=["chassis", "state", "drive_torque"])
    w = read_drive(BAG).wrench_array()[:, :n]
    veh = load_vehicle("ref")
    cut = dict(pose=tr.chassis_pose[:n], vel=tr.chassis_velocity[:n],
               acc=tr.chassis_acceleration[:n], sp=tr.spindle_pos[:, :n],
               sv=tr.spindle_vel[:, :n], T=tr.drive_torque[:, :n])
    rec = S.simulate_sensors(t[:n], cut["pose"], cut["vel"], cut["acc"], cut["sp"], cut["sv"],
                             cut["T"], vehicle=veh, seed=3)
    return t[:n], w, cut, veh, rec


def _filters():
    """(name, factory, inputs) of every filter class, started as the estimator starts them."""
    def lag():
        f = E.Lag.at(0.3, H)
        f.start(np.array([0.2, -1.0]), np.array([0.5, 0.1]))
        return f, 1, 2

    def integ():
        f = E.Integrator(H)
        f.start(np.array([1.0, 2.0, -3.0]), np.array([0.1, 0.0, 0.2]))
        return f, 1, 3

    def acc():
        f = E.Accumulator()
        f.start(np.array([0.5, -0.5]))
        return f, 1, 2

    def comp(cls, *args):
        def make():
            f = cls(*args)
            f.start(np.array([0.3, -0.2, 0.1]), np.array([1.0, 0.5, -0.3]),
                    *((np.array([0.2, 0.0, -0.1]),) if "3" in cls.__name__ else ()))
            return f, 2, 3
        return make

    def comp3_const():
        f = E.Comp3(2.0, H, with_position=False)
        f.start(np.array([0.7, 0.1, -0.2, 0.3]), np.array([0.0, 0.1, 0.2, 0.3]), np.zeros(4))
        return f, 2, 4

    def smooth():
        f = E.Smooth2(0.5, H)
        f.start(np.array([1.0, 2.0]), np.array([0.1, -0.2]))
        return f, 1, 2

    return [("lag", lag), ("integrator", integ), ("accumulator", acc),
            ("comp2", comp(E.Comp2, 0.2, H)), ("comp2steep", comp(E.Comp2Steep, 0.02, H)),
            ("comp3", comp(E.Comp3, 2.0, H)), ("comp3steep", comp(E.Comp3Steep, 0.1, H)),
            ("comp3const", comp3_const), ("smooth2", smooth)]


@pytest.mark.parametrize("name,make", _filters())
def test_filters_compiled_equal_lfilter(name, make, kernels_as):
    """Each filter streamed in windows 1, 7, 300, rest of a noisy random walk: the compiled
    recursions give lfilter's numbers bit for bit (and carry the same state across windows)."""
    outs = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            f, nin, width = make()
            rng = np.random.default_rng(11)      # the same input in both modes
            x = np.cumsum(rng.standard_normal((nin, 1000, width)), axis=1) * 0.01
            parts, k = [], 0
            for m in (1, 7, 300, 692):
                parts.append(f(*[xi[k:k + m] for xi in x]))
                k += m
            outs[mode] = np.concatenate(parts)
    assert outs["compiled"].shape == (1000, width)
    assert np.array_equal(outs["compiled"], outs["numpy"]), name


def test_interpolation_compiled_equals_reference(kernels_as):
    """A sensor's linear interpolation at grid times inside, before and after its stamps."""
    rng = np.random.default_rng(5)
    ts = np.cumsum(rng.uniform(0.004, 0.006, 400))
    b = E._Buffer("imu", 6)
    b.add(ts, rng.standard_normal((400, 6)))
    tk = np.arange(-0.01, ts[-1] + 0.02, 1e-3)
    tk = np.concatenate((tk, ts[100:110]))          # exactly at stamps, and a step back
    with kernels.using("numpy"):
        want = b.at(tk)
    with kernels.using("compiled"):
        got = b.at(tk)
    assert np.array_equal(got, want)


@pytest.mark.parametrize("vehicle,k", [("ref", 0), ("ref", 1700), ("var1", 0)])
def test_quasi_static_start_compiled_equals_initial_state(drive, vehicle, k, kernels_as):
    """The compiled residual / Jacobian in the same Levenberg-Marquardt: the state of
    ``VehicleModel.initial_state`` under the measured loads of sample k, bit for bit."""
    from roadcalc_ros.io.config import load_vehicle
    t, w, c, veh, rec = drive
    model = VehicleModel(load_vehicle(vehicle), target_speed=13.7)
    want = model.initial_state(13.9, w[:, k])
    got = E.quasi_static_state(model, 13.9, w[:, k], kernels_as.module("estimate"))
    assert np.array_equal(got, want)
    assert model.target_speed == 13.7             # the driver override is undone


@pytest.mark.parametrize("setup", ["ins", "imu", "wheels"])
def test_guidance_compiled_equals_reference(drive, setup, kernels_as):
    """The whole guidance of a set-up from the sensors, compiled and in numpy mode."""
    t, w, c, veh, rec = drive
    res = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            res[mode] = E.guidance_from_sensors(rec, t, w, veh, setup)[1]
    a, b = res["compiled"], res["numpy"]
    for key in ("reference", "spin_reference", "speed", "x0"):
        assert np.array_equal(a[key], b[key]), key
    assert a["target_speed"] == b["target_speed"]


_CHILD = r"""
import json, sys
import numpy as np
from roadcalc_ros.core.method import estimate as E
from roadcalc_ros.core.models import sensors as S
d = np.load(sys.argv[1])
veh = json.loads(sys.argv[2])
ideal = {"ins": {k: 0.0 for k in ("position_noise", "position_wander", "attitude_noise",
                                   "attitude_wander", "velocity_noise", "angular_noise")},
         "imu": {k: 0.0 for k in ("gyro_noise_density", "gyro_bias", "gyro_bias_instability",
                                   "accel_noise_density", "accel_bias",
                                   "accel_bias_instability")}}
rec = S.simulate_sensors(d["t"], d["pose"], d["vel"], d["acc"], d["sp"], d["sv"], d["T"],
                         vehicle=veh, config=ideal, seed=0)
before = "scipy.signal" in sys.modules
for setup in ("ins", "imu", "wheels"):
    E.guidance_from_sensors(rec, d["t"], d["w"], veh, setup)
print(json.dumps({"before": before, "after": "scipy.signal" in sys.modules}))
"""


def test_compiled_path_does_not_import_scipy_signal(drive, tmp_path):
    """Guidance of every set-up in a fresh process: the compiled path leaves scipy.signal
    unimported (its ~1 s of start-up is not paid); the numpy path imports it for lfilter."""
    t, w, c, veh, rec = drive
    m = 1500
    f = tmp_path / "drive.npz"
    np.savez(f, t=t[:m], w=w[:, :m], pose=c["pose"][:m], vel=c["vel"][:m], acc=c["acc"][:m],
             sp=c["sp"][:, :m], sv=c["sv"][:, :m], T=c["T"][:, :m])
    out = {}
    for mode in ("compiled", "numpy"):
        env = dict(os.environ, ROADCALC_KERNELS=mode, OPENBLAS_NUM_THREADS="1",
                   PYTHONPATH=str(REPO))
        p = subprocess.run([sys.executable, "-c", _CHILD, str(f), json.dumps(veh, default=list)],
                           capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        out[mode] = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["compiled"] == {"before": False, "after": False}
    assert out["numpy"] == {"before": False, "after": True}


@pytest.mark.parametrize("setup", ["ins", "imu"])
def test_start_fit_coarse_jacobian_matches_fine(drive, setup, monkeypatch):
    """The fitted start's 6 corrections from runs at a 4 ms step against the fit at the drive's
    1 ms step: with the residual runs at 1 ms and only the Jacobian (and the second step's
    residual change) at 4 ms within 1 % of their largest (measured 0.2-0.35 %); with every run
    at 4 ms (shipped) see below; and far from the quasi-static start (> 10 mm)."""
    t, w, c, veh, rec = drive
    guide, info = E.guidance_from_sensors(rec, t, w, veh, setup, config={"start_fit": 0})
    s = E.SensorGuideStream(info["model"], float(t[0]), H, setup)
    fit = s.start_fit_input(w, info["reference"], info["spin_reference"])

    def run():
        return E.fit_start_state(info["model"], info["x0"], H, fit["wrench"], fit["reference"],
                                 fit["spin_reference"], fit["guide"], window=fit["window"])[1]
    p_coarse = run()                                   # (shipped: every run at 4 ms)
    monkeypatch.setitem(E._FIT, "fine_residual", True)
    p_mixed = run()                                    # residual runs at the drive's step
    monkeypatch.setitem(E._FIT, "jacobian_step", 0.0)
    p_fine = run()
    assert np.max(np.abs(p_fine[:3])) > 1e-2
    assert np.max(np.abs(p_mixed - p_fine)) <= 1e-2 * np.max(np.abs(p_fine)), (p_mixed, p_fine)
    # residuals at 4 ms too: the deflection modes within 1 % of their largest (measured
    # 0.2 %), the velocity modes within 4 % (measured 1.8-2.5 %: the carriers' m_u/c ~ 0.01 s
    # response to them spans only ~2.5 coarse steps)
    dev = np.abs(p_coarse - p_fine)
    assert np.max(dev[:3]) <= 1e-2 * np.max(np.abs(p_fine[:3])), (p_coarse, p_fine)
    assert np.max(dev[3:]) <= 4e-2 * np.max(np.abs(p_fine[3:])), (p_coarse, p_fine)


@pytest.mark.parametrize("name,make", [f for f in _filters() if f[0].startswith("comp")])
def test_filters_read_and_write_column_views(name, make, kernels_as):
    """The complementary filters as the estimator calls them on its compiled path: inputs
    that are column slices of wider arrays (read in place) and ``out`` a column slice of the
    reference (written in place) give the numpy path's numbers on contiguous copies bit for
    bit, window by window, and leave the other columns alone."""
    outs = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            f, nin, width = make()
            rng = np.random.default_rng(11)
            x = np.cumsum(rng.standard_normal((nin, 1000, width)), axis=1) * 0.01
            if mode == "numpy":
                parts, k = [], 0
                for m in (1, 7, 300, 692):
                    parts.append(f(*[np.ascontiguousarray(xi[k:k + m]) for xi in x]))
                    k += m
                outs[mode] = np.concatenate(parts)
                continue
            wide = np.full((nin, 1000, width + 3), np.nan)
            wide[:, :, 2:2 + width] = x
            ref = np.full((1000, width + 4), -7.0)
            k = 0
            for m in (1, 7, 300, 692):
                ins = [wide[i, k:k + m, 2:2 + width] for i in range(nin)]
                assert not ins[0].flags.c_contiguous or m == 1
                y = f(*ins, out=ref[k:k + m, 1:1 + width])
                assert y.base is ref or y is ref[k:k + m, 1:1 + width]
                k += m
            assert np.all(ref[:, 0] == -7.0) and np.all(ref[:, 1 + width:] == -7.0)
            outs[mode] = ref[:, 1:1 + width]
    assert np.array_equal(outs["compiled"], outs["numpy"]), name


def test_vertical_specific_force_equals_rotation_row():
    """The accelerometer-bias check's vertical specific force from roll and pitch only equals
    the third row of ``rotation_zyx`` (any yaw) dotted with the specific force as
    ``np.einsum`` sums it, bit for bit; the whole drive's check and the streamed invert's
    (``io.invert_stream``) use it."""
    from roadcalc_ros.core.models.vehicle import rotation_zyx
    rng = np.random.default_rng(4)
    for n in (1, 5, 2001):
        att = rng.normal(0.0, 0.05, (n, 3))
        att[:, 2] = rng.uniform(-3.0, 3.0, n)
        fb = rng.normal(0.0, 1.0, (n, 3)) + np.array([0.0, 0.0, 9.81])
        want = np.einsum("nj,nj->n", rotation_zyx(att)[:, 2, :], fb) - 9.81
        got = E.vertical_specific_force(att[:, :2], fb, 9.81)
        assert np.array_equal(got, want)


def test_start_fit_repeatable_with_cached_projector(drive):
    """The start fit's detrending projector is built once per (samples, window) and shared:
    read-only, equal to a fresh one, and the fit called twice returns the same state."""
    t, w, c, veh, rec = drive
    guide, info = E.guidance_from_sensors(rec, t, w, veh, "ins", config={"start_fit": 0})
    s = E.SensorGuideStream(info["model"], float(t[0]), H, "ins")
    fit = s.start_fit_input(w, info["reference"], info["spin_reference"])

    def run():
        return E.fit_start_state(info["model"], info["x0"], H, fit["wrench"], fit["reference"],
                                 fit["spin_reference"], fit["guide"], window=fit["window"])
    x1, p1 = run()
    x2, p2 = run()
    assert np.array_equal(x1, x2) and np.array_equal(p1, p2)
    assert np.max(np.abs(p1[:3])) > 1e-3                 # (a fit that moved the start)
    ks = np.arange(20, 501, 20)
    P = E._detrend_projector(ks, 500)
    A = np.column_stack((np.ones(ks.size), (ks - ks[0]) / 500.0))
    assert np.array_equal(P, np.eye(ks.size) - A @ np.linalg.pinv(A))
    assert not P.flags.writeable
    assert E._detrend_projector(ks, 500) is P


@pytest.mark.parametrize("limit", [None, 600.0])
def test_target_speed_fit_compiled_equals_reference(drive, limit, kernels_as):
    """The target-speed fit's per-sample terms (mask, conditional integrals, line terms) in
    one compiled pass: the fitted speed equals the numpy path's bit for bit, on the drive's
    loads and with a torque limit the drive's torque crosses (saturated samples excluded and
    the integral frozen there)."""
    import dataclasses
    t, w, c, veh, rec = drive
    model = VehicleModel(veh, target_speed=13.7)
    if limit is not None:
        model.params = dataclasses.replace(model.params, torque_limit=limit)
    T = -(w[2, :, 4] + w[3, :, 4])
    v = 13.9 + 0.3 * np.sin(np.arange(t.size) * 2e-3)
    if limit is not None:
        frac = float(np.mean(np.abs(T) >= 0.98 * limit))
        assert 0.05 < frac < 0.95, frac                 # (the limit matters)
    out = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            out[mode] = E.fit_target_speed(t, v, T, model)
    assert out["compiled"] == out["numpy"]
    assert 5.0 < out["compiled"] < 25.0
