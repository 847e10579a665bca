"""Step 1 guided live by a drive's recorded sensors: what ``vehicle_node`` runs.

:class:`SensorStep1Stream` chains the estimator's stream
(:class:`roadcalc_ros.core.method.estimate.SensorGuideStream`: wrench windows and sensor
messages -> chassis-pose and spin reference rows) with step 1
(:class:`roadcalc_ros.core.method.step1.Step1Stream`).  Step 1 reads its guidance at the half steps
through :class:`~roadcalc_ros.core.method.estimate.GuidanceTable`, which grows with the
estimator's rows and has the offline array reference's arithmetic, so the spindle motion
equals the offline step 1 of ``roadcalc invert`` (:func:`roadcalc_ros.io.guidance.run_step1`
with :func:`~roadcalc_ros.core.method.estimate.guidance_from_sensors`) for any window sizes
and any batching of the sensor messages.

Step 1 of sample k needs the reference up to sample k + 2 (its RK4 step ends at k + 1, whose
rate is a central difference), so wrench samples are passed on to step 1 only as far as the
guidance has rows: the stream lags the estimator's lag (one sensor period: a row waits for a
stamp at or after its time from every sensor in use) plus step 1's two samples; at the start
once, until the start-state fit's window (``start_fit``, 0.5 s) of rows and loads is in.

What a live stream cannot know before the end: the driver's target speed, which the offline
pass fits from the whole drive.  It is a parameter here (``target_speed``; give the offline
fit, e.g. from the same drive, or the known test speed).
"""
from __future__ import annotations

import numpy as np

from .step1 import Guide, Step1Stream
from ..models.vehicle import VehicleModel
from .estimate import (GuidanceTable, SensorGuideStream, initial_state_from_guidance,
                       start_fit_rows)

__all__ = ["SensorStep1Stream"]


class SensorStep1Stream:
    """Streaming step 1 guided by sensors (module docstring).

    Parameters
    ----------
    model : VehicleModel
        System A (its target speed is replaced by ``target_speed``).
    t0, h : float
        First wrench sample time and sample period [s].
    setup : "ins" | "imu" | "wheels"
    target_speed : float
        Driver target speed [m/s].
    config, mount : optional
        Estimator settings and sensor mounting (as :func:`guidance_from_sensors`).
    with_imu : bool
        ``ins`` with the IMU (as offline when the drive has one).
    """

    def __init__(self, model: VehicleModel, t0: float, h: float, setup: str, target_speed: float,
                 *, config=None, mount=None, with_imu: bool = True):
        self.setup = setup
        self.gs = SensorGuideStream(model, t0, h, setup, config=config, mount=mount,
                                    with_imu=with_imu)
        self.model = VehicleModel(model.params, target_speed=float(target_speed))
        self.t0, self.h = float(t0), float(h)
        self.table = GuidanceTable(t0, h)
        proto = self.gs.guide(np.zeros((2, 6)), np.zeros((2, 4)))
        pose_ref, spin_ref = self.table.references()
        self.guide = Guide(horizontal_bandwidth=proto.horizontal_bandwidth,
                           horizontal_damping=proto.horizontal_damping,
                           vertical_bandwidth=proto.vertical_bandwidth,
                           vertical_damping=proto.vertical_damping,
                           reference=pose_ref, spin_reference=spin_ref,
                           spin_bandwidth=proto.spin_bandwidth)
        self._w = np.empty((4, 0, 6))      # wrench samples received, not yet given to step 1
        self._w0 = None
        self.s1: Step1Stream | None = None
        self.x0 = None
        self.n_received = 0
        self.n_emitted = 0

    def _empty(self):
        z = np.empty((4, 0, 6))
        return self.n_emitted, z, z.copy(), z.copy()

    def _rows(self, out) -> None:
        _, ref, spin = out
        if ref.shape[0]:
            self.table.extend(ref, spin)

    def _feed(self, final: bool):
        if self.s1 is None:
            if self.table.n_rows == 0:
                return self._empty()
            # the start-state fit needs its window of guidance rows and loads (the start of a
            # live stream waits for them once, offline the same rows are used)
            need = start_fit_rows(self.gs.start_fit_window, self.h)
            if not final and (self.table.n_rows < need or self.n_received < need):
                return self._empty()
            ref, spin = self.table.head(need)
            self.x0 = initial_state_from_guidance(
                self.model, self._w0, self.gs.first,
                start=self.gs.start_fit_input(self._w, ref, spin))
            self.s1 = Step1Stream(self.model, self.h, self.x0, guide=self.guide, t0=self.t0)
        given = self.s1.n_received
        upto = self.n_received if final else min(self.n_received, self.table.n_rows)
        parts = []
        if upto > given:
            parts.append(self.s1.push(self._w[:, :upto - given]))
            self._w = self._w[:, upto - given:]
        if final:
            parts.append(self.s1.finish())
        parts = [p for p in parts if p[1].shape[1]]
        if not parts:
            return self._empty()
        first = parts[0][0]
        if len(parts) == 1:                # (a push: its arrays as they are)
            pos, vel, acc = parts[0][1:]
        else:
            pos, vel, acc = (np.concatenate([p[i] for p in parts], axis=1) for i in (1, 2, 3))
        self.n_emitted = first + pos.shape[1]
        self.table.release(self.s1.n_emitted)
        return first, pos, vel, acc

    def push(self, wrench_window, odom=None, imu=None, joints=None):
        """Add wrench samples (4, m, 6) (m may be 0) and sensor messages (records or None);
        returns ``(first_index, pos, vel, acc)`` of the spindle states now ready."""
        w = np.asarray(wrench_window, dtype=float)
        if w.ndim != 3 or w.shape[0] != 4 or w.shape[2] != 6:
            raise ValueError(f"SensorStep1Stream.push: 'wrench_window' must have shape (4, m, 6), "
                             f"got {w.shape}")
        if self._w0 is None and w.shape[1]:
            self._w0 = w[:, 0].copy()
        self._rows(self.gs.push(w, odom=odom, imu=imu, joints=joints))
        self._w = np.concatenate((self._w, w), axis=1)
        self.n_received += w.shape[1]
        return self._feed(final=False)

    def waiting_for(self) -> float | None:
        """The sensor time that unblocks the next guidance row (None: no wrench sample waits
        for one), :meth:`SensorGuideStream.waiting_for`."""
        return self.gs.waiting_for()

    def finish(self):
        """The remaining spindle states (the guidance holds the sensors' last values)."""
        self._rows(self.gs.finish())
        self.table.close()
        if self.n_received == 0:
            return self._empty()
        return self._feed(final=True)
