"""The offline tools as functions: ``roadcalc invert`` (steps 1 and 2 of a drive's bag) and
``roadcalc simulate`` (system AB driven by an inversion's profiles), and the write-then-move of a
finished output bag.

Used by the ``roadcalc`` subcommands (``cli/invert.py``, ``cli/simulate.py``) and by the campaign
package (``roadcalc_ros.campaign``), which must not import the command line. The docstrings of
``cli/invert.py`` and ``cli/simulate.py`` describe the output bags and the start state.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

from roadcalc_ros.io.errors import UsageError
from roadcalc_ros.io.meta import read_meta, write_meta

__all__ = ["invert_bag", "simulate_bag", "tmp_dir", "move_into_place"]


def tmp_dir(out: Path) -> Path:
    """A hidden temporary directory next to ``out`` (same file system: the finished output is
    moved into place by a rename)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))


def move_into_place(tmp_bag: Path, out: Path, overwrite: bool) -> None:
    """Replace ``out`` by the finished bag (only bag directories are replaced)."""
    if out.exists():
        if not overwrite:
            raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
        if not out.is_dir() or any(p.is_dir() for p in out.iterdir()):
            raise UsageError(f"{out}: exists and is not a bag directory; not replaced")
        shutil.rmtree(out)
    tmp_bag.rename(out)      # written as <tmp>/<out.name>: file names match the directory


def preload_kernels(names) -> None:
    """Load the compiled kernels ``names`` from numba's cache in a daemon thread while this
    one reads the bag: a first use waits for it (``kernels.get`` holds their lock), so the
    compiled path runs as without it (nothing here in numpy mode)."""
    import threading

    from roadcalc_ros.core import kernels

    if kernels.enabled():
        threading.Thread(target=kernels.load, args=(tuple(names),), name="roadcalc-kernels",
                         daemon=True).start()


def _sharing_readers(fn):
    """Run ``fn`` inside ``io.bags.shared_readers``: its input bags opened once (issue 12)."""
    import functools

    @functools.wraps(fn)
    def run(*args, **kwargs):
        from roadcalc_ros.io.bags import shared_readers
        with shared_readers():
            return fn(*args, **kwargs)
    return run


@_sharing_readers
def invert_bag(bag, output, *, vehicle="ref", surrogate=None, speed_kmh=None,
               overwrite=False, guide="auto", limits=None) -> dict:
    """``roadcalc invert`` as a function; returns a summary dict (samples, wall time, ...)."""
    import numpy as np

    from roadcalc_ros.core.method.twostep import two_step
    from roadcalc_ros.io.bags import BagWriter, read_drive
    from roadcalc_ros.io.guidance import guide_params, prepare_guidance, run_step1, write_guide
    from roadcalc_ros.io.inputs import load_two_step_config, reference_from_truth
    from roadcalc_ros.io.truth import CHASSIS_TOPIC, bag_topics, read_truth, write_truth

    from roadcalc_ros.io.outputs import AtomicOutput, check_output, config_inputs

    out = check_output(output, [bag, *config_inputs(vehicle, surrogate)], overwrite=overwrite)
    if speed_kmh is not None and not (np.isfinite(speed_kmh) and speed_kmh >= 0):
        raise UsageError(f"--speed must be a finite number >= 0 [km/h], got {speed_kmh}")
    wall0 = time.perf_counter()
    preload_kernels(("system_a", "sample_map", "estimate"))   # while the bag is read (issue 12)
    drive = read_drive(bag)
    if drive.n < 8:
        raise UsageError(f"{bag}: {drive.n} samples, the inversion needs at least 8")
    cfg = load_two_step_config(vehicle, surrogate,
                               target_speed=None if speed_kmh is None else speed_kmh / 3.6)
    W = drive.wrench_array()
    states = None
    reference = None
    topics = bag_topics(bag)
    guidance = None
    if drive.states is None:      # step 1's guidance (io.guidance: --guide, sensors' checks)
        guidance = prepare_guidance(bag, drive, guide, cfg.vehicle, limits=limits, topics=topics)
    # the truth: decoded once when it is step 1's reference (the copy into the output from
    # those arrays), else copied as stored (its raw messages by groups of chunks, issue 12)
    has_truth = CHASSIS_TOPIC in topics
    truth_is_reference = drive.states is None and not guidance.from_sensors \
        and guidance.setup == "truth"
    truth = read_truth(bag) if has_truth and truth_is_reference else None
    if drive.states is not None:                      # step 1 already done: skip it
        states = tuple(np.stack([drive.states[w][i] for w in ("fl", "fr", "rl", "rr")])
                       for i in range(3))
    elif guidance.from_sensors:                       # step 1 guided by the recorded sensors
        states = run_step1(guidance.model, drive.sample_period, guidance.x0, guidance.guide,
                           drive.t, W)
        if cfg.target_speed is None:
            cfg.target_speed = guidance.target_speed
    else:
        from roadcalc_ros.core.method.rates import check_step1_rate

        check_step1_rate(cfg.vehicle, 1.0 / drive.sample_period, where=str(bag))
        reference = None if guidance.setup != "truth" else reference_from_truth(*truth)
        if reference is None and cfg.target_speed is None:
            raise UsageError(f"{bag}: no sensor topics (/chassis/odom, /chassis/imu, "
                             f"/spindle/joint_states), no /truth: the chassis motion is unknown; "
                             f"give the driver's target speed (--speed) for an unguided step 1")
    res = two_step(cfg, drive.t, W, states=states, reference=reference)
    sensors = guidance is not None and guidance.from_sensors
    skipped = res.step1_skipped and not sensors
    x0, speed = (guidance.x0, guidance.target_speed) if sensors else (res.x0, res.target_speed)
    meta = {"vehicle": str(vehicle), "vehicle_params": cfg.vehicle,
            "surrogate": {k: v for k, v in cfg.surrogate.items() if not str(k).startswith("_")},
            "target_speed": speed, "step1_skipped": skipped,
            "x0": None if x0 is None else [float(v) for v in x0],
            "input": str(bag)}
    if sensors:                                       # (truth: the record as before)
        meta["guide"] = {"setup": guidance.setup, "params": guide_params(guidance.guide),
                         "summary": guidance.summary, "bridged": guidance.bridged,
                         "clock_offset": guidance.clock_offset,
                         "clock_skipped": guidance.clock_skipped}
    with AtomicOutput(out, overwrite=overwrite) as dest:   # locked temporary, renamed
        with BagWriter(dest.path) as wr:
            wr.write_wrenches(drive.t, W)
            wr.write_states(drive.t, res.pos, res.vel, res.acc)
            wr.write_profiles(drive.t, res.u)
            if truth is not None:
                write_truth(wr, truth[0], truth[1])
            elif has_truth:
                from roadcalc_ros.io.drive_stream import copy_topics
                copy_topics(bag, wr, {t: m for t, m in topics.items()
                                      if t.startswith("/truth/")})
            if sensors:
                write_guide(wr, drive.t, guidance.guide)
            write_meta(wr, float(drive.t[0]), meta)
        dest.commit()
    wall = time.perf_counter() - wall0
    return {"samples": drive.n, "duration": drive.n * drive.sample_period, "wall": wall,
            "step1_skipped": skipped, "output": str(out),
            "residual_max": float(np.abs(res.residual).max()),
            "guide": None if guidance is None else guidance.setup,
            "bridged": {} if guidance is None else dict(guidance.bridged),
            "clock_skipped": {} if guidance is None else dict(guidance.clock_skipped),
            "target_speed": speed}


@_sharing_readers
def simulate_bag(profile_bag, output=None, *, vehicle, surrogate=None, reference_bag=None,
                 overwrite=False, guidance=None) -> dict:
    """``roadcalc simulate`` as a function.

    ``guidance``: the sensor guidance of step 1 (``io.guidance.prepare_guidance`` on the input
    drive) when the profile bag does not record it (``roadcalc run``'s recorder output): the
    vehicle is then the one that inverted, started at step 1's start state and guided the same
    way (Theorem 2).

    Returns a dict with ``wrench``, ``pos``, ``vel``, ``acc`` (4, n, 6), ``t``, ``wall``,
    ``same_vehicle``, ``guided``; writes ``output`` when given.
    """
    import numpy as np

    from roadcalc_ros.core.method.coupled import (_spindle_pos_vel, simulate_coupled,
                                                  variant_initial_state)
    from roadcalc_ros.core.method.twostep import TwoStepConfig, initial_state, make_guide
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.io.bags import BagWriter, read_drive
    from roadcalc_ros.io.config import load_surrogate, load_vehicle
    from roadcalc_ros.io.guidance import read_guide
    from roadcalc_ros.io.inputs import load_reference

    from roadcalc_ros.io.outputs import AtomicOutput, check_output, config_inputs

    out = None if output is None else check_output(
        output, [profile_bag, reference_bag, *config_inputs(vehicle, surrogate)],
        overwrite=overwrite)
    wall0 = time.perf_counter()
    drive = read_drive(profile_bag, require_wrench=False)
    if drive.profiles is None:
        raise UsageError(f"{profile_bag}: no /road/<wheel>/profile topics (run roadcalc invert)")
    if drive.states is None:
        raise UsageError(f"{profile_bag}: no /spindle/<wheel>/state topics (the start state "
                         f"needs the spindle motion of the inversion)")
    wheels = ("fl", "fr", "rl", "rr")
    u = np.stack([drive.profiles[w] for w in wheels])
    pos, vel, acc = (np.stack([drive.states[w][i] for w in wheels]) for i in range(3))
    W = None if drive.wrench is None else drive.wrench_array()
    meta = read_meta(profile_bag)
    veh = load_vehicle(str(vehicle))
    if surrogate is not None:
        sur_cfg = dict(load_surrogate(surrogate))
    elif meta is not None and isinstance(meta.get("surrogate"), dict):
        sur_cfg = meta["surrogate"]
    else:
        sur_cfg = dict(load_surrogate(None))
    sur_cfg.pop("_source", None)
    reference = load_reference(reference_bag if reference_bag is not None else profile_bag)
    if reference is not None:
        reference = reference.window(float(drive.t[0]), drive.sample_period, drive.n)
    # the vehicle of the inversion?
    canon = lambda d: json.dumps(d, sort_keys=True, default=str)  # noqa: E731
    if guidance is not None and guidance.from_sensors:
        same = True
    elif meta is not None and isinstance(meta.get("vehicle_params"), dict):
        same = canon(meta["vehicle_params"]) == canon(json.loads(canon(veh)))
    elif reference is not None:
        from roadcalc_ros.io.truth import read_truth_info
        try:
            info = read_truth_info(reference_bag if reference_bag is not None else profile_bag)
        except ValueError:
            info = {}
        same = info.get("vehicle_name", None) == veh.get("name")
    else:
        same = False
    speed = None
    if guidance is not None and guidance.from_sensors:
        speed = float(guidance.target_speed)
    elif meta is not None and meta.get("target_speed") is not None:
        speed = float(meta["target_speed"])
    elif reference is not None and reference.target_speed is not None:
        speed = float(reference.target_speed)
    else:
        speed = float(np.mean(vel[:, 0, 0]))          # assumed: the drive's start speed
    cfg = TwoStepConfig(vehicle=veh, surrogate=sur_cfg, target_speed=speed,
                        vehicle_name=str(vehicle))
    sur = cfg.surrogate_model                     # any surrogate model (its YAML's model:)
    from roadcalc_ros.core.method.rates import check_ab_rate

    # issue 14: a rate below system AB's RK4 limit is refused before integrating
    check_ab_rate(veh, sur, 1.0 / drive.sample_period, where=str(profile_bag),
                  hint="invert a drive sampled at")
    model = VehicleModel(veh, target_speed=speed)
    guide = None
    if same:
        if guidance is not None and guidance.from_sensors:
            x0 = np.asarray(guidance.x0, dtype=float)
        elif meta is not None and meta.get("x0") is not None:
            x0 = np.asarray(meta["x0"], dtype=float)
        elif W is not None:
            x0 = initial_state(cfg, model, W[:, 0], reference)
        else:
            raise UsageError(f"{profile_bag}: neither a step-1 start state nor the measured "
                             f"loads recorded")
        recorded = read_guide(profile_bag)
        gparams = ((meta or {}).get("guide") or {}).get("params")
        if guidance is not None and guidance.from_sensors:
            guide = guidance.guide
        elif recorded is not None and isinstance(gparams, dict):
            # step 1 was guided by the recorded sensors: the same guidance (/roadcalc/guide/*,
            # io.guidance), as Theorem 2 assumes
            from roadcalc_ros.core.method.step1 import Guide
            guide = Guide(reference=recorded[0][:drive.n], spin_reference=None if recorded[1] is None
                          else recorded[1][:drive.n], **gparams)
        elif reference is not None:
            guide = make_guide(cfg, reference)
        if W is not None:
            qb0, vb0 = sur.start_state(pos[:, 0], vel[:, 0], acc[:, 0], W[:, 0])
        else:
            qb0, vb0 = sur.rest_state(pos[:, 0], vel[:, 0], acc[:, 0], u[:, 0])
    else:
        T0 = 0.0 if W is None else -float(W[2, 0, 4] + W[3, 0, 4])   # rear spindle torque
        template = None
        if meta is not None and meta.get("x0") is not None and \
                isinstance(meta.get("vehicle_params"), dict):
            # posture of step 1's start (roll, pitch, bumps) + the static sag difference
            template = (np.asarray(meta["x0"], dtype=float),
                        VehicleModel(meta["vehicle_params"], target_speed=speed))
        x0 = variant_initial_state(model, sur, pos[:, 0], vel[:, 0], u[:, 0], T0,
                                   template=template)
        qr0, vr0 = _spindle_pos_vel(x0)
        if template is not None and W is not None:
            # the inversion's start moved with the spindles, its springs carrying this
            # vehicle's extra static load: V0 = v_REF(t0) + dFz e_z
            qb_r, vb0 = sur.start_state(pos[:, 0], vel[:, 0], acc[:, 0], W[:, 0])
            d_fz = model.static_wheel_loads()[:, 2] - template[1].static_wheel_loads()[:, 2]
            qb0, vb0 = sur.moved_state(qb_r, vb0, qr0 - pos[:, 0], vr0 - vel[:, 0])
            qb0[:, 2] += d_fz / np.array([sur.params[w].k_body[2] for w in wheels])
        else:
            qb0, vb0 = sur.rest_state(qr0, vr0, np.zeros((4, 6)), u[:, 0])
    try:
        res = simulate_coupled(model, sur, drive.t, u, x0, qb0, vb0, guide=guide, substeps=1)
    except FloatingPointError as exc:
        raise FloatingPointError(f"{profile_bag}: system AB diverged ({exc}); "
                                 f"{_largest_jump(u, drive.t, str(exc))}") from None
    if out is not None:
        with AtomicOutput(out, overwrite=overwrite) as dest:
            with BagWriter(dest.path) as wr:
                wr.write_wrenches(drive.t, res.wrench)
                wr.write_states(drive.t, res.pos, res.vel, res.acc)
            dest.commit()
    return {"t": drive.t, "wrench": res.wrench, "pos": res.pos, "vel": res.vel, "acc": res.acc,
            "wall": time.perf_counter() - wall0, "same_vehicle": same, "guided": guide is not None,
            "samples": drive.n, "duration": drive.n * drive.sample_period,
            "output": None if out is None else str(out)}


def _largest_jump(u, t, text: str) -> str:
    """Where the profiles make their largest sample-to-sample jump up to the divergence."""
    import re

    import numpy as np

    from roadcalc_ros.io.bags import VECTOR_CHANNELS, profile_topic

    m = re.search(r"t = ([-0-9.e+]+)", text)
    k = int(np.searchsorted(t, float(m.group(1)))) + 1 if m else u.shape[1]
    d = np.abs(np.diff(u[:, : max(k, 2)], axis=1))
    j, i, c = np.unravel_index(int(np.argmax(d)), d.shape)
    wheels = ("fl", "fr", "rl", "rr")
    return (f"largest jump of the input: {profile_topic(wheels[j])} sample {i + 1} channel "
            f"{VECTOR_CHANNELS[c]}: {u[j, i, c]:.4g} -> {u[j, i + 1, c]:.4g}")
