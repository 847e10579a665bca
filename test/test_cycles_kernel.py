"""The compiled rainflow counting (``core.kernels.cycles``, issue 12) against the ``rainflow``
library (3.2.0, requirements.lock), the reference and the oracle.

* ``extract_cycles``: every cycle's range, mean, count (0.5 / 1.0), start and end index equal,
  bit for bit and in the library's order, on the ASTM E1049-85 Fig. 6 example
  (``/work/shared/notes/references.md``: A..I = [-2, 1, -3, 5, -1, 3, -4, 4, -2] gives (3, 0.5),
  (4, 1.5), (6, 0.5), (8, 1.0), (9, 0.5); padded with zeros one (2, 1.0) more), on random
  series with plateaus, ties and series of 0-3 samples, and on the shipped drives' loads.
* ``count`` equals ``rainflow.count_cycles``; ``core.metrics.rainflow_cycles`` gives the same
  (range, count) list in compiled and numpy mode (the library's path), and numpy mode does
  count with the library.
"""
from pathlib import Path

import numpy as np
import pytest
import rainflow

from roadcalc_ros.core import kernels
from roadcalc_ros.core import metrics as M

ASTM_SERIES = [-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0]
ASTM_COUNT = [(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]
BAGS = Path(__file__).resolve().parent.parent / "bags"


@pytest.fixture(scope="module")
def kc():
    if not kernels.available():
        pytest.fail("numba is not installed: the compiled rainflow counting cannot be tested")
    return kernels.get("cycles")


def _lib(x):
    return [(float(r), float(mu), float(c), int(i), int(j))
            for r, mu, c, i, j in rainflow.extract_cycles(np.asarray(x, float).tolist())]


def _compiled(kc, x):
    return list(zip(*[v.tolist() for v in kc.extract_cycles(np.asarray(x, float))]))


def _bits(cycles):
    """The cycles with every float as its bit pattern (so -0.0 != 0.0, as bit for bit)."""
    return [tuple(np.float64(v).view(np.int64).item() if isinstance(v, float) else v
                  for v in c) for c in cycles]


def _same(kc, x):
    lib, got = _lib(x), _compiled(kc, x)
    assert _bits(got) == _bits(lib), np.asarray(x).tolist()
    counted = kc.count(np.asarray(x, float))
    want = rainflow.count_cycles(np.asarray(x, float).tolist())
    assert [tuple(r) for r in counted.tolist()] == [(float(a), float(b)) for a, b in want]
    return got


def test_astm_example(kc):
    got = _same(kc, ASTM_SERIES)
    per_range = {}
    for rng, _mu, c, _i, _j in got:
        per_range[rng] = per_range.get(rng, 0.0) + c
    assert sorted(per_range.items()) == ASTM_COUNT
    # §5.4.4 on Fig. 6 by hand, in counting order: A-B, B-C half cycles; E-F (-1 -> 3) the full
    # cycle; then C-D, D-G, G-H, H-I half cycles (the residue)
    assert got == [(3.0, -0.5, 0.5, 0, 1), (4.0, -1.0, 0.5, 1, 2), (4.0, 1.0, 1.0, 4, 5),
                   (8.0, 1.0, 0.5, 2, 3), (9.0, 0.5, 0.5, 3, 6), (8.0, 0.0, 0.5, 6, 7),
                   (6.0, 1.0, 0.5, 7, 8)]
    padded = _same(kc, [0.0] + ASTM_SERIES + [0.0])
    assert sorted({r: 0 for r, *_ in padded}) == [2.0, 3.0, 4.0, 6.0, 8.0, 9.0]
    assert [tuple(r) for r in kc.count(np.array([0.0] + ASTM_SERIES + [0.0])).tolist()] \
        == [(2.0, 1.0)] + ASTM_COUNT


@pytest.mark.parametrize("x", [[], [1.0], [1.0, 4.0], [2.0, 2.0], [1.0, 4.0, 2.0],
                               [1.0, 1.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 0.0],
                               [3.0, -1.0, 3.0], [0.0, -0.0, 0.0, 1.0], [-0.0, 1.0, -0.0],
                               [1e-200, 2e-200, 1e-200, 3e-200], [1e300, -1e300, 1e300]])
def test_short_and_degenerate_series(kc, x):
    _same(kc, x)


def test_random_series_with_plateaus_and_ties(kc):
    rs = np.random.default_rng(2026)
    for trial in range(1500):
        n = int(rs.integers(0, 60))
        kind = trial % 5
        if kind == 0:
            x = rs.standard_normal(n)
        elif kind == 1:                  # few levels: ties and plateaus everywhere
            x = rs.integers(-3, 4, size=n).astype(float)
        elif kind == 2:                  # rounded random walk: equal ranges, plateaus
            x = np.round(np.cumsum(rs.standard_normal(n)), 0)
        elif kind == 3:                  # each value repeated 1-3 times
            v = rs.standard_normal(max(n // 2, 1))
            x = np.repeat(v, rs.integers(1, 4, size=v.size))
        else:                            # a sine with noise, steps of 0.25
            t = np.arange(n)
            x = np.round(4 * np.sin(0.7 * t) + rs.standard_normal(n), 0) / 4
        _same(kc, x)
    x = np.cumsum(rs.standard_normal(20000))     # one long series
    assert len(_same(kc, x)) > 5000


def test_shipped_drives_loads(kc):
    from roadcalc_ros.io.bags import read_drive

    bags = sorted(p for p in BAGS.glob("*_isoC_*") if (p / "metadata.yaml").is_file())
    assert len(bags) == 4
    n_cycles = 0
    for p in bags:
        w = read_drive(p).wrench_array()          # (4, n, 6)
        for j in range(4):
            for c in range(6):
                x = np.ascontiguousarray(w[j, :, c])
                n_cycles += len(_same(kc, x))
                with kernels.using("compiled"):
                    M._CYCLES.clear()
                    got = M.rainflow_cycles(x)
                with kernels.using("numpy"):
                    M._CYCLES.clear()
                    assert M.rainflow_cycles(x) == got
    assert n_cycles > 30000                  # 64303 cycles in the four drives


def test_metrics_compiled_equals_the_library_path(kc, monkeypatch):
    rs = np.random.default_rng(7)
    series = [[], [1.0], [1.0, 4.0], [4.0, 4.0], [2.0, 2.0, 2.0], [0.0, 1.0, 1.0],
              [-5.0, -2.0, -1.0], ASTM_SERIES, [0.0] + ASTM_SERIES + [0.0],
              np.repeat(ASTM_SERIES, 3)]
    series += [np.round(rs.standard_normal(int(rs.integers(2, 80))) * 2.0) for _ in range(300)]
    calls = []
    real = rainflow.count_cycles
    monkeypatch.setattr(M.rainflow, "count_cycles", lambda *a, **k: calls.append(1) or real(*a, **k))
    for x in series:
        with kernels.using("numpy"):
            M._CYCLES.clear()
            want = M.rainflow_cycles(x)
        with kernels.using("compiled"):
            M._CYCLES.clear()
            n0 = len(calls)
            assert M.rainflow_cycles(x) == want
            assert len(calls) == n0              # the kernel counted, not the library
            d = M.pseudo_damage(x)
        with kernels.using("numpy"):
            M._CYCLES.clear()
            assert M.pseudo_damage(x) == d
    assert len(calls) > 250                      # numpy mode: the library counted
    with kernels.using("compiled"):
        assert M.rainflow_cycles(ASTM_SERIES) == ASTM_COUNT
