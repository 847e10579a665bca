"""The functions a campaign's workers run. Each takes a small job dict (paths, digests,
settings) and the records of the tasks it consumes, and returns a small record (2-3 kB of
JSON): large arrays never pass through the scheduler, they stay in bag files on the shared cache
(:mod:`roadcalc_ros.campaign.cache`).

* :func:`invert_task` -- one per event: steps 1 and 2 (:func:`roadcalc_ros.io.offline.invert_bag`)
  into the profile bag ``invert/<key>/``.
* :func:`simulate_task` -- one per event x vehicle: system AB driven by the event's profiles
  (:func:`roadcalc_ros.io.offline.simulate_bag`); pseudo-damage and RMS of the 24 wheel/channel
  loads. For the reference car also the measured loads' metrics (Theorem 2 per event, and the
  base of the heat map).
* :func:`validate_task` -- one per measured variant drive: the prediction and the baseline (the
  reference's measured loads reused) against the variant's measurement.

Every record says whether the task ran (``ran``) or came from the cache, where it ran, and its
wall and CPU time.
"""
from __future__ import annotations

import math
import os
import socket
import time
from pathlib import Path

from roadcalc_ros.campaign.cache import (bag_digest, code_digest, digest, publish_dir,
                                         read_record, scratch_path, write_json_atomic)

WHEELS = ("fl", "fr", "rl", "rr")
CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


class CodeMismatch(RuntimeError):
    """The worker runs other code than the client (its results would not be the campaign's)."""


def _check_code(job: dict) -> None:
    mine = code_digest()
    if job["code"] != mine:
        raise CodeMismatch(f"worker {socket.gethostname()}:{os.getpid()} runs roadcalc_ros code "
                           f"{mine[:12]}, the campaign {job['code'][:12]}: install the same "
                           f"version on every worker")


def _where() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class _Clock:
    def __init__(self):
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def stamp(self, rec: dict) -> dict:
        rec["wall"] = time.perf_counter() - self.wall0
        rec["cpu"] = time.process_time() - self.cpu0
        rec["worker"] = _where()
        return rec


def _cached(path: Path, *need: Path) -> dict | None:
    rec = read_record(path)
    if rec is None or not all(p.is_dir() for p in need):
        return None
    rec["ran"] = False
    rec["worker"] = _where()
    return rec


def skip_samples(skip: float, sample_period: float, n: int, event: str) -> int:
    i0 = int(round(skip / sample_period))
    if n - i0 < 2:
        raise ValueError(f"event {event}: metrics.skip {skip:g} s leaves fewer than 2 of the "
                         f"drive's {n} samples ({n * sample_period:g} s)")
    return i0


def load_metrics(wrench, i0: int, k: float) -> dict:
    """Pseudo-damage (``core.metrics.pseudo_damage``, ASTM E1049 rainflow, D = sum n_i S_i^k)
    and RMS [N, N m] of every wheel/channel of ``wrench[:, i0:]`` (4, n, 6)."""
    import numpy as np

    from roadcalc_ros.core.metrics import pseudo_damage

    w = np.asarray(wrench, dtype=float)[:, i0:]
    return {"pseudo_damage": [[pseudo_damage(w[j, :, c], k) for c in range(6)] for j in range(4)],
            "rms": [[math.sqrt(float(np.mean(w[j, :, c] ** 2))) for c in range(6)]
                    for j in range(4)]}


def invert_task(job: dict) -> dict:
    """Steps 1 + 2 of one event into ``<cache>/invert/<key>/`` (module docstring)."""
    from roadcalc_ros.io.offline import invert_bag

    _check_code(job)
    clock = _Clock()
    root = Path(job["cache"])
    key = digest({"kind": "invert", "bag": bag_digest(job["bag"], root),
                  "vehicle": job["vehicle_digest"], "surrogate": job["surrogate_digest"],
                  "speed_kmh": job["speed_kmh"], "code": job["code"]})
    rec_path = root / "invert" / f"{key}.json"
    bag_out = root / "invert" / key
    hit = _cached(rec_path, bag_out)
    if hit is not None:
        return hit
    part = scratch_path(bag_out)
    try:
        s = invert_bag(job["bag"], part, vehicle=job["vehicle_file"],
                       surrogate=job["surrogate_file"], speed_kmh=job["speed_kmh"])
        publish_dir(part, bag_out)
    finally:
        if part.exists():
            import shutil
            shutil.rmtree(part, ignore_errors=True)
    rec = clock.stamp({"kind": "invert", "event": job["event"], "key": key,
                       "profile_bag": str(bag_out), "samples": s["samples"],
                       "duration": s["duration"], "residual_max": s["residual_max"], "ran": True})
    write_json_atomic(rec_path, rec)
    return rec


def simulate_task(job: dict, inv: dict) -> dict:
    """System AB of one vehicle driven by one event's profiles; metrics (module docstring)."""
    import numpy as np

    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.offline import simulate_bag

    _check_code(job)
    clock = _Clock()
    root = Path(job["cache"])
    key = digest({"kind": "simulate", "invert": inv["key"], "vehicle": job["vehicle_digest"],
                  "reference": job["is_reference"], "k": job["k"], "skip": job["skip"],
                  "code": job["code"]})
    rec_path = root / "simulate" / f"{key}.json"
    bag_out = root / "simulate" / key
    hit = _cached(rec_path, *([bag_out] if job["keep"] else []))
    if hit is not None:
        return hit
    part = scratch_path(bag_out) if job["keep"] else None
    try:
        sim = simulate_bag(inv["profile_bag"], part, vehicle=job["vehicle_file"])
        if part is not None:
            publish_dir(part, bag_out)
    finally:
        if part is not None and part.exists():
            import shutil
            shutil.rmtree(part, ignore_errors=True)
    h = float(np.median(np.diff(sim["t"])))
    i0 = skip_samples(job["skip"], h, sim["wrench"].shape[1], job["event"])
    rec = {"kind": "simulate", "event": job["event"], "variant": job["variant"], "key": key,
           "invert_key": inv["key"], "profile_bag": inv["profile_bag"],
           "sim_bag": str(bag_out) if job["keep"] else None, "same_vehicle": sim["same_vehicle"],
           "guided": sim["guided"], "skip_samples": i0, "sample_period": h,
           "metrics": load_metrics(sim["wrench"], i0, job["k"]), "ran": True}
    if job["is_reference"]:
        measured = read_drive(inv["profile_bag"]).wrench_array()
        rec["measured"] = load_metrics(measured, i0, job["k"])
    rec = clock.stamp(rec)
    write_json_atomic(rec_path, rec)
    return rec


def _aligned_measurement(event_bag, measured_bag, n: int, h: float):
    """The variant's measured loads on the event's samples: at the reference's wheel positions
    when both bags carry ``/truth`` spindle motion (the variant's own driver drifts a few cm),
    else sample by sample. Returns (wrench (4, n', 6), n', how)."""
    import numpy as np

    from roadcalc_ros.core.study.invariance import align_to_reference
    from roadcalc_ros.io.bags import BagError, read_drive
    from roadcalc_ros.io.truth import bag_topics, read_truth, truth_topic

    meas = read_drive(measured_bag)
    if abs(meas.sample_period - h) > 1e-9 * h:
        raise BagError(f"{measured_bag}: sample period {meas.sample_period} s differs from the "
                       f"event's ({h} s)")
    m = min(n, meas.n)
    W = meas.wrench_array()[:, :m]
    state = truth_topic("fl", "state")
    if state in bag_topics(measured_bag) and state in bag_topics(event_bag):
        _, tr_ref = read_truth(event_bag, parts=["state"])
        _, tr_var = read_truth(measured_bag, parts=["state"])
        t = meas.t[:m]
        aligned, n_valid = align_to_reference(t, tr_ref.spindle_pos[:, :m, 0],
                                              tr_var.spindle_pos[:, :m, 0], W)
        return aligned[:, :n_valid], n_valid, "position"
    return W, m, "time"


def validate_task(job: dict, sim: dict) -> dict:
    """Prediction (system AB of the variant) and baseline (the reference's measured loads)
    against a measured drive of the variant on the event's road (module docstring)."""
    import numpy as np

    from roadcalc_ros.core.metrics import pseudo_damage, rms_error
    from roadcalc_ros.io.bags import read_drive

    _check_code(job)
    clock = _Clock()
    root = Path(job["cache"])
    key = digest({"kind": "validate", "simulate": sim["key"],
                  "measured": bag_digest(job["measured_bag"], root), "k": job["k"],
                  "skip": job["skip"], "code": job["code"]})
    rec_path = root / "validate" / f"{key}.json"
    hit = _cached(rec_path)
    if hit is not None:
        return hit
    pred = read_drive(sim["sim_bag"]).wrench_array()
    base = read_drive(sim["profile_bag"]).wrench_array()
    h = sim["sample_period"]
    meas, n, how = _aligned_measurement(job["event_bag"], job["measured_bag"], pred.shape[1], h)
    i0 = sim["skip_samples"]
    if n - i0 < 2:
        raise ValueError(f"event {job['event']}: validation drive of {job['variant']}: only "
                         f"{n} samples in common with the event (metrics.skip {i0} samples)")
    sl = slice(i0, n)
    out = {name: [[None] * 6 for _ in range(4)] for name in
           ("damage_measured", "damage_ratio_prediction", "damage_ratio_baseline",
            "rms_error_prediction", "rms_error_baseline")}
    k = job["k"]
    for j in range(4):
        for c in range(6):
            r, p, b = meas[j, sl, c], pred[j, sl, c], base[j, sl, c]
            dm = pseudo_damage(r, k)
            out["damage_measured"][j][c] = dm
            out["damage_ratio_prediction"][j][c] = pseudo_damage(p, k) / dm if dm > 0 else math.nan
            out["damage_ratio_baseline"][j][c] = pseudo_damage(b, k) / dm if dm > 0 else math.nan
            ok = float(np.max(np.abs(r))) > 0
            out["rms_error_prediction"][j][c] = rms_error(r, p) if ok else math.nan
            out["rms_error_baseline"][j][c] = rms_error(r, b) if ok else math.nan
    rec = clock.stamp({"kind": "validate", "event": job["event"], "variant": job["variant"],
                       "key": key, "measured_bag": str(job["measured_bag"]), "aligned": how,
                       "samples": n - i0, "metrics": out, "ran": True})
    write_json_atomic(rec_path, rec)
    return rec


def noop_task(x):
    """For the benchmark of the scheduler's overhead per task."""
    return x
