"""roadcalc fit-surrogate (issue 13): the contact surrogate identified from virtual rig tests of the
detailed tire. References: the tire's own laws (radial spring cz1/cz2, relaxation lengths,
camber thrust pvy3, rolling resistance qsy1/qsy3 of config/tire.yaml) are recovered, each test's
residual is small, the shipped config/surrogate_contact.yaml is this command's output, and bad
input exits 2 with one line and writes nothing."""
import math

import numpy as np
import pytest
import yaml

from roadcalc_ros.cli import main as roadcalc
from roadcalc_ros.core.models.surrogates.contact import ContactParams
from roadcalc_ros.core.models.surrogates.identify import fit_contact
from roadcalc_ros.io.config import config_dir, load_config_file

V = 50.0 / 3.6


@pytest.fixture(scope="module")
def fitted():
    return fit_contact(load_config_file("tire.yaml"), V, 3700.0)


def test_fit_recovers_the_tire_laws(fitted):
    cp, rep = fitted
    tire = load_config_file("tire.yaml")["tire"]
    r = cp["radius"]
    assert r["c1"] == pytest.approx(tire["vertical"]["cz1"], rel=1e-9)
    assert r["c2"] == pytest.approx(tire["vertical"]["cz2"], rel=1e-9)
    assert cp["lateral"]["sigma"] == pytest.approx(tire["relaxation"]["sigma_alpha"], rel=5e-3)
    assert cp["longitudinal"]["sigma"] == pytest.approx(tire["relaxation"]["sigma_kappa"], rel=5e-3)
    assert cp["lateral"]["camber"] == pytest.approx(tire["lateral"]["pvy3"], rel=1e-9)
    ro = tire["rolling"]
    assert cp["moments"]["rolling"] == pytest.approx(
        tire["geometry"]["r0"] * (ro["qsy1"] + ro["qsy3"] * V / ro["v0"]), rel=1e-6)
    # slip stiffness at the operating point: Kx = pkx1 Fz exp(pkx3 dfz) of the tire
    lo = tire["longitudinal"]
    dfz = (3700.0 - tire["vertical"]["fz0"]) / tire["vertical"]["fz0"]
    kx = lo["pkx1"] * 3700.0 * math.exp(lo["pkx3"] * dfz)
    assert float(cp.c_kappa(3700.0)) == pytest.approx(kx, rel=1e-2)


def test_fit_report_residuals_and_standard_errors(fitted):
    cp, rep = fitted
    t = rep.tests
    for name in ("longitudinal slip", "lateral slip", "camber", "relaxation (lateral)",
                 "relaxation (longitudinal)"):
        assert max(t[name]["residual"].values()) < 1e-2, (name, t[name])
    assert t["vertical dynamic"]["residual"]["|K| 1-20 Hz (max)"] < 0.1
    # every fitted parameter has a finite standard error smaller than its value
    for name, tt in t.items():
        for key, (v, s) in tt["params"].items():
            assert math.isfinite(s) and s < abs(v), (name, key, v, s)
    # the cleat: the inverted road plane is the tire's effective one
    c = t["cleat (validation)"]["residual"]
    assert c["slope max |s_x - tire| [rad]"] < 1e-3 * c["slope peak tire [rad]"] * 10
    assert c["slope peak tire [rad]"] > 0.01


def test_cli_writes_the_shipped_file(tmp_path, capsys):
    out = tmp_path / "s.yaml"
    assert roadcalc(["fit-surrogate", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "lateral slip: residual" in text and "+-" in text
    got = yaml.safe_load(out.read_text())
    shipped = yaml.safe_load((config_dir() / "surrogate_contact.yaml").read_text())
    assert got == shipped
    assert ContactParams.from_dict(got, "fl") == ContactParams.from_dict(shipped, "fl")


@pytest.mark.parametrize("argv, msg", [
    (["--speed", "0"], "--speed"),
    (["--load", "-5"], "--load"),
    (["--tire", "/nonexistent.yaml"], "not found"),
])
def test_cli_bad_input(tmp_path, capsys, argv, msg):
    out = tmp_path / "s.yaml"
    assert roadcalc(["fit-surrogate", "-o", str(out)] + argv) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "s.yaml"
    out.write_text("x")
    assert roadcalc(["fit-surrogate", "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "x"
