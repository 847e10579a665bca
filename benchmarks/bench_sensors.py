"""Issue 9, point 4: step 1 guided by the recorded sensors instead of the ground truth.

For each set-up (truth, INS, IMU, wheels only) on the shipped reference drive: the sensors are
generated in memory from the drive's truth (core.models.sensors.simulate_sensors, shipped error
model config/sensors.yaml, seed 0; the bags are not rewritten), then only the loads and the
sensors are used (core.method.estimate.guidance_from_sensors).  Printed, one row per set-up:

* spindle-motion error against the truth in the load band: z position 0.5-50 Hz (relative RMS of
  the band-passed error), x acceleration and ry (pitch + spin) acceleration 2-50 Hz, whole
  records filtered, RMS after 1.5 s (and without the last 0.25 s);
* u_z correlation with the true road under the wheel: raw (mean removed) and band 0.5-50 Hz;
* Theorem 2: system AB of the reference with the same guidance, relative RMS error of Fz, Fx
  (worst wheel);
* the invariance study (core.study.run_study, the paper's diagonal surrogate): Fz RMS error of
  var1-3 with the reference's virtual road, mean / max over the 12 wheel-variant pairs, its
  worst ratio to the truth-guided study, and how many pairs beat the baseline (the reference's
  loads reused; its mean Fz error is printed too);
* step-1 cost (issue 9: with sensors at most 1.2x step 1 guided by truth), a second table:
  CPU process time (the machine is shared) of truth (state_from_truth + Guide + step 1) and of
  each sensor set-up (guidance_from_sensors + step 1), with the guidance's parts timed inside
  the same call: the estimator stream, the quasi-static start solve, the start-state fit (a
  fixed cost per drive), the rest (target-speed fit, checks); integration = step 1's RK4 run.
  Each part is the minimum of ``--repeat`` rounds, the set-ups interleaved in every round
  (the load drifts), after a warm-up; "guidance only": 1 + (guidance - truth's guidance) /
  truth's total, the ratio with truth's integration time for every set-up (the integration
  is the same computation for all; its minimum still scatters by a few % between set-ups).  ``--long 60``: the same table on the reference drive
  tiled to 60 s (each tile shifted along x and in the spin angles, as bench_invert_stream.py;
  sensors generated from the tiled truth); ``--cost-only``: only these tables (seconds).

    .venv/bin/python benchmarks/bench_sensors.py [--duration 10] [--setups truth,ins,imu,wheels]
                                                 [--drives DIR] [--seed 0] [--repeat 3]
                                                 [--no-study] [--json out/bench_sensors.json]
                                                 [--cost-only] [--long 60]

``--drives DIR``: another set of drives ``DIR/ref``, ``DIR/var1..3`` (e.g. ``roadcalc measure
-o DIR/var1 --vehicle var1 --seed 7``), to check that a change is not tuned to the shipped road.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from roadcalc_ros.core.method.coupled import simulate_coupled, surrogate_start  # noqa: E402
from roadcalc_ros.core.method import estimate as E  # noqa: E402
from roadcalc_ros.core.metrics import band_error, band_filter, correlation, rms_error  # noqa
from roadcalc_ros.core.models import sensors as S  # noqa: E402
from roadcalc_ros.core.method.step1 import Guide, Step1Stream, state_from_truth  # noqa: E402
from roadcalc_ros.core.study.invariance import StudyDrive, run_study  # noqa: E402
from roadcalc_ros.core.method.twostep import TwoStepConfig, two_step, WHEELS  # noqa: E402
from roadcalc_ros.core.models.vehicle import VehicleModel  # noqa: E402
from roadcalc_ros.io.bags import read_drive  # noqa: E402
from roadcalc_ros.io.config import load_surrogate, load_vehicle  # noqa: E402
from roadcalc_ros.io.truth import read_truth  # noqa: E402

BAGS = {"ref": "ref_isoC_50kmh_10s", "var1": "var1_isoC_50kmh_10s",
        "var2": "var2_isoC_50kmh_10s", "var3": "var3_isoC_50kmh_10s"}


def load(n, where=None):
    drives, truths = {}, {}
    for name, bag in BAGS.items():
        path = REPO / "bags" / bag if where is None else pathlib.Path(where) / name
        d = read_drive(path)
        t, tr = read_truth(path, parts=["chassis", "state", "drive_torque", "road"])
        truths[name] = (t[:n], tr)
        drives[name] = StudyDrive(
            name=name, t=t[:n], wrench=d.wrench_array()[:, :n],
            chassis_pose=tr.chassis_pose[:n], chassis_velocity=tr.chassis_velocity[:n],
            spindle_pos=tr.spindle_pos[:, :n], spindle_vel=tr.spindle_vel[:, :n],
            drive_torque=np.sum(tr.drive_torque[:, :n], axis=0),
            road_height=tr.road_height[:, :n], target_speed=50.0 / 3.6)
    return drives, truths


def run_step1(model, h, x0, guide, w):
    s = Step1Stream(model, h, x0, guide=guide, t0=0.0)
    parts = [s.push(w), s.finish()]
    return [np.concatenate([p[i] for p in parts], axis=1) for i in (1, 2, 3)]


def tiled_drive(ref, tr, seconds):
    """The reference drive's loads and truth (t, wrench, chassis pose / velocity /
    acceleration, spindle pos / vel, drive torques) tiled to ``seconds``, each tile shifted
    along x and in the spindle ry angles so that the path and the wheel spin go on (as
    bench_invert_stream.py; the other channels jump a little at the seams: a benchmark drive)."""
    n0 = ref.t.size
    h = ref.sample_period
    n = int(round(seconds / h)) + 1
    k = -(-n // n0)
    cp, cv = tr.chassis_pose[:n0], tr.chassis_velocity[:n0]
    sp = tr.spindle_pos[:, :n0]
    dx = cp[-1, 0] - cp[0, 0] + cv[-1, 0] * h
    dry = sp[:, -1, 4] - sp[:, 0, 4] + tr.spindle_vel[:, n0 - 1, 4] * h

    def tile(a, axis=0, shift=None):
        a = np.asarray(a)
        parts = []
        for i in range(k):
            b = np.array(a, copy=True)
            if shift is not None:
                shift(b, i)
            parts.append(b)
        return np.concatenate(parts, axis=axis).take(np.arange(n), axis=axis)

    def sx(b, i):
        b[..., 0] += i * dx

    def ssp(b, i):
        b[..., 0] += i * dx
        b[:, :, 4] += i * dry[:, None]

    return {"t": np.arange(n) * h + ref.t[0], "wrench": tile(ref.wrench, 1),
            "chassis_pose": tile(cp, 0, sx), "chassis_velocity": tile(cv),
            "chassis_acceleration": tile(tr.chassis_acceleration[:n0]),
            "spindle_pos": tile(sp, 1, ssp), "spindle_vel": tile(tr.spindle_vel[:, :n0], 1),
            "drive_torque": tile(tr.drive_torque[:, :n0], 1)}


@contextlib.contextmanager
def _timed(acc, owner, name, part):
    """While active, ``owner.name`` adds its CPU time to ``acc[part]``."""
    f0 = getattr(owner, name)

    def f(*args, **kw):
        t0 = time.process_time()
        try:
            return f0(*args, **kw)
        finally:
            acc[part] = acc.get(part, 0.0) + time.process_time() - t0
    setattr(owner, name, f)
    try:
        yield
    finally:
        setattr(owner, name, f0)


def cost_table(d, veh, setups, repeat, est_cfg=None, seed=0):
    """Step 1's CPU cost per set-up on drive ``d`` (dict of :func:`tiled_drive`'s arrays):
    truth (state_from_truth + step 1) and the sensor set-ups (guidance_from_sensors + step 1)
    and the parts of the guidance's cost, timed inside the same call; every part the minimum
    over ``repeat`` rounds, the set-ups interleaved in each round (the machine's load drifts).
    Returns {setup: {part: seconds}}."""
    t, w = d["t"], d["wrench"]
    h = (t[-1] - t[0]) / (t.size - 1)
    rec = S.simulate_sensors(t, d["chassis_pose"], d["chassis_velocity"],
                             d["chassis_acceleration"], d["spindle_pos"], d["spindle_vel"],
                             d["drive_torque"], vehicle=veh, seed=seed)
    out = {s: {} for s in setups}

    def keep(s, part, sec):
        out[s][part] = min(out[s].get(part, math.inf), sec)

    for _ in range(max(1, repeat)):
        for setup in setups:
            if setup == "truth":
                t0 = time.process_time()
                model = VehicleModel(veh, target_speed=50.0 / 3.6)
                x0 = state_from_truth(model, d["chassis_pose"][0], d["chassis_velocity"][0],
                                      d["spindle_pos"][:, 0], d["spindle_vel"][:, 0],
                                      float(np.sum(d["drive_torque"][:, 0])))
                guide = Guide(reference=d["chassis_pose"],
                              spin_reference=d["spindle_pos"][:, :, 4].T)
                keep(setup, "guidance", time.process_time() - t0)
            else:
                # its parts timed inside the same call: the estimator stream (push, finish),
                # the quasi-static start solve, the start-state fit (the rest: the target-speed
                # fit, the accelerometer-bias check, checks and set-up)
                parts = {}
                with _timed(parts, E.SensorGuideStream, "push", "estimator"), \
                        _timed(parts, E.SensorGuideStream, "finish", "estimator"), \
                        _timed(parts, E, "_quasi_static", "start_solve"), \
                        _timed(parts, E, "fit_start_state", "start_fit"):
                    t0 = time.process_time()
                    guide, info = E.guidance_from_sensors(rec, t, w, veh, setup, config=est_cfg)
                    keep(setup, "guidance", time.process_time() - t0)
                for k_, v_ in parts.items():
                    keep(setup, k_, v_)
                model, x0 = info["model"], info["x0"]
            t0 = time.process_time()
            run_step1(model, h, x0, guide, w)
            keep(setup, "integration", time.process_time() - t0)
    for r in out.values():
        r.setdefault("estimator", 0.0)
        r.setdefault("start_solve", 0.0)
        r.setdefault("start_fit", 0.0)
        r["rest"] = max(0.0, r["guidance"] - r["estimator"] - r["start_solve"] - r["start_fit"])
        r["total"] = r["guidance"] + r["integration"]
    return out


def print_cost(cost, label, repeat):
    tr = cost.get("truth", {}).get("total")
    print(f"\nstep-1 cost side by side, {label} (issue 9: with sensors at most 1.2x step 1 "
          f"guided by truth); CPU process time [ms], each part the minimum of {repeat} rounds, "
          f"set-ups interleaved; ROADCALC_KERNELS={os.environ.get('ROADCALC_KERNELS', 'compiled')}"
          f"\n")
    # last column: the guidance's cost beyond truth's over truth's total, i.e. the ratio with
    # truth's integration for every set-up (the integration is the same computation; its
    # rounds scatter by a few % on a shared machine, which the x truth column carries)
    print("| set-up | estimator | start solve | start fit | rest of the guidance | "
          "integration | total | x truth | guidance only |")
    print("|---|---|---|---|---|---|---|---|---|")
    g_tr = cost.get("truth", {}).get("guidance")
    for s_, r in cost.items():
        ms = {k: 1e3 * v for k, v in r.items()}
        ratio = f"{r['total'] / tr:.2f}x" if tr else "-"
        gonly = f"{1.0 + (r['guidance'] - g_tr) / tr:.3f}x" if tr else "-"
        print(f"| {s_} | {ms['estimator']:.1f} | {ms['start_solve']:.1f} | "
              f"{ms['start_fit']:.1f} | {ms['rest']:.1f} | {ms['integration']:.1f} | "
              f"{ms['total']:.1f} | {ratio} | {gonly} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of the drives")
    ap.add_argument("--setups", default="truth,ins,imu,wheels")
    ap.add_argument("--no-study", action="store_true", help="skip the invariance study")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the figures as JSON")
    ap.add_argument("--drives", help="directory with the drives ref, var1, var2, var3 (e.g. "
                    "made by roadcalc measure --vehicle NAME --seed N; default: the shipped "
                    "bags)")
    ap.add_argument("--no-start-fit", action="store_true",
                    help="quasi-static start state (estimator config start_fit: 0), for comparison")
    ap.add_argument("--estimator", default=None,
                    help="estimator settings as JSON, e.g. '{\"imu\": {\"heave_cutoff\": 0.05}}' "
                         "(core.method.estimate.ESTIMATOR_DEFAULTS)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed runs of step 1 and of the estimator (the minimum is printed)")
    ap.add_argument("--cost-only", action="store_true",
                    help="only the step-1 cost tables (no accuracy rows, no study)")
    ap.add_argument("--long", type=float, default=0.0,
                    help="also the cost table on the reference drive tiled to this many seconds "
                         "(e.g. 60)")
    a = ap.parse_args(argv)
    setups = a.setups.split(",")
    est_cfg = json.loads(a.estimator) if a.estimator else {}
    if a.no_start_fit:
        est_cfg["start_fit"] = 0
    est_cfg = est_cfg or None
    n = int(round(a.duration * 1000)) + 1
    drives, truths = load(n, a.drives)
    ref = drives["ref"]
    t, w, h = ref.t, ref.wrench, ref.sample_period
    tr = truths["ref"][1]
    vehicles = {k: load_vehicle(k) for k in BAGS}
    veh = vehicles["ref"]
    sur = dict(load_surrogate())
    sur.pop("_source", None)
    rec = S.simulate_sensors(t, tr.chassis_pose[:n], tr.chassis_velocity[:n],
                             tr.chassis_acceleration[:n], tr.spindle_pos[:, :n],
                             tr.spindle_vel[:, :n], tr.drive_torque[:, :n], vehicle=veh,
                             seed=a.seed)
    sp_true, sa_true = tr.spindle_pos[:, :n], tr.spindle_acc[:, :n]
    road = tr.road_height[:, :n]
    k05 = int(round(0.5 / h))
    rows = {}
    study_truth = None
    # warm-up (kernels loaded, caches filled) before anything is timed
    m0 = VehicleModel(veh, target_speed=50.0 / 3.6)
    run_step1(m0, h, m0.initial_state(50.0 / 3.6, w[:, 0]),
              Guide(reference=ref.chassis_pose[:200]), w[:, :200])
    for setup in setups:       # (every kernel loaded before anything is timed)
        if setup != "truth":
            E.guidance_from_sensors(rec, t[:2000], w[:, :2000], veh, setup, config=est_cfg)
    cost = cost_table(tiled_drive(ref, tr, a.duration), veh, setups, a.repeat, est_cfg, a.seed)
    cost_long = None
    if a.long > 0:
        cost_long = cost_table(tiled_drive(ref, tr, a.long), veh, setups, a.repeat, est_cfg,
                               a.seed)
    if a.cost_only:
        print_cost(cost, f"reference drive {a.duration:g} s", a.repeat)
        if cost_long is not None:
            print_cost(cost_long, f"reference drive tiled to {a.long:g} s", a.repeat)
        return 0
    for setup in setups:
        row = {}
        wall0 = time.perf_counter()
        if setup == "truth":
            model = VehicleModel(veh, target_speed=50.0 / 3.6)
            x0 = state_from_truth(model, ref.chassis_pose[0], ref.chassis_velocity[0],
                                  ref.spindle_pos[:, 0], ref.spindle_vel[:, 0],
                                  ref.drive_torque[0])
            guide = Guide(reference=ref.chassis_pose, spin_reference=ref.spindle_pos[:, :, 4].T)
            study_ref, gkw = ref, {}
        else:
            guide, info = E.guidance_from_sensors(rec, t, w, veh, setup, config=est_cfg)
            model, x0, gkw = info["model"], info["x0"], info["guide_kwargs"]
            r1 = E.step1_reference(info, t, truth_spindle_pos=ref.spindle_pos)
            study_ref = StudyDrive(name="ref", t=t, wrench=w, chassis_pose=r1.chassis_pose,
                                   chassis_velocity=r1.chassis_velocity,
                                   spindle_pos=r1.spindle_pos, spindle_vel=r1.spindle_vel,
                                   drive_torque=r1.drive_torque, road_height=ref.road_height,
                                   target_speed=r1.target_speed)
            row["target_speed_kmh"] = info["target_speed"] * 3.6
        pos, vel, acc = run_step1(model, h, x0, guide, w)
        row["cost"] = cost[setup]
        row["z_band"] = float(band_error(sp_true[:, :, 2], pos[:, :, 2], h, skip=1.5).mean())
        row["xacc_band"] = float(band_error(sa_true[:, :, 0], acc[:, :, 0], h, (2.0, 50.0),
                                            skip=1.5).mean())
        row["ryacc_band"] = float(band_error(sa_true[:, :, 4], acc[:, :, 4], h, (2.0, 50.0),
                                             skip=1.5).mean())
        # step 2 and Theorem 2 through system AB with the same guidance
        cfg = TwoStepConfig(vehicle=veh, surrogate=sur, target_speed=model.target_speed)
        r2 = two_step(cfg, t, w, states=(pos, vel, acc))
        uz = r2.u[:, k05:, 2]
        rz = road[:, k05:]
        row["uz_corr_raw"] = float(np.mean([correlation(rz[j] - rz[j].mean(),
                                                        uz[j] - uz[j].mean())
                                            for j in range(4)]))
        row["uz_corr_band"] = float(np.mean([correlation(band_filter(rz[j], h),
                                                         band_filter(uz[j], h))
                                             for j in range(4)]))
        qb0, vb0 = surrogate_start(cfg.surrogate_model, pos[:, 0], vel[:, 0], acc[:, 0],
                                   wrench0=w[:, 0])
        ab = simulate_coupled(model, cfg.surrogate_model, t, r2.u, x0, qb0, vb0, guide=guide)
        row["thm2_Fz"] = max(rms_error(w[j, :, 2], ab.wrench[j, :, 2]) for j in range(4))
        row["thm2_Fx"] = max(rms_error(w[j, :, 0], ab.wrench[j, :, 0]) for j in range(4))
        if not a.no_study:
            ds = dict(drives)
            ds["ref"] = study_ref
            st = run_study(ds, vehicles, {"diagonal": sur}, guide=gkw)
            m = st.metrics["diagonal"]
            vr = np.array([[m[v]["virtual_road"][wh]["Fz"]["rms_error"] for wh in WHEELS]
                           for v in ("var1", "var2", "var3")])
            bl = np.array([[m[v]["baseline"][wh]["Fz"]["rms_error"] for wh in WHEELS]
                           for v in ("var1", "var2", "var3")])
            row["var_Fz_mean"], row["var_Fz_max"] = float(vr.mean()), float(vr.max())
            row["pairs_won"] = int(np.sum(vr < bl))
            row["baseline_Fz_mean"] = float(bl.mean())
            if setup == "truth":
                study_truth = vr
            if study_truth is not None:
                row["worst_ratio_to_truth"] = float(np.max(vr / study_truth))
            row["_var_Fz"] = vr.tolist()
        row["wall_s"] = time.perf_counter() - wall0
        rows[setup] = row
        print(f"[{setup}] done in {row['wall_s']:.1f} s", file=sys.stderr, flush=True)
    tr1 = cost.get("truth", {}).get("total")
    print(f"\n{'reference drive' if a.drives is None else a.drives + '/ref'}, {a.duration:g} s; "
          f"sensors from its truth (seed {a.seed}, config/sensors.yaml); band errors after "
          f"1.5 s; diagonal surrogate\n")
    print("| set-up | z 0.5-50 Hz | x acc 2-50 Hz | ry acc 2-50 Hz | u_z r raw / band | "
          "Thm 2 Fz / Fx | var1-3 Fz mean / max | worst ratio to truth | pairs won | "
          "step 1 with its guidance, CPU [s] (x truth) | target speed |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for s, r in rows.items():
        c_ = r["cost"]["total"]
        ratio = f" ({c_ / tr1:.2f}x)" if tr1 else ""
        study = (f"{100 * r['var_Fz_mean']:.2f} / {100 * r['var_Fz_max']:.2f} %"
                 if "var_Fz_mean" in r else "-")
        worst = f"{r['worst_ratio_to_truth']:.2f}" if "worst_ratio_to_truth" in r and \
            s != "truth" else "-"
        won = f"{r['pairs_won']}/12" if "pairs_won" in r else "-"
        vt = f"{r['target_speed_kmh']:.3f} km/h" if "target_speed_kmh" in r else "50 (truth)"
        print(f"| {s} | {100 * r['z_band']:.2f} % | {100 * r['xacc_band']:.2f} % | "
              f"{100 * r['ryacc_band']:.2f} % | {r['uz_corr_raw']:.3f} / "
              f"{r['uz_corr_band']:.3f} | {r['thm2_Fz']:.1e} / {r['thm2_Fx']:.1e} | {study} | "
              f"{worst} | {won} | {c_:.3f}{ratio} | {vt} |")
    print_cost(cost, f"reference drive {a.duration:g} s", a.repeat)
    if cost_long is not None:
        print_cost(cost_long, f"reference drive tiled to {a.long:g} s", a.repeat)
    if rows and "baseline_Fz_mean" in next(iter(rows.values())):
        print(f"\nbaseline (reference loads reused): mean Fz error "
              f"{100 * next(iter(rows.values()))['baseline_Fz_mean']:.2f} %")
    if a.json:
        pathlib.Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(a.json).write_text(json.dumps({"rows": rows, "cost": cost,
                                                    "cost_long": cost_long}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
