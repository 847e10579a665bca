"""The invariance study of M. Burger, Multibody Syst. Dyn. 2013, SS 3.2-3.3 (issue 6).

1. Inversion of the reference drive (two-step, paper SS 3.1): step 1 (system A driven by the
   measured loads v_REF, drift guidance towards the recorded chassis pose) gives the spindle
   motion, step 2 the virtual road profiles u_j (eqs. 45-47) -- once per surrogate
   configuration (any model of :mod:`roadcalc_ros.core.models.surrogates`; the CLI runs the
   paper's diagonal one and the nonlinear one: radial lift-off, progressive vertical spring).
   Step 1 does not depend on the surrogate, so all inversions share it.
2. System AB (eq. 38) of every variant (and of the reference, the check of Theorem 2, paper
   Fig. 5) driven by the reference's profiles, with the surrogate that made them:
   :func:`roadcalc_ros.core.method.coupled.simulate_coupled`.
3. Comparison with the variants' virtual measurements
   (:func:`roadcalc_ros.core.metrics.compare_channels`: RMS error relative to the measurement's
   RMS, correlation, rainflow pseudo-damage ratio, Basquin k = 5) and, side by side, the
   baseline a user would otherwise take: the reference vehicle's measured loads reused for the
   variant (paper SS 3.3).

Alignment at equal road position (``align="position"``, default). The profiles are functions of
time along the *reference's* trajectory, so system AB of a variant passes a road point when the
reference passed it. The variant's own virtual measurement, driven by its speed controller,
passes it at another time (var1, +100 kg, lags by ~9 cm = 6 ms at 50 km/h after 2 s: on an
ISO class C road that alone costs most of the correlation of Fz). The variant's measured loads
are therefore resampled, per wheel, at the times its wheel centre was at the reference wheel's
position (cubic interpolation of the loads over time, the time found by linear interpolation of
the monotone wheel x(t)); the samples the variant has not reached are dropped at the end.
``align="time"`` compares sample by sample.

The metrics exclude the first ``skip`` seconds (default 0.5 s) for both methods alike: the
variant's AB run starts in a static equilibrium that is not the one of the moving car
(:func:`roadcalc_ros.core.method.coupled.variant_initial_state`), a start transient.

Core: numpy/scipy only, no files are read; :mod:`roadcalc_ros.cli.study` reads the bags and
writes ``report.md``, ``metrics.json`` and the figures (:mod:`roadcalc_ros.core.study.figures`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from roadcalc_ros.core.method import coupled as _cp
from roadcalc_ros.core.method.twostep import Step1Reference, TwoStepConfig, two_step
from roadcalc_ros.core.metrics import compare_channels
from roadcalc_ros.core.models.surrogates import WHEELS, Surrogate, from_config
from roadcalc_ros.core.models.vehicle import VehicleModel

__all__ = ["StudyDrive", "StudyResult", "run_study", "vehicle_metrics", "align_to_reference",
           "ordering_check",
           "report_markdown", "metrics_json", "six_channels", "six_channels_markdown",
           "damage_resolution",
           "CHANNELS", "METHODS"]

CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
#: the two predictions compared per variant
METHODS = ("virtual_road", "baseline")
_REPORTED = ("rms_error", "correlation", "damage_ratio")


@dataclass
class StudyDrive:
    """One virtual measurement (arrays; wheel axis first, order fl, fr, rl, rr).

    Attributes
    ----------
    name : str
        Vehicle name (``ref``, ``var1`` ...).
    t : (n,) uniform sample times [s]
    wrench : (4, n, 6) measured spindle loads [N, N m]
    chassis_pose, chassis_velocity : (n, 6) truth of the CG (step-1 guidance and start)
    spindle_pos, spindle_vel : (4, n, 6) true spindle motion (step-1 start, spin guidance)
    drive_torque : (n,) total drive torque [N m] or None
    road_height : (4, n) raw road height under the wheel centres [m] or None (figures)
    target_speed : float or None, driver target speed [m/s]
    """

    name: str
    t: np.ndarray
    wrench: np.ndarray
    chassis_pose: np.ndarray
    chassis_velocity: np.ndarray
    spindle_pos: np.ndarray | None = None
    spindle_vel: np.ndarray | None = None
    drive_torque: np.ndarray | None = None
    road_height: np.ndarray | None = None
    target_speed: float | None = None

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        n = self.t.size
        if self.t.ndim != 1 or n < 16:
            raise ValueError(f"StudyDrive {self.name!r}: 't' must have shape (n,), n >= 16, "
                             f"got {self.t.shape}")
        for key, shape in (("wrench", (4, n, 6)), ("chassis_pose", (n, 6)),
                           ("chassis_velocity", (n, 6)), ("spindle_pos", (4, n, 6)),
                           ("spindle_vel", (4, n, 6)), ("drive_torque", (n,)),
                           ("road_height", (4, n))):
            a = getattr(self, key)
            if a is None:
                if key in ("wrench", "chassis_pose", "chassis_velocity"):
                    raise ValueError(f"StudyDrive {self.name!r}: '{key}' is required")
                continue
            a = np.asarray(a, dtype=float)
            if a.shape != shape:
                raise ValueError(f"StudyDrive {self.name!r}: '{key}' must have shape {shape}, "
                                 f"got {a.shape}")
            if not np.all(np.isfinite(a)):
                idx = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
                raise ValueError(f"StudyDrive {self.name!r}: '{key}' not finite at index {idx}")
            setattr(self, key, a)

    @property
    def sample_period(self) -> float:
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @classmethod
    def from_measurement(cls, name, result) -> "StudyDrive":
        """From :class:`roadcalc_ros.core.virtual.measure.MeasurementResult`."""
        speed = result.info.get("speed_kmh") if isinstance(result.info, dict) else None
        return cls(name=name, t=result.t, wrench=result.wrench, chassis_pose=result.chassis_pose,
                   chassis_velocity=result.chassis_velocity, spindle_pos=result.spindle_pos,
                   spindle_vel=result.spindle_vel, drive_torque=result.drive_torque,
                   road_height=result.road_height,
                   target_speed=None if speed is None else float(speed) / 3.6)

    def reference(self) -> Step1Reference:
        """The step-1 reference (chassis pose, spindles, drive torque, target speed)."""
        return Step1Reference(t=self.t, chassis_pose=self.chassis_pose,
                              chassis_velocity=self.chassis_velocity, spindle_pos=self.spindle_pos,
                              spindle_vel=self.spindle_vel, drive_torque=self.drive_torque,
                              target_speed=self.target_speed)


# --------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------
@dataclass
class StudyResult:
    """Everything the report and the figures need.

    Attributes
    ----------
    t : (n,) sample times of the reference [s]
    skip : float, seconds excluded from the metrics
    surrogates : tuple of labels (``linear``, ``nonlinear``)
    profiles : {label: (4, n, 6)} virtual road profiles of the reference drive
    lift_off : {label: (4, n) bool} samples the surrogate cannot reproduce (lift-off of the
        nonlinear one; :meth:`Inverter.unmatched`, all False for a linear surrogate)
    road_height : (4, n) or None, true road under the reference's wheel centres
    measured : {vehicle: (4, n, 6)} virtual measurements (``ref`` and the variants)
    simulated : {label: {vehicle: (4, n, 6)}} system AB loads (``ref``: Theorem 2 check)
    metrics : {label: {vehicle: {method: compare_channels result}}}; method ``virtual_road``
        (AB vs measurement) or ``baseline`` (reference loads vs measurement; the same for both
        labels); vehicle ``ref`` has only ``virtual_road``
    timings : {stage: seconds}
    info : dict (settings)
    """

    t: np.ndarray
    skip: float
    surrogates: tuple
    profiles: dict
    lift_off: dict
    road_height: np.ndarray | None
    measured: dict
    simulated: dict
    metrics: dict
    timings: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    #: {label: {vehicle: (pos, vel)}} spindle motion (4, n, 6) of the system AB runs
    motion: dict = field(default_factory=dict)
    #: (pos, vel) (4, n, 6) step 1's spindle motion of the reference (what the method knows of
    #: the reference's motion; core.study.sweep's rig estimate starts from it)
    step1_motion: tuple | None = None

    @property
    def variants(self) -> list:
        return [v for v in self.measured if v != "ref"]


def align_to_reference(t, x_ref, x_var, wrench_var):
    """Variant loads at the reference's wheel positions (module docstring).

    Parameters
    ----------
    t : (n,) sample times [s]
    x_ref, x_var : (4, n) wheel-centre x of the reference and the variant [m], increasing
    wrench_var : (4, n, 6) the variant's measured loads

    Returns
    -------
    aligned : (4, n, 6) ; n_valid : int, number of leading samples where every wheel of the
        variant reached the reference's position (the rest is clamped)
    """
    from scipy.interpolate import CubicSpline

    out = np.empty_like(wrench_var)
    n_valid = t.size
    for j in range(4):
        xv = np.maximum.accumulate(x_var[j])  # monotone for the interpolation
        t_at = np.interp(x_ref[j], xv, t)  # time the variant's wheel is at x_ref(t)
        bad = np.flatnonzero(x_ref[j] > xv[-1])
        if bad.size:
            n_valid = min(n_valid, int(bad[0]))
        out[j] = CubicSpline(t, wrench_var[j], axis=0)(np.clip(t_at, t[0], t[-1]))
    return out, n_valid


def _as_dict(per_wheel):
    return {w: per_wheel[j] for j, w in enumerate(WHEELS)}


def vehicle_metrics(name, measured, simulated, labels, sl, h, k):
    """``{label: {"virtual_road": ..., "baseline": ...}}`` of one drive (``ref``: no baseline),
    :func:`run_study`'s metrics: ``measured`` and ``simulated[label]`` hold the loads (4, n, 6)
    of ``name`` (the variant's aligned) and ``measured["ref"]``; ``sl`` the samples compared.
    The baseline (the reference's measured loads vs the variant's) does not depend on the
    surrogate: computed once, a copy per label (issue 12)."""
    meas = _as_dict(measured[name][:, sl])
    base = None if name == "ref" else compare_channels(meas, _as_dict(measured["ref"][:, sl]),
                                                       h, k=k)
    out = {}
    for s in labels:
        m = {"virtual_road": compare_channels(meas, _as_dict(simulated[s][name][:, sl]), h, k=k)}
        if base is not None:
            m["baseline"] = {w: {ch: dict(v) for ch, v in chans.items()}
                             for w, chans in base.items()}
        out[s] = m
    return out


def run_study(drives: Mapping, vehicles: Mapping, surrogates: Mapping, *, skip: float = 0.5,
              k: float = 5.0, guide: Mapping | None = None, coupled_substeps: int = 4,
              align: str = "position", progress: Callable[[str], None] | None = None,
              step1: Mapping | None = None,
              stages: Callable[[str, StudyResult], None] | None = None,
              elsewhere: tuple | None = None) -> StudyResult:
    """Run the study (module docstring).

    Parameters
    ----------
    drives : mapping name -> StudyDrive
        ``ref`` (the reference drive) and the variants' virtual measurements, on the same
        sample times.
    vehicles : mapping name -> dict
        Merged vehicle parameters of every drive's vehicle (``io.config.load_vehicle``).
    surrogates : mapping label -> dict or Surrogate
        Surrogate configurations (the YAML content: the model by its ``model:`` key or block,
        :func:`roadcalc_ros.core.models.surrogates.from_config`) or Surrogate objects. Step 1
        runs inside the two-step inversion with the first one.
    skip : float
        Seconds at the start excluded from the metrics (>= 0).
    k : float
        Basquin exponent of the pseudo-damage.
    guide : mapping, optional
        Step-1 guidance gains (:class:`roadcalc_ros.core.method.step1.Guide` keywords).
    coupled_substeps : int
        RK4 steps per sample of system AB.
    align : {"position", "time"}
        Compare the variants at equal road position (needs ``spindle_pos``) or sample by
        sample (module docstring).
    progress : callable, optional
        ``progress(line)`` with one line of text per stage.
    step1 : mapping, optional
        Step 1 of the reference done elsewhere (guided by the drive's recorded sensors instead
        of its truth): ``pos``, ``vel``, ``acc`` (4, n, 6), ``x0`` (system-A start state) and
        ``target_speed`` [m/s]; the truth then only aligns and scores.
    stages : callable, optional
        ``stages(stage, partial)`` when a stage is done, ``partial`` the StudyResult so far
        (no metrics yet): ``"inverted"`` (``profiles``, ``lift_off``; ``measured`` the drives'
        loads, ``simulated`` empty), ``"vehicle"`` once per drive when its system AB runs with
        every surrogate are done (``info["vehicle"]`` its name; ``measured`` aligned as the
        metrics compare them) and ``"simulated"`` (``simulated``, ``motion``, ``measured``
        aligned). roadcalc study draws the figures from them in a second process while this one
        runs system AB and computes the metrics.
    elsewhere : (names, get), optional
        The metrics of the drives ``names`` are computed elsewhere (:func:`vehicle_metrics` of
        stage "vehicle"'s loads; roadcalc study's second process): ``get()``, called after
        this process computed the others', returns ``{name: vehicle_metrics(...)}`` (those
        missing, or all for None, are computed here).

    Returns
    -------
    StudyResult
    """
    say = progress or (lambda s: None)
    if not isinstance(drives, Mapping) or "ref" not in drives:
        raise ValueError("drives: expected a mapping with the reference drive under 'ref'")
    for name, d in drives.items():
        if not isinstance(d, StudyDrive):
            raise ValueError(f"drives[{name!r}]: expected a StudyDrive, got {type(d).__name__}")
        if name not in vehicles:
            raise ValueError(f"vehicles: no parameters for drive {name!r}")
    ref = drives["ref"]
    t = ref.t
    n = t.size
    h = ref.sample_period
    for name, d in drives.items():
        if d.t.shape != t.shape or np.abs(d.t - t).max() > 1e-6 * h:
            raise ValueError(f"drives[{name!r}]: sample times differ from the reference's")
    skip = float(skip)
    if not math.isfinite(skip) or skip < 0 or skip >= t[-1] - t[0]:
        raise ValueError(f"skip: must be >= 0 and shorter than the drive, got {skip}")
    if not surrogates:
        raise ValueError("surrogates: at least one configuration")
    if align not in ("position", "time"):
        raise ValueError(f"align: expected 'position' or 'time', got {align!r}")
    i0 = int(round(skip / h))
    timings = {}

    # 1. two-step inversion of the reference drive (step 1 with the first surrogate)
    labels = tuple(surrogates)
    models, configs = {}, {}
    for s in labels:
        c = surrogates[s]
        try:
            models[s] = c if isinstance(c, Surrogate) else from_config(c)
        except ValueError as exc:
            raise ValueError(f"surrogates[{s!r}]: {exc}") from None
        configs[s] = c.to_config() if isinstance(c, Surrogate) else dict(c)
    cfg = TwoStepConfig(vehicle=dict(vehicles["ref"]), surrogate=configs[labels[0]],
                        guide=dict(guide or {}), vehicle_name="ref")
    cfg.surrogate_model = models[labels[0]]
    say(f"step 1 + 2: inverting the reference drive ({n} samples, {t[-1] - t[0]:.1f} s) ...")
    t_wall = time.perf_counter()
    if step1 is None:
        ts = two_step(cfg, t, ref.wrench, reference=ref.reference())
    else:
        ts = two_step(cfg, t, ref.wrench, states=(step1["pos"], step1["vel"], step1["acc"]))
        ts.x0 = np.asarray(step1["x0"], dtype=float)
        ts.target_speed = float(step1["target_speed"])
    timings["two_step"] = time.perf_counter() - t_wall
    say(f"  step 1 + step 2 ({labels[0]}): {timings['two_step']:.1f} s")
    profiles, lift, starts = {}, {}, {}
    for s in labels:
        if s == labels[0]:
            inv = ts
        else:
            t_wall = time.perf_counter()
            inv = models[s].invert(t, ts.pos, ts.vel, ts.acc, ref.wrench, substeps=cfg.substeps,
                                   stencil=cfg.stencil)
            timings[f"invert_{s}"] = time.perf_counter() - t_wall
            say(f"  step 2 ({s}): {timings[f'invert_{s}']:.1f} s")
        profiles[s] = inv.u
        lift[s] = inv.unmatched
        starts[s] = (inv.q_b[:, 0], inv.v_b[:, 0])
        if lift[s].any():
            say(f"  {s}: samples the surrogate cannot reproduce (lift-off): "
                f"{int(lift[s].sum())}")

    # 2. system AB: reference (Theorem 2 check) and variants
    measured = {name: d.wrench for name, d in drives.items()}
    simulated = {s: {} for s in labels}
    motion = {}
    speed = ts.target_speed

    def partial(**info):
        return StudyResult(t=t, skip=skip, surrogates=labels, profiles=profiles, lift_off=lift,
                           road_height=ref.road_height, measured=dict(measured),
                           simulated=simulated, metrics={}, timings=timings, motion=motion,
                           step1_motion=(ts.pos, ts.vel), info=info)
    if stages is not None:
        stages("inverted", partial())
    # the variants at the reference's road positions (for the metrics below; before system AB
    # so that each vehicle's loads are complete, stage "vehicle", as soon as it has run)
    n_end = n
    if align == "position":
        for name, d in drives.items():
            if name == "ref":
                continue
            if d.spindle_pos is None or ref.spindle_pos is None:
                raise ValueError(f"drives[{name!r}]: align='position' needs spindle_pos")
            measured[name], nv = align_to_reference(t, ref.spindle_pos[:, :, 0],
                                                    d.spindle_pos[:, :, 0], d.wrench)
            n_end = min(n_end, nv)
        say(f"  variants aligned to the reference's wheel positions; metrics over samples "
            f"{i0}..{n_end - 1}")
    torque0 = 0.0 if ref.drive_torque is None else float(ref.drive_torque[0])
    # vehicle by vehicle, each with every surrogate (each run independent of the others)
    for name in drives:
        for s in labels:
            model = VehicleModel(vehicles[name], target_speed=speed)
            sur, (qb0, vb0) = models[s], starts[s]
            u = profiles[s]
            if name == "ref":
                x0, q0, v0 = ts.x0[:model.n_state], qb0, vb0
            else:
                x0 = _cp.variant_initial_state(model, sur, ts.pos[:, 0], ts.vel[:, 0], u[:, 0],
                                               torque0)
                q0, v0 = sur.rest_state(*_cp._spindle_pos_vel(x0), np.zeros((4, 6)), u[:, 0])
            t_wall = time.perf_counter()
            sim = _cp.simulate_coupled(model, sur, t, u, x0, q0, v0, substeps=coupled_substeps)
            simulated[s][name] = sim.wrench
            motion.setdefault(s, {})[name] = (sim.pos, sim.vel)
            timings[f"ab_{s}_{name}"] = time.perf_counter() - t_wall
            say(f"  system AB ({s} surrogate) with {name}: {timings[f'ab_{s}_{name}']:.1f} s")
        if stages is not None:
            stages("vehicle", partial(vehicle=name, metric_samples=(i0, n_end),
                                      sample_period=h, k=k))

    # 3. metrics (after the start transient)
    if stages is not None:
        stages("simulated", partial())
    sl = slice(i0, n_end)
    # per vehicle; those of `elsewhere` (computed meanwhile by roadcalc study's second process)
    # after this process's own, or here when it has none
    done = {}
    away = set(elsewhere[0]) if elsewhere is not None else set()
    for name in drives:
        if name not in away:
            done[name] = vehicle_metrics(name, measured, simulated, labels, sl, h, k)
    if away:
        got = elsewhere[1]() or {}
        for name in drives:
            if name in away:
                done[name] = got[name] if name in got else vehicle_metrics(
                    name, measured, simulated, labels, sl, h, k)
    metrics = {s: {name: done[name][s] for name in drives} for s in labels}
    info = {"skip": skip, "k": k, "align": align, "metric_samples": [i0, int(n_end)], "sample_period": h, "n_samples": int(n),
            "target_speed": speed, "coupled_substeps": int(coupled_substeps),
            "surrogates": configs}
    return StudyResult(t=t, skip=skip, surrogates=labels, profiles=profiles, lift_off=lift,
                       road_height=ref.road_height, measured=measured, simulated=simulated,
                       metrics=metrics, timings=timings, info=info, motion=motion,
                       step1_motion=(ts.pos, ts.vel))


def ordering_check(result: StudyResult, channel: str = "Fz") -> dict:
    """The paper's claim per surrogate, variant and wheel: the virtual-road method has a lower
    RMS error and a damage ratio closer to 1 (``|log D|`` smaller) than the baseline.

    Returns ``{label: {variant: {wheel: {"rms": bool, "damage": bool}}}}``.
    """
    out = {}
    for s in result.surrogates:
        out[s] = {}
        for v in result.variants:
            m = result.metrics[s][v]
            out[s][v] = {}
            for w in WHEELS:
                a, b = m["virtual_road"][w][channel], m["baseline"][w][channel]
                out[s][v][w] = {
                    "rms": bool(a["rms_error"] < b["rms_error"]),
                    "damage": bool(abs(math.log(a["damage_ratio"]))
                                   < abs(math.log(b["damage_ratio"]))),
                }
    return out


#: sampling phases (fractions of a sample) of :func:`damage_resolution`
RESOLUTION_PHASES = (0.25, 0.5)


def damage_resolution(result: StudyResult, k: float | None = None) -> dict:
    """``{channel: u}``: how finely the study resolves a damage ratio, ``|log D|``.

    The variants' measured loads are compared at the reference's road positions, i.e.
    resampled (cubic, :func:`align_to_reference`) between their 1 kHz samples; the same load
    sampled at another phase has another rainflow damage (the peaks of the few largest cycles,
    which carry most of it at k = 5, fall between samples). ``u`` is the largest
    ``|log D(x(t + tau h)) / D(x(t))|`` over the reference's own measured load (every wheel,
    ``tau`` in :data:`RESOLUTION_PHASES`, the metric window): two damage ratios whose ``|log D|``
    differ by less than ``u`` cannot be told apart by this comparison (a tie). Measured on the
    3 s study drives: Fz 0.009 (median 0.003)."""
    from scipy.interpolate import CubicSpline

    from roadcalc_ros.core.metrics import damage_ratio

    k = float(result.info.get("k", 5.0) if k is None else k)
    i0, i1 = result.info["metric_samples"]
    t = result.t
    h = float(result.info["sample_period"])
    ref = result.measured["ref"]
    out = {}
    for c, ch in enumerate(CHANNELS):
        u = 0.0
        for j in range(ref.shape[0]):
            x = ref[j, :, c]
            if np.ptp(x[i0:i1]) == 0.0:
                continue
            sp = CubicSpline(t, x)
            for tau in RESOLUTION_PHASES:
                y = sp(np.minimum(t + tau * h, t[-1]))
                d = damage_ratio(x[i0:i1], y[i0:i1], k=k)
                if d > 0:
                    u = max(u, abs(math.log(d)))
        out[ch] = float(u)
    return out


def six_channels(result: StudyResult) -> dict:
    """Per surrogate and channel: wheel-variant pairs where the virtual road beats the baseline
    by RMS error and by damage ratio (``|log D|``), mean RMS errors, damage-ratio ranges.

    ``damage_ties``: the pairs not won by damage where the two ``|log D|`` differ by no more
    than the comparison resolves (``damage_resolution``, :func:`damage_resolution`): neither
    method is measurably closer to the variant's damage there.

    Returns ``{label: {channel: {"pairs", "rms_wins", "damage_wins", "damage_ties",
    "damage_resolution", "rms_vr", "rms_bl", "damage_vr": [min, max], "damage_bl": [min,
    max]}}}``.
    """
    res_u = damage_resolution(result)
    out = {}
    for s in result.surrogates:
        out[s] = {}
        for ch in CHANNELS:
            a = [result.metrics[s][v]["virtual_road"][w][ch] for v in result.variants
                 for w in WHEELS]
            b = [result.metrics[s][v]["baseline"][w][ch] for v in result.variants for w in WHEELS]
            la = [abs(math.log(x["damage_ratio"])) if x["damage_ratio"] > 0 else math.inf
                  for x in a]
            lb = [abs(math.log(x["damage_ratio"])) if x["damage_ratio"] > 0 else math.inf
                  for x in b]
            out[s][ch] = {
                "pairs": len(a),
                "rms_wins": int(sum(x["rms_error"] < y["rms_error"] for x, y in zip(a, b))),
                "damage_wins": int(sum(x < y for x, y in zip(la, lb))),
                "damage_ties": int(sum(x >= y and x - y <= res_u[ch] for x, y in zip(la, lb))),
                "damage_resolution": res_u[ch],
                "rms_vr": float(np.mean([x["rms_error"] for x in a])),
                "rms_bl": float(np.mean([x["rms_error"] for x in b])),
                "damage_vr": [float(min(x["damage_ratio"] for x in a)),
                              float(max(x["damage_ratio"] for x in a))],
                "damage_bl": [float(min(x["damage_ratio"] for x in b)),
                              float(max(x["damage_ratio"] for x in b))],
            }
    return out


def six_channels_markdown(result: StudyResult) -> list:
    """Markdown lines of :func:`six_channels` (one row per channel, one column per surrogate)."""
    tab = six_channels(result)
    labels = result.surrogates
    lines = ["## Six channels: wheel-variant pairs where the virtual road beats the baseline", "",
             "Pairs won by RMS error / by damage ratio (|log D| smaller; + ties: |log D| "
             "within the comparison's resolution u of the baseline's, u per channel from the "
             "reference's load sampled a quarter and half a sample later); mean RMS error of "
             "the virtual road per surrogate and of the baseline; damage-ratio range.", "",
             "| channel | " + " | ".join(f"{s} won" for s in labels) + " | mean rms "
             + " / ".join(labels) + " / baseline | D " + " / ".join(labels) + " / baseline |",
             "|---|" + "---|" * len(labels) + "---|---|"]
    for ch in CHANNELS:
        won = [f"{tab[s][ch]['rms_wins']}/{tab[s][ch]['damage_wins']}"
               + (f" (+{tab[s][ch]['damage_ties']} tied)" if tab[s][ch]["damage_ties"] else "")
               + f" of {tab[s][ch]['pairs']} (u {tab[s][ch]['damage_resolution']:.3f})"
               for s in labels]
        rms = " / ".join(f"{tab[s][ch]['rms_vr']:.3f}" for s in labels) \
            + f" / {tab[labels[0]][ch]['rms_bl']:.3f}"
        dmg = " / ".join("{:.2f}-{:.2f}".format(*tab[s][ch]["damage_vr"]) for s in labels) \
            + " / {:.2f}-{:.2f}".format(*tab[labels[0]][ch]["damage_bl"])
        lines.append(f"| {ch} | " + " | ".join(won) + f" | {rms} | {dmg} |")
    lines.append("")
    return lines


def _f(x, spec=".3f"):
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


def report_markdown(result: StudyResult, figures=()) -> str:
    """The study's ``report.md`` text: tables and a short reading of the numbers."""
    lines = ["# Invariance study (Burger 2013, SS 3.2-3.3)", ""]
    lines += [f"Reference drive {result.t[-1] - result.t[0]:.2f} s at "
              f"{1.0 / result.info['sample_period']:.0f} Hz; variants: "
              f"{', '.join(result.variants)}. Metrics from t = {result.skip:.2f} s on "
              f"(start transient of system AB excluded), Basquin k = {result.info['k']:g}.", ""]
    lines += ["*virtual road*: system AB (variant + surrogate) driven by the reference's "
              "profiles; *baseline*: the reference vehicle's measured loads reused for the "
              "variant. Each compared with the variant's virtual measurement. rms = RMS error / "
              "RMS of the measurement, r = correlation, D = pseudo-damage ratio (sim / meas).",
              ""]
    order = ordering_check(result)
    lines += six_channels_markdown(result)
    lines += ["## Theorem 2 check (reference vehicle in system AB)", "",
              "| surrogate | wheel | Fz rms | Fz r | Fz D |", "|---|---|---|---|---|"]
    for s in result.surrogates:
        for w in WHEELS:
            m = result.metrics[s]["ref"]["virtual_road"][w]["Fz"]
            lines.append(f"| {s} | {w} | {_f(m['rms_error'])} | {_f(m['correlation'])} | "
                         f"{_f(m['damage_ratio'])} |")
    lines.append("")
    lines += ["## Vertical force Fz: the paper's claim", "",
              "| surrogate | variant | wheel | rms virtual road | rms baseline | D virtual road | "
              "D baseline | better (rms, D) |", "|---|---|---|---|---|---|---|---|"]
    for s in result.surrogates:
        for v in result.variants:
            for w in WHEELS:
                a = result.metrics[s][v]["virtual_road"][w]["Fz"]
                b = result.metrics[s][v]["baseline"][w]["Fz"]
                o = order[s][v][w]
                lines.append(f"| {s} | {v} | {w} | {_f(a['rms_error'])} | {_f(b['rms_error'])} | "
                             f"{_f(a['damage_ratio'])} | {_f(b['damage_ratio'])} | "
                             f"{'yes' if o['rms'] else 'NO'}, {'yes' if o['damage'] else 'NO'} |")
    lines.append("")
    lines += ["## All channels", "",
              "| surrogate | variant | wheel | channel | rms VR | r VR | D VR | rms BL | r BL | "
              "D BL |", "|---|---|---|---|---|---|---|---|---|---|"]
    for s in result.surrogates:
        for v in result.variants:
            for w in WHEELS:
                for ch in CHANNELS:
                    a = result.metrics[s][v]["virtual_road"][w][ch]
                    b = result.metrics[s][v]["baseline"][w][ch]
                    lines.append(f"| {s} | {v} | {w} | {ch} | {_f(a['rms_error'])} | "
                                 f"{_f(a['correlation'])} | {_f(a['damage_ratio'])} | "
                                 f"{_f(b['rms_error'])} | {_f(b['correlation'])} | "
                                 f"{_f(b['damage_ratio'])} |")
    lines.append("")
    lines += ["## Mean over wheels, per channel (RMS error: virtual road / baseline)", "",
              "| surrogate | variant | " + " | ".join(CHANNELS) + " |",
              "|---|---|" + "---|" * len(CHANNELS)]
    for s in result.surrogates:
        for v in result.variants:
            cells = []
            for ch in CHANNELS:
                a = np.mean([result.metrics[s][v]["virtual_road"][w][ch]["rms_error"] for w in WHEELS])
                b = np.mean([result.metrics[s][v]["baseline"][w][ch]["rms_error"] for w in WHEELS])
                cells.append(f"{_f(a)} / {_f(b)}")
            lines.append(f"| {s} | {v} | " + " | ".join(cells) + " |")
    lines.append("")
    lines += ["## What the numbers show", ""]
    if result.info.get("align") == "position":
        lines.append("- The variants' measurements are compared at the reference's wheel "
                     "positions (their speed controllers do not follow the reference's speed "
                     "history exactly; var1 lags ~9 cm): see the module docstring of "
                     "roadcalc_ros.core.study.invariance.")
    fz_ref = result.measured["ref"][0, :, 2]
    spec = np.abs(np.fft.rfft(fz_ref - fz_ref.mean())) ** 2
    freq = np.fft.rfftfreq(fz_ref.size, result.info["sample_period"])
    hf = float(np.sqrt(spec[freq > 150.0].sum() / spec.sum()))
    for s in result.surrogates:
        d = [result.metrics[s]["ref"]["virtual_road"][w]["Fz"]["damage_ratio"] for w in WHEELS]
        err = max(result.metrics[s]["ref"]["virtual_road"][w]["Fz"]["rms_error"] for w in WHEELS)
        lines.append(f"- Theorem 2 ({s}): system AB of the reference reproduces Fz to "
                     f"{err:.4f} relative RMS, damage ratio {min(d):.3f}-{max(d):.3f}; "
                     f"{100 * hf:.1f} % of the front-left Fz RMS lies above 150 Hz."
                     + (" The profile is known at the samples only: forward(inverse) of the "
                        "surrogate with the 8-point Lagrange interpolation has the gain 0.9994 / "
                        "0.982 / 0.82 at 100 / 200 / 300 Hz (1 kHz sampling), so load content "
                        "above ~150 Hz (a measurement without anti-alias filter) is not "
                        "reproduced." if hf > 0.02 else ""))
    for s in result.surrogates:
        n_ok = sum(o["rms"] and o["damage"] for v in order[s].values() for o in v.values())
        n_all = sum(len(v) for v in order[s].values())
        bad = [f"{v} {w} ({'rms' if not o['rms'] else 'D'})" for v in order[s]
               for w, o in order[s][v].items() if not (o["rms"] and o["damage"])]
        lines.append(f"- {s} surrogate: the virtual-road method predicts Fz better than the "
                     f"baseline (both lower RMS error and damage ratio closer to 1) on "
                     f"{n_ok} of {n_all} variant-wheel pairs"
                     + (f"; not on: {', '.join(bad)}." if bad else "."))
        for v in result.variants:
            ea = np.mean([result.metrics[s][v]["virtual_road"][w]["Fz"]["rms_error"] for w in WHEELS])
            eb = np.mean([result.metrics[s][v]["baseline"][w]["Fz"]["rms_error"] for w in WHEELS])
            lines.append(f"  - {v}: mean Fz RMS error {ea:.3f} (virtual road) vs {eb:.3f} "
                         f"(baseline).")
    if len(result.surrogates) > 1:
        for v in result.variants:
            parts = []
            for s in result.surrogates:
                parts.append(f"{s} {np.mean([result.metrics[s][v]['virtual_road'][w]['Fz']['rms_error'] for w in WHEELS]):.3f}")
            lines.append(f"- invariance {v}: mean Fz RMS error of the virtual-road method, "
                         + ", ".join(parts) + ".")
    for s in result.surrogates:
        nl = int(np.asarray(result.lift_off[s]).sum())
        if nl:
            lines.append(f"- {s}: {nl} wheel-samples of the reference inversion in lift-off "
                         "(u_z held at the contact boundary).")
    lines += ["", "## Causes found on the shipped drives (analysis behind config/surrogate_nl.yaml)",
              "",
              "- Fz damage of var1 (+100 kg): the linear surrogate has no load-dependent "
              "stiffness; the detailed tire stiffens with load (cz2). The progressive spring "
              "of the nonlinear surrogate, fitted to it, removes most of the deficit.",
              "- Fz damage of var2/var3 (springs +50 %/-30 %): with M = M~ the belt inertia "
              "acts like a negative mass on the spindle (+0.75 M w^2), 8 kg make the "
              "surrogate 17-27 % stiffer than the massless tire at wheel hop; the nonlinear "
              "configuration uses 1 kg and D_B fitted to the tire's radial damping.",
              "- Fx, Fy, Mz: the rolling tire is a transient-slip Maxwell element (damper "
              "C/V in series with C/sigma), the shipped surrogate a pure spring (2-8 times "
              "stiffer at 0.5-2 Hz): system AB of a variant oscillates on the horizontal "
              "springs at ~3.4 Hz almost undamped. The nonlinear configuration models x, y "
              "as that Maxwell element.",
              "- Fx, My, Mx remain worse than the baseline: a diagonal surrogate has no "
              "coupling of Fx to the wheel spin (slip) nor of Mx, My to Fy, Fx times the "
              "loaded radius."]
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    lines.append("")
    return "\n".join(lines)


def metrics_json(result: StudyResult) -> dict:
    """JSON-serialisable metrics (NaN as None) with the ordering check and the timings."""
    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, (float, np.floating)):
            return float(o) if math.isfinite(o) else None
        if isinstance(o, (np.integer,)):
            return int(o)
        if isinstance(o, np.ndarray):
            return clean(o.tolist())
        return o
    return clean({"info": result.info, "metrics": result.metrics,
                  "ordering_Fz": ordering_check(result), "six_channels": six_channels(result),
                  "timings": result.timings,
                  "lift_off_samples": {s: int(np.asarray(v).sum())
                                       for s, v in result.lift_off.items()}})
