"""The surrogate inverter's lighter push glue (issue 12): the maps cached per parameter set and
period are shared read-only, the state is not (two inverters of one wheel, pushes interleaved,
give what each gives alone, bit for bit, in both kernel modes), and the compiled interval
bookkeeping by integer arithmetic (``sample_map.run_range``) equals the stencil-array route
(``_SampleMap.stencil`` + ``run``) bit for bit on windows with head, tail and no interior."""

import numpy as np
import pytest

from roadcalc_ros.core import kernels
from roadcalc_ros.core.kernels import sample_map as km
from roadcalc_ros.core.models.surrogates import diagonal as sg

from test_sample_map_kernel import H, P, _drive, _stream


@pytest.mark.parametrize("mode", ["numpy", "compiled"])
def test_two_inverters_of_one_wheel_do_not_share_state(mode, kernels_as):
    """Same parameters and period (so the same cached map and coefficients), different drives,
    pushes interleaved (window 7 and 300): each output equals that drive inverted alone."""
    n = 900
    d1, d2 = _drive(n, seed=1), _drive(n, seed=2)
    with kernels.using(mode):
        ref1, ref2 = _stream(mode, 7, d1), _stream(mode, 300, d2)
        a, b = sg.SurrogateInverter(P, H), sg.SurrogateInverter(P, H)
        assert a._map is b._map and a._coef is b._coef            # shared, read-only
        assert not a._coef.flags.writeable
        pa, pb, nb = [], [], 0
        for i in range(0, n, 7):
            pa.append(a.push(*(x[i:i + 7] for x in d1))[1])
            if i >= nb:
                pb.append(b.push(*(x[nb:nb + 300] for x in d2))[1])
                nb += 300
        pa.append(a.finish()[1])
        pb.append(b.finish()[1])
        got1 = (np.concatenate(pa), *a.state())
        got2 = (np.concatenate(pb), *b.state())
    assert np.abs(ref1[0][:, 2]).max() > 1e-3 and not np.array_equal(ref1[0], ref2[0])
    for g, r in ((got1, ref1), (got2, ref2)):
        for x, y in zip(g, r):
            assert x.shape == (n, 6)
            np.testing.assert_array_equal(x, y)


def test_run_range_equals_stencil_route(kernels_as):
    """run_range (integer bookkeeping) == run with _SampleMap.stencil's arrays, bit for bit:
    the first push (head boundary), the interior, the tail (finish), a grid without interior
    intervals, and g given from a later sample (g0 > 0)."""
    km = kernels_as.module("sample_map")         # the JIT or the AOT kernels
    q, v, a, w = _drive(60, seed=3)
    smap = sg._sample_map("dae", sg._key(P), H, sg.DEFAULT_SUBSTEPS, sg.DEFAULT_STENCIL)
    g = sg._dae_forcing(P, q, v, a, w)
    x0 = np.stack([q[0], v[0]], axis=-1)
    st0 = smap.initial_state(x0)
    with kernels.using("compiled"):
        kernels.get("sample_map")
        model = km._einsum_model()
        for first, stop, n_total, g0 in ((0, 5, 60, 0), (0, 56, 60, 0), (10, 40, 60, 6),
                                         (50, 59, 60, 40), (0, 7, 8, 0), (3, 7, 8, 0)):
            start, off = smap.stencil(first, stop, n_total)
            gg = g[g0:n_total]
            want = km.run(smap, st0, x0, gg, start - g0, off)
            got = km.run_range(smap, st0, x0, gg, g0, first, stop, n_total)
            if not model and (first < smap.interior or stop > n_total - smap.L // 2):
                assert got is None      # boundary intervals without the einsum model: run's
                continue
            for x, y in zip(got, want):
                np.testing.assert_array_equal(x, y)
            x1, y1, s1 = km.run_range(smap, st0, x0, gg, g0, first, stop, n_total, lead=1)
            assert y1.shape == (stop - first + 1, 6, 1)     # row 0 left for u(t0)
            np.testing.assert_array_equal(y1[1:], want[1])
            np.testing.assert_array_equal(x1, want[0])
            np.testing.assert_array_equal(s1, want[2])
