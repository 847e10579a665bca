"""``roadcalc simulate``: system AB (paper eq. 38), a vehicle with the tire surrogate at each
wheel driven by the virtual road profiles of an inversion output (``roadcalc invert``).

Start state and guidance (:mod:`roadcalc_ros.core.method.coupled`):

* the vehicle that made the inversion (``--vehicle`` equal to the one recorded in
  ``/roadcalc/invert``, or, without that record, the vehicle named in the drive's
  ``/truth/info``): system AB starts from step 1's start state, the surrogates from the
  inversion's start state (steady state of the first sample), and system A carries step 1's
  drift guidance: the one step 1 had when the inversion recorded it (``/roadcalc/guide/*``,
  step 1 guided by the drive's sensors, :mod:`roadcalc_ros.io.guidance`), else towards the
  drive's ``/truth`` chassis pose and spin when the bag holds it -
  the same system A in both steps, as Theorem 2 assumes (the guidance force is only what step 1
  needed to follow the truth);
* any other vehicle (a variant): step 1's start state (from ``/roadcalc/invert``) plus the
  difference of the two vehicles' static equilibria, or without that record its level static
  equilibrium placed on the virtual road (:func:`roadcalc_ros.core.method.coupled.variant_initial_state`);
  no guidance (the surrogates tie the car to the road; the paper's AB needs no stabilisation).
  The start mismatch decays as a transient of the first ~0.5 s.

Output: ``/spindle/<w>/wrench`` and ``/spindle/<w>/state`` of system AB at the profile's sample
times, written into a temporary directory and moved into place when complete.
"""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from roadcalc_ros.cli.common import PROG, UsageError, move_into_place, tmp_dir


def register(sub) -> None:
    p = sub.add_parser("simulate", help="system AB: a vehicle with tire surrogates driven by "
                       "virtual road profiles -> spindle loads")
    p.add_argument("profile_bag", help="inversion output (roadcalc invert) with /road/<w>/profile")
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--vehicle", required=True,
                   help="vehicle: name in config/vehicles (ref, var1, ...) or a YAML path")
    p.add_argument("--surrogate", default=None, metavar="FILE",
                   help="tire-surrogate YAML (default: the one the inversion used, else "
                        "config/surrogate.yaml)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.set_defaults(func=run)


def simulate_bag(profile_bag, output=None, *, vehicle, surrogate=None, reference_bag=None,
                 overwrite=False) -> dict:
    """``roadcalc simulate`` as a function.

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
    from roadcalc_ros.io.meta import read_meta

    out = None if output is None else Path(output)
    if out is not None and out.exists() and not overwrite:
        raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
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
    if meta is not None and isinstance(meta.get("vehicle_params"), dict):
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
    if meta is not None and meta.get("target_speed") is not None:
        speed = float(meta["target_speed"])
    elif reference is not None and reference.target_speed is not None:
        speed = float(reference.target_speed)
    else:
        speed = float(np.mean(vel[:, 0, 0]))          # assumed: the drive's start speed
    cfg = TwoStepConfig(vehicle=veh, surrogate=sur_cfg, target_speed=speed,
                        vehicle_name=str(vehicle))
    sur = cfg.surrogate_model                     # any surrogate model (its YAML's model:)
    model = VehicleModel(veh, target_speed=speed)
    guide = None
    if same:
        if meta is not None and meta.get("x0") is not None:
            x0 = np.asarray(meta["x0"], dtype=float)
        elif W is not None:
            x0 = initial_state(cfg, model, W[:, 0], reference)
        else:
            raise UsageError(f"{profile_bag}: neither a step-1 start state nor the measured "
                             f"loads recorded")
        recorded = read_guide(profile_bag)
        gparams = ((meta or {}).get("guide") or {}).get("params")
        if recorded is not None and isinstance(gparams, dict):
            # step 1 was guided by the recorded sensors: the same guidance (/roadcalc/guide/*)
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
    res = simulate_coupled(model, sur, drive.t, u, x0, qb0, vb0, guide=guide, substeps=1)
    if out is not None:
        tmp = tmp_dir(out)
        try:
            tmp_bag = tmp / out.name
            with BagWriter(tmp_bag) as wr:
                wr.write_wrenches(drive.t, res.wrench)
                wr.write_states(drive.t, res.pos, res.vel, res.acc)
            move_into_place(tmp_bag, out, overwrite)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return {"t": drive.t, "wrench": res.wrench, "pos": res.pos, "vel": res.vel, "acc": res.acc,
            "wall": time.perf_counter() - wall0, "same_vehicle": same, "guided": guide is not None,
            "samples": drive.n, "duration": drive.n * drive.sample_period,
            "output": None if out is None else str(out)}


def run(args) -> int:
    s = simulate_bag(args.profile_bag, args.output, vehicle=args.vehicle,
                     surrogate=args.surrogate, overwrite=args.overwrite)
    how = ("vehicle of the inversion, step-1 start" + (" and guidance" if s["guided"] else "")
           if s["same_vehicle"] else "variant start, unguided")
    print(f"{PROG} simulate: system AB of {args.vehicle} ({how}), {s['samples']} samples "
          f"({s['duration']:.3f} s) in {s['wall']:.2f} s wall, "
          f"{s['duration'] / s['wall']:.2f} x real time -> {s['output']}")
    return 0
