"""Digital roads: ISO 8608 random profiles, discrete obstacles, OpenCRG files.

Every road is a :class:`Road` with a vectorised ``height(x, y) -> z`` in the road frame of
DESIGN.md (x forward along the road, y left, z up, z = 0 at the mean road level, metres).
Roads compose with ``+`` (heights add), e.g. an ISO class C profile plus a cleat.

The command-line ``--road SPEC`` is turned into a road by :func:`parse_road_spec`; its grammar
is documented there.

References
----------
.. [ISO8608] ISO 8608:2016, Mechanical vibration -- Road surface profiles -- Reporting of
   measured data. Displacement PSD Gd(n) = Gd(n0) (n/n0)^-w, n0 = 0.1 cycles/m, w = 2.
.. [KR78] Kamash, K.M.A., Robson, J.D., "The application of isotropy in road surface modelling",
   J. Sound Vib. 57 (1978) 89-100 (coherence of parallel tracks of an isotropic surface).
.. [B07] Bogsjoe, K., "Coherence of road roughness in left and right wheel-path",
   Veh. Syst. Dyn. 46 (2008) 599-609 (validation of the isotropic model).
.. [CRG] ASAM OpenCRG, read through the PyPI package ``pycrg``.
"""

from __future__ import annotations

import math
import re

import numpy as np
from scipy import special

__all__ = [
    "Road", "FlatRoad", "CompositeRoad", "ISO8608Road", "Cleat", "Bump", "Pothole",
    "BelgianBlock", "CRGRoad", "RoadSpecError", "parse_road_spec", "iso8608_gd0",
    "iso8608_psd", "isotropic_coherence", "ISO8608_N0", "ISO8608_GD0", "ROAD_SPEC_HELP",
]

#: one-paragraph summary of the ``--road SPEC`` grammar (for command-line help texts)
ROAD_SPEC_HELP = (
    "TERM[+TERM...], heights add. TERM: flat | iso8608:CLASS[,length=M,dx=M,track=M,nmin=,nmax=] "
    "(CLASS A..H, geometric-mean Gd(n0)) | crg:PATH (OpenCRG file) | cleat@X:HxL[,ymin=,ymax=] | "
    "bump@X:HxL[,ymin=,ymax=] | pothole@X:DxL[,y=,w=] | belgian@X:LEN[,amp=,block=,jw=,jd=]; "
    "metres, e.g. iso8608:C+cleat@40:0.02x0.1")

#: reference spatial frequency of ISO 8608 [cycles/m]
ISO8608_N0 = 0.1
#: geometric mean of Gd(n0) per class [m^3] (ISO 8608 Table; the class bounds are x/÷ 2)
ISO8608_GD0 = {c: 16e-6 * 4.0 ** i for i, c in enumerate("ABCDEFGH")}


class RoadSpecError(ValueError):
    """A road specification string (``--road SPEC``) that cannot be parsed."""


def _xy(x, y):
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    return np.broadcast_arrays(x, y)


class Road:
    """Base class: a road surface ``z = height(x, y)``.

    Subclasses implement :meth:`height`; ``+`` composes roads by adding heights.
    """

    name = "road"

    def height(self, x, y):
        """Road height [m] at the points (x, y) [m]; arrays broadcast, result has their shape."""
        raise NotImplementedError

    def slope(self, x, y, h=1e-3):
        """Surface gradient (dz/dx, dz/dy) [-] by central differences of step ``h`` [m]."""
        x, y = _xy(x, y)
        dzdx = (self.height(x + h, y) - self.height(x - h, y)) / (2.0 * h)
        dzdy = (self.height(x, y + h) - self.height(x, y - h)) / (2.0 * h)
        return dzdx, dzdy

    def __add__(self, other):
        if not isinstance(other, Road):
            return NotImplemented
        parts = []
        for r in (self, other):
            parts.extend(r.parts if isinstance(r, CompositeRoad) else [r])
        return CompositeRoad(parts)

    def describe(self):
        """One-line human-readable description."""
        return self.name


class FlatRoad(Road):
    """Flat road z = 0."""

    name = "flat"

    def height(self, x, y):
        x, y = _xy(x, y)
        return np.zeros(x.shape)


class CompositeRoad(Road):
    """Sum of the heights of several roads (e.g. a random profile plus obstacles)."""

    def __init__(self, parts):
        parts = list(parts)
        for i, p in enumerate(parts):
            if not isinstance(p, Road):
                raise ValueError(f"parts[{i}] must be a Road, got {type(p).__name__}")
        self.parts = parts

    def height(self, x, y):
        x, y = _xy(x, y)
        z = np.zeros(x.shape)
        for p in self.parts:
            z = z + p.height(x, y)
        return z

    def describe(self):
        return " + ".join(p.describe() for p in self.parts)


# --------------------------------------------------------------------------------------------
# ISO 8608 random profiles
# --------------------------------------------------------------------------------------------

def iso8608_gd0(road_class):
    """Gd(n0) [m^3] of an ISO 8608 class 'A'..'H': the class's geometric mean value.

    A 16e-6, B 64e-6, C 256e-6, D 1024e-6, E 4096e-6, F 16384e-6, G 65536e-6, H 262144e-6.
    """
    key = str(road_class).strip().upper()
    if key not in ISO8608_GD0:
        raise ValueError(f"road_class must be one of A..H, got {road_class!r}")
    return ISO8608_GD0[key]


def iso8608_psd(n, road_class, waviness=2.0):
    """One-sided displacement PSD Gd(n) = Gd(n0) (n/n0)^-w [m^3] at spatial frequencies n [1/m]."""
    n = np.asarray(n, dtype=float)
    return iso8608_gd0(road_class) * (n / ISO8608_N0) ** (-waviness)


def isotropic_coherence(n, distance):
    """Real coherence function of two parallel tracks of an isotropic road with w = 2.

    For an isotropic surface whose track PSD is ∝ n^-2 the 2-D PSD is ∝ |k|^-3 and the
    cross-spectrum of tracks ``distance`` apart divided by the auto-spectrum is
    ``gamma(n) = a K1(a)``, ``a = 2 pi n distance`` (K1: modified Bessel function of the second
    kind) [KR78], [B07]. gamma -> 1 for n -> 0, -> 0 for short waves. The magnitude-squared
    coherence is gamma**2.

    Parameters
    ----------
    n : array_like
        Spatial frequency [cycles/m], >= 0.
    distance : float
        Lateral distance of the tracks [m].
    """
    a = 2.0 * np.pi * np.asarray(n, dtype=float) * float(distance)
    out = np.ones_like(a)
    pos = a > 1e-12
    out[pos] = a[pos] * special.k1(a[pos])
    return out


class ISO8608Road(Road):
    """Random road of an ISO 8608 class, left and right wheel tracks with isotropic coherence.

    The track PSD is Gd(n) = Gd(n0) (n/n0)^-2, n0 = 0.1 cycles/m, using the **geometric mean**
    Gd(n0) of the class (A 16e-6 ... H 262144e-6 m^3), for ``n_min <= n <= n_max`` and zero
    outside. The profile is a Gaussian process: spectral synthesis with complex normal Fourier
    coefficients (variance Gd(n) dn per line, so a Welch estimate scatters like chi-square),
    periodic in x with period ``length``. The right track's coefficients are
    ``gamma c_L + sqrt(1 - gamma^2) c_indep`` with the isotropic coherence ``gamma(n)`` of
    :func:`isotropic_coherence` for the track distance ``track`` [KR78], [B07].

    ``height(x, y)``: linear interpolation along x on the grid (step ``dx``); across y the
    straight line through the right (y = -track/2) and left (y = +track/2) track, continued
    outside them up to |y| = track and constant beyond (so a wheel slightly outside a track
    feels the cross slope (z_L - z_R)/track, not an artificial kink).

    Parameters
    ----------
    road_class : str
        'A' .. 'H'.
    seed : int
        Seed of numpy's default generator (reproducible).
    length : float
        Period of the profile [m].
    dx : float
        Grid spacing [m] (sets n_max = 1/(2 dx) unless given).
    track : float
        Distance of the left and right wheel tracks [m].
    n_min, n_max : float
        Band of spatial frequencies [cycles/m] (ISO 8608 reports 0.011 .. 2.83; shorter waves
        are kept by default because the tire's enveloping filters them physically).
    """

    def __init__(self, road_class="C", *, seed=0, length=1000.0, dx=0.01, track=1.5,
                 n_min=0.011, n_max=None, rng=None):
        self.road_class = str(road_class).strip().upper()
        self.gd0 = iso8608_gd0(self.road_class)
        for key, val in (("length", length), ("dx", dx), ("track", track), ("n_min", n_min)):
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"ISO8608Road: {key} must be finite and > 0, got {val!r}")
        if length < 10 * dx:
            raise ValueError(f"ISO8608Road: length {length} must be >= 10 dx")
        n_pts = int(round(length / dx))
        n_pts += n_pts % 2
        self.dx = length / n_pts
        self.length = float(length)
        self.track = float(track)
        self.n_min = float(n_min)
        self.n_max = float(n_max) if n_max is not None else 0.5 / self.dx
        self.seed = seed
        rng = np.random.default_rng(seed) if rng is None else rng
        k = np.arange(n_pts // 2 + 1)
        n = k / self.length                       # spatial frequencies [cycles/m]
        dn = 1.0 / self.length
        band = (n >= self.n_min) & (n <= self.n_max) & (k > 0) & (k < n_pts // 2)
        var = np.zeros(n.shape)
        var[band] = iso8608_psd(n[band], self.road_class) * dn      # Gd(n) dn per line [m^2]
        sd = np.sqrt(var)

        def coeffs():
            return sd * (rng.standard_normal(n.shape) + 1j * rng.standard_normal(n.shape))

        c_left = coeffs()
        c_ind = coeffs()
        gam = isotropic_coherence(n, self.track)
        c_right = gam * c_left + np.sqrt(np.clip(1.0 - gam ** 2, 0.0, None)) * c_ind
        # z(x) = sum_k Re(c_k exp(i 2 pi n_k x)); irfft gives (2/N) Re(sum C_k ...) -> C = c N/2
        self.z_left = np.fft.irfft(c_left * (n_pts / 2.0), n=n_pts)
        self.z_right = np.fft.irfft(c_right * (n_pts / 2.0), n=n_pts)
        self.x_grid = np.arange(n_pts) * self.dx
        self._n_pts = n_pts
        self.name = f"iso8608:{self.road_class}"

    def track_height(self, x, side):
        """Height [m] of the left (``side='left'``) or right track at x [m] (periodic)."""
        z = self.z_left if side == "left" else self.z_right
        s = np.mod(np.asarray(x, dtype=float), self.length) / self.dx
        i0 = np.floor(s).astype(np.int64)
        f = s - i0
        i0 = np.mod(i0, self._n_pts)
        i1 = np.mod(i0 + 1, self._n_pts)
        return z[i0] * (1.0 - f) + z[i1] * f

    def height(self, x, y):
        x, y = _xy(x, y)
        s = np.mod(x, self.length) / self.dx
        i0 = np.floor(s).astype(np.int64)
        f = s - i0
        i0 = np.mod(i0, self._n_pts)
        i1 = np.mod(i0 + 1, self._n_pts)
        zl = self.z_left[i0] * (1.0 - f) + self.z_left[i1] * f
        zr = self.z_right[i0] * (1.0 - f) + self.z_right[i1] * f
        # linear across y through both tracks (0 right, 1 left), continued up to |y| = track
        wl = np.clip(y / self.track + 0.5, -0.5, 1.5)
        return zr + (zl - zr) * wl

    def describe(self):
        return (f"ISO 8608 class {self.road_class} (Gd(n0)={self.gd0:.3g} m^3, geometric mean), "
                f"length {self.length:g} m, track {self.track:g} m, seed {self.seed}")


# --------------------------------------------------------------------------------------------
# Discrete obstacles
# --------------------------------------------------------------------------------------------

def _check_pos(owner, **kw):
    for key, val in kw.items():
        if not (np.isfinite(val) and val > 0):
            raise ValueError(f"{owner}: {key} must be finite and > 0, got {val!r}")


def _check_finite(owner, **kw):
    for key, val in kw.items():
        if not np.isfinite(val):
            raise ValueError(f"{owner}: {key} must be finite, got {val!r}")


class Cleat(Road):
    """Rectangular cleat (sharp edges) of ``height`` [m] from x0 to x0 + length [m].

    Spans y in [y_min, y_max] (default: the whole width).
    """

    def __init__(self, x0, height, length, *, y_min=-np.inf, y_max=np.inf):
        _check_finite("Cleat", x0=x0)
        _check_pos("Cleat", height=height, length=length)
        self.x0, self.h, self.length = float(x0), float(height), float(length)
        self.y_min, self.y_max = float(y_min), float(y_max)
        self.name = f"cleat@{x0:g}:{height:g}x{length:g}"

    def height(self, x, y):
        x, y = _xy(x, y)
        inside = (x >= self.x0) & (x < self.x0 + self.length) & (y >= self.y_min) & (y <= self.y_max)
        return np.where(inside, self.h, 0.0)


class Bump(Road):
    """Smooth (1 - cos) bump, z = h/2 (1 - cos(2 pi (x - x0)/length)) on [x0, x0 + length]."""

    def __init__(self, x0, height, length, *, y_min=-np.inf, y_max=np.inf):
        _check_finite("Bump", x0=x0, height=height)
        _check_pos("Bump", length=length)
        self.x0, self.h, self.length = float(x0), float(height), float(length)
        self.y_min, self.y_max = float(y_min), float(y_max)
        self.name = f"bump@{x0:g}:{height:g}x{length:g}"

    def height(self, x, y):
        x, y = _xy(x, y)
        s = (x - self.x0) / self.length
        inside = (s >= 0.0) & (s <= 1.0) & (y >= self.y_min) & (y <= self.y_max)
        return np.where(inside, 0.5 * self.h * (1.0 - np.cos(2.0 * np.pi * s)), 0.0)


class Pothole(Road):
    """Rectangular pothole of ``depth`` [m] (> 0, the surface goes down), x in [x0, x0+length],
    |y - y_center| <= width/2 (default: the whole width)."""

    def __init__(self, x0, depth, length, *, y_center=0.0, width=np.inf):
        _check_finite("Pothole", x0=x0, y_center=y_center)
        _check_pos("Pothole", depth=depth, length=length, width=width)
        self.x0, self.depth, self.length = float(x0), float(depth), float(length)
        self.y_center, self.width = float(y_center), float(width)
        self.name = f"pothole@{x0:g}:{depth:g}x{length:g}"

    def height(self, x, y):
        x, y = _xy(x, y)
        inside = ((x >= self.x0) & (x < self.x0 + self.length)
                  & (np.abs(y - self.y_center) <= 0.5 * self.width))
        return np.where(inside, -self.depth, 0.0)


class BelgianBlock(Road):
    """Belgian-block (cobblestone) stretch from x0 to x0 + length [m].

    Square blocks of side ``block`` [m] in a running bond (every other row along x is shifted
    by half a block across y); each block's top is flat at a random height, uniform in
    [-amplitude, +amplitude] [m] (seeded); the joints of width ``joint_width`` [m] between the
    blocks lie ``joint_depth`` [m] below the mean. Covers |y| <= half_width.
    """

    def __init__(self, x0, length, *, amplitude=0.008, block=0.12, joint_width=0.015,
                 joint_depth=0.01, half_width=2.0, seed=0, rng=None):
        _check_finite("BelgianBlock", x0=x0)
        _check_pos("BelgianBlock", length=length, block=block, half_width=half_width)
        if not (0.0 <= amplitude < 1.0 and 0.0 <= joint_depth < 1.0):
            raise ValueError("BelgianBlock: amplitude and joint_depth must be in [0, 1) m")
        if not (0.0 <= joint_width < block):
            raise ValueError(f"BelgianBlock: joint_width must be in [0, block={block}), "
                             f"got {joint_width}")
        self.x0, self.length, self.block = float(x0), float(length), float(block)
        self.amplitude, self.joint_width, self.joint_depth = amplitude, joint_width, joint_depth
        self.half_width = float(half_width)
        rng = np.random.default_rng(seed) if rng is None else rng
        self._nx = int(math.ceil(length / block)) + 1
        self._ny = int(math.ceil(2 * half_width / block)) + 2
        self._tops = rng.uniform(-amplitude, amplitude, size=(self._nx, self._ny))
        self.name = f"belgian@{x0:g}:{length:g}"

    def height(self, x, y):
        x, y = _xy(x, y)
        sx = (x - self.x0) / self.block
        ix = np.floor(sx).astype(np.int64)
        sy = (y + self.half_width) / self.block + 0.5 * (np.mod(ix, 2))   # running bond
        iy = np.floor(sy).astype(np.int64)
        fx = (sx - ix) * self.block
        fy = (sy - iy) * self.block
        inside = ((x >= self.x0) & (x < self.x0 + self.length)
                  & (np.abs(y) <= self.half_width))
        ixc = np.clip(ix, 0, self._nx - 1)
        iyc = np.clip(iy, 0, self._ny - 1)
        g = 0.5 * self.joint_width
        in_joint = (fx < g) | (fx > self.block - g) | (fy < g) | (fy > self.block - g)
        z = np.where(in_joint, -self.joint_depth, self._tops[ixc, iyc])
        return np.where(inside, z, 0.0)


# --------------------------------------------------------------------------------------------
# OpenCRG
# --------------------------------------------------------------------------------------------

class CRGRoad(Road):
    """Road surface from an OpenCRG file, evaluated with ``pycrg`` (the ASAM C library).

    ``height(x, y)`` is OpenCRG's z at the inertial (x, y) (its reference line and modifiers
    applied). Outside the grid OpenCRG's border mode applies (default: keep the border value).
    The file's x, y frame is taken as the road frame of DESIGN.md.
    """

    def __init__(self, path):
        import pycrg   # a file-format library; only this class needs it

        self.path = str(path)
        try:
            self._surface = pycrg.RoadSurface.open(self.path)
        except (pycrg.OpenCRGError, OSError) as exc:
            raise ValueError(f"crg: cannot load OpenCRG file {self.path!r}: {exc}") from None
        self.name = f"crg:{self.path}"

    def height(self, x, y):
        x, y = _xy(x, y)
        z = self._surface.xy_to_z_many(np.ascontiguousarray(x.ravel()),
                                       np.ascontiguousarray(y.ravel()))
        return np.asarray(z, dtype=float).reshape(x.shape)

    def close(self):
        """Release the OpenCRG data set."""
        self._surface.close()


# --------------------------------------------------------------------------------------------
# Road specification strings
# --------------------------------------------------------------------------------------------

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _num(text, where):
    try:
        val = float(text)
    except ValueError:
        raise RoadSpecError(f"{where}: {text!r} is not a number") from None
    if not np.isfinite(val):
        raise RoadSpecError(f"{where}: {text!r} is not finite")
    return val


def _options(parts, allowed, where):
    opts = {}
    for p in parts:
        if "=" not in p:
            raise RoadSpecError(f"{where}: option {p!r} must be KEY=VALUE")
        key, val = (s.strip() for s in p.split("=", 1))
        if key not in allowed:
            raise RoadSpecError(f"{where}: unknown option {key!r} (allowed: "
                                f"{', '.join(sorted(allowed))})")
        opts[allowed[key]] = _num(val, f"{where}, option {key}")
    return opts


def _dims(text, count, where):
    vals = text.lower().split("x")
    if len(vals) not in count:
        raise RoadSpecError(f"{where}: expected {' or '.join(str(c) for c in count)} "
                            f"dimension(s) separated by 'x', got {text!r}")
    return [_num(v, where) for v in vals]


def parse_road_spec(spec, seed=0):
    """Build a :class:`Road` from a command-line road specification.

    Grammar (whitespace around ``+`` ignored, lengths in metres)::

        SPEC  := TERM ( '+' TERM )*            heights of the terms add
        TERM  := 'flat'
               | 'iso8608:' CLASS ( ',' OPT )*  CLASS in A..H; OPT: length=, dx=, track=,
                                                nmin=, nmax=   (defaults 1000, 0.01, 1.5,
                                                0.011, 1/(2 dx))
               | 'crg:' PATH                   an OpenCRG file (PATH must not contain '+')
               | 'cleat@' X ':' H 'x' L ( ',' OPT )*      OPT: ymin=, ymax=
               | 'bump@' X ':' H 'x' L ( ',' OPT )*       (1 - cos) bump; OPT: ymin=, ymax=
               | 'pothole@' X ':' D 'x' L ( ',' OPT )*    depth D > 0; OPT: y= (centre), w=
               | 'belgian@' X ':' LEN ( ',' OPT )*        OPT: amp=, block=, jw=, jd=

    e.g. ``iso8608:C+cleat@40:0.02x0.1``, ``iso8608:D,track=1.55+pothole@60:0.05x0.4,y=0.78,w=0.5``.
    Random terms (iso8608, belgian) draw from ``numpy.random.SeedSequence([seed, term_index])``,
    so the same spec and seed give the same road.

    Raises
    ------
    RoadSpecError (a ValueError)
        Naming the offending term (by index and text) and what is wrong with it.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise RoadSpecError(f"road spec must be a non-empty string, got {spec!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"parse_road_spec: seed must be an integer >= 0, got {seed!r}")
    terms = [t.strip() for t in spec.split("+")]
    roads = []
    for i, term in enumerate(terms):
        where = f"road spec term {i} {term!r}"
        if not term:
            raise RoadSpecError(f"road spec {spec!r}: term {i} is empty")
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), i]))
        low = term.lower()
        try:
            if low == "flat":
                roads.append(FlatRoad())
            elif low.startswith("iso8608:"):
                parts = term[len("iso8608:"):].split(",")
                cls = parts[0].strip().upper()
                if cls not in ISO8608_GD0:
                    raise RoadSpecError(f"{where}: ISO 8608 class must be one of A..H, "
                                        f"got {parts[0]!r}")
                opts = _options(parts[1:], {"length": "length", "dx": "dx", "track": "track",
                                            "nmin": "n_min", "nmax": "n_max"}, where)
                roads.append(ISO8608Road(cls, seed=seed, rng=rng, **opts))
            elif low.startswith("crg:"):
                path = term[4:].strip()
                if not path:
                    raise RoadSpecError(f"{where}: missing file path after 'crg:'")
                roads.append(CRGRoad(path))
            else:
                m = re.fullmatch(r"(cleat|bump|pothole|belgian)@\s*(" + _NUM + r")\s*:\s*([^,]+)"
                                 r"((?:,[^,]+)*)", term, flags=re.IGNORECASE)
                if m is None:
                    raise RoadSpecError(
                        f"{where}: not understood; expected flat, iso8608:CLASS, crg:PATH, "
                        "cleat@X:HxL, bump@X:HxL, pothole@X:DxL or belgian@X:LEN")
                kind, x0, dims, rest = m.group(1).lower(), float(m.group(2)), m.group(3), m.group(4)
                opt_parts = [p for p in rest.split(",") if p.strip()]
                if kind in ("cleat", "bump"):
                    h, length = _dims(dims, (2,), where)
                    opts = _options(opt_parts, {"ymin": "y_min", "ymax": "y_max"}, where)
                    roads.append((Cleat if kind == "cleat" else Bump)(x0, h, length, **opts))
                elif kind == "pothole":
                    d, length = _dims(dims, (2,), where)
                    opts = _options(opt_parts, {"y": "y_center", "w": "width"}, where)
                    roads.append(Pothole(x0, d, length, **opts))
                else:
                    (length,) = _dims(dims, (1,), where)
                    opts = _options(opt_parts, {"amp": "amplitude", "block": "block",
                                                "jw": "joint_width", "jd": "joint_depth"}, where)
                    roads.append(BelgianBlock(x0, length, rng=rng, **opts))
        except RoadSpecError:
            raise
        except ValueError as exc:
            raise RoadSpecError(f"{where}: {exc}") from None
    return roads[0] if len(roads) == 1 else CompositeRoad(roads)
