"""Method of control constraints (Burger 2013, eqs. 13-15) through the general DAE path.

References: linear test systems with closed-form solutions (chosen x(t), u(t) that
satisfy eq. 13 exactly, y_ref = h(x, u)); the tire surrogate's fast fixed-step path
(roadcalc_ros.core.models.surrogates.diagonal, itself checked against DOP853 in test_surrogate.py).
Tolerances follow Radau IIA's orders for index-2/3 algebraic variables (Hairer & Wanner,
Solving ODEs II, SS VII.4): u is computed to about rtol (index 1), a bit worse for index
2 and 3.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros.core.models.surrogates import diagonal as surrogate
from roadcalc_ros.core.models.surrogates.diagonal import invert_surrogate
from roadcalc_ros.core.numerics.inversion import MAX_INDEX, solve_control_constraint

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_surrogate as ts  # noqa: E402  (shared synthetic drive)

T = np.linspace(0.0, 2.0, 201)


def test_index1_direct_feedthrough():
    # x' = -x + u, y = x + u; x = sin t  =>  u = cos t + sin t, y = 2 sin t + cos t
    r = solve_control_constraint(lambda t, x, u: -x + u, lambda t, x, u: x + u, T,
                                 2 * np.sin(T) + np.cos(T), [0.0], rtol=1e-8, atol=1e-10)
    assert r.success and r.index == 1 and list(r.variable_index) == [1, 1]
    assert r.u0 == pytest.approx([1.0], abs=1e-12)  # eq. 15: h(t0, x0, u0) = y_ref(t0)
    assert np.abs(r.u[:, 0] - (np.cos(T) + np.sin(T))).max() < 1e-8


def test_index2_velocity_output():
    # x1' = x2, x2' = -x1 - x2 + u, y = x2; x = (sin t, cos t)  =>  u = cos t
    f = lambda t, x, u: np.array([x[1], -x[0] - x[1] + u[0]])
    r = solve_control_constraint(f, lambda t, x, u: x[1:], T, np.cos(T), [0.0, 1.0], rtol=1e-8, atol=1e-10)
    assert r.success and r.index == 2 and list(r.variable_index) == [1, 1, 2]
    assert r.u0 == pytest.approx([1.0], abs=1e-6)  # from the differentiated constraint
    assert np.abs(r.u[:, 0] - np.cos(T)).max() < 1e-7
    assert np.abs(r.x[:, 0] - np.sin(T)).max() < 1e-8


def test_index3_position_output():
    # x1' = x2, x2' = u, y = x1 = sin t  =>  u = -sin t (double integrator)
    f = lambda t, x, u: np.array([x[1], u[0]])
    r = solve_control_constraint(f, lambda t, x, u: x[:1], T, np.sin(T), [0.0, 1.0], rtol=1e-8, atol=1e-10)
    assert r.success and r.index == 3 == MAX_INDEX and list(r.variable_index) == [1, 2, 3]
    assert np.abs(r.u[:, 0] + np.sin(T)).max() < 1e-5
    # x0 off the hidden constraint x2(0) = y_ref'(0) = 1
    with pytest.raises(ValueError, match="hidden derivative of order 1"):
        solve_control_constraint(f, lambda t, x, u: x[:1], T, np.sin(T), [0.0, 0.5])


def test_index4_is_refused_with_the_index_found():
    f = lambda t, x, u: np.array([x[1], x[2], u[0]])  # triple integrator, position output
    with pytest.raises(ValueError, match="has index 4"):
        solve_control_constraint(f, lambda t, x, u: x[:1], T, np.sin(T), [0.0, 1.0, 0.0])


def test_surrogate_general_path_agrees_with_fast_path():
    """Eqs. 45-47 as a generic f, h through solve_dae vs the structured fixed-step path."""
    P = ts.P
    t, q, v, a, w, _, _ = ts.reference_drive(fs=1000.0, T=0.4, dv0=0.0)
    fast = invert_surrogate(P, t, q, v, a, w)

    def f(tt, x, u):
        qr, vr, _ = ts.spindle(tt)
        return np.concatenate([x[6:], (P.k_body * (qr[0] - x[:6]) + P.d_body * (vr[0] - x[6:])
                                       - P.k_road * (x[:6] - u)) / P.mass])  # eq. 45

    def h(tt, x, u):
        qr, vr, ar = ts.spindle(tt)
        return surrogate.spindle_load(P, qr[0], vr[0], ar[0], x[:6], x[6:])  # eq. 46

    Z, I = np.zeros((6, 6)), np.eye(6)
    jac = dict(dfdx=lambda *_: np.block([[Z, I], [np.diag(-(P.k_body + P.k_road) / P.mass),
                                                   np.diag(-P.d_body / P.mass)]]),
               dfdu=lambda *_: np.vstack([Z, np.diag(P.k_road / P.mass)]),
               dhdx=lambda *_: np.hstack([np.diag(P.k_body), np.diag(P.d_body)]),
               dhdu=lambda *_: Z)
    r = solve_control_constraint(f, h, t, w, np.concatenate([fast.q_b[0], fast.v_b[0]]), **jac,
                                 rtol=1e-8, atol=1e-10)
    assert r.success and r.index == 2
    assert list(r.variable_index) == [1] * 12 + [2] * 6
    err = np.abs(r.u - fast.u) / ts.AMP
    # from the 5th sample on both are ~1e-6..4e-6 from the true road; at t0 u0 rests on
    # one-sided derivatives of v_REF (spline end vs 8-point stencil): measured 1.9e-4
    assert err[5:].max() < 2e-5, err[5:].max(axis=0)
    assert err[:5].max() < 1e-3
    assert np.abs(r.x[:, :6] - fast.q_b).max() < 1e-7  # ry reaches 12 rad (spin)


def test_bad_input():
    f = lambda t, x, u: -x + u
    h = lambda t, x, u: x + u
    y = 2 * np.sin(T) + np.cos(T)
    bad = y.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match=r"y_ref\[7, 0\] \(sample 7\) is not finite"):
        solve_control_constraint(f, h, T, bad, [0.0])
    with pytest.raises(ValueError, match="t: must be strictly increasing"):
        solve_control_constraint(f, h, T[::-1], y, [0.0])
    with pytest.raises(ValueError, match=r"y_ref: expected shape \(201, n_y\)"):
        solve_control_constraint(f, h, T, y[:50], [0.0])
    with pytest.raises(ValueError, match="u0: expected 1 values"):
        solve_control_constraint(f, h, T, y, [0.0], u0=[0.0, 1.0])
    with pytest.raises(ValueError, match=r"x0\[0\] is not finite"):
        solve_control_constraint(f, h, T, y, [np.inf])
    f2 = lambda t, x, u: np.array([x[1], -x[0] - x[1] + u[0]])
    with pytest.raises(ValueError, match="x0 is not consistent: output 0 violates the constraint"):
        solve_control_constraint(f2, lambda t, x, u: x[1:], T, np.cos(T), [0.0, 0.5])
    with pytest.raises(ValueError, match="no finite index"):
        solve_control_constraint(f2, lambda t, x, u: np.zeros(1), T, np.zeros_like(T), [0.0, 0.0])
