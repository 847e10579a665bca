"""Theorem 2 of Burger (2013), checked: system AB (eq. 38) of the reference vehicle driven by the
profiles u that the two-step procedure computed from its measured spindle loads reproduces
those loads (issue 5 §3: relative RMS error per channel <= 1e-3 forces, <= 1e-2 torques,
core.metrics.rms_error), in the core and through the command line (invert -> simulate
--vehicle ref -> compare --json); and the profile means something (paper Fig. 3a, issue 5 §4):
the vertical profile (mean removed) correlates >= 0.9 with the true road height under the wheel
on the shipped reference drive.

The Theorem-2 drive is a virtual measurement (core.virtual.measure, VehicleRef with detailed tires)
over an ISO 8608 class C road whose spectrum the 1 kHz sampling resolves: spatial frequencies
up to n_max = 5 cycles/m, i.e. 69 Hz at 50 km/h (measured: forces <= 5e-4, torques <= 1.7e-3).
The shipped drive's road goes up to n_max = 1/(2 dx) = 50 cycles/m (694 Hz at 50 km/h, beyond
the 500 Hz Nyquist frequency). Sampled raw at 1 kHz, ~20 % of its Fx RMS lay above 100 Hz, which
no interpolation between the samples represents (the check gave 3 % on Fx). The shipped drives
are therefore recorded through a measurement chain like a real wheel-force transducer's
(core.virtual.measure, bags/README.md): RK4 at 4 kHz, every channel low-passed by a zero-phase FIR
anti-alias filter (corner 150 Hz, stop band >= 200 Hz) and decimated to 1 kHz; on them the
Theorem-2 tolerances hold (test_theorem2_on_shipped_reference; measured forces 4.0e-4,
torques 2.2e-3, benchmarks/bench_twostep.py prints it).
"""
import json
import pathlib

import numpy as np
import pytest

from roadcalc_ros.cli import main as roadcalc
from roadcalc_ros.core.virtual import measure
from roadcalc_ros.core.method.coupled import simulate_coupled, surrogate_start
from roadcalc_ros.core.metrics import correlation, rms_error
from roadcalc_ros.core.models.road import parse_road_spec
from roadcalc_ros.core.method.twostep import (Step1Reference, TwoStepConfig, make_guide, make_model,
                                       two_step, WHEELS)
from roadcalc_ros.io.config import load_config_file, load_surrogate, load_vehicle
from roadcalc_ros.io.inputs import load_reference, load_two_step_config

REPO = pathlib.Path(__file__).resolve().parents[1]
ROAD = "iso8608:C,nmax=5"
F_TOL, M_TOL = 1e-3, 1e-2          # issue 5 §3


@pytest.fixture(scope="session")
def measured():
    """2 s virtual measurement of VehicleRef at 50 km/h over ROAD."""
    vp = load_vehicle("ref")
    res = measure.virtual_measurement(vp, load_config_file("tire.yaml"),
                                      parse_road_spec(ROAD, seed=0), speed_kmh=50.0,
                                      duration=2.0, rate=1000.0)
    return vp, res


def _errors(ref, sim):
    return np.array([[rms_error(ref[j, :, c], sim[j, :, c]) for c in range(6)]
                     for j in range(4)])


def test_theorem2_core(measured):
    vp, res = measured
    sur = dict(load_surrogate())
    sur.pop("_source", None)
    cfg = TwoStepConfig(vehicle=vp, surrogate=sur)
    ref = Step1Reference(t=res.t, chassis_pose=res.chassis_pose,
                         chassis_velocity=res.chassis_velocity, spindle_pos=res.spindle_pos,
                         spindle_vel=res.spindle_vel, drive_torque=res.drive_torque,
                         target_speed=50.0 / 3.6)
    r = two_step(cfg, res.t, res.wrench, reference=ref)
    m = make_model(cfg, ref)
    qb0, vb0 = surrogate_start(cfg.surrogate_model, r.pos[:, 0], r.vel[:, 0], r.acc[:, 0],
                               wrench0=res.wrench[:, 0])
    # the same system A as step 1 (its drift guidance included), from step 1's start state
    ab = simulate_coupled(m, cfg.surrogate_model, res.t, r.u, r.x0, qb0, vb0,
                          guide=make_guide(cfg, ref))
    e = _errors(res.wrench, ab.wrench)
    assert e[:, :3].max() <= F_TOL, e
    assert e[:, 3:].max() <= M_TOL, e
    # the lateral and roll excitation is real (a Theorem-2 check on zero signals says nothing)
    assert np.all(np.std(res.wrench[:, :, 1], axis=1) > 10.0)      # N


def test_theorem2_cli(measured, tmp_path, capsys):
    vp, res = measured
    bag, inv, sim = tmp_path / "m", tmp_path / "inv", tmp_path / "sim"
    assert roadcalc(["measure", "-o", str(bag), "--duration", "1.2", "--road", ROAD,
                     "--no-progress"]) == 0
    assert roadcalc(["invert", str(bag), "-o", str(inv), "--guide", "truth"]) == 0  # the paper's check
    assert roadcalc(["simulate", str(inv), "-o", str(sim), "--vehicle", "ref"]) == 0
    out = capsys.readouterr().out
    assert "x real time" in out and "step-1 start and guidance" in out
    assert roadcalc(["compare", str(bag), str(sim), "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    for w in WHEELS:
        for c in ("Fx", "Fy", "Fz"):
            assert table[w][c]["rms_error"] <= F_TOL, (w, c, table[w][c])
        for c in ("Mx", "My", "Mz"):
            assert table[w][c]["rms_error"] <= M_TOL, (w, c, table[w][c])
    # invert's output: copied wrench, step-1 states, profiles (one per input sample)
    from roadcalc_ros.io.bags import read_drive
    d_in, d_out = read_drive(bag), read_drive(inv)
    assert d_out.n == d_in.n and d_out.states is not None and d_out.profiles is not None
    np.testing.assert_array_equal(d_out.wrench_array(), d_in.wrench_array())
    # a variant (var1, +100 kg) driven by the same profiles: the mean vertical load over the
    # drive carries its weight (Newton; the car neither leaves nor enters the road)
    from roadcalc_ros.io.config import load_vehicle as _lv
    assert roadcalc(["simulate", str(inv), "-o", str(tmp_path / "v1"), "--vehicle", "var1"]) == 0
    assert "variant start" in capsys.readouterr().out
    v1 = read_drive(tmp_path / "v1").wrench_array()
    p = _lv("var1")
    weight = 9.81 * (p["chassis"]["mass"] + 2 * p["axles"]["front"]["unsprung_mass"]
                     + 2 * p["axles"]["rear"]["unsprung_mass"])
    assert v1[:, :, 2].sum(axis=0).mean() == pytest.approx(weight, rel=1e-2)
    assert v1[:, :, 2].sum(axis=0).mean() > d_in.wrench_array()[:, :, 2].sum(axis=0).mean() + 900
    # the one-line check `roadcalc run` prints
    import re
    from roadcalc_ros.cli.invert import theorem2_check
    line = theorem2_check(inv, vehicle="ref")
    f_err, m_err = (float(v) for v in re.findall(r"(?:forces|torques) ([0-9.e+-]+)", line))
    assert f_err <= F_TOL and m_err <= M_TOL, line
    # a second invert of the output skips step 1 and gives the same profiles
    assert roadcalc(["invert", str(inv), "-o", str(tmp_path / "inv2")]) == 0
    assert "step 1 skipped" in capsys.readouterr().out
    d2 = read_drive(tmp_path / "inv2")
    for w in WHEELS:
        np.testing.assert_allclose(d2.profiles[w], d_out.profiles[w], rtol=0, atol=1e-12)


def test_cli_bad_input(tmp_path, capsys):
    assert roadcalc(["invert", str(tmp_path / "nope"), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err
    assert roadcalc(["simulate", str(REPO / "bags" / "synthetic_sine_2s"), "-o",
                     str(tmp_path / "s"), "--vehicle", "ref"]) == 2
    assert "no /road/<wheel>/profile" in capsys.readouterr().err
    assert not (tmp_path / "s").exists() and not (tmp_path / "o").exists()
    # a drive without truth needs the driver's target speed
    assert roadcalc(["invert", str(REPO / "bags" / "synthetic_sine_2s"), "-o",
                     str(tmp_path / "o")]) == 2
    assert "--speed" in capsys.readouterr().err


@pytest.fixture(scope="module")
def shipped_two_step():
    """The two-step procedure on the shipped reference drive bags/ref_*."""
    from roadcalc_ros.io.bags import read_drive
    bags = sorted(p for p in (REPO / "bags").glob("ref_*") if (p / "metadata.yaml").is_file())
    assert bags, "no shipped reference drive bags/ref_*"
    bag = bags[0]
    d = read_drive(bag)
    ref = load_reference(bag)
    cfg = load_two_step_config("ref")
    return bag, d, ref, cfg, two_step(cfg, d.t, d.wrench_array(), reference=ref)


def test_theorem2_on_shipped_reference(shipped_two_step):
    """Theorem 2 on the shipped 10 s reference drive (ISO class C up to 50 cycles/m, cleat,
    pothole, Belgian block), recorded through the anti-alias measurement chain: system AB of
    VehicleRef driven by the computed profiles, from step 1's start state and with its drift
    guidance (as roadcalc simulate / theorem2_check), reproduces the measured loads (issue 5 §3)."""
    bag, d, ref, cfg, r = shipped_two_step
    W = d.wrench_array()
    m = make_model(cfg, ref)
    qb0, vb0 = surrogate_start(cfg.surrogate_model, r.pos[:, 0], r.vel[:, 0], r.acc[:, 0],
                               wrench0=W[:, 0])
    ab = simulate_coupled(m, cfg.surrogate_model, d.t, r.u, r.x0, qb0, vb0,
                          guide=make_guide(cfg, ref))
    e = _errors(W, ab.wrench)
    assert e[:, :3].max() <= F_TOL, e
    assert e[:, 3:].max() <= M_TOL, e
    # the drive has real high-frequency excitation (obstacles): Fz std > 300 N on every wheel
    assert np.all(np.std(W[:, :, 2], axis=1) > 300.0)


@pytest.mark.parametrize("name", ["surrogate_nl.yaml"])
def test_theorem2_other_surrogates_on_shipped_reference(shipped_two_step, name):
    """Theorem 2 with the nonlinear surrogate (issue 13: every surrogate <= 1e-3 on forces) on
    the shipped 10 s reference drive: step 1 does not depend on the surrogate (the
    same spindle motion), step 2 with the surrogate, system AB as above. Its x, y chain (the rolling
    tire's Maxwell element) carries a belt pole -D_B / M; with M = 8 kg (-750 1/s) system AB's
    RK4 at 1 ms reproduced the front wheels' Fx only to 1.7e-3 (the error at 50-200 Hz); with
    the shipped 16 kg measured: forces 7.1e-4, Fx front (config/surrogate_nl.yaml)."""
    bag, d, ref, cfg, r = shipped_two_step
    c = load_two_step_config("ref", str(REPO / "config" / name))
    sur = c.surrogate_model
    W = d.wrench_array()
    inv = sur.invert(d.t, r.pos, r.vel, r.acc, W, substeps=c.substeps, stencil=c.stencil)
    qb0, vb0 = surrogate_start(sur, r.pos[:, 0], r.vel[:, 0], r.acc[:, 0], wrench0=W[:, 0])
    ab = simulate_coupled(make_model(c, ref), sur, d.t, inv.u, r.x0, qb0, vb0,
                          guide=make_guide(c, ref))
    e = _errors(W, ab.wrench)
    assert e[:, :3].max() <= F_TOL, e
    assert e[:, 3:].max() <= M_TOL, e


def test_profile_correlates_with_the_road_on_the_reference_drive(shipped_two_step):
    """Paper Fig. 3a: u_z (mean removed) vs the true road height under the wheel centre."""
    from roadcalc_ros.io.bags import read_topic_arrays
    bag, d, ref, cfg, r = shipped_two_step
    for j, w in enumerate(WHEELS):
        _, f = read_topic_arrays(bag, f"/truth/{w}/road")
        zr = f["point.z"]
        uz = r.u[j, :, 2]
        assert correlation(zr - zr.mean(), uz - uz.mean()) >= 0.9, w


def test_interrupted_invert_leaves_no_bag(tmp_path, monkeypatch, capsys):
    """Ctrl-C while the output is being written: no output bag, no temporary left over."""
    from roadcalc_ros.io import bags

    def boom(self, *a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(bags.BagWriter, "write_profiles", boom)
    out = tmp_path / "o"
    assert roadcalc(["invert", str(REPO / "bags" / "synthetic_sine_2s"), "-o", str(out),
                     "--speed", "50"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
