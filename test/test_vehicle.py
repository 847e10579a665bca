"""Physics tests of system A (roadcalc_ros.core.models.vehicle), paper §3.2 "VehicleRef".

References used for the expected numbers:
* static equilibrium: Newton's laws (sum of wheel loads = total weight);
* quarter-car natural frequencies: exact eigenvalues of the 2-DoF quarter car,
  m_s m_u w^4 - (m_s (k_s + k_t) + m_u k_s) w^2 + k_s k_t = 0 (Gillespie, Fundamentals of
  Vehicle Dynamics, SAE 1992, §5 "Quarter-car model"; Rill, Road Vehicle Dynamics, §9.2);
* energy: conservation for the undamped model, RK4 error O(h^4) (Hairer, Norsett, Wanner,
  Solving ODEs I, §II.1);
* invariance under a yaw rotation of the road frame and under left/right mirroring.
"""
import copy
import pathlib

import numpy as np
import pytest
import yaml

from roadcalc_ros.core.models.vehicle import VehicleModel, integrate_fixed, euler_rates
from roadcalc_ros.core.models.vehicle_params import VehicleParams

ROOT = pathlib.Path(__file__).resolve().parents[1]
G = 9.81
K_TIRE = 2.2e5      # N/m, radial tire stiffness used for the test tire (Mitschke & Wallentowitz)


def load_vehicle(name):
    """Read config/vehicles/<name>.yaml and resolve a `base:` overlay (deep merge)."""
    d = yaml.safe_load((ROOT / "config" / "vehicles" / f"{name}.yaml").read_text())
    if "base" in d:
        base = load_vehicle(d["base"])

        def merge(a, b):
            for k, v in b.items():
                if isinstance(v, dict) and isinstance(a.get(k), dict):
                    merge(a[k], v)
                else:
                    a[k] = v
            return a
        d = merge(base, {k: v for k, v in d.items() if k != "base"})
    return d


def undamped(d):
    d = copy.deepcopy(d)
    for ax in ("front", "rear"):
        a = d["axles"][ax]
        a["damper_compression"] = 0.0
        a["damper_rebound"] = 0.0
        a["bushing_damping"] = [0.0] * 5
    d["aero"]["drag_area"] = 0.0
    d["driver"]["kp"] = 0.0
    d["driver"]["ki"] = 0.0
    return d


def simple_tire(model, road=None, k_t=K_TIRE, c_t=0.0, c_slip=0.0, c_lat=0.0):
    """Point-contact test tire: vertical spring (no tension) + linear slip dampers.

    Returns wrench_fn(t, x) -> (4, 6) spindle loads in road axes at the wheel centres.
    Contact R below the wheel centre: My = -R Fx, Mx = R Fy (r x F with r = (0, 0, -R)).
    """
    R = model.R_w
    z_static = model.static_wheel_loads()[:, 2]

    def fn(t, x):
        pos, vel, _ = model.spindle_state(x)
        zr = np.zeros(4) if road is None else road(pos[:, 0], pos[:, 1])
        pen = zr + R - pos[:, 2] + z_static / k_t           # tire deflection [m]
        fz = np.maximum(k_t * pen - c_t * vel[:, 2], 0.0)
        w = np.zeros((4, 6))
        w[:, 2] = fz
        spin = vel[:, 4]                                     # spin rate (pitch rate + relative)
        w[:, 0] = -c_slip * (vel[:, 0] - spin * R)
        w[:, 1] = -c_lat * vel[:, 1]
        w[:, 4] = -R * w[:, 0]
        w[:, 3] = R * w[:, 1]
        return w
    return fn


@pytest.fixture(scope="module")
def ref():
    return load_vehicle("ref")


def test_params_load_and_variants(ref):
    p = VehicleParams.from_dict(ref)
    assert p.total_mass == pytest.approx(1500.0)
    assert VehicleParams.from_dict(p.to_dict()).to_dict() == p.to_dict()
    v1 = VehicleParams.from_dict(load_vehicle("var1"))
    v2 = VehicleParams.from_dict(load_vehicle("var2"))
    v3 = VehicleParams.from_dict(load_vehicle("var3"))
    assert v1.chassis_mass == p.chassis_mass + 100.0                         # paper §3.3
    for ax in ("front", "rear"):
        assert getattr(v2, ax).spring_rate == pytest.approx(1.5 * getattr(p, ax).spring_rate)
        assert getattr(v3, ax).spring_rate == pytest.approx(0.7 * getattr(p, ax).spring_rate)


@pytest.mark.parametrize("path, value, match", [
    (("chassis", "mass"), -1.0, r"chassis\.mass"),
    (("axles", "rear", "spring_rate"), "stiff", r"axles\.rear\.spring_rate"),
    (("axles", "front", "bushing_stiffness"), [1.0, 2.0], r"axles\.front\.bushing_stiffness"),
    (("axles", "front", "bushing_damping"), [1, 1, 1, -1, 1], r"bushing_damping\[3\]"),
    (("driver", "kpp"), 1.0, r"unknown key 'driver\.kpp'"),
    (("chassis", "cg_to_front_axle"), 3.0, r"cg_to_front_axle"),
])
def test_params_validation(ref, path, value, match):
    d = copy.deepcopy(ref)
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ValueError, match=match):
        VehicleParams.from_dict(d)


def test_params_missing_key(ref):
    d = copy.deepcopy(ref)
    del d["axles"]["front"]["spring_preload"]
    with pytest.raises(ValueError, match=r"missing key 'axles\.front\.spring_preload'"):
        VehicleModel(d, target_speed=10.0)
    with pytest.raises(ValueError, match="target_speed"):
        VehicleModel(ref, target_speed=-1.0)


def test_static_equilibrium(ref):
    m = VehicleModel(ref, target_speed=0.0)
    wl = m.static_wheel_loads()
    weight = m.params.total_mass * G
    assert wl[:, 2].sum() == pytest.approx(weight, rel=1e-12)
    assert np.all(wl[:, [0, 1, 3, 4, 5]] == 0.0)
    x0 = m.initial_state(0.0)
    xd = m.rhs(0.0, x0, wl)
    # all linear and angular accelerations vanish (relative 1e-9 of g)
    assert np.abs(xd[30:45]).max() < 1e-9 * G
    assert np.abs(xd[45:60]).max() < 1e-9
    # var1 (+100 kg, same preload) settles lower by about 100 g / (2 (k_f + k_r)) [m]
    m1 = VehicleModel(load_vehicle("var1"), target_speed=0.0)
    x1 = m1.initial_state(0.0)
    assert np.abs(m1.rhs(0.0, x1, m1.static_wheel_loads())[30:60]).max() < 1e-8
    sag = x0[2] - x1[2]
    assert 0.010 < sag < 0.030


def test_scalar_rhs_matches_vectorised(ref):
    """The fast scalar rhs and the numpy twin implement the same equations (roundoff level)."""
    m = VehicleModel(ref, target_speed=14.0)
    rng = np.random.default_rng(7)
    for k in range(6):
        x = m.initial_state(10.0) + rng.normal(size=m.n_state) * 0.03
        x[3:15] += rng.normal(size=12) * 0.06          # engages bump / rebound stops sometimes
        x[64:68] += rng.normal(size=4)
        wl = rng.normal(size=(4, 6)) * 1000.0
        cw = rng.normal(size=6) * 100.0 if k % 2 else None
        wt = rng.normal(size=4) * 100.0 if k % 3 else None
        a = m.rhs(0.0, x, wl, cw, wt)
        b = m._rhs_vectorised(0.0, x, wl, cw, wt)
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11 * np.abs(b).max())
    with pytest.raises(ValueError, match="wrench"):
        m.rhs(0.0, x, np.zeros((4, 5)))


def test_spindle_state_derivatives(ref):
    """vel and acc are the time derivatives of pos (central differences, O(h^2))."""
    m = VehicleModel(ref, target_speed=12.0)
    x0 = m.initial_state(10.0)
    x0[45:60] += 0.2                                    # all bodies rotate
    x0[2] += 0.02
    fn = simple_tire(m, c_t=200.0, c_slip=3000.0, c_lat=3000.0)
    h = 1e-4
    t, X = integrate_fixed(m, 0.0, x0, h, 400, fn)
    k = np.array([100, 250, 399])
    Xd = np.array([m.rhs(t[i], X[i], fn(t[i], X[i])) for i in k])
    pos, vel, acc = m.spindle_state(X)
    _, vk, ak = m.spindle_state(X[k], Xd)
    fd_v = (pos[:, k + 1] - pos[:, k - 1]) / (2 * h)
    fd_a = (vel[:, k + 1] - vel[:, k - 1]) / (2 * h)
    np.testing.assert_allclose(vk, vel[:, k], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fd_v, vk, atol=1e-5 * (1 + np.abs(vk).max()))
    np.testing.assert_allclose(fd_a, ak, atol=2e-3 * (1 + np.abs(ak).max()))
    # chassis pose and Cardan rates
    assert m.chassis_pose(X[0]).shape == (6,)
    np.testing.assert_allclose(euler_rates(X[0, 15:18], X[0, 45:48]),
                               m.rhs(0, X[0], fn(0, X[0]))[15:18], atol=1e-12)


def quarter_car_omegas(ms, mu, ks, kt):
    """Exact 2-DoF quarter-car eigen-frequencies [rad/s] (body, wheel hop)."""
    a = ms * mu
    b = -(ms * (ks + kt) + mu * ks)
    c = ks * kt
    r = np.sqrt(b * b - 4 * a * c)
    return np.sqrt((-b - r) / (2 * a)), np.sqrt((-b + r) / (2 * a))


def linearised_omegas(m, fn, x0):
    n = m.n_state
    J = np.empty((n, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1e-6
        J[:, i] = (m.rhs(0, x0 + e, fn(0, x0 + e)) - m.rhs(0, x0 - e, fn(0, x0 - e))) / 2e-6
    lam = np.linalg.eigvals(J)
    return np.sort(np.abs(lam.imag[lam.imag > 1e-3]))


def test_quarter_car_frequencies(ref):
    """Body heave and wheel hop of the linearised full model = exact quarter-car values.

    Test vehicle: equal axles, CG in the middle, pitch inertia m_s (L/2)^2 (dynamic index 1, so
    front and rear corners decouple) and wheel centres 1 mm below the CG (no pitch / fore-aft
    coupling); undamped; vertical tire springs K_TIRE at the wheel centres.
    """
    d = undamped(ref)
    d["axles"]["rear"] = copy.deepcopy(d["axles"]["front"])
    ms = d["chassis"]["mass"]
    L = d["chassis"]["wheelbase"]
    d["chassis"]["cg_to_front_axle"] = L / 2
    d["chassis"]["inertia"][1] = ms * (L / 2) ** 2
    d["chassis"]["cg_height"] = d["axles"]["front"]["wheel_radius"] + 1e-3
    d["axles"]["front"]["spring_preload"] = d["axles"]["rear"]["spring_preload"] = ms * G / 4
    m = VehicleModel(d, target_speed=0.0)
    x0 = m.initial_state(0.0)
    om = linearised_omegas(m, simple_tire(m), x0)
    a = d["axles"]["front"]
    wb, wh = quarter_car_omegas(ms / 4, a["unsprung_mass"], a["spring_rate"], K_TIRE)
    for w in (wb, wh):
        assert np.min(np.abs(om - w)) / w < 1e-6
    # reference vehicle: front ride frequency near the design value 1.2 Hz (ref.yaml header);
    # the quarter-car estimate with the sprung corner mass m_s b / (2 L)
    mr = VehicleModel(undamped(ref), target_speed=0.0)
    omr = linearised_omegas(mr, simple_tire(mr), mr.initial_state(0.0))
    fa = ref["axles"]["front"]
    mcf = ref["chassis"]["mass"] * (L - ref["chassis"]["cg_to_front_axle"]) / L / 2
    wbf, whf = quarter_car_omegas(mcf, fa["unsprung_mass"], fa["spring_rate"], K_TIRE)
    assert wbf / (2 * np.pi) == pytest.approx(1.2, rel=0.01)
    # full-vehicle coupling (pitch/heave, fore-aft) moves it only a few per cent
    assert np.min(np.abs(omr - wbf)) / wbf < 0.05
    assert np.min(np.abs(omr - whf)) / whf < 0.02


def test_energy_conservation_order4(ref):
    """Undamped model, conservative tire springs: energy drift of RK4 shrinks like h^4."""
    m = VehicleModel(undamped(ref), target_speed=0.0)
    x0 = m.initial_state(3.0)
    x0[2] += 0.03                                  # heave
    x0[45:48] += [0.3, 0.2, 0.5]                   # chassis roll/pitch/yaw rates
    x0[48:60] += 0.5                               # carrier rotations (bushings)
    x0[64:68] += 5.0                               # wheel spin (gyroscopic coupling)
    x0[3:15:3] += 0.002                            # carrier fore-aft
    fn = simple_tire(m)
    z_static = m.static_wheel_loads()[:, 2]

    def energy(x):
        z = x[3:15].reshape(4, 3)[:, 2]
        pen = m.R_w - z + z_static / K_TIRE
        return m.energy(x) + 0.5 * K_TIRE * np.sum(pen ** 2)

    drift = []
    for h in (1e-3, 5e-4):
        n = int(round(0.5 / h))
        t, X = integrate_fixed(m, 0.0, x0, h, n, fn)
        e = np.array([energy(x) for x in X[:: n // 25]])
        drift.append(np.abs(e - e[0]).max())
    e0 = energy(x0) - energy(m.initial_state(3.0))           # excitation energy [J]
    assert drift[1] < 1e-3 * e0
    ratio = drift[0] / drift[1]
    assert 10.0 < ratio < 40.0                               # 2^4 = 16 for order 4


def test_left_right_symmetry(ref):
    """A symmetric road gives mirror-symmetric motions and loads (y -> -y)."""
    m = VehicleModel(ref, target_speed=15.0)
    x0 = m.initial_state(14.0)

    def road(x, y):
        return 0.02 * np.sin(2 * np.pi * x / 4.0) + 0.01 * (x > 3.0)

    fn = simple_tire(m, road, c_t=100.0, c_slip=2e3, c_lat=2e3)
    t, X = integrate_fixed(m, 0.0, x0, 1e-3, 600, fn)
    pos, vel, _ = m.spindle_state(X)
    sym = np.array([1, -1, 1, -1, 1, -1])            # mirror of [x, y, z, rx, ry, rz]
    for l, r in ((0, 1), (2, 3)):
        np.testing.assert_allclose(pos[l], pos[r] * sym, atol=1e-10)
        np.testing.assert_allclose(vel[l], vel[r] * sym, atol=1e-9)
    assert np.abs(X[:, [1, 15, 17]]).max() < 1e-12  # chassis y, roll, yaw stay 0
    assert np.ptp(pos[0, :, 2]) > 0.01              # it was excited
    w = fn(t[-1], X[-1])
    np.testing.assert_allclose(w[0], w[1] * sym, atol=1e-8)


def test_large_yaw_rotation(ref):
    """A yaw rotation psi0 of the initial state and loads rotates the whole solution."""
    m = VehicleModel(ref, target_speed=12.0)
    x0 = m.initial_state(10.0)
    x0[45:48] += [0.1, -0.05, 0.4]
    psi0 = 2.0
    c, s = np.cos(psi0), np.sin(psi0)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def rotate(x):
        y = x.copy()
        y[0:15] = (x[0:15].reshape(5, 3) @ Rz.T).ravel()
        y[30:45] = (x[30:45].reshape(5, 3) @ Rz.T).ravel()
        y[17:30:3] += psi0
        return y

    base = simple_tire(m, c_slip=2e3, c_lat=2e3)

    def fn(t, x):                                     # tire + extra fore-aft loads (road axes)
        w = base(t, x)
        w[:, 0] += 300.0 * np.array([1, 1, -1, -1])
        return w

    def fn_rot(t, x):
        xb = x.copy()
        xb[0:15] = (x[0:15].reshape(5, 3) @ Rz).ravel()
        xb[30:45] = (x[30:45].reshape(5, 3) @ Rz).ravel()
        xb[17:30:3] -= psi0
        w = fn(t, xb)
        return np.hstack((w[:, :3] @ Rz.T, w[:, 3:] @ Rz.T))

    _, X = integrate_fixed(m, 0.0, x0, 1e-3, 500, fn)
    _, Y = integrate_fixed(m, 0.0, rotate(x0), 1e-3, 500, fn_rot)
    assert abs(X[-1, 17]) > 0.03                      # it yawed
    np.testing.assert_allclose(Y[-1], rotate(X[-1]), atol=1e-9)


def test_integrate_fixed_validation(ref):
    m = VehicleModel(ref, target_speed=0.0)
    x0 = m.initial_state(0.0)
    fn = simple_tire(m)
    with pytest.raises(ValueError, match="'h'"):
        integrate_fixed(m, 0.0, x0, -1e-3, 10, fn)
    with pytest.raises(ValueError, match="'n_steps'"):
        integrate_fixed(m, 0.0, x0, 1e-3, 2.5, fn)
    with pytest.raises(ValueError, match="'x0'"):
        integrate_fixed(m, 0.0, x0[:-1], 1e-3, 10, fn)
    with pytest.raises(ValueError, match="wheel_loads"):
        m.initial_state(0.0, np.zeros((3, 6)))
