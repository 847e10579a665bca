"""Detailed nonlinear tire model for the virtual measurement (DESIGN.md step 1 input).

Much richer than the 6-D linear surrogate of paper eqs. 45-46, so that inverting the
measurement with the surrogate is a genuine test:

* radial force: progressive spring ``Fz = cz1 rho + cz2 rho^2`` plus damping, lift-off
  (``Fz = 0`` for ``rho <= 0``) and no tension (``Fz >= 0``);
* enveloping of short obstacles: tandem of two elliptical cams that roll over the road and
  define an effective road plane (height, forward and lateral slope) [S04]; the force acts
  normal to that plane, so a cleat also produces a longitudinal force; ``mode: point`` is a
  single contact point under the wheel centre with a level plane, for comparison;
* Magic Formula longitudinal and lateral forces (pure slip, load dependent), combined slip by
  cosine weighting functions, camber thrust, aligning moment from pneumatic trail plus a
  residual camber moment, rolling resistance moment, overturning moment [P12, ch. 4];
* first-order transient slip (relaxation lengths ``sigma_kappa``, ``sigma_alpha``) [P12, ch. 7]::

      sigma_kappa d(kappa')/dt + |Vx| kappa' = -Vsx,   sigma_alpha d(alpha')/dt + |Vx| alpha' = -Vsy

  the tire state per wheel is ``[kappa', alpha']`` (``n_state = 2``).

Inputs are the spindle (wheel centre) state of DESIGN.md: ``pos = [x, y, z, rx, ry, rz]``,
``vel`` its time derivative (``vel[4]`` is the spin rate about the axle, rad/s, > 0 rolling
forward). Output: the load the tire exerts on the spindle at the wheel centre, road-frame
axes, ``[Fx, Fy, Fz, Mx, My, Mz]`` in N and N m. The tire is massless (quasi-static carcass
apart from the slip states). Camber ``gamma = -rx`` (positive when the wheel top leans to +y).

Everything is vectorised over wheels: ``pos``, ``vel`` of shape (m, 6) (or (6,)), tire state
(m, 2) (or (2,)).

References
----------
.. [P12] H.B. Pacejka, Tire and Vehicle Dynamics, 3rd ed., Butterworth-Heinemann 2012.
.. [S04] A.J.C. Schmeitz, A semi-empirical three-dimensional model of the pneumatic tyre
   rolling over arbitrarily uneven road surfaces, PhD thesis, TU Delft 2004.
"""

from __future__ import annotations

import copy
import math

import numpy as np

__all__ = ["TireParams", "DetailedTire", "TireOutput", "EnvelopeCache", "mf_peak"]

#: parameter groups and defaults (the values of config/tire.yaml)
_DEFAULTS = {
    "geometry": {"r0": 0.316, "width": 0.205},
    "vertical": {"fz0": 4000.0, "cz1": 1.8e5, "cz2": 1.5e6, "dz": 150.0},
    "enveloping": {"mode": "tandem", "cam_a": 0.33, "cam_b": 0.30, "cam_c": 1.8,
                   "tandem_base": 0.12, "cam_reach": 0.16, "cam_step": 0.0025},
    "rolling_radius": {"breff": 8.4, "dreff": 0.27, "freff": 0.07},
    "longitudinal": {"pcx1": 1.65, "pdx1": 1.15, "pdx2": -0.08, "pex1": 0.3, "pex2": 0.0,
                     "pkx1": 25.0, "pkx2": 0.0, "pkx3": -0.2},
    "lateral": {"pcy1": 1.3, "pdy1": 1.0, "pdy2": -0.08, "pey1": -0.5, "pky1": 20.0,
                "pky2": 1.8, "pvy3": 1.0},
    "aligning": {"qdz1": 0.09, "qdz2": -0.01, "qbz1": 10.0, "qcz1": 1.2, "qdz8": 0.3},
    "combined": {"rbx1": 12.0, "rbx2": 10.0, "rcx1": 1.0, "rby1": 10.0, "rby2": 10.0,
                 "rcy1": 1.05},
    "rolling": {"qsy1": 0.010, "qsy3": 0.0005, "v0": 16.7, "omega_eps": 0.5},
    "overturning": {"qsx1": 0.0, "qsx2": 0.6, "qsx3": 0.05},
    "relaxation": {"sigma_kappa": 0.12, "sigma_alpha": 0.35},
}
_KEY_GROUP = {k: g for g, kv in _DEFAULTS.items() for k in kv}
_POSITIVE = ("r0", "width", "fz0", "cz1", "cam_a", "cam_b", "cam_c", "tandem_base",
             "cam_reach", "cam_step", "pcx1", "pdx1", "pkx1", "pcy1", "pdy1", "pky1", "pky2",
             "v0", "omega_eps", "sigma_kappa", "sigma_alpha")
_NONNEG = ("cz2", "dz", "breff", "dreff", "freff", "qsy1", "qsy3")


_SCALAR_MAX_WHEELS = 8


class _VECTOR:
    """numpy functions for :func:`_kernel` on arrays."""
    sqrt, sin, cos, atan, exp, tanh, abs = (np.sqrt, np.sin, np.cos, np.arctan, np.exp, np.tanh,
                                            np.abs)

    @staticmethod
    def liftoff(rho, force):
        return np.where(rho > 0.0, np.maximum(force, 0.0), 0.0)

    @staticmethod
    def minone(a):
        return np.minimum(a, 1.0)

    @staticmethod
    def pos(a):
        return np.maximum(a, 0.0)


class _SCALAR:
    """math functions for :func:`_kernel` on Python floats."""
    sqrt, sin, cos, atan, exp, tanh, abs = (math.sqrt, math.sin, math.cos, math.atan, math.exp,
                                            math.tanh, abs)

    @staticmethod
    def liftoff(rho, force):
        return (force if force > 0.0 else 0.0) if rho > 0.0 else 0.0

    @staticmethod
    def minone(a):
        return a if a < 1.0 else 1.0

    @staticmethod
    def pos(a):
        return a if a > 0.0 else 0.0


#: parameter names in the order of the tuple that _kernel unpacks
_KERNEL_KEYS = tuple("""breff cz1 cz2 dreff dz freff fz0 omega_eps pcx1 pcy1 pdx1 pdx2 pdy1 pdy2
    pex1 pex2 pey1 pkx1 pkx2 pkx3 pky1 pky2 pvy3 qbz1 qcz1 qdz1 qdz2 qdz8 qsx1 qsx2 qsx3 qsy1
    qsy3 r0 rbx1 rbx2 rby1 rby2 rcx1 rcy1 sigma_alpha sigma_kappa v0""".split())


def _kernel(F, p, x, y, z, rx, psi, vx0, vy0, vz0, wx, wy, wz, w, sx, sy, kap, alp):
    """Tire equations for one wheel (floats, F=_SCALAR) or many (arrays, F=_VECTOR).

    ``p`` is the parameter tuple of :data:`_KERNEL_KEYS` (local names: fast on floats).

    Returns the 13-tuple (Fx, Fy, Fz, Mx, My, Mz, dkappa'/dt, dalpha'/dt, Px, Py, Pz, fz, rho):
    the spindle load in road axes, the tire-state derivative, the contact point, the normal
    load and the radial deflection.
    """
    sqrt, sin, cos, atan, exp, tanh = F.sqrt, F.sin, F.cos, F.atan, F.exp, F.tanh
    (breff, cz1, cz2, dreff, dz, freff, fz0, omega_eps, pcx1, pcy1, pdx1, pdx2, pdy1, pdy2, pex1,
     pex2, pey1, pkx1, pkx2, pkx3, pky1, pky2, pvy3, qbz1, qcz1, qdz1, qdz2, qdz8, qsx1, qsx2,
     qsx3, qsy1, qsy3, r0, rbx1, rbx2, rby1, rby2, rcx1, rcy1, sigma_alpha, sigma_kappa,
     v0) = p
    gam = -rx                                          # camber, > 0: top leans to +y
    # effective road plane normal n = (-sx, -sy, 1)/|.|
    nz = 1.0 / sqrt(1.0 + sx * sx + sy * sy)
    nx, ny = -sx * nz, -sy * nz
    # contact frame: t_x = heading projected on the plane, t_y = n x t_x
    hx, hy = cos(psi), sin(psi)
    hn = hx * nx + hy * ny
    txx, txy, txz = hx - hn * nx, hy - hn * ny, -hn * nz
    tn = 1.0 / sqrt(txx * txx + txy * txy + txz * txz)
    txx, txy, txz = txx * tn, txy * tn, txz * tn
    tyx = ny * txz - nz * txy
    tyy = nz * txx - nx * txz
    tyz = nx * txy - ny * txx
    # radial deflection: distance of the centre from the plane through (x, y, w)
    d = (z - w) * nz
    rho = r0 - d
    rho_dot = -(vz0 - sx * vx0 - sy * vy0) * nz       # plane slope ~ dw/dx (tandem)
    # radial force: progressive spring + damper, lift-off and no tension
    fz = F.liftoff(rho, cz1 * rho + cz2 * rho * rho + dz * rho_dot)
    # kinematics: centre velocity in the contact frame, spin rate about the axle (~t_y)
    vx = vx0 * txx + vy0 * txy + vz0 * txz
    vy = vx0 * tyx + vy0 * tyy + vz0 * tyz
    omega = wx * tyx + wy * tyy + wz * tyz
    # effective rolling radius (MF 6.1 [P12]): Re = R0 - rho_Fz0 (D atan(B rho_d) + F rho_d)
    rho_fz0 = fz0 / cz1
    rho_d = F.pos(rho) / rho_fz0                         # max(rho, 0) / rho_Fz0
    re = r0 - rho_fz0 * (dreff * atan(breff * rho_d) + freff * rho_d)
    vsx = vx - omega * re                                # longitudinal slip speed [m/s]
    vsy = vy                                             # lateral slip speed [m/s]
    absvx = F.abs(vx)
    # transient slip [P12 ch. 7]: sigma dk'/dt + |Vx| k' = -Vsx (same for alpha')
    dkap = (-vsx - absvx * kap) / sigma_kappa
    dalp = (-vsy - absvx * alp) / sigma_alpha
    # Magic Formula, pure slip [P12 ch. 4]
    dfz = (fz - fz0) / fz0
    mux = pdx1 + pdx2 * dfz
    ex = F.minone(pex1 + pex2 * dfz)
    bx = (pkx1 + pkx2 * dfz) * exp(pkx3 * dfz) / (pcx1 * mux)   # Kx/(C D)
    bk = bx * kap
    fx0 = mux * fz * sin(pcx1 * atan(bk - ex * (bk - atan(bk))))
    muy = pdy1 + pdy2 * dfz
    q = fz / (pky2 * fz0)
    by = 2.0 * pky1 / (pky2 * (1.0 + q * q)) / (pcy1 * muy)  # Ky/(C D), Ky=pky1 Fz0 sin(2atan q)
    ba = by * alp
    fy0 = (muy * fz * sin(pcy1 * atan(ba - pey1 * (ba - atan(ba))))
           + pvy3 * fz * gam)                                     # + camber thrust
    # combined slip weighting G = cos(C atan(B x)) [P12 ch. 4, simplified]
    fx = cos(rcx1 * atan(rbx1 * cos(atan(rbx2 * kap)) * alp)) * fx0
    fy = cos(rcy1 * atan(rby1 * cos(atan(rby2 * alp)) * kap)) * fy0
    # aligning moment: pneumatic trail t(alpha) and residual camber moment
    trail = r0 * (qdz1 + qdz2 * dfz) * cos(qcz1 * atan(qbz1 * alp)) * cos(alp)
    mz = -trail * fy + fz * r0 * qdz8 * gam
    # rolling resistance moment, opposing the spin (smooth sign)
    my = -r0 * fz * (qsy1 + qsy3 * absvx / v0) * tanh(omega / omega_eps)
    # overturning moment
    mx = r0 * fz * (qsx1 - qsx2 * gam + qsx3 * fy / fz0)
    # resultant on the spindle: F at the contact point P = C - d n, plus the moments
    fxr = fx * txx + fy * tyx + fz * nx
    fyr = fx * txy + fy * tyy + fz * ny
    fzr = fx * txz + fy * tyz + fz * nz
    rx_, ry_, rz_ = -d * nx, -d * ny, -d * nz
    return (fxr, fyr, fzr,
            ry_ * fzr - rz_ * fyr + mx * txx + my * tyx + mz * nx,
            rz_ * fxr - rx_ * fzr + mx * txy + my * tyy + mz * ny,
            rx_ * fyr - ry_ * fxr + mx * txz + my * tyz + mz * nz,
            dkap, dalp, x + rx_, y + ry_, z + rz_, fz, rho)



class TireParams:
    """Parameters of :class:`DetailedTire` (attribute per key, SI units, see config/tire.yaml).

    Build with :meth:`from_dict`; missing keys take the defaults of config/tire.yaml.
    """

    def __init__(self, **values):
        flat = {k: v for g in _DEFAULTS.values() for k, v in g.items()}
        for key, val in values.items():
            if key not in flat:
                raise ValueError(f"tire parameter {key!r} is unknown "
                                 f"(known: {', '.join(sorted(flat))})")
            flat[key] = val
        for key, val in flat.items():
            group = _KEY_GROUP[key]
            if key == "mode":
                if val not in ("tandem", "point"):
                    raise ValueError(f"tire.{group}.{key} must be 'tandem' or 'point', got {val!r}")
                setattr(self, key, val)
                continue
            try:
                fval = float(val)
            except (TypeError, ValueError):
                raise ValueError(f"tire.{group}.{key} must be a number, got {val!r}") from None
            if not math.isfinite(fval):
                raise ValueError(f"tire.{group}.{key} must be finite, got {val!r}")
            if key in _POSITIVE and fval <= 0:
                raise ValueError(f"tire.{group}.{key} must be > 0, got {fval}")
            if key in _NONNEG and fval < 0:
                raise ValueError(f"tire.{group}.{key} must be >= 0, got {fval}")
            setattr(self, key, fval)
        if self.cam_reach >= self.cam_a:
            raise ValueError(f"tire.enveloping.cam_reach ({self.cam_reach}) must be < cam_a "
                             f"({self.cam_a})")
        if self.cam_reach < 2 * self.cam_step:
            raise ValueError("tire.enveloping.cam_reach must be >= 2 cam_step")

    @classmethod
    def from_dict(cls, d):
        """Parameters from a dict: grouped as in config/tire.yaml (optionally under a top-level
        ``tire`` key) or flat ``{key: value}``. Unknown keys raise ValueError naming them."""
        if not isinstance(d, dict):
            raise ValueError(f"tire parameters must be a dict, got {type(d).__name__}")
        if set(d) == {"tire"}:
            d = d["tire"]
            if not isinstance(d, dict):
                raise ValueError("tire parameters: 'tire' must map to a dict")
        values = {}
        for key, val in d.items():
            if key in _DEFAULTS:
                if not isinstance(val, dict):
                    raise ValueError(f"tire.{key} must be a mapping of parameters")
                for sub, sval in val.items():
                    if sub not in _DEFAULTS[key]:
                        raise ValueError(f"tire.{key}.{sub} is unknown (known in {key}: "
                                         f"{', '.join(_DEFAULTS[key])})")
                    values[sub] = sval
            elif key in _KEY_GROUP:
                values[key] = val
            else:
                raise ValueError(f"tire.{key} is unknown (groups: {', '.join(_DEFAULTS)})")
        return cls(**values)

    def to_dict(self):
        """Grouped dict (the layout of config/tire.yaml)."""
        return {g: {k: getattr(self, k) for k in kv} for g, kv in _DEFAULTS.items()}

    def replace(self, **changes):
        """Copy with some parameters changed."""
        flat = {k: getattr(self, k) for k in _KEY_GROUP}
        flat.update(changes)
        return TireParams(**flat)


def mf_peak(c, e):
    """Argument ``x = B*slip`` at the peak of ``sin(C atan(x - E (x - atan x)))`` (C > 1, E < 1).

    The peak is where ``C atan(.) = pi/2``, i.e. ``x - E (x - atan x) = tan(pi/(2C))``; solved by
    Newton's method. Returns ``x``; the peak value is ``D``.
    """
    target = math.tan(math.pi / (2.0 * c))
    x = target
    for _ in range(60):
        f = x - e * (x - math.atan(x)) - target
        df = 1.0 - e * (1.0 - 1.0 / (1.0 + x * x))
        step = f / df
        x -= step
        if abs(step) < 1e-15 * max(1.0, abs(x)):
            break
    return x


class TireOutput:
    """Result of :meth:`DetailedTire.evaluate` (arrays with a leading wheel axis m).

    Attributes
    ----------
    wrench : (m, 6)        load on the spindle [N, N m], road-frame axes
    state_dot : (m, 2)     time derivative of the tire state [kappa', alpha'] [1/s]
    contact_point : (m, 3) contact point on the effective road plane [m]
    road_height : (m,)     effective road height under the wheel [m]
    fz, kappa, alpha, rho : (m,)  normal load [N], relaxed slip ratio and angle, deflection [m]
    """

    __slots__ = ("wrench", "state_dot", "contact_point", "road_height", "fz", "kappa",
                 "alpha", "rho")

    def __init__(self, **kw):
        for k, v in kw.items():
            setattr(self, k, v)


class EnvelopeCache:
    """Effective road (tandem-cam height and slopes) precomputed along fixed wheel tracks.

    Built by :meth:`DetailedTire.envelope_cache` for straight driving: wheel i is assumed to run
    along y = ``y[i]`` (its lateral motion is neglected for the road lookup, valid when it is
    small against the road's lateral correlation length, e.g. mm against the block size). Pass it
    instead of a road to :meth:`DetailedTire.evaluate`; row i serves wheel i. Between grid points
    the values are interpolated linearly exactly as the direct evaluation does, so both agree.
    """

    def __init__(self, x0, dx, w, sx, sy, y):
        self.x0, self.dx = float(x0), float(dx)
        self.w, self.sx, self.sy = w, sx, sy          # (m, n)
        self.y = np.asarray(y, dtype=float)
        self.n = w.shape[1]
        self._rows = np.arange(w.shape[0])
        self._packed = np.ascontiguousarray(np.stack([w, sx, sy], axis=-1))   # (m, n, 3)

    @property
    def x_max(self):
        """Largest x [m] covered."""
        return self.x0 + (self.n - 1) * self.dx

    def lookup(self, x):
        """(w, sx, sy) at wheel x positions ``x`` (m,) [m, -, -]."""
        s = (np.asarray(x, dtype=float) - self.x0) / self.dx
        j = np.floor(s).astype(np.int64)
        if j.min() < 0 or j.max() >= self.n - 1:
            raise ValueError(f"EnvelopeCache: x={np.asarray(x)} outside the cached range "
                             f"[{self.x0:.3f}, {self.x_max:.3f}] m")
        f = s - j
        r = self._rows[: len(j)]
        out = []
        for a in (self.w, self.sx, self.sy):
            a0 = a[r, j]
            out.append(a0 + (a[r, j + 1] - a0) * f)
        return out

    def lookup_list(self, xs):
        """Like :meth:`lookup` for a list of floats (one per wheel row); returns three lists.

        Plain-Python fast path for few wheels; same interpolation as :meth:`lookup`.
        """
        ws, sxs, sys_ = [], [], []
        x0, dx, n, packed = self.x0, self.dx, self.n, self._packed
        for i, x in enumerate(xs):
            s = (x - x0) / dx
            j = math.floor(s)
            if j < 0 or j >= n - 1:
                raise ValueError(f"EnvelopeCache: x[{i}]={x} outside the cached range "
                                 f"[{x0:.3f}, {self.x_max:.3f}] m")
            f = s - j
            (a0, b0, c0), (a1, b1, c1) = packed[i, j:j + 2].tolist()
            ws.append(a0 + (a1 - a0) * f)
            sxs.append(b0 + (b1 - b0) * f)
            sys_.append(c0 + (c1 - c0) * f)
        return ws, sxs, sys_


class DetailedTire:
    """Detailed tire model (see module docstring), vectorised over m wheels.

    Parameters
    ----------
    params : TireParams or dict
    """

    #: tire states per wheel: relaxed slip ratio kappa' [-] and slip angle alpha' [rad]
    n_state = 2

    def __init__(self, params):
        if isinstance(params, dict):
            params = TireParams.from_dict(params)
        if not isinstance(params, TireParams):
            raise ValueError(f"params must be TireParams or dict, got {type(params).__name__}")
        self.p = copy.copy(params)
        p = self.p
        self._kt = tuple(float(getattr(p, key)) for key in _KERNEL_KEYS)   # for _kernel
        # tandem-cam sampling: offsets o*step, o = -K..K; cam drop (eq. of the cam contour [S04]:
        # z_cam(xi) = b (1 - (|xi|/a)^c)^(1/c), drop = b - z_cam)
        self._step = p.cam_step
        self._k = int(math.ceil(p.cam_reach / p.cam_step))
        xi = np.arange(-self._k, self._k + 1) * p.cam_step
        self._drop = p.cam_b - p.cam_b * (1.0 - (np.abs(xi) / p.cam_a) ** p.cam_c) ** (1.0 / p.cam_c)
        # half tandem base rounded to the sampling grid (so cache and direct evaluation agree)
        self._nhalf = max(1, int(round(0.5 * p.tandem_base / p.cam_step)))
        self._lf = 2 * self._nhalf * p.cam_step        # effective tandem base [m]
        self._dy = 0.25 * p.width                      # lateral lines at y +- width/4 [m]

    # ------------------------------------------------------------------ road
    def initial_state(self, n_wheels=4):
        """Tire state of free rolling without side slip: zeros (n_wheels, 2)."""
        return np.zeros((int(n_wheels), self.n_state))

    def effective_road(self, road, x, y):
        """Effective road under wheels at (x, y) (m,): height w [m], slopes dw/dx, dw/dy [-].

        ``mode: tandem``: each of three lateral lines (y - width/4, y, y + width/4) is felt by two
        elliptical cams at x -+ l_f/2; a cam rests on the road sampled on the absolute grid
        ``k * cam_step`` (height ``max_xi(road(xc + xi) - drop(xi))``, linearly interpolated
        between grid positions of the cam centre). Effective height = mean of the two cams of the
        centre line, forward slope = their difference / l_f [S04]; lateral slope from the outer
        lines. ``mode: point``: road height at (x, y) and a level plane (single contact point,
        vertical force; the classic point follower used for comparison).
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        y = np.atleast_1d(np.asarray(y, dtype=float))
        if self.p.mode == "point":
            w = road.height(x, y)
            return w, np.zeros_like(w), np.zeros_like(w)
        k, st = self._k, self._step
        m = x.shape[0]
        # cam centres (m, 2): rear, front
        xc = x[:, None] + np.array([-1.0, 1.0]) * self._nhalf * st
        s = xc / st
        j0 = np.floor(s)
        f = s - j0
        offs = np.arange(-k, k + 2)                                     # 2K+2 samples
        xs = (j0[:, :, None] + offs) * st                               # (m, 2, 2K+2)
        ys = y[:, None] + np.array([-self._dy, 0.0, self._dy])          # (m, 3): right, c, left
        xs4 = np.broadcast_to(xs[:, None, :, :], (m, 3, 2, 2 * k + 2))
        ys4 = np.broadcast_to(ys[:, :, None, None], (m, 3, 2, 2 * k + 2))
        h = road.height(xs4, ys4)
        c0 = np.max(h[..., : 2 * k + 1] - self._drop, axis=-1)            # cam at grid j0
        c1 = np.max(h[..., 1:] - self._drop, axis=-1)                     # cam at grid j0+1
        cam = c0 + (c1 - c0) * f[:, None, :]                              # (m, 3, 2)
        wl = 0.5 * (cam[..., 0] + cam[..., 1])                            # (m, 3)
        w = wl[:, 1]
        sx = (cam[:, 1, 1] - cam[:, 1, 0]) / self._lf
        sy = (wl[:, 2] - wl[:, 0]) / (2.0 * self._dy)
        return w, sx, sy

    def envelope_cache(self, road, y, x_min, x_max):
        """Precompute the effective road along tracks y (m,) for x in [x_min, x_max] [m].

        Returns an :class:`EnvelopeCache` usable in place of ``road`` in :meth:`evaluate`.
        """
        y = np.atleast_1d(np.asarray(y, dtype=float))
        if not (np.isfinite(x_min) and np.isfinite(x_max) and x_max > x_min):
            raise ValueError(f"envelope_cache: need finite x_min < x_max, got {x_min}, {x_max}")
        st = self._step
        j_lo = int(math.floor(x_min / st)) - 1
        j_hi = int(math.ceil(x_max / st)) + 2
        xg = np.arange(j_lo, j_hi + 1) * st
        if self.p.mode == "point":
            w = np.empty((len(y), len(xg)))
            sx = np.empty_like(w)
            sy = np.empty_like(w)
            for i, yi in enumerate(y):
                w[i] = road.height(xg, np.full_like(xg, yi))
            sx[:] = 0.0
            sy[:] = 0.0
            return EnvelopeCache(xg[0], st, w, sx, sy, y)
        k, nh = self._k, self._nhalf
        pad = k + nh
        xs = np.arange(j_lo - pad, j_hi + pad + 1) * st
        n = len(xg)
        w = np.empty((len(y), n))
        sx = np.empty_like(w)
        sy = np.empty_like(w)
        for i, yi in enumerate(y):
            lines = []
            for dy in (-self._dy, 0.0, self._dy):
                h = road.height(xs, np.full_like(xs, yi + dy))
                # cam height at every grid point: max_o (h[j+o] - drop[o]), o = -K..K
                ncam = len(xs) - 2 * k
                cam = np.full(ncam, -np.inf)
                for o in range(2 * k + 1):
                    np.maximum(cam, h[o:o + ncam] - self._drop[o], out=cam)
                # cam[q] is centred at xs[q + k]; grid point xg[j] = xs[j + pad]
                rear = cam[(pad - nh - k):(pad - nh - k) + n]
                front = cam[(pad + nh - k):(pad + nh - k) + n]
                lines.append((rear, front))
            w[i] = 0.5 * (lines[1][0] + lines[1][1])
            sx[i] = (lines[1][1] - lines[1][0]) / self._lf
            wr = 0.5 * (lines[0][0] + lines[0][1])
            wlft = 0.5 * (lines[2][0] + lines[2][1])
            sy[i] = (wlft - wr) / (2.0 * self._dy)
        return EnvelopeCache(xg[0], st, w, sx, sy, y)

    # ------------------------------------------------------------------ model
    def _check(self, pos, vel, tire_state):
        pos = np.asarray(pos, dtype=float)
        vel = np.asarray(vel, dtype=float)
        st = np.asarray(tire_state, dtype=float)
        single = pos.ndim == 1
        pos2 = np.atleast_2d(pos)
        vel2 = np.atleast_2d(vel)
        st2 = np.atleast_2d(st)
        m = pos2.shape[0]
        if pos2.shape != (m, 6) or pos.ndim > 2:
            raise ValueError(f"pos must have shape (6,) or (m, 6), got {pos.shape}")
        if vel2.shape != (m, 6):
            raise ValueError(f"vel must have the shape of pos {pos.shape}, got {vel.shape}")
        if st2.shape != (m, self.n_state):
            raise ValueError(f"tire_state must have shape ({m}, {self.n_state}) "
                             f"or ({self.n_state},), got {st.shape}")
        return pos2, vel2, st2, single

    def evaluate(self, t, pos, vel, road, tire_state, *, check=True):
        """Spindle load and tire-state derivative.

        Parameters
        ----------
        t : float
            Time [s] (the model is autonomous; kept for the API).
        pos, vel : (m, 6) or (6,)
            Spindle position/velocity [m, rad], [m/s, rad/s] (DESIGN.md order).
        road : Road or EnvelopeCache
        tire_state : (m, 2) or (2,)
            [kappa', alpha'] per wheel.
        check : bool
            Validate shapes (skip inside integrators after a first checked call).

        Returns
        -------
        TireOutput
            ``wrench`` (m, 6) / (6,) and ``state_dot`` like ``tire_state``, plus contact data.
        """
        if check:
            pos, vel, st, single = self._check(pos, vel, tire_state)
            if isinstance(road, EnvelopeCache):
                if road.w.shape[0] < pos.shape[0]:
                    raise ValueError(f"road: EnvelopeCache has {road.w.shape[0]} track(s) for "
                                     f"{pos.shape[0]} wheel(s)")
            elif not callable(getattr(road, "height", None)):
                raise ValueError(f"road must be a Road or an EnvelopeCache, got "
                                 f"{type(road).__name__}")
        else:
            single = False
            st = tire_state
        m = pos.shape[0]
        if m <= _SCALAR_MAX_WHEELS:
            # few wheels: the same kernel on Python floats is several times faster than numpy
            pl, vl, sl = pos.tolist(), vel.tolist(), np.asarray(st).tolist()
            xs = [r[0] for r in pl]
            if isinstance(road, EnvelopeCache):
                w, sx, sy = road.lookup_list(xs)
            else:
                w, sx, sy = (a.tolist() for a in self.effective_road(road, pos[:, 0], pos[:, 1]))
            p = self._kt
            cols = [_kernel(_SCALAR, p, q[0], q[1], q[2], q[3], q[5], *v, wi, sxi, syi, si[0], si[1])
                    for q, v, wi, sxi, syi, si in zip(pl, vl, w, sx, sy, sl)]
            res = np.array(cols, dtype=float).T                       # (13, m)
        else:
            if isinstance(road, EnvelopeCache):
                w, sx, sy = road.lookup(pos[:, 0])
            else:
                w, sx, sy = self.effective_road(road, pos[:, 0], pos[:, 1])
            res = np.array(_kernel(_VECTOR, self._kt, pos[:, 0], pos[:, 1], pos[:, 2], pos[:, 3],
                                   pos[:, 5], *(vel[:, i] for i in range(6)), w, sx, sy,
                                   st[:, 0], st[:, 1]))
        wr = res[0:6].T
        sdot = res[6:8].T
        cp = res[8:11].T
        fz, rho = res[11], res[12]
        kap, alp = st[:, 0], st[:, 1]
        w = np.asarray(w, dtype=float)
        if single:
            return TireOutput(wrench=wr[0], state_dot=sdot[0], contact_point=cp[0],
                              road_height=w[0], fz=fz[0], kappa=kap[0], alpha=alp[0], rho=rho[0])
        return TireOutput(wrench=wr, state_dot=sdot, contact_point=cp, road_height=w, fz=fz,
                          kappa=kap, alpha=alp, rho=rho)

    def wrench(self, t, pos, vel, road, tire_state):
        """Spindle load (m, 6) or (6,) [N, N m]; see :meth:`evaluate`."""
        return self.evaluate(t, pos, vel, road, tire_state).wrench

    def state_rhs(self, t, pos, vel, road, tire_state):
        """Derivative of the tire state, shape of ``tire_state``; see :meth:`evaluate`."""
        return self.evaluate(t, pos, vel, road, tire_state).state_dot

    def static_deflection(self, fz):
        """Radial deflection [m] with the static load ``fz`` [N]: root of cz1 rho + cz2 rho^2 = fz."""
        fz = np.asarray(fz, dtype=float)
        if self.p.cz2 == 0:
            return fz / self.p.cz1
        return (-self.p.cz1 + np.sqrt(self.p.cz1 ** 2 + 4 * self.p.cz2 * fz)) / (2 * self.p.cz2)

    def effective_rolling_radius(self, rho):
        """Effective rolling radius [m] at deflection ``rho`` [m] (MF 6.1 form [P12])."""
        p = self.p
        rho_fz0 = p.fz0 / p.cz1
        rho_d = np.maximum(np.asarray(rho, dtype=float), 0.0) / rho_fz0
        return p.r0 - rho_fz0 * (p.dreff * np.arctan(p.breff * rho_d) + p.freff * rho_d)
