"""System AB (core/method/coupled.py, paper eq. 38): vehicle + tire surrogates driven by u.

References: system A is affine in the spindle loads for a given state, so the analytic load
gain G (daR/dV) must equal a difference quotient of VehicleModel.rhs to rounding; the
eq.-46 algebraic loop solved exactly means the recorded loads satisfy eq. 46 with the recorded
spindle acceleration; at rest on a flat virtual road the four vertical loads carry the weight
(Newton); Lagrange interpolation through L nodes is exact for polynomials of degree < L.
"""
import numpy as np
import pytest

from roadcalc_ros.core.method.coupled import (_apply_load, _interpolate, _spindle_acc,
                                              lagrange_weights, load_gain, simulate_coupled,
                                              surrogate_start, variant_initial_state,
                                              _spindle_pos_vel)
from roadcalc_ros.core.models.surrogates.diagonal import SurrogateParams, WHEELS, spindle_load
from roadcalc_ros.core.models.vehicle import VehicleModel
from roadcalc_ros.io.config import load_surrogate, load_vehicle


@pytest.fixture(scope="module")
def setup():
    m = VehicleModel(load_vehicle("ref"), target_speed=12.0)
    s = dict(load_surrogate())
    s.pop("_source", None)
    params = {w: SurrogateParams.from_dict(s, w) for w in WHEELS}
    return m, params


def test_load_gain_matches_rhs(setup):
    m, _ = setup
    rng = np.random.default_rng(1)
    x = m.initial_state(12.0) + 0.02 * rng.standard_normal(69)      # tilted, rotating bodies
    w = 500.0 * rng.standard_normal((4, 6))
    xd0 = m.rhs(0.0, x, np.zeros((4, 6)))
    xd1 = m.rhs(0.0, x, w)
    scale = np.abs(xd1 - xd0).max()
    assert np.abs(_apply_load(m, x, xd0, w) - xd1).max() <= 1e-12 * scale
    da = _spindle_acc(x, xd1) - _spindle_acc(x, xd0)
    assert np.abs(da - np.einsum("jab,jb->ja", load_gain(m, x), w)).max() <= 1e-12 * scale


def test_lagrange_interpolation_exact_for_polynomials():
    n = 30
    k = np.arange(n, dtype=float)
    poly = lambda x: 0.3 - 2.0 * x + 0.05 * x ** 3 - 1e-4 * x ** 7          # noqa: E731
    u = np.broadcast_to(poly(k)[None, :, None], (4, n, 6)).copy()
    for th in (0.25, 0.5, 0.75):
        got = _interpolate(u, 8, th)
        np.testing.assert_allclose(got[:, 0, 0], poly(k[:-1] + th), rtol=1e-10, atol=1e-9)
    assert np.allclose(lagrange_weights(4, 0.5)[1], [-1 / 16, 9 / 16, 9 / 16, -1 / 16])


@pytest.fixture(scope="module")
def at_rest(setup):
    """0.5 s standing (speed 0) on a flat virtual road that carries the static loads."""
    m0 = VehicleModel(load_vehicle("ref"), target_speed=0.0)
    _, params = setup
    x_tmp = m0.initial_state(0.0)
    pos, vel = _spindle_pos_vel(x_tmp)
    fz = m0.static_wheel_loads()[:, 2]
    u0 = pos.copy()
    u0[:, 2] = pos[:, 2] + fz * np.array([1 / params[w].k_body[2] + 1 / params[w].k_road[2]
                                          for w in WHEELS])
    x0 = variant_initial_state(m0, params, pos, vel, u0, 0.0)
    qr0, vr0 = _spindle_pos_vel(x0)
    qb0, vb0 = surrogate_start(params, qr0, vr0, np.zeros((4, 6)), u0=u0)
    t = np.arange(501) * 1e-3
    u = np.broadcast_to(u0[:, None, :], (4, t.size, 6)).copy()
    return m0, params, simulate_coupled(m0, params, t, u, x0, qb0, vb0)


def test_static_loads_carry_the_weight(at_rest):
    m0, _, r = at_rest
    total = m0.params.total_mass * m0.params.gravity               # N
    assert r.wrench[:, -1, 2].sum() == pytest.approx(total, rel=1e-6)
    np.testing.assert_allclose(r.wrench[:, -1, 2], m0.static_wheel_loads()[:, 2], rtol=1e-3)
    assert np.abs(r.vel[:, -1, :3]).max() < 1e-6                    # m/s: at rest


def test_eq46_holds_with_the_loop_solved(at_rest):
    """The recorded loads are eq. 46 of the recorded state and spindle acceleration."""
    _, params, r = at_rest
    for j, w in enumerate(WHEELS):
        v = spindle_load(params[w], r.pos[j], r.vel[j], r.acc[j], r.q_b[j], r.v_b[j])
        assert np.abs(v - r.wrench[j]).max() <= 1e-9 * np.abs(r.wrench[j]).max()


def test_validation(setup, at_rest):
    m, params = setup
    x0 = m.initial_state(12.0)
    t = np.arange(10) * 1e-3
    u = np.zeros((4, 10, 6))
    z = np.zeros((4, 6))
    with pytest.raises(ValueError, match=r"'u' must have shape \(4, 10, 6\)"):
        simulate_coupled(m, params, t, u[:, :9], x0, z, z)
    bad = u.copy()
    bad[3, 2, 1] = np.inf
    with pytest.raises(ValueError, match="wheel rr, sample 2, channel 1"):
        simulate_coupled(m, params, t, bad, x0, z, z)
    with pytest.raises(ValueError, match="a Surrogate or a mapping of each of fl, fr"):
        simulate_coupled(m, {"fl": params["fl"]}, t, u, x0, z, z)
    with pytest.raises(ValueError, match="stencil"):
        simulate_coupled(m, params, t, u, x0, z, z, stencil=3)
    with pytest.raises(ValueError, match="q_b0"):
        simulate_coupled(m, params, t, u, x0, z[:3], z)
    with pytest.raises(ValueError, match="'x0'"):
        simulate_coupled(m, params, t, u, x0[:10], z, z)
    with pytest.raises(ValueError, match="uniform"):
        simulate_coupled(m, params, np.array([0, 1, 3, 4, 5, 6, 7, 8, 9, 10]) * 1e-3, u, x0, z, z)


def test_scalar_twin_equals_numpy_path(setup):
    """The scalar stage function is the numpy one (load_gain, _apply_load) on floats."""
    m, params = setup
    x0 = m.initial_state(12.0)
    pos, vel = _spindle_pos_vel(x0)
    t = np.arange(301) * 1e-3
    rng = np.random.default_rng(3)
    ph = rng.uniform(0, 2 * np.pi, (4, 1, 6))
    amp = np.array([2e-3, 2e-3, 5e-3, 2e-3, 2e-3, 2e-3])
    u = pos[:, None, :] + amp * np.sin(2 * np.pi * 8.0 * t[None, :, None] + ph)
    u[:, :, 0] += 12.0 * t
    u[:, :, 4] += 12.0 / m.R_w[:, None] * t
    x = variant_initial_state(m, params, pos, vel, u[:, 0], 0.0)
    qr0, vr0 = _spindle_pos_vel(x)
    qb0, vb0 = surrogate_start(params, qr0, vr0, np.zeros((4, 6)), u0=u[:, 0])
    a = simulate_coupled(m, params, t, u, x, qb0, vb0, _impl="numpy")
    b = simulate_coupled(m, params, t, u, x, qb0, vb0)
    for k in ("wrench", "pos", "vel", "acc", "q_b", "v_b"):
        ra, rb = getattr(a, k), getattr(b, k)
        assert np.abs(ra - rb).max() <= 1e-9 * np.abs(ra).max(), k
