"""Step 1 of the two-step procedure (paper §3.1, eq. 36 and 48): force-excited simulation of
system A with the recorded spindle loads v_REF, giving the spindle motion q_R, v_R, q''_R that
step 2 (eqs. 45-47) needs.

Integration: classical RK4 with the step equal to the sample period h, so the states land on the
sample times.  The wrench at a sample time is the sample itself; at the midpoint t_k + h/2 it is
the cubic Lagrange interpolant through the four nearest samples,
``w(t_k + h/2) = (-w[k-1] + 9 w[k] + 9 w[k+1] - w[k+2]) / 16`` (error O(h^4), matching RK4),
with the one-sided cubic ``(5 w[0] + 15 w[1] - 5 w[2] + w[3]) / 16`` on the first and its mirror
on the last interval, and linear interpolation for drives of fewer than 4 samples.

Streaming (:class:`Step1Stream`) uses exactly the same arithmetic as the batch function
:func:`simulate_step1` (which is implemented with it), so both agree to rounding-free equality
for any window sizes.  The stream lags two samples: after samples 0..m-1 have arrived (m >= 4),
the spindle states of samples 0..m-3 are returned; :meth:`Step1Stream.finish` returns the rest.

Drift (Speckert, Ruf, Dressler, J. Theor. Appl. Mech. 48 (2010) 813-837; paper ref. 27, §3.3):
without tires the rigid-body motion of the car has no stiffness - x, y, yaw and heave are
neutral, so force errors integrate into drift - and roll and pitch are even unstable: the fixed
vertical spindle loads act below the CG, an inverted pendulum with growth rate
sqrt(m_s g h / I) (about 2.5 1/s in roll for VehicleRef).  :class:`Guide` therefore adds a
spring-damper force/torque on the chassis CG towards a reference chassis motion, in the spirit
of ref. 27 ("use a measured motion of the vehicle's chassis to guide the vehicle"):

* assumed known: the chassis pose of the drive, [x, y, z, roll, pitch, yaw] at the sample times
  (the ``/truth`` chassis pose of a virtual measurement, or a measured chassis motion); along
  that reference the guidance force is ~0, so it does not alter the dynamics, it only removes the
  drift of the error.  Defaults: 0.2 Hz for x / y / yaw, 0.3 Hz for heave / roll / pitch (plus
  the pendulum term), damping ratio 1 - below the ride frequencies (1.2-1.4 Hz);
* without a reference the guidance holds y, yaw, height, roll and pitch at their initial values
  and leaves x free.  That keeps the run bounded but the guidance then acts on the car's real
  heave/roll/pitch motion: spindle displacements are only qualitative (errors of tens of per cent
  of their RMS on a class-C-like road), so give a reference whenever one exists.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from roadcalc_ros.core.models.vehicle import VehicleModel

__all__ = ["Guide", "Step1Stream", "simulate_step1", "Step1Result", "state_from_truth"]

# midpoint weights of the cubic Lagrange interpolant (nodes k-1, k, k+1, k+2 at 0.5 between k, k+1)
_W_CENTRAL = (-1.0 / 16.0, 9.0 / 16.0, 9.0 / 16.0, -1.0 / 16.0)
_W_FIRST = (5.0 / 16.0, 15.0 / 16.0, -5.0 / 16.0, 1.0 / 16.0)      # nodes 0..3, point 0.5
_W_LAST = (1.0 / 16.0, -5.0 / 16.0, 15.0 / 16.0, 5.0 / 16.0)       # nodes n-4..n-1, point n-1.5


@dataclass
class Guide:
    """Drift guidance of the chassis (see module docstring).

    Parameters
    ----------
    horizontal_bandwidth : float
        Natural frequency of the x / y / yaw guidance [Hz] (0 switches it off).
    horizontal_damping : float
        Its damping ratio [-].
    vertical_bandwidth : float
        Natural frequency of the heave / roll / pitch guidance [Hz] (0 switches it off; then
        the force-excited car is unstable in roll and pitch, see module docstring).
    vertical_damping : float
        Its damping ratio [-].
    reference : callable or ndarray (n, 6) or None
        Known chassis motion.  An array holds the chassis pose [x, y, z, roll, pitch, yaw]
        (road frame, as :meth:`VehicleModel.chassis_pose`) at the drive's sample times (midpoints
        linear, rates by central differences); a callable ``reference(t)`` returns (12,):
        pose and its time derivative.  None: guidance towards the initial pose (x not guided,
        y, yaw, height, roll, pitch held at their initial values).
    spin_reference : callable or ndarray (n, 4) or None
        Known wheel spin: the spindle ``ry`` angles (carrier pitch + spin angle) of fl, fr, rl,
        rr at the sample times, or ``spin_reference(t)`` returning (8,) angles and rates.  The
        spin is neutral under prescribed torques, so without it an initial driver-state mismatch
        makes the rear-wheel spin drift; with it a PID torque between carrier and wheel (like a
        drive-torque correction) guides the spin (triple pole at ``spin_bandwidth``; its
        integral removes a constant torque mismatch).  None: spin not guided.
    spin_bandwidth : float
        Natural frequency of the spin guidance [Hz].
    """
    horizontal_bandwidth: float = 0.2
    horizontal_damping: float = 1.0
    vertical_bandwidth: float = 0.3
    vertical_damping: float = 1.0
    reference: object = None
    spin_reference: object = None
    spin_bandwidth: float = 2.0

    def __post_init__(self):
        for k in ("horizontal_bandwidth", "horizontal_damping", "vertical_bandwidth",
                  "vertical_damping", "spin_bandwidth"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ValueError(f"Guide: '{k}' must be a finite number >= 0, got {v!r}")
        r = self.reference
        if r is not None and not callable(r):
            r = np.asarray(r, dtype=float)
            if r.ndim != 2 or r.shape[1] != 6 or r.shape[0] < 2:
                raise ValueError(f"Guide: 'reference' must be callable or of shape (n, 6) with "
                                 f"n >= 2, got shape {r.shape}")
            if not np.all(np.isfinite(r)):
                i = np.argwhere(~np.isfinite(r))[0]
                raise ValueError(f"Guide: 'reference' not finite at index {tuple(i)}")
            self.reference = r
        r = self.spin_reference
        if r is not None and not callable(r):
            r = np.asarray(r, dtype=float)
            if r.ndim != 2 or r.shape[1] != 4 or r.shape[0] < 2:
                raise ValueError(f"Guide: 'spin_reference' must be callable or of shape (n, 4) "
                                 f"with n >= 2, got shape {r.shape}")
            if not np.all(np.isfinite(r)):
                i = np.argwhere(~np.isfinite(r))[0]
                raise ValueError(f"Guide: 'spin_reference' not finite at index {tuple(i)}")
            self.spin_reference = r


class _RefTable:
    """Reference value and rate (2 width,) at the half-step times t0 + k2 h / 2.

    From samples r (n, width): nodes k2 = 2 k hold r[k] and the central-difference rate
    (one-sided at the ends), midpoints k2 = 2 k + 1 the mean of r[k], r[k+1] and their
    difference quotient; the table is built once.  From a callable r(t) -> (2 width,): the last
    value is cached.
    """

    def __init__(self, r, h, t0, name, width):
        self.name, self.width, self.h, self.t0 = name, width, h, t0
        self.fn = r if callable(r) else None
        self._k2, self._v = None, None
        if self.fn is None:
            n = r.shape[0]
            tab = np.empty((2 * n - 1, 2 * width))
            tab[0::2, :width] = r
            rate = np.empty_like(r)
            rate[1:-1] = (r[2:] - r[:-2]) / (2.0 * h)
            rate[0] = (r[1] - r[0]) / h
            rate[-1] = (r[-1] - r[-2]) / h
            tab[0::2, width:] = rate
            tab[1::2, :width] = 0.5 * (r[:-1] + r[1:])
            tab[1::2, width:] = (r[1:] - r[:-1]) / h
            self.tab = tab

    def at(self, k2):
        if self.fn is None:
            if k2 >= self.tab.shape[0]:
                need = (k2 + 1) // 2
                raise ValueError(f"Guide: '{self.name}' has {(self.tab.shape[0] + 1) // 2} "
                                 f"samples, sample {need} needed")
            return self.tab[k2]
        if k2 != self._k2:
            out = np.asarray(self.fn(self.t0 + 0.5 * k2 * self.h), dtype=float)
            if out.shape != (2 * self.width,):
                raise ValueError(f"Guide.{self.name}(t) must return shape ({2 * self.width},), "
                                 f"got {out.shape}")
            self._k2, self._v = k2, out
        return self._v


class _GuideForce:
    """Chassis wrench (6,) in road axes of the guidance, for a model, initial state and Guide.

    Spring-damper on the chassis pose error e = pose - pose_ref (rates from the state):
    F = -(K e + C e'), K = I w^2, C = 2 zeta I w per direction with I the mass / inertia of the
    rigid car; roll and pitch add the pendulum term m_s g h (h = CG height over the wheel
    centres) to K, which the fixed vertical spindle loads below the CG otherwise make negative.
    """

    def __init__(self, model: VehicleModel, x0: np.ndarray, guide: Guide, t0: float, h: float):
        p = model.params
        self.t0, self.h = t0, h
        m_tot = p.total_mass
        Ich = p.chassis_inertia
        mu, r0 = model.m_u, model.r0
        # rigid-car inertias about the chassis CG (carriers at r0) [kg m^2]
        Ix = Ich[0] + float(np.sum(mu * (r0[:, 1] ** 2 + r0[:, 2] ** 2)))
        Iy = Ich[1] + float(np.sum(mu * (r0[:, 0] ** 2 + r0[:, 2] ** 2)))
        Iz = Ich[2] + float(np.sum(mu * (r0[:, 0] ** 2 + r0[:, 1] ** 2)))
        wh = 2.0 * math.pi * guide.horizontal_bandwidth
        wv = 2.0 * math.pi * guide.vertical_bandwidth
        zh, zv = guide.horizontal_damping, guide.vertical_damping
        pend = p.chassis_mass * p.gravity * float(np.mean(-r0[:, 2]))   # m_s g h [N m/rad]
        on_h, on_v = wh > 0.0, wv > 0.0
        # [x, y, z, roll, pitch, yaw] gains
        I6 = np.array([m_tot, m_tot, m_tot, Ix, Iy, Iz])
        w6 = np.array([wh, wh, wv, wv, wv, wh])
        z6 = np.array([zh, zh, zv, zv, zv, zh])
        self.K = I6 * w6 ** 2
        self.C = 2.0 * z6 * I6 * w6
        if on_v:
            self.K[3:5] += pend
        self.active = on_h or on_v
        self.ref = guide.reference
        if self.ref is None:
            self.K[0] = self.C[0] = 0.0       # no known path: x not guided
            self.pose0 = model.chassis_pose(x0)
        self.Kl, self.Cl = self.K.tolist(), self.C.tolist()
        self._k2, self._r = None, None
        # spin guidance PID, triple pole at -w
        self.spin_ref = guide.spin_reference if guide.spin_bandwidth > 0.0 else None
        ws = 2.0 * math.pi * guide.spin_bandwidth
        self.Ks = 3.0 * model.I_s * ws * ws
        self.Cs = 3.0 * model.I_s * ws
        self.Ksi = model.I_s * ws ** 3
        self._Ksl, self._Csl, self._Kil = self.Ks.tolist(), self.Cs.tolist(), self.Ksi.tolist()
        self._ref_tab = None if self.ref is None else _RefTable(self.ref, h, t0, "reference", 6)
        self._spin_tab = None if self.spin_ref is None else \
            _RefTable(self.spin_ref, h, t0, "spin_reference", 4)

    def ref_at(self, k2: int):
        """Reference pose and rate (12,) at time t0 + k2 h / 2 (k2 = 2 k or 2 k + 1)."""
        if self.ref is None:
            return np.concatenate((self.pose0, np.zeros(6)))
        return self._ref_tab.at(k2)

    def spin_torque(self, x, xi, k2):
        """Spin guidance: torques (4,) about y [N m] and the spin errors (4,) [rad].

        PID on the spindle ry angle error e: T = -(K e + C e' + Ki int e), triple pole at
        -w (K = 3 I_s w^2, C = 3 I_s w, Ki = I_s w^3), so a constant drive-torque mismatch is
        integrated out.
        """
        r = self._spin_tab.at(k2).tolist()
        xl, xil = x, xi                      # plain lists
        Ks, Cs, Ki = self._Ksl, self._Csl, self._Kil
        tq, err = [], []
        for j in range(4):
            # spindle ry = carrier pitch + spin angle; rate ~ carrier body y rate + spin rate
            e = xl[19 + 3 * j] + xl[60 + j] - r[j]
            ed = xl[49 + 3 * j] + xl[64 + j] - r[4 + j]
            tq.append(-(Ks[j] * e + Cs[j] * ed + Ki[j] * xil[j]))
            err.append(e)
        return tq, err

    def __call__(self, x, k2):
        """Guidance wrench [Fx, Fy, Fz, Mx, My, Mz] (list) for state x at half-step index k2."""
        if not self.active:
            return None
        if k2 != self._k2:                            # reference cached per time point
            self._k2 = k2
            self._r = self.ref_at(k2).tolist()
        r = self._r
        K, C = self.Kl, self.Cl
        # pose error; rates: road-frame velocity and body rates (= Cardan rates, small angles)
        return [-(K[0] * (x[0] - r[0]) + C[0] * (x[30] - r[6])),
                -(K[1] * (x[1] - r[1]) + C[1] * (x[31] - r[7])),
                -(K[2] * (x[2] - r[2]) + C[2] * (x[32] - r[8])),
                -(K[3] * (x[15] - r[3]) + C[3] * (x[45] - r[9])),
                -(K[4] * (x[16] - r[4]) + C[4] * (x[46] - r[10])),
                -(K[5] * (x[17] - r[5]) + C[5] * (x[47] - r[11]))]


class Step1Stream:
    """Streaming step 1: push wrench windows, get spindle states (two samples lag).

    Parameters
    ----------
    model : VehicleModel
    sample_period : float
        h [s] of the uniform samples (= integration step).
    x0 : ndarray (n_state,)
        State at the first sample (e.g. ``model.initial_state(v0, wrench[:, 0])``).
    guide : Guide, optional
        Drift guidance; default ``Guide()``.  ``Guide(0, 1, 0, 1)`` is the pure force-excited run.
    t0 : float
        Time of the first sample [s].

    Attributes
    ----------
    n_received : int
        Samples pushed so far.
    n_emitted : int
        Samples whose spindle state has been returned.
    lag : int
        Samples held back until more data or ``finish`` (2).
    """

    lag = 2

    def __init__(self, model: VehicleModel, sample_period: float, x0, *, guide: Guide | None = None,
                 t0: float = 0.0):
        if not isinstance(model, VehicleModel):
            raise ValueError(f"Step1Stream: 'model' must be a VehicleModel, got "
                             f"{type(model).__name__}")
        if isinstance(sample_period, bool) or not isinstance(sample_period, (int, float)) \
                or not math.isfinite(sample_period) or sample_period <= 0:
            raise ValueError(f"Step1Stream: 'sample_period' must be a finite number > 0, "
                             f"got {sample_period!r}")
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (model.n_state,):
            raise ValueError(f"Step1Stream: 'x0' must have shape ({model.n_state},), "
                             f"got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError(f"Step1Stream: 'x0' not finite at index "
                             f"{int(np.argwhere(~np.isfinite(x0))[0, 0])}")
        self.model = model
        self.h = float(sample_period)
        self.t0 = float(t0)
        self.guide = Guide() if guide is None else guide
        if not isinstance(self.guide, Guide):
            raise ValueError(f"Step1Stream: 'guide' must be a Guide, got {type(guide).__name__}")
        self._gf = _GuideForce(model, x0, self.guide, self.t0, self.h)
        if self.guide.reference is None and self._gf.active:
            warnings.warn("step 1 without a reference chassis motion: the car is guided to its "
                          "initial pose and the spindle motion is only approximate (see "
                          "roadcalc_ros.core.method.step1, Guide.reference)", RuntimeWarning,
                          stacklevel=3)
        self._w = np.empty((0, 4, 6))         # received samples still needed (sample-major)
        self._off = 0                         # drive index of self._w[0]
        self._x = x0.copy()                   # state at sample self.n_emitted
        if self._gf.spin_ref is not None:     # + integral of the spin-guidance error
            self._x = np.concatenate((self._x, np.zeros(4)))
        self.n_received = 0
        self.n_emitted = 0
        self._finished = False
        #: a list to collect the full states (k, n_state) of every emitted window in, instead of
        #: the spindle states (push / finish then return empty windows; the start-state fit,
        #: ``core.method.estimate.fit_start_state``), or None
        self.record = None

    # -------------------------------------------------------------- internals
    def _f(self, k2, x, w):
        """Augmented rhs at half-step index k2: state x (ndarray), wrench w (4 lists of 6)."""
        gf = self._gf
        xl = x.tolist()
        cw = gf(xl, k2)
        if gf.spin_ref is None:
            return self.model._rhs_lists(xl, w, cw, None)
        # augmented state [x_A (n_state), integral of the spin error (4)]
        ns = self.model.n_state
        tq, err = gf.spin_torque(xl, xl[ns:], k2)
        # internal torque carrier -> wheel, like a drive-torque correction (the chassis feels
        # the reaction, as it does the driver's)
        out = np.empty(ns + 4)
        out[:ns] = self.model._rhs_lists(xl, w, cw, tq)
        out[ns:] = err
        return out

    def _advance(self, k_stop):
        """Emit samples n_emitted..k_stop-1 (states at those samples + derivative)."""
        k_start = self.n_emitted
        n_out = k_stop - k_start
        if n_out <= 0:
            return self._empty()
        model = self.model
        h = self.h
        W = self._w
        n = self.n_received
        X = np.empty((n_out, self._x.size))
        XD = np.empty((n_out, self._x.size))
        x = self._x
        o = self._off                  # drive index of self._w[0]
        done = _compiled_step1(self, k_start, k_stop, X, XD)   # issue 12: compiled loop or None
        WL = W.tolist() if done is None else None   # sample wrenches as lists (4 x 6 each)
        for i, k in enumerate(range(k_start, k_stop) if done is None else ()):
            j = k - o
            k1 = self._f(2 * k, x, WL[j])
            X[i] = x
            XD[i] = k1
            if k + 1 >= n:             # last sample of the drive: no step after it
                continue
            # midpoint wrench (cubic Lagrange, see module docstring)
            if n < 4:
                wm = 0.5 * (W[j] + W[j + 1])
            elif k == 0:
                wm = (_W_FIRST[0] * W[j] + _W_FIRST[1] * W[j + 1] + _W_FIRST[2] * W[j + 2]
                      + _W_FIRST[3] * W[j + 3])
            elif k + 2 >= n:           # last interval (only in finish)
                wm = (_W_LAST[0] * W[j - 2] + _W_LAST[1] * W[j - 1] + _W_LAST[2] * W[j]
                      + _W_LAST[3] * W[j + 1])
            else:
                wm = (_W_CENTRAL[0] * W[j - 1] + _W_CENTRAL[1] * W[j] + _W_CENTRAL[2] * W[j + 1]
                      + _W_CENTRAL[3] * W[j + 2])
            # classical RK4 step t_k -> t_k + h
            wm = wm.tolist()
            k2 = self._f(2 * k + 1, x + 0.5 * h * k1, wm)
            k3 = self._f(2 * k + 1, x + 0.5 * h * k2, wm)
            k4 = self._f(2 * k + 2, x + h * k3, WL[j + 1])
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self._x = x if done is None else done
        self.n_emitted = k_stop
        # keep only the samples later steps can need (from n_emitted - 3 on)
        drop = max(0, k_stop - 3 - self._off)
        if drop:
            self._w = self._w[drop:]
            self._off += drop
        ns = model.n_state
        if self.record is not None:
            self.record.append(X[:, :ns])
            return self._empty()
        return (k_start,) + _spindle_states(model, X, XD)

    def _empty(self):
        z = np.empty((4, 0, 6))
        return self.n_emitted, z, z.copy(), z.copy()

    # -------------------------------------------------------------- API
    def push(self, wrench_window):
        """Add samples and integrate as far as the data allow.

        Parameters
        ----------
        wrench_window : ndarray (4, m, 6)
            The next m spindle-load samples of fl, fr, rl, rr (road axes, N and N m).

        Returns
        -------
        first_index : int
            Drive index of the first returned sample.
        pos, vel, acc : ndarray (4, k, 6)
            Spindle states of samples first_index .. first_index + k - 1 (k may be 0).
        """
        if self._finished:
            raise ValueError("Step1Stream.push: stream already finished")
        w = np.asarray(wrench_window, dtype=float)
        if w.ndim != 3 or w.shape[0] != 4 or w.shape[2] != 6:
            raise ValueError(f"Step1Stream.push: 'wrench_window' must have shape (4, m, 6), "
                             f"got {w.shape}")
        if not np.all(np.isfinite(w)):
            j, i, c = np.argwhere(~np.isfinite(w))[0]
            raise ValueError(f"Step1Stream.push: 'wrench_window' not finite at wheel {j}, "
                             f"sample {i} of the window (drive sample {self.n_received + i}), "
                             f"component {c}")
        self._w = np.concatenate((self._w, w.transpose(1, 0, 2)), axis=0)
        self.n_received += w.shape[1]
        # sample k is emitted together with the step k -> k + 1, which needs samples up to k + 2
        # (central rule) unless the drive ends: emit up to n_received - 3
        if self.n_received < 4:
            return self._empty()
        return self._advance(self.n_received - 2)

    def finish(self):
        """Integrate to the end of the drive and return the remaining spindle states.

        Returns
        -------
        first_index, pos, vel, acc : as :meth:`push`.
        """
        if self._finished:
            return self._empty()
        self._finished = True
        if self.n_received < 1:
            return self._empty()
        return self._advance(self.n_received)

    @property
    def state(self) -> np.ndarray:
        """State of system A at sample ``n_emitted`` (copy)."""
        return self._x[:self.model.n_state].copy()


def _spindle_states(model: VehicleModel, X, XD):
    """``model.spindle_state(X[:, :n_state], XD[:, :n_state])`` (X, XD (n, >= n_state): the
    augmented states of the stream); compiled (``core.kernels.system_a.spindle_states``: the
    same expressions, bit-identical) unless ``ROADCALC_KERNELS=numpy``."""
    from roadcalc_ros.core import kernels
    m = kernels.ready("system_a")
    ns = model.n_state
    if m is None or X.dtype != np.float64 or XD.dtype != np.float64 or X.shape != XD.shape \
            or not (X.flags.c_contiguous and XD.flags.c_contiguous):
        return model.spindle_state(X[:, :ns], XD[:, :ns])
    n = X.shape[0]
    pos, vel, acc = np.empty((4, n, 6)), np.empty((4, n, 6)), np.empty((4, n, 6))
    m.spindle_states(X, XD, pos, vel, acc)
    return pos, vel, acc


def _compiled_step1(stream, k_start, k_stop, X, XD):
    """The RK4 loop of :meth:`Step1Stream._advance` as a compiled kernel (fills X, XD, returns
    the state at k_stop), or None for the reference path (``ROADCALC_KERNELS=numpy``)."""
    from roadcalc_ros.core import kernels
    m = kernels.ready("system_a")
    if m is None:
        return None
    gf = stream._gf
    if (gf.ref is not None and gf._ref_tab.fn is not None) or \
            (gf.spin_ref is not None and gf._spin_tab.fn is not None):
        return _compiled_step1_callable(m, stream, k_start, k_stop, X, XD)
    return m.run_step1(stream, k_start, k_stop, X, XD)


def _fill_rows(tab, dst, lo, hi, b2) -> bool:
    """dst[k2 - b2] = tab.at(k2) for k2 = lo..hi through the callable's ``half_step_rows``
    (same values, the same last-value cache afterwards); False (dst untouched) when it has none
    or it cannot answer every one of them."""
    rows_fn = getattr(tab.fn, "half_step_rows", None)
    if rows_fn is None or hi < lo:
        return False
    got = rows_fn(tab.t0, tab.h, lo, hi)
    if got is None or got.shape != (hi - lo + 1, 2 * tab.width):
        return False
    dst[lo - b2:hi + 1 - b2] = got
    if tab._k2 is not None and lo <= tab._k2 <= hi:   # at() returns its cached value there
        dst[tab._k2 - b2] = tab._v
    tab._k2, tab._v = hi, np.array(dst[hi - b2])
    return True


def _compiled_step1_callable(m, stream, k_start, k_stop, X, XD):
    """The compiled loop for a Guide whose references are callables (the live sensor guidance,
    ``core.method.estimate.GuidanceTable``): the callables are evaluated here, in the reference
    path's order (per half step: pose, then spin), at exactly the half steps the loop reads,
    into small tables; the kernel then runs as with array references, so the result equals the
    reference path bit for bit.  A reference that cannot answer raises its error before any
    step, as it would at that half step (the stream is left unchanged in both cases).

    The kernel reads its tables at the half step k2 = 2 k; the sample indices it is given are
    shifted by ``base`` = k_start - 4 (with n and the window offset alike: the same samples, the
    same branches, since k - base >= 4 is never the first sample and n - base >= 4), so the
    tables hold only the rows from 2 base on."""
    gf = stream._gf
    args = getattr(stream, "_kernel_live", None)
    if args is None:
        sc, r0, wp = m.pack_vehicle(stream.model)
        args = stream._kernel_live = (sc, r0, wp, np.array(gf.Kl, dtype=float),
                                      np.array(gf.Cl, dtype=float), np.array(gf._Ksl, dtype=float),
                                      np.array(gf._Csl, dtype=float), np.array(gf._Kil, dtype=float))
    sc, r0, wp, K, C, Ks, Cs, Ki = args
    n = stream.n_received
    k_last = k_stop - 1
    k2_max = 2 * k_last + 2 if k_last + 1 < n else 2 * k_last
    base = k_start - 4 if k_start >= 4 else 0
    b2 = 2 * base
    guide_on = bool(gf.active)
    spin_on = gf.spin_ref is not None
    ref_const = gf.ref is None
    pose_tab = gf._ref_tab if guide_on and not ref_const else None
    spin_tab = gf._spin_tab if spin_on else None

    def table(tab, width):
        if tab is None:
            return np.zeros((1, 2 * width)), False
        if tab.fn is None:            # an array reference: its rows from 2 base on (a view)
            return np.ascontiguousarray(tab.tab[b2:], dtype=float), False
        return np.empty((k2_max + 1 - b2, 2 * width)), True

    if ref_const:
        rtab, fill_pose = np.concatenate((gf.pose0, np.zeros(6)))[None, :].astype(float), False
    else:
        rtab, fill_pose = table(pose_tab, 6)
    stab, fill_spin = table(spin_tab, 4)
    # issue 12: a reference with ``half_step_rows`` (GuidanceTable.references) gives the
    # window's half steps in one array, equal to its per-call values; else (or when it cannot
    # answer all of them: the per-call loop raises the first one's error) one call per half step
    if fill_pose and _fill_rows(pose_tab, rtab, 2 * k_start, k2_max, b2):
        fill_pose = False
    if fill_spin and _fill_rows(spin_tab, stab, 2 * k_start, k2_max, b2):
        fill_spin = False
    for k2 in range(2 * k_start, k2_max + 1) if (fill_pose or fill_spin) else ():
        if fill_pose:
            rtab[k2 - b2] = pose_tab.at(k2)
        if fill_spin:
            stab[k2 - b2] = spin_tab.at(k2)
    if (pose_tab is not None and not fill_pose and k2_max - b2 >= rtab.shape[0]) or \
            (spin_tab is not None and not fill_spin and k2_max - b2 >= stab.shape[0]):
        return None            # an array reference too short: the reference path says so
    W = np.ascontiguousarray(stream._w, dtype=float)
    x0 = np.ascontiguousarray(stream._x, dtype=float)
    return m.step1_advance(W, x0, int(k_start - base), int(k_stop - base), int(n - base),
                           int(stream._off - base), float(stream.h), sc, r0, wp, guide_on, K, C,
                           rtab, ref_const, spin_on, Ks, Cs, Ki, stab, X, XD)


@dataclass
class Step1Result:
    """Result of :func:`simulate_step1`: spindle states (4, n, 6) at the sample times."""
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    x_final: np.ndarray


def simulate_step1(model: VehicleModel, t, wrench, x0, *, guide: Guide | None = None):
    """Offline step 1: spindle states of system A driven by sampled spindle loads.

    Parameters
    ----------
    model : VehicleModel
    t : ndarray (n,)
        Uniform sample times [s], n >= 2.
    wrench : ndarray (4, n, 6)
        Spindle loads fl, fr, rl, rr at those times (road axes, N and N m).
    x0 : ndarray (n_state,)
        State at t[0].
    guide : Guide, optional
        Drift guidance (default ``Guide()``).

    Returns
    -------
    Step1Result
        ``pos, vel, acc`` (4, n, 6) and the final state.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"simulate_step1: 't' must be a 1-D array of >= 2 times, got shape "
                         f"{t.shape}")
    dt = np.diff(t)
    h = (t[-1] - t[0]) / (t.size - 1)
    if not np.all(np.isfinite(t)) or h <= 0 or np.abs(dt - h).max() > 1e-6 * h:
        i = int(np.argmax(np.abs(dt - h))) if np.all(np.isfinite(t)) else 0
        raise ValueError(f"simulate_step1: 't' must be finite, increasing and uniform "
                         f"(deviation at index {i + 1})")
    wrench = np.asarray(wrench, dtype=float)
    if wrench.shape != (4, t.size, 6):
        raise ValueError(f"simulate_step1: 'wrench' must have shape (4, {t.size}, 6), "
                         f"got {wrench.shape}")
    s = Step1Stream(model, float(h), x0, guide=guide, t0=float(t[0]))
    parts = [s.push(wrench), s.finish()]
    pos = np.concatenate([p[1] for p in parts], axis=1)
    vel = np.concatenate([p[2] for p in parts], axis=1)
    acc = np.concatenate([p[3] for p in parts], axis=1)
    return Step1Result(t=t, pos=pos, vel=vel, acc=acc, x_final=s.state)


def _body_rates(eta, eta_dot):
    """Body angular velocity (..., 3) from ZYX Cardan angles and their rates (inverse of
    vehicle.euler_rates): w = [phi' - psi' s(theta), theta' c(phi) + psi' c(theta) s(phi),
    -theta' s(phi) + psi' c(theta) c(phi)]."""
    f, t = eta[..., 0], eta[..., 1]
    fd, td, pd = eta_dot[..., 0], eta_dot[..., 1], eta_dot[..., 2]
    return np.stack((fd - pd * np.sin(t),
                     td * np.cos(f) + pd * np.cos(t) * np.sin(f),
                     -td * np.sin(f) + pd * np.cos(t) * np.cos(f)), axis=-1)


def state_from_truth(model: VehicleModel, chassis_pose, chassis_velocity, spindle_pos,
                     spindle_vel, drive_torque=None) -> np.ndarray:
    """System-A state at one sample rebuilt from recorded ground truth (e.g. a virtual
    measurement's ``/truth`` topics), for the initial state of step 1.

    The spindle ``ry`` holds carrier pitch + spin angle; the carrier pitch is taken as the
    chassis pitch plus the quasi-static wind-up of its bushing under the drive torque
    (-share T / k_ry), its pitch rate as the chassis pitch rate, the rest of ``ry`` is spin.
    The driver integrator is set from ``drive_torque`` (total, N m; 0 if None).

    Parameters
    ----------
    model : VehicleModel
    chassis_pose, chassis_velocity : array (6,)
        [x, y, z, roll, pitch, yaw] of the chassis CG and its time derivative.
    spindle_pos, spindle_vel : array (4, 6)
        Spindle states (DESIGN.md order) of fl, fr, rl, rr.
    drive_torque : float, optional
        Total rear drive torque of the driver at that sample [N m].

    Returns
    -------
    x : ndarray (n_state,)
    """
    cp = np.asarray(chassis_pose, dtype=float)
    cv = np.asarray(chassis_velocity, dtype=float)
    sp = np.asarray(spindle_pos, dtype=float)
    sv = np.asarray(spindle_vel, dtype=float)
    for name, a, shape in (("chassis_pose", cp, (6,)), ("chassis_velocity", cv, (6,)),
                           ("spindle_pos", sp, (4, 6)), ("spindle_vel", sv, (4, 6))):
        if a.shape != shape:
            raise ValueError(f"state_from_truth: '{name}' must have shape {shape}, "
                             f"got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"state_from_truth: '{name}' not finite at index "
                             f"{tuple(np.argwhere(~np.isfinite(a))[0])}")
    T = 0.0 if drive_torque is None else float(drive_torque)
    p = model.params
    x = np.zeros(model.n_state)
    eta = np.empty((5, 3))
    eta_d = np.empty((5, 3))
    eta[0], eta_d[0] = cp[3:], cv[3:]
    eta[1:, 0], eta[1:, 2] = sp[:, 3], sp[:, 5]
    eta_d[1:, 0], eta_d[1:, 2] = sv[:, 3], sv[:, 5]
    # carrier pitch = chassis pitch + bushing wind-up -share T / k_ry (carrier <- -share T)
    eta[1:, 1] = cp[4] - model.drive_share * T / model.k_rot[:, 1]
    eta_d[1:, 1] = cv[4]
    x[0:3], x[3:15] = cp[:3], sp[:, :3].ravel()
    x[15:30] = eta.ravel()
    x[30:33], x[33:45] = cv[:3], sv[:, :3].ravel()
    x[45:60] = _body_rates(eta, eta_d).ravel()
    x[60:64] = sp[:, 4] - eta[1:, 1]
    x[64:68] = sv[:, 4] - eta_d[1:, 1]
    # driver: kp e + ki zi = T
    e = model.target_speed - (cv[0] * np.cos(cp[5]) + cv[1] * np.sin(cp[5]))
    x[68] = (T - p.kp * e) / p.ki if p.ki > 0.0 else 0.0
    return x
