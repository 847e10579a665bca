"""Durability and signal metrics comparing a reference and a simulated spindle load.

Used by ``roadcalc compare`` and ``roadcalc study`` (paper §3.3: the spindle loads of a
vehicle variant driven by the virtual road profiles are compared with a virtual measurement
of that variant). Per channel:

* relative RMS error ``RMS(sim - ref) / RMS(ref)``,
* Pearson correlation coefficient and the time lag of best correlation,
* rainflow pseudo-damage ratio ``D(sim) / D(ref)`` with ``D = sum_i n_i S_i^k``
  (ASTM E1049-85 rainflow counting as the ``rainflow`` library counts, compiled by
  ``core.kernels.cycles`` or by the library itself with ``ROADCALC_KERNELS=numpy``; Basquin
  exponent ``k``),
* a level-crossing comparison (largest log-ratio of the up-crossing spectra).

numpy/scipy (plus the pure-Python ``rainflow`` library, and its numba copy when compiled);
no ROS, no files.

References
----------
.. [1] ASTM E1049-85 (reapproved 2017), "Standard Practices for Cycle Counting in Fatigue
   Analysis", §5.4.4 (rainflow counting), Fig. 6 (example).
.. [2] M. Burger, "Calculating road input data for vehicle simulation", Multibody Syst. Dyn.
   (2013), §3.3.
.. [3] M. Köhler, S. Jenne, K. Pötter, H. Zenner, "Load Assumption for Fatigue Design of
   Structures and Components", Springer (2017) (level crossing, pseudo-damage).
"""

from __future__ import annotations

import collections
import hashlib
import math
import threading
from numbers import Real

import numpy as np
import rainflow

__all__ = [
    "WHEELS",
    "CHANNELS",
    "rms_error",
    "correlation",
    "best_lag",
    "rainflow_cycles",
    "pseudo_damage",
    "damage_ratio",
    "level_crossings",
    "level_crossing_comparison",
    "compare_channels",
    "format_table",
]

#: Wheel order of the whole package (DESIGN.md).
WHEELS = ("fl", "fr", "rl", "rr")
#: Names of the six spindle-load channels, in the 6-vector order [x, y, z, rx, ry, rz].
CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

#: Keys of the per-channel metrics dict returned by :func:`compare_channels`.
METRIC_KEYS = (
    "rms_error",
    "correlation",
    "lag",
    "lag_correlation",
    "damage_ratio",
    "level_crossing_error",
)


# --------------------------------------------------------------------------- validation
def _as_signal(x, name, min_len=1):
    """Return ``x`` as a finite 1-D float array or raise ValueError naming ``name``."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: cannot be converted to a float array") from None
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    if a.size < min_len:
        raise ValueError(f"{name}: needs at least {min_len} samples, got {a.size}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{name}: non-finite value {float(a[bad[0]])!r} at index {bad[0]}")
    return a


def _as_pair(ref, sim, min_len=1):
    """Validate two signals of equal length."""
    r = _as_signal(ref, "ref", min_len)
    s = _as_signal(sim, "sim", min_len)
    if r.shape != s.shape:
        raise ValueError(f"sim: length {s.size} differs from ref length {r.size}")
    return r, s


def _positive(value, name):
    """Return ``value`` as a finite float > 0 or raise ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.number)):
        raise ValueError(f"{name}: expected a real number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
    return v


def _nonnegative(value, name):
    """Return ``value`` as a finite float >= 0 or raise ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.number)):
        raise ValueError(f"{name}: expected a real number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name}: must be finite and >= 0, got {value!r}")
    return v


# --------------------------------------------------------------------------- time domain
def rms_error(ref, sim):
    """Relative RMS error ``RMS(sim - ref) / RMS(ref)``.

    Parameters
    ----------
    ref, sim : array_like, shape (n,)
        Reference (measured) and simulated signal, same length and unit.

    Returns
    -------
    float
        Dimensionless; 0 for identical signals, ``|a - 1|`` for ``sim = a * ref``.

    Raises
    ------
    ValueError
        Length mismatch, non-finite values, or ``RMS(ref) == 0``.
    """
    return _rms_error(*_as_pair(ref, sim))


def _rms_error(r, s):
    """:func:`rms_error` of validated signals."""
    # RMS(x) = sqrt(mean(x^2)); the ratio is computed with a common scale so that
    # squaring cannot overflow or underflow.
    scale = float(np.max(np.abs(r)))
    if scale == 0.0:
        raise ValueError("ref: RMS is zero, relative error undefined")
    rms_ref = math.sqrt(float(np.mean((r / scale) ** 2)))
    rms_diff = math.sqrt(float(np.mean(((s - r) / scale) ** 2)))
    return rms_diff / rms_ref


def correlation(ref, sim):
    """Pearson correlation coefficient of two signals.

    Parameters
    ----------
    ref, sim : array_like, shape (n,)
        Signals of equal length, ``n >= 2``.

    Returns
    -------
    float
        In [-1, 1]. Defined as 0.0 when ``sim`` is constant (its covariance with ``ref``
        is zero).

    Raises
    ------
    ValueError
        Length mismatch, non-finite values, fewer than 2 samples, or constant ``ref``.
    """
    return _correlation(*_as_pair(ref, sim, min_len=2))


def _correlation(r, s):
    """:func:`correlation` of validated signals."""
    # rho = sum(r' s') / sqrt(sum(r'^2) sum(s'^2)),  r' = r - mean(r), s' = s - mean(s)
    rc = r - r.mean()
    sc = s - s.mean()
    nr = float(np.linalg.norm(rc))
    if nr == 0.0:
        raise ValueError("ref: constant signal, correlation undefined")
    ns = float(np.linalg.norm(sc))
    if ns == 0.0:
        return 0.0
    rho = float(np.dot(rc / nr, sc / ns))
    return min(1.0, max(-1.0, rho))


def _fft_chosen(n1, n2):
    """True where ``scipy.signal.choose_conv_method`` (scipy 1.17, ``_fftconv_faster``: its
    operation counts and constants for 1-D 'full') takes the FFT by a factor of 2 or more."""
    N = n1 + n2 - 1
    fft_ops = 3 * N * np.log(N)
    return 2.0 * (1.7649070e-9 * fft_ops) < 2.1414831e-10 * (n1 * n2) + (-1e-3)


def _correlate_full(s, r):
    """``scipy.signal.correlate(s, r, mode="full", method="auto")`` of two 1-D float64 arrays,
    bit for bit (``test_study_speed``).  Where scipy takes the FFT with margin (signals longer
    than ~3000 samples) its ``fftconvolve`` operations are repeated with ``scipy.fft`` (r
    reversed; ``rfftn`` of both at ``next_fast_len(n1 + n2 - 1, True)``, product, ``irfftn``,
    cut to ``n1 + n2 - 1``): importing ``scipy.signal`` (and ``scipy.stats`` with it) took
    ~0.6 s of ``roadcalc study`` (issue 12).  Otherwise scipy.signal's own ``correlate``."""
    n1, n2 = s.size, r.size
    if not (s.dtype == r.dtype == np.float64 and s.ndim == r.ndim == 1 and n1 > 1 and n2 > 1
            and _fft_chosen(n1, n2)):
        from scipy.signal import correlate
        return correlate(s, r, mode="full", method="auto")
    from scipy import fft as sp_fft
    shape = n1 + n2 - 1
    fshape = [sp_fft.next_fast_len(shape, True)]
    sp1 = sp_fft.rfftn(s, fshape, axes=[0])
    sp2 = sp_fft.rfftn(r[::-1], fshape, axes=[0])
    ret = sp_fft.irfftn(sp1 * sp2, fshape, axes=[0])
    return ret[:shape].copy()


def _lagged_correlations(r, s, max_lag_samples):
    """Pearson correlation of ``r[i]`` with ``s[i + L]`` on the overlap, for each lag L.

    Parameters
    ----------
    r, s : ndarray, shape (n,)
    max_lag_samples : int
        Lags ``L = -m..m`` are evaluated, ``m = max_lag_samples < n - 1``.

    Returns
    -------
    lags : ndarray of int, shape (2m+1,)
    rho : ndarray, shape (2m+1,)
        Correlation at each lag; NaN where a segment is constant.
    """
    n = r.size
    m = max_lag_samples
    # Remove the global means first: the sums below then carry only the fluctuation
    # (loads like Fz have a large static part that would cancel badly).
    r = r - r.mean()
    s = s - s.mean()
    # Sum of products for every lag, c[L] = sum_i r[i] s[i+L] (FFT-based, O(n log n)).
    full = _correlate_full(s, r)  # index n-1 <-> L = 0
    lags = np.arange(-m, m + 1)
    sxy = full[n - 1 + lags]
    # Prefix sums give the sums of each overlap segment:
    #   L >= 0: r[0:n-L] with s[L:n];  L < 0: r[-L:n] with s[0:n+L].
    def seg_sums(x):
        c1 = np.concatenate(([0.0], np.cumsum(x)))
        c2 = np.concatenate(([0.0], np.cumsum(x * x)))
        return c1, c2

    r1, r2 = seg_sums(r)
    s1, s2 = seg_sums(s)
    cnt = n - np.abs(lags)
    r_lo = np.where(lags >= 0, 0, -lags)
    r_hi = r_lo + cnt
    s_lo = np.where(lags >= 0, lags, 0)
    s_hi = s_lo + cnt
    sr, srr = r1[r_hi] - r1[r_lo], r2[r_hi] - r2[r_lo]
    ss, sss = s1[s_hi] - s1[s_lo], s2[s_hi] - s2[s_lo]
    # rho = (Sxy - Sx Sy / N) / sqrt((Sxx - Sx^2/N) (Syy - Sy^2/N)) on each overlap
    cov = sxy - sr * ss / cnt
    var_r = np.maximum(srr - sr * sr / cnt, 0.0)
    var_s = np.maximum(sss - ss * ss / cnt, 0.0)
    den = np.sqrt(var_r * var_s)
    # Relative floor against round-off in the prefix-sum differences.
    tiny = 1e-12 * max(float(r2[-1]), float(s2[-1]), np.finfo(float).tiny)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(
            (var_r > tiny) & (var_s > tiny), cov / np.where(den > 0, den, 1.0), np.nan
        )
    return lags, np.clip(rho, -1.0, 1.0)


def best_lag(ref, sim, sample_period, max_lag):
    """Time lag of best correlation between ``ref`` and ``sim``.

    For each integer lag ``L`` with ``|L| * sample_period <= max_lag`` the Pearson
    correlation of ``ref[i]`` with ``sim[i + L]`` is computed on the overlapping samples;
    the lag of the largest correlation is returned. A positive lag means ``sim`` is
    delayed with respect to ``ref``: ``sim(t) ~ ref(t - lag)``. The resolution is one
    sample period. The lag range is limited to ``n // 2`` samples so that at least half of
    the samples overlap.

    Parameters
    ----------
    ref, sim : array_like, shape (n,)
        Signals of equal length, ``n >= 2``.
    sample_period : float
        Sample period [s], > 0.
    max_lag : float
        Largest lag searched [s], >= 0.

    Returns
    -------
    lag : float
        Lag of best correlation [s]; ties resolve to the smallest ``|lag|``.
    correlation_at_lag : float
        Pearson correlation at that lag.

    Raises
    ------
    ValueError
        Length mismatch, non-finite values, ``sample_period <= 0``, ``max_lag < 0``, or
        constant ``ref``.
    """
    r, s = _as_pair(ref, sim, min_len=2)
    return _best_lag(r, s, _positive(sample_period, "sample_period"),
                     _nonnegative(max_lag, "max_lag"))


def _best_lag(r, s, dt, lag_max):
    """:func:`best_lag` of validated signals and arguments."""
    if np.ptp(r) == 0.0:
        raise ValueError("ref: constant signal, correlation undefined")
    if np.ptp(s) == 0.0:
        return 0.0, 0.0
    n = r.size
    m = min(int(math.floor(lag_max / dt + 1e-9)), n // 2)
    lags, rho = _lagged_correlations(r, s, m)
    if not np.any(np.isfinite(rho)):
        return 0.0, _correlation(r, s)
    rho_f = np.where(np.isfinite(rho), rho, -np.inf)
    best = float(np.max(rho_f))
    # Ties (within round-off) go to the smallest |lag|.
    cand = np.flatnonzero(rho_f >= best - 1e-12)
    i = cand[np.argmin(np.abs(lags[cand]))]
    return float(lags[i]) * dt, float(rho[i])


# --------------------------------------------------------------------------- rainflow
def _reversal_points(x):
    """Turning points of ``x`` as the ``rainflow`` library defines them.

    The library's ``reversals()`` drops repeated values, keeps the first and last sample
    and every sample where the slope changes sign. Doing this here with numpy gives the
    same sequence of values (not indices) and spares the pure-Python loop most samples;
    ``rainflow.count_cycles`` applied to it counts exactly the same cycles.
    """
    if x.size < 3:
        return x
    keep = np.concatenate(([True], x[1:] != x[:-1]))
    y = x[keep]
    if y.size < 3:
        return y
    d = np.diff(y)
    turn = d[:-1] * d[1:] < 0  # slope changes sign at y[1:-1]
    return np.concatenate((y[:1], y[1:-1][turn], y[-1:]))


def rainflow_cycles(x):
    """Rainflow cycle count of a load history (ASTM E1049-85, §5.4.4).

    Counting is done by ``rainflow.count_cycles`` (library ``rainflow`` 3.2), fed with the
    turning points of ``x``, or by its compiled copy (``core.kernels.cycles``: the same cycles
    bit for bit; the default, ``ROADCALC_KERNELS=numpy`` selects the library).

    Parameters
    ----------
    x : array_like, shape (n,)
        Load history, finite.

    Returns
    -------
    list of (float, float)
        ``(range, count)`` pairs sorted by range; ``count`` is 0.5 per half cycle and 1.0
        per full cycle, summed over equal ranges. Empty for fewer than 2 samples or a
        constant signal.

    Raises
    ------
    ValueError
        ``x`` is not a finite 1-D array.

    Examples
    --------
    The example of ASTM E1049-85 Fig. 6 (points A..I):

    >>> rainflow_cycles([-2, 1, -3, 5, -1, 3, -4, 4, -2])
    [(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]
    """
    a = _as_signal(x, "x", min_len=0)
    if a.size < 2:
        return []
    return [(rng, cnt) for rng, cnt in _cycles_array(a).tolist()]


def _cycles_array(a):
    """:func:`rainflow_cycles` of the finite 1-D float array ``a`` (``a.size >= 2``) as a
    read-only (m, 2) array ``[range, count]`` (m may be 0), cached by content."""
    key = (a.size, hashlib.blake2b(np.ascontiguousarray(a).tobytes(), digest_size=16).digest())
    with _CYCLES_LOCK:
        hit = _CYCLES.get(key)
        if hit is not None:
            _CYCLES.move_to_end(key)
            return hit
    out = _count(a)
    out.flags.writeable = False
    with _CYCLES_LOCK:
        _CYCLES[key] = out
        while len(_CYCLES) > _CYCLES_KEEP:
            _CYCLES.popitem(last=False)
    return out


#: cycles of the last signals counted, by content (issue 12: a study counts each measured
#: signal once per surrogate and for the baseline; the counting is the library's, compiled)
_CYCLES: "collections.OrderedDict" = collections.OrderedDict()
_CYCLES_KEEP = 512
_CYCLES_LOCK = threading.Lock()


def _count(a):
    """The (m, 2) ``[range, count]`` of the finite float array ``a`` (``a.size >= 2``):
    ``rainflow.count_cycles`` of its turning points (the reference, numpy mode) or the compiled
    copy of the library's counting (``core.kernels.cycles``, the same cycles bit for bit)."""
    from roadcalc_ros.core import kernels
    km = kernels.ready("cycles")
    if km is None:
        return np.array(_count_library(a), dtype=float).reshape(-1, 2)
    # the turning points as _reversal_points gives them (rainflow.reversals' values; a
    # 2-sample series is its own), then the library's extract_cycles + count_cycles on them
    pts = a if a.size < 3 else km.reversal_values(a)
    if pts.size == 2:
        rng = abs(float(pts[1]) - float(pts[0]))
        return np.array([[rng, 0.5]]) if rng > 0.0 else np.empty((0, 2))
    out = km.count(pts)
    return out[out[:, 0] > 0.0] if out.size else out


def _count_library(a):
    pts = _reversal_points(a).tolist()
    if len(pts) == 2:
        # One monotone stroke is one half cycle (ASTM §5.4.4, residue); rainflow 3.2's
        # reversals() drops the last point of a 2-point series, so count it here.
        rng = abs(pts[1] - pts[0])
        return [(float(rng), 0.5)] if rng > 0.0 else []
    return [(float(rng), float(cnt)) for rng, cnt in rainflow.count_cycles(pts)
            if rng > 0.0]


def _check_k(k):
    return _positive(k, "k")


def _damage_sum(cycles, k, scale):
    """``sum_i n_i (S_i / scale)^k`` for ``cycles = [(S_i, n_i)]`` (or its (m, 2) array)."""
    arr = np.asarray(cycles, dtype=float)
    if arr.size == 0:
        return 0.0
    return float(np.sum(arr[:, 1] * (arr[:, 0] / scale) ** k))


def pseudo_damage(x, k=5.0):
    """Rainflow pseudo-damage ``D = sum_i n_i S_i^k`` (Basquin exponent ``k``).

    Only ratios of pseudo-damages are meaningful (the S-N curve's constant is left out).

    Parameters
    ----------
    x : array_like, shape (n,)
        Load history.
    k : float, optional
        Basquin (S-N curve) exponent, > 0. Default 5 (a common value for welded steel
        and chassis parts).

    Returns
    -------
    float
        Pseudo-damage in (unit of x)^k; 0 for a constant signal.

    Raises
    ------
    ValueError
        Bad ``x`` or ``k <= 0``.
    """
    kk = _check_k(k)
    return _damage_sum(rainflow_cycles(x), kk, 1.0)


def damage_ratio(ref, sim, k=5.0):
    """Pseudo-damage ratio ``D(sim) / D(ref)``.

    Parameters
    ----------
    ref, sim : array_like, shape (n,)
        Reference and simulated load history (lengths may differ but are normally equal).
    k : float, optional
        Basquin exponent, > 0. Default 5.

    Returns
    -------
    float
        1 for identical signals, ``|a|^k`` for ``sim = a * ref``.

    Raises
    ------
    ValueError
        Bad signals, ``k <= 0``, or ``ref`` without any cycle (``D(ref) == 0``).
    """
    kk = _check_k(k)
    return _damage_ratio(_as_signal(ref, "ref"), _as_signal(sim, "sim"), kk)


def _damage_ratio(r, s, k):
    """:func:`damage_ratio` of validated signals (finite 1-D float arrays) and exponent."""
    cr = _cycles_array(r) if r.size >= 2 else np.empty((0, 2))
    if cr.size == 0:
        raise ValueError("ref: constant signal, pseudo-damage is zero, ratio undefined")
    cs = _cycles_array(s) if s.size >= 2 else np.empty((0, 2))
    # Both sums use the reference's largest range as unit, so S^k cannot overflow.
    scale = float(cr[:, 0].max())
    return _damage_sum(cs, k, scale) / _damage_sum(cr, k, scale)


# --------------------------------------------------------------------------- level crossings
def level_crossings(x, levels):
    """Number of up-crossings of each level.

    An up-crossing of level ``c`` is a pair of consecutive samples with
    ``x[i] < c <= x[i+1]``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Signal.
    levels : array_like, shape (m,)
        Levels, finite (any order).

    Returns
    -------
    ndarray of int, shape (m,)
        Up-crossing count per level.

    Raises
    ------
    ValueError
        Non-finite ``x`` or ``levels``, or not 1-D.
    """
    a = _as_signal(x, "x", min_len=0)
    lv = _as_signal(np.atleast_1d(np.asarray(levels, dtype=float))
                    if np.ndim(levels) == 0 else levels, "levels", min_len=0)
    return _level_crossings(a, lv)


def _level_crossings(a, lv):
    """:func:`level_crossings` of a validated signal and levels."""
    if a.size < 2 or lv.size == 0:
        return np.zeros(lv.size, dtype=np.int64)
    lo, hi = a[:-1], a[1:]
    up = hi > lo
    lo, hi = lo[up], hi[up]
    # Level c is crossed upwards in step i iff lo_i < c <= hi_i:
    # count = #{lo < c} - #{hi < c}  (every hi >= its lo, so the second set is a subset).
    lo_s = np.sort(lo)
    hi_s = np.sort(hi)
    n_lo = np.searchsorted(lo_s, lv, side="left")
    n_hi = np.searchsorted(hi_s, lv, side="left")
    return (n_lo - n_hi).astype(np.int64)


def level_crossing_comparison(ref, sim, n_levels=32):
    """Compare the level-crossing spectra of ``ref`` and ``sim``.

    The levels are ``n_levels`` equally spaced values strictly inside the joint range
    ``[min(ref, sim), max(ref, sim)]`` (end points excluded). At each level the
    up-crossing counts are compared in decades as
    ``log10((N_sim + 1) / (N_ref + 1))`` (the ``+1`` keeps levels that one signal never
    reaches finite).

    Parameters
    ----------
    ref, sim : array_like, shape (n,)
        Reference and simulated signal.
    n_levels : int, optional
        Number of levels, >= 1. Default 32.

    Returns
    -------
    dict
        ``levels`` (ndarray (n_levels,)), ``ref_counts``, ``sim_counts`` (int arrays),
        ``log_ratio`` (ndarray), ``max_log_ratio`` (float, max ``|log_ratio|``, 0 for
        identical spectra), ``rms_log_ratio`` (float).

    Raises
    ------
    ValueError
        Bad signals, ``n_levels < 1``, or constant ``ref``.
    """
    r = _as_signal(ref, "ref", min_len=2)
    s = _as_signal(sim, "sim", min_len=2)
    if isinstance(n_levels, bool) or not isinstance(n_levels, (int, np.integer)):
        raise ValueError(f"n_levels: expected an integer, got {n_levels!r}")
    if n_levels < 1:
        raise ValueError(f"n_levels: must be >= 1, got {n_levels}")
    if np.ptp(r) == 0.0:
        raise ValueError("ref: constant signal, level-crossing spectrum empty")
    return _level_crossing_comparison(r, s, int(n_levels))


def _level_crossing_comparison(r, s, n_levels):
    """:func:`level_crossing_comparison` of validated signals (``ref`` not constant)."""
    lo = min(float(r.min()), float(s.min()))
    hi = max(float(r.max()), float(s.max()))
    levels = np.linspace(lo, hi, int(n_levels) + 2)[1:-1]
    nr = _level_crossings(r, levels)
    ns = _level_crossings(s, levels)
    # log-ratio of the spectra in decades
    lr = np.log10((ns + 1.0) / (nr + 1.0))
    return {
        "levels": levels,
        "ref_counts": nr,
        "sim_counts": ns,
        "log_ratio": lr,
        "max_log_ratio": float(np.max(np.abs(lr))),
        "rms_log_ratio": float(np.sqrt(np.mean(lr * lr))),
    }


# --------------------------------------------------------------------------- per drive
def _wheel_arrays(d, name):
    """Validate a ``{wheel: (n, 6)}`` dict; return ``{wheel: array}`` in wheel order."""
    if not isinstance(d, dict):
        raise ValueError(f"{name}: expected a dict wheel -> (n, 6) array, got {type(d).__name__}")
    if not d:
        raise ValueError(f"{name}: no wheels")
    for key in d:
        if key not in WHEELS:
            raise ValueError(f"{name}[{key!r}]: unknown wheel, expected one of {WHEELS}")
    out = {}
    for w in WHEELS:
        if w not in d:
            continue
        try:
            a = np.asarray(d[w], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{w!r}]: cannot be converted to a float array") from None
        if a.ndim != 2 or a.shape[1] != 6:
            raise ValueError(f"{name}[{w!r}]: expected shape (n, 6), got {a.shape}")
        if a.shape[0] < 2:
            raise ValueError(f"{name}[{w!r}]: needs at least 2 samples, got {a.shape[0]}")
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            i, j = bad[0]
            raise ValueError(
                f"{name}[{w!r}]: non-finite value {float(a[i, j])!r} at sample {i}, "
                f"channel {j} ({CHANNELS[j]})"
            )
        out[w] = a
    return out


def _channel_metrics(r, s, dt, k, max_lag, n_levels):
    """Metrics dict of one channel; NaN where the reference makes a metric undefined."""
    nan = float("nan")
    m = dict.fromkeys(METRIC_KEYS, nan)
    # r, s: validated by compare_channels (finite, equal length >= 2); dt, k, max_lag, n_levels
    # checked there too, so the metrics' own checks are left out (the same arithmetic)
    if np.any(r != 0.0):
        m["rms_error"] = _rms_error(r, s)
    if np.ptp(r) > 0.0:
        m["correlation"] = _correlation(r, s)
        m["lag"], m["lag_correlation"] = _best_lag(r, s, dt, max_lag)
        m["damage_ratio"] = _damage_ratio(r, s, k)
        m["level_crossing_error"] = _level_crossing_comparison(r, s, n_levels)["max_log_ratio"]
    return m


def compare_channels(ref, sim, sample_period, *, k=5.0, max_lag=0.2, n_levels=32):
    """All metrics for every wheel and spindle-load channel of a drive.

    Parameters
    ----------
    ref, sim : dict of str to array_like, shape (n, 6)
        Spindle loads per wheel (keys among ``fl, fr, rl, rr``; ``sim`` must have the same
        keys as ``ref``), columns ``[Fx, Fy, Fz, Mx, My, Mz]`` in N and N m, sampled at the
        same instants.
    sample_period : float
        Sample period [s], > 0.
    k : float, optional
        Basquin exponent of the pseudo-damage, > 0. Default 5.
    max_lag : float, optional
        Largest lag searched for the best correlation [s], >= 0. Default 0.2.
    n_levels : int, optional
        Number of levels of the level-crossing comparison. Default 32.

    Returns
    -------
    dict
        ``{wheel: {channel: metrics}}`` in wheel and channel order, ``channel`` in
        ``Fx, Fy, Fz, Mx, My, Mz``; ``metrics`` has the float entries ``rms_error``,
        ``correlation``, ``lag`` [s], ``lag_correlation``, ``damage_ratio``,
        ``level_crossing_error`` (see the functions of the same name). A reference
        channel that is identically zero gives NaN for all entries; a constant
        non-zero one NaN for all but ``rms_error``.

    Raises
    ------
    ValueError
        Missing or unknown wheel, wrong shape, length mismatch, non-finite value (the
        message names wheel, sample and channel), or a bad scalar argument.
    """
    dt = _positive(sample_period, "sample_period")
    kk = _positive(k, "k")
    lag = _nonnegative(max_lag, "max_lag")
    if isinstance(n_levels, bool) or not isinstance(n_levels, (int, np.integer)) \
            or n_levels < 1:
        raise ValueError(f"n_levels: must be an integer >= 1, got {n_levels!r}")
    r = _wheel_arrays(ref, "ref")
    s = _wheel_arrays(sim, "sim")
    missing = [w for w in r if w not in s]
    if missing:
        raise ValueError(f"sim: wheel {missing[0]!r} of ref is missing")
    extra = [w for w in s if w not in r]
    if extra:
        raise ValueError(f"sim[{extra[0]!r}]: wheel not present in ref")
    out = {}
    for w in r:
        if s[w].shape != r[w].shape:
            raise ValueError(
                f"sim[{w!r}]: shape {s[w].shape} differs from ref[{w!r}] shape {r[w].shape}"
            )
        out[w] = {
            ch: _channel_metrics(r[w][:, j], s[w][:, j], dt, kk, lag, int(n_levels))
            for j, ch in enumerate(CHANNELS)
        }
    return out


def _fmt(v, spec):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def format_table(result):
    """Plain-text table of a :func:`compare_channels` result.

    Parameters
    ----------
    result : dict
        ``{wheel: {channel: metrics}}`` as returned by :func:`compare_channels`.

    Returns
    -------
    str
        One header line, a rule, one line per wheel and channel; columns: relative RMS
        error [%], correlation, lag [ms], correlation at lag, damage ratio, level-crossing
        error [decades]. Undefined values print as ``n/a``.
    """
    if not isinstance(result, dict):
        raise ValueError(f"result: expected a dict, got {type(result).__name__}")
    head = (f"{'wheel':<5} {'ch':<3} {'rms_err%':>9} {'corr':>7} {'lag_ms':>7} "
            f"{'corr@lag':>8} {'dmg_ratio':>10} {'lc_err':>7}")
    lines = [head, "-" * len(head)]
    for w, chans in result.items():
        if not isinstance(chans, dict):
            raise ValueError(f"result[{w!r}]: expected a dict channel -> metrics")
        for ch, m in chans.items():
            try:
                rms = m["rms_error"]
                cells = [
                    _fmt(None if rms is None else 100.0 * rms, "9.2f"),
                    _fmt(m["correlation"], "7.4f"),
                    _fmt(None if m["lag"] is None else 1e3 * m["lag"], "7.1f"),
                    _fmt(m["lag_correlation"], "8.4f"),
                    _fmt(m["damage_ratio"], "10.4g"),
                    _fmt(m["level_crossing_error"], "7.3f"),
                ]
            except (KeyError, TypeError) as exc:
                raise ValueError(f"result[{w!r}][{ch!r}]: missing metric {exc}") from None
            widths = (9, 7, 7, 8, 10, 7)
            lines.append(f"{w:<5} {ch:<3} " + " ".join(c.rjust(wd) for c, wd in zip(cells, widths)))
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ band-limited errors (issue 9)
def band_filter(x, sample_period, band=(0.5, 50.0), order=4):
    """Zero-phase Butterworth band-pass (second-order sections, forward-backward) along the last
    axis: the load-relevant band of a signal, without the road's long wavelengths."""
    from scipy.signal import butter, sosfiltfilt
    lo, hi = (float(b) for b in band)
    fs = 1.0 / _positive(sample_period, "sample_period")
    if not 0.0 < lo < hi < 0.5 * fs:
        raise ValueError(f"band_filter: band must satisfy 0 < low < high < fs/2, got {band!r}")
    sos = butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")
    return sosfiltfilt(sos, np.asarray(x, dtype=float), axis=-1)


def band_error(ref, sim, sample_period, band=(0.5, 50.0), order=4, *, skip=0.0, trim=0.25):
    """Relative RMS error in a frequency band: RMS(bp(sim - ref)) / RMS(bp(ref)) along the last
    axis.  The whole records are filtered first; the RMS leaves out the first ``max(skip,
    trim)`` and the last ``trim`` seconds (a start transient to ignore; the forward-backward
    filter's end transients)."""
    ref, sim = np.asarray(ref, dtype=float), np.asarray(sim, dtype=float)
    if ref.shape != sim.shape:
        raise ValueError(f"band_error: shapes differ: {ref.shape} vs {sim.shape}")
    e = band_filter(sim - ref, sample_period, band, order)
    r = band_filter(ref, sample_period, band, order)
    a = int(round(max(float(skip), float(trim)) / sample_period))
    b = ref.shape[-1] - int(round(float(trim) / sample_period))
    if a < 0 or b <= a:
        raise ValueError(f"band_error: skip {skip!r} s / trim {trim!r} s leave no samples")
    e, r = e[..., a:b], r[..., a:b]
    return np.sqrt(np.mean(e * e, axis=-1)) / np.sqrt(np.mean(r * r, axis=-1))
