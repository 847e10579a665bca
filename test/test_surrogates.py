"""The Surrogate protocol (core/models/surrogates/base.py, issue 15): the registry selects the
model by the YAML's ``model:`` key, and a model the procedure has never seen runs through the
two-step procedure and system AB unchanged.

The third model is defined here, in the test, as a user would add one: a surrogate whose
vertical road spring hardens cubically, ``F_U,z = k0 (d + a d^3)`` (``d = u_z - qB_z``), linear
in the other DoF. Its inversion is the diagonal model's Radau IIA path in the road force
followed by ``u_z = qB_z + phi^-1(F_U,z)`` (exact: collocation is invariant under this pointwise
change of the algebraic variable, as for the nonlinear model). Theorem 2 (paper §3.1): system AB
of the reference vehicle with this surrogate, driven by the profiles its inversion computed,
reproduces the measured loads; measured here on Fz of a 1 s virtual measurement.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from roadcalc_ros.core.method.coupled import (_spindle_pos_vel, simulate_coupled,
                                              variant_initial_state)
from roadcalc_ros.core.method.twostep import (Step1Reference, TwoStepConfig, make_guide,
                                              make_model, two_step)
from roadcalc_ros.core.metrics import rms_error
from roadcalc_ros.core.models import surrogates as S
from roadcalc_ros.core.models.road import parse_road_spec
from roadcalc_ros.core.models.surrogates.base import _MODELS
from roadcalc_ros.core.models.surrogates.diagonal import SurrogateInverter, SurrogateParams
from roadcalc_ros.core.models.vehicle import VehicleModel
from roadcalc_ros.core.virtual import measure
from roadcalc_ros.io.config import config_dir, load_config_file, load_surrogate, load_vehicle, \
    load_yaml

WHEELS = S.WHEELS
HARDENING = 3000.0      # a [1/m^2]: +30 % tangent stiffness at the static 10 mm


# ------------------------------------------------------------------ the third model
@dataclass(frozen=True)
class CubicParams:
    linear: SurrogateParams
    hardening: float

    mass = property(lambda self: self.linear.mass)
    k_body = property(lambda self: self.linear.k_body)
    d_body = property(lambda self: self.linear.d_body)
    k_road = property(lambda self: self.linear.k_road)
    hub_mass = property(lambda self: self.linear.hub_mass)

    @property
    def k0(self):
        return float(self.linear.k_road[2])

    def phi(self, d):
        return self.k0 * (d + self.hardening * d ** 3)

    def phi_inverse(self, f):
        f = np.asarray(f, dtype=float)
        d = f / self.k0
        for _ in range(50):          # Newton on a monotone cubic
            step = (self.phi(d) - f) / (self.k0 * (1.0 + 3.0 * self.hardening * d * d))
            d = d - step
            if np.all(np.abs(step) <= 1e-16 * (1e-3 + np.abs(d))):
                break
        return d

    def to_dict(self):
        return {"surrogate": self.linear.to_dict(), "cubic": {"hardening": self.hardening}}


class CubicInverter(S.Inverter):
    def __init__(self, p, h, *, substeps, stencil):
        self.p = p
        self._lin = SurrogateInverter(p.linear, h, substeps=substeps, stencil=stencil)

    lag = property(lambda self: self._lin.lag)
    min_samples = property(lambda self: self._lin.min_samples)
    samples_received = property(lambda self: self._lin.samples_received)

    def _road(self, first, u_lin):
        qb = self._lin.state()[0][first:first + u_lin.shape[0]]
        f = self.p.k_road[2] * (u_lin[:, 2] - qb[:, 2])       # F_U,z of the linear path
        u = u_lin.copy()
        u[:, 2] = qb[:, 2] + self.p.phi_inverse(f)
        return first, u

    def push(self, q_r, v_r, a_r, wrench):
        return self._road(*self._lin.push(q_r, v_r, a_r, wrench))

    def finish(self):
        return self._road(*self._lin.finish())

    def state(self):
        return self._lin.state()


class CubicSurrogate(S.Surrogate):
    name = "cubic"
    params_type = CubicParams
    config_blocks = ("cubic",)

    @classmethod
    def from_config(cls, config):
        a = float(config["cubic"]["hardening"])
        return cls({w: CubicParams(SurrogateParams.from_dict(config, w), a) for w in WHEELS})

    def to_config(self):
        d = self.params["fl"].to_dict()
        return {"model": self.name, "surrogate": d["surrogate"], "cubic": d["cubic"]}

    def rest_state(self, q_r0, v_r0, a_r0, u0):
        q_r0, u0, a_r0 = (np.asarray(x, dtype=float) for x in (q_r0, u0, a_r0))
        kb, ku, m = (self._stack(k) for k in ("k_body", "k_road", "mass"))
        qb = (kb * q_r0 + ku * u0 - m * a_r0) / (kb + ku)
        for j, w in enumerate(WHEELS):
            p = self.params[w]
            q = qb[j, 2]
            for _ in range(50):
                d = u0[j, 2] - q
                r = kb[j, 2] * (q_r0[j, 2] - q) + p.phi(d) - m[j, 2] * a_r0[j, 2]
                q += r / (kb[j, 2] + p.k0 * (1.0 + 3.0 * p.hardening * d * d))
            qb[j, 2] = q
        return qb, np.asarray(v_r0, dtype=float).copy()

    def static_compliance(self):
        return 1.0 / self._stack("k_body")[:, 2] + 1.0 / self._stack("k_road")[:, 2]

    def static_sag_excess(self, fz):
        return np.array([float(self.params[w].phi_inverse(fz[j])) - fz[j] / self.params[w].k0
                         for j, w in enumerate(WHEELS)])

    def road_force(self, q_b, u):
        fu = self._stack("k_road") * (u - q_b)
        fu[:, 2] = [self.params[w].phi(u[j, 2] - q_b[j, 2]) for j, w in enumerate(WHEELS)]
        return fu

    def index(self):
        return 2

    def inverter(self, wheel, sample_period, *, substeps=16, stencil=8):
        return CubicInverter(self.params[wheel], sample_period, substeps=substeps,
                             stencil=stencil)


@pytest.fixture
def cubic_registered():
    S.register(CubicSurrogate)
    try:
        yield CubicSurrogate
    finally:
        _MODELS.pop("cubic", None)


def _config(**extra):
    c = dict(load_surrogate())
    c.pop("_source", None)
    c.update(extra)
    return c


# ------------------------------------------------------------------ registry
def test_registry_selects_the_model_by_its_key(cubic_registered):
    assert isinstance(S.from_config(_config()), S.DiagonalSurrogate)               # default
    assert isinstance(S.from_config(_config(model="diagonal")), S.DiagonalSurrogate)
    nl = load_yaml(config_dir() / "surrogate_nl.yaml")
    assert isinstance(S.from_config(nl), S.NonlinearSurrogate)        # its block selects it
    assert isinstance(S.from_config({**nl, "model": "nonlinear"}), S.NonlinearSurrogate)
    cub = S.from_config(_config(cubic={"hardening": HARDENING}))
    assert isinstance(cub, CubicSurrogate) and cub.params["rr"].hardening == HARDENING
    for model in (S.DiagonalSurrogate, S.NonlinearSurrogate):
        sur = model.from_config(nl)
        back = S.from_config(sur.to_config())          # round trip through the YAML content
        assert type(back) is model and back.to_config() == sur.to_config()
        assert sur.index() == 2                        # the paper's index-2 DAE (eq. 47)
    ct = S.from_config(load_yaml(config_dir() / "surrogate_contact.yaml"))   # issue 13
    back = S.from_config(ct.to_config())
    assert type(back) is S.ContactSurrogate and back.to_config() == ct.to_config()
    assert ct.index() == 2


def test_registry_names_what_is_wrong(cubic_registered):
    with pytest.raises(ValueError, match=r"model: unknown surrogate model 'contakt' \(known: "
                                         r"contact, cubic, diagonal, nonlinear\)"):
        S.from_config(_config(model="contakt"))
    nl = load_yaml(config_dir() / "surrogate_nl.yaml")
    # the old silent case: the nonlinear block read by the diagonal model
    with pytest.raises(ValueError, match="nonlinear: not a key of the diagonal surrogate "
                                         r"\(a block of model 'nonlinear': set model: nonlinear\)"):
        S.from_config({**nl, "model": "diagonal"})
    with pytest.raises(ValueError, match="blocks of the models"):
        S.from_config({**nl, "cubic": {"hardening": 1.0}})


# ------------------------------------------------------------------ two_step and system AB
@pytest.fixture(scope="module")
def drive():
    vp = load_vehicle("ref")
    res = measure.virtual_measurement(vp, load_config_file("tire.yaml"),
                                      parse_road_spec("iso8608:C,nmax=5", seed=3),
                                      speed_kmh=50.0, duration=1.0, rate=1000.0)
    ref = Step1Reference(t=res.t, chassis_pose=res.chassis_pose,
                         chassis_velocity=res.chassis_velocity, spindle_pos=res.spindle_pos,
                         spindle_vel=res.spindle_vel, drive_torque=res.drive_torque,
                         target_speed=50.0 / 3.6)
    return vp, res, ref


def test_a_third_model_runs_through_two_step_and_system_ab(cubic_registered, drive):
    vp, res, ref = drive
    cfg = TwoStepConfig(vehicle=vp, surrogate=_config(cubic={"hardening": HARDENING}))
    assert isinstance(cfg.surrogate_model, CubicSurrogate)
    r = two_step(cfg, res.t, res.wrench, reference=ref)
    assert np.abs(r.residual).max() < 1e-6            # eq. 47 on the samples [N, N m]
    # the model ran: its vertical profile differs from the diagonal one by the hardening
    lin = two_step(TwoStepConfig(vehicle=vp, surrogate=_config()), res.t, res.wrench,
                   states=(r.pos, r.vel, r.acc))
    np.testing.assert_allclose(r.u[:, :, [0, 1, 3, 4, 5]], lin.u[:, :, [0, 1, 3, 4, 5]],
                               rtol=0, atol=1e-12)
    assert np.abs(r.u[:, :, 2] - lin.u[:, :, 2]).min() > 1e-4          # m (a d^3 ~ 0.3-2 mm)
    # Theorem 2: system AB of the reference vehicle with this surrogate, step 1's start/guide
    sur = cfg.surrogate_model
    qb0, vb0 = sur.start_state(r.pos[:, 0], r.vel[:, 0], r.acc[:, 0], res.wrench[:, 0])
    ab = simulate_coupled(make_model(cfg, ref), sur, res.t, r.u, r.x0, qb0, vb0,
                          guide=make_guide(cfg, ref))
    e_fz = [rms_error(res.wrench[j, :, 2], ab.wrench[j, :, 2]) for j in range(4)]
    assert max(e_fz) <= 1e-3, e_fz
    # with the diagonal model the same profiles miss the loads: the model matters
    qd, vd = S.DiagonalSurrogate.from_config(_config()).start_state(
        r.pos[:, 0], r.vel[:, 0], r.acc[:, 0], res.wrench[:, 0])
    wrong = simulate_coupled(make_model(cfg, ref), S.DiagonalSurrogate.from_config(_config()),
                             res.t, r.u, r.x0, qd, vd, guide=make_guide(cfg, ref))
    assert min(rms_error(res.wrench[j, :, 2], wrong.wrench[j, :, 2]) for j in range(4)) > 1e-2
    # a variant (var1, +100 kg) on these profiles: placed on the road by the model's static
    # sag, it carries its weight (mean vertical load after the start transient)
    m1 = VehicleModel(load_vehicle("var1"), target_speed=r.target_speed)
    x1 = variant_initial_state(m1, sur, r.pos[:, 0], r.vel[:, 0], r.u[:, 0],
                               float(res.drive_torque[0]))
    q1, v1 = sur.rest_state(*_spindle_pos_vel(x1), np.zeros((4, 6)), r.u[:, 0])
    var = simulate_coupled(m1, sur, res.t, r.u, x1, q1, v1)
    fz0 = var.wrench[:, 0, 2].sum()                    # start: standing still on the road
    assert abs(fz0 / m1.static_wheel_loads()[:, 2].sum() - 1.0) < 0.05, fz0


# ------------------------------------------------------------------ the command line
def test_cli_runs_the_model_its_yaml_names(synthetic_bag, tmp_path, capsys):
    """``--surrogate config/surrogate_nl.yaml`` runs the nonlinear model (it used to run the
    diagonal one with that file's linear numbers, silently); an unknown model is one line
    naming the file and the key, exit 2, no output."""
    import yaml

    from roadcalc_ros.cli import main as roadcalc
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.meta import read_meta

    nl_yaml = config_dir() / "surrogate_nl.yaml"
    out = {}
    for name, sur in (("diag", []), ("nl", ["--surrogate", str(nl_yaml)])):
        out[name] = tmp_path / name
        assert roadcalc(["invert", str(synthetic_bag), "-o", str(out[name]), "--speed", "50",
                         *sur]) == 0
    capsys.readouterr()
    assert read_meta(out["nl"])["surrogate"]["nonlinear"]["progressive"] == 33.0
    d, n = read_drive(out["diag"]), read_drive(out["nl"])
    # the nonlinear model's road: same spindle motion, other z profile, x identical
    np.testing.assert_array_equal(n.states["fl"][0], d.states["fl"][0])
    nl = S.NonlinearSurrogate.from_config(load_yaml(nl_yaml))
    st = n.states["fl"]
    inv = nl.inverter("fl", 1e-3)
    w = n.wrench_array()[0]
    u = np.concatenate([inv.push(st[0], st[1], st[2], w)[1], inv.finish()[1]])
    np.testing.assert_allclose(n.profiles["fl"], u, rtol=0, atol=1e-12)
    assert np.abs(n.profiles["fl"][:, 2] - d.profiles["fl"][:, 2]).max() > 1e-3
    # bad model name: one line, file and key named, exit 2, nothing written
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**load_yaml(config_dir() / "surrogate.yaml"),
                                   "model": "contakt"}))
    assert roadcalc(["invert", str(synthetic_bag), "-o", str(tmp_path / "x"), "--speed", "50",
                     "--surrogate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "model: unknown surrogate model 'contakt'" \
        in err[0], err
    assert not (tmp_path / "x").exists()
