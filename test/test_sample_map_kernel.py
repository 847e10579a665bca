"""The compiled surrogate sample map (core/kernels/sample_map.py, issue 12) against the numpy
reference path (diagonal._SampleMap.apply / recur), bit for bit, on the shapes the faster kernel
handles separately: chunks of CHUNK intervals, windows across chunk edges, the boundary intervals
summed in the kernel as np.einsum sums them (and the einsum fallback), the complex modal form
(forward ODE), the plain (non-modal) recursion, a stencil other than 8; plus the push checks
(same error messages as the reference path) and the cached constants (read-only, shared).
"""

import numpy as np
import pytest

from roadcalc_ros.core import kernels
from roadcalc_ros.core.kernels import sample_map as km
from roadcalc_ros.core.models.surrogates import diagonal as sg

from test_surrogate import P        # the surrogate parameters of test_surrogate.py

H = 1e-3
N = 3 * km.CHUNK + 77          # several chunks and a partial one


def _drive(n=N, seed=3):
    """Smooth spindle motion and wrench (sums of sines with random phases), (n, 6) each."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] * H
    f = rng.uniform(0.5, 12.0, (3, 6))
    ph = rng.uniform(0, 2 * np.pi, (3, 6))
    q = 0.01 * np.sin(2 * np.pi * f[0] * t + ph[0]) + 0.002 * np.sin(2 * np.pi * f[1] * t)
    v = np.gradient(q, H, axis=0)
    a = np.gradient(v, H, axis=0)
    w = 3500.0 * np.array([0, 0, 1, 0, 0, 0]) + 400.0 * np.sin(2 * np.pi * f[2] * t + ph[2])
    return q, v, a, w


def _stream(mode, win, arrs, stencil=8):
    with kernels.using(mode):
        inv = sg.SurrogateInverter(P, H, stencil=stencil)
        n = arrs[0].shape[0]
        parts = [inv.push(*(x[i:i + win] for x in arrs))[1] for i in range(0, n, win)]
        parts.append(inv.finish()[1])
        q_b, v_b = inv.state()
        return np.concatenate(parts), q_b, v_b


@pytest.mark.parametrize("win", [1, 3, 8, 255, 256, 257, 600, N])
def test_streamed_inversion_compiled_equals_reference(win, kernels_as):
    """Pushes of any length, across the kernel's chunk edges: u, q_b, v_b bit for bit."""
    arrs = _drive()
    ref = _stream("numpy", win, arrs)
    got = _stream("compiled", win, arrs)
    assert np.abs(ref[0][:, 2]).max() > 1e-3              # a real profile, not zeros
    for a, b, what in zip(got, ref, ("u", "q_b", "v_b")):
        assert a.shape == (N, 6), what
        np.testing.assert_array_equal(a, b, err_msg=what)


def test_boundary_sums_kernel_and_einsum_fallback(monkeypatch, kernels_as):
    """The boundary intervals (first 3, last 4) are summed by the kernel where its model of
    np.einsum holds on this machine, else by np.einsum: both give the reference's bits."""
    km = kernels_as.module("sample_map")         # the JIT or the AOT kernels
    arrs = _drive(n=40)
    ref = _stream("numpy", 40, arrs)
    if km._einsum_model():         # the kernel's own sums are used: equal to np.einsum
        rng = np.random.default_rng(0)
        for rows, lp in ((2, 24), (1, 24), (2, 16), (1, 30)):
            mats, sig = rng.standard_normal((6, rows, lp)), rng.standard_normal((1, 6, lp))
            out = np.empty((1, 6, rows))
            km.einsum_check(mats, sig, out)
            np.testing.assert_array_equal(out, np.einsum("kal,mkl->mka", mats, sig))
    for model in (km._einsum_model(), False):
        monkeypatch.setattr(km, "_model_ok", model)
        got = _stream("compiled", 40, arrs)
        for a, b in zip(got, ref):
            np.testing.assert_array_equal(a, b)


def test_stencil_other_than_8_compiled_equals_reference(kernels_as):
    """The generic stencil loop (L = 6 and 10) of the kernel, streamed in windows of 50."""
    arrs = _drive(n=700)
    for stencil in (6, 10):
        ref = _stream("numpy", 50, arrs, stencil)
        got = _stream("compiled", 50, arrs, stencil)
        for a, b in zip(got, ref):
            np.testing.assert_array_equal(a, b)


def test_forward_simulation_complex_modes_compiled_equals_reference(kernels_as):
    """simulate_surrogate: the forward ODE's complex modal recursion (no algebraic output, one
    forcing channel) compiled == reference to the issue's 1e-12 relative.  Not bit for bit:
    numpy's complex multiply (its SIMD loops for contiguous operands) may round differently
    from the scalar formula (1 ulp in q_b here, as on main before issue 12's rework)."""
    q, v, a, _ = _drive()
    t = np.arange(N) * H
    u = q + 0.001 * np.cos(np.arange(N) * H * 20.0)[:, None]
    smap = sg._sample_map("ode", sg._key(P), H, sg.DEFAULT_SUBSTEPS, sg.DEFAULT_STENCIL)
    assert smap.modal and np.iscomplexobj(smap.lam)
    with kernels.using("numpy"):
        r0 = sg.simulate_surrogate(P, t, q, v, a, u)
    with kernels.using("compiled"):
        r1 = sg.simulate_surrogate(P, t, q, v, a, u)
    assert np.abs(r0.wrench[:, 2]).max() > 100.0
    for k in ("wrench", "q_b", "v_b"):
        want, got = getattr(r0, k), getattr(r1, k)
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max(), k


def test_plain_recursion_compiled_equals_reference(kernels_as):
    """The non-modal map (x_k+1 = Phi_S x_k + b_k, used when the eigenvectors are
    ill-conditioned): a fresh map forced plain, reference and kernel on the same windows."""
    q, v, a, w = _drive(n=600)
    smap = sg._SampleMap([1.0, 1.0, 0.0], sg._dae_matrices(P), H, 16, 8, (1, 2))
    smap.modal = False
    g = sg._dae_forcing(P, q, v, a, w)
    x0 = np.stack([q[0], v[0]], axis=-1)
    out = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            state, x, res = smap.initial_state(x0), x0, []
            for first, stop in ((0, 5), (5, 300), (300, 599)):
                start, off = smap.stencil(first, stop, 600)
                x_next, y, state = smap.run(state, x, g, start, off)
                x = x_next[-1]
                res.append((np.array(x_next), np.array(y)))
            out[mode] = res
    for (xa, ya), (xb, yb) in zip(out["compiled"], out["numpy"]):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(ya, yb)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_push_non_finite_message_names_sample_and_dof(bad, kernels_as):
    """The compiled path's one-pass finiteness check falls back to the reference checks: the
    same message (array, sample, DoF, window start) in both modes, nothing consumed."""
    arrs = [x[:60].copy() for x in _drive(n=60)]
    msgs = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            inv = sg.SurrogateInverter(P, H)
            inv.push(*(x[:20] for x in arrs))
            bad_arrs = [x[20:].copy() for x in arrs]
            bad_arrs[2][17, 4] = bad                                # a_r, sample 37, DoF ry
            with pytest.raises(ValueError) as exc:
                inv.push(*bad_arrs)
            msgs[mode] = str(exc.value)
            assert inv.samples_received == 20
            inv.push(*(x[20:] for x in arrs))                      # the stream goes on
            assert inv.samples_received == 60
    assert msgs["compiled"] == msgs["numpy"]
    assert msgs["compiled"] == "a_r[17, 4] (sample 17, DoF ry) is not finite (window starting at sample 20)"


def test_push_first_problem_reported_as_reference(kernels_as):
    """A window with a bad shape in one array and a NaN in an earlier one: the first problem in
    the reference's order is reported; non-contiguous input is accepted and gives the same u."""
    arrs = [x[:30].copy() for x in _drive(n=30)]
    q_nan = arrs[0].copy()
    q_nan[5, 1] = np.nan
    msgs = {}
    for mode in ("numpy", "compiled"):
        with kernels.using(mode):
            inv = sg.SurrogateInverter(P, H)
            with pytest.raises(ValueError) as exc:
                inv.push(q_nan, arrs[1][:, :5], arrs[2], arrs[3])
            msgs[mode] = str(exc.value)
    assert msgs["compiled"] == msgs["numpy"] == (
        "q_r[5, 1] (sample 5, DoF y) is not finite (window starting at sample 0)")
    fortran = [np.asfortranarray(x) for x in arrs]
    with kernels.using("compiled"):
        a = sg.SurrogateInverter(P, H)
        u_f = np.concatenate([a.push(*fortran)[1], a.finish()[1]])
    with kernels.using("numpy"):
        b = sg.SurrogateInverter(P, H)
        u_c = np.concatenate([b.push(*arrs)[1], b.finish()[1]])
    np.testing.assert_array_equal(u_f, u_c)


def _specialisations(km):
    """The JIT kernels' specialisations, or the AOT wrappers' calls that no variant took."""
    from roadcalc_ros.core.kernels import _aot
    if _aot.is_aot(km):
        return dict(_aot.fallbacks)
    return {f.__name__: len(f.signatures) for f in km.ENTRIES}


def test_read_only_and_strided_input_no_new_specialisation(kernels_as):
    """Read-only windows (a bag's buffers) and strided ones run the reference's checks and
    forcing instead of compiling new kernel specialisations inside a callback; same u."""
    km = kernels_as.module("sample_map")         # the JIT or the AOT kernels
    arrs = [x[:300].copy() for x in _drive(n=300)]
    ro = []
    for x in arrs:
        y = x.copy()
        y.setflags(write=False)
        ro.append(y)
    strided = [np.repeat(x, 2, axis=0)[::2] for x in arrs]
    with kernels.using("compiled"):
        kernels.get("sample_map")
        n_sig = _specialisations(km)
        res = []
        for a in (arrs, ro, strided):
            inv = sg.SurrogateInverter(P, H)
            res.append(np.concatenate([inv.push(*(x[:120] for x in a))[1],
                                       inv.push(*(x[120:] for x in a))[1], inv.finish()[1]]))
        assert _specialisations(km) == n_sig
    np.testing.assert_array_equal(res[1], res[0])
    np.testing.assert_array_equal(res[2], res[0])


def test_cached_constants_read_only_and_shared():
    """The per-map constants the push path caches are computed once and cannot be changed by a
    caller (a write raises instead of corrupting every later inversion)."""
    w = sg._derivative_weights(8)
    assert w is sg._derivative_weights(8)
    # f'(0) of a polynomial of degree 7 from its samples at 0..7
    c = np.arange(1.0, 9.0)
    np.testing.assert_allclose(w @ np.polyval(c[::-1], np.arange(8.0)), c[1], rtol=1e-9)
    coef = sg._forcing_coef(sg._key(P))
    assert coef is sg._forcing_coef(sg._key(P))
    np.testing.assert_array_equal(coef, [P.k_body, P.d_body, P.mass, P.hub_mass, P.k_road])
    for arr in (w, coef):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    assert sg._key(P) is sg._key(P)
