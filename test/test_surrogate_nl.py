"""Nonlinear tire surrogate (lift-off, progressive vertical spring): inversion and forward model.

References: M. Burger, Multibody Syst. Dyn. 2013, eqs. 45-47 (surrogate and inverse problem);
Hairer & Wanner, Solving ODEs II, SS VII.4 (Radau IIA, s = 3: order 5 in the differential,
3 in the index-2 algebraic variable). The reference loads are computed independently with
scipy's DOP853 (rtol 1e-12) from analytic spindle motion and road.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from roadcalc_ros.core.models.surrogates import diagonal as lin
from roadcalc_ros.core.numerics.analysis import constraint_index_at
from roadcalc_ros.core.numerics.inversion import solve_control_constraint
from roadcalc_ros.core.models.surrogates.nonlinear import (
    NonlinearSurrogateInverter,
    NonlinearSurrogateParams,
    NonlinearSurrogate,
    invert_surrogate_nl,
    nl_dae_functions,
    simulate_surrogate_nl,
)

BASE = {
    "mass": [8.0, 8.0, 8.0, 0.35, 0.7, 0.35],
    "k_body": [5.0e5, 3.0e5, 5.0e5, 3.0e4, 6.0e4, 2.0e4],
    "d_body": [400.0, 300.0, 400.0, 20.0, 40.0, 15.0],
    "k_road": [3.0e5, 2.0e5, 2.65e5, 2.0e4, 4.0e4, 1.5e4],
    "hub_mass": [8.0, 8.0, 8.0, 0.35, 0.7, 0.35],
}
RATE = 1000.0


def params(c=33.0, lift_off=True):
    return NonlinearSurrogateParams.from_dict(
        {"surrogate": BASE, "nonlinear": {"progressive": c, "lift_off": lift_off}})


def motion(t):
    """Analytic spindle motion (6,) and derivatives; smooth, a few Hz (vehicle motion)."""
    w = 2 * np.pi * np.array([2.1, 1.3, 3.0, 0.9, 1.7, 1.1])
    a = np.array([0.01, 0.004, 0.015, 0.01, 0.02, 0.008])
    ph = np.array([0.3, 1.0, 0.0, 2.0, 0.5, 1.5])
    q = a * np.sin(w * t + ph)
    q[4] += 40.0 * t  # spin angle grows
    v = a * w * np.cos(w * t + ph)
    v[4] += 40.0
    acc = -a * w ** 2 * np.sin(w * t + ph)
    return q, v, acc


def road(t, drop=0.0):
    """Analytic road (6,): vertical ~ 12 mm compression at rest, 4 mm at 7 Hz; a smooth
    hole of depth ``drop`` [m] around t = 0.25 s (lift-off when deep enough)."""
    q, _, _ = motion(t)
    u = np.array([0.002 * np.sin(2 * np.pi * 5 * t), 0.001 * np.cos(2 * np.pi * 4 * t),
                  0.0195 + 0.004 * np.sin(2 * np.pi * 7 * t), 0.01 * np.sin(2 * np.pi * 3 * t),
                  0.0, 0.005 * np.sin(2 * np.pi * 2 * t)])
    u[4] = q[4] + 0.05  # spin: road torque spring around the rolling angle
    u[2] += q[2] - drop * np.exp(-((t - 0.25) / 0.012) ** 2)
    return u


def reference_drive(p, duration=0.5, drop=0.0):
    """Load v_REF from eq. 45 integrated by DOP853 (rtol 1e-12) and eq. 46 at the samples."""
    t = np.arange(int(round(duration * RATE)) + 1) / RATE
    mot = [motion(tt) for tt in t]
    q_r, v_r, a_r = (np.array([m[i] for m in mot]) for i in range(3))
    u = np.array([road(tt, drop) for tt in t])
    # start in the steady state (vB = vR, aB = aR) of t = 0 -- found by a short run-in
    def rhs(tt, y):
        q, v, _ = motion(tt)
        return np.concatenate([y[6:], p.body_acceleration(q, v, y[:6], y[6:], road(tt, drop))])
    y0 = np.concatenate([road(0.0), motion(0.0)[1]])
    y0[:6] = (p.k_body * q_r[0] + p.k_road * u[0]) / (p.k_body + p.k_road)
    sol = solve_ivp(rhs, (-0.3, t[-1]), y0, method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=np.concatenate([[-0.3], t]), first_step=1e-5, max_step=2e-4)
    y = sol.y[:, 1:].T
    q_b, v_b = y[:, :6], y[:, 6:]
    wrench = p.spindle_load(q_r, v_r, a_r, q_b, v_b)
    return t, q_r, v_r, a_r, u, wrench, q_b, v_b


@pytest.fixture(scope="module")
def drive():
    p = params()
    return p, reference_drive(p)


def rel_rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def test_inversion_recovers_known_road_and_forward_reproduces_load(drive):
    p, (t, q_r, v_r, a_r, u_true, wrench, _, _) = drive
    inv = invert_surrogate_nl(p, t, q_r, v_r, a_r, wrench)
    assert not inv.lift_off.any()
    # start transient: the first samples' u comes from one-sided stencils; the difference
    # decays with the belt modes (measured: 4e-5 -> 2e-6 -> 8e-9 relative at 0, 0.1, 0.3 s)
    skip = 250
    # u_z: Radau IIA O(hs^3) in the index-2 variable (hs = 62.5 us): measured 4e-12 m
    err_z = np.abs(inv.u[skip:, 2] - u_true[skip:, 2]).max()
    assert err_z < 1e-9
    sim = simulate_surrogate_nl(p, t, q_r, v_r, a_r, inv.u, x0=(inv.q_b[0], inv.v_b[0]))
    # brief: forward(invert(load)) reproduces the load to <= 1e-6 relative RMS (per channel)
    for j in range(6):
        assert rel_rms(sim.wrench[skip:, j], wrench[skip:, j]) <= 1e-6, j
    assert not sim.lift_off.any()


def test_forward_matches_dop853_reference(drive):
    p, (t, q_r, v_r, a_r, u_true, wrench, q_b, v_b) = drive
    sim = simulate_surrogate_nl(p, t, q_r, v_r, a_r, u_true, x0=(q_b[0], v_b[0]), substeps=4)
    # Radau IIA order 5 with hs = 0.25 ms; the interpolation of the analytic inputs O(h^8):
    # measured 6e-13
    assert rel_rms(sim.wrench[:, 2], wrench[:, 2]) < 1e-10


def test_small_progressivity_tends_to_linear(drive):
    _, (t, q_r, v_r, a_r, _, _, _, _) = drive
    p0 = params(c=0.0)
    # load of the c = 0 surrogate (= linear when in contact)
    t, q_r, v_r, a_r, u_true, wrench, _, _ = reference_drive(p0, duration=0.3)
    u_lin = lin.invert_surrogate(p0.linear, t, q_r, v_r, a_r, wrench).u
    diffs = []
    for c in (1e-2, 1e-1, 1.0):
        u_nl = invert_surrogate_nl(params(c), t, q_r, v_r, a_r, wrench).u
        diffs.append(np.abs(u_nl - u_lin).max())
        # only the vertical DoF changes
        np.testing.assert_array_equal(u_nl[:, [0, 1, 3, 4, 5]], u_lin[:, [0, 1, 3, 4, 5]])
    np.testing.assert_allclose(invert_surrogate_nl(params(0.0), t, q_r, v_r, a_r, wrench).u, u_lin,
                               rtol=0, atol=1e-15)
    # first order in c: delta_nl - delta_lin = -c delta^2 + O(c^2)  (delta ~ 12 mm)
    assert diffs[0] < 1e-2 * 0.02 ** 2  # c delta_max^2, delta_max < 20 mm
    assert diffs[1] / diffs[0] == pytest.approx(10.0, rel=0.02)
    assert diffs[2] / diffs[1] == pytest.approx(10.0, rel=0.2)


def test_index_two_in_contact_and_no_index_in_lift_off(drive):
    p, (t, q_r, v_r, a_r, u_true, wrench, q_b, v_b) = drive
    fun = [lambda tt, i=i: motion(tt)[i] for i in range(3)]
    for dof in range(6):
        f, h = nl_dae_functions(p, *fun, dof=dof)
        x = np.array([q_b[10, dof], v_b[10, dof]])
        assert constraint_index_at(f, h, t[10], x, np.array([u_true[10, dof]])) == 2
    f, h = nl_dae_functions(p, *fun, dof=2)
    x = np.array([q_b[10, 2], v_b[10, 2]])
    with pytest.raises(ValueError, match="no finite index"):
        constraint_index_at(f, h, t[10], x, np.array([q_b[10, 2] - 0.01]))  # delta < 0


def test_general_control_constraint_solver_agrees(drive):
    """The same nonlinear DAE (u as unknown) on core.numerics.inversion / core.numerics.dae (RADAU5-class)."""
    p, (t, q_r, v_r, a_r, u_true, wrench, q_b, v_b) = drive
    n = 151
    fun = [lambda tt, i=i: motion(tt)[i] for i in range(3)]
    f, h = nl_dae_functions(p, *fun, dof=2)
    res = solve_control_constraint(f, h, t[:n], wrench[:n, 2], np.array([q_b[0, 2], v_b[0, 2]]),
                                   u0=np.array([u_true[0, 2]]), rtol=1e-9, atol=1e-11)
    assert res.success and res.index == 2
    fast = invert_surrogate_nl(p, t, q_r, v_r, a_r, wrench)
    # both against the known road after the start: 1e-6 of the 4 mm amplitude
    assert np.abs(res.u[20:, 0] - u_true[20:n, 2]).max() < 4e-9
    assert np.abs(res.u[20:, 0] - fast.u[20:n, 2]).max() < 4e-9


def test_lift_off_keeps_contact_boundary_and_streaming_equals_batch():
    p = params()
    t, q_r, v_r, a_r, u_true, wrench, q_b, v_b = reference_drive(p, duration=0.4, drop=0.03)
    inv = invert_surrogate_nl(p, t, q_r, v_r, a_r, wrench)
    lift = inv.lift_off
    # the true road left the tire around t = 0.25 s; the load there is eq. 46 with F_U = 0,
    # which the constrained inversion reproduces with F_U ~ 0 (numerically slightly < 0)
    true_lift = (u_true[:, 2] - q_b[:, 2]) <= 0
    assert true_lift.sum() > 5
    # (the load has kinks at the contact changes: there the interpolation error is O(h) locally;
    # 3 samples at each end excluded)
    inner = true_lift & np.roll(true_lift, 3) & np.roll(true_lift, -3)
    assert inner.sum() >= 5
    assert np.all(np.abs(inv.road_force[inner, 2]) < 1.0)  # N, of ~3.6 kN (measured 0.46 N)
    np.testing.assert_array_equal(inv.u[lift, 2], inv.q_b[lift, 2])
    assert np.all(inv.force_deficit <= 0) and np.all(inv.force_deficit[~lift] == 0)
    # outside lift-off the road is recovered
    ok = ~true_lift & (np.abs(t - 0.25) > 0.03) & (t > 0.1)
    assert np.abs(inv.u[ok, 2] - u_true[ok, 2]).max() < 1e-6
    # forward: the load is reproduced also through the lift-off, up to the O(h) interpolation
    # error at the two kinks (measured 5.6 N, i.e. 0.15 % of the static 3.6 kN)
    sim = simulate_surrogate_nl(p, t, q_r, v_r, a_r, inv.u, x0=(inv.q_b[0], inv.v_b[0]))
    assert np.abs(sim.wrench[100:, 2] - wrench[100:, 2]).max() < 15.0  # N
    # streaming in uneven windows == batch
    st = NonlinearSurrogateInverter(p, 1.0 / RATE)
    parts, i = [], 0
    for m in (3, 50, 1, 120, 7, 400):
        _, u = st.push(q_r[i:i + m], v_r[i:i + m], a_r[i:i + m], wrench[i:i + m])
        parts.append(u)
        i += m
    parts.append(st.finish()[1])
    np.testing.assert_allclose(np.concatenate(parts), inv.u, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(st.lift_off, inv.lift_off)


def test_phi_inverse_and_drive(drive):
    p, (t, q_r, v_r, a_r, _, wrench, _, _) = drive
    d = np.linspace(-0.01, 0.05, 61)
    np.testing.assert_allclose(p.phi_inverse(p.phi(d)), np.maximum(d, 0), atol=1e-15)
    p2 = params(lift_off=False)
    np.testing.assert_allclose(p2.phi_inverse(p2.phi(d)), d, atol=1e-15)
    arr = [np.stack([x] * 4) for x in (q_r, v_r, a_r, wrench)]
    sur = NonlinearSurrogate.from_config({"surrogate": BASE, "nonlinear": {"progressive": 33.0}})
    out = sur.invert(t, *arr)                  # the Surrogate protocol's invert
    one = invert_surrogate_nl(p, t, q_r, v_r, a_r, wrench)
    np.testing.assert_allclose(out.u[3], one.u)
    np.testing.assert_array_equal(out.unmatched[3], one.lift_off)


@pytest.mark.parametrize("cfg, match", [
    ({"surrogate": BASE, "nonlinear": {"progressive": -1.0}}, "progressive"),
    ({"surrogate": BASE, "nonlinear": {"stiff": 1.0}}, "unknown key 'stiff'"),
    ({"surrogate": BASE, "nonlinear": {"lift_off": "yes"}}, "lift_off"),
    ({"surrogate": BASE, "wheels": {"fl": {"progressive": float("nan")}}}, r"wheels\['fl'\]"),
])
def test_bad_parameters(cfg, match):
    with pytest.raises(ValueError, match=match):
        NonlinearSurrogateParams.from_dict(cfg, "fl")


def test_shipped_config_matches_detailed_tire_dynamic_stiffness():
    """config/surrogate_nl.yaml (its comments): the vertical dynamic stiffness of the surrogate
    (road fixed), K(w) = Z_B (k_U - M w^2) / (Z_B + k_U - M w^2) + M~ w^2 with the tangent k_U,
    is within 4 % of the detailed tire's k_t + i w dz (config/tire.yaml: Fz = cz1 rho +
    cz2 rho^2, dz) from 1 to 13 Hz at 3.3 and 3.95 kN, and the static force within 2.5 %."""
    from roadcalc_ros.io.config import config_dir, load_config_file, load_yaml

    cfg = load_yaml(config_dir() / "surrogate_nl.yaml")
    vert = load_config_file("tire.yaml")["tire"]["vertical"]
    cz1, cz2, dz = float(vert["cz1"]), float(vert["cz2"]), float(vert["dz"])
    for w in ("fl", "fr", "rl", "rr"):
        p = NonlinearSurrogateParams.from_dict(cfg, w)
        kb, db, m, mt = p.k_body[2], p.d_body[2], p.mass[2], p.hub_mass[2]
        for f0 in (3300.0, 3950.0):
            rho = (-cz1 + np.sqrt(cz1 ** 2 + 4 * cz2 * f0)) / (2 * cz2)  # tire deflection
            d = float(p.phi_inverse(f0))
            assert f0 / kb + d == pytest.approx(rho, rel=0.025)  # static: series K_B, phi
            ku = float(p.dphi(d))
            for f in (1.0, 3.0, 8.0, 13.0):
                om = 2 * np.pi * f
                zb = kb + 1j * om * db
                k_s = zb * (ku - m * om ** 2) / (zb + ku - m * om ** 2) + mt * om ** 2
                k_t = cz1 + 2 * cz2 * rho + 1j * om * dz
                assert abs(k_s) / abs(k_t) == pytest.approx(1.0, abs=0.04), (w, f0, f)
                assert k_s.imag / k_t.imag == pytest.approx(1.0, abs=0.08), (w, f0, f)


def test_shipped_config_horizontal_matches_transient_slip():
    """config/surrogate_nl.yaml, x and y: the surrogate chain K_B || D_B - belt - K_U (road
    fixed) against the rolling tire's transient-slip Maxwell element k c s / (k + c s),
    k = C / sigma, c = C / V (Pacejka 2012, ch. 7; C, sigma from config/tire.yaml at
    Fz = 3.95 kN, V = 50 km/h): |K| within 11 % from 1 to 20 Hz."""
    from roadcalc_ros.io.config import config_dir, load_config_file, load_yaml

    p = NonlinearSurrogateParams.from_dict(load_yaml(config_dir() / "surrogate_nl.yaml"), "fl")
    tire = load_config_file("tire.yaml")["tire"]
    fz, fz0, v = 3950.0, float(tire["vertical"]["fz0"]), 50.0 / 3.6
    c_kappa = float(tire["longitudinal"]["pkx1"]) * fz
    lat = tire["lateral"]
    c_alpha = float(lat["pky1"]) * fz0 * np.sin(2 * np.arctan(fz / (float(lat["pky2"]) * fz0)))
    relax = tire["relaxation"]
    for j, (cs, sigma) in ((0, (c_kappa, float(relax["sigma_kappa"]))),
                           (1, (c_alpha, float(relax["sigma_alpha"])))):
        k, c = cs / sigma, cs / v
        for f in (1.0, 2.0, 3.4, 8.0, 13.0, 20.0):
            s = 2j * np.pi * f
            zb = p.k_body[j] + s * p.d_body[j]
            k_s = zb * (p.k_road[j] + p.mass[j] * s ** 2) / (zb + p.k_road[j] + p.mass[j] * s ** 2) \
                - p.hub_mass[j] * s ** 2
            k_t = k * c * s / (k + c * s)
            assert abs(k_s) / abs(k_t) == pytest.approx(1.0, abs=0.11), (j, f)
