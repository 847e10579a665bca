"""Invariance score (issue 13, core/sweep.py): the tire rig reproduces a virtual measurement from
its own spindle motion (the rig is the estimate's stand-in for the variant), the crossing of the
error curves, and the sweep overlays."""
import numpy as np
import pytest

from roadcalc_ros.core.study import sweep
from roadcalc_ros.core.virtual import measure
from roadcalc_ros.core.metrics import rms_error
from roadcalc_ros.core.models.road import parse_road_spec
from roadcalc_ros.io.config import load_config_file, load_vehicle


def test_rig_reproduces_the_measurement_from_its_spindle_motion():
    """Raw virtual measurement (no anti-alias chain, one RK4 step per sample): the detailed tire
    on the rig with the recorded spindle motion gives the recorded loads: Fz to 1e-5 (a function of
    the motion, plus the slip forces' share through the road-plane tilt), the slip-driven channels
    to the slip states' integration error (the rig interpolates the motion between samples;
    measured <= 8e-4)."""
    tire = load_config_file("tire.yaml")
    road = parse_road_spec("iso8608:C,nmax=5+cleat@6:0.01x0.1", seed=0)
    res = measure.virtual_measurement(load_vehicle("ref"), tire, road, speed_kmh=50.0,
                                      duration=0.6, rate=1000.0)
    from roadcalc_ros.core.method.coupled import _spindle_pos_vel
    from roadcalc_ros.core.models.vehicle import VehicleModel
    vm = VehicleModel(load_vehicle("ref"), target_speed=50.0 / 3.6)
    y0 = _spindle_pos_vel(vm.initial_state(40.0 / 3.6))[0][:, 1]     # the measurement's tracks
    W = sweep.rig_loads(tire, road, res.t, res.spindle_pos, res.spindle_vel, res.spindle_acc,
                        y=y0)
    sl = slice(100, None)
    e = np.array([[rms_error(res.wrench[j, sl, c], W[j, sl, c]) for c in range(6)]
                  for j in range(4)])
    assert e[:, 2].max() < 1e-5, e
    assert e.max() < 2e-3, e
    assert np.std(res.wrench[0, sl, 0]) > 20.0


def test_crossing():
    vals = [0.3, 0.6, 1.0, 1.5, 3.0]
    e_vr = [0.5, 0.05, 0.01, 0.02, 0.4]
    e_bl = [0.3, 0.1, 0.0, 0.06, 0.2]
    lo, hi = sweep.crossing(vals, e_vr, e_bl, 1.0)
    # below: d = -0.05 at 0.6, +0.2 at 0.3 -> 0.6 + 0.05/0.25 (0.3 - 0.6) = 0.54
    assert lo == pytest.approx(0.54)
    # above: d = -0.04 at 1.5, +0.2 at 3 -> 1.5 + 0.04/0.24 * 1.5 = 1.75
    assert hi == pytest.approx(1.75)
    # never loses: the sweep's ends; loses at the first step: None
    assert sweep.crossing(vals, [0.0] * 5, [1.0] * 5, 1.0) == (0.3, 3.0)
    assert sweep.crossing(vals, [1.0] * 5, [0.5] * 5, 1.0) == (None, None)


def test_sweep_vehicle_changes_one_parameter():
    ref = load_vehicle("ref")
    v = sweep.sweep_vehicle(ref, "spring", 3.0)
    assert v["axles"]["front"]["spring_rate"] == 3 * ref["axles"]["front"]["spring_rate"]
    assert v["chassis"] == ref["chassis"]
    m = sweep.sweep_vehicle(ref, "mass", 400.0)
    assert m["chassis"]["mass"] == ref["chassis"]["mass"] + 400.0 and m["axles"] == ref["axles"]
    with pytest.raises(ValueError, match="unknown 'tyre'"):
        sweep.sweep_vehicle(ref, "tyre", 1.0)


def test_damage_resolution_of_a_sampled_pulse():
    """core.study.invariance.damage_resolution: a load whose damage is one large cycle (a
    Gaussian pulse of width sigma, peak on a sample, as a cleat's Fz) sampled half a sample
    later peaks at exp(-h^2 / (8 sigma^2)) of it: |log D| = k h^2 / (8 sigma^2) (k = 5). A
    stationary sine's many cycles sample every phase: its damage hardly depends on the phase."""
    from types import SimpleNamespace

    from roadcalc_ros.core.study.invariance import CHANNELS, damage_resolution

    h, sigma = 1e-3, 3e-3
    t = np.arange(3001) * h
    ref = np.zeros((4, t.size, 6))
    ref[:, :, 2] = 3000.0 + 2000.0 * np.exp(-(t - 2.0) ** 2 / (2 * sigma ** 2))
    ref[:, :, 0] = 100.0 * np.sin(2 * np.pi * 37.3 * t)
    res = SimpleNamespace(t=t, measured={"ref": ref},
                          info={"metric_samples": [500, 3001], "sample_period": h, "k": 5.0})
    u = damage_resolution(res)
    assert set(u) == set(CHANNELS)
    assert u["Fz"] == pytest.approx(5.0 * h ** 2 / (8 * sigma ** 2), rel=0.1)
    assert u["Fx"] < 1e-3
    assert u["Fy"] == 0.0                                          # constant channel


def test_study_sweep_cli(tmp_path, capsys):
    """``roadcalc study --sweep`` (issue 13 §4): the chassis-mass sweep on 1.5 s drives. The
    contact surrogate beats the baseline on Fz at every step (measured) and the rig estimate of
    its errors is at the measured magnitude on the lateral channels too (the estimate of the
    load *change* on the rig; the absolute AB motion made Fy, Mx, Mz ~10-20x pessimistic)."""
    import json

    from roadcalc_ros.cli import main as roadcalc

    out = tmp_path / "sw"
    assert roadcalc(["study", "-o", str(out), "--sweep", "--sweeps", "mass",
                     "--duration", "1.5", "--skip", "0.5"]) == 0
    files = {p.name for p in out.iterdir()}
    assert {"sweep.md", "sweep.json", "invariance_mass.png"} <= files
    rep = json.loads((out / "sweep.json").read_text())
    m = rep["sweeps"]["mass"]
    assert m["values"] == [0.0, 150.0, 400.0, 800.0]
    meas, est = m["measured"]["contact"], m["estimated"]["contact"]
    for i in range(1, 4):
        assert meas["Fz"][0][i] < meas["Fz"][1][i], i
        # the baseline's error: the rig estimate within 20 % of the measured one
        assert est["Fz"][1][i] == pytest.approx(meas["Fz"][1][i], rel=0.2)
        for ch in ("Fy", "Mx", "Mz"):
            assert est[ch][0][i] < 3.0 * meas[ch][0][i] + 0.01, (ch, i, est[ch][0], meas[ch][0])
    # the reference point: the virtual road's error is its Theorem-2 error, no baseline error
    assert meas["Fz"][1][0] == 0.0 and meas["Fz"][0][0] < 1e-2
    assert m["score"]["contact"]["Fz"]["measured"] == [None, 800.0]
    assert "Invariance score" in (out / "sweep.md").read_text()
    # bad input: one line, exit 2, nothing written
    assert roadcalc(["study", "-o", str(tmp_path / "bad"), "--sweep", "--sweeps", "tyre"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "unknown sweep 'tyre'" in err[-1]
    assert not (tmp_path / "bad").exists()
