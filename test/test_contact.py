"""Contact surrogate (issue 13, core/models/surrogates/contact.py): its index derivation against
core.analysis, inversion round trip against a forward simulation of a known road, streaming ==
batch, the wrench convention (Mx = +r_l Fy, My = -r_l Fx) and Theorem 2 on the shipped
reference drive (first 3 s): system AB of VehicleRef with contact surrogates driven by the
profiles of the two-step procedure reproduces the measured loads (forces <= 1e-3)."""
import pathlib

import numpy as np
import pytest

from roadcalc_ros.core.numerics.analysis import constraint_index_at, linearize
from roadcalc_ros.core.metrics import rms_error
from roadcalc_ros.core.models.surrogates import contact as C

REPO = pathlib.Path(__file__).resolve().parents[1]
H = 1e-3
V = 13.9


def motion(tt):
    """Analytic spindle motion: straight at 50 km/h, heave, roll (camber), spin and toe wobble."""
    tt = np.asarray(tt, dtype=float)
    q = np.zeros(tt.shape + (6,))
    v, a = np.zeros_like(q), np.zeros_like(q)
    q[..., 0], v[..., 0] = V * tt, V

    def sine(i, amp, f, off=0.0, rate=0.0):
        w = 2 * np.pi * f
        q[..., i] = off + rate * tt + amp * np.sin(w * tt)
        v[..., i] = rate + amp * w * np.cos(w * tt)
        a[..., i] = -amp * w * w * np.sin(w * tt)
    sine(1, 0.002, 1.3)
    sine(2, 0.003, 11.0, off=0.3)
    sine(3, 0.01, 3.0)
    sine(4, 0.02, 7.0, rate=V / 0.305)
    sine(5, 0.003, 0.8)
    return q, v, a


@pytest.fixture(scope="module")
def drive():
    p = C.ContactParams()
    n = 900
    t = np.arange(n) * H
    q_r, v_r, a_r = motion(t)
    zb = 0.3 + 4000.0 / p["vertical"]["k_body"]
    u = np.zeros((n, 6))
    u[:, 2] = zb + float(p.vertical.phi_inverse(4000.0)) + 0.004 * np.sin(2 * np.pi * 9 * t) \
        + 0.002 * np.sin(2 * np.pi * 23 * t)
    u[:, 0] = 0.002 + 0.001 * np.sin(2 * np.pi * 5 * t)
    u[:, 1] = 0.002 * np.sin(2 * np.pi * 2 * t)
    u[:, 3] = 0.01 * np.sin(2 * np.pi * 4 * t)
    u[:, 4] = 0.02 * np.sin(2 * np.pi * 6 * t)
    u[:, 5] = 0.001 * np.sin(2 * np.pi * 3 * t)
    sim = C.simulate_contact(p, t, q_r, v_r, a_r, u, substeps=4)
    return p, t, q_r, v_r, a_r, u, sim


def test_inversion_recovers_the_road_of_a_forward_simulation(drive):
    """forward(u) -> load -> invert: u back to RK4/interpolation accuracy (order h^4), the load
    reproduced to rounding (the algebraic channels are exact, the vertical chain Radau IIA)."""
    p, t, q_r, v_r, a_r, u, sim = drive
    inv = C.invert_contact(p, t, q_r, v_r, a_r, sim.wrench)
    assert np.abs(inv.residual).max() < 1e-8 * np.abs(sim.wrench).max()
    sl = slice(250, t.size - 8)           # after the vertical start transient
    err = np.abs(inv.u[sl] - u[sl]).max(axis=0) / np.ptp(u, axis=0)
    assert np.all(err < 1e-5), err
    assert not inv.lift_off.any() and not inv.floor.any()
    # the load has content on every channel (a check on zeros says nothing)
    assert np.all(sim.wrench.std(axis=0) > [100, 50, 300, 20, 100, 1])


@pytest.mark.parametrize("window", [1, 7, 37, 500])
def test_streaming_equals_batch(drive, window):
    p, t, q_r, v_r, a_r, u, sim = drive
    batch = C.invert_contact(p, t, q_r, v_r, a_r, sim.wrench)
    inv = C.ContactInverter(p, H)
    parts, firsts = [], []
    for s in range(0, t.size, window):
        f, uu = inv.push(q_r[s:s + window], v_r[s:s + window], a_r[s:s + window],
                         sim.wrench[s:s + window])
        parts.append(uu)
        firsts.append((f, len(uu)))
        # lag: at most 6 samples behind the input once the stencils are full
        if inv.samples_received >= 16:
            assert f + len(uu) >= inv.samples_received - inv.lag - window
    assert inv.lag == 6
    f, uu = inv.finish()
    parts.append(uu)
    out = np.concatenate(parts)
    assert out.shape == batch.u.shape
    assert np.abs(out - batch.u).max() <= 1e-12 * np.abs(batch.u).max()
    q_b, _ = inv.state()
    assert np.abs(q_b - batch.q_b).max() <= 1e-12 * np.abs(batch.q_b).max()


def test_index_two_by_the_closed_form_and_core_analysis(drive):
    """Docstring derivation: Sigma = h_x B (closed form) equals C B of the linearisation, its
    determinant the product formula, and constraint_index_at gives 2; in lift-off no finite
    index."""
    p, t, q_r, v_r, a_r, u, sim = drive
    fun = [lambda tt, i=i: motion(tt)[i] for i in range(3)]
    f, h = C.dae_functions(p, *fun)
    for k in (100, 400, 777):
        x = np.concatenate([sim.q_b[k], sim.v_b[k, 2:3]])
        assert constraint_index_at(f, h, t[k], x, u[k]) == 2
        A, B, Cm, D = linearize(f, h, t[k], x, u[k])
        S = C.sigma_matrix(p, q_r[k], v_r[k], sim.q_b[k], sim.v_b[k], u[k])
        assert np.abs(D).max() == 0.0
        assert np.abs(Cm @ B - S).max() <= 1e-6 * np.abs(S).max()
        det = C.sigma_determinant(p, q_r[k], v_r[k], sim.q_b[k], sim.v_b[k], u[k])
        assert np.linalg.det(S) == pytest.approx(det, rel=1e-9)
        assert det > 0
    k = 400
    x = np.concatenate([sim.q_b[k], sim.v_b[k, 2:3]])
    lifted = u[k].copy()
    lifted[2] = sim.q_b[k, 2] - 0.01                 # road below the belt: lift-off
    with pytest.raises(ValueError, match="no finite index"):
        constraint_index_at(f, h, t[k], x, lifted)


def test_wrench_convention_forces_at_the_contact_point():
    """A pure longitudinal / lateral contact force at r_l below the centre (DESIGN wrench: load on
    the spindle, moments about the wheel centre): Mx = +r_l Fy, My = -r_l Fx."""
    p = C.ContactParams().replace(moments={"rolling": 0.0, "mx_fy": 0.0, "mx_camber": 0.0,
                                           "trail": 0.0, "mz_camber": 0.0},
                                  lateral={"camber": 0.0})
    q_r, v_r, a_r = (np.zeros(6) for _ in range(3))
    q_r[2] = 0.3
    v_r[0], v_r[4] = V, V / 0.3
    q_b, v_b = np.zeros(6), np.zeros(6)
    q_b[2] = 0.3 + 4000.0 / p["vertical"]["k_body"]
    r_l = p.r0 - float(p.deflection(4000.0))
    for slot, (fi, mi, sign) in ((0, (0, 4, -1.0)), (1, (1, 3, 1.0))):
        qb = q_b.copy()
        qb[slot] = 0.01
        w = C.spindle_load(p, q_r, v_r, a_r, qb, v_b)
        assert w[2] == pytest.approx(4000.0)
        assert abs(w[fi]) > 100.0
        assert w[mi] == pytest.approx(sign * r_l * w[fi], rel=1e-12)
    # a tilted road plane turns the normal force (Fx = -N s_x), through the centre: no My
    qb = q_b.copy()
    qb[4] = 0.02
    w = C.spindle_load(p, q_r, v_r, a_r, qb, v_b)
    assert w[0] == pytest.approx(-0.02 * 4000.0) and w[4] == pytest.approx(0.0, abs=1e-9)


def test_bad_parameters_name_the_key():
    with pytest.raises(ValueError, match=r"contact\.lateral\.sigma: must be > 0"):
        C.ContactParams.from_dict({"model": "contact", "contact": {"lateral": {"sigma": 0}}})
    with pytest.raises(ValueError, match=r"contact\.longitudinal: unknown key 'sigmaa'"):
        C.ContactParams.from_dict({"model": "contact", "contact": {"longitudinal": {"sigmaa": 1}}})
    with pytest.raises(ValueError, match=r"slip stiffness must be > 0"):
        C.ContactParams.from_dict({"model": "contact",
                                   "contact": {"longitudinal": {"kx": [1.0, -5.0, 0.0]}}})


@pytest.fixture(scope="module")
def shipped3():
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.inputs import load_reference, load_two_step_config
    from roadcalc_ros.core.method.twostep import two_step
    bag = REPO / "bags" / "ref_isoC_50kmh_10s"
    d, ref, cfg = read_drive(bag), load_reference(bag), load_two_step_config("ref")
    n = 3000
    W = d.wrench_array()[:, :n]
    return d.t[:n], W, ref, cfg, two_step(cfg, d.t[:n], W, reference=ref)


def test_theorem2_contact_on_shipped_reference(shipped3):
    """Theorem 2 with the contact surrogate (shipped config/surrogate_contact.yaml) through the
    Surrogate protocol: step 1 as for every surrogate, step 2 the contact inversion, system AB
    (method.coupled.simulate_coupled) of the reference car with step 1's guidance: forces
    <= 1e-3, torques <= 1e-2 relative RMS (issue 5 §3 tolerances)."""
    from roadcalc_ros.core.method.coupled import simulate_coupled
    from roadcalc_ros.core.method.twostep import make_guide, make_model
    from roadcalc_ros.core.models.surrogates import from_config
    from roadcalc_ros.io.config import load_config_file
    t, W, ref, cfg, r = shipped3
    sur = from_config(load_config_file("surrogate_contact.yaml"))
    assert isinstance(sur, C.ContactSurrogate) and sur.index() == 2
    inv = sur.invert(t, r.pos, r.vel, r.acc, W)
    assert not inv.unmatched.any() and abs(inv.residual).max() < 1e-6
    qb0, vb0 = sur.start_state(r.pos[:, 0], r.vel[:, 0], r.acc[:, 0], W[:, 0])
    ab = simulate_coupled(make_model(cfg, ref), sur, t, inv.u, r.x0, qb0, vb0,
                          guide=make_guide(cfg, ref))
    e = np.array([[rms_error(W[j, :, c], ab.wrench[j, :, c]) for c in range(6)]
                  for j in range(4)])
    assert e[:, :3].max() <= 1e-3, e
    assert e[:, 3:].max() <= 1e-2, e
    assert np.all(np.std(W[:, :, 0], axis=1) > 50.0)       # real Fx content


def test_cli_invert_simulate_run_with_the_contact_surrogate(tmp_path, capsys):
    """``--surrogate config/surrogate_contact.yaml`` through the command line with no special
    case: measure (1.2 s, ISO class C up to 5 cycles/m) -> invert -> simulate --vehicle ref ->
    compare: Theorem 2 (forces <= 1e-3, torques <= 1e-2); `roadcalc run` (the node suite:
    vehicle node + four inversion nodes with the contact model) gives invert's profiles."""
    import json

    from roadcalc_ros.cli import main as roadcalc
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.config import config_dir
    from roadcalc_ros.io.meta import read_meta
    sur = str(config_dir() / "surrogate_contact.yaml")
    bag, inv, sim, run = (tmp_path / n for n in ("m", "inv", "sim", "run"))
    assert roadcalc(["measure", "-o", str(bag), "--duration", "1.2", "--road",
                     "iso8608:C,nmax=5", "--no-progress"]) == 0
    assert roadcalc(["invert", str(bag), "-o", str(inv), "--surrogate", sur]) == 0
    assert read_meta(inv)["surrogate"]["model"] == "contact"
    assert roadcalc(["simulate", str(inv), "-o", str(sim), "--vehicle", "ref"]) == 0
    capsys.readouterr()
    assert roadcalc(["compare", str(bag), str(sim), "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    for w in ("fl", "fr", "rl", "rr"):
        for c in ("Fx", "Fy", "Fz"):
            assert table[w][c]["rms_error"] <= 1e-3, (w, c, table[w][c])
        for c in ("Mx", "My", "Mz"):
            assert table[w][c]["rms_error"] <= 1e-2, (w, c, table[w][c])
    assert roadcalc(["run", str(bag), "-o", str(run), "--surrogate", sur, "--no-check"]) == 0
    a, b = read_drive(inv), read_drive(run)
    for w in ("fl", "fr", "rl", "rr"):
        np.testing.assert_allclose(b.profiles[w], a.profiles[w], rtol=0,
                                   atol=1e-9 * np.abs(a.profiles[w]).max())
