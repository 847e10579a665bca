"""Tire surrogate (Burger 2013, eqs. 45-47): parameters, forward simulation, inversion.

References used:
- exact steady states of the linear eqs. 45-47 (closed form, see steady_state);
- an independent high-accuracy integration of eq. 45 (scipy DOP853, rtol 1e-12) of a
  synthetic drive with a known true road u(t) (smooth + a tanh step, "bump");
- method orders: Radau IIA s=3 (Hairer & Wanner, Solving ODEs II, SS VII.4: y order 5,
  index-2 z order 3, here with 16 substeps per sample) and the 8-point Lagrange input
  interpolation (O(h^8), O(h^7) for the derivative of v_REF that u depends on).
"""
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from roadcalc_ros.core.models.surrogates.diagonal import (
    SurrogateInverter,
    body_acceleration,
    DiagonalSurrogate,
    SurrogateParams,
    invert_surrogate,
    simulate_surrogate,
    spindle_load,
    steady_state,
)

REPO = Path(__file__).resolve().parents[1]
PARAMS = dict(
    mass=[8.0, 8.0, 8.0, 0.35, 0.7, 0.35],
    k_body=[5e5, 3e5, 5e5, 3e4, 6e4, 2e4],
    d_body=[400.0, 300.0, 400.0, 20.0, 40.0, 15.0],
    k_road=[3e5, 2e5, 5e5, 2e4, 4e4, 1.5e4],
    hub_mass=[8.0, 8.0, 8.0, 0.35, 0.7, 0.35],
)
P = SurrogateParams.from_dict({"surrogate": PARAMS})
AMP = np.array([0.01, 0.005, 0.02, 0.01, 0.01, 0.01])  # true road amplitude [m, rad]
F_U = np.array([1.3, 0.7, 2.1, 1.7, 0.9, 1.1])  # [Hz]
W_R = 2 * np.pi * np.array([3.0, 2.0, 5.0, 4.0, 1.0, 2.5])  # spindle motion [rad/s]
A_R = np.array([0.02, 0.01, 0.03, 0.01, 0.01, 0.01])
SPIN = np.array([0, 0, 0, 0, 30.0, 0])  # ry includes the spin angle [rad/s]
OFFSET = np.array([0, 0, 0.3, 0, 0, 0])  # wheel centre height [m]


def u_true(t):
    t = np.atleast_1d(t)[:, None]
    # z: wheel centre + 3.5 kN * (1/K_B + 1/K_U) (zero-rest-length springs of eq. 45)
    return OFFSET + 0.014 * np.array([0, 0, 1, 0, 0, 0]) + SPIN * t + AMP * (
        np.sin(2 * np.pi * F_U * t) + 0.5 * (1 + np.tanh((t - 0.6) / 0.01)))


def spindle(t):
    t = np.atleast_1d(t)[:, None]
    q = OFFSET + SPIN * t + A_R * np.sin(W_R * t)
    v = SPIN + A_R * W_R * np.cos(W_R * t)
    a = -A_R * W_R ** 2 * np.sin(W_R * t)
    return q, v, a


def reference_drive(fs=1000.0, T=1.0, dv0=0.5):
    """'Measured' wrench from DOP853 on eq. 45 with the true road; initial velocity off
    the steady state by dv0 so that the inversion has a start transient."""
    n = int(round(T * fs)) + 1
    t = np.linspace(0.0, T, n)
    q, v, a = spindle(t)

    def rhs(tt, x):
        qs, vs, _ = spindle(tt)
        acc = (P.k_body * (qs[0] - x[:6]) + P.d_body * (vs[0] - x[6:])
               - P.k_road * (x[:6] - u_true(tt)[0])) / P.mass  # eq. 45
        return np.concatenate([x[6:], acc])

    qb0 = (P.k_body * q[0] + P.k_road * u_true(0.0)[0] - P.mass * a[0]) / (P.k_body + P.k_road)
    sol = solve_ivp(rhs, (0.0, T), np.concatenate([qb0, v[0] + dv0]), method="DOP853",
                    t_eval=t, rtol=1e-12, atol=1e-13)
    assert sol.success
    qb, vb = sol.y[:6].T, sol.y[6:].T
    return t, q, v, a, spindle_load(P, q, v, a, qb, vb), qb, vb


@pytest.fixture(scope="module")
def drive():
    return reference_drive()


def rel_rms(x, ref):
    return np.sqrt(np.mean((x - ref) ** 2, axis=0)) / np.sqrt(np.mean(ref ** 2, axis=0))


# ---------------------------------------------------------------- parameters
def test_params_from_dict_with_overrides_and_shipped_config():
    d = {"surrogate": PARAMS, "wheels": {"rl": {"k_body": [1, 2, 3, 4, 5, 6]}}}
    assert np.array_equal(SurrogateParams.from_dict(d, "fl").k_body, PARAMS["k_body"])
    assert np.array_equal(SurrogateParams.from_dict(d, "rl").k_body, [1, 2, 3, 4, 5, 6])
    assert SurrogateParams.from_dict(PARAMS).to_dict() == {k: [float(x) for x in v] for k, v in PARAMS.items()}
    cfg = yaml.safe_load((REPO / "config" / "surrogate.yaml").read_text())
    for w in ("fl", "fr", "rl", "rr"):
        p = SurrogateParams.from_dict(cfg, w)
        # series stiffness of the vertical DoF: the static tire stiffness ~ 2.5e5 N/m
        kz = p.k_body[2] * p.k_road[2] / (p.k_body[2] + p.k_road[2])
        assert 1.5e5 < kz < 4e5


@pytest.mark.parametrize("key, value, match", [
    ("mass", [8, 8, 0, 1, 1, 1], r"mass\[2\] \(z\) must be > 0"),
    ("k_body", [1, 1, 1, 1, -1, 1], r"k_body\[4\] \(ry\) must be > 0"),
    ("k_road", [1, 1, 1, 1, 1, 0], r"k_road\[5\]"),
    ("d_body", [1, 1, 0, 1, 1, 1], r"d_body\[2\].*index 3 instead of 2"),
    ("hub_mass", [1, 1, np.nan, 1, 1, 1], r"surrogate.hub_mass\[2\] \(z\) is not finite"),
    ("mass", [1, 1, 1], r"surrogate.mass: expected 6 values"),
    ("mass", "abc", r"surrogate.mass"),
])
def test_params_reject_bad_values(key, value, match):
    d = dict(PARAMS, **{key: value})
    with pytest.raises(ValueError, match=match):
        SurrogateParams.from_dict({"surrogate": d})


def test_params_reject_bad_structure():
    with pytest.raises(ValueError, match="unknown key 'k_tire'"):
        SurrogateParams.from_dict({"surrogate": dict(PARAMS, k_tire=[1] * 6)})
    with pytest.raises(ValueError, match="missing key 'hub_mass'"):
        SurrogateParams.from_dict({k: v for k, v in PARAMS.items() if k != "hub_mass"})
    with pytest.raises(ValueError, match="unknown wheel 'fx'"):
        SurrogateParams.from_dict({"surrogate": PARAMS, "wheels": {"fx": {}}})
    with pytest.raises(ValueError, match="wheel: expected one of"):
        SurrogateParams.from_dict({"surrogate": PARAMS}, "front")
    with pytest.raises(ValueError, match=r"wheels\['fr'\].d_body\[1\].*index 3"):
        SurrogateParams.from_dict({"surrogate": PARAMS, "wheels": {"fr": {"d_body": [1, 0, 1, 1, 1, 1]}}}, "fr")


def test_radau_tableau_is_the_collocation_matrix():
    """Radau IIA s=3 (Hairer & Wanner II, Table IV.5.6): c_i zeros of the Radau
    polynomial, a_ij = int_0^{c_i} l_j(x) dx with the Lagrange basis l_j on c."""
    from numpy.polynomial import polynomial as npp

    from roadcalc_ros.core.models.surrogates.diagonal import RADAU_A, RADAU_C

    # Radau IIA nodes: zeros of d^(s-1)/dx^(s-1) [x^(s-1) (x - 1)^s], s = 3
    roots = np.sort(npp.polyroots(npp.polyder(npp.polymul([0, 0, 1], [-1, 3, -3, 1]), 2)).real)
    assert np.allclose(roots, RADAU_C, atol=1e-14)
    for j in range(3):
        others = [RADAU_C[m] for m in range(3) if m != j]
        lj = npp.polyfromroots(others) / np.prod([RADAU_C[j] - c for c in others])
        assert np.allclose(npp.polyval(RADAU_C, npp.polyint(lj)), RADAU_A[:, j], atol=1e-15)


# ---------------------------------------------------------------- steady state
def test_constant_load_inverts_to_constant_road():
    """Spindle at rest, constant load: eqs. 45-47 have the exact solution
    qB = qR + w / K_B, u = qB + w / K_U (zero-rest-length springs; steady_state); the Radau IIA steps keep it."""
    n = 50
    t = np.arange(n) * 1e-3
    q = np.tile([0.01, 0.0, 0.3, 0.0, 0.2, 0.0], (n, 1))
    w = np.tile([100.0, -50.0, 3500.0, 10.0, -40.0, 5.0], (n, 1))
    zero = np.zeros((n, 6))
    res = invert_surrogate(P, t, q, zero, zero, w)
    u_exact = q[0] + w[0] / P.k_body + w[0] / P.k_road
    assert np.allclose(res.u, u_exact, rtol=0, atol=1e-11)
    assert np.allclose(res.residual, 0, atol=1e-8)
    sim = simulate_surrogate(P, t, q, zero, zero, res.u)
    # forward from a road known to 1e-11 (asserted above): the load can only be exact to
    # K_U * 1e-11 per DoF (the series spring K_B K_U / (K_B + K_U) < K_U), plus rounding of K_B qB
    assert np.all(np.abs(sim.wrench - w) <= 1e-11 * P.k_road + 1e-10 * np.abs(w))
    q0, v0, u0 = steady_state(P, q[0], zero[0], zero[0], w[0])
    assert np.allclose(u0, u_exact, atol=1e-15) and np.array_equal(v0, zero[0])


# ---------------------------------------------------------------- synthetic drive
def test_forward_simulation_matches_reference(drive):
    """simulate_surrogate with the true road vs DOP853 (rtol 1e-12): the fixed-step
    Radau IIA with the O(h^8) input interpolation, measured 3.5e-10 at 1 kHz."""
    t, q, v, a, w, qb, vb = drive
    sim = simulate_surrogate(P, t, q, v, a, u_true(t), x0=(qb[0], vb[0]))
    assert rel_rms(sim.wrench, w).max() < 1e-8
    assert np.abs(sim.q_b - qb).max() < 1e-10


def test_inversion_recovers_true_road_and_reproduces_wrench(drive):
    t, q, v, a, w, qb, vb = drive
    res = invert_surrogate(P, t, q, v, a, w)
    # eq. 47 holds at every sample (stiffly accurate Radau IIA: y_{n+1} = Y_3)
    assert np.abs(res.residual).max() < 1e-9 * np.abs(w).max()
    # after the start transient (decays like exp(-K_B/D_B t), K_B/D_B >= 1000/s)
    late = t > 0.05
    err = np.abs(res.u - u_true(t))[late].max(axis=0) / AMP
    assert err.max() < 3e-5, err  # measured 4.4e-6 (ry) at 1 kHz
    assert np.abs(res.q_b - qb)[late].max() < 1e-9
    # and the start transient is visible: the inversion started in steady state
    assert np.abs(res.q_b[0] - qb[0]).min() > 1e-4
    # after the transient, forward simulation with the computed road from the
    # inversion's state reproduces the measured wrench (the transient itself,
    # time constant D_B/K_B ~ 1 ms ~ h, is not resolved by the sampled u)
    k = int(np.argmax(late))
    sim = simulate_surrogate(P, t[k:], q[k:], v[k:], a[k:], res.u[k:], x0=(res.q_b[k], res.v_b[k]))
    assert rel_rms(sim.wrench, w[k:]).max() < 1e-6


def test_roundtrip_reproduces_wrench_from_steady_start():
    """Drive that starts in steady state (as a virtual measurement does): invert, then
    simulate_surrogate with the computed u reproduces v_REF (Theorem 2 at wheel level)."""
    t, q, v, a, w, _, _ = reference_drive(dv0=0.0)
    res = invert_surrogate(P, t, q, v, a, w)
    sim = simulate_surrogate(P, t, q, v, a, res.u, x0=(res.q_b[0], res.v_b[0]))
    assert rel_rms(sim.wrench, w).max() < 1e-6  # measured 1.0e-7
    assert np.abs(res.u - u_true(t)).max(axis=0).max() < 3e-5 * AMP.max()


def test_road_error_converges_with_radau_order():
    """Halving the Radau step (1 -> 2 substeps per sample) shrinks the road error by
    ~2^3: Radau IIA's order 3 for an index-2 algebraic variable (Hairer, Lubich, Roche,
    LNM 1409, 1989). The 8-point input interpolation error is far below at 1 kHz."""
    t, q, v, a, w, _, _ = reference_drive(fs=1000.0, T=1.0, dv0=0.0)
    errs = [np.abs(invert_surrogate(P, t, q, v, a, w, substeps=s).u - u_true(t))[t > 0.05].max()
            for s in (1, 2)]
    assert 2 ** 3 * 0.75 < errs[0] / errs[1] < 2 ** 3 * 1.5, errs


# ---------------------------------------------------------------- streaming
@pytest.mark.parametrize("window", [1, 7, 1000, "random"])
def test_streaming_windows_equal_batch(drive, window):
    t, q, v, a, w, _, _ = drive
    n = t.size if window != 1 else 400
    batch = invert_surrogate(P, t[:n], q[:n], v[:n], a[:n], w[:n])
    inv = SurrogateInverter(P, t[1] - t[0])
    rng = np.random.default_rng(3)
    got, expect_first, i = [], 0, 0
    while i < n:
        m = int(rng.integers(0, 60)) if window == "random" else window
        j = min(i + m, n)
        first, u = inv.push(q[i:j], v[i:j], a[i:j], w[i:j])
        if len(u):
            assert first == expect_first
            expect_first += len(u)
            got.append(u)
        assert expect_first <= max(j - inv.min_samples // 2 + 1, 1) or j < inv.min_samples
        i = j
    first, u = inv.finish()
    assert first == expect_first and first + len(u) == n
    got.append(u)
    u_stream = np.concatenate(got)
    scale = np.abs(batch.u).max(axis=0)
    assert np.abs(u_stream - batch.u).max(axis=0).max() <= 1e-9 * scale.max()
    assert np.all(np.abs(u_stream - batch.u) <= 1e-9 * scale)
    qb, _ = inv.state()
    assert np.allclose(qb, batch.q_b, rtol=0, atol=1e-12)


def test_loop_fallback_equals_modal_recursion(drive):
    """The per-sample recursion without the modal decomposition (used when Phi is
    nearly defective) gives the same road to rounding."""
    from roadcalc_ros.core.models.surrogates import diagonal as sg

    t, q, v, a, w, _, _ = drive
    modal = invert_surrogate(P, t[:300], q[:300], v[:300], a[:300], w[:300])
    smap = sg._SampleMap([1.0, 1.0, 0.0], sg._dae_matrices(P), t[1] - t[0], 16, 8, (1, 2))
    smap.modal = False
    inv = SurrogateInverter(P, t[1] - t[0])
    inv._map = smap
    _, u1 = inv.push(q[:300], v[:300], a[:300], w[:300])
    _, u2 = inv.finish()
    assert np.allclose(np.concatenate([u1, u2]), modal.u, rtol=0, atol=1e-12 * np.abs(modal.u).max())


def test_invert_drive_four_wheels_and_eq45_helper(drive):
    t, q, v, a, w, qb, vb = drive
    cfg = {"surrogate": PARAMS, "wheels": {"rr": {"k_road": [4e5] * 6}}}
    stack = [np.stack([x] * 4) for x in (q, v, a, w)]
    sur = DiagonalSurrogate.from_config(cfg)          # the Surrogate protocol's invert
    res = sur.invert(t, *stack)
    one = invert_surrogate(P, t, q, v, a, w)
    assert np.array_equal(res.u[0], one.u) and np.array_equal(res.q_b[0], one.q_b)
    assert np.array_equal(res.residual[0], one.residual) and not res.unmatched.any()
    assert not np.allclose(res.u[3], res.u[0])
    with pytest.raises(ValueError, match=r"wheel rl: wrench\[3, 1\]"):
        bad = stack[3].copy()
        bad[2, 3, 1] = np.nan
        sur.invert(t, *stack[:3], bad)
    with pytest.raises(ValueError, match=r"'q_r' must have shape \(4, \d+, 6\)"):
        sur.invert(t, q, v, a, w)
    # eq. 45 helper against the reference trajectory: 5-point difference of vB, O(h^4)
    acc = body_acceleration(P, q, v, qb, vb, u_true(t))
    h = t[1] - t[0]
    fd = (vb[:-4] - 8 * vb[1:-3] + 8 * vb[3:-1] - vb[4:]) / (12 * h)
    late = t[2:-2] > 0.3  # start transient (lightly damped belt modes) decayed
    assert np.abs(acc[2:-2] - fd)[late].max() < 2e-3 * np.abs(acc[2:-2][late]).max()


# ---------------------------------------------------------------- bad input
def test_inversion_rejects_bad_input(drive):
    t, q, v, a, w, _, _ = drive
    bad = w.copy()
    bad[5, 2] = np.nan
    with pytest.raises(ValueError, match=r"wrench\[5, 2\] \(sample 5, DoF z\) is not finite"):
        invert_surrogate(P, t, q, v, a, bad)
    with pytest.raises(ValueError, match=r"q_r: expected shape \(1001, 6\)"):
        invert_surrogate(P, t, q[:, :5], v, a, w)
    t2 = t.copy()
    t2[10] += 2e-7
    invert_surrogate(P, t2, q, v, a, w)  # 2e-4 h jitter (epoch-stamp rounding) is accepted...
    t2[10] += 1e-4
    with pytest.raises(ValueError, match="t: samples must be uniform"):
        invert_surrogate(P, t2, q, v, a, w)
    with pytest.raises(ValueError, match="t: need at least 8 samples"):
        invert_surrogate(P, t[:5], q[:5], v[:5], a[:5], w[:5])
    with pytest.raises(ValueError, match="params: expected SurrogateParams"):
        invert_surrogate(PARAMS, t, q, v, a, w)
    with pytest.raises(ValueError, match="sample_period"):
        SurrogateInverter(P, 0.0)
    inv = SurrogateInverter(P, 1e-3)
    inv.push(q[:3], v[:3], a[:3], w[:3])
    with pytest.raises(ValueError, match=r"v_r\[1, 0\] \(sample 1, DoF x\).*window starting at sample 3"):
        vv = v[3:6].copy()
        vv[1, 0] = np.inf
        inv.push(q[3:6], vv, a[3:6], w[3:6])
    with pytest.raises(ValueError, match="finish: need at least 8 samples"):
        inv.finish()
    with pytest.raises(ValueError, match=r"x0\[0\] \(q_b0\): expected 6 values"):
        simulate_surrogate(P, t, q, v, a, w, x0=(np.zeros(5), np.zeros(6)))
