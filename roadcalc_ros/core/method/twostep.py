"""The two-step procedure offline (paper §3.1): step 1 then step 2 per wheel.

* Step 1 (eq. 36 / 48): force-excited simulation of system A (:class:`VehicleModel`) with the
  measured spindle loads ``v_REF`` gives the spindle motion ``q_R, v_R, q''_R`` of each wheel
  (:class:`roadcalc_ros.core.method.step1.Step1Stream`, RK4 at the sample period, drift guidance).
* Step 2 (eqs. 45-47): per wheel, the control-constraint DAE of the tire surrogate driven by
  that motion is solved for the virtual road ``u_j`` (the surrogate's streaming
  :class:`~roadcalc_ros.core.models.surrogates.base.Inverter`; any model of the protocol, chosen
  by the configuration's ``model:`` key, :func:`roadcalc_ros.core.models.surrogates.from_config`).

The streaming node suite builds its pieces with the same functions as :func:`two_step`
(:func:`make_step1_stream`, :func:`make_inverter`), and both pieces give the same samples for
any window size, so the node suite reproduces :func:`two_step` to rounding (measured 7e-15
relative for ``roadcalc run`` with 50-sample windows against ``roadcalc invert``).  Files are
not read here (core): ``roadcalc_ros.io.inputs.load_two_step_config`` and
``roadcalc_ros.io.inputs.load_reference`` build the inputs from YAML and bags.

What step 1 assumes known (:class:`Step1Reference`, built from a virtual measurement's
``/truth/...`` topics by ``roadcalc_ros.io`` or given by hand):

* with a reference: the chassis pose at every sample (drift guidance towards it, ref. 27 of the
  paper), the spindle ``ry`` angles (spin guidance), and the system-A state at the first sample
  rebuilt from the truth at t0 (:func:`roadcalc_ros.core.method.step1.state_from_truth`);
* without one: the car starts at ``initial_speed`` (default: the driver's target speed) driving
  straight along +x from the road origin, in equilibrium with the first measured sample
  (:meth:`VehicleModel.initial_state` with ``wheel_loads``); the guidance then holds y, yaw,
  height, roll and pitch at their initial values (spindle motion only qualitative, see
  :mod:`roadcalc_ros.core.method.step1`).

Target speed of the driver (part of system A): :attr:`TwoStepConfig.target_speed`; when None,
the reference's ``target_speed`` (if known), else the forward chassis speed at the reference's
last sample, else an error.  With spin guidance a wrong target only changes the guidance torque
(its integral removes the mismatch); system AB must use the same value (Theorem 2), which is why
:class:`TwoStepResult` carries it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from roadcalc_ros.core.method.step1 import Guide, Step1Stream, state_from_truth
from roadcalc_ros.core.models.surrogates import WHEELS, Inverter, Surrogate, from_config
from roadcalc_ros.core.models.surrogates.diagonal import DEFAULT_STENCIL, DEFAULT_SUBSTEPS
from roadcalc_ros.core.models.vehicle import VehicleModel

__all__ = ["TwoStepConfig", "Step1Reference", "TwoStepResult", "make_model", "make_guide",
           "initial_state", "make_step1_stream", "make_inverter", "two_step", "WHEELS"]


@dataclass
class TwoStepConfig:
    """Configuration of the two-step procedure (plain data; the io layer reads the files).

    Parameters
    ----------
    vehicle : dict
        Merged vehicle parameters (``roadcalc_ros.io.config.load_vehicle``).
    surrogate : dict
        Surrogate configuration (DESIGN.md ``surrogate:`` block, optional ``wheels:``, optional
        ``model:`` and the model's blocks); :attr:`surrogate_model` is the Surrogate built from
        it.
    target_speed : float or None
        Driver target speed [m/s]; None: from the reference (module docstring).
    initial_speed : float or None
        Start speed [m/s] when no reference is given; None: the target speed.
    guide : dict
        Keyword arguments of :class:`roadcalc_ros.core.method.step1.Guide` (bandwidths, dampings;
        not the references, which come from :class:`Step1Reference`).
    spin_guidance : bool
        Guide the wheel spin towards the reference's spindle ``ry`` (when it has them).
    substeps, stencil : int
        Radau IIA steps per sample and Lagrange stencil of the inversion.
    vehicle_name : str
        For messages and output metadata.
    """
    vehicle: dict
    surrogate: dict
    target_speed: float | None = None
    initial_speed: float | None = None
    guide: dict = field(default_factory=dict)
    spin_guidance: bool = True
    substeps: int = DEFAULT_SUBSTEPS
    stencil: int = DEFAULT_STENCIL
    vehicle_name: str = ""

    def __post_init__(self):
        if not isinstance(self.vehicle, Mapping):
            raise ValueError(f"TwoStepConfig: 'vehicle' must be a dict, got "
                             f"{type(self.vehicle).__name__}")
        if not isinstance(self.surrogate, Mapping):
            raise ValueError(f"TwoStepConfig: 'surrogate' must be a dict, got "
                             f"{type(self.surrogate).__name__}")
        for k in ("target_speed", "initial_speed"):
            v = getattr(self, k)
            if v is not None:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                        or v < 0:
                    raise ValueError(f"TwoStepConfig: '{k}' must be a finite number >= 0 [m/s] "
                                     f"or None, got {v!r}")
                setattr(self, k, float(v))
        if not isinstance(self.guide, Mapping):
            raise ValueError("TwoStepConfig: 'guide' must be a dict of Guide keyword arguments")
        for k in self.guide:
            if k in ("reference", "spin_reference"):
                raise ValueError(f"TwoStepConfig: guide[{k!r}] comes from the Step1Reference, "
                                 f"not the configuration")
        Guide(**self.guide)                                 # validates the values
        # the tire surrogate (validates the configuration, names the key)
        self.surrogate_model: Surrogate = from_config(self.surrogate)
        if not self.vehicle_name:
            self.vehicle_name = str(self.vehicle.get("name", ""))


@dataclass
class Step1Reference:
    """What step 1 takes as known about the drive (a virtual measurement's ``/truth``).

    Attributes
    ----------
    t : ndarray (n,)
        Sample times of the reference [s] (must start at the drive's first sample).
    chassis_pose : ndarray (n, 6)
        Chassis CG pose [x, y, z, roll, pitch, yaw] [m, rad].
    chassis_velocity : ndarray (n, 6)
        Its time derivative; only the first sample is used (initial state).
    spindle_pos, spindle_vel : ndarray (4, n, 6) or None
        True spindle motion (for the spin guidance, ``ry``, and the initial state).
    drive_torque : ndarray (n,) or None
        Total rear drive torque of the driver [N m] (initial driver state).
    target_speed : float or None
        Driver target speed [m/s] when known.
    """
    t: np.ndarray
    chassis_pose: np.ndarray
    chassis_velocity: np.ndarray
    spindle_pos: np.ndarray | None = None
    spindle_vel: np.ndarray | None = None
    drive_torque: np.ndarray | None = None
    target_speed: float | None = None

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        n = self.t.size
        if self.t.ndim != 1 or n < 2:
            raise ValueError(f"Step1Reference: 't' must have shape (n,) with n >= 2, "
                             f"got {self.t.shape}")
        for name, shape in (("chassis_pose", (n, 6)), ("chassis_velocity", (n, 6)),
                            ("spindle_pos", (4, n, 6)), ("spindle_vel", (4, n, 6)),
                            ("drive_torque", (n,))):
            a = getattr(self, name)
            if a is None:
                if name in ("chassis_pose", "chassis_velocity"):
                    raise ValueError(f"Step1Reference: '{name}' is required")
                continue
            a = np.asarray(a, dtype=float)
            if a.shape != shape:
                raise ValueError(f"Step1Reference: '{name}' must have shape {shape}, "
                                 f"got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"Step1Reference: '{name}' not finite at index "
                                 f"{tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])}")
            setattr(self, name, a)
        if (self.spindle_pos is None) != (self.spindle_vel is None):
            raise ValueError("Step1Reference: give both 'spindle_pos' and 'spindle_vel' or neither")

    @property
    def forward_speed(self) -> np.ndarray:
        """Chassis forward speed (n,) [m/s] (velocity along the heading)."""
        psi = self.chassis_pose[:, 5]
        return self.chassis_velocity[:, 0] * np.cos(psi) + self.chassis_velocity[:, 1] * np.sin(psi)

    def window(self, t0: float, h: float, n: int | None = None) -> "Step1Reference":
        """The part of the reference from the sample at ``t0`` on (``n`` samples if given)."""
        k = int(round((t0 - self.t[0]) / h))
        if k < 0 or abs(self.t[0] + k * h - t0) > 1e-3 * h or k >= self.t.size - 1:
            raise ValueError(f"Step1Reference: no sample at t0 = {t0!r} s (reference covers "
                             f"{self.t[0]!r} .. {self.t[-1]!r} s)")
        stop = None if n is None else k + n
        if stop is not None and stop > self.t.size:
            raise ValueError(f"Step1Reference: {n} samples from t0 = {t0!r} s needed, the "
                             f"reference has {self.t.size - k}")
        sl = slice(k, stop)
        return Step1Reference(
            t=self.t[sl], chassis_pose=self.chassis_pose[sl],
            chassis_velocity=self.chassis_velocity[sl],
            spindle_pos=None if self.spindle_pos is None else self.spindle_pos[:, sl],
            spindle_vel=None if self.spindle_vel is None else self.spindle_vel[:, sl],
            drive_torque=None if self.drive_torque is None else self.drive_torque[sl],
            target_speed=self.target_speed)


def _target_speed(cfg: TwoStepConfig, reference: Step1Reference | None) -> float:
    if cfg.target_speed is not None:
        return cfg.target_speed
    if reference is not None:
        if reference.target_speed is not None:
            return float(reference.target_speed)
        return float(reference.forward_speed[-1])
    raise ValueError("two_step: the driver's target speed is unknown: set "
                     "TwoStepConfig.target_speed (CLI: --speed) or give a reference")


def make_model(cfg: TwoStepConfig, reference: Step1Reference | None = None) -> VehicleModel:
    """System A of the configuration with its target speed (module docstring)."""
    return VehicleModel(cfg.vehicle, target_speed=_target_speed(cfg, reference))


def make_guide(cfg: TwoStepConfig, reference: Step1Reference | None) -> Guide:
    """Step-1 drift guidance: the configured gains with the reference's chassis pose and (if
    ``cfg.spin_guidance``) spindle ``ry`` angles as targets."""
    kw = dict(cfg.guide)
    if reference is not None:
        kw["reference"] = reference.chassis_pose
        if cfg.spin_guidance and reference.spindle_pos is not None:
            kw["spin_reference"] = np.ascontiguousarray(reference.spindle_pos[:, :, 4].T)
    return Guide(**kw)


def initial_state(cfg: TwoStepConfig, model: VehicleModel, wrench0,
                  reference: Step1Reference | None = None) -> np.ndarray:
    """System-A state at the first sample (module docstring says what is assumed).

    Parameters
    ----------
    cfg : TwoStepConfig
    model : VehicleModel
    wrench0 : array (4, 6)
        Measured spindle loads of the first sample [N, N m].
    reference : Step1Reference, optional
        Truth from the first sample on.

    Returns
    -------
    x0 : ndarray (n_state,)
    """
    w0 = np.asarray(wrench0, dtype=float)
    if w0.shape != (4, 6):
        raise ValueError(f"initial_state: 'wrench0' must have shape (4, 6), got {w0.shape}")
    if reference is not None and reference.spindle_pos is not None:
        T0 = None if reference.drive_torque is None else float(reference.drive_torque[0])
        return state_from_truth(model, reference.chassis_pose[0], reference.chassis_velocity[0],
                                reference.spindle_pos[:, 0], reference.spindle_vel[:, 0], T0)
    v0 = cfg.initial_speed if cfg.initial_speed is not None else model.target_speed
    x0 = model.initial_state(v0, w0)
    if reference is not None:          # chassis pose/rate known, spindles not: move the car
        d = reference.chassis_pose[0, :3] - x0[0:3]
        x0[0:15] += np.tile(d, 5)
    return x0


def make_step1_stream(cfg: TwoStepConfig, t0: float, sample_period: float, wrench0,
                      reference: Step1Reference | None = None, *,
                      model: VehicleModel | None = None) -> Step1Stream:
    """Step 1 as a stream (what ``vehicle_node`` runs), set up exactly as :func:`two_step`.

    Parameters
    ----------
    cfg : TwoStepConfig
    t0 : float
        Time of the drive's first sample [s].
    sample_period : float
        h [s].
    wrench0 : array (4, 6)
        First sample of the measured loads (initial state without a reference).
    reference : Step1Reference, optional
        Truth; it must have a sample at ``t0`` and cover the drive from there.
    model : VehicleModel, optional
        Reuse a model (default :func:`make_model`).

    Returns
    -------
    Step1Stream
    """
    h = float(sample_period)
    if not math.isfinite(h) or h <= 0:
        raise ValueError(f"make_step1_stream: 'sample_period' must be > 0, got {sample_period!r}")
    if reference is not None:
        if not isinstance(reference, Step1Reference):
            raise ValueError(f"make_step1_stream: 'reference' must be a Step1Reference, got "
                             f"{type(reference).__name__}")
        reference = reference.window(float(t0), h)
    m = make_model(cfg, reference) if model is None else model
    x0 = initial_state(cfg, m, wrench0, reference)
    return Step1Stream(m, h, x0, guide=make_guide(cfg, reference), t0=float(t0))


def make_inverter(cfg: TwoStepConfig, wheel: str, sample_period: float) -> Inverter:
    """Step 2 of one wheel as a stream (what each ``inversion_node`` runs): the configured
    surrogate's :meth:`~roadcalc_ros.core.models.surrogates.base.Surrogate.inverter`."""
    if wheel not in WHEELS:
        raise ValueError(f"make_inverter: 'wheel' must be one of {WHEELS}, got {wheel!r}")
    return cfg.surrogate_model.inverter(wheel, sample_period, substeps=cfg.substeps,
                                        stencil=cfg.stencil)


@dataclass
class TwoStepResult:
    """Result of :func:`two_step` (wheel axis first, order fl, fr, rl, rr).

    Attributes
    ----------
    t : (n,) sample times [s]
    pos, vel, acc : (4, n, 6) spindle motion (step 1, or the given states)
    u : (4, n, 6) virtual road profiles [m, rad] (step 2)
    q_b, v_b : (4, n, 6) surrogate body state of the inversion
    residual : (4, n, 6) eq. 47 residual V - v_REF at the samples [N, N m]
    x0 : (n_state,) or None
        System-A state step 1 started from (None when step 1 was skipped).
    target_speed : float or None
        Driver target speed of the step-1 model [m/s].
    step1_skipped : bool
    unmatched : (4, n) bool or None
        Samples whose load the surrogate cannot reproduce by any road (lift-off of the
        nonlinear surrogate; :meth:`Inverter.unmatched`).
    """
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    u: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    residual: np.ndarray
    x0: np.ndarray | None = None
    target_speed: float | None = None
    step1_skipped: bool = False
    unmatched: np.ndarray | None = None


def _check_drive(t, wrench):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"two_step: 't' must have shape (n,) with n >= 2, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"two_step: t[{int(np.argmax(~np.isfinite(t)))}] is not finite")
    h = (t[-1] - t[0]) / (t.size - 1)
    dev = np.abs(np.diff(t) - h)
    if not h > 0 or np.any(dev > 1e-3 * h):
        i = int(np.argmax(dev))
        raise ValueError(f"two_step: 't' must be increasing and uniform (step at index {i + 1})")
    w = np.asarray(wrench, dtype=float)
    if w.shape != (4, t.size, 6):
        raise ValueError(f"two_step: 'wrench' must have shape (4, {t.size}, 6), got {w.shape}")
    if not np.all(np.isfinite(w)):
        j, i, c = np.argwhere(~np.isfinite(w))[0]
        raise ValueError(f"two_step: 'wrench' not finite at wheel {WHEELS[j]}, sample {i}, "
                         f"channel {c}")
    return t, float(h), w


def two_step(cfg: TwoStepConfig, t, wrench, *, states=None,
             reference: Step1Reference | None = None) -> TwoStepResult:
    """Steps 1 and 2 offline (paper §3.1).

    Parameters
    ----------
    cfg : TwoStepConfig
    t : ndarray (n,)
        Uniform sample times [s].
    wrench : ndarray (4, n, 6)
        Measured spindle loads v_REF [N, N m].
    states : tuple (pos, vel, acc) of ndarrays (4, n, 6), optional
        Known spindle motion: step 1 is skipped.
    reference : Step1Reference, optional
        Truth for step 1 (module docstring).

    Returns
    -------
    TwoStepResult
    """
    t, h, w = _check_drive(t, wrench)
    n = t.size
    x0 = speed = None
    if states is not None:
        try:
            pos, vel, acc = (np.asarray(a, dtype=float) for a in states)
        except (TypeError, ValueError):
            raise ValueError("two_step: 'states' must be a tuple (pos, vel, acc)") from None
        for name, a in (("pos", pos), ("vel", vel), ("acc", acc)):
            if a.shape != (4, n, 6):
                raise ValueError(f"two_step: states.{name} must have shape (4, {n}, 6), "
                                 f"got {a.shape}")
            if not np.all(np.isfinite(a)):
                j, i, c = np.argwhere(~np.isfinite(a))[0]
                raise ValueError(f"two_step: states.{name} not finite at wheel {WHEELS[j]}, "
                                 f"sample {i}, channel {c}")
    else:
        if reference is not None:
            if not isinstance(reference, Step1Reference):
                raise ValueError(f"two_step: 'reference' must be a Step1Reference, got "
                                 f"{type(reference).__name__}")
            reference = reference.window(float(t[0]), h, n)
        # step 1 (eq. 36): the same stream the vehicle node runs, fed in one window
        s = make_step1_stream(cfg, float(t[0]), h, w[:, 0], reference)
        x0, speed = s.state, s.model.target_speed
        parts = [s.push(w), s.finish()]
        pos, vel, acc = (np.concatenate([p[i] for p in parts], axis=1) for i in (1, 2, 3))
    # step 2 (eqs. 45-47) per wheel: the inverter each inversion node runs
    u = np.empty((4, n, 6))
    q_b = np.empty((4, n, 6))
    v_b = np.empty((4, n, 6))
    unmatched = np.zeros((4, n), dtype=bool)
    for j, wh in enumerate(WHEELS):
        inv = make_inverter(cfg, wh, h)
        try:
            _, u_head = inv.push(pos[j], vel[j], acc[j], w[j])
            _, u_tail = inv.finish()
        except ValueError as exc:
            raise ValueError(f"two_step: wheel {wh}: {exc}") from None
        u[j] = np.concatenate([u_head, u_tail])
        q_b[j], v_b[j] = inv.state()
        unmatched[j] = inv.unmatched()
    sur = cfg.surrogate_model
    res = np.stack([sur.spindle_load(wh, pos[j], vel[j], acc[j], q_b[j], v_b[j])
                    for j, wh in enumerate(WHEELS)]) - w
    return TwoStepResult(t=t, pos=pos, vel=vel, acc=acc, u=u, q_b=q_b, v_b=v_b, residual=res,
                         x0=x0, target_speed=speed, step1_skipped=states is not None,
                         unmatched=unmatched)
