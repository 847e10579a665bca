"""Tests of roadcalc_ros.core.metrics against hand-computed and analytic references.

Sources
-------
* ASTM E1049-85 (reapproved 2017), §5.4.4 "Rainflow Counting", Fig. 6: the load history
  A..I = [-2, 1, -3, 5, -1, 3, -4, 4, -2] gives (range, count) (3, 0.5), (4, 1.5),
  (6, 0.5), (8, 1.0), (9, 0.5).
* Discrete orthogonality of sampled sinusoids over whole periods (sum of sin^2 = N/2, cross
  sums zero) for the RMS error and correlation of noisy copies.
* Elementary properties: rainflow ranges scale with |a| under x -> a x, so the Basquin
  pseudo-damage ratio is |a|^k; a sine crosses every level inside its range once upwards
  per period.
"""

import math

import numpy as np
import pytest
import rainflow

from roadcalc_ros.core import metrics as m

# ASTM E1049-85 Fig. 6 (points A..I) and its rainflow count, §5.4.4.
ASTM_SERIES = [-2, 1, -3, 5, -1, 3, -4, 4, -2]
ASTM_CYCLES = [(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]


# ----------------------------------------------------------------------------- rainflow
def test_rainflow_astm_example():
    assert m.rainflow_cycles(ASTM_SERIES) == ASTM_CYCLES


def test_rainflow_astm_example_padded_with_zeros():
    # The same history with a leading and trailing 0. In rainflow >= 3 (and in ASTM
    # §5.4.4) the first and last samples are reversals, so 0 -> -2 and -2 -> 0 add two
    # half cycles of range 2 by hand: start 0, -2, 1: X = 3 >= Y = 2 and Y holds the start
    # -> half cycle of range 2; at the end the residue -2 -> 0 is another half cycle.
    # (rainflow 2.x ignored the end points by default and returned ASTM_CYCLES here.)
    padded = [0] + ASTM_SERIES + [0]
    assert m.rainflow_cycles(padded) == [(2.0, 1.0)] + ASTM_CYCLES


def test_rainflow_plateaus_and_numpy_input():
    # Repeated samples are not reversals (ASTM counts peaks and valleys only).
    doubled = np.repeat(np.asarray(ASTM_SERIES, dtype=float), 3)
    assert m.rainflow_cycles(doubled) == ASTM_CYCLES


def test_rainflow_matches_library_on_random_histories():
    # The numpy turning-point prefilter must not change what rainflow.count_cycles counts.
    rng = np.random.default_rng(12345)
    for _ in range(300):
        n = int(rng.integers(3, 80))
        x = np.round(rng.standard_normal(n) * 2.0)  # integers: many plateaus and ties
        expected = [(float(r), float(c)) for r, c in rainflow.count_cycles(x.tolist())
                    if r > 0]
        assert m.rainflow_cycles(x) == expected


def test_rainflow_trivial_histories():
    assert m.rainflow_cycles([]) == []
    assert m.rainflow_cycles([1.0]) == []
    assert m.rainflow_cycles([2.0, 2.0, 2.0]) == []
    # one monotone stroke = one half cycle of its range (ASTM §5.4.4 residue)
    assert m.rainflow_cycles([1.0, 4.0]) == [(3.0, 0.5)]
    assert m.rainflow_cycles([-5.0, -2.0, -1.0]) == [(4.0, 0.5)]


def test_pseudo_damage_astm_by_hand():
    # D = sum n_i S_i^5 = 0.5*3^5 + 1.5*4^5 + 0.5*6^5 + 1.0*8^5 + 0.5*9^5
    #   = 121.5 + 1536 + 3888 + 32768 + 29524.5 = 67838
    assert m.pseudo_damage(ASTM_SERIES, k=5.0) == pytest.approx(67838.0, rel=1e-15)
    # k = 3: 0.5*27 + 1.5*64 + 0.5*216 + 512 + 0.5*729 = 1094
    assert m.pseudo_damage(ASTM_SERIES, k=3) == pytest.approx(1094.0, rel=1e-15)
    # padded series adds 1.0 * 2^5 = 32
    assert m.pseudo_damage([0] + ASTM_SERIES + [0]) == pytest.approx(67870.0, rel=1e-15)
    assert m.pseudo_damage([3.0, 3.0, 3.0]) == 0.0


@pytest.mark.parametrize("a", [1.3, 0.5, -0.7, 2.0])
@pytest.mark.parametrize("k", [5.0, 3.5, 8.0])
def test_damage_ratio_of_scaled_signal(a, k):
    # Rainflow ranges scale with |a|, so D(a x) / D(x) = |a|^k exactly (up to round-off).
    t = np.arange(2000) * 1e-3
    x = np.sin(2 * np.pi * 3.0 * t) + 0.4 * np.sin(2 * np.pi * 11.3 * t + 0.3) + 7.0
    assert m.damage_ratio(x, a * x, k=k) == pytest.approx(abs(a) ** k, rel=1e-12)


def test_damage_ratio_no_overflow_for_large_loads():
    # S^k of 1e70 with k = 5 overflows float64; the ratio uses a common scale.
    x = 1e70 * np.asarray(ASTM_SERIES, dtype=float)
    assert m.damage_ratio(x, 2 * x, k=5.0) == pytest.approx(32.0, rel=1e-12)


# ----------------------------------------------------------------------------- RMS / correlation
def _orthogonal_pair(n=4000, dt=1e-3):
    # ref: 3 Hz, noise: 50 Hz, both whole periods over n*dt = 4 s.
    t = np.arange(n) * dt
    return np.sin(2 * np.pi * 3.0 * t), np.sin(2 * np.pi * 50.0 * t + 0.4)


def test_identical_signals():
    ref, _ = _orthogonal_pair()
    ref = ref + 0.2 * np.sin(2 * np.pi * 7.7 * np.arange(ref.size) * 1e-3)
    assert m.rms_error(ref, ref) == 0.0
    assert m.correlation(ref, ref) == pytest.approx(1.0, abs=1e-15)
    assert m.damage_ratio(ref, ref) == 1.0
    lag, rho = m.best_lag(ref, ref, 1e-3, 0.2)
    assert lag == 0.0 and rho == pytest.approx(1.0, abs=1e-12)
    lc = m.level_crossing_comparison(ref, ref)
    assert lc["max_log_ratio"] == 0.0 and lc["rms_log_ratio"] == 0.0


@pytest.mark.parametrize("a", [0.9, 1.25, -1.0, 3.0])
def test_rms_error_and_correlation_of_scaled_copy(a):
    # sim = a ref: RMS(sim - ref) / RMS(ref) = |a - 1|;  rho = sign(a)
    ref, _ = _orthogonal_pair()
    ref = ref + 2.0  # non-zero mean: RMS is about zero, Pearson about the mean
    sim = a * ref
    assert m.rms_error(ref, sim) == pytest.approx(abs(a - 1.0), rel=1e-13)
    assert m.correlation(ref, sim) == pytest.approx(math.copysign(1.0, a), abs=1e-14)
    # Pearson is invariant to an offset of sim
    assert m.correlation(ref, sim + 100.0) == pytest.approx(math.copysign(1.0, a), abs=1e-12)


@pytest.mark.parametrize("sigma", [0.05, 0.2, 1.0])
def test_rms_error_and_correlation_of_noisy_copy(sigma):
    # sim = ref + sigma e, e orthogonal to ref with RMS(e) = RMS(ref) = 1/sqrt(2):
    #   rms_error = sigma,  rho = 1 / sqrt(1 + sigma^2)
    ref, e = _orthogonal_pair()
    sim = ref + sigma * e
    assert m.rms_error(ref, sim) == pytest.approx(sigma, rel=1e-12)
    assert m.correlation(ref, sim) == pytest.approx(1.0 / math.sqrt(1.0 + sigma**2), rel=1e-12)


def test_correlation_of_constant_sim_is_zero():
    ref, _ = _orthogonal_pair()
    assert m.correlation(ref, np.full_like(ref, 3.0)) == 0.0


# ----------------------------------------------------------------------------- lag
def _smooth_signal(t):
    # incommensurate frequencies: a single clear correlation peak
    return (np.sin(2 * np.pi * 1.3 * t) + 0.6 * np.sin(2 * np.pi * 4.1 * t + 1.0)
            + 0.3 * np.sin(2 * np.pi * 9.7 * t + 2.0) + 500.0)


@pytest.mark.parametrize("shift", [0.025, -0.040, 0.0, 0.123])
def test_best_lag_of_shifted_signal(shift):
    dt = 1e-3
    t = np.arange(5000) * dt
    ref = _smooth_signal(t)
    sim = _smooth_signal(t - shift)  # sim delayed by `shift`
    lag, rho = m.best_lag(ref, sim, dt, 0.2)
    assert lag == pytest.approx(shift, abs=1e-12)
    assert rho == pytest.approx(1.0, abs=1e-9)


def test_best_lag_correlations_match_direct_pearson():
    # FFT/prefix-sum correlations equal np.corrcoef on the overlap at every lag.
    rng = np.random.default_rng(7)
    r = np.cumsum(rng.standard_normal(600)) + 1e3
    s = np.roll(r, 3) + 0.5 * rng.standard_normal(600)
    lags, rho = m._lagged_correlations(r, s, 40)
    for L, p in zip(lags, rho):
        a, b = (r[: r.size - L], s[L:]) if L >= 0 else (r[-L:], s[: s.size + L])
        assert p == pytest.approx(np.corrcoef(a, b)[0, 1], abs=1e-10)
    lag, p = m.best_lag(r, s, 0.01, 0.4)
    assert lag == pytest.approx(0.03, abs=1e-12)


def test_best_lag_limited_to_max_lag():
    dt = 1e-3
    t = np.arange(3000) * dt
    ref = _smooth_signal(t)
    sim = _smooth_signal(t - 0.05)
    lag, _ = m.best_lag(ref, sim, dt, 0.02)
    assert abs(lag) <= 0.02 + 1e-12
    lag0, rho0 = m.best_lag(ref, sim, dt, 0.0)
    assert lag0 == 0.0 and rho0 == pytest.approx(m.correlation(ref, sim), abs=1e-10)


# ----------------------------------------------------------------------------- level crossings
def test_level_crossings_of_sine():
    # A sin(2 pi f t + phi) over 10 whole periods: every level in (-A, A) is crossed
    # upwards exactly once per period, levels outside never.
    A, f, dt = 2.5, 2.0, 1e-3
    t = np.arange(5000) * dt
    x = A * np.sin(2 * np.pi * f * t + 0.1)
    levels = [-2.4, -1.0, 0.0, 0.77, 2.4, 2.6, -2.6]
    np.testing.assert_array_equal(m.level_crossings(x, levels), [10, 10, 10, 10, 10, 0, 0])


def test_level_crossings_definition_and_ties():
    # up-crossing of c: x[i] < c <= x[i+1]
    x = [0.0, 1.0, 0.0, 1.0, 1.0, 2.0, -1.0]
    np.testing.assert_array_equal(m.level_crossings(x, [0.0, 1.0, 1.5, 2.0, -2.0]),
                                  [0, 2, 1, 1, 0])
    rng = np.random.default_rng(3)
    y = np.round(rng.standard_normal(300) * 3)
    lv = np.arange(-8.0, 8.5, 0.5)
    brute = [sum(1 for a, b in zip(y[:-1], y[1:]) if a < c <= b) for c in lv]
    np.testing.assert_array_equal(m.level_crossings(y, lv), brute)


def test_level_crossing_comparison_of_doubled_frequency():
    # ref: N = 10 periods, sim: 2N = 20 periods of the same amplitude. Every level lies
    # strictly inside the common range, so N_ref = 10, N_sim = 20 everywhere and the
    # log-ratio is log10(21 / 11) at every level.
    t = np.arange(5000) * 1e-3
    ref = np.sin(2 * np.pi * 2.0 * t + 0.1)
    sim = np.sin(2 * np.pi * 4.0 * t + 0.1)
    res = m.level_crossing_comparison(ref, sim, n_levels=16)
    assert res["levels"].shape == (16,)
    np.testing.assert_array_equal(res["ref_counts"], 10)
    np.testing.assert_array_equal(res["sim_counts"], 20)
    assert res["max_log_ratio"] == pytest.approx(math.log10(21 / 11), rel=1e-14)
    assert res["rms_log_ratio"] == pytest.approx(math.log10(21 / 11), rel=1e-14)


# ----------------------------------------------------------------------------- compare_channels
def _drive(n=1500, dt=1e-3, wheels=m.WHEELS):
    t = np.arange(n) * dt
    ref = {}
    for i, w in enumerate(wheels):
        cols = [_smooth_signal(t + 0.1 * i + 0.37 * j) * (j + 1) for j in range(6)]
        ref[w] = np.stack(cols, axis=1)
    return ref


def test_compare_channels_identical_and_scaled():
    ref = _drive()
    res = m.compare_channels(ref, {w: v.copy() for w, v in ref.items()}, 1e-3)
    assert list(res) == list(m.WHEELS)
    for w in m.WHEELS:
        assert list(res[w]) == list(m.CHANNELS)
        for ch in m.CHANNELS:
            mt = res[w][ch]
            assert set(mt) == set(m.METRIC_KEYS)
            assert mt["rms_error"] == 0.0
            assert mt["correlation"] == pytest.approx(1.0, abs=1e-12)
            assert mt["lag"] == 0.0
            assert mt["damage_ratio"] == 1.0
            assert mt["level_crossing_error"] == 0.0
    # Fz of fr scaled by 1.2: rms_error 0.2, damage ratio 1.2^k (k = 4 here)
    sim = {w: v.copy() for w, v in ref.items()}
    sim["fr"][:, 2] *= 1.2
    res = m.compare_channels(ref, sim, 1e-3, k=4.0, max_lag=0.05)
    assert res["fr"]["Fz"]["rms_error"] == pytest.approx(0.2, rel=1e-12)
    assert res["fr"]["Fz"]["damage_ratio"] == pytest.approx(1.2**4, rel=1e-12)
    assert res["fr"]["Fy"]["rms_error"] == 0.0


def test_compare_channels_subset_and_degenerate_channel():
    ref = _drive(wheels=("rr", "fl"))
    ref["fl"][:, 5] = 0.0      # Mz identically zero: every metric undefined
    ref["rr"][:, 4] = 3.0      # My constant, non-zero: only rms_error defined
    sim = {w: v + 1.0 for w, v in ref.items()}
    res = m.compare_channels(ref, sim, 1e-3)
    assert list(res) == ["fl", "rr"]  # package wheel order
    assert all(math.isnan(v) for v in res["fl"]["Mz"].values())
    assert res["rr"]["My"]["rms_error"] == pytest.approx(1.0 / 3.0, rel=1e-12)
    assert math.isnan(res["rr"]["My"]["correlation"])
    table = m.format_table(res)
    assert "n/a" in table
    assert len(table.splitlines()) == 2 + 2 * 6


def test_format_table_layout():
    ref = _drive(wheels=("fl",))
    sim = {"fl": 1.1 * ref["fl"]}
    lines = m.format_table(m.compare_channels(ref, sim, 1e-3)).splitlines()
    assert lines[0].split() == ["wheel", "ch", "rms_err%", "corr", "lag_ms", "corr@lag",
                                "dmg_ratio", "lc_err"]
    assert len(lines) == 8
    fz = lines[2 + 2].split()
    assert fz[:2] == ["fl", "Fz"] and fz[2] == "10.00"  # 10 % error


# ----------------------------------------------------------------------------- bad input
def test_bad_input_signals():
    x = np.arange(10.0)
    with pytest.raises(ValueError, match="sim: length 9 differs from ref length 10"):
        m.rms_error(x, x[:-1])
    with pytest.raises(ValueError, match="sim: length"):
        m.correlation(x, x[:-1])
    with pytest.raises(ValueError, match="sim: length"):
        m.best_lag(x, x[:-1], 1e-3, 0.1)
    bad = x.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="ref: non-finite value nan at index 4"):
        m.rms_error(bad, x)
    with pytest.raises(ValueError, match="sim: non-finite value nan at index 4"):
        m.correlation(x, bad)
    with pytest.raises(ValueError, match="x: non-finite value inf at index 0"):
        m.rainflow_cycles([np.inf, 1.0])
    with pytest.raises(ValueError, match="ref: non-finite"):
        m.damage_ratio(bad, x)
    with pytest.raises(ValueError, match="levels: non-finite value nan at index 1"):
        m.level_crossings(x, [0.0, np.nan])
    with pytest.raises(ValueError, match=r"x: expected a 1-D array, got shape \(2, 5\)"):
        m.pseudo_damage(x.reshape(2, 5))


def test_bad_input_degenerate_reference():
    x = np.sin(np.arange(50.0))
    with pytest.raises(ValueError, match="ref: RMS is zero"):
        m.rms_error(np.zeros(50), x)
    with pytest.raises(ValueError, match="ref: constant signal"):
        m.correlation(np.full(50, 2.0), x)
    with pytest.raises(ValueError, match="ref: constant signal"):
        m.best_lag(np.full(50, 2.0), x, 1e-3, 0.01)
    with pytest.raises(ValueError, match="ref: constant signal, pseudo-damage is zero"):
        m.damage_ratio(np.full(50, 2.0), x)
    with pytest.raises(ValueError, match="ref: constant signal"):
        m.level_crossing_comparison(np.ones(50), x)


@pytest.mark.parametrize("k", [0.0, -5.0, np.nan, np.inf, "5", True])
def test_bad_input_k(k):
    x = np.sin(np.arange(50.0))
    with pytest.raises(ValueError, match="k: "):
        m.pseudo_damage(x, k=k)
    with pytest.raises(ValueError, match="k: "):
        m.damage_ratio(x, x, k=k)
    with pytest.raises(ValueError, match="k: "):
        m.compare_channels({"fl": np.ones((5, 6))}, {"fl": np.ones((5, 6))}, 1e-3, k=k)


def test_bad_input_scalars():
    x = np.sin(np.arange(50.0))
    with pytest.raises(ValueError, match="sample_period: must be finite and > 0"):
        m.best_lag(x, x, 0.0, 0.1)
    with pytest.raises(ValueError, match="max_lag: must be finite and >= 0"):
        m.best_lag(x, x, 1e-3, -0.1)
    with pytest.raises(ValueError, match="n_levels: must be >= 1"):
        m.level_crossing_comparison(x, x, n_levels=0)
    with pytest.raises(ValueError, match="n_levels: expected an integer"):
        m.level_crossing_comparison(x, x, n_levels=2.5)
    with pytest.raises(ValueError, match="sample_period"):
        m.compare_channels({"fl": np.ones((5, 6))}, {"fl": np.ones((5, 6))}, -1e-3)
    with pytest.raises(ValueError, match="max_lag"):
        m.compare_channels({"fl": np.ones((5, 6))}, {"fl": np.ones((5, 6))}, 1e-3,
                           max_lag=np.nan)


def test_bad_input_compare_channels():
    ref = _drive(n=50)
    ok = {w: v.copy() for w, v in ref.items()}
    with pytest.raises(ValueError, match=r"ref\['xx'\]: unknown wheel"):
        m.compare_channels({**ref, "xx": ref["fl"]}, ok, 1e-3)
    with pytest.raises(ValueError, match="sim: wheel 'rl' of ref is missing"):
        m.compare_channels(ref, {w: v for w, v in ok.items() if w != "rl"}, 1e-3)
    with pytest.raises(ValueError, match=r"sim\['fl'\]: wheel not present in ref"):
        m.compare_channels({"fr": ref["fr"]}, {"fr": ok["fr"], "fl": ok["fl"]}, 1e-3)
    with pytest.raises(ValueError, match=r"sim\['fr'\]: shape \(49, 6\) differs"):
        m.compare_channels(ref, {**ok, "fr": ok["fr"][:-1]}, 1e-3)
    with pytest.raises(ValueError, match=r"ref\['rr'\]: expected shape \(n, 6\), got \(50, 5\)"):
        m.compare_channels({**ref, "rr": ref["rr"][:, :5]}, ok, 1e-3)
    bad = {w: v.copy() for w, v in ok.items()}
    bad["rl"][17, 3] = np.nan
    with pytest.raises(ValueError,
                       match=r"sim\['rl'\]: non-finite value nan at sample 17, channel 3 \(Mx\)"):
        m.compare_channels(ref, bad, 1e-3)
    with pytest.raises(ValueError, match="ref: expected a dict"):
        m.compare_channels(ref["fl"], ok, 1e-3)
    with pytest.raises(ValueError, match="ref: no wheels"):
        m.compare_channels({}, ok, 1e-3)


def test_rainflow_cycles_cache_gives_the_library_count():
    """rainflow_cycles keeps recent counts by content (a study counts each measured signal many
    times): a repeated signal gives the library's count again, a changed sample a new count,
    and a caller mutating the returned list does not change the next answer."""
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.standard_normal(2000))
    want = [(float(r), float(c)) for r, c in rainflow.count_cycles(m._reversal_points(x).tolist())
            if r > 0.0]
    first = m.rainflow_cycles(x)
    assert first == want
    first.clear()
    assert m.rainflow_cycles(x.copy()) == want
    y = x.copy()
    y[1000] += 50.0
    assert m.rainflow_cycles(y) != want
    assert m.rainflow_cycles(x) == want
