"""Virtual measurement (paper §3.2): vehicle model (system A) + four detailed tires on a road.

The vehicle (``roadcalc_ros.core.models.vehicle.VehicleModel``) drives straight along +x; its speed
controller puts torque on the rear wheels and accelerates from ``start_speed_kmh`` to the target
speed, then holds it. Each spindle is loaded by a :class:`~roadcalc_ros.core.models.tire.DetailedTire`
rolling on the road. The coupled ODE

    x_A' = f_A(t, x_A, v),   s' = g(t, q_R(x_A), v_R(x_A), s),   v = V_tire(q_R, v_R, s, road)

(x_A: vehicle state, s: tire slip states (4, 2), v: the four spindle loads, eq. 36 with the tire
as load) is integrated with the classical RK4 method at a fixed step ``1 / (rate * substeps)``;
the loads ("measured" v_REF, eq. 44) and the ground truth are recorded at ``rate`` Hz.

Measurement chain (``antialias``): like a wheel-force transducer's acquisition, every recorded
channel (the loads and the ground truth alike, so that the truth stays consistent with the
loads) is computed at the integration rate ``fs = rate * substeps``, low-passed by a zero-phase
(symmetric, linear-phase, centred) Kaiser-window FIR filter and decimated to ``rate``:

    y[i] = sum_{m=-M}^{M} h[m] x[substeps * i - m]                 (h symmetric, sum h = 1)

with corner ``fc`` (-6 dB, ``antialias`` [Hz]), pass band up to ``fc - w/2`` and stop band
from ``fc + w/2``, ``w = ANTIALIAS_WIDTH * fc``, ripple / stop-band gain about
``10**(-ANTIALIAS_ATTENUATION_DB / 20)`` (:func:`antialias_filter`; the measured values go into
``info``). For ``rate`` = 1 kHz and ``fc`` = 150 Hz: pass band 0-100 Hz, stop band >= 200 Hz,
so nothing above the output Nyquist frequency (500 Hz) folds back. The run is extended by M
integration steps beyond the last sample (and the settling is at least M steps) so that every
recorded sample sees the full filter: no edge effects. A symmetric FIR with unit DC gain passes
constants and ramps exactly (the chassis x position, the spin angle). Sensor noise is added
after the filter (noise of the digitised samples). ``antialias=None``: no filter, every
``substeps``-th integration step is recorded as it is.

Before t = 0 the model runs ``settle`` seconds (not recorded) so that the tire deflections and
slip states leave the initial transient of the static-equilibrium start.

Only numpy/scipy and the core; no files are read (roads and parameter dicts come from the caller).
"""

from __future__ import annotations

import math
import time

import numpy as np

from roadcalc_ros.core.models.road import Road
from roadcalc_ros.core.models import tire as _tire
from roadcalc_ros.core.models.tire import DetailedTire, TireParams

__all__ = ["virtual_measurement", "MeasurementResult", "WHEELS", "antialias_filter",
           "ANTIALIAS_WIDTH", "ANTIALIAS_ATTENUATION_DB"]

WHEELS = ("fl", "fr", "rl", "rr")

# State layout of VehicleModel (see roadcalc_ros/core/models/vehicle.py, module docstring):
# P (5,3) x[0:15], eta (5,3) x[15:30], V (5,3) x[30:45], W (5,3) x[45:60] (chassis first),
# wheel spin angle x[60:64] and rate x[64:68] relative to the carrier, driver integrator x[68].
_P, _ETA, _V, _W = slice(3, 15), slice(18, 30), slice(33, 45), slice(48, 60)
_ALPHA, _OMEGA = slice(60, 64), slice(64, 68)

#: transition width of the anti-alias filter as a fraction of its corner frequency
#: (fc = 150 Hz: pass band to 100 Hz, stop band from 200 Hz)
ANTIALIAS_WIDTH = 2.0 / 3.0
#: design attenuation of the Kaiser window [dB] (ripple and stop-band gain ~1e-4)
ANTIALIAS_ATTENUATION_DB = 80.0


def antialias_filter(corner, fs, *, rate=None):
    """Taps of the zero-phase anti-alias FIR filter of the measurement chain.

    Kaiser-window FIR (``scipy.signal.kaiserord`` / ``firwin``, DC gain 1), odd length, to be
    applied centred. Corner ``fc`` = ``corner`` (-6 dB), transition band
    ``fc * (1 -+ ANTIALIAS_WIDTH / 2)``, design attenuation ``ANTIALIAS_ATTENUATION_DB``.

    Parameters
    ----------
    corner : float
        Corner frequency fc [Hz], > 0.
    fs : float
        Sample rate the filter runs at [Hz] (the integration rate ``rate * substeps``).
    rate : float, optional
        Output rate after decimation [Hz]; if given, the stop-band edge must not exceed its
        Nyquist frequency ``rate / 2`` (else the filter would not prevent aliasing).

    Returns
    -------
    h : ndarray (2 M + 1,)
        Symmetric taps, ``sum(h) = 1``.
    spec : dict
        ``corner_hz``, ``passband_hz``, ``stopband_hz``, ``attenuation_db``, ``taps``,
        ``fs_hz`` and the measured ``passband_ripple`` (max | |H| - 1 | in the pass band) and
        ``stopband_gain`` (max |H| in the stop band), from ``scipy.signal.freqz``.
    """
    from scipy import signal

    corner = _positive("antialias", corner)
    fs = _positive("fs", fs)
    width = ANTIALIAS_WIDTH * corner
    f_pass, f_stop = corner - 0.5 * width, corner + 0.5 * width
    if f_stop >= 0.5 * fs:
        raise ValueError(f"antialias_filter: 'antialias' corner {corner:g} Hz: stop-band edge "
                         f"{f_stop:g} Hz not below the Nyquist frequency {0.5 * fs:g} Hz of the "
                         f"integration rate")
    if rate is not None and f_stop > 0.5 * float(rate):
        raise ValueError(f"antialias_filter: 'antialias' corner {corner:g} Hz: stop-band edge "
                         f"{f_stop:g} Hz above the output Nyquist frequency {0.5 * rate:g} Hz "
                         f"(corner must be <= {0.5 * rate / (1 + 0.5 * ANTIALIAS_WIDTH):g} Hz)")
    numtaps, beta = signal.kaiserord(ANTIALIAS_ATTENUATION_DB, width / (0.5 * fs))
    numtaps |= 1                                   # odd: integer group delay M, centred
    h = signal.firwin(numtaps, corner, window=("kaiser", beta), fs=fs)
    h = 0.5 * (h + h[::-1])                        # exactly symmetric (zero phase)
    h /= h.sum()                                   # DC gain 1 (constants pass exactly)
    f, H = signal.freqz(h, worN=8192, fs=fs)
    spec = {"filter": "Kaiser-window FIR, zero phase (centred), then decimation",
            "corner_hz": corner, "passband_hz": f_pass, "stopband_hz": f_stop,
            "attenuation_db": ANTIALIAS_ATTENUATION_DB, "taps": int(numtaps), "fs_hz": fs,
            "passband_ripple": float(np.abs(np.abs(H[f <= f_pass]) - 1.0).max()),
            "stopband_gain": float(np.abs(H[f >= f_stop]).max())}
    return h, spec


def _fir_decimate(x, h, step):
    """Centred FIR + decimation along axis 0: ``y[i] = sum_m h[m] x[step i + m]``.

    x : (L, ...) with L = (n - 1) step + len(h); returns (n, ...). h symmetric, so this is the
    zero-phase filter centred at x[step i + M], M = (len(h) - 1) / 2.
    """
    from roadcalc_ros.core import kernels
    km = kernels.ready("measure")        # issue 12: compiled, the same sums in the same order
    if km is not None:
        return km.fir_decimate(x, h, step)
    n = (x.shape[0] - len(h)) // step + 1
    y = np.zeros((n,) + x.shape[1:])
    stop = (n - 1) * step + 1
    for m, hm in enumerate(h):
        y += hm * x[m:m + stop:step]
    return y


class MeasurementResult:
    """Recorded virtual measurement (arrays; wheel axis first in wheel order fl, fr, rl, rr).

    Attributes
    ----------
    t : (n,)                    sample times [s], uniform, t[0] = 0
    wrench : (4, n, 6)          "measured" spindle loads [N, N m] (with noise/offset if requested)
    wrench_true : (4, n, 6)     spindle loads without sensor noise
    road_height : (4, n)        road height under the wheel centre's (x, y) [m]
    effective_road_height : (4, n)  tire's effective (enveloped) road height [m]
    contact_point : (4, n, 3)   contact point on the effective road plane [m]
    chassis_pose : (n, 6)       chassis CG [x, y, z, roll, pitch, yaw] [m, rad]
    chassis_velocity : (n, 6)   its time derivative [m/s, rad/s]
    chassis_acceleration : (n, 6)  second time derivative [m/s^2, rad/s^2]
    spindle_pos, spindle_vel, spindle_acc : (4, n, 6)  spindle state (DESIGN.md order)
    tire_state : (4, n, 2)      relaxed slip ratio kappa' [-] and slip angle alpha' [rad]
    wheel_load : (4, n)         tire normal load Fz [N]
    drive_torque : (n,)         total rear drive torque of the controller [N m]
    speed : (n,)                chassis forward speed [m/s]
    rate : float                sample rate [Hz]
    compute_time : float        wall-clock time of the whole computation [s]
    real_time_factor : float    compute_time / duration
    info : dict                 settings (speeds, step, seed, road description, noise)
    """

    wheels = WHEELS

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def n_samples(self):
        """Number of samples n."""
        return len(self.t)


def _spindle_pos_vel(x):
    """Spindle pos/vel (4, 6) from a VehicleModel state (same as VehicleModel.spindle_state)."""
    pos = np.empty((4, 6))
    vel = np.empty((4, 6))
    eta = x[_ETA].reshape(4, 3)
    w = x[_W].reshape(4, 3)
    pos[:, :3] = x[_P].reshape(4, 3)
    pos[:, 3:] = eta
    pos[:, 4] += x[_ALPHA]
    vel[:, :3] = x[_V].reshape(4, 3)
    # ZYX Cardan-angle rates from body angular velocity (vehicle.euler_rates)
    sf, cf = np.sin(eta[:, 0]), np.cos(eta[:, 0])
    ct, tt = np.cos(eta[:, 1]), np.tan(eta[:, 1])
    s = w[:, 1] * sf + w[:, 2] * cf
    vel[:, 3] = w[:, 0] + s * tt
    vel[:, 4] = w[:, 1] * cf - w[:, 2] * sf + x[_OMEGA]
    vel[:, 5] = s / ct
    return pos, vel


def _as_noise(noise):
    """(std (4, 6), offset (4, 6)) from None, a float (std of all channels) or a dict."""
    zero = np.zeros((4, 6))
    if noise is None:
        return zero, zero
    if isinstance(noise, (int, float)) and not isinstance(noise, bool):
        noise = {"std": float(noise)}
    if not isinstance(noise, dict):
        raise ValueError(f"noise must be None, a number or a dict with 'std'/'offset', "
                         f"got {type(noise).__name__}")
    out = []
    for key in ("std", "offset"):
        unknown = set(noise) - {"std", "offset"}
        if unknown:
            raise ValueError(f"noise: unknown key(s) {sorted(unknown)} (allowed: std, offset)")
        val = np.asarray(noise.get(key, 0.0), dtype=float)
        try:
            val = np.broadcast_to(val, (4, 6)).copy()
        except ValueError:
            raise ValueError(f"noise['{key}'] must be a number, (6,) or (4, 6), "
                             f"got shape {val.shape}") from None
        if not np.all(np.isfinite(val)):
            raise ValueError(f"noise['{key}'] must be finite")
        if key == "std" and np.any(val < 0):
            raise ValueError("noise['std'] must be >= 0")
        out.append(val)
    return out[0], out[1]


def _positive(name, val, allow_zero=False):
    try:
        val = float(val)
    except (TypeError, ValueError):
        raise ValueError(f"virtual_measurement: '{name}' must be a number, got {val!r}") from None
    if not math.isfinite(val) or val < 0 or (val == 0 and not allow_zero):
        raise ValueError(f"virtual_measurement: '{name}' must be finite and "
                         f"{'>= 0' if allow_zero else '> 0'}, got {val!r}")
    return val


def virtual_measurement(vehicle_params, tire_params, road, *, speed_kmh, duration, rate=1000.0,
                        seed=0, noise=None, progress=None, start_speed_kmh=None, substeps=1,
                        settle=0.5, antialias=None):
    """Drive the vehicle with four detailed tires over ``road`` and record the spindle loads.

    Parameters
    ----------
    vehicle_params : dict or VehicleParams
        Vehicle parameters (``config/vehicles/*.yaml`` after overlays).
    tire_params : dict or TireParams
        Detailed tire parameters (``config/tire.yaml``), the same tire on all four wheels.
    road : Road
        The road (e.g. from :func:`~roadcalc_ros.core.models.road.parse_road_spec`).
    speed_kmh : float
        Target speed of the controller [km/h], > 0.
    duration : float
        Recorded time [s], > 0.
    rate : float
        Sample rate [Hz]; the RK4 step is ``1 / (rate * substeps)``.
    seed : int
        Seed of the sensor noise (the road carries its own seed).
    noise : None, float or dict
        Sensor model added to the recorded loads: ``{"std": s, "offset": o}`` with s, o a number,
        (6,) or (4, 6) [N, N m]; a float is the std of every channel. Gaussian, seeded.
    progress : callable, optional
        ``progress(fraction)`` called with 0 < fraction <= 1 about every 1 % of the run.
    start_speed_kmh : float, optional
        Initial speed [km/h]; default 80 % of ``speed_kmh`` (the controller then accelerates).
    substeps : int
        RK4 steps per sample; the channels are computed at ``rate * substeps`` Hz.
    settle : float
        Unrecorded run-in before t = 0 [s] (at least the filter's half length).
    antialias : float or None
        Corner frequency fc [Hz] of the anti-alias filter of the measurement chain (module
        docstring, :func:`antialias_filter`), applied to every recorded channel at
        ``rate * substeps`` Hz before decimation to ``rate``; its stop-band edge
        ``fc (1 + ANTIALIAS_WIDTH / 2)`` must be <= ``rate / 2``. ``None`` (default): no filter.
        A filter only prevents aliasing with ``substeps`` >= 2 (e.g. 4 and fc = 0.15 rate, as
        ``roadcalc measure`` does by default); with ``substeps = 1`` it is a plain low-pass of
        already sampled signals.

    Returns
    -------
    MeasurementResult
    """
    # system A
    from roadcalc_ros.core.models.vehicle import VehicleModel, euler_accelerations, euler_rates

    speed = _positive("speed_kmh", speed_kmh) / 3.6
    duration = _positive("duration", duration)
    rate = _positive("rate", rate)
    settle = _positive("settle", settle, allow_zero=True)
    v0 = 0.8 * speed if start_speed_kmh is None else _positive("start_speed_kmh",
                                                               start_speed_kmh) / 3.6
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"virtual_measurement: 'substeps' must be an integer >= 1, got {substeps!r}")
    if not isinstance(road, Road):
        raise ValueError(f"virtual_measurement: 'road' must be a Road, got {type(road).__name__}")
    if progress is not None and not callable(progress):
        raise ValueError("virtual_measurement: 'progress' must be callable or None")
    std, offset = _as_noise(noise)
    if antialias is None:
        fir, fir_spec = np.ones(1), None
    else:
        if isinstance(antialias, bool):
            raise ValueError(f"virtual_measurement: 'antialias' must be a corner frequency [Hz] "
                             f"or None, got {antialias!r}")
        fir, fir_spec = antialias_filter(antialias, rate * substeps, rate=rate)
    M = (len(fir) - 1) // 2                  # half length of the centred filter [steps]
    tp = tire_params if isinstance(tire_params, TireParams) else TireParams.from_dict(tire_params)
    wall0 = time.perf_counter()

    vm = VehicleModel(vehicle_params, target_speed=speed)
    tire = DetailedTire(tp)
    nv = vm.n_state
    n = int(round(duration * rate)) + 1
    h = 1.0 / (rate * substeps)
    n_settle = max(int(round(settle * rate)) * substeps, M)

    # initial state: static equilibrium at v0, then the whole car shifted vertically so that
    # the tires carry the static loads on the road (mean over the wheels), wheels rolling freely
    xv = vm.initial_state(v0)
    pos, _ = _spindle_pos_vel(xv)
    x_reach = (max(v0, speed) * 1.3 + 2.0) * (settle + duration) + 5.0
    cache = tire.envelope_cache(road, pos[:, 1], pos[:, 0].min() - 2.0, pos[:, 0].max() + x_reach)
    loads = vm.static_wheel_loads()[:, 2]
    rho = tire.static_deflection(loads)
    w0, _, _ = cache.lookup(pos[:, 0])
    dz = float(np.mean(w0 + tp.r0 - rho - pos[:, 2]))
    xv[2:15:3] += dz                                  # z of chassis and carriers
    xv[_OMEGA] = v0 / tire.effective_rolling_radius(rho) - xv[_W].reshape(4, 3)[:, 1]
    X = np.concatenate((xv, tire.initial_state(4).ravel()))

    p = tire._kt
    kernel, scalar = _tire._kernel, _tire._SCALAR
    sin, cos, tan = math.sin, math.cos, math.tan
    wrench = np.empty((4, 6))

    def f(t, X):
        """Coupled right-hand side; returns (X', per-wheel tire results (13-tuples))."""
        xl = X.tolist()
        xs = xl[3:15:3]
        w, sx, sy = cache.lookup_list(xs)
        res = []
        for i in range(4):
            # spindle pos/vel of wheel i (= _spindle_pos_vel, on floats)
            j, k = 3 + 3 * i, 18 + 3 * i
            roll, pitch, yaw = xl[k], xl[k + 1], xl[k + 2]
            wx, wy, wz = xl[48 + 3 * i], xl[49 + 3 * i], xl[50 + 3 * i]
            sf, cf = sin(roll), cos(roll)
            sw = wy * sf + wz * cf
            res.append(kernel(scalar, p, xl[j], xl[j + 1], xl[j + 2], roll, yaw,
                              xl[33 + 3 * i], xl[34 + 3 * i], xl[35 + 3 * i],
                              wx + sw * tan(pitch), wy * cf - wz * sf + xl[64 + i],
                              sw / cos(pitch), w[i], sx[i], sy[i],
                              xl[nv + 2 * i], xl[nv + 2 * i + 1]))
            wrench[i] = res[i][:6]
        xd = np.empty(nv + 8)
        xd[:nv] = vm.rhs(t, X[:nv], wrench)
        xd[nv:] = [r[c] for r in res for c in (6, 7)]
        return xd, res

    # every integration step from M steps before t = 0 to M steps after the last sample is
    # recorded (index k + M for step k = 0 at t = 0), then filtered and decimated
    L = (n - 1) * substeps + 2 * M + 1
    XS = np.empty((L, nv + 8))
    XD = np.empty((L, nv + 8))
    WR = np.empty((L, 4, 6))
    CP = np.empty((L, 4, 3))
    WE = np.empty((L, 4))
    FZ = np.empty((L, 4))
    total = n_settle + (n - 1) * substeps + M
    t = -n_settle * h
    next_report = 1                      # next progress report at this percentage
    from roadcalc_ros.core import kernels   # issue 12: the compiled twin of this loop
    km = kernels.ready("measure")
    done = None if km is None else km.run(
        X, total, n_settle, M, h, nv, tire, cache, vm, XS, XD, WR, CP, FZ, WE, progress)
    for step in range(total + 1) if done is None else ():
        k1, out = f(t, X)
        i = step - n_settle + M
        if i >= 0:
            XS[i] = X
            XD[i] = k1
            arr = np.array(out)                       # (4, 13), see tire._kernel
            WR[i] = arr[:, 0:6]
            CP[i] = arr[:, 8:11]
            FZ[i] = arr[:, 11]
            WE[i] = cache.lookup_list(X[3:15:3].tolist())[0]
        if step == total:
            break
        # classical RK4 step
        k2 = f(t + 0.5 * h, X + (0.5 * h) * k1)[0]
        k3 = f(t + 0.5 * h, X + (0.5 * h) * k2)[0]
        k4 = f(t + h, X + h * k3)[0]
        X = X + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = -n_settle * h + (step + 1) * h
        if not np.all(np.isfinite(X)):
            raise FloatingPointError(f"virtual_measurement: state not finite at t = {t:.4f} s")
        if progress is not None and 100 * (step + 1) >= next_report * total:
            frac = (step + 1) / total
            progress(frac)
            next_report = math.floor(100 * frac) + 1

    if progress is not None and total == 0:
        progress(1.0)
    ts = np.arange(n) / rate
    # every recorded channel at the integration rate (time axis first) ...
    xs_v, xd_v = XS[:, :nv], XD[:, :nv]
    sp, sv, sa = (a.transpose(1, 0, 2) for a in vm.spindle_state(xs_v, xd_v))   # (L, 4, 6)
    pose = vm.chassis_pose(xs_v)
    cvel = np.concatenate((xs_v[:, 30:33], euler_rates(xs_v[:, 15:18], xs_v[:, 45:48])), axis=1)
    cacc = np.concatenate((xd_v[:, 30:33], euler_accelerations(xs_v[:, 15:18], xs_v[:, 45:48],
                                                               xd_v[:, 45:48])), axis=1)
    psi = xs_v[:, 17]
    speed_fwd = xs_v[:, 30] * np.cos(psi) + xs_v[:, 31] * np.sin(psi)
    torque = np.array([vm.drive_torque(x) for x in xs_v])
    road_h = road.height(sp[:, :, 0], sp[:, :, 1])                             # (L, 4)
    slip = XS[:, nv:].reshape(L, 4, 2)

    # ... low-passed (zero-phase FIR, module docstring) and decimated to `rate`
    def rec(a):
        return _fir_decimate(a, fir, substeps)

    def wheels_first(a):
        return np.ascontiguousarray(rec(a).swapaxes(0, 1))

    wr_true = wheels_first(WR)
    rng = np.random.default_rng(seed)
    # sensor noise on the digitised samples (after the filter)
    wr_meas = wr_true + offset[:, None, :] + std[:, None, :] * rng.standard_normal(wr_true.shape)
    out = dict(road_height=wheels_first(road_h), effective_road_height=wheels_first(WE),
               contact_point=wheels_first(CP), chassis_pose=rec(pose), chassis_velocity=rec(cvel),
               chassis_acceleration=rec(cacc), spindle_pos=wheels_first(sp),
               spindle_vel=wheels_first(sv), spindle_acc=wheels_first(sa),
               tire_state=wheels_first(slip), wheel_load=wheels_first(FZ),
               drive_torque=rec(torque), speed=rec(speed_fwd))
    wall = time.perf_counter() - wall0
    info = {"speed_kmh": float(speed_kmh), "start_speed_kmh": v0 * 3.6, "duration": duration,
            "rate": rate, "step": h, "substeps": int(substeps), "settle": settle,
            "seed": seed, "noise_std": std, "noise_offset": offset,
            "road": road.describe(), "integrator": "classical RK4, fixed step",
            "tire_mode": tp.mode, "antialias": fir_spec}
    return MeasurementResult(
        t=ts, wrench=wr_meas, wrench_true=wr_true, **out,
        rate=rate, compute_time=wall, real_time_factor=wall / duration, info=info)
