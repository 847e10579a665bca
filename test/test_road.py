"""Tests of roadcalc_ros.core.models.road: ISO 8608 profiles, obstacles, OpenCRG, spec parser.

References: ISO 8608:2016 (Gd(n) = Gd(n0)(n/n0)^-2, n0 = 0.1 cycles/m, class geometric means);
Kamash & Robson, J. Sound Vib. 57 (1978) (isotropic coherence gamma = a K1(a), a = 2 pi n B);
Welch, IEEE Trans. Audio Electroacoust. 15 (1967) (variance of the averaged periodogram: for a
Hann window with 50 % overlap var/mean^2 ~ 1.06 / K for K segments).
"""

import numpy as np
import pytest
from scipy import signal

from roadcalc_ros.core.models import road as R


def _welch(z, dx, nperseg=2048):
    return signal.welch(z, fs=1.0 / dx, nperseg=nperseg)


def test_class_values_are_geometric_means():
    # ISO 8608 Table: A 16, B 64, ..., H 262144 [1e-6 m^3]; consecutive classes x4
    expected = dict(zip("ABCDEFGH", [16, 64, 256, 1024, 4096, 16384, 65536, 262144]))
    for c, v in expected.items():
        assert R.iso8608_gd0(c) == pytest.approx(v * 1e-6, rel=1e-12)
        assert R.iso8608_gd0(c.lower()) == R.iso8608_gd0(c)
    assert R.iso8608_psd(0.2, "C") == pytest.approx(256e-6 / 4.0)
    with pytest.raises(ValueError, match="road_class"):
        R.iso8608_gd0("J")


@pytest.fixture(scope="module")
def road_c():
    return R.ISO8608Road("C", seed=11, length=1000.0, dx=0.01, track=1.5)


def test_psd_matches_class_c(road_c):
    """Welch estimate of both tracks vs Gd(n) = 256e-6 (n/0.1)^-2 over 0.1..5 cycles/m."""
    n_seg = 2048
    k_segments = 2 * len(road_c.z_left) // n_seg - 1            # 50 % overlap
    for z in (road_c.z_left, road_c.z_right):
        f, p = _welch(z, road_c.dx, n_seg)
        sel = (f >= 0.1) & (f <= 5.0)
        ratio = p[sel] / R.iso8608_psd(f[sel], "C")
        # mean of M bins; adjacent Hann bins are correlated, so count M/2 independent ones
        sigma = np.sqrt(1.06 / k_segments / (sel.sum() / 2.0))
        assert abs(ratio.mean() - 1.0) < 4.0 * sigma, (ratio.mean(), sigma)
        # per octave band: each within 4 sigma of its own bin count
        for lo in (0.1, 0.2, 0.4, 0.8, 1.6, 3.2):
            b = (f[sel] >= lo) & (f[sel] < 2 * lo)
            sig_b = np.sqrt(1.06 / k_segments / max(b.sum() / 2.0, 1.0))
            assert abs(ratio[b].mean() - 1.0) < 4.0 * sig_b, (lo, ratio[b].mean(), sig_b)
        # fitted waviness (log-log slope) w = 2; std of the regression slope ~ 0.01 here
        slope = np.polyfit(np.log(f[sel]), np.log(p[sel]), 1)[0]
        assert slope == pytest.approx(-2.0, abs=0.05)
        # fitted Gd(n0) lies inside class C (bounds x/÷ 2 of the geometric mean)
        gd0_fit = np.mean(p[sel] * (f[sel] / 0.1) ** 2)
        assert 128e-6 < gd0_fit < 512e-6


def test_classes_scale_by_four():
    a = R.ISO8608Road("A", seed=5, length=200.0)
    d = R.ISO8608Road("D", seed=5, length=200.0)
    # same seed: identical shape, amplitude ratio sqrt(1024/16) = 8
    np.testing.assert_allclose(d.z_left, 8.0 * a.z_left, rtol=1e-12, atol=1e-15)


def test_left_right_coherence_is_isotropic():
    """Magnitude-squared coherence of the tracks vs gamma(n)^2 of the isotropic model.

    Random error of a coherence estimate from K averages (Bendat & Piersol, Random Data, 4th ed.
    2010, eq. 9.82): std(g2_hat) ~ sqrt(2) |g| (1 - g2) / sqrt(K); bias ~ (1 - g2)^2 / K.
    """
    road = R.ISO8608Road("C", seed=21, length=4000.0, dx=0.01, track=1.5)
    n_seg = 2048
    k = 2 * len(road.z_left) // n_seg - 1
    f, coh = signal.coherence(road.z_left, road.z_right, fs=1.0 / road.dx, nperseg=n_seg)
    g2 = R.isotropic_coherence(f, 1.5) ** 2
    for lo, hi in ((0.04, 0.08), (0.08, 0.16), (0.16, 0.3)):
        b = (f >= lo) & (f < hi)
        g2b = g2[b].mean()
        sigma = np.sqrt(2.0 * g2b) * (1.0 - g2b) / np.sqrt(k) / np.sqrt(max(b.sum() / 2.0, 1.0))
        tol = 4.0 * sigma + (1.0 - g2b) ** 2 / k + 0.04      # + 0.04: resolution bias (steep g2)
        assert abs(coh[b].mean() - g2b) < tol, (lo, hi, coh[b].mean(), g2b, tol)
    # short waves are uncorrelated: estimator bias only (~1/K)
    assert coh[(f > 2.0) & (f < 10.0)].mean() < 3.0 / k
    # closed form limits: gamma(0) = 1, gamma decreasing
    g = R.isotropic_coherence(np.array([0.0, 0.01, 0.1, 1.0]), 1.5)
    assert g[0] == 1.0 and np.all(np.diff(g) < 0)


def test_iso_road_reproducible_and_interpolated(road_c):
    again = R.ISO8608Road("C", seed=11, length=1000.0, dx=0.01, track=1.5)
    np.testing.assert_array_equal(again.z_left, road_c.z_left)
    other = R.ISO8608Road("C", seed=12, length=1000.0, dx=0.01, track=1.5)
    assert np.abs(other.z_left - road_c.z_left).max() > 1e-3
    xg = road_c.x_grid[100:110]
    np.testing.assert_allclose(road_c.height(xg, 0.75), road_c.z_left[100:110], atol=1e-15)
    np.testing.assert_allclose(road_c.height(xg, -0.75), road_c.z_right[100:110], atol=1e-15)
    np.testing.assert_allclose(road_c.height(xg, 0.0),
                               0.5 * (road_c.z_left[100:110] + road_c.z_right[100:110]), atol=1e-15)
    zl, zr = road_c.z_left[100:110], road_c.z_right[100:110]
    np.testing.assert_allclose(road_c.height(xg + 1000.0, 0.78), zl + 0.02 * (zl - zr), atol=1e-12)
    np.testing.assert_allclose(road_c.height(xg, 3.0), 1.5 * zl - 0.5 * zr, atol=1e-12)
    mid = road_c.height(xg[0] + 0.5 * road_c.dx, 0.75)
    assert mid == pytest.approx(0.5 * (road_c.z_left[100] + road_c.z_left[101]), abs=1e-15)
    # zero mean level, variance = integral of Gd over the band (ISO: sigma^2 = int Gd dn)
    n1, n2 = road_c.n_min, road_c.n_max
    var = 256e-6 * 0.01 * (1.0 / n1 - 1.0 / n2)
    assert abs(road_c.z_left.mean()) < 1e-12
    # the long waves near n_min dominate the variance: few lines, chi-square scatter ~ 30 %
    assert 0.5 * var < road_c.z_left.var() < 1.6 * var


def test_obstacles():
    c = R.Cleat(10.0, 0.02, 0.1)
    np.testing.assert_array_equal(c.height([9.99, 10.0, 10.05, 10.1], 0.0), [0, 0.02, 0.02, 0])
    b = R.Bump(5.0, 0.05, 2.0)
    assert b.height(6.0, 3.0) == pytest.approx(0.05)
    assert b.height(5.5, 0.0) == pytest.approx(0.025)
    p = R.Pothole(20.0, 0.04, 0.5, y_center=0.75, width=0.4)
    np.testing.assert_array_equal(p.height([20.2, 20.2, 20.6], [0.75, -0.75, 0.75]), [-0.04, 0, 0])
    bb = R.BelgianBlock(0.0, 10.0, amplitude=0.01, block=0.12, joint_width=0.015,
                        joint_depth=0.012, seed=3)
    xx, yy = np.meshgrid(np.linspace(0.0, 9.99, 500), np.linspace(-1, 1, 41))
    z = bb.height(xx, yy)
    assert z.min() == pytest.approx(-0.012) and z.max() <= 0.01
    assert 0.0 < np.mean(z == -0.012) < 0.5             # joints present, blocks dominate
    assert np.all(bb.height([-0.1, 10.01], [0.0, 0.0]) == 0.0)
    total = c + b + p
    xs = np.array([10.05, 6.0, 20.2])
    np.testing.assert_allclose(total.height(xs, 0.75),
                               c.height(xs, 0.75) + b.height(xs, 0.75) + p.height(xs, 0.75))
    dzdx, dzdy = b.slope(5.5, 0.0)
    assert dzdx == pytest.approx(0.05 / 2 * 2 * np.pi / 2.0, rel=1e-5)   # h/2 2pi/L sin(pi/2)
    assert dzdy == 0.0
    with pytest.raises(ValueError, match="height"):
        R.Cleat(0.0, -0.01, 0.1)
    with pytest.raises(ValueError, match="joint_width"):
        R.BelgianBlock(0.0, 1.0, block=0.1, joint_width=0.2)


def test_parse_road_spec():
    r = R.parse_road_spec("iso8608:C+cleat@40:0.02x0.1", seed=4)
    assert isinstance(r, R.CompositeRoad)
    iso, cleat = r.parts
    assert iso.road_class == "C" and cleat.x0 == 40.0 and cleat.h == 0.02 and cleat.length == 0.1
    r2 = R.parse_road_spec("iso8608:C+cleat@40:0.02x0.1", seed=4)
    xs = np.linspace(0, 100, 1001)
    np.testing.assert_array_equal(r.height(xs, 0.7), r2.height(xs, 0.7))
    r3 = R.parse_road_spec("iso8608:C+cleat@40:0.02x0.1", seed=5)
    assert np.abs(r3.height(xs, 0.7) - r.height(xs, 0.7)).max() > 1e-4
    assert isinstance(R.parse_road_spec("flat"), R.FlatRoad)
    r = R.parse_road_spec(" iso8608:d,track=1.55,length=300 + pothole@60:0.05x0.4,y=0.78,w=0.5"
                          " + belgian@70:10,amp=0.01 + bump@30:0.03x1.5,ymin=0", seed=1)
    iso, pot, bel, bump = r.parts
    assert iso.track == 1.55 and iso.length == 300 and iso.road_class == "D"
    assert pot.depth == 0.05 and pot.y_center == 0.78 and pot.width == 0.5
    assert bel.amplitude == 0.01 and bump.y_min == 0.0
    for bad, msg in [("iso8608:X", "term 0.*class"), ("iso8608:C+cleet@4:1x1", "term 1"),
                     ("cleat@4:0.02", "term 0.*dimension"), ("cleat@4:0.02xa", "not a number"),
                     ("iso8608:C,foo=1", "unknown option 'foo'"), ("flat+", "term 1 is empty"),
                     ("", "non-empty"), ("cleat@4:-0.02x0.1", "term 0.*height"),
                     ("crg:", "missing file path")]:
        with pytest.raises(R.RoadSpecError, match=msg):
            R.parse_road_spec(bad)
    assert issubclass(R.RoadSpecError, ValueError)
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        R.parse_road_spec("iso8608:C", seed=-1)


def test_crg_road_written_with_pycrg(tmp_path):
    import pycrg

    du = 0.01
    u = np.arange(0.0, 60.0 + du / 2, du)
    v = np.linspace(-2.0, 2.0, 41)

    def surface(x, y):
        return 0.01 * np.sin(2 * np.pi * x / 5.0) + 0.002 * y

    z = surface(u[:, None], v[None, :])
    path = tmp_path / "test_road.crg"
    pycrg.write(str(path), z, du, v, fmt="KDBI", comment="roadcalc_ros test road")
    road = R.parse_road_spec(f"crg:{path}+cleat@30:0.02x0.1")
    rng = np.random.default_rng(0)
    x = rng.uniform(1.0, 59.0, 200)
    y = rng.uniform(-1.9, 1.9, 200)
    # OpenCRG interpolates linearly on a single-precision grid: error <= h^2/8 |z''| + float32
    # rounding = 1.25e-5 * 0.0158 + ~1e-9 < 1e-6
    expect = surface(x, y) + np.where((x >= 30) & (x < 30.1), 0.02, 0.0)
    np.testing.assert_allclose(road.height(x, y), expect, atol=1e-6)
    assert road.height(np.ones((3, 2)), np.zeros((3, 2))).shape == (3, 2)
    with pytest.raises(R.RoadSpecError, match="missing.crg"):
        R.parse_road_spec(f"crg:{tmp_path / 'missing.crg'}")
