"""The streamed ``roadcalc invert``: a long drive window by window, in bounded memory.

Reads the drive with :class:`roadcalc_ros.io.drive_stream.DriveStream`, runs steps 1 and 2 with
:class:`roadcalc_ros.core.method.streaming.TwoStepStream` (the same step-1 stream, guidance and
per-wheel inverters as the whole-array path) and appends each window's wrenches, states and
profiles to the output bag as they come; the ``/truth/...`` topics are copied message by message
and ``/roadcalc/invert`` is written at the end. The bag is written into a hidden temporary
directory next to ``-o`` and moved there only when complete (bad input mid-stream, e.g. a NaN,
leaves nothing at ``-o``).

A drive guided by its recorded sensors (``--guide auto|ins|imu|wheels``) takes two passes over
the wrench windows (:func:`_invert_sensors`): the estimator and the guidance record first, with
the figures that need the whole drive (clock check, fitted target speed), then steps 1 and 2.

Memory: a window of raw messages and arrays, plus 8 bytes per sample (the wrench stamps, for
the whole-drive uniformity check and sample period); sensor-guided, the sensor records and 32
bytes per sample more during pass 1. The output equals the whole-array path's (``roadcalc invert
--no-stream``): every message bit for bit but the profiles, which agree to rounding (~1e-15
relative); ``test/test_invert_stream.py``.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from roadcalc_ros import WHEELS
from roadcalc_ros.io.errors import UsageError
from roadcalc_ros.io.meta import write_meta

__all__ = ["invert_bag_stream", "STREAM_ABOVE", "DEFAULT_WINDOW", "wants_stream"]

#: ``roadcalc invert`` streams by default above this many samples per wheel
STREAM_ABOVE = 100_000
#: default window [samples]
DEFAULT_WINDOW = 20_000


def wants_stream(bag, stream: bool | None) -> bool:
    """The CLI's choice: ``stream`` if given, else more than :data:`STREAM_ABOVE` samples per
    wheel (metadata.yaml) and no spindle states in the input (step 1 not to be skipped)."""
    if stream is not None:
        return bool(stream)
    from roadcalc_ros.io.bags import _open_reader, state_topic, wrench_topic
    try:
        r = _open_reader(Path(bag))          # (shared inside bags.shared_readers)
        try:
            counts = {c.topic: c.msgcount for c in r.connections}
        finally:
            r.close()
    except Exception:
        return False                 # the whole-array reader reports what is wrong
    return counts.get(wrench_topic("fl"), 0) > STREAM_ABOVE and state_topic("fl") not in counts


def invert_bag_stream(bag, output, *, vehicle="ref", surrogate=None, speed_kmh=None,
                      overwrite=False, window=None, setup="truth", limits=None) -> dict:
    """``roadcalc invert --stream``; the same summary dict as ``cli.invert.invert_bag``.

    ``setup``: step 1's guidance as ``io.guidance.choose_setup`` resolved it (``truth`` or
    ``none``: the /truth reference or unguided; ``ins``, ``imu``, ``wheels``: the recorded
    sensors, :func:`_invert_sensors`); ``limits``: the sensor checks' ``SensorLimits``."""
    from roadcalc_ros.io.guidance import SETUP_TOPICS
    from roadcalc_ros.core.method.streaming import TwoStepStream
    from roadcalc_ros.core.method.twostep import Step1Reference
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.drive_stream import DriveStream
    from roadcalc_ros.io.inputs import load_two_step_config
    from roadcalc_ros.io.offline import move_into_place, tmp_dir
    from roadcalc_ros.io.truth import CHASSIS_TOPIC, INFO_TOPIC, read_truth_info

    out = Path(output)
    if out.exists() and not overwrite:
        raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
    if speed_kmh is not None and not (np.isfinite(speed_kmh) and speed_kmh >= 0):
        raise UsageError(f"--speed must be a finite number >= 0 [km/h], got {speed_kmh}")
    window = DEFAULT_WINDOW if window is None else int(window)
    if window < 8:
        raise UsageError(f"--window must be >= 8 samples, got {window}")
    wall0 = time.perf_counter()
    sensors = setup in SETUP_TOPICS
    ds = DriveStream(bag, use_reference=not sensors)
    if ds.has_states:
        raise UsageError(f"{bag}: holds /spindle/<w>/state (step 1 done): invert it with "
                         f"--no-stream")
    if ds.n < 8:
        raise UsageError(f"{bag}: {ds.n} samples, the inversion needs at least 8")
    cfg = load_two_step_config(vehicle, surrogate,
                               target_speed=None if speed_kmh is None else speed_kmh / 3.6)
    if sensors:
        return _invert_sensors(bag, out, ds, cfg, setup, limits, window, overwrite, vehicle,
                               wall0)
    info = read_truth_info(bag) if INFO_TOPIC in ds.topics else {}
    if CHASSIS_TOPIC in ds.topics and not ds.has_reference:
        raise UsageError(f"{bag}: its /truth topics do not cover the drive sample for sample: "
                         f"invert it with --no-stream")
    speed = cfg.target_speed
    if speed is None and ds.has_reference:
        speed = info.get("target_speed")
        if speed is None and info.get("speed_kmh") is not None:
            speed = float(info["speed_kmh"]) / 3.6
        if speed is None:
            speed = ds.last_chassis_speed()
    if speed is None:
        raise UsageError(f"{bag}: no /truth topics (chassis motion unknown) and no --speed: "
                         f"give the driver's target speed")
    h = ds.sample_period
    truth_topics = {t: m for t, m in ds.topics.items() if t.startswith("/truth/")}
    tmp = tmp_dir(out)
    stream = None
    rmax = 0.0
    try:
        tmp_bag = tmp / out.name
        with BagWriter(tmp_bag) as wr:
            t_keep = np.empty(0, dtype=np.int64)  # stamps [ns] of the rows still to be written
            t_off = 0
            for win in ds.windows(window):
                if stream is None:
                    head = None
                    if ds.has_reference:
                        if win.pose.shape[0] < 2:
                            raise UsageError(f"{bag}: window of {win.pose.shape[0]} samples")
                        hd = win.head
                        head = Step1Reference(
                            t=win.t, chassis_pose=hd["chassis_pose"],
                            chassis_velocity=hd["chassis_velocity"],
                            spindle_pos=hd["spindle_pos"], spindle_vel=hd["spindle_vel"],
                            drive_torque=hd["drive_torque"], target_speed=speed)
                    stream = TwoStepStream(cfg, float(win.t[0]), h, win.wrench[:, 0],
                                           reference_head=head, target_speed=speed)
                for j, w in enumerate(WHEELS):
                    wr.append_wrenches(w, win.stamps_ns, win.wrench[j])
                t_keep = np.concatenate((t_keep, win.stamps_ns))
                res = stream.push(win.wrench, win.pose,
                                  win.spin if stream.has_spin_reference else None)
                t_keep, t_off = _write(wr, res, t_keep, t_off)
                rmax = max(rmax, res.residual_max)
            rmax = _finish(wr, stream, t_keep, t_off, rmax, bag, truth_topics, cfg, vehicle,
                           stream.target_speed, ds.t0)
        move_into_place(tmp_bag, out, overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - wall0
    return {"samples": ds.n, "duration": ds.n * ds.period_ns * 1e-9, "wall": wall,
            "step1_skipped": False, "output": str(out), "residual_max": rmax,
            "streamed": True, "window": window, "guide": "truth"}


def _finish(wr, stream, t_keep, t_off, rmax, bag, truth_topics, cfg, vehicle, target_speed, t0,
            **extra) -> float:
    """End a streamed invert: the stream's last rows, the input's /truth copy and the
    ``/roadcalc/invert`` record (the keys of the whole invert, then ``extra``); returns the
    largest residual."""
    res = stream.finish()
    _write(wr, res, t_keep, t_off)
    if truth_topics:
        from roadcalc_ros.io.drive_stream import copy_topics
        copy_topics(bag, wr, truth_topics)
    meta = {"vehicle": str(vehicle), "vehicle_params": cfg.vehicle,
            "surrogate": {k: v for k, v in cfg.surrogate.items() if not str(k).startswith("_")},
            "target_speed": target_speed, "step1_skipped": False,
            "x0": [float(v) for v in stream.x0], "input": str(bag), **extra}
    write_meta(wr, t0, meta)
    return max(rmax, res.residual_max)


def _write(wr, res, t_keep, t_off):
    """Append a stream output's states and profiles; drop the stamps no longer needed."""
    for kind, first, arrs in (("s", res.state_first, (res.pos, res.vel, res.acc)),
                              ("p", res.profile_first, (res.u,))):
        m = arrs[0].shape[1]
        if not m:
            continue
        ns = t_keep[first - t_off:first - t_off + m]
        for j, w in enumerate(WHEELS):
            if kind == "s":
                wr.append_states(w, ns, res.pos[j], res.vel[j], res.acc[j])
            else:
                wr.append_profiles(w, ns, res.u[j])
    # profiles lag the states: keep stamps from the next profile sample on
    nxt = res.profile_first + res.u.shape[1]
    if res.u.shape[1] and nxt > t_off:
        t_keep = t_keep[nxt - t_off:]
        t_off = nxt
    return t_keep, t_off


def _invert_sensors(bag, out, ds, cfg, setup, limits, window, overwrite, vehicle, wall0) -> dict:
    """The streamed invert guided by the recorded sensors (``setup`` ins, imu or wheels).

    The sensor topics (100-200 Hz) are read whole (``io.sensors.read_sensors``); the
    transducer-rate data in two passes over the wrench windows:

    1. the estimator (``core.method.estimate.SensorGuideStream``) runs over the drive; its
       guidance rows go to ``/roadcalc/guide/*`` (and the wrenches to the output) as they come;
       kept are 32 bytes per sample (times, sum of Fz, rear drive torque, estimated speed) for
       what needs the whole drive: the clock check (``check_clocks``, then the coverage check,
       in ``read_sensors``' order), the driver's target speed (``fit_target_speed``), the
       estimator summary (mean speed, accelerometer bias against the loads);
    2. step 1 guided live (``core.method.guided.SensorStep1Stream``: the same estimator again,
       its rows in a windowed ``GuidanceTable``, with the fitted target speed) and step 2
       (``TwoStepStream``) window by window; states and profiles appended as they come.

    Arithmetic as the whole-array path's (``io.offline.invert_bag``: ``guidance_from_sensors``,
    ``run_step1``, ``two_step``): guidance rows, states, record and summary bit for bit (the
    estimator and step 1 are sequential recursions, equal for any windows), profiles to the
    inverters' rounding; ``test/test_invert_stream.py``."""
    from types import SimpleNamespace

    from roadcalc_ros.core.method.estimate import (SensorGuideStream, fit_target_speed,
                                                 guidance_summary)
    from roadcalc_ros.core.method.guided import SensorStep1Stream
    from roadcalc_ros.core.method.streaming import TwoStepStream
    from roadcalc_ros.core.models.sensors import SensorMount
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.guidance import SETUP_TOPICS, guide_params, write_guide
    from roadcalc_ros.io.offline import move_into_place, tmp_dir
    from roadcalc_ros.io.sensors import (IMU_TOPIC, JOINTS_TOPIC, ODOM_TOPIC, SensorError,
                                         SensorLimits, check_clocks, check_coverage, read_sensors)

    path = Path(bag)
    limits = limits or SensorLimits()
    topics = SETUP_TOPICS[setup]
    records, report = read_sensors(path, topics=topics, limits=limits, batched=True)
    vdict = cfg.vehicle             # as guidance_from_sensors builds model and mounting
    mount = SensorMount.from_vehicle(vdict)
    model = VehicleModel({k: v for k, v in vdict.items() if k not in ("imu", "odom")},
                         target_speed=0.0)
    with_imu = records.imu is not None
    feed = dict(odom=records.odom if setup == "ins" else None,
                imu=records.imu if setup in ("ins", "imu") else None, joints=records.joints)
    n, h = ds.n, ds.sample_period
    truth_topics = {t: m for t, m in ds.topics.items() if t.startswith("/truth/")}
    tmp = tmp_dir(out)
    rmax = 0.0
    try:
        tmp_bag = tmp / out.name
        with BagWriter(tmp_bag) as wr:
            # ---- pass 1: estimator, guidance record, whole-drive figures
            t = np.empty(n)
            fz = np.empty(n)
            tq = np.empty(n)
            speed = np.empty(n)
            gs = SensorGuideStream(model, ds.t0, h, setup, mount=mount, with_imu=with_imu)
            # the sensor messages go in with the windows they reach (the estimator's buffers
            # then hold a window's worth, not the drive; the same rows for any batching)
            feed1 = _SensorFeed(feed)
            att = _AttitudeAtImu(records.imu) if with_imu and setup in ("ins", "imu") else None
            err = None

            def rows(res):
                k0, ref, spin = res
                k = ref.shape[0]
                if k:
                    write_guide(wr, t[k0:k0 + k], SimpleNamespace(reference=ref,
                                                                   spin_reference=spin))
                    speed[k0:k0 + k] = gs.speed
                    if att is not None:
                        att.add(t[k0:k0 + k], ref[:, 3:6])
                gs.speed.clear()        # (the whole drive's list otherwise)

            for win in ds.windows(window):
                a, m = win.first, win.t.size
                W = win.wrench
                t[a:a + m] = win.t
                fz[a:a + m] = W[:, :, 2].sum(axis=0)
                tq[a:a + m] = -(W[2, :, 4] + W[3, :, 4])
                for j, w in enumerate(WHEELS):
                    wr.append_wrenches(w, win.stamps_ns, W[j])
                if err is None:         # (the sensor checks below come first, as whole)
                    try:
                        rows(gs.push(W, **feed1.upto(win.t[-1])))
                    except ValueError as exc:
                        err = exc
            if err is None:
                try:
                    rest = feed1.upto(np.inf)
                    if any(v is not None for v in rest.values()):
                        rows(gs.push(np.empty((4, 0, 6)), **rest))
                    rows(gs.finish())
                except ValueError as exc:
                    err = exc
            # read_sensors' checks against the drive (clocks, then coverage)
            check_clocks(path, records, t, None, limits.clock_tolerance, report, fz=fz)
            rec_of = {ODOM_TOPIC: records.odom, IMU_TOPIC: records.imu,
                      JOINTS_TOPIC: records.joints}
            for tp in topics:
                b, g = check_coverage(path, tp, rec_of[tp].t, float(t[0]), float(t[-1]),
                                      limits.max_gap)
                report.bridged[tp] = b
                report.gaps[tp] = g
            records.meta["bridged"] = dict(report.bridged)
            try:
                if err is not None:
                    raise err
                vt = fit_target_speed(t, speed, tq, model)
            except ValueError as exc:
                raise SensorError(f"{bag}: sensor guidance ({setup}): {exc}") from None
            proto = gs.guide(np.zeros((2, 6)), np.zeros((2, 4)))
            summary = guidance_summary(gs, setup, vt, n, speed, proto)
            if att is not None:
                summary["accel_bias_z_vs_loads"] = att.accel_bias(fz, gs.Rm, model)
            del t, fz, tq, speed, gs, att
            # ---- pass 2: steps 1 and 2
            s1 = SensorStep1Stream(model, ds.t0, h, setup, vt, mount=mount, with_imu=with_imu)
            feed2 = _SensorFeed(feed)
            stream = TwoStepStream(cfg, ds.t0, h, step1=s1)
            t_keep = np.empty(0, dtype=np.int64)
            t_off = 0
            for win in ds.windows(window):
                t_keep = np.concatenate((t_keep, win.stamps_ns))
                res = stream.push(win.wrench, **feed2.upto(win.t[-1]))
                s1.gs.speed.clear()
                t_keep, t_off = _write(wr, res, t_keep, t_off)
                rmax = max(rmax, res.residual_max)
            rest = feed2.upto(np.inf)
            if any(v is not None for v in rest.values()):
                res = stream.push(np.empty((4, 0, 6)), **rest)
                t_keep, t_off = _write(wr, res, t_keep, t_off)
                rmax = max(rmax, res.residual_max)
            rmax = _finish(wr, stream, t_keep, t_off, rmax, bag, truth_topics, cfg, vehicle, vt,
                           ds.t0, guide={"setup": setup, "params": guide_params(proto),
                                         "summary": summary, "bridged": report.bridged,
                                         "clock_offset": report.clock_offset,
                                         "clock_skipped": report.clock_skipped})
        move_into_place(tmp_bag, out, overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - wall0
    return {"samples": n, "duration": n * ds.period_ns * 1e-9, "wall": wall,
            "step1_skipped": False, "output": str(out), "residual_max": rmax,
            "streamed": True, "window": window, "guide": setup,
            "bridged": dict(report.bridged), "clock_skipped": dict(report.clock_skipped),
            "target_speed": vt}


class _SensorFeed:
    """The sensor records in pieces: :meth:`upto` gives the messages stamped up to a time not
    given before (None for a record without one), as ``push`` keywords."""

    def __init__(self, feed: dict):
        self.feed = feed
        self.done = {k: 0 for k in feed}

    def upto(self, t_end) -> dict:
        out = {}
        for k, r in self.feed.items():
            if r is None:
                out[k] = None
                continue
            i0 = self.done[k]
            i1 = int(np.searchsorted(r.t, t_end, side="right"))
            if i1 <= i0:
                out[k] = None
                continue
            out[k] = type(r)(**{f: (v[i0:i1] if isinstance(v, np.ndarray) else v)
                                for f, v in vars(r).items()})
            self.done[k] = i1
        return out


class _AttitudeAtImu:
    """The guidance attitude at the IMU stamps, from rows arriving in order: what
    ``np.interp(imu.t, t, ref[:, 3 + i])`` of the whole drive gives (the same bracketing pair
    of rows for every stamp, ends held), for the estimator summary's accelerometer-bias check
    (``core.method.estimate._accel_bias_vs_loads``)."""

    def __init__(self, imu):
        self.imu = imu
        self.att = np.empty((imu.t.size, 3))
        self.done = 0
        self.prev = None

    def add(self, t, a):
        ts = self.imu.t
        if self.prev is None:
            xp, fp = t, a
        else:
            xp = np.concatenate(([self.prev[0]], t))
            fp = np.concatenate((self.prev[1][None], a))
        hi = int(np.searchsorted(ts, t[-1], side="right"))
        for i in range(3):
            self.att[self.done:hi, i] = np.interp(ts[self.done:hi], xp, fp[:, i])
        self.done = hi
        self.prev = (float(t[-1]), a[-1].copy())

    def accel_bias(self, fz, Rm, model) -> float:
        """Mean vertical specific force minus Newton on the loads [m/s^2] (as the whole)."""
        from roadcalc_ros.core.method.estimate import vertical_specific_force
        self.att[self.done:] = self.prev[1]             # stamps after the last row: held
        m_tot = float(model.params.total_mass)
        an = fz / m_tot - model.g
        fb = self.imu.accel @ Rm.T
        az = vertical_specific_force(self.att[:, :2], fb, model.g)
        return float(np.mean(az) - np.mean(an))
