"""GuidanceTable's half-step blocks (issue 12): ``pose_rows`` / ``spin_rows``, which the compiled
live step 1 reads a window's half steps through, equal the per-call ``pose(t)`` / ``spin(t)``
bit for bit for every range - the first row (one-sided rate), the closed table's last row
(one-sided), released rows, ranges starting at odd and even half steps - and decline (None)
exactly where a per-call value would raise; the live sensor step 1 with them equals the one
that calls per half step, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from roadcalc_ros.core.method.estimate import GuidanceTable

T0, H = 6.000137, 1e-3


def _table(n, seed=0):
    rng = np.random.default_rng(seed)
    tab = GuidanceTable(T0, H)
    pose, spin = rng.normal(size=(n, 6)), rng.normal(size=(n, 4)) * 10.0
    tab.extend(pose[: n // 2], spin[: n // 2])
    tab.extend(pose[n // 2:], spin[n // 2:])
    return tab


def _per_call(fn, lo, hi):
    return np.array([fn(T0 + 0.5 * k2 * H) for k2 in range(lo, hi + 1)])


def _answerable(fn, lo, hi):
    try:
        _per_call(fn, lo, hi)
        return True
    except ValueError:
        return False


@pytest.mark.parametrize("mode", ["compiled", "numpy"])
@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("release", [0, 7])
def test_rows_equal_per_call_values(closed, release, mode):
    """(``compiled``: the rows from core.kernels.estimate.table_rows; ``numpy``: the reference)"""
    from roadcalc_ros.core import kernels
    with kernels.using(mode):
        _rows_equal_per_call_values(closed, release)


def _rows_equal_per_call_values(closed, release):
    n = 20
    tab = _table(n)
    if release:
        tab.release(release)
    if closed:
        tab.close()
    pose, spin = tab.references()
    checked = declined = 0
    for lo in range(0, 2 * n + 2):
        for hi in range(lo - 1, 2 * n + 2):
            for ref, rows in ((pose, tab.pose_rows), (spin, tab.spin_rows)):
                got = rows(T0, H, lo, hi)
                if hi < lo:
                    assert got.shape[0] == 0
                    continue
                if _answerable(ref, lo, hi):
                    assert got is not None, (lo, hi)
                    np.testing.assert_array_equal(got, _per_call(ref, lo, hi),
                                                  err_msg=f"{lo}..{hi}")
                    checked += 1
                else:
                    assert got is None, (lo, hi)
                    declined += 1
    assert checked > 300 and declined > 100


def test_rows_decline_other_grid():
    """Half steps of another grid (t0 off by a quarter step) are not the table's rows."""
    tab = _table(10)
    assert tab.pose_rows(T0 + 0.26 * H, H, 2, 8) is None
    np.testing.assert_array_equal(tab.pose_rows(T0, H, 2, 8), _per_call(tab.pose, 2, 8))


def test_live_sensor_step1_blocks_equal_per_call(monkeypatch):
    """SensorStep1Stream on 1.2 s of the reference drive's sensors, windows of 50: the
    spindle states with the half-step blocks equal those with a call per half step (the
    references without ``half_step_rows``), bit for bit; numpy reference path to 1e-12."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import profile_sensor_stream as P
    from roadcalc_ros.core.method import estimate as E

    run = P.setup_run(P.REPO / "bags" / "ref_isoC_50kmh_10s", 1.2, 50, "ins")
    blocks = P.one_pass(run)
    monkeypatch.setattr(E.GuidanceTable, "references", lambda self: (self.pose, self.spin))
    calls = P.one_pass(run)
    for a, b in zip(blocks, calls):
        np.testing.assert_array_equal(a, b)
    assert blocks[0].shape == (4, 1200, 6) and np.isfinite(blocks[0]).all()
