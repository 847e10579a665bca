"""Steps 1 and 2 as one stream of windows (bounded memory for long drives).

:class:`TwoStepStream` runs the same pieces as :func:`roadcalc_ros.core.method.twostep.two_step`
(:func:`~roadcalc_ros.core.method.twostep.make_step1_stream`: the step-1 stream with its
guidance, :func:`~roadcalc_ros.core.method.twostep.make_inverter`: one surrogate
:class:`~roadcalc_ros.core.models.surrogates.base.Inverter` per wheel) window by window: the
wrench window goes into step 1, the spindle states step 1 emits go with their wrench samples
into the four inverters, and what both emit is returned at once. Only a few samples are held
between windows (step 1 lags 2 samples, the inverters ``stencil/2 - 1``); the inverters
forget the surrogate states of emitted samples (:meth:`Inverter.release_states`).

The step-1 reference (the chassis pose and the spindle ``ry`` angles the guidance follows, a
virtual measurement's ``/truth``) arrives window by window too (:class:`StreamTable`: the same
values and rates, bit for bit, as the whole-drive table of
:mod:`roadcalc_ros.core.method.step1`). What must be known before the first window: the
system-A start state (from the reference's first sample, as in ``two_step``) and the driver's
target speed (configuration, the reference's info, or the chassis speed at the reference's
last sample, which the caller reads first). Or the caller gives its own step-1 stream
(``step1=``, e.g. the sensor-guided
:class:`~roadcalc_ros.core.method.guided.SensorStep1Stream` of ``io.invert_stream``).

Output equals ``two_step``: the spindle states bit for bit (step 1 is sample by sample), the
profiles to rounding (the inverters' FIR/recursion over a window vs the whole drive; measured
~1e-15 relative). Core: numpy only.
"""
from __future__ import annotations

import numpy as np

from roadcalc_ros.core.method.twostep import (Step1Reference, TwoStepConfig, make_inverter,
                                              make_step1_stream)
from roadcalc_ros.core.models.surrogates import WHEELS
from roadcalc_ros.core.models.vehicle import VehicleModel

__all__ = ["StreamTable", "TwoStepStream", "StreamOutput"]


class StreamTable:
    """Reference value and rate (2 width,) at half-step index k2, from samples that arrive in
    windows (``extend``); the arithmetic of step 1's whole-drive table (nodes: the sample and the
    central difference, one-sided at the ends; midpoints: mean and difference quotient). The
    last sample's one-sided rate is known once :meth:`close` is called (end of the drive).
    Samples more than 3 behind the last request are dropped."""

    def __init__(self, h: float, name: str, width: int):
        self.h, self.name, self.width = float(h), name, width
        self._r = np.empty((0, width))
        self._off = 0            # sample index of self._r[0]
        self._n = 0              # samples received
        self.closed = False
        # not a whole-drive table: the compiled step-1 kernel (core.kernels.system_a, which
        # indexes one array by absolute half-step) then leaves this stream to the reference
        # loop, bit-identical to it
        self.fn = self.at

    def extend(self, rows) -> None:
        rows = np.asarray(rows, dtype=float).reshape(-1, self.width)
        self._r = np.concatenate((self._r, rows))
        self._n += rows.shape[0]

    def close(self) -> None:
        self.closed = True

    def _row(self, k):
        return self._r[k - self._off]

    def at(self, k2: int) -> np.ndarray:
        k, odd = divmod(int(k2), 2)
        h, n = self.h, self._n
        last = self.closed and k == n - 1 and k > 0
        hi = k if last else k + 1                 # highest sample this value needs
        if k < self._off + (1 if (k > 0 and not odd) else 0) or hi >= n:
            raise ValueError(f"Guide: '{self.name}': sample {hi} needed, {n} received"
                             f"{'' if self.closed else ' so far'}")
        if odd:
            a, b = self._row(k), self._row(k + 1)
            out = np.concatenate((0.5 * (a + b), (b - a) / h))
        else:
            r = self._row(k)
            if k == 0:
                rate = (self._row(1) - r) / h
            elif k == n - 1:                      # closed: the drive's last sample
                rate = (r - self._row(k - 1)) / h
            else:
                rate = (self._row(k + 1) - self._row(k - 1)) / (2.0 * h)
            out = np.concatenate((r, rate))
        drop = k - 3 - self._off
        if drop > 256:
            self._r = self._r[drop:]
            self._off += drop
        return out


class StreamOutput:
    """What one :meth:`TwoStepStream.push` / :meth:`~TwoStepStream.finish` returns.

    ``state_first`` and ``pos, vel, acc`` (4, k, 6): spindle states of samples
    ``state_first ..``; ``profile_first`` and ``u`` (4, j, 6): virtual road of samples
    ``profile_first ..``; ``residual_max``: largest |eq. 47 residual| over those j samples.
    """

    __slots__ = ("state_first", "pos", "vel", "acc", "profile_first", "u", "residual_max")

    def __init__(self, state_first, pos, vel, acc, profile_first, u, residual_max):
        self.state_first, self.pos, self.vel, self.acc = state_first, pos, vel, acc
        self.profile_first, self.u, self.residual_max = profile_first, u, residual_max


class TwoStepStream:
    """Steps 1 and 2 (all four wheels) fed window by window (module docstring).

    Parameters
    ----------
    cfg : TwoStepConfig
    t0 : float
        Time of the first sample [s].
    sample_period : float
        h [s] (as ``two_step``: ``(t[-1] - t[0]) / (n - 1)`` of the whole drive).
    wrench0 : array (4, 6)
        First measured sample.
    reference_head : Step1Reference, optional
        The reference's first samples (>= 2; from the drive's first sample on): start state and
        the guidance's first targets; later samples go with each :meth:`push`.
    target_speed : float
        Driver target speed of system A [m/s] (module docstring).
    step1 : optional
        A step-1 stream built by the caller instead (``wrench0``, ``reference_head`` and
        ``target_speed`` are then not used): e.g. the sensor-guided
        :class:`roadcalc_ros.core.method.guided.SensorStep1Stream`, whose sensor messages the
        caller pushes itself; ``push(wrench) -> (first, pos, vel, acc)``, ``finish()``,
        ``model``, ``x0`` (known once step 1 has started).
    """

    def __init__(self, cfg: TwoStepConfig, t0: float, sample_period: float, wrench0=None, *,
                 reference_head: Step1Reference | None = None, target_speed: float | None = None,
                 step1=None):
        self.cfg = cfg
        self.h = float(sample_period)
        self._pose_tab = self._spin_tab = None
        if step1 is not None:
            self.step1 = step1
            self.model = step1.model
            self.target_speed = self.model.target_speed
        else:
            self._init_step1(float(t0), wrench0, reference_head, target_speed)
        self.has_spin_reference = self._spin_tab is not None
        self.inverters = [make_inverter(cfg, w, self.h) for w in WHEELS]
        self._buf = np.empty((4, 0, 24))      # pos|vel|acc|wrench of samples from _b0 on
        self._b0 = 0
        self._w = np.empty((4, 0, 6))         # wrench samples not yet through step 1
        self._w0 = 0
        self.n_received = 0

    @property
    def x0(self):
        """System-A start state of step 1 (None while a caller's step 1 has not started)."""
        return getattr(self.step1, "x0", None) if self._x0 is None else self._x0

    _x0 = None

    def _init_step1(self, t0, wrench0, reference_head, target_speed):
        if target_speed is None:
            raise ValueError("TwoStepStream: 'target_speed' is needed")
        self.model = VehicleModel(self.cfg.vehicle, target_speed=float(target_speed))
        self.step1 = make_step1_stream(self.cfg, t0, self.h, wrench0, reference_head,
                                       model=self.model)
        self._x0 = self.step1.state
        self.target_speed = self.model.target_speed
        gf = self.step1._gf
        if reference_head is not None:        # the guidance reads windowed tables instead
            if gf._ref_tab is not None:
                self._pose_tab = gf._ref_tab = StreamTable(self.h, "reference", 6)
            if gf._spin_tab is not None:
                self._spin_tab = gf._spin_tab = StreamTable(self.h, "spin_reference", 4)

    def push(self, wrench, pose=None, spin=None, **step1_kw) -> StreamOutput:
        """Next m samples: ``wrench`` (4, m, 6); with a reference also its chassis ``pose``
        (m, 6) and (when spin-guided) the spindle ``ry`` angles ``spin`` (m, 4); ``step1_kw``
        go to a caller's step-1 stream's ``push`` (e.g. the sensor messages)."""
        w = np.asarray(wrench, dtype=float)
        if self._pose_tab is not None:
            if pose is None:
                raise ValueError("TwoStepStream.push: the reference pose of the window is missing")
            self._pose_tab.extend(pose)
        if self._spin_tab is not None:
            if spin is None:
                raise ValueError("TwoStepStream.push: the spindle ry angles of the window are "
                                 "missing")
            self._spin_tab.extend(spin)
        self._w = np.concatenate((self._w, w), axis=1)
        self.n_received += w.shape[1]
        return self._step2(self.step1.push(w, **step1_kw), final=False)

    def finish(self) -> StreamOutput:
        """End of the drive: flush step 1 and the inverters."""
        for tab in (self._pose_tab, self._spin_tab):
            if tab is not None:
                tab.close()
        return self._step2(self.step1.finish(), final=True)

    def _step2(self, s1, final: bool) -> StreamOutput:
        k0, pos, vel, acc = s1
        m = pos.shape[1]
        w = self._w[:, k0 - self._w0:k0 - self._w0 + m]
        self._w = self._w[:, k0 - self._w0 + m:]
        self._w0 = k0 + m
        self._buf = np.concatenate((self._buf, np.concatenate((pos, vel, acc, w), axis=2)),
                                   axis=1)
        us, first, rmax = [], None, 0.0
        sur = self.cfg.surrogate_model
        for j, (wh, inv) in enumerate(zip(WHEELS, self.inverters)):
            try:
                f, u = inv.push(pos[j], vel[j], acc[j], w[j])
                if final:
                    f2, u2 = inv.finish()
                    if u.shape[0] == 0:
                        f = f2
                    u = np.concatenate((u, u2))
            except ValueError as exc:
                raise ValueError(f"two_step: wheel {wh}: {exc}") from None
            us.append(u)
            first = f
            jn = u.shape[0]
            if jn:
                q_b, v_b = inv.state()
                o = f - inv.state_offset
                b = self._buf[j, f - self._b0:f - self._b0 + jn]
                res = sur.spindle_load(wh, b[:, 0:6], b[:, 6:12], b[:, 12:18], q_b[o:o + jn],
                                       v_b[o:o + jn]) - b[:, 18:24]
                rmax = max(rmax, float(np.abs(res).max()))
                inv.release_states()
        jn = us[0].shape[0]
        if jn:
            drop = first + jn - self._b0
            self._buf = self._buf[:, drop:]
            self._b0 += drop
        return StreamOutput(k0, pos, vel, acc, first if first is not None else 0,
                            np.stack(us), rmax)
