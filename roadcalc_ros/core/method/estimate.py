"""Step 1's guidance from a real drive's recorded sensors (issue 9): what a test vehicle records
(INS, IMU, the transducers' wheel encoders) turned into the chassis-pose and spin references of
:class:`roadcalc_ros.core.method.step1.Guide` - no ground truth, no ``--speed``.

Why guidance, and what it may distort.  Step 1 drives system A with the measured spindle loads;
without tires the car's rigid-body motion is neutral (x, y, yaw, heave) or unstable (roll,
pitch: an inverted pendulum, see ``core.method.step1``).  The Guide adds a spring-damper on the chassis
CG towards a reference pose (0.2 Hz x/y/yaw, 0.3 Hz heave/roll/pitch, damping ratio 1) and a PID
on each wheel's spin towards a spin reference (0.6 Hz for the sensor set-ups).  Along the true
motion these wrenches are ~0; a reference error e moves the rigid car by about
G(s) e, G = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2) (|G| = 0.92 at 0.5 Hz, 0.3 at 2 Hz,
0.06 at 10 Hz for w = 2 pi 0.3 Hz): the spindle motion is undistorted above the guide band only
if the reference is right there too.  So every reference channel is a complementary filter
F_L(s) [low-band signal] + F_H(s) [high-band signal], F_L + F_H = 1 exactly, with the high band
from the inertial sensors (or, where there is none, the car's own load-driven motion: a
reference held constant, i.e. a weak drift controller only).

Filters.  All filters are chains of first-order lags L = 1/(1 + tau s) discretised by the
trapezoidal rule (Tustin; no half-sample lag, unlike backward Euler), tau = 1/(2 pi f_c); never
expanded polynomials (their coefficients lose all digits for f_c << sample rate: 0.01 Hz at
1 kHz).  With tau s L = 1 - L (exact also for the trapezoidal derivative), F_L + F_H = 1
exactly:

* :class:`Comp2`, position p + rate v:  y = (2L - L^2) p + tau (L - L^2) v;
* :class:`Comp2Steep`:  y = L^2 p + tau (L + L^2) v  (F_L falls as 1/f^2 instead of 1/f: for a
  noisy low-band signal such as the accelerometers' gravity reference; a rate bias b leaves
  2 tau b);
* :class:`Comp3`, position p + acceleration a:  y = (3L - 3L^2 + L^3) p + tau^2 (L^2 - L^3) a
  (a constant acceleration bias has no steady effect);
* :class:`Comp3Steep`:  y = (3L^2 - 2L^3) p + tau^2 (L^2 + 2L^3) a  (1/f^2 tail of F_L; a bias
  b leaves 3 tau^2 b, hence the accelerometer-bias estimate below);
* :class:`Smooth2`, ramp-preserving smoother:  y = (2L - L^2) x.
Each chain starts on the first sample in the steady state of a ramp with the measured (or
start-window) rate - a Tustin lag of a ramp lags by exactly tau * slope - so the output starts
at the measurement without a transient.

What is estimated from which signal, per set-up (chassis CG, road frame; cut-offs in
:data:`ESTIMATOR_DEFAULTS`):

* **ins** (odometry + IMU): roll, pitch, yaw = odometry attitude below 0.2 Hz, gyro (Cardan
  rates) above (:class:`Comp2Steep`: the INS's white attitude noise stays out of the band);
  x, y = odometry position below 0.2 Hz, odometry velocity above; heave = odometry height
  below 0.2 Hz, the IMU's vertical acceleration above (:class:`Comp3Steep`, at the IMU point,
  lever arm with the estimated attitude; an accelerometer bias b leaves a constant 3 tau^2 b,
  ~2 cm for 0.01 m/s^2, a static offset only).  Without an IMU the odometry twist replaces the
  gyro and the heave uses the odometry's vertical velocity (:class:`Comp2`).  (The plain
  forms at 0.5 / 0.2 Hz gave 4.8 % spindle z error in the band on the 10 s shipped drive, the
  steep ones 2.1 %; a 0.1 Hz heave cut-off 0.7 % on 10 s but up to 9 % on a 3 s slice, whose
  start transient (the first odometry sample's noise) decays with tau.)
* **imu** (IMU only): roll, pitch = accelerometer gravity reference (specific force minus the
  forward acceleration from the front wheels' speed and the centripetal v psi') below 0.02 Hz,
  gyro above (:class:`Comp2Steep`), started from the start window's mean specific force and
  mean forward acceleration (quadratic fit of the rolled distance); yaw = integrated gyro;
  heave = the start height below 0.1 Hz (no height sensor: a weak drift controller only), the
  IMU's vertical acceleration above (:class:`Comp3Steep`), its bias estimated against Newton
  on the loads (low-passed at 0.01 Hz difference of the IMU's and the whole car's vertical
  acceleration, sum Fz / m - g), its start velocity such that the mean vertical velocity over
  the start window (1 s) is zero (the car stays on the road).
* **wheels** (encoders only): heave, roll, pitch = start values below 0.1 Hz, the rigid car's
  Newton-Euler on the spindle loads above (sum Fz / m - g, moments about the car's CG over the
  rigid-car inertias; roll/pitch low-passed at 3 Hz, where the rigid-car picture holds); yaw =
  front wheels' rolled-distance difference over the track, smoothed at 0.5 Hz.
* **x, y of imu and wheels**: wheel odometry (front, non-driven wheels' encoder angle + the
  carrier pitch, times the rolling radius, along the yaw) below 0.1 Hz, the forward speed
  estimate above.
* **forward speed** (drive torque, target-speed fit): the speed sensor (odometry twist or front
  encoders) below 0.1 Hz, the integrated forward acceleration above (IMU, else the loads).
* **spin** (spindle ry of each wheel): encoder angle + carrier pitch (estimated chassis pitch +
  bushing wind-up under the driver's torque) below 2 Hz (:class:`Comp3`), above it the
  load-driven wheel, ry'' = (My + share T) / I_s (system A's wheel equation): the encoder's
  counts stay out of the band where the spin guidance's derivative action would feed them in.
  The driver's torque T is F[-(My_rl + My_rr)] - kp (v - F[v]) (F: ramp-preserving smoother at
  0.5 Hz and a lag at 2 Hz): the measured torque balance of the rear wheels in the low band, the
  PI's proportional action on the speed fluctuations above (the tire's own torque fluctuations
  in My spin the wheels, they are not the driver's).

Start state (:func:`initial_state_from_guidance`): chassis pose and rates from the first
guidance row, spin from the encoders, the suspension from the quasi-static equilibrium under the
first loads and then (ins, imu) its heave / roll / pitch deflection and relative-velocity modes
fitted over ``start_fit`` (0.5 s) so that step 1 follows the inertial sensors' chassis motion
(the quasi-static start puts the dampers' share of the load into the springs; see there).

Assumed: a straight-ish drive on a road without a lasting grade (imu/wheels: no absolute
height or attitude reference exists; the start window is assumed to average the road's heave
motion out); free-rolling front wheels (traction slip of the rear, driven wheels would enter
the wheel odometry); the rolling radius (default: the shipped detailed tire's effective
rolling radius at the static front load, MF 6.1); sensors on the wrenches' clock (checked by
the io layer).  Above the cut-offs the spindle motion is not distorted because there the
reference is the inertial sensors' (ins, imu), or the load-driven rigid car's (wheels), motion,
which is the car's true motion, so the guidance wrench stays ~0 in the band; what the set-ups
lose is the band where that does not hold: imu and wheels the low band of the heave (no height
sensor, u_z correlation with the raw road drops; in the 0.5-50 Hz band it stays), wheels also
the rigid-car error of roll/pitch (carriers' relative motion) and the yaw/pitch fast parts.

Target speed of the driver (part of system A; Theorem 2 needs the same value in system AB):
fitted by least squares to the PI law T = kp (v_t - v) + ki (z_i0 + int (v_t - v)) with the
drive torque T = -(My_rl + My_rr) of the measured loads and the estimated forward speed v
(samples near the torque limit excluded, the integral frozen there).

Streaming (:class:`SensorGuideStream`): windows of wrench samples and sensor messages in,
guidance rows out; batch :func:`guidance_from_sensors` is the stream fed in one window, and every
operation is either elementwise or a sequential recursion with carried state (each lag as
``scipy.signal.lfilter`` with ``zi`` runs it), so both agree bit for bit for any window sizes.

Cost (issue 9: step 1 with sensors at most 1.2x step 1 guided by truth; measured by
``benchmarks/bench_sensors.py --cost-only``): the filters, the sensors' interpolation, the
rotations and Cardan rates run as compiled kernels (``core.kernels.estimate``, the same
operations in the same order as lfilter / the numpy expressions: bit-identical, no
scipy.signal import; ``ROADCALC_KERNELS=numpy`` runs the reference), so does the quasi-static
start solve's residual and Jacobian (the same Levenberg-Marquardt iterates; MINPACK called
through ``leastsq``, without ``least_squares``' wrappers), and the start fit's Jacobian runs
at a 4 ms step (:func:`fit_start_state`).  On the compiled path the filters read column views
in place and write into the reference's columns (strided copies of (n, 2) columns cost more
than the filters), and the kernels keep per-sample work in the loop (no array views or array
arguments per sample: they cost 2-4x the interpolation itself).  What is left on a 10 s
drive (1 kHz) is mostly arithmetic: ~2.3 ms of kernels in the estimator (sines, cosines,
tangents of the attitudes: ~1.1 ms of them), the start fit's eight step-1 runs (~2.7 ms),
and ~3 ms of Python / numpy set-up (the model, the filters' start, the fits).  A grid
sample is emitted once every sensor in use has a stamp at or after it (linear interpolation
between the two bracketing samples); :meth:`SensorGuideStream.finish` holds the last values.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from roadcalc_ros.core import kernels as _kernels_pkg   # (no numba import: kernels load lazily)
from roadcalc_ros.core.models.sensors import (ImuRecord, JointRecord, OdomRecord, SensorMount,
                                              SensorRecords)
from roadcalc_ros.core.method.step1 import Guide
from roadcalc_ros.core.models.vehicle import VehicleModel, euler_rates, rotation_zyx

__all__ = ["ESTIMATOR_DEFAULTS", "SETUPS", "Lag", "Integrator", "Accumulator", "Comp2",
           "Comp2Steep", "Comp3", "Comp3Steep", "Smooth2",
           "SensorGuideStream", "guidance_from_sensors", "fit_target_speed",
           "default_rolling_radius", "estimator_config", "initial_state_from_guidance",
           "fit_start_state", "start_fit_rows", "quasi_static_state",
           "step1_reference", "GuidanceTable"]

SETUPS = ("ins", "imu", "wheels")

#: estimator settings (cut-offs [Hz]; Guide bandwidths per set-up)
ESTIMATOR_DEFAULTS = {
    "ins": {"attitude_cutoff": 0.2, "horizontal_cutoff": 0.2, "heave_cutoff": 0.2,
            "steep": 1.0},
    "imu": {"attitude_cutoff": 0.02, "heave_cutoff": 0.1, "speed_smoothing": 1.0,
            "bias_cutoff": 0.01},
    "wheels": {"load_cutoff": 0.1, "load_attitude": 1.0, "load_attitude_cutoff": 3.0,
               "yaw_cutoff": 0.5},
    "spin_cutoff": 2.0,            # Hz, spin: encoder below, load-driven wheel above
    "speed_cutoff": 0.1,           # Hz, forward speed: sensors below, loads (Newton) above
    "start_window": 1.0,           # s, imu/wheels: initial heave (roll, pitch) rates from it
    "start_fit": 0.5,              # s, ins/imu: suspension start state fitted over it (0: off)
    "drive_torque_cutoff": 0.5,    # Hz, the driver's torque from the rear My (ramp-preserving)
    "rolling_radius": None,        # m; None: default_rolling_radius(model)
    "horizontal_bandwidth": 0.2,   # Guide, Hz
    "vertical_bandwidth": 0.3,     # Guide, Hz
    "spin_bandwidth": 0.6,         # Guide, Hz (sensor set-ups)
}


def estimator_config(config=None) -> dict:
    """:data:`ESTIMATOR_DEFAULTS` overlaid with ``config`` (validated; ValueError names the key).
    Every value is a number > 0, except ``rolling_radius`` (None: default), ``start_fit``
    (0 switches the start-state fit off) and
    ``wheels.load_attitude`` (0/1 or bool: roll/pitch of the wheels set-up from the loads)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in ESTIMATOR_DEFAULTS.items()}
    for k, v in (config or {}).items():
        if k not in out:
            raise ValueError(f"estimator config: unknown key '{k}' (allowed: "
                             f"{', '.join(sorted(out))})")
        if isinstance(out[k], dict):
            if not isinstance(v, dict):
                raise ValueError(f"estimator config: '{k}' must be a mapping")
            for kk, vv in v.items():
                if kk not in out[k]:
                    raise ValueError(f"estimator config: unknown key '{k}.{kk}' (allowed: "
                                     f"{', '.join(sorted(out[k]))})")
                if kk in ("load_attitude", "steep"):
                    if vv not in (0, 1, True, False):
                        raise ValueError(f"estimator config: '{k}.{kk}' must be 0 or 1")
                    out[k][kk] = float(vv)
                    continue
                _pos(f"{k}.{kk}", vv)
                out[k][kk] = float(vv)
        elif k == "rolling_radius" and v is None:
            out[k] = None
        elif k == "start_fit" and not isinstance(v, bool) and isinstance(v, (int, float)) \
                and v == 0:
            out[k] = 0.0
        else:
            _pos(k, v)
            out[k] = float(v)
    return out


def _pos(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"estimator config: '{name}' must be a finite number > 0, got {v!r}")


# =============================================================================== filters
def _filter(b0, b1, a1, x, z):
    """``lfilter([b0, b1], [1, a1], x, axis=0, zi=z[None])`` -> (y, new z): the compiled kernel
    (``core.kernels.estimate.lag``, the same operations in the same order: bit-identical) or,
    with ``ROADCALC_KERNELS=numpy``, lfilter itself (imported here: scipy.signal costs start-up
    time the compiled path does not pay)."""
    k = _kernels_pkg.ready("estimate")
    x = np.asarray(x, dtype=float)
    if k is None:
        from scipy.signal import lfilter
        y, zf = lfilter(np.array([b0, b1]), np.array([1.0, a1]), x, axis=0, zi=z[None])
        return y, zf[0]
    # (a column slice is read in place, not copied)
    if x.ndim == 2:
        x2 = x
    else:
        x2 = x.reshape(x.shape[0], int(np.prod(x.shape[1:], dtype=int)))
    zc = np.array(z, dtype=float)
    zs = zc.shape
    if zc.ndim != 1:
        zc = zc.reshape(-1)
    y = np.empty(x2.shape)
    k.lag(x2, float(b0), float(b1), float(a1), zc, y)
    return (y if x.ndim == 2 else y.reshape(x.shape)), (zc if zc.shape == zs else zc.reshape(zs))


def _chain(lags, x):
    """Outputs of ``lags`` applied one after the other to x (each fed the previous output),
    as a list; one compiled call (``core.kernels.estimate.chain``: the same operations) when the
    lags are equal and started, else lag by lag."""
    k = _kernels_pkg.ready("estimate")
    l0 = lags[0]
    if k is None or len(lags) > 3 or any(g.z is None or g.b0 != l0.b0 or g.a1 != l0.a1
                                         for g in lags):
        out = []
        for g in lags:
            x = g(x)
            out.append(x)
        return out
    x = np.asarray(x, dtype=float)
    cols = int(np.prod(x.shape[1:], dtype=int))
    x2 = np.ascontiguousarray(x.reshape(x.shape[0], cols))
    z = np.stack([np.asarray(g.z, dtype=float).reshape(-1) for g in lags])
    Y = np.empty((len(lags),) + x2.shape)
    k.chain(x2, float(l0.b0), float(l0.b0), float(-l0.a1), z, Y)
    for i, g in enumerate(lags):
        g.z = z[i].reshape(np.shape(g.z))
    return [y.reshape(x.shape) for y in Y]


def _comp(kind, lp, la, tau, p, a, p_const=None, out=None):
    """A complementary filter's output in one compiled pass (``core.kernels.estimate.comp``,
    kinds there; the same operations as the class's lag by lag), or None for the reference
    path (numpy mode, lags not started, inputs of other shapes).  The inputs may be strided
    views (column slices: read in place, not copied); ``out``: the array (view) to write
    the output into (m, c), else a new one."""
    k = _kernels_pkg.ready("estimate")
    if k is None:
        return None
    l0 = la[0] if lp is None else lp[0]
    b0, a1 = l0.b0, l0.a1
    a = np.asarray(a, dtype=float)
    if a.ndim != 2:
        return None
    for lags in ((la,) if lp is None else (lp, la)):
        for g in lags:
            if g.z is None or g.b0 != b0 or g.a1 != a1:
                return None
    if lp is not None:
        p = np.asarray(p, dtype=float)
        if p.shape != a.shape:
            return None
        xp = p
        zp = _zstack(lp)
        pc = np.zeros(a.shape[1])
    else:
        xp = np.zeros((1, 1))
        zp = np.zeros((len(la), 1))
        pc = np.ascontiguousarray(np.broadcast_to(p_const, (a.shape[1],)), dtype=float)
    za = _zstack(la)
    if za.shape[1] != a.shape[1] or (lp is not None and zp.shape[1] != a.shape[1]):
        return None
    if out is None:
        out = np.empty(a.shape)
    elif out.shape != a.shape:
        return None
    k.comp(kind, xp, a, len(la), float(b0), float(b0), float(-a1), zp, za, float(tau), pc, out)
    _zviews(la, za)
    if lp is not None:
        _zviews(lp, zp)
    return out


def _zstack(lags):
    """The lags' states stacked (len, c) for a compiled filter, which updates it in place.
    Issue 12: after :func:`_zviews` the lags' ``z`` are views of that array's rows: it is
    reused as it is while they still are (no copy per window); else a new stack."""
    zs = getattr(lags[0], "_zs", None)
    if zs is not None and len(zs[1]) == len(lags):
        for g, v in zip(lags, zs[1]):
            if g.z is not v:
                break
        else:
            return zs[0]
    return np.stack([np.asarray(g.z, dtype=float).reshape(-1) for g in lags])


def _zviews(lags, Z):
    """Set the lags' states to the rows of Z (views; see :func:`_zstack`)."""
    zs = getattr(lags[0], "_zs", None)
    if zs is not None and zs[0] is Z:
        return                               # (their z are these views already)
    views = tuple(Z[i].reshape(np.shape(g.z)) for i, g in enumerate(lags))
    for g, v in zip(lags, views):
        g.z = v
    lags[0]._zs = (Z, views)


def _into(out, y):
    """y, or y written into ``out`` (the filters' ``out`` argument, reference path)."""
    if out is None:
        return y
    out[...] = y
    return out


class Lag:
    """First-order lag 1/(1 + tau s), trapezoidal (Tustin), on (m, c) arrays with carried state.

    y_k = a y_{k-1} + b (x_k + x_{k-1}),  b = h/(2 tau + h),  a = (2 tau - h)/(2 tau + h).
    :meth:`start` puts it in the steady state of a ramp x0 + slope t (output x0 - tau slope).
    """

    def __init__(self, tau: float, h: float):
        if not (tau > 0 and h > 0):
            raise ValueError(f"Lag: tau and h must be > 0, got {tau!r}, {h!r}")
        self.tau, self.h = float(tau), float(h)
        self.b0 = h / (2.0 * tau + h)
        self.a1 = (2.0 * tau - h) / (2.0 * tau + h)
        self.z = None

    @classmethod
    def at(cls, cutoff_hz: float, h: float) -> "Lag":
        return cls(1.0 / (2.0 * math.pi * cutoff_hz), h)

    def start(self, x0, slope=0.0):
        x0 = np.asarray(x0, dtype=float)
        self.z = (x0 - self.tau * np.asarray(slope, dtype=float)) - self.b0 * x0

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        if self.z is None:
            self.start(x[0])
        y, self.z = _filter(self.b0, self.b0, -self.a1, x, self.z)
        return y

    def response(self, f_hz):
        """Discrete frequency response at f [Hz] (for tests)."""
        z = np.exp(1j * 2.0 * math.pi * np.asarray(f_hz) * self.h)
        return self.b0 * (1.0 + 1.0 / z) / (1.0 - self.a1 / z)


class Integrator:
    """Trapezoidal integral y_k = y_{k-1} + h/2 (x_k + x_{k-1}), starting at y0 (carried state)."""

    def __init__(self, h: float):
        self.h = float(h)
        self.z = None

    def start(self, y0, x0):
        self.z = np.asarray(y0, dtype=float) - 0.5 * self.h * np.asarray(x0, dtype=float)

    def __call__(self, x):
        y, self.z = _filter(0.5 * self.h, 0.5 * self.h, -1.0, x, self.z)
        return y


class Accumulator:
    """Running sum y_k = y_{k-1} + x_k, starting at y_{-1} = y0 (carried state)."""

    def __init__(self):
        self.z = None

    def start(self, y0):
        self.z = np.asarray(y0, dtype=float)

    def __call__(self, x):
        y, self.z = _filter(1.0, 0.0, -1.0, x, self.z)
        return y


class Comp2:
    """Second-order complementary filter y = (2L - L^2) p + tau (L - L^2) v (module text)."""

    def __init__(self, cutoff_hz: float, h: float):
        self.l1, self.l2, self.l3, self.l4 = (Lag.at(cutoff_hz, h) for _ in range(4))
        self.tau = self.l1.tau

    def start(self, p0, v0):
        p0, v0 = np.asarray(p0, dtype=float), np.asarray(v0, dtype=float)
        self.l1.start(p0, v0)
        self.l2.start(p0 - self.tau * v0, v0)
        self.l3.start(v0)
        self.l4.start(v0)

    def __call__(self, p, v, out=None):
        y = _comp(0, (self.l1, self.l2), (self.l3, self.l4), self.tau, p, v, out=out)
        if y is not None:
            return y
        a, b = _chain((self.l1, self.l2), p)
        c, d = _chain((self.l3, self.l4), v)
        return _into(out, (2.0 * a - b) + self.tau * (c - d))


class Comp3:
    """Third-order complementary filter y = (3L - 3L^2 + L^3) p + tau^2 (L^2 - L^3) a;
    ``p`` None: the position part is the constant given to :meth:`start`."""

    def __init__(self, cutoff_hz: float, h: float, with_position: bool = True):
        self.tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        self.lp = [Lag.at(cutoff_hz, h) for _ in range(3)] if with_position else None
        self.la = [Lag.at(cutoff_hz, h) for _ in range(3)]
        self.p_const = None

    def start(self, p0, v0, a0):
        p0, v0 = np.asarray(p0, dtype=float), np.asarray(v0, dtype=float)
        if self.lp is None:
            self.p_const = p0
        else:
            for i, lag in enumerate(self.lp):
                lag.start(p0 - i * self.tau * v0, v0)
        for lag in self.la:
            lag.start(a0)

    def __call__(self, p, a, out=None):
        y = _comp(3, None, self.la, self.tau, None, a, self.p_const, out=out) \
            if self.lp is None else _comp(2, self.lp, self.la, self.tau, p, a, out=out)
        if y is not None:
            return y
        m1, m2, m3 = _chain(self.la, a)
        acc = (self.tau * self.tau) * (m2 - m3)
        if self.lp is None:
            return _into(out, self.p_const + acc)
        q1, q2, q3 = _chain(self.lp, p)
        return _into(out, ((3.0 * q1 - 3.0 * q2) + q3) + acc)


class Comp2Steep(Comp2):
    """Second-order complementary filter with a 1/f^2 tail of the position path:
    y = L^2 p + tau (L + L^2) v  (F_L = 1/(1 + tau s)^2, F_H = 1 - F_L; a rate bias b gives a
    constant error 2 tau b).  For a noisy low-band signal (the accelerometers' gravity
    reference).  The same four lags and start as :class:`Comp2`, combined otherwise."""

    def __call__(self, p, v, out=None):
        y = _comp(1, (self.l1, self.l2), (self.l3, self.l4), self.tau, p, v, out=out)
        if y is not None:
            return y
        a = _chain((self.l1, self.l2), p)[1]
        c, d = _chain((self.l3, self.l4), v)
        return _into(out, a + self.tau * (c + d))


class Comp3Steep(Comp3):
    """Third-order complementary filter with a 1/f^2 tail of the position path:
    y = (3L^2 - 2L^3) p + tau^2 (L^2 + 2 L^3) a  (F_L = (1 + 3 tau s)/(1 + tau s)^3); an
    acceleration bias b gives a constant error 3 tau^2 b (hence the bias estimate).  The same
    six lags and start as :class:`Comp3` with its position path, combined otherwise."""

    def __call__(self, p, a, out=None):
        y = _comp(4, self.lp, self.la, self.tau, p, a, out=out)
        if y is not None:
            return y
        m1, m2, m3 = _chain(self.la, a)
        q1, q2, q3 = _chain(self.lp, p)
        return _into(out, (3.0 * q2 - 2.0 * q3) + (self.tau * self.tau) * (m2 + 2.0 * m3))


class Smooth2:
    """Ramp-preserving second-order smoother y = (2L - L^2) x."""

    def __init__(self, cutoff_hz: float, h: float):
        self.l1, self.l2 = Lag.at(cutoff_hz, h), Lag.at(cutoff_hz, h)

    def start(self, x0, slope):
        x0, slope = np.asarray(x0, dtype=float), np.asarray(slope, dtype=float)
        self.l1.start(x0, slope)
        self.l2.start(x0 - self.l1.tau * slope, slope)

    def __call__(self, x):
        a, b = _chain((self.l1, self.l2), x)
        return 2.0 * a - b


# =============================================================================== helpers
_DEFAULT_TIRE = []


def default_rolling_radius(model: VehicleModel, tire_params=None) -> float:
    """Effective rolling radius [m] of the front tire at its static load (MF 6.1 form of the
    detailed tire, ``tire_params`` dict or the shipped defaults)."""
    from roadcalc_ros.core.models.tire import DetailedTire, TireParams
    if tire_params:
        tire = DetailedTire(TireParams.from_dict(tire_params))
    else:                  # the shipped defaults: the same tire every call, built once
        if not _DEFAULT_TIRE:
            _DEFAULT_TIRE.append(DetailedTire(TireParams.from_dict({})))
        tire = _DEFAULT_TIRE[0]
    fz = float(model.static_wheel_loads()[0, 2])
    return float(tire.effective_rolling_radius(tire.static_deflection(fz)))


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


class _Buffer:
    """Stamps + columns of one sensor still needed for interpolation."""

    def __init__(self, name, width):
        self.name, self.width = name, width
        self.t = np.empty(0)
        self.v = np.empty((0, width))
        self.done = False

    def add(self, t, v):
        if t.size == 0:
            return
        if self.t.size and t[0] <= self.t[-1]:
            raise ValueError(f"SensorGuideStream: {self.name} stamps not increasing across "
                             f"windows ({self.t[-1]!r} -> {t[0]!r} s)")
        if self.t.size == 0:     # (v: a stacked copy already, see push)
            self.t, self.v = np.array(t, dtype=float), np.asarray(v, dtype=float)
            return
        self.t = np.concatenate((self.t, t))
        self.v = np.concatenate((self.v, v), axis=0)

    @property
    def last(self):
        return self.t[-1] if self.t.size else -math.inf

    def at(self, tk):
        """Linear interpolation at times tk (held constant outside the buffer)."""
        from roadcalc_ros.core import kernels
        k = kernels.ready("estimate")
        if k is not None and self.t.size:    # compiled: the same formula (bit-identical)
            out = np.empty((tk.size, self.width))
            k.interp(np.ascontiguousarray(self.t, dtype=float),
                     np.ascontiguousarray(self.v, dtype=float),
                     np.ascontiguousarray(tk, dtype=float), out)
            return out
        ts, vs = self.t, self.v
        j = np.searchsorted(ts, tk, side="right") - 1
        out = np.empty((tk.size, self.width))
        lo = j < 0
        hi = j >= ts.size - 1
        mid = ~(lo | hi)
        out[lo] = vs[0]
        out[hi] = vs[-1]
        jm = j[mid]
        w = (tk[mid] - ts[jm]) / (ts[jm + 1] - ts[jm])
        out[mid] = vs[jm] + (vs[jm + 1] - vs[jm]) * w[:, None]
        return out

    def drop_before(self, tk):
        """Forget samples not needed for times >= tk (keep the bracketing one)."""
        j = int(np.searchsorted(self.t, tk, side="right")) - 1
        if j > 0:
            self.t = self.t[j:]
            self.v = self.v[j:]


def _hstack2(a, b):
    """``np.hstack((a, b))`` of two (n, ka), (n, kb) arrays (the same copy, fewer calls)."""
    ka = a.shape[1]
    v = np.empty((a.shape[0], ka + b.shape[1]))
    v[:, :ka] = a
    v[:, ka:] = b
    return v


def _rows(a, m):
    return np.ascontiguousarray(np.broadcast_to(a, (m,) + np.shape(a)))


# Row-wise products written out elementwise: BLAS / einsum kernels may sum in a different order
# for different numbers of rows, which would break streaming == batch bit for bit.
def _kernels():
    return _kernels_pkg.ready("estimate")


def _rot(eta):
    """rotation_zyx of rows (n, 3): compiled (the same products) or the reference."""
    k = _kernels()
    if k is None:
        return rotation_zyx(eta)
    R = np.empty((eta.shape[0], 3, 3))
    k.rotation(np.ascontiguousarray(eta, dtype=float), R)
    return R


def _euler_rates(eta, w):
    """euler_rates of rows (n, 3), (n, 3): compiled (the same operations) or the reference."""
    k = _kernels()
    if k is None or np.shape(eta) != np.shape(w):
        return euler_rates(eta, w)
    out = np.empty((w.shape[0], 3))
    k.euler_rates(np.ascontiguousarray(eta, dtype=float), np.ascontiguousarray(w, dtype=float),
                  out)
    return out


def _rot_rates(eta, w):
    """(_rot(eta), _euler_rates(eta, w)) in one compiled pass (the same values)."""
    k = _kernels()
    if k is None or np.shape(eta) != np.shape(w):
        return rotation_zyx(eta), euler_rates(eta, w)
    R, out = np.empty((eta.shape[0], 3, 3)), np.empty((eta.shape[0], 3))
    k.rotation_rates(np.ascontiguousarray(eta, dtype=float),
                     np.ascontiguousarray(w, dtype=float), R, out)
    return R, out


def _mat_vec(R, v):
    """R (n, 3, 3) times v (n, 3) or (3,) -> (n, 3)."""
    v = np.asarray(v, dtype=float)
    k = _kernels()
    if k is not None:
        out = np.empty((R.shape[0], 3))
        k.mat_vec(np.ascontiguousarray(R), np.ascontiguousarray(v.reshape(-1, 3)), out)
        return out
    if v.ndim == 1:
        return R[:, :, 0] * v[0] + R[:, :, 1] * v[1] + R[:, :, 2] * v[2]
    return R[:, :, 0] * v[:, 0:1] + R[:, :, 1] * v[:, 1:2] + R[:, :, 2] * v[:, 2:3]


def _row3(R, i, v):
    """Row i of R (n, 3, 3) dotted with v (n, 3) or (3,) -> (n,)."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return R[:, i, 0] * v[0] + R[:, i, 1] * v[1] + R[:, i, 2] * v[2]
    return R[:, i, 0] * v[:, 0] + R[:, i, 1] * v[:, 1] + R[:, i, 2] * v[:, 2]


def _attitude_project(att, fb, r, g):
    """``(ax, az, lever)`` (n,) each, with R = _rot(att): the forward specific force
    (R fb)_x cos(yaw) + (R fb)_y sin(yaw), the vertical (R fb)_z - g, the height of the lever
    (R r)_z; one compiled pass (``core.kernels.estimate.attitude_project``, the same products,
    R not stored) or the reference below."""
    k = _kernels()
    if k is not None:
        n = att.shape[0]
        ax, az, lever = np.empty(n), np.empty(n), np.empty(n)
        k.attitude_project(np.ascontiguousarray(att, dtype=float),
                           np.ascontiguousarray(fb, dtype=float),
                           np.ascontiguousarray(r, dtype=float), float(g), ax, az, lever)
        return ax, az, lever
    R = _rot(att)
    a_r = _mat_vec(R, fb)
    ax = a_r[:, 0] * np.cos(att[:, 2]) + a_r[:, 1] * np.sin(att[:, 2])
    return ax, _row3(R, 2, fb) - g, _row3(R, 2, r)


def _times_const(x, M):
    """Rows x (n, 3) mapped by a constant 3x3 M: (M x_k)_k -> (n, 3)."""
    k = _kernels()
    if k is not None:
        out = np.empty((x.shape[0], 3))
        k.times_const(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(M, dtype=float),
                      out)
        return out
    return x[:, 0:1] * M[:, 0] + x[:, 1:2] * M[:, 1] + x[:, 2:3] * M[:, 2]


def _sum4(a):
    """Sum over the wheel axis of (n, 4), left to right."""
    return ((a[:, 0] + a[:, 1]) + a[:, 2]) + a[:, 3]


# =============================================================================== stream
class SensorGuideStream:
    """Guidance rows from windows of wrenches and sensor messages (module text).

    Parameters
    ----------
    model : VehicleModel
        System A (geometry, masses, bushings; its target speed is not used here).
    t0, h : float
        Time of the first wrench sample and the sample period [s] (grid t0 + k h).
    setup : "ins" | "imu" | "wheels"
    config : dict, optional
        Estimator settings (:func:`estimator_config`).
    mount : SensorMount, optional
        IMU / INS mounting (default: at the CG).

    Attributes
    ----------
    n_received, n_emitted : int
        Wrench samples pushed / guidance rows returned.
    speed : list of float
        Estimated forward speed per emitted row (target-speed fit).
    """

    def __init__(self, model: VehicleModel, t0: float, h: float, setup: str, *, config=None,
                 mount: SensorMount | None = None, with_imu: bool = True):
        if not isinstance(model, VehicleModel):
            raise ValueError(f"SensorGuideStream: 'model' must be a VehicleModel, got "
                             f"{type(model).__name__}")
        if setup not in SETUPS:
            raise ValueError(f"SensorGuideStream: setup must be one of {', '.join(SETUPS)}, "
                             f"got {setup!r}")
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
            raise ValueError(f"SensorGuideStream: 'h' must be > 0, got {h!r}")
        self.model, self.t0, self.h, self.setup = model, float(t0), float(h), setup
        self.cfg = estimator_config(config)
        self.mount = mount or SensorMount()
        rr = self.cfg["rolling_radius"]
        self.rolling_radius = float(rr) if rr is not None else default_rolling_radius(model)
        self.g = model.g
        self.Rm = rotation_zyx(np.asarray(self.mount.imu_rpy, dtype=float))
        self.r_imu = np.asarray(self.mount.imu_position, dtype=float)
        self.r_odom = np.asarray(self.mount.odom_position, dtype=float)
        self.track = float(abs(model.r0[0, 1] - model.r0[1, 1]))
        self.share = model.drive_share.copy()
        self.k_ry = model.k_rot[:, 1].copy()
        self.with_imu = setup == "imu" or (setup == "ins" and bool(with_imu))
        self.uses = {"ins": ("odom", "imu", "joints") if self.with_imu else ("odom", "joints"),
                     "imu": ("imu", "joints"), "wheels": ("joints",)}[setup]
        self._buf = {"odom": _Buffer("odometry", 12), "imu": _Buffer("imu", 6),
                     "joints": _Buffer("joint states", 8)}
        self._yaw_unwrap = Accumulator()       # odometry yaw unwrapped on arrival
        self._yaw_last = None
        self._wr = np.empty((0, 4, 6))         # wrench samples not yet processed (sample-major)
        p = model.params
        mu, r0 = model.m_u, model.r0
        Ich = p.chassis_inertia
        self.m_tot = float(p.total_mass)
        # rigid-car inertias about the chassis CG (as step1's guidance)
        self.I_car = np.array([Ich[0] + float(np.sum(mu * (r0[:, 1] ** 2 + r0[:, 2] ** 2))),
                               Ich[1] + float(np.sum(mu * (r0[:, 0] ** 2 + r0[:, 2] ** 2)))])
        self.I_s = model.I_s.copy()
        self.start_window = self.cfg["start_window"] if setup in ("imu", "wheels") else 0.0
        self.n_received = 0
        self.n_emitted = 0
        self.speed = []
        self._speed_chunks = None              # batch: the speed as arrays instead of the list
        self.first = None                      # dict of row-0 quantities (initial state)
        self._finished = False
        self._started = False

    # ------------------------------------------------------------------ input
    def _add_odom(self, rec: OdomRecord):
        yaw = rec.rpy[:, 2]
        if self._yaw_last is None:
            self._yaw_unwrap.start(np.array([0.0]))
            d = np.concatenate(([yaw[0]], _wrap(np.diff(yaw))))
        else:
            d = _wrap(np.diff(np.concatenate(([self._yaw_last], yaw))))
        self._yaw_last = float(yaw[-1])
        yu = self._yaw_unwrap(d[:, None])
        # [position, roll, pitch, unwrapped yaw, linear, angular] (n, 12): the columns copied
        v = np.empty((yaw.size, 12))
        v[:, 0:3] = rec.position
        v[:, 3:5] = rec.rpy[:, :2]
        v[:, 5:6] = yu
        v[:, 6:9] = rec.linear
        v[:, 9:12] = rec.angular
        self._buf["odom"].add(rec.t, v)

    def push(self, wrench_window, odom: OdomRecord | None = None, imu: ImuRecord | None = None,
             joints: JointRecord | None = None):
        """Add wrench samples (4, m, 6) and sensor messages (any may be None or empty); returns
        ``(first_index, reference (k, 6), spin_reference (k, 4))`` for the rows now ready."""
        if self._finished:
            raise ValueError("SensorGuideStream.push: stream already finished")
        w = np.asarray(wrench_window, dtype=float)
        if w.ndim != 3 or w.shape[0] != 4 or w.shape[2] != 6:
            raise ValueError(f"SensorGuideStream.push: 'wrench_window' must have shape (4, m, 6),"
                             f" got {w.shape}")
        # (sample-major; a view of the window when nothing is pending, what stays pending after
        # _advance is copied: the caller may reuse its array)
        self._wr = w.transpose(1, 0, 2) if self._wr.shape[0] == 0 else \
            np.concatenate((self._wr, w.transpose(1, 0, 2)), axis=0)
        self.n_received += w.shape[1]
        if odom is not None and odom.t.size:
            self._add_odom(odom)
        if imu is not None and imu.t.size and self.with_imu:
            self._buf["imu"].add(imu.t, _hstack2(imu.gyro, imu.accel))
        if joints is not None and joints.t.size:
            self._buf["joints"].add(joints.t, _hstack2(joints.angle, joints.rate))
        out = self._advance(final=False)
        if self._wr.shape[0] and self._wr.base is not None:
            self._wr = self._wr.copy()         # (pending samples owned, see above)
        return out

    def finish(self):
        """Rows of the remaining wrench samples (sensor values held past their last stamp)."""
        if self._finished:
            return self.n_emitted, np.empty((0, 6)), np.empty((0, 4))
        self._finished = True
        return self._advance(final=True)

    def waiting_for(self) -> float | None:
        """Issue 12 (live): the sensor time every stream in use must reach (a message stamped at
        or after it) before the next row can be emitted, or None when no wrench sample waits
        for a row; a caller that gets sensor messages one by one pushes when they reach it
        (not on a timer). A lower bound: a push at it may still emit nothing (the start window)."""
        if self._finished or self.n_received <= self.n_emitted:
            return None
        t = self.t0 + self.n_emitted * self.h
        if not self._started:
            t = max(t, self.t0 + self.start_window)
        return t

    # ------------------------------------------------------------------ processing
    def _ready(self, final):
        n = self.n_received
        if final:
            return n
        lim = math.inf
        for s in self.uses:
            lim = min(lim, self._buf[s].last)
        if lim == -math.inf:
            return self.n_emitted
        # rows k with t0 + k h <= lim, with the same arithmetic as the row times (no tolerance:
        # a row exactly at a sensor stamp must see the same bracket as in one batch)
        k = max(0, int(math.floor((lim - self.t0) / self.h)) + 1)
        while k > 0 and self.t0 + (k - 1) * self.h > lim:
            k -= 1
        while self.t0 + k * self.h <= lim:
            k += 1
        k = min(n, k)
        if not self._started and (k - 1) * self.h < self.start_window:
            return self.n_emitted           # the start estimates need the whole start window
        return max(self.n_emitted, k)

    def _advance(self, final):
        k1 = self._ready(final)
        k0 = self.n_emitted
        if k1 <= k0:
            return k0, np.empty((0, 6)), np.empty((0, 4))
        for s in self.uses:
            if self._buf[s].t.size == 0:
                raise ValueError(f"SensorGuideStream: no {self._buf[s].name} received "
                                 f"(set-up {self.setup!r} needs them)")
        tk = self.t0 + np.arange(k0, k1) * self.h        # (the same formula as in _ready)
        W = self._wr[:k1 - k0]
        self._wr = self._wr[k1 - k0:]
        ref, spin, speed = self._compute(tk, W)
        self.n_emitted = k1
        if self._speed_chunks is not None:
            self._speed_chunks.append(speed)
        else:
            self.speed.extend(speed.tolist())
        if not final:
            tn = self.t0 + k1 * self.h
            for b in self._buf.values():
                b.drop_before(tn)
        return k0, ref, spin

    def _compute(self, tk, W):
        m = tk.size
        h, cfg, setup = self.h, self.cfg, self.setup
        T = -(W[:, 2, 4] + W[:, 3, 4])           # drive torque from the rear spindles' My
        self._ax = None                          # IMU forward acceleration (set below)
        self._v_est = None                       # speed estimate of this chunk (once)
        J = self._buf["joints"].at(tk)
        ang, rate = J[:, :4], J[:, 4:]
        use_imu = self.with_imu
        kern = _kernels()
        if use_imu and kern is not None:    # compiled: interpolated and rotated in one pass
            b = self._buf["imu"]
            om, fb = np.empty((m, 3)), np.empty((m, 3))
            kern.interp_imu(np.ascontiguousarray(b.t, dtype=float),
                            np.ascontiguousarray(b.v, dtype=float),
                            np.ascontiguousarray(tk, dtype=float), self.Rm, om, fb)
        elif use_imu:
            I = self._buf["imu"].at(tk)
            om = _times_const(I[:, :3], self.Rm)            # chassis axes
            fb = _times_const(I[:, 3:], self.Rm)
        Re = self.rolling_radius
        first = not self._started
        if setup == "ins":
            if kern is not None and use_imu:   # compiled: one pass, the same operations
                b = self._buf["odom"]
                rpy, rates, pcg, v_road, zp_o = (np.empty((m, 3)), np.empty((m, 3)),
                                                 np.empty((m, 3)), np.empty((m, 3)),
                                                 np.empty(m))
                kern.ins_pose(np.ascontiguousarray(b.t, dtype=float),
                              np.ascontiguousarray(b.v, dtype=float),
                              np.ascontiguousarray(tk, dtype=float), om, self.r_odom,
                              self.r_imu, rpy, rates, pcg, v_road, zp_o)
                Ro = _rot(rpy[:1]) if first else None
            else:
                kern = None
                O = self._buf["odom"].at(tk)
                pos, rpy, lin, angv = O[:, 0:3], O[:, 3:6], O[:, 6:9], O[:, 9:12]
                w = om if use_imu else angv
                Ro, rates = _rot_rates(rpy, w)
                pcg = pos - _mat_vec(Ro, self.r_odom)
                v_cg_b = lin - np.cross(angv, self.r_odom)
                v_road = _mat_vec(Ro, v_cg_b)
            if first:
                c = cfg["ins"]
                C2 = Comp2Steep if c["steep"] else Comp2
                self._att = C2(c["attitude_cutoff"], h)
                self._xy = C2(c["horizontal_cutoff"], h)
                self._att.start(rpy[0], rates[0])
                self._xy.start(pcg[0, :2], v_road[0, :2])
                if use_imu:
                    self._z = (Comp3Steep if c["steep"] else Comp3)(c["heave_cutoff"], h)
                    zp0 = pcg[0, 2] + (Ro[0] @ self.r_imu)[2]
                    self._z.start(np.array([zp0]), v_road[0, 2:3], np.zeros(1))
                else:
                    self._z = Comp2(c["heave_cutoff"], h)
                    self._z.start(pcg[0, 2:3], v_road[0, 2:3])
            if kern is not None:    # compiled: attitude_project + the speed in one pass
                # (the filters write into the reference's columns, read in place)
                ref = np.empty((m, 6))
                att = self._att(rpy, rates, out=ref[:, 3:6])
                self._xy(pcg[:, :2], v_road[:, :2], out=ref[:, 0:2])
                self._ax, az, lever, speed = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
                kern.ins_attitude(att, np.ascontiguousarray(fb), self.r_imu, float(self.g),
                                  v_road, self._ax, az, lever, speed)
                zp = self._z(zp_o[:, None], az[:, None])[:, 0]
                np.subtract(zp, lever, out=ref[:, 2])
            else:
                att = self._att(rpy, rates)
                xy = self._xy(pcg[:, :2], v_road[:, :2])
                cpsi, spsi = np.cos(att[:, 2]), np.sin(att[:, 2])
                if use_imu:
                    self._ax, az, lever = _attitude_project(att, fb, self.r_imu, self.g)
                    zp_o = pcg[:, 2] + _row3(Ro, 2, self.r_imu)
                    zp = self._z(zp_o[:, None], az[:, None])[:, 0]
                    z = zp - lever
                else:
                    z = self._z(pcg[:, 2:3], v_road[:, 2:3])[:, 0]
                speed = v_road[:, 0] * cpsi + v_road[:, 1] * spsi
                ref = np.column_stack((xy, z, att))
            rate0 = np.concatenate((v_road[0], rates[0])) if first else None   # (start only)
        elif setup == "imu":
            c = cfg["imu"]
            vw = Re * (0.5 * (rate[:, 0] + rate[:, 1]) + om[:, 1])
            if first:
                # start window: mean forward acceleration from a quadratic fit of the front
                # wheels' rolled distance (encoder counts average out), gravity reference of
                # the start attitude from the mean specific force minus that acceleration
                # The mean acceleration over the window is the speed difference of its ends
                # over its length: the speeds from straight-line fits of the rolled distance
                # (encoder angle + the carrier's pitch, here the gyros' pitch change: the car
                # squats at the start) over the first and last tenth of a second, whose
                # midpoints bound the span the means are taken over.  (A quadratic fit of the
                # whole window, i.e. a constant acceleration, read 0.13 m/s^2 = 13 mrad of
                # pitch low on the shipped drive, whose driver accelerates unevenly.)  The
                # gravity reference then gives the span's mean attitude, not the first
                # sample's: the gyros' attitude change from the first sample (its mean over the
                # span) is taken off.
                nw = min(m, int(round(self.start_window / h)) + 1)
                tt = (tk[:nw] - tk[0])
                r0 = _euler_rates(np.zeros((1, 3)), om[:nw])[:, :2]
                d = np.concatenate((np.zeros((1, 2)),
                                    np.cumsum(0.5 * h * (r0[1:] + r0[:-1]), axis=0)))
                Sw = Re * (0.5 * (ang[:nw, 0] + ang[:nw, 1]) + d[:, 1])
                ne = max(2, min(nw // 4, int(round(0.1 / h)) + 1))
                if nw >= 8:
                    v_a = np.polyfit(tt[:ne], Sw[:ne], 1)[0]
                    v_b = np.polyfit(tt[nw - ne:], Sw[nw - ne:], 1)[0]
                    ia, ib = (ne - 1) // 2, nw - ne + (ne - 1) // 2
                    span = slice(ia, ib + 1)
                    a_mean = (v_b - v_a) / (0.5 * (tt[nw - ne] + tt[nw - 1] - tt[0] - tt[ne - 1]))
                    # start speed of the state: the first tenth's fitted speed taken back to
                    # the first sample (one sample's encoder rate is off by counts: 0.04 m/s)
                    self._v_start = float(v_a - a_mean * 0.5 * (tt[0] + tt[ne - 1]))
                else:
                    span, a_mean = slice(0, nw), 0.0
                    self._v_start = float(vw[0])
                fm = np.mean(fb[span], axis=0)
                gm = fm - np.array([a_mean, np.mean(vw[span] * om[span, 2]), 0.0])
                tilt_mean = np.array([math.atan2(gm[1], gm[2]),
                                      math.atan2(-gm[0], math.hypot(gm[1], gm[2]))])
                self._tilt0 = tilt_mean - np.mean(d[span], axis=0)
                self._vlag = Lag.at(c["speed_smoothing"], h)
                self._vlag.start(vw[0:1], np.array([a_mean]))
            vs = self._vlag(vw[:, None])[:, 0]
            kern = _kernels()
            if kern is not None:          # compiled: the same operations (bit-identical)
                tilt, rates = np.empty((m, 3)), np.empty((m, 3))
                kern.gravity_tilt(np.ascontiguousarray(fb), np.ascontiguousarray(om),
                                  np.ascontiguousarray(vw), np.ascontiguousarray(vs),
                                  float(self._vlag.tau), tilt, rates)
            else:
                vdot = (vw - vs) / self._vlag.tau
                gb = fb - np.column_stack((vdot, vs * om[:, 2], np.zeros(m)))
                tilt = np.column_stack((np.arctan2(gb[:, 1], gb[:, 2]),
                                        np.arctan2(-gb[:, 0], np.hypot(gb[:, 1], gb[:, 2])),
                                        np.zeros(m)))
                rates = euler_rates(tilt, om)
            if first:
                self._att = Comp2Steep(c["attitude_cutoff"], h)
                self._att.start(self._tilt0, rates[0, :2])
                self._yaw = Integrator(h)
                self._yaw.start(np.zeros(1), rates[0, 2:3])
            if kern is not None:    # (the filters write into the reference's columns)
                ref = np.empty((m, 6))
                rp = self._att(tilt[:, :2], rates[:, :2], out=ref[:, 3:5])
                psi = self._yaw(rates[:, 2:3])[:, 0]
                ref[:, 5] = psi
                att = ref[:, 3:6]
            else:
                rp = self._att(tilt[:, :2], rates[:, :2])
                psi = self._yaw(rates[:, 2:3])[:, 0]
                att = np.column_stack((rp, psi))
            if kern is not None:          # compiled: the yaw's cosine and sine in the same pass
                self._ax, az, lever = np.empty(m), np.empty(m), np.empty(m)
                cs = (np.empty(m), np.empty(m))
                kern.attitude_yaw(att, np.ascontiguousarray(fb), self.r_imu, float(self.g),
                                  self._ax, az, lever, cs[0], cs[1])
            else:
                self._ax, az, lever = _attitude_project(att, fb, self.r_imu, self.g)
                cs = (np.cos(psi), np.sin(psi))
            S = Re * (0.5 * (ang[:, 0] + ang[:, 1]) + rp[:, 1])
            if first:
                self._init_level(tk[0], vw[0], T[0])
            az = az - self._accel_bias(az, W, first, c["bias_cutoff"])
            if first:
                self._vz0 = self._start_velocity(az[:, None])[0]
                self._z = Comp3Steep(c["heave_cutoff"], h)
                self._zp = np.array([self._z0 + lever[0]])
                self._z.start(self._zp, np.array([self._vz0]), np.zeros(1))
            if kern is not None:
                np.subtract(self._z(_rows(self._zp, m), az[:, None])[:, 0], lever,
                            out=ref[:, 2])
                self._odometry_xy(S, psi, vw, W, first, cs, out=ref[:, 0:2])
            else:
                z = self._z(_rows(self._zp, m), az[:, None])[:, 0] - lever
                xy = self._odometry_xy(S, psi, vw, W, first, cs)
                ref = np.column_stack((xy, z, att))
            speed = vw
            v0 = self._v_start
            rate0 = np.array([v0 * math.cos(psi[0]), v0 * math.sin(psi[0]), self._vz0,
                              rates[0, 0], rates[0, 1], rates[0, 2]])
        else:   # wheels
            vw = Re * 0.5 * (rate[:, 0] + rate[:, 1])
            yaw_rate = Re * (rate[:, 1] - rate[:, 0]) / self.track
            # yaw from the front wheels' rolled-distance difference (angles, not the noisy
            # differenced rates), smoothed (ramp-preserving) at yaw_cutoff
            yaw_raw = Re * (ang[:, 1] - ang[:, 0]) / self.track
            if first:
                self._yaw0 = yaw_raw[0]
                self._yaw = Smooth2(cfg["wheels"]["yaw_cutoff"], h)
                self._yaw.start(np.zeros(1), np.zeros(1))
                self._init_level(tk[0], vw[0], T[0])
            psi = self._yaw((yaw_raw - self._yaw0)[:, None])[:, 0]
            # heave, roll, pitch of the rigid car from Newton-Euler on the loads (above the cut-off)
            Td = self._drive_torque(T, W, first, vw)
            acc = self._load_accelerations(W, Td[:, 0])
            if not cfg["wheels"]["load_attitude"]:
                acc[:, 1:] = 0.0      # roll / pitch held at 0 (module text)
            else:                     # rigid-car roll / pitch only below load_attitude_cutoff
                if first:
                    self._att_lp = Lag.at(cfg["wheels"]["load_attitude_cutoff"], h)
                    self._att_lp.start(acc[0, 1:])
                acc[:, 1:] = self._att_lp(acc[:, 1:])
            if first:
                v0 = self._start_velocity(acc)
                self._hrp = Comp3Steep(cfg["wheels"]["load_cutoff"], h)
                self._hrp_p = np.array([self._z0, 0.0, 0.0])
                self._hrp.start(self._hrp_p, v0, np.zeros(3))
                self._v0_hrp = v0
            if _kernels() is not None:    # (the filters write into the reference's columns)
                ref = np.empty((m, 6))
                hrp = self._hrp(_rows(self._hrp_p, m), acc, out=ref[:, 2:5])
                ref[:, 5] = psi
                S = Re * (0.5 * (ang[:, 0] + ang[:, 1]) + hrp[:, 2])
                self._odometry_xy(S, psi, vw, W, first, (np.cos(psi), np.sin(psi)),
                                  out=ref[:, 0:2])
            else:
                hrp = self._hrp(_rows(self._hrp_p, m), acc)
                S = Re * (0.5 * (ang[:, 0] + ang[:, 1]) + hrp[:, 2])
                xy = self._odometry_xy(S, psi, vw, W, first, (np.cos(psi), np.sin(psi)))
                ref = np.column_stack((xy, hrp, psi))
            speed = vw
            v0 = self._v0_hrp
            rate0 = np.array([vw[0] * math.cos(psi[0]), vw[0] * math.sin(psi[0]), v0[0], v0[1],
                              v0[2], 0.0])
        # spin reference: encoder + carrier pitch (chassis pitch + wind-up under the drive torque)
        # (the wind-up follows the driver's smooth torque, not the tire's torque fluctuations
        # in My, which spin the wheel: low-passed at drive_torque_cutoff)
        if setup != "wheels":
            Td = self._drive_torque(T, W, first, speed)
        kern = _kernels()
        if kern is not None and J.flags.c_contiguous and ref.flags.c_contiguous and \
                Td.flags.c_contiguous:    # compiled: the same operations in one pass
            ry, ry_acc = np.empty((m, 4)), np.empty((m, 4))
            kern.spin_inputs(ref, Td, J, W[:, :, 4], self.share / self.k_ry, self.share,
                             self.I_s, ry, ry_acc)
        else:
            cp = ref[:, 4:5] - (self.share / self.k_ry)[None, :] * Td
            ry = ang + cp
            # spindle ry acceleration of the load-driven wheel: (My + share T) / I_s (system
            # A's wheel equation), the high band of the spin reference above spin_cutoff
            ry_acc = (W[:, :, 4] + self.share[None, :] * Td) / self.I_s[None, :]
        if first:
            pitch_rate = rate0[4]
            self._spin = Comp3(cfg["spin_cutoff"], h)
            self._spin.start(ry[0], rate[0] + pitch_rate, np.zeros(4))
            self.first = {"t": float(tk[0]), "reference": ref[0].copy(), "rate": rate0.copy(),
                          "spin": ry[0].copy(), "spin_rate": (rate[0] + pitch_rate).copy(),
                          "speed": float(speed[0]) if setup != "imu" else self._v_start,
                          "drive_torque": float(T[0])}
            self._started = True
        spin = self._spin(ry, ry_acc)
        if first:
            self.first["spin"] = spin[0].copy()
        return ref, spin, speed

    def _speed(self, speed, W, first):
        """Forward speed: the speed sensor below speed_cutoff, above it the integrated IMU
        forward acceleration (without an IMU: Newton on the loads, rigid car, x); once per chunk."""
        if self._v_est is not None:
            return self._v_est
        ax = self._ax if self._ax is not None else _sum4(W[:, :, 0]) / self.m_tot
        if first:
            self._v_comp = Comp2(self.cfg["speed_cutoff"], self.h)
            self._v_comp.start(speed[0:1], ax[0:1])
        self._v_est = self._v_comp(speed[:, None], ax[:, None])[:, 0]
        return self._v_est

    def _odometry_xy(self, S, psi, speed, W, first, cs, out=None):
        """x, y of the wheel odometry (below speed_cutoff) with the fast part from the speed
        estimate :meth:`_speed` along the yaw estimate (``cs``: its cosine and sine); ``out``:
        the (m, 2) array (view) to write them into."""
        xy_w = self._odometry(S, psi, first, cs)
        v = self._speed(speed, W, first)
        vxy = np.column_stack((v * cs[0], v * cs[1]))
        if first:
            self._xy = Comp2(self.cfg["speed_cutoff"], self.h)
            self._xy.start(xy_w[0], vxy[0])
        return self._xy(xy_w, vxy, out=out)

    def _accel_bias(self, az, W, first, cutoff):
        """Vertical accelerometer bias against Newton on the loads (whole car, sum Fz / m - g):
        their difference low-passed at ``cutoff``, started from its mean over the start window
        (the first chunk holds the whole window, see ``_ready``)."""
        an = _sum4(W[:, :, 2]) / self.m_tot - self.g
        if first:
            nw = min(az.size, int(round(self.start_window / self.h)) + 1)
            self._blag = Lag.at(cutoff, self.h)
            self._blag.start(np.array([np.mean(az[:nw] - an[:nw])]))
        return self._blag((az - an)[:, None])[:, 0]

    def _drive_torque(self, T, W, first, speed):
        """The driver's torque, estimated from T = -(My_rl + My_rr) and the forward speed v:
        F[T] - kp (v - F[v]), F = ramp-preserving smoother at drive_torque_cutoff followed by a
        lag at 4x that.  The low band is the measured torque balance of the rear wheels; above
        it the tire's torque fluctuations in My spin the wheels (they are not the driver's), and
        the driver's own fast part is its proportional action on the speed fluctuations.
        Computed once per chunk (first call with the speed)."""
        # forward speed with its fast part from the IMU's forward acceleration (without an IMU:
        # Newton on the loads, rigid car): the speed sensors' noise (INS twist, encoder counts)
        # stays below speed_cutoff
        if self._v_est is None:
            speed = self._speed(speed, W, first)
        else:
            speed = self._v_est
        if first:
            c = self.cfg["drive_torque_cutoff"]
            self._t_f = [Smooth2(c, self.h), Lag.at(4.0 * c, self.h)]
            self._t_f[0].start(np.array([T[0], speed[0]]), np.zeros(2))
            self._t_f[1].start(np.array([T[0], speed[0]]))
        kern = _kernels()
        s2, lg = self._t_f
        if kern is not None and s2.l1.b0 == s2.l2.b0 and s2.l1.a1 == s2.l2.a1:
            # compiled: the same operations in one pass
            pair = (s2.l1, s2.l2)
            zs = _zstack(pair)                    # (updated in place by the kernel)
            zl = np.array(lg.z, dtype=float).reshape(-1)
            Td = np.empty((T.size, 1))
            kern.drive_torque(np.ascontiguousarray(T, dtype=float),
                              np.ascontiguousarray(speed, dtype=float), float(s2.l1.b0),
                              float(-s2.l1.a1), zs, float(lg.b0), float(-lg.a1), zl,
                              float(self.model.params.kp), Td)
            _zviews(pair, zs)
            lg.z = zl.reshape(np.shape(lg.z))
            return Td
        x = np.column_stack((T, speed))
        y = self._t_f[1](self._t_f[0](x))
        Td = y[:, 0:1] - self.model.params.kp * (speed - y[:, 1])[:, None]
        return Td

    def _load_accelerations(self, W, Td):
        """Heave, roll and pitch accelerations (m, 3) of the rigid car from the spindle loads:
        sum Fz / m - g, (sum y Fz - z Fy + Mx) / I_x, (sum z Fx - x Fz - T) / I_y (the drive
        torque is internal between carrier and wheel; the chassis feels -T)."""
        # moment arms from the whole car's CG (the chassis CG offset by the carriers' masses)
        r0 = self.model.r0 - np.sum(self.model.m_u[:, None] * self.model.r0, axis=0) / self.m_tot
        az = _sum4(W[:, :, 2]) / self.m_tot - self.g
        mx = _sum4(r0[None, :, 1] * W[:, :, 2] - r0[None, :, 2] * W[:, :, 1] + W[:, :, 3])
        my = _sum4(r0[None, :, 2] * W[:, :, 0] - r0[None, :, 0] * W[:, :, 2])
        return np.column_stack((az, mx / self.I_car[0], (my - Td) / self.I_car[1]))

    def _start_velocity(self, acc):
        """Initial rates (c,) such that the mean rate over the start window is zero (the car
        stays on the road): -mean of the trapezoidal integral of acc (m, c) over the window."""
        nw = min(acc.shape[0], int(round(self.start_window / self.h)) + 1)
        if nw < 2:
            return np.zeros(acc.shape[1])
        a = acc[:nw]
        dv = np.concatenate((np.zeros((1, a.shape[1])),
                             np.cumsum(0.5 * self.h * (a[1:] + a[:-1]), axis=0)))
        return -np.mean(dv, axis=0)

    def _init_level(self, t0, v0, T0):
        """Start height of the CG for set-ups without a height sensor: that of system A's
        equilibrium start (the car's absolute height is free without tires)."""
        self._z0 = float(self.model.params.cg_height)

    def _odometry(self, S, psi, first, cs):
        """Wheel odometry: x, y = sum over samples of (cos psi, sin psi) dS from 0."""
        if first:
            self._S_last = S[0]
            self._xacc = Accumulator()
            self._xacc.start(np.zeros(2))
        kern = _kernels()
        acc = self._xacc
        if kern is not None and acc.z is not None and np.size(acc.z) == 2:
            # compiled: the same operations in one pass
            z = np.array(acc.z, dtype=float).reshape(-1)
            xy = np.empty((S.size, 2))
            kern.odometry(np.ascontiguousarray(S, dtype=float), float(self._S_last),
                          np.ascontiguousarray(cs[0], dtype=float),
                          np.ascontiguousarray(cs[1], dtype=float), 1.0, 0.0, -1.0, z, xy)
            acc.z = z.reshape(np.shape(acc.z))
            self._S_last = S[-1]
            return xy
        dS = np.diff(np.concatenate(([self._S_last], S)))
        self._S_last = S[-1]
        return self._xacc(np.column_stack((cs[0] * dS, cs[1] * dS)))

    # ------------------------------------------------------------------ outputs
    @property
    def start_fit_window(self) -> float:
        """Seconds of the start-state fit (:func:`fit_start_state`; 0: none, set-up wheels)."""
        return float(self.cfg["start_fit"]) if self.setup in ("ins", "imu") else 0.0

    def start_fit_input(self, wrench, reference, spin_reference):
        """The ``start`` argument of :func:`initial_state_from_guidance` from the first
        samples of the drive (wrench (4, m, 6), guidance rows (m, 6), (m, 4); m at least
        ``start_fit_rows(self.start_fit_window, self.h)`` unless the drive is shorter), or None
        when the set-up has no fit."""
        win = self.start_fit_window
        if win <= 0.0:
            return None
        m = start_fit_rows(win, self.h)
        proto = self.guide(np.zeros((2, 6)), np.zeros((2, 4)))
        return {"h": self.h, "window": win, "wrench": np.asarray(wrench)[:, :m],
                "reference": np.asarray(reference)[:m],
                "spin_reference": np.asarray(spin_reference)[:m],
                "guide": {"horizontal_bandwidth": proto.horizontal_bandwidth,
                          "vertical_bandwidth": proto.vertical_bandwidth,
                          "spin_bandwidth": proto.spin_bandwidth}}

    def guide(self, reference, spin_reference) -> Guide:
        """The set-up's :class:`Guide` with given reference arrays."""
        c = self.cfg
        return Guide(horizontal_bandwidth=c["horizontal_bandwidth"],
                     vertical_bandwidth=c["vertical_bandwidth"], reference=reference,
                     spin_reference=spin_reference, spin_bandwidth=c["spin_bandwidth"])


def initial_state_from_guidance(model: VehicleModel, wrench0, first: dict, *,
                                start: dict | None = None) -> np.ndarray:
    """System-A start state consistent with the guidance's first row, and (``start`` given)
    with the guidance's and the loads' first ``start_fit`` seconds.

    What comes from which signal:

    * chassis pose and its rates: the guidance's first row (``first``: the estimator's
      reference, i.e. the INS / IMU / encoders at the first sample), rotated and moved there;
    * wheel spin angles and rates: the spin reference and the encoders (``first``);
    * driver integrator: the first drive torque -(My_rl + My_rr) at the fitted target speed;
    * suspension (the carriers' position and velocity relative to the chassis): first the
      quasi-static equilibrium under the first measured loads (``VehicleModel.initial_state``:
      each carrier at rest relative to the chassis point it sits at, so spindle load + carrier
      weight = suspension force and the spring / bump-stop characteristic gives the
      deflection).  That is not the car's state: at 50 km/h the carriers move relative to the
      chassis at ~0.2 m/s, and the damper carries part of the load (c v ~ 0.5-1 kN), which
      the quasi-static solve puts into the spring: the deflections come out 10-25 mm off on
      the shipped drive.  The relative velocity is not observable from one sample of loads
      (the carriers' equation m_u d'' + c d' + k d = f(t) has a decaying free solution for any
      start), but it is from the chassis' measured motion over the next tenths of a second:
      a wrong start puts a suspension-force pulse of the carriers' time constants (c/k ~ 0.1
      s, m_u/c ~ 0.01 s) on the chassis, which the inertial sensors see and the load-driven
      model does not.  So with ``start`` (:func:`fit_start_state`) the four carriers' vertical
      deflections and relative vertical velocities (chassis axes) are fitted by Gauss-Newton
      so that step 1 over the start window follows the guidance's heave, roll and pitch,
      each detrended (mean and slope over the window removed: what is left of the
      reference's low-band errors, the INS position noise of the first sample, the IMU set-up's
      start velocity, is an offset and a slope there; the pulse is not).  Fitted are the
      heave, roll and pitch modes of the deflections and relative velocities (6 numbers);
      the warp mode (fl + rr - fr - rl) moves no chassis coordinate and keeps its
      quasi-static value (a weak prior keeps the fit away from the unobservable).  Set-ups ``ins`` and ``imu`` only: the wheels-only reference is
      itself the rigid car's motion from the loads (it has no information on the carriers'
      relative motion), so it keeps the quasi-static start.

    Parameters
    ----------
    model : VehicleModel
        With the driver's target speed.
    wrench0 : (4, 6) first measured spindle loads
    first : dict
        :attr:`SensorGuideStream.first`.
    start : dict, optional
        ``h`` (sample period), ``wrench`` (4, m, 6), ``reference`` (m, 6), ``spin_reference``
        (m, 4) of the first m >= :func:`start_fit_rows` samples, ``guide`` (Guide keywords:
        bandwidths), ``window`` [s]; see :func:`fit_start_state`.
    """
    x = _quasi_static(model, float(first["speed"]), np.asarray(wrench0, dtype=float))
    ref = np.asarray(first["reference"], dtype=float)
    P = x[0:15].reshape(5, 3).copy()
    eta = x[15:30].reshape(5, 3).copy()
    Rr = rotation_zyx(ref[3:])
    from roadcalc_ros.core.models.sensors import cardan_from_matrix
    P = ref[:3] + (P - P[0]) @ Rr.T
    eta = cardan_from_matrix(Rr[None] @ rotation_zyx(eta))
    x[0:15] = P.ravel()
    x[15:30] = eta.ravel()
    # all bodies move rigidly with the chassis at the estimated velocity and body rates (the
    # suspension's own velocities are not observable from the sensors)
    rate = np.asarray(first["rate"], dtype=float)
    from roadcalc_ros.core.models.sensors import body_rates
    wb = body_rates(ref[3:], rate[3:])
    w_road = Rr @ wb
    x[30:45] = (rate[:3] + np.cross(w_road, P - P[0])).ravel()
    Rb = rotation_zyx(eta)
    x[45:60] = np.einsum("nji,j->ni", Rb, w_road).ravel()
    x[60:64] = np.asarray(first["spin"]) - eta[1:, 1]
    x[64:68] = np.asarray(first["spin_rate"])
    if start is not None and float(start.get("window", 0.0)) > 0.0:
        x = fit_start_state(model, x, float(start["h"]), start["wrench"], start["reference"],
                            start["spin_reference"], start.get("guide") or {},
                            window=float(start["window"]))[0]
    return x


def _quasi_static(model: VehicleModel, speed: float, wrench0) -> np.ndarray:
    """``model.initial_state(speed, wrench0)``; its residual and Jacobian compiled
    (``core.kernels.estimate.qs_resid`` / ``qs_jac``) in the same Levenberg-Marquardt (MINPACK
    lmder with least_squares' arguments), so the same state bit for bit, unless ``ROADCALC_KERNELS=numpy`` or the loads are not finite (the
    reference says so)."""
    from roadcalc_ros.core import kernels
    k = kernels.ready("estimate") if wrench0.shape == (4, 6) and np.all(np.isfinite(wrench0)) \
        and math.isfinite(speed) else None
    if k is None:
        return model.initial_state(speed, wrench0)
    return quasi_static_state(model, speed, wrench0, k)


def quasi_static_state(model: VehicleModel, speed: float, wheel_loads, k=None) -> np.ndarray:
    """``model.initial_state(speed, wheel_loads)`` (given finite loads (4, 6)) with the
    residual and its forward-difference Jacobian compiled (kernel module ``k``, default
    ``core.kernels.estimate``): ``VehicleModel.initial_state``'s build and residual with the
    chassis level (its rotation the identity), the Jacobian with scipy's '2-point' steps; the
    same least_squares(method='lm') run, the same iterates (test/test_estimate_kernels.py).
    MINPACK's lmder is called as leastsq calls it (``core.numerics.minpack``: without importing
    scipy.optimize, ~0.2 s of a ``roadcalc invert``)."""
    from roadcalc_ros.core.models import vehicle as V
    from roadcalc_ros.core.numerics.minpack import lmder
    if k is None:
        from roadcalc_ros.core.kernels import estimate as k
    speed = float(speed)
    wl = np.ascontiguousarray(wheel_loads, dtype=float)
    base = model._design_state(speed)
    base[V._I_ZI] = 1.0
    p = model.params
    T_need = -float(wl[2, 4] + wl[3, 4])
    T_need = min(max(T_need, -p.torque_limit), p.torque_limit)
    e = model.target_speed - speed
    zi0 = (T_need - p.kp * e) / p.ki if p.ki > 0.0 else 0.0
    saved = (model.target_speed, p)
    try:   # packed with the solve's driver: target = speed, drive torque T_need
        model.target_speed = speed
        model.params = V._DriverOverride(p, T_need)
        sc, r0, wp = k.qs_setup(model)
    finally:
        model.target_speed, model.params = saved
    z_wc = float(model._z_wc_design)
    x = np.empty(base.size)
    xd = np.empty(base.size)

    def fun(qc):
        out = np.empty(25)
        k.qs_resid(np.ascontiguousarray(qc, dtype=float), base, z_wc, wl, sc, r0, wp, x, xd, out)
        return out

    def jac(qc):
        J = np.empty((25, 25))
        k.qs_jac(np.ascontiguousarray(qc, dtype=float), base, z_wc, wl, sc, r0, wp, J)
        return J

    # MINPACK's lmder as least_squares(method='lm', ...) calls it (the same tolerances,
    # max_nfev, factor 100, diag None: x_scale 'jac'), through leastsq, which calls it without
    # least_squares' wrappers and extra evaluations around it: the same iterates
    q, ier = lmder(fun, jac, np.zeros(25), ftol=1e-15, xtol=1e-15, gtol=1e-15, maxfev=2000,
                   factor=100.0, diag=None)
    if ier not in (1, 2, 3, 4):      # (least_squares would say so; let it)
        from scipy.optimize import least_squares
        q = least_squares(fun, np.zeros(25), jac=jac, method="lm", xtol=1e-15, ftol=1e-15,
                          gtol=1e-15, max_nfev=2000).x
    x0 = base.copy()
    x0[0:3] = (0.0, 0.0, p.cg_height + q[0])
    P0 = x0[0:3].copy()
    for j in range(4):
        x0[3 + 3 * j:6 + 3 * j] = P0 + (model.r0[j] + q[1 + 3 * j:4 + 3 * j])
    x0[15:18] = 0.0
    x0[18:30] = 0.0 + q[13:25]
    x0[V._I_ZI] = zi0
    return x0


#: start-state fit (:func:`fit_start_state`): Gauss-Newton steps (chord: one Jacobian), the
#: finite-difference steps of the deflection [m] and relative velocity [m/s], the interval of
#: the residual's samples [s], the Jacobian runs' step [s] (0: the drive's), the second step's
#: residual change from those runs (False: a run at the drive's step), the residual's run at
#: p = 0 at the drive's step (False: at the Jacobian's step too), and the prior's scales
#: [m, m/s] (against the unobservable warp)
_FIT = {"iterations": 2, "steps": (1e-3, 1e-2), "every": 0.02, "jacobian_step": 0.004,
        "coarse_update": True, "fine_residual": False,
        "prior": (0.05, 0.5),
        "prior_weight": 1e-5}


def start_fit_rows(window: float, h: float) -> int:
    """Samples (guidance rows and wrench samples) :func:`fit_start_state` needs for a fit
    over ``window`` seconds at sample period ``h`` (0 when the fit is off)."""
    if not window > 0.0:
        return 0
    return int(round(window / h)) + 3


#: the fitted suspension modes (rows: heave, roll, pitch; columns fl fr rl rr): orthonormal,
#: orthogonal to the warp (1, -1, -1, 1) / 2, which moves no chassis coordinate
_MODES = 0.5 * np.array([[1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 1.0, -1.0], [1.0, 1.0, -1.0, -1.0]])


def _shift_carriers(x0, p, ez=None):
    """x0 with the carriers moved along the chassis z axis by the deflection modes p[:3] and
    their velocities relative to the chassis changed by the modes p[3:] (:data:`_MODES`);
    ``ez``: the chassis z axis of x0 if known.  (Carrier j's three coordinates, 3 + 3 j + c
    and 33 + 3 j + c, each get dz[j] ez[c] added: one product and one sum per entry.)"""
    x = x0.copy()
    if ez is None:
        ez = rotation_zyx(x0[15:18])[:, 2]
    dz, dv = p[:3] @ _MODES, p[3:] @ _MODES
    x[3:15] += (dz[:, None] * ez[None, :]).ravel()
    x[33:45] += (dv[:, None] * ez[None, :]).ravel()
    return x


#: detrending projectors of the start-state fit by (residual samples, window samples): they
#: depend on nothing else (the same matrix every call, built once)
_DETREND = {}


def _detrend_projector(ks, m):
    key = (int(ks[0]), int(ks[-1]), int(ks.size), int(m))
    P = _DETREND.get(key)
    if P is None:
        A = np.column_stack((np.ones(ks.size), (ks - ks[0]) / float(m)))
        P = np.eye(ks.size) - A @ np.linalg.pinv(A)
        P.flags.writeable = False
        if len(_DETREND) > 64:
            _DETREND.clear()
        _DETREND[key] = P
    return P


def fit_start_state(model: VehicleModel, x0, h: float, wrench, reference, spin_reference,
                    guide: dict, *, window: float = 0.5):
    """The carriers' vertical deflections and relative velocities of the start state fitted
    to the guidance over the first ``window`` seconds (:func:`initial_state_from_guidance`
    says why).  Returns ``(x0, p)``: the state and the 6 corrections along the chassis z axis
    (heave, roll, pitch modes of the four deflections [m], then of the relative velocities
    [m/s], :data:`_MODES`; the warp mode is left as it is).

    Residual: step 1 (the set-up's Guide with ``reference[:m]``, ``spin_reference[:m]``) from
    the corrected state, its chassis heave, roll x half track, pitch x half wheelbase [m]
    against the reference every 0.02 s over the window, each detrended; Jacobian by forward
    differences once (chord iterations), two steps.  Every run is at a 4 ms step (:data:`_FIT`
    ``jacobian_step``; every 4th sample of loads and guidance, within RK4's stability limit of
    ~7 ms, test/test_failures.py): the residual's at p = 0, the Jacobian's, and the second
    step's change of the residual from p = 0 (``fine_residual``: the residual's run at the
    drive's step instead).  The perturbations' response is the suspension's (c/k ~ 0.1 s,
    m_u/c ~ 0.01 s), which the coarse step resolves: against a fit at the drive's step the
    fitted deflection modes move by < 0.3 % (< 0.1 mm), the velocity modes by < 2.5 % (the
    fast m_u/c part spans ~2.5 coarse steps; 0.4 % with the residual at the drive's step), the
    spindle z error in the band and the study's Fz errors not in their 3rd digit (shipped
    drive, bench_sensors.py; the coarse runs not finite: the drive's step).  Cost: eight step-1
    runs over the window at 4 ms, ~4 ms of CPU for 0.5 s at 1 kHz (was nine at 1 kHz, 0.05 s;
    then one at 1 kHz and eight at 4 ms; issue 9's cost aim); a drive shorter than the window
    is fitted over what there is (at least 10 samples, else ``x0`` unchanged).
    """
    from roadcalc_ros.core.method.step1 import Step1Stream
    w = np.asarray(wrench, dtype=float)
    ref = np.asarray(reference, dtype=float)
    spin = np.asarray(spin_reference, dtype=float)
    m = min(int(round(window / h)), w.shape[1] - 3, ref.shape[0] - 3, spin.shape[0] - 3)
    if m < 10:
        return np.asarray(x0, dtype=float).copy(), np.zeros(6)
    g = Guide(reference=ref[:m + 3], spin_reference=spin[:m + 3], **dict(guide))
    every = max(1, int(round(_FIT["every"] / h)))
    ks = np.arange(every, m + 1, every)
    track = float(abs(model.r0[0, 1] - model.r0[1, 1]))
    base = float(abs(model.r0[0, 0] - model.r0[2, 0]))
    scale = np.array([1.0, 0.5 * track, 0.5 * base])
    target = ref[ks][:, 2:5] * scale
    P = _detrend_projector(ks, m)                        # detrending projector

    from roadcalc_ros.core import kernels
    ka = kernels.ready("system_a")
    direct = {}
    x0 = np.asarray(x0, dtype=float)
    ez0 = rotation_zyx(x0[15:18])[:, 2]
    n_state = model.n_state

    def run_direct(p, stride):
        # the compiled loop of Step1Stream._advance called as the stream calls it (the same
        # arguments: the same states), without a stream per run
        if stride not in direct:
            gg = g if stride == 1 else g_c
            ww = w[:, :m + 3] if stride == 1 else w_c
            st = Step1Stream(model, h * stride, x0, guide=gg, t0=0.0)
            args = ka.step1_setup(st)
            nn = ww.shape[1]
            k_stop = nn - 2 if stride == 1 else nn
            # (X, XD: every row written by each run; the rows read are copied out)
            direct[stride] = (args, np.ascontiguousarray(ww.transpose(1, 0, 2)), nn, k_stop,
                              np.zeros(st._x.size), np.empty((k_stop, st._x.size)),
                              np.empty((k_stop, st._x.size)), ks // stride, float(h * stride))
        args, W, nn, k_stop, xs, X, XD, rows, hs = direct[stride]
        xs[:n_state] = _shift_carriers(x0, p, ez0)
        ka.step1_advance(W, xs, 0, k_stop, nn, 0, hs, *args, X, XD)
        return X[rows, :n_state]

    def run(p, stride):
        # one window: the states at samples 0..m + 1 are those of pushes up to each k + 2
        # (streaming == batch), the sample k's state the same as s.state after them
        if ka is not None and g.spin_reference is not None:
            return run_direct(p, stride)
        if stride == 1:
            s = Step1Stream(model, h, _shift_carriers(x0, p), guide=g, t0=0.0)
            s.record = []
            s.push(w[:, :m + 3])
            return np.concatenate(s.record)[ks]
        s = Step1Stream(model, h * stride, _shift_carriers(x0, p), guide=g_c, t0=0.0)
        s.record = []
        s.push(w_c)
        s.finish()          # (the last intervals' one-sided rule: after the last sample used)
        return np.concatenate(s.record)[ks // stride]

    def resid(p, stride=1):
        out = run(p, stride)[:, [2, 15, 16]] * scale
        return (P @ (out - target)).ravel()

    # the Jacobian from runs at a coarser step (every stride-th sample of loads and guidance;
    # RK4 stays stable to ~7 ms, and the response to the start state's carrier modes is
    # carried by the suspension's modes, c/k ~ 0.1 s, m_u/c ~ 0.01 s); the residual's too
    # unless _FIT["fine_residual"]
    stride = max(1, int(round(_FIT["jacobian_step"] / h)))
    if every % stride or stride == 1:
        stride = 1
    else:
        w_c = w[:, :m + 3:stride]
        g_c = Guide(reference=ref[:m + 3:stride], spin_reference=spin[:m + 3:stride],
                    **dict(guide))
    prior = 1.0 / np.repeat(np.asarray(_FIT["prior"], dtype=float), 3)
    lam = _FIT["prior_weight"]
    steps = np.repeat(np.asarray(_FIT["steps"], dtype=float), 3)
    p = np.zeros(6)
    fine = stride == 1 or _FIT["fine_residual"]
    rj = None if stride == 1 else resid(p, stride)
    r = resid(p) if fine else rj
    if rj is None:
        rj = r
    J = np.empty((r.size, 6))
    for j in range(6):
        dp = np.zeros(6)
        dp[j] = steps[j]
        J[:, j] = (resid(dp, stride) - rj) / steps[j]
    if stride > 1 and not (np.all(np.isfinite(J)) and np.all(np.isfinite(rj))):
        stride = 1                 # the coarse step did not hold: at the drive's step
        if not fine:
            r = resid(p)
        rj = r
        for j in range(6):
            dp = np.zeros(6)
            dp[j] = steps[j]
            J[:, j] = (resid(dp) - r) / steps[j]
    Ja = np.vstack((J, lam * np.diag(prior)))
    pinv = np.linalg.pinv(Ja)
    r0 = r
    for it in range(_FIT["iterations"]):
        if it:      # the fine residual's change from p = 0 as the coarse runs see it
            r = resid(p) if stride == 1 or not _FIT["coarse_update"] else \
                r0 + (resid(p, stride) - rj)
        p = p - pinv @ np.concatenate((r, lam * prior * p))
    return _shift_carriers(x0, p, ez0), p


def fit_target_speed(t, speed, torque, model: VehicleModel) -> float:
    """Driver target speed [m/s] by least squares on the PI law (module text).

    Parameters
    ----------
    t, speed, torque : (n,) sample times [s], forward speed [m/s], total drive torque [N m]
    model : VehicleModel (kp, ki, torque limit)
    """
    p = model.params
    t, v, T = (np.asarray(a, dtype=float) for a in (t, speed, torque))
    k = _kernels()
    if k is not None and p.ki > 0 and t.ndim == 1 and v.shape == t.shape == T.shape \
            and t.size:
        # compiled: the mask, the conditional integrals and x, b in one pass (the same
        # operations as below)
        ok, x, b = np.empty(t.size, dtype=bool), np.empty(t.size), np.empty(t.size)
        k.target_speed_terms(t, v, T, float(0.98 * p.torque_limit), float(p.kp), float(p.ki),
                             ok, x, b)
    else:
        ok = np.abs(T) < 0.98 * p.torque_limit
        x = b = None
    if ok.sum() < 10:
        raise ValueError("fit_target_speed: the drive torque is at its limit on nearly every "
                         "sample; the driver's target speed cannot be fitted")
    if x is None:
        dt = np.diff(t, prepend=t[0])
        # integral of (v_t - v) over the unsaturated samples only (conditional integration)
        tau = np.cumsum(np.where(ok, dt, 0.0))
        Iv = np.cumsum(np.where(ok, 0.5 * (v + np.concatenate(([v[0]], v[:-1]))) * dt, 0.0))
    # least squares of b = vt (kp + ki tau) + ki zi over the unsaturated samples: a straight
    # line in x = kp + ki tau, solved centred (the intercept's column is constant); without an
    # integral action b = kp vt
    wk = ok.astype(float)
    nk = float(np.sum(wk))
    if p.ki > 0:
        if x is None:
            x = p.kp + p.ki * tau
            b = T + p.kp * v + p.ki * Iv
        xc = x - float(wk @ x) / nk
        bc = b - float(wk @ b) / nk
        sxx = float(wk @ (xc * xc))
        vt = float(wk @ (xc * bc)) / sxx if sxx > 0.0 else math.nan
    else:
        vt = float(wk @ (T + p.kp * v)) / nk / p.kp
    if not math.isfinite(vt) or vt < 0:
        raise ValueError(f"fit_target_speed: fitted target speed {vt!r} m/s is not plausible")
    return vt


def _records_for(setup, records):
    need = {"ins": ("odom",), "imu": ("imu",), "wheels": ()}[setup]
    for n in need + ("joints",):
        if getattr(records, n) is None:
            what = {"odom": "odometry (/chassis/odom)", "imu": "IMU (/chassis/imu)",
                    "joints": "wheel angles (/spindle/joint_states)"}[n]
            raise ValueError(f"guidance from sensors: set-up {setup!r} needs the {what}, "
                             f"the drive has none")


def guidance_summary(s: SensorGuideStream, setup: str, vt: float, n: int, speed, guide) -> dict:
    """The guidance record's summary (the whole and the streamed invert write the same):
    set-up, fitted target speed, rolling radius, samples, mean speed, cut-offs, guide gains."""
    return {"setup": setup, "target_speed": vt, "target_speed_kmh": vt * 3.6,
            "rolling_radius": s.rolling_radius, "samples": int(n),
            "mean_speed": float(np.mean(speed)),
            "cutoffs": {k: v for k, v in s.cfg.get(setup, {}).items()},
            "guide": {"horizontal_bandwidth": guide.horizontal_bandwidth,
                      "vertical_bandwidth": guide.vertical_bandwidth,
                      "spin_bandwidth": guide.spin_bandwidth}}


def guidance_from_sensors(records: SensorRecords, t, wrench, model, setup: str = "auto", *,
                          config=None, mount: SensorMount | None = None):
    """Step 1's guidance from recorded sensors (module text): ``(Guide, info)``.

    Parameters
    ----------
    records : SensorRecords
    t : (n,) uniform wrench sample times [s]
    wrench : (4, n, 6) spindle loads [N, N m]
    model : VehicleModel or merged vehicle dict
        Its target speed is not used (fitted from the drive).
    setup : "auto" | "ins" | "imu" | "wheels"
        "auto": the richest present (odometry > IMU > wheel angles).
    config : dict, optional
        Estimator settings (:data:`ESTIMATOR_DEFAULTS`).
    mount : SensorMount, optional
        Default: from the vehicle dict (``imu`` / ``odom`` keys), else at the CG.

    Returns
    -------
    guide : Guide
        With ``reference`` (n, 6), ``spin_reference`` (n, 4) and the set-up's bandwidths.
    info : dict
        ``setup``, ``target_speed`` [m/s], ``model`` (VehicleModel with that speed: use it for
        step 1 and system AB), ``x0`` (start state), ``reference``, ``spin_reference``,
        ``speed`` (n,) estimated forward speed, ``summary`` (JSON-able numbers).
    """
    if not isinstance(records, SensorRecords):
        raise ValueError(f"guidance_from_sensors: 'records' must be SensorRecords, got "
                         f"{type(records).__name__}")
    if isinstance(model, dict):
        vdict = model
        if mount is None:
            mount = SensorMount.from_vehicle(vdict)
        model = VehicleModel({k: v for k, v in vdict.items() if k not in ("imu", "odom")},
                             target_speed=0.0)
    elif not isinstance(model, VehicleModel):
        raise ValueError(f"guidance_from_sensors: 'model' must be a VehicleModel or a vehicle "
                         f"dict, got {type(model).__name__}")
    if setup == "auto":
        setup = records.setup
        if setup == "none":
            raise ValueError("guidance from sensors: the drive has no chassis odometry, IMU or "
                             "wheel angles")
    if setup not in SETUPS:
        raise ValueError(f"guidance from sensors: set-up must be auto, ins, imu or wheels, "
                         f"got {setup!r}")
    _records_for(setup, records)
    t = np.asarray(t, dtype=float)
    n = t.size
    if t.ndim != 1 or n < 4:
        raise ValueError(f"guidance_from_sensors: 't' must have shape (n,), n >= 4, got {t.shape}")
    h = (t[-1] - t[0]) / (n - 1)
    w = np.asarray(wrench, dtype=float)
    if w.shape != (4, n, 6):
        raise ValueError(f"guidance_from_sensors: 'wrench' must have shape (4, {n}, 6), "
                         f"got {w.shape}")
    s = SensorGuideStream(model, float(t[0]), float(h), setup, config=config, mount=mount,
                          with_imu=records.imu is not None)
    s._speed_chunks = []
    parts = [s.push(w, odom=records.odom if setup == "ins" else None,
                    imu=records.imu if setup in ("ins", "imu") else None, joints=records.joints),
             s.finish()]
    ref = np.concatenate([p[1] for p in parts])
    spin = np.concatenate([p[2] for p in parts])
    speed = np.concatenate(s._speed_chunks) if s._speed_chunks else np.empty(0)
    vt = fit_target_speed(t, speed, -(w[2, :, 4] + w[3, :, 4]), model)
    m2 = copy.copy(model)       # = VehicleModel(model.params, target_speed=vt): nothing else
    m2.target_speed = vt        # depends on the target speed (and nothing is changed in place)
    guide = s.guide(ref, spin)
    x0 = initial_state_from_guidance(m2, w[:, 0], s.first, start=s.start_fit_input(w, ref, spin))
    summary = guidance_summary(s, setup, vt, n, speed, guide)
    if records.imu is not None and setup in ("ins", "imu"):
        summary["accel_bias_z_vs_loads"] = _accel_bias_vs_loads(records.imu, t, w, model, ref,
                                                                s.Rm)
    info = {"setup": setup, "target_speed": vt, "model": m2, "x0": x0, "reference": ref,
            "spin_reference": spin, "speed": speed, "summary": summary,
            "drive_torque0": float(-(w[2, 0, 4] + w[3, 0, 4])),
            "guide_kwargs": {"horizontal_bandwidth": guide.horizontal_bandwidth,
                             "vertical_bandwidth": guide.vertical_bandwidth,
                             "spin_bandwidth": guide.spin_bandwidth}}
    return guide, info


def _accel_bias_vs_loads(imu: ImuRecord, t, w, model, ref, Rm) -> float:
    """Mean vertical specific force minus Newton on the loads (whole car) [m/s^2]: an
    accelerometer-bias check (reported, not used: the third-order filter rejects a bias)."""
    m_tot = float(model.params.total_mass)
    an = np.sum(w[:, :, 2], axis=0) / m_tot - model.g
    fb = imu.accel @ Rm.T
    rp = np.column_stack([np.interp(imu.t, t, ref[:, 3 + i]) for i in range(2)])
    return float(np.mean(vertical_specific_force(rp, fb, model.g)) - np.mean(an))


def vertical_specific_force(rp, fb, g):
    """(R fb)_z - g (n,) for the attitudes' roll and pitch rp (n, 2) (R = rotation_zyx of
    [roll, pitch, any yaw]: its third row -sin(pitch), cos(pitch) sin(roll), cos(pitch)
    cos(roll), the same products, does not depend on the yaw) and fb (n, 3), summed as
    ``np.einsum("nj,nj->n", R[:, 2, :], fb)``: the accelerometer-bias check of the whole and
    the streamed invert (``io.invert_stream``)."""
    rp = np.ascontiguousarray(rp, dtype=float)
    c, s = np.cos(rp), np.sin(rp)
    r2 = np.empty((rp.shape[0], 3))
    r2[:, 0] = -s[:, 1]
    r2[:, 1] = c[:, 1] * s[:, 0]
    r2[:, 2] = c[:, 1] * c[:, 0]
    return np.einsum("nj,nj->n", r2, fb) - g


def step1_reference(info: dict, t, truth_spindle_pos=None):
    """The guidance as a :class:`roadcalc_ros.core.method.twostep.Step1Reference`, so that
    ``two_step(cfg, t, wrench, reference=...)`` (and everything built on it: ``roadcalc
    invert``, the study) runs step 1 guided by the sensors, with ``cfg.guide =
    info["guide_kwargs"]`` for the set-up's bandwidths.

    Only what step 1 reads is meaningful: the chassis pose (the reference), the chassis
    velocity and spindle motion of the first sample (rebuilt from ``info["x0"]`` so that
    ``state_from_truth`` returns that start state, up to the carriers' wind-up), the spindle
    ``ry`` columns (the spin reference), the drive torque (start of the driver integrator) and
    the fitted target speed.  ``truth_spindle_pos`` (4, n, 6), when given, fills the other
    spindle columns after the first sample (e.g. for a study that aligns variants on the
    reference's true wheel positions; it is not read by step 1).
    """
    from roadcalc_ros.core.method.twostep import Step1Reference
    t = np.asarray(t, dtype=float)
    n = t.size
    model = info["model"]
    x0 = info["x0"]
    ref = info["reference"]
    p0, v0, _ = model.spindle_state(x0)
    sp = np.repeat(p0[:, None, :], n, axis=1) if truth_spindle_pos is None else \
        np.array(truth_spindle_pos, dtype=float, copy=True)
    sv = np.repeat(v0[:, None, :], n, axis=1)
    sp[:, 0] = p0
    sp[:, :, 4] = info["spin_reference"].T
    sv[:, 0] = v0
    vel = np.empty((n, 6))
    vel[:] = np.gradient(ref, t, axis=0)
    vel[0, :3] = x0[30:33]
    from roadcalc_ros.core.models.vehicle import euler_rates as _er
    vel[0, 3:] = _er(x0[15:18], x0[45:48])
    T = np.full(n, float(info["drive_torque0"]))
    return Step1Reference(t=t, chassis_pose=ref, chassis_velocity=vel, spindle_pos=sp,
                          spindle_vel=sv, drive_torque=T, target_speed=info["target_speed"])


class _TableReference:
    """A Guide reference callable r(t) with ``half_step_rows(t0, h, lo, hi)``: r at the half
    steps t0 + k2 h / 2, k2 = lo..hi, as one array (or None: call r at each of them)."""

    __slots__ = ("fn", "half_step_rows")

    def __init__(self, fn, rows):
        self.fn, self.half_step_rows = fn, rows

    def __call__(self, t):
        return self.fn(t)


class GuidanceTable:
    """Guidance rows arriving window by window as the callables ``core.method.step1.Guide`` accepts
    (``reference=table.pose``, ``spin_reference=table.spin``), with exactly the arithmetic of
    Guide's array path (values and central-difference rates at the half steps), so that a live
    step 1 fed this way equals the offline one bit for bit.

    Feed order: step 1's RK4 step k -> k + 1 needs the rows up to k + 2; push to
    ``Step1Stream`` only wrench samples whose guidance rows are in the table (``n_rows``), and
    :meth:`close` the table before ``Step1Stream.finish`` (the last row's rate is one-sided).
    """

    def __init__(self, t0: float, h: float):
        self.t0, self.h = float(t0), float(h)
        self._pose = np.empty((0, 6))
        self._spin = np.empty((0, 4))
        self._off = 0
        self.closed = False

    @property
    def n_rows(self) -> int:
        return self._off + self._pose.shape[0]

    def extend(self, reference, spin_reference):
        r, q = np.asarray(reference, dtype=float), np.asarray(spin_reference, dtype=float)
        if r.ndim != 2 or r.shape[1] != 6 or q.shape != (r.shape[0], 4):
            raise ValueError(f"GuidanceTable.extend: shapes (k, 6) and (k, 4) expected, got "
                             f"{r.shape} and {q.shape}")
        if self.closed:
            raise ValueError("GuidanceTable.extend: table already closed")
        self._pose = np.concatenate((self._pose, r))
        self._spin = np.concatenate((self._spin, q))

    def close(self):
        """No more rows: the last row's rate becomes the one-sided difference."""
        self.closed = True

    def head(self, m: int):
        """Copies of the first ``m`` rows (reference (m, 6), spin (m, 4)) while none has been
        released (the start-state fit, :meth:`SensorGuideStream.start_fit_input`)."""
        if self._off:
            raise ValueError("GuidanceTable.head: rows already released")
        return self._pose[:m].copy(), self._spin[:m].copy()

    def release(self, before: int):
        """Forget rows before index ``before - 1`` (step 1 has passed them)."""
        drop = max(0, before - 1 - self._off)
        if drop:
            self._pose = self._pose[drop:]
            self._spin = self._spin[drop:]
            self._off += drop

    def _at(self, a, t):
        k2 = int(round((t - self.t0) / (0.5 * self.h)))
        k, odd = divmod(k2, 2)
        n = self.n_rows
        j = k - self._off
        h = self.h
        need = k + 1 if (odd or not (self.closed and k == n - 1)) else k
        if j < 0 or need >= n or (j == 0 and k > 0 and not odd):   # (a rate reads row k - 1)
            row = k - 1 if j == 0 and need < n else need
            raise ValueError(f"GuidanceTable: guidance row {row} needed at t = {t!r} s, the "
                             f"table holds rows {self._off}..{n - 1}")
        if odd:
            return np.concatenate((0.5 * (a[j] + a[j + 1]), (a[j + 1] - a[j]) / h))
        if k == 0:
            rate = (a[j + 1] - a[j]) / h
        elif self.closed and k == n - 1:
            rate = (a[j] - a[j - 1]) / h
        else:
            rate = (a[j + 1] - a[j - 1]) / (2.0 * h)
        return np.concatenate((a[j], rate))

    def _rows(self, a, t0, h, lo, hi):
        """:meth:`_at` at the half steps ``t0 + k2 h / 2``, k2 = lo..hi, as one (hi - lo + 1,
        2 width) array with the same arithmetic element by element (issue 12: the live step 1
        read every half step through a Python call, ~30 us each); None when any of them is
        not answerable as :meth:`_at` answers it (the caller then asks :meth:`_at`, which raises
        the error of the first one) or does not map to the same row."""
        w = a.shape[1]
        m = hi - lo + 1
        if m <= 0:
            return np.empty((0, 2 * w))
        # the rows the times Guide asks for (_RefTable.at) map to, as _at maps them
        for k2 in (lo, hi):
            if int(round((t0 + 0.5 * k2 * h - self.t0) / (0.5 * self.h))) != k2:
                return None
        # (on the table's own grid the half steps between map to their rows: the rounding
        # error of t is ulps of t, far below a quarter step; another grid is checked row by row)
        if m > 2 and not (t0 == self.t0 and h == self.h):
            k2s = np.arange(lo, hi + 1)
            if not np.array_equal(np.rint((t0 + 0.5 * k2s * h - self.t0) / (0.5 * self.h)), k2s):
                return None
        n, off, hh = self.n_rows, self._off, self.h
        k_lo, k_hi = lo // 2, hi // 2
        # validity as in _at: rows k - off >= 0 and the row after k (its need) held, except
        # the closed table's last row at an even half step, which needs only itself
        need_hi = k_hi if (hi % 2 == 0 and self.closed and k_hi == n - 1) else k_hi + 1
        if k_lo - off < 0 or need_hi >= n:
            return None
        out = np.empty((m, 2 * w))
        # odd half steps 2k + 1: k = ko0..ko1
        e0 = lo if lo % 2 == 0 else lo + 1                  # first even half step
        o0 = lo if lo % 2 == 1 else lo + 1                  # first odd half step
        if e0 <= hi and e0 // 2 > 0 and e0 // 2 == off:
            return None                 # (an even step's central difference before the rows held)
        k = _kernels_pkg.ready("estimate")
        if k is not None and n >= 2 and a.dtype == np.float64 and a.flags.c_contiguous:
            # compiled (issue 12): the same expressions, row by row in one pass
            k.table_rows(a, int(off), int(n), bool(self.closed), int(lo), int(hi), float(hh), out)
            return out
        if o0 <= hi:
            ko0, ko1 = o0 // 2, (hi - 1) // 2 if hi % 2 == 0 else hi // 2
            A = a[ko0 - off:ko1 - off + 1]
            B = a[ko0 - off + 1:ko1 - off + 2]
            dst = out[o0 - lo::2]
            dst[:, :w] = 0.5 * (A + B)
            dst[:, w:] = (B - A) / hh
        if e0 <= hi:
            ke0, ke1 = e0 // 2, (hi if hi % 2 == 0 else hi - 1) // 2
            dst = out[e0 - lo::2]
            dst[:, :w] = a[ke0 - off:ke1 - off + 1]
            # central differences for 0 < k (< n - 1 when closed), one-sided at the ends
            c0 = max(ke0, 1)
            c1 = ke1 - 1 if (self.closed and ke1 == n - 1) else ke1
            if c1 >= c0:
                dst[c0 - ke0:c1 - ke0 + 1, w:] = \
                    (a[c0 - off + 1:c1 - off + 2] - a[c0 - off - 1:c1 - off]) / (2.0 * hh)
            if ke0 == 0:
                j = -off
                dst[0, w:] = (a[j + 1] - a[j]) / hh
            if self.closed and ke1 == n - 1 and ke1 != 0:
                j = ke1 - off
                dst[ke1 - ke0, w:] = (a[j] - a[j - 1]) / hh
        return out

    def pose(self, t):
        """Chassis pose reference and rate (12,) at time t (a Guide ``reference`` callable)."""
        return self._at(self._pose, t)

    def spin(self, t):
        """Spin reference and rate (8,) at time t (a Guide ``spin_reference`` callable)."""
        return self._at(self._spin, t)

    def references(self):
        """(pose, spin): the Guide ``reference`` and ``spin_reference`` callables of this table
        (:meth:`pose`, :meth:`spin`) with their ``half_step_rows`` (:meth:`pose_rows`,
        :meth:`spin_rows`), which the compiled step 1 reads a window's half steps through."""
        return (_TableReference(self.pose, self.pose_rows),
                _TableReference(self.spin, self.spin_rows))

    def pose_rows(self, t0, h, lo, hi):
        """:meth:`pose` at the half steps t0 + k2 h / 2, k2 = lo..hi, in one array (or None:
        ask :meth:`pose`); what ``Step1Stream``'s compiled loop reads (``half_step_rows``)."""
        return self._rows(self._pose, t0, h, lo, hi)

    def spin_rows(self, t0, h, lo, hi):
        """:meth:`spin` at the half steps k2 = lo..hi in one array (or None), as
        :meth:`pose_rows`."""
        return self._rows(self._spin, t0, h, lo, hi)
