"""core.numerics.minpack.lmder: MINPACK lmder as scipy.optimize.leastsq runs it, loaded without
importing scipy.optimize (issue 12)."""
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import leastsq

from roadcalc_ros.core.numerics import minpack


def _rosenbrock():
    """Moré, Garbow, Hillstrom (1981) problem 1: f = (10 (x2 - x1^2), 1 - x1), minimum (1, 1)."""
    def f(x):
        return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])

    def J(x):
        return np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])
    return f, J, np.array([-1.2, 1.0])


def _linear(seed=3):
    """An overdetermined linear problem: the minimiser is the least-squares solution."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((12, 4))
    b = rng.standard_normal(12)
    return (lambda x: A @ x - b), (lambda x: A), np.zeros(4), np.linalg.lstsq(A, b, rcond=None)[0]


@pytest.mark.parametrize("tol", [1.49012e-8, 1e-15])
def test_lmder_takes_leastsqs_iterates_bit_for_bit(tol):
    f, J, x0 = _rosenbrock()
    calls = {"mine": [], "scipy": []}

    def traced(key):
        return lambda x: (calls[key].append(np.array(x)), f(x))[1]
    x, info = minpack.lmder(traced("mine"), J, x0, ftol=tol, xtol=tol, gtol=tol)
    xs, infos = leastsq(traced("scipy"), x0, Dfun=J, ftol=tol, xtol=tol, gtol=tol)
    assert minpack._extension() is not None            # the direct route ran
    np.testing.assert_array_equal(x, xs)
    assert info == infos and info in (1, 2, 3, 4)
    assert len(calls["mine"]) == len(calls["scipy"]) > 5
    for a, b in zip(calls["mine"], calls["scipy"]):     # every evaluation point the same
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-7)   # the known minimum


def test_lmder_solves_linear_least_squares():
    f, J, x0, want = _linear()
    x, info = minpack.lmder(f, J, x0, ftol=1e-15, xtol=1e-15, gtol=1e-15, maxfev=200)
    assert info in (1, 2, 3, 4)
    np.testing.assert_allclose(x, want, rtol=1e-12, atol=1e-13)


def test_lmder_refuses_a_jacobian_of_the_wrong_shape():
    f, J, x0 = _rosenbrock()
    with pytest.raises(TypeError, match=r"jac returned shape \(2, 1\) at x0, expected \(2, 2\)"):
        minpack.lmder(f, lambda x: np.ones((2, 1)), x0)
    with pytest.raises(TypeError, match="at least 2 values"):
        minpack.lmder(lambda x: np.ones(1), J, x0)


def test_lmder_reports_maxfev_as_leastsq():
    f, J, x0 = _rosenbrock()
    x, info = minpack.lmder(f, J, x0, maxfev=3)
    assert info == 5
    with pytest.warns(RuntimeWarning, match="maxfev"):
        xs = leastsq(f, x0, Dfun=J, maxfev=3)[0]
    np.testing.assert_array_equal(x, xs)


def test_without_the_extension_leastsq_runs(monkeypatch):
    f, J, x0 = _rosenbrock()
    want = minpack.lmder(f, J, x0)
    monkeypatch.setattr(minpack, "_ext", False)
    got = minpack.lmder(f, J, x0)
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1]


def test_quasi_static_start_does_not_import_scipy_optimize():
    """The compiled quasi-static start (the sensor-guided invert's) in a fresh process: the
    same state as the reference (VehicleModel.initial_state through least_squares), and
    scipy.optimize never imported on the way."""
    code = (
        "import sys, numpy as np\n"
        "from roadcalc_ros.core import kernels\n"
        "from roadcalc_ros.io.config import load_vehicle\n"
        "from roadcalc_ros.core.models.vehicle import VehicleModel\n"
        "from roadcalc_ros.core.method.estimate import quasi_static_state\n"
        "m = VehicleModel(load_vehicle('ref'), target_speed=13.7)\n"
        "wl = m.static_wheel_loads(); wl[2, 4] = wl[3, 4] = -40.0\n"
        "x = quasi_static_state(m, 13.9, wl)\n"
        "print('optimize' if 'scipy.optimize' in sys.modules else 'clean')\n"
        "np.save(sys.argv[1], x)\n")
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sys.executable, "-c", code, f"{tmp}/x.npy"], capture_output=True,
                           text=True, check=True)
        x = np.load(f"{tmp}/x.npy")
    assert p.stdout.split()[-1] == "clean", p.stdout + p.stderr
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.io.config import load_vehicle
    m = VehicleModel(load_vehicle("ref"), target_speed=13.7)
    wl = m.static_wheel_loads()
    wl[2, 4] = wl[3, 4] = -40.0
    np.testing.assert_array_equal(x, m.initial_state(13.9, wl))
