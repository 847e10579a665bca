"""Tests of roadcalc_ros.core.models.tire.DetailedTire.

References: Pacejka, Tire and Vehicle Dynamics, 3rd ed. (2012): Magic Formula peak
(C atan(.) = pi/2 at the peak, value D = mu Fz; slope at the origin B C D = K), first-order
transient slip sigma dk'/dt + |V| k' = -Vsx (time constant sigma/V), steady free rolling
(spin equilibrium: -R_l Fx + My = 0, so Fx = My / R_l = rolling resistance);
Schmeitz (2004): enveloping of short obstacles by the tandem-cam model (the response to a
sharp cleat starts before the axle reaches it and is smooth and wider than the cleat).
"""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from roadcalc_ros.core.models import tire as T
from roadcalc_ros.core.models.road import Cleat, FlatRoad, parse_road_spec

CONFIG = Path(__file__).resolve().parents[1] / "config" / "tire.yaml"
FZ = 3700.0          # static load [N] (a 1500 kg car's front wheel)


@pytest.fixture(scope="module")
def tire():
    with open(CONFIG) as fh:
        return T.DetailedTire(T.TireParams.from_dict(yaml.safe_load(fh)))


def _state(tire, fz=FZ, v=20.0, kappa=0.0, z_road=0.0):
    """Spindle pos/vel on a flat road at the static deflection of load fz, slip ratio kappa."""
    rho = float(tire.static_deflection(fz))
    re = float(tire.effective_rolling_radius(rho))
    pos = np.array([0.0, 0.0, z_road + tire.p.r0 - rho, 0.0, 0.0, 0.0])
    vel = np.array([v, 0.0, 0.0, 0.0, v * (1.0 + kappa) / re, 0.0])
    return pos, vel, rho


def test_params_from_yaml_and_errors(tire):
    p = tire.p
    assert p.r0 == 0.316 and p.fz0 == 4000.0 and p.mode == "tandem"
    assert T.TireParams.from_dict({}).to_dict() == p.to_dict()
    assert T.TireParams.from_dict({"cz1": 1e5}).cz1 == 1e5
    with pytest.raises(ValueError, match=r"tire\.vertical\.czz is unknown"):
        T.TireParams.from_dict({"vertical": {"czz": 1.0}})
    with pytest.raises(ValueError, match=r"tire\.relaxation\.sigma_kappa must be > 0"):
        T.TireParams.from_dict({"sigma_kappa": 0.0})
    with pytest.raises(ValueError, match=r"tire\.enveloping\.mode"):
        T.TireParams.from_dict({"mode": "cams"})
    with pytest.raises(ValueError, match="pos must have shape"):
        tire.wrench(0.0, np.zeros(5), np.zeros(5), FlatRoad(), np.zeros(2))
    with pytest.raises(ValueError, match="tire_state must have shape"):
        tire.wrench(0.0, np.zeros((4, 6)), np.zeros((4, 6)), FlatRoad(), np.zeros((3, 2)))


def test_static_load_progressive_and_liftoff(tire):
    for fz in (500.0, FZ, 8000.0):
        pos, vel, rho = _state(tire, fz, v=0.0)
        # root of cz1 rho + cz2 rho^2 = Fz
        assert tire.p.cz1 * rho + tire.p.cz2 * rho ** 2 == pytest.approx(fz, rel=1e-12)
        w = tire.wrench(0.0, pos, vel, FlatRoad(), np.zeros(2))
        np.testing.assert_allclose(w, [0, 0, fz, 0, 0, 0], atol=1e-9 * fz)
    # progressive: secant stiffness grows with the load
    r1, r2 = tire.static_deflection([2000.0, 6000.0])
    assert 6000.0 / r2 > 2000.0 / r1
    # lift-off: centre above r0 -> no force at all
    pos, vel, _ = _state(tire)
    pos[2] = tire.p.r0 + 0.01
    np.testing.assert_array_equal(tire.wrench(0.0, pos, vel, FlatRoad(), np.array([0.05, 0.02])),
                                  np.zeros(6))
    # no tension: in contact but rebounding fast, the damper cannot pull
    pos, vel, rho = _state(tire, 100.0)
    vel[2] = 5.0
    assert tire.wrench(0.0, pos, vel, FlatRoad(), np.zeros(2))[2] == 0.0


def test_steady_free_rolling(tire):
    """Wheel with spin inertia, no drive torque, constant speed: Fx -> rolling resistance."""
    v, inertia = 20.0, 1.0
    pos, vel0, rho = _state(tire, FZ, v)

    def rhs(t, y):
        vel = vel0.copy()
        vel[4] = y[0]
        out = tire.evaluate(t, pos, vel, FlatRoad(), y[1:3])
        return np.concatenate(([out.wrench[4] / inertia], out.state_dot))

    sol = solve_ivp(rhs, (0.0, 3.0), [vel0[4] * 1.01, 0.0, 0.0], method="LSODA",
                    rtol=1e-10, atol=1e-12)
    vel = vel0.copy()
    vel[4] = sol.y[0, -1]
    out = tire.evaluate(0.0, pos, vel, FlatRoad(), sol.y[1:3, -1])
    w = out.wrench
    assert w[2] == pytest.approx(FZ, rel=1e-9)                 # Fz = static load
    d = tire.p.r0 - rho                                        # loaded radius
    my = -tire.p.r0 * FZ * (tire.p.qsy1 + tire.p.qsy3 * v / tire.p.v0)
    assert w[0] == pytest.approx(my / d, rel=1e-6)             # Fx = My / R_l
    assert -0.015 < w[0] / FZ < -0.008                         # rolling resistance coefficient
    assert abs(w[4]) < 1e-6 and abs(w[1]) < 1e-9 and abs(w[5]) < 1e-9
    # the wheel turns slightly slower than V/Re: a small braking slip produces that force
    assert out.kappa < 0.0


def test_mf_peak_closed_form():
    # E = 0: peak at B k = tan(pi / (2 C)) exactly
    assert T.mf_peak(1.65, 0.0) == pytest.approx(math.tan(math.pi / 3.3), rel=1e-14)
    x = T.mf_peak(1.65, 0.3)
    assert 1.65 * math.atan(x - 0.3 * (x - math.atan(x))) == pytest.approx(math.pi / 2, rel=1e-13)


@pytest.mark.parametrize("fz", [FZ, 6000.0])
def test_longitudinal_slip_curve(tire, fz):
    """Steady state (k' = k) slip curve: peak mu, slip at peak, slip stiffness from the MF."""
    p = tire.p
    road = FlatRoad()

    def fx(kappa):
        pos, vel, _ = _state(tire, fz, 20.0, kappa)
        st = np.array([kappa, 0.0])
        out = tire.evaluate(0.0, pos, vel, road, st)
        assert abs(out.state_dot[0]) < 1e-9 * 20.0 / p.sigma_kappa   # steady: k' = practical slip
        return out.wrench[0]

    dfz = (fz - p.fz0) / p.fz0
    mu = p.pdx1 + p.pdx2 * dfz
    kx = fz * (p.pkx1 + p.pkx2 * dfz) * math.exp(p.pkx3 * dfz)
    b = kx / (p.pcx1 * mu * fz)
    k_peak = T.mf_peak(p.pcx1, p.pex1 + p.pex2 * dfz) / b
    for sign in (1.0, -1.0):                                  # driving and braking
        res = minimize_scalar(lambda k: -sign * fx(k), bounds=sorted((0.0, sign * 0.5)),
                              method="bounded", options={"xatol": 1e-8})
        assert res.x == pytest.approx(sign * k_peak, rel=1e-4)
        assert -res.fun / fz == pytest.approx(mu, rel=1e-9)
    assert 0.08 < k_peak < 0.16                               # typical car tire
    h = 1e-6
    assert (fx(h) - fx(-h)) / (2 * h) == pytest.approx(kx, rel=1e-6)   # B C D = Kx
    assert 0.5 * mu < fx(0.5) / fz < 0.95 * mu                # falls off beyond the peak


def test_lateral_force_aligning_and_camber(tire):
    p = tire.p
    pos, vel, _ = _state(tire, FZ, 20.0)

    def out(alpha, gamma=0.0):
        q = pos.copy()
        q[3] = -gamma
        return tire.evaluate(0.0, q, vel, FlatRoad(), np.array([0.0, alpha])).wrench

    ky = p.pky1 * p.fz0 * math.sin(2 * math.atan(FZ / (p.pky2 * p.fz0)))
    h = 1e-7
    assert (out(h)[1] - out(-h)[1]) / (2 * h) == pytest.approx(ky, rel=1e-6)
    dfz = (FZ - p.fz0) / p.fz0
    res = minimize_scalar(lambda a: -out(a)[1], bounds=(0.0, 0.5), method="bounded",
                          options={"xatol": 1e-9})
    assert -res.fun / FZ == pytest.approx(p.pdy1 + p.pdy2 * dfz, rel=1e-9)
    # self-aligning: Mz opposes Fy for small slip angles (trail ~ 3 cm)
    w = out(0.02)
    assert w[1] > 0 and w[5] < 0
    assert -w[5] / w[1] == pytest.approx(p.r0 * (p.qdz1 + p.qdz2 * dfz), rel=0.05)
    # camber thrust towards the lean side (gamma > 0: top leans to +y)
    assert out(0.0, 0.02)[1] == pytest.approx(p.pvy3 * FZ * 0.02, rel=1e-9)
    # combined slip: side force shrinks with longitudinal slip
    st = np.array([0.1, 0.03])
    q, v2, _ = _state(tire, FZ, 20.0, 0.1)
    fy_comb = tire.evaluate(0.0, q, v2, FlatRoad(), st).wrench[1]
    assert 0.0 < fy_comb < out(0.03)[1]


@pytest.mark.parametrize("channel", [0, 1])
def test_relaxation_first_order(tire, channel):
    """Step in slip: k'(t) = k (1 - exp(-t V / sigma)), integrated with RK4 (error ~ (h/tau)^4)."""
    p = tire.p
    v = 15.0
    step = 0.01
    pos, vel, _ = _state(tire, FZ, v, kappa=step if channel == 0 else 0.0)
    if channel == 1:
        vel[1] = -step * v                                      # steady alpha' = -Vsy/|Vx|
    sigma = p.sigma_kappa if channel == 0 else p.sigma_alpha
    tau = sigma / v
    h = tau / 200.0
    st = np.zeros(2)
    road = FlatRoad()
    f = lambda s: tire.state_rhs(0.0, pos, vel, road, s)      # noqa: E731
    ts, ks = [0.0], [0.0]
    for i in range(1000):
        k1 = f(st)
        k2 = f(st + 0.5 * h * k1)
        k3 = f(st + 0.5 * h * k2)
        k4 = f(st + h * k3)
        st = st + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append((i + 1) * h)
        ks.append(st[channel])
    ts, ks = np.array(ts), np.array(ks)
    np.testing.assert_allclose(ks, step * (1.0 - np.exp(-ts / tau)), atol=1e-10 * step)
    # time constant read off the response: 63.2 % at t = sigma / V
    t63 = np.interp(1.0 - math.exp(-1.0), ks / step, ts)
    assert t63 == pytest.approx(tau, rel=1e-4)


def _sweep(tire, road, xs, fz=FZ):
    rho = float(tire.static_deflection(fz))
    pos = np.zeros((len(xs), 6))
    pos[:, 0] = xs
    pos[:, 2] = tire.p.r0 - rho
    return tire.evaluate(0.0, pos, np.zeros_like(pos), road, np.zeros((len(xs), 2))).wrench


def test_cleat_enveloping_vs_single_point(tire):
    """Quasi-static passage at constant axle height over a 10 mm x 20 mm cleat."""
    point = T.DetailedTire(tire.p.replace(mode="point"))
    cleat = Cleat(0.0, 0.01, 0.02)
    xs = np.arange(-0.4, 0.4, 0.0005)
    wt = _sweep(tire, cleat, xs)
    wp = _sweep(point, cleat, xs)
    dft = wt[:, 2] - FZ
    dfp = wp[:, 2] - FZ
    # single point: Fz jumps to the full cleat deflection exactly over the cleat
    np.testing.assert_allclose(dfp[(xs < 0.0) | (xs >= 0.02)], 0.0, atol=1e-9 * FZ)
    full = tire.p.cz1 * 0.01 + tire.p.cz2 * ((tire.static_deflection(FZ) + 0.01) ** 2
                                             - tire.static_deflection(FZ) ** 2)
    assert dfp.max() == pytest.approx(full, rel=1e-9)
    # enveloping: much lower peak, no jumps, starts before and ends after the cleat
    assert dft.max() < 0.65 * dfp.max()
    assert np.abs(np.diff(dft)).max() < 0.05 * np.abs(np.diff(dfp)).max()
    felt = xs[dft > 0.01 * dft.max()]
    assert felt.min() < -0.05 and felt.max() > 0.07
    assert felt.max() - felt.min() > 5 * 0.02                  # wider than the cleat
    # longitudinal force from the tilted effective plane: backwards while climbing,
    # forwards while descending, symmetric (zero mean over the passage)
    assert wt[np.argmin(wt[:, 0]), 0] < -0.1 * dft.max() and xs[np.argmin(wt[:, 0])] < 0.01
    assert xs[np.argmax(wt[:, 0])] > 0.01
    assert abs(wt[:, 0].sum()) < 1e-6 * np.abs(wt[:, 0]).sum() + 1e-6
    assert np.all(wp[:, 0] == 0.0)                             # vertical force only


def test_cache_matches_direct_and_vectorisation(tire):
    road = parse_road_spec("iso8608:C+cleat@20:0.02x0.1+belgian@30:5", seed=2)
    ys = np.array([0.78, -0.78, 0.775, -0.775])
    cache = tire.envelope_cache(road, ys, -2.0, 40.0)
    rng = np.random.default_rng(1)
    pos = np.zeros((4, 6))
    vel = np.zeros((4, 6))
    st = rng.normal(0, 0.02, (4, 2))
    for x in rng.uniform(0.0, 38.0, 30):
        pos[:, 0] = x + rng.uniform(-0.1, 0.1, 4)
        pos[:, 1] = ys
        pos[:, 2] = 0.30 + rng.normal(0, 0.003, 4)
        pos[:, 3:] = rng.normal(0, 0.01, (4, 3))
        vel[:] = rng.normal(0, 0.2, (4, 6))
        vel[:, 0] += 14.0
        vel[:, 4] += 45.0
        a = tire.evaluate(0.0, pos, vel, road, st)
        b = tire.evaluate(0.0, pos, vel, cache, st)
        np.testing.assert_allclose(b.wrench, a.wrench, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(b.state_dot, a.state_dot, rtol=1e-9, atol=1e-9)
    # numpy path (many wheels) = scalar path (few wheels) = single wheel
    many = tire.evaluate(0.0, np.tile(pos, (3, 1)), np.tile(vel, (3, 1)), road, np.tile(st, (3, 1)))
    few = tire.evaluate(0.0, pos, vel, road, st)
    np.testing.assert_allclose(many.wrench[:4], few.wrench, rtol=1e-12, atol=1e-9)
    one = tire.wrench(0.0, pos[2], vel[2], road, st[2])
    np.testing.assert_allclose(one, few.wrench[2], rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="road must be a Road"):
        tire.evaluate(0.0, pos, vel, "iso8608:C", st)
    with pytest.raises(ValueError, match="1 track"):
        tire.evaluate(0.0, pos, vel, tire.envelope_cache(road, [0.0], 0.0, 10.0), st)
    with pytest.raises(ValueError, match="outside the cached range"):
        pos[0, 0] = 100.0
        tire.evaluate(0.0, pos, vel, cache, st)
