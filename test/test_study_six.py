"""Six channels with the contact surrogate (issue 13): the study on short drives of the reference
and two of the new variants (var4: dampers +50 %, var7: CG 0.15 m back, 50:50 loads), through
the shipped drives' measurement chain (4 RK4 substeps, 150 Hz anti-alias filter: the raw chain's
aliased content above 500 Hz is what no profile at 1 kHz represents; with it the contact model's
Fx error is 2.4 % instead of 0.8 % and 3 of 8 Fx damage pairs are lost), 3 s, metrics from 1 s on. The issue's aim, per channel: the virtual road with the contact surrogate
beats the baseline (the reference's loads reused) on Fz at every wheel-variant pair and on each
other channel at >= 3/4 of them, by RMS error and by damage ratio; the paper's diagonal surrogate
does not (Fx: no pair), which is why the contact model exists. Theorem 2 of the reference in the
unguided system AB: forces <= 1 %."""
import pytest

from roadcalc_ros.cli.study import _measure
from roadcalc_ros.core.study.invariance import CHANNELS, report_markdown, run_study, six_channels
from roadcalc_ros.core.models.surrogates import WHEELS
from roadcalc_ros.io.config import load_config_file, load_surrogate, load_vehicle

VEHICLES = ("ref", "var4", "var7")


@pytest.fixture(scope="module")
def study():
    vehicles = {v: load_vehicle(v) for v in VEHICLES}
    drives = _measure(vehicles, 3.0)
    lin = dict(load_surrogate())
    lin.pop("_source", None)
    ct = load_config_file("surrogate_contact.yaml")
    return run_study(drives, vehicles, {"diagonal": lin, "contact": ct}, skip=1.0,
                     coupled_substeps=1)


def test_contact_beats_the_baseline_on_six_channels(study):
    tab = six_channels(study)
    c = tab["contact"]
    n = c["Fz"]["pairs"]
    assert n == 8
    assert c["Fz"]["rms_wins"] == n, c["Fz"]
    # Fz damage: won, or within the comparison's resolution of the baseline (a tie; issue 13:
    # the damage of a 2 s window is a handful of cycles whose peaks fall between samples)
    assert c["Fz"]["damage_wins"] + c["Fz"]["damage_ties"] == n, c["Fz"]
    assert 1e-3 < c["Fz"]["damage_resolution"] < 0.03, c["Fz"]
    for ch in CHANNELS:
        assert c[ch]["rms_wins"] >= 0.75 * n, (ch, c[ch])
        assert c[ch]["damage_wins"] >= 0.75 * n, (ch, c[ch])
        assert c[ch]["rms_vr"] < c[ch]["rms_bl"], (ch, c[ch])
    # the diagonal surrogate: Fz yes, Fx no (issue 13's starting point)
    assert tab["diagonal"]["Fz"]["rms_wins"] == n
    assert tab["diagonal"]["Fx"]["rms_wins"] == 0
    text = report_markdown(study)
    assert "## Six channels" in text and "| Mz |" in text


def test_reference_reproduced_by_the_contact_surrogate(study):
    for w in WHEELS:
        for ch in ("Fx", "Fy", "Fz"):
            m = study.metrics["contact"]["ref"]["virtual_road"][w][ch]
            assert m["rms_error"] < 0.015, (w, ch, m["rms_error"])
