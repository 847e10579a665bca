"""Validation of roadcalc_ros.core.numerics.dae on the Test Set for IVP Solvers.

Problems and reference values: F. Mazzia, C. Magherini, "Test Set for IVP
Solvers", release 2.4, Univ. of Bari (https://archimede.dm.uniba.it/~testset/),
as distributed with the R package deTestSet (GitHub mirror cran/deTestSet:
R/ex_reference.R for the transistor and car-axis reference values at the end
time, the Test Set Fortran/Matlab sources for the definitions and the Fekete
reference solution); transcribed in test/data/testset_problems.py.

Accuracy measure: mixed error significant correct digits (Test Set):
mescd = -log10(max_i |y_i - ref_i| / (atol/rtol + |ref_i|)), rtol = atol.

Floors: our measured mescd (this solver, RADAU5 defaults and tolerance
transformation) minus ~0.5 digit; measured values are in the comments and in
benchmarks/bench_dae.py. No RADAU5 mescd table of the Test Set was available
to cite, so the floors are regression floors, while the fixed-step check below
shows the problem transcriptions converge to the published references.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros.core.numerics.dae import RadauFixedStep, solve_dae

_spec = importlib.util.spec_from_file_location(
    "testset_problems", Path(__file__).parent / "data" / "testset_problems.py")
tp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tp)


def _solve(pr, tol):
    return solve_dae(pr["fun"], pr["t_span"], pr["y0"], mass=pr["mass"],
                     index=pr["var_index"], rtol=tol, atol=tol, jac=pr.get("jac"))


# (problem, tol, mescd floor, measured mescd, ceilings on nsteps / nlu)
CASES = [
    ("transistor", 1e-6, 5.6, 6.10, 2000, 2000),   # index 1, n = 8
    ("fekete", 1e-6, 6.2, 6.76, 200, 200),         # index 2, n = 160
    ("caraxis", 1e-6, 2.5, 2.93, 320, 320),        # index 3, n = 10
    ("caraxis", 1e-8, 4.0, 4.54, 650, 650),
]


@pytest.mark.parametrize("name, tol, floor, measured, max_steps, max_lu", CASES)
def test_testset_mescd(name, tol, floor, measured, max_steps, max_lu):
    pr = tp.PROBLEMS[name]()
    with np.errstate(over="ignore"):  # transistor: exp() overflow in rejected Newton trials
        r = _solve(pr, tol)
    assert r.success, r.message
    assert r.t[-1] == pr["t_span"][1]
    scd = tp.mescd(r.y[:, -1], pr["ref"], tol, tol)
    assert scd >= floor, f"{name}: mescd {scd:.2f} < {floor}"
    assert r.nsteps <= max_steps and r.nlu <= max_lu


def test_testset_problems_are_consistent_and_constraints_hold():
    # algebraic equations hold at t0 (solve_dae would raise) and along the solution
    pr = tp.caraxis()
    r = _solve(pr, 1e-6)
    g = np.array([pr["fun"](t, y)[8:] for t, y in zip(r.t, r.y.T)])
    # position constraints (index-3 rows) hold to the Newton tolerance, below tol
    assert np.max(np.abs(g)) < 1e-6
    pr = tp.fekete()
    f0 = pr["fun"](0.0, pr["y0"])
    assert np.max(np.abs(f0[120:])) < 1e-14  # |p_i| = 1, p_i . q_i = 0


def test_caraxis_fixed_step_reaches_reference():
    # Fixed h = 2e-3 (1500 steps): the transcription of the problem converges
    # to the Test Set reference (GAMD, quad precision). Measured: positions
    # 2.0e-9, velocities 3.5e-7, multipliers 3.3e-7.
    pr = tp.caraxis()
    s = RadauFixedStep(pr["fun"], pr["mass"], 0.0, pr["y0"], 2e-3, index=pr["var_index"],
                       newton_tol=1e-12)
    t, y = s.advance(1500)
    assert t[-1] == pytest.approx(3.0, abs=1e-12)
    e = np.abs(y[:, -1] - pr["ref"])
    assert e[:4].max() < 2e-8
    assert e[4:].max() < 3e-6


def test_inconsistent_transistor_y0_is_caught():
    # a 1 mV error on a node voltage violates the current balance (combination
    # of rows of the singular capacitance matrix) far beyond 1e-6 relative
    pr = tp.transistor()
    y0 = pr["y0"].copy()
    y0[1] += 1e-3
    with pytest.raises(ValueError, match="left null space of mass"):
        solve_dae(pr["fun"], pr["t_span"], y0, mass=pr["mass"])


def test_compiled_loop_equals_python_loop_on_the_car_axis():
    """solve_dae with a numba-compiled right-hand side runs its compiled loop
    (core/kernels/dae.py): on the car axis (index 3) at rtol = atol = 1e-6 and 1e-8 it takes
    the Python loop's steps and gives its solution bit for bit when both call the same rhs
    (the Python loop through a plain-Python wrapper), and so does the compiled loop driven by
    that plain-Python rhs (loop="compiled"); against the numpy rhs (which differs in
    the last bit of its squares) the same numbers of steps, evaluations and LU decompositions,
    the solution to 1e-6 relative (the index-3 multipliers amplify rounding) and the same
    accuracy against the Test Set reference."""
    from roadcalc_ros.core import kernels
    pr = tp.caraxis()
    fc = tp.caraxis_compiled()
    assert kernels.enabled()
    for tol in (1e-6, 1e-8):
        def run(f):
            return solve_dae(f, pr["t_span"], pr["y0"], mass=pr["mass"], index=pr["var_index"],
                             rtol=tol, atol=tol)
        c, w, p = run(fc), run(lambda t, y: fc(t, y)), run(pr["fun"])
        q = solve_dae(lambda t, y: fc(t, y), pr["t_span"], pr["y0"], mass=pr["mass"],
                      index=pr["var_index"], rtol=tol, atol=tol, loop="compiled")
        assert c.success and c.message == w.message == q.message
        for k in ("nfev", "njev", "nlu", "nsol", "nsteps", "naccept", "nreject"):
            assert getattr(c, k) == getattr(w, k) == getattr(p, k) == getattr(q, k), k
        np.testing.assert_array_equal(c.t, w.t)
        np.testing.assert_array_equal(c.y, w.y)
        np.testing.assert_array_equal(q.y, w.y)
        np.testing.assert_array_equal(c.sol(np.linspace(0.0, 3.0, 7)), w.sol(np.linspace(0.0, 3.0, 7)))
        assert np.abs(c.y[:, -1] - p.y[:, -1]).max() <= 1e-6 * np.abs(p.y).max()
        assert abs(tp.mescd(c.y[:, -1], pr["ref"], tol, tol)
                   - tp.mescd(p.y[:, -1], pr["ref"], tol, tol)) < 0.01
    assert c.nsteps > 400


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_vectorized_jacobian_takes_the_same_steps_bit_for_bit(loop):
    """vectorized=True: the difference Jacobian's n points in one call of a rhs that takes
    (n, k); with a rhs whose columns equal single calls (caraxis_vectorized) every step, count
    and number equals vectorized=False, in the Python loop and in the compiled loop driven by
    that Python rhs; and the result keeps the Test Set accuracy."""
    pr = tp.caraxis()
    f = tp.caraxis_vectorized()
    calls = {"single": 0, "block": 0}

    def counted(t, y):
        calls["single" if y.ndim == 1 else "block"] += 1
        return f(t, y)

    def run(v):
        for k in calls:
            calls[k] = 0
        r = solve_dae(counted, pr["t_span"], pr["y0"], mass=pr["mass"], index=pr["var_index"],
                      rtol=1e-8, atol=1e-8, loop=loop, vectorized=v)
        return r, dict(calls)
    (a, ca), (b, cb) = run(False), run(True)
    assert a.success and b.success and a.message == b.message
    for k in ("nfev", "njev", "nlu", "nsol", "nsteps", "naccept", "nreject"):
        assert getattr(a, k) == getattr(b, k), k
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)
    # every Jacobian (the start one included) in one block call of its n = 10 points
    assert ca["block"] == 0 and cb["block"] == a.njev
    assert cb["single"] == ca["single"] - 10 * a.njev
    assert tp.mescd(b.y[:, -1], pr["ref"], 1e-8, 1e-8) >= 4.0


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_a_python_rhs_on_floats_keeps_the_test_set_accuracy(loop):
    """The car axis written in plain Python on floats (caraxis_floats, bench_speed's fast
    Python rhs): the Test Set accuracy and RADAU5's step count at THET 0.001 (416 steps, as
    Hairer's Fortran below), the end state as the numpy transcription's to 1e-9."""
    pr = tp.caraxis()
    kw = dict(mass=pr["mass"], index=pr["var_index"], rtol=1e-8, atol=1e-8, loop=loop)
    a = solve_dae(tp.caraxis_floats(), pr["t_span"], pr["y0"], **kw)
    b = solve_dae(pr["fun"], pr["t_span"], pr["y0"], **kw)
    assert a.success and a.nsteps == RADAU5_CARAXIS_1E8[0.001][0]
    assert tp.mescd(a.y[:, -1], pr["ref"], 1e-8, 1e-8) >= 4.0
    assert np.abs(a.y[:, -1] - b.y[:, -1]).max() <= 1e-9 * np.abs(b.y).max()


def test_vectorized_with_a_rhs_that_is_not_refuses_naming_the_shapes():
    pr = tp.caraxis()
    with pytest.raises(ValueError, match=r"vectorized=True must return shape \(10, 10\).*got \(10,\)"):
        solve_dae(lambda t, y: pr["fun"](t, y).reshape(-1)[:10], pr["t_span"], pr["y0"],
                  mass=pr["mass"], index=pr["var_index"], vectorized=True)


# Hairer's Fortran RADAU5 (version of 2002; assimulo-testing 3.9.0b2's f2py build,
# assimulo.lib.radau5) on the same car axis, rtol = atol = 1e-8, h0 = 1e-6, finite-difference
# Jacobian, IWORK(5..7) = 4, 4, 2: (WORK(3) = THET) -> (NSTEP, NACCPT, NREJCT, NJAC, NDEC,
# NSOL, NFCN); NFCN leaves out the n = 10 evaluations of each difference Jacobian.
# Measured with benchmarks/bench_dae.py --fortran (it prints these beside ours).
RADAU5_CARAXIS_1E8 = {
    0.001: (416, 415, 1, 409, 416, 1116, 3763),
    0.03: (431, 430, 1, 111, 260, 1238, 4144),
}


@pytest.mark.parametrize("thet", sorted(RADAU5_CARAXIS_1E8))
def test_caraxis_statistics_are_radau5s(thet):
    """solve_dae's Jacobian reuse (theta <= THET after an accepted step) and refactorisation
    (QUOT1 <= h_new/h <= QUOT2 keeps h and the LU) are RADAU5's: on the car axis it takes
    the Fortran code's steps, rejections and LU decompositions exactly and its Jacobians and
    Newton iterations to one (the difference increments differ: RADAU5's UROUND is 1e-16,
    ours the double eps 2.2e-16), and the solution keeps its accuracy (mescd, CASES)."""
    pr = tp.caraxis()
    r = solve_dae(pr["fun"], pr["t_span"], pr["y0"], mass=pr["mass"], index=pr["var_index"],
                  rtol=1e-8, atol=1e-8, thet=thet)
    nstep, naccpt, nrejct, njac, ndec, nsol, nfcn = RADAU5_CARAXIS_1E8[thet]
    assert r.success
    assert (r.nsteps, r.naccept, r.nreject, r.nlu) == (nstep, naccpt, nrejct, ndec)
    assert abs(r.njev - njac) <= 1 and abs(r.nsol - nsol) <= 1
    assert abs((r.nfev - 10 * r.njev) - nfcn) <= 3          # 3 evaluations per Newton iteration
    assert tp.mescd(r.y[:, -1], pr["ref"], 1e-8, 1e-8) >= 4.0


def test_negative_thet_evaluates_the_jacobian_after_every_accepted_step():
    """RADAU5's WORK(3) < 0: theta <= THET never holds, so every accepted step but the last is
    followed by a new Jacobian (and LU): njev = 1 + (naccept - 1) when no Newton failure or
    rejection asks for one, as on the car axis at 1e-8 (its one rejection is the first step,
    with the Jacobian fresh)."""
    pr = tp.caraxis()
    r = solve_dae(pr["fun"], pr["t_span"], pr["y0"], mass=pr["mass"], index=pr["var_index"],
                  rtol=1e-8, atol=1e-8, thet=-1.0)
    assert r.success and r.nreject == 1
    assert r.njev == r.naccept and r.nlu == r.nsteps
