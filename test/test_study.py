"""The invariance study's pipeline on a short drive (issue 6; Burger 2013, SS 3.3).

Virtual measurements of ref, var1 (+100 kg chassis), var2 (springs +50 %), var3 (-30 %) over
the road of the shipped drives (ISO 8608 class C, seed 0, cleat at 35 m) at 50 km/h, 3 s at
1 kHz, computed in the test with ``core.virtual.measure.virtual_measurement`` (raw chain: 1 RK4 step
per sample, no anti-alias filter, to keep the test fast; the shipped bags use 4 substeps and a
150 Hz anti-alias filter, with which Theorem 2 holds to 1e-4); metrics from 1 s on
(the variants' system AB starts in a static equilibrium: its heave/pitch transient decays
within ~1.5 s, measured mean Fz error 83, 44, -30, 24 N in the quarter seconds from 0.5 s). The paper's claim (SS 3.3, Figs. 6-8): the virtual road
with the surrogate predicts a variant's spindle loads better than reusing the reference's
measured loads (the baseline). Asserted for the vertical force Fz of every wheel.
"""
import json
import math

import numpy as np
import pytest

from roadcalc_ros.cli.study import STUDY_ROAD, write_study
from roadcalc_ros.core.virtual.measure import virtual_measurement
from roadcalc_ros.core.models.road import parse_road_spec
from roadcalc_ros.core.study.invariance import (StudyDrive, align_to_reference, ordering_check,
                                                run_study)
from roadcalc_ros.core.models.surrogates.diagonal import WHEELS
from roadcalc_ros.io.config import config_dir, load_config_file, load_surrogate, load_vehicle, load_yaml

DURATION = 3.0  # s
SKIP = 1.0  # s
VEHICLES = ("ref", "var1", "var2", "var3")


@pytest.fixture(scope="session")
def study():
    road = parse_road_spec(STUDY_ROAD, seed=0)
    tire = load_config_file("tire.yaml")
    vehicles = {v: load_vehicle(v) for v in VEHICLES}
    drives = {v: StudyDrive.from_measurement(
        v, virtual_measurement(vehicles[v], tire, road, speed_kmh=50.0, duration=DURATION))
        for v in VEHICLES}
    lin = load_surrogate()
    nl = load_yaml(config_dir() / "surrogate_nl.yaml")
    for d in (lin, nl):
        d.pop("_source", None)
    res = run_study(drives, vehicles, {"linear": lin, "nonlinear": nl}, skip=SKIP,
                    coupled_substeps=1)
    return drives, res


def test_theorem2_reference_reproduced(study):
    """Theorem 2: system AB of the reference vehicle driven by u reproduces v_REF. Not to
    rounding: AB is RK4 at the sample step and u is interpolated (8-point Lagrange) between
    samples, whose forward-inverse gain drops above ~150 Hz (0.98 at 200 Hz, measured)."""
    _, res = study
    for s in res.surrogates:
        for w in WHEELS:
            m = res.metrics[s]["ref"]["virtual_road"][w]["Fz"]
            assert m["rms_error"] < 0.01, (s, w)
            assert m["correlation"] > 0.999, (s, w)


def test_virtual_road_beats_baseline_rms_fz(study):
    """Paper SS 3.3: lower RMS error of Fz than the baseline on every wheel and variant."""
    _, res = study
    order = ordering_check(res)
    for s in res.surrogates:
        for v in res.variants:
            for w in WHEELS:
                a = res.metrics[s][v]["virtual_road"][w]["Fz"]["rms_error"]
                b = res.metrics[s][v]["baseline"][w]["Fz"]["rms_error"]
                assert order[s][v][w]["rms"], (s, v, w, a, b)
                # by a clear margin (measured: 0.01 vs 0.03-0.06)
                assert a < 0.6 * b, (s, v, w, a, b)


def test_virtual_road_beats_baseline_damage_fz(study):
    """Damage ratio closer to 1 than the baseline's (Fz, every wheel and variant), nonlinear
    surrogate with the vertical DoF fitted to the detailed tire (config/surrogate_nl.yaml).
    The shipped linear surrogate does not achieve it (10 s study: 5 of 12 wheel-variant pairs):
    no load-dependent stiffness (var1 damage ratio 0.92-0.93) and an 8 kg belt whose
    inertia acts as negative mass at wheel hop (var2 rear)."""
    _, res = study
    order = ordering_check(res)
    for v in res.variants:
        for w in WHEELS:
            a = res.metrics["nonlinear"][v]["virtual_road"][w]["Fz"]["damage_ratio"]
            b = res.metrics["nonlinear"][v]["baseline"][w]["Fz"]["damage_ratio"]
            assert order["nonlinear"][v][w]["damage"], (v, w, a, b)


def test_alignment_at_equal_position():
    """A drive delayed by a constant distance is mapped back onto the reference exactly
    (cubic interpolation of a smooth signal: error O(h^4))."""
    t = np.arange(2001) * 1e-3
    x_ref = np.tile(10.0 + 14.0 * t, (4, 1))
    x_var = x_ref - 0.07  # 5 ms behind
    f = lambda x: np.sin(2 * np.pi * x / 3.0)  # noqa: E731  load as a function of position
    w_var = np.repeat(f(x_var)[:, :, None], 6, axis=2)
    al, n_valid = align_to_reference(t, x_ref, x_var, w_var)
    assert n_valid == 2001 - 5
    np.testing.assert_allclose(al[:, :n_valid, 2], f(x_ref)[:, :n_valid], atol=1e-9)


def test_files_and_figures(study, tmp_path):
    _, res = study
    names = write_study(res, tmp_path)
    for n in ("report.md", "metrics.json", "fig3a_road_fl.png", "fig4_profiles_fl.png",
              "fig5_forces_ref_fl.png", "fig6_forces_var1_fl.png", "fig7_forces_var2_fl.png",
              "fig8_forces_var3_fl.png"):
        assert n in names
        p = tmp_path / n
        assert p.is_file() and p.stat().st_size > 0, n
        if n.endswith(".png"):
            data = p.read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n", n
            assert len(data) > 10_000, n
    m = json.loads((tmp_path / "metrics.json").read_text())
    for s in ("linear", "nonlinear"):
        for v in ("var1", "var2", "var3"):
            for meth in ("virtual_road", "baseline"):
                fz = m["metrics"][s][v][meth]["fl"]["Fz"]
                assert math.isfinite(fz["rms_error"]) and math.isfinite(fz["damage_ratio"])
    text = (tmp_path / "report.md").read_text()
    assert "| nonlinear | var3 | rr |" in text and "What the numbers show" in text


def test_bad_input(study):
    drives, _ = study
    with pytest.raises(ValueError, match="'ref'"):
        run_study({"var1": drives["var1"]}, {"var1": {}}, {"linear": {}})
    with pytest.raises(ValueError, match="align"):
        run_study(drives, {v: {} for v in drives}, {"linear": load_surrogate()}, align="space")
    with pytest.raises(ValueError, match="wrench"):
        StudyDrive(name="x", t=np.arange(20.0), wrench=np.zeros((4, 19, 6)),
                   chassis_pose=np.zeros((20, 6)), chassis_velocity=np.zeros((20, 6)))


def test_cli_bad_input_exit_status(tmp_path, capsys):
    from roadcalc_ros.cli import main

    assert main(["study", "-o", str(tmp_path / "o"), "--bags", str(tmp_path / "none")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert main(["study", "-o", str(tmp_path / "o"), "--duration", "0"]) == 2
    assert "--duration" in capsys.readouterr().err
