"""The streamed ``roadcalc invert``: a long drive window by window, in bounded memory.

Reads the drive with :class:`roadcalc_ros.io.drive_stream.DriveStream`, runs steps 1 and 2 with
:class:`roadcalc_ros.core.method.streaming.TwoStepStream` (the same step-1 stream, guidance and
per-wheel inverters as the whole-array path) and appends each window's wrenches, states and
profiles to the output bag as they come; the ``/truth/...`` topics are copied message by message
and ``/roadcalc/invert`` is written at the end. The bag is written into a hidden temporary
directory next to ``-o`` and moved there only when complete (bad input mid-stream, e.g. a NaN,
leaves nothing at ``-o``).

Memory: a window of raw messages and arrays, plus 8 bytes per sample (the wrench stamps, for
the whole-drive uniformity check and sample period). The output equals the whole-array path's
(``roadcalc invert --no-stream``): states bit for bit, profiles to rounding (~1e-15 relative);
``test/test_invert_stream.py``.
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
    from roadcalc_ros.io.bags import state_topic, wrench_topic
    from rosbags.rosbag2 import Reader
    try:
        with Reader(Path(bag)) as r:
            counts = {c.topic: c.msgcount for c in r.connections}
    except Exception:
        return False                 # the whole-array reader reports what is wrong
    return counts.get(wrench_topic("fl"), 0) > STREAM_ABOVE and state_topic("fl") not in counts


def invert_bag_stream(bag, output, *, vehicle="ref", surrogate=None, speed_kmh=None,
                      overwrite=False, window=None) -> dict:
    """``roadcalc invert --stream``; the same summary dict as ``cli.invert.invert_bag``."""
    from roadcalc_ros.core.method.streaming import TwoStepStream
    from roadcalc_ros.core.method.twostep import Step1Reference
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.drive_stream import DriveStream, copy_topics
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
    ds = DriveStream(bag)
    if ds.has_states:
        raise UsageError(f"{bag}: holds /spindle/<w>/state (step 1 done): invert it with "
                         f"--no-stream")
    if ds.n < 8:
        raise UsageError(f"{bag}: {ds.n} samples, the inversion needs at least 8")
    cfg = load_two_step_config(vehicle, surrogate,
                               target_speed=None if speed_kmh is None else speed_kmh / 3.6)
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
            res = stream.finish()
            t_keep, t_off = _write(wr, res, t_keep, t_off)
            rmax = max(rmax, res.residual_max)
            if truth_topics:
                copy_topics(bag, wr, truth_topics)
            meta = {"vehicle": str(vehicle), "vehicle_params": cfg.vehicle,
                    "surrogate": {k: v for k, v in cfg.surrogate.items()
                                  if not str(k).startswith("_")},
                    "target_speed": stream.target_speed, "step1_skipped": False,
                    "x0": [float(v) for v in stream.x0], "input": str(bag)}
            write_meta(wr, ds.t0, meta)
        move_into_place(tmp_bag, out, overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - wall0
    return {"samples": ds.n, "duration": ds.n * ds.period_ns * 1e-9, "wall": wall,
            "step1_skipped": False, "output": str(out), "residual_max": rmax,
            "streamed": True, "window": window, "guide": "truth"}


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
