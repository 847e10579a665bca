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
