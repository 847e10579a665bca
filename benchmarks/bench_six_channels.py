"""Six channels, three surrogates (issue 13): per channel the number of wheel-variant pairs where
the virtual road beats the baseline (the reference's loads reused), by RMS error and by damage
ratio, for the diagonal (config/surrogate.yaml), nonlinear (config/surrogate_nl.yaml) and contact
(config/surrogate_contact.yaml) surrogates, on var1-var3 and var4-var7 (dampers +50 %, unsprung
mass +25 %, anti-roll bars x2.5, CG 0.15 m back / 50:50 loads).

The drives are virtual measurements computed in memory with the road, speed and measurement chain
of the shipped drives (``roadcalc study --measure``); the study is core.study.invariance.run_study.

With ``--sweep DIR``: the invariance score instead (core/sweep.py): sweeps of spring rate,
chassis mass and unsprung mass, measured (study per step) and estimated from the profiles and the
surrogate on the tire rig; prints the score (parameter range within which the virtual road beats
the baseline, per surrogate and channel) and writes ``DIR/invariance_<sweep>.png`` and
``DIR/sweep.json``.

Run: .venv/bin/python benchmarks/bench_six_channels.py [--duration S] [--variants var1,...]
     [--json FILE] [--sweep DIR [--sweeps spring,mass,unsprung]]
"""
import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from roadcalc_ros.cli.study import _measure  # noqa: E402
from roadcalc_ros.core.study.invariance import CHANNELS, metrics_json, run_study, six_channels  # noqa: E402
from roadcalc_ros.io.config import load_config_file, load_surrogate, load_vehicle  # noqa: E402

import numpy as np  # noqa: E402

WHEELS = ("fl", "fr", "rl", "rr")

VARIANTS = ("var1", "var2", "var3", "var4", "var5", "var6", "var7")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--skip", type=float, default=1.0,
                    help="start transient of the variants' system AB excluded [s] (default 1)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--sweep", default=None, metavar="DIR")
    ap.add_argument("--sweeps", default="spring,mass,unsprung")
    ap.add_argument("--surrogates", default="diagonal,nonlinear,contact")
    args = ap.parse_args()
    if args.sweep:
        return sweep_main(args)
    names = ["ref"] + [v for v in args.variants.split(",") if v]
    vehicles = {v: load_vehicle(v) for v in names}
    t0 = time.perf_counter()
    drives = _measure(vehicles, args.duration)
    t_meas = time.perf_counter() - t0
    sur = {"diagonal": dict(load_surrogate(None)),
           "nonlinear": load_config_file("surrogate_nl.yaml"),
           "contact": load_config_file("surrogate_contact.yaml")}
    for c in sur.values():
        c.pop("_source", None)
    t0 = time.perf_counter()
    res = run_study(drives, vehicles, sur, skip=args.skip, coupled_substeps=1,
                    progress=lambda s: print(s, file=sys.stderr, flush=True))
    t_study = time.perf_counter() - t0
    tab = six_channels(res)
    n = tab["diagonal"]["Fz"]["pairs"]
    print(f"{args.duration:g} s drives, variants {', '.join(names[1:])} ({n} wheel-variant pairs); "
          f"measurements {t_meas:.0f} s, study {t_study:.0f} s")
    print("pairs won (RMS / damage) | mean RMS error diagonal / nonlinear / contact / baseline | "
          "damage ratio contact / baseline")
    for ch in CHANNELS:
        won = "  ".join(f"{tab[s][ch]['rms_wins']:2d}/{tab[s][ch]['damage_wins']:2d}" for s in sur)
        rms = " / ".join(f"{tab[s][ch]['rms_vr']:.3f}" for s in sur)
        print(f"{ch}: {won} | {rms} / {tab['diagonal'][ch]['rms_bl']:.3f} | "
              "{:.2f}-{:.2f} / {:.2f}-{:.2f}".format(*tab["contact"][ch]["damage_vr"],
                                                     *tab["contact"][ch]["damage_bl"]))
    for s in sur:
        e = max(res.metrics[s]["ref"]["virtual_road"][w][c]["rms_error"]
                for w in ("fl", "fr", "rl", "rr") for c in ("Fx", "Fy", "Fz"))
        print(f"reference car in AB (unguided), {s}: largest force RMS error {e:.1e}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(metrics_json(res), fh, indent=1)


def sweep_main(args):
    from roadcalc_ros.cli.study import STUDY_ROAD
    from roadcalc_ros.core.study import sweep as sw
    from roadcalc_ros.core.models.road import parse_road_spec

    out = Path(args.sweep)
    out.mkdir(parents=True, exist_ok=True)
    ref = load_vehicle("ref")
    names = [x for x in args.sweeps.split(",") if x]
    vehicles = {"ref": ref}
    for name in names:
        for v in sw.SWEEPS[name][3]:
            veh = sw.sweep_vehicle(ref, name, v)
            vehicles[veh["name"]] = veh
    t0 = time.perf_counter()
    drives = _measure(vehicles, args.duration)
    t_meas = time.perf_counter() - t0
    allsur = {"diagonal": dict(load_surrogate(None)),
              "nonlinear": load_config_file("surrogate_nl.yaml"),
              "contact": load_config_file("surrogate_contact.yaml")}
    sur = {k: allsur[k] for k in args.surrogates.split(",")}
    for c in sur.values():
        c.pop("_source", None)
    t0 = time.perf_counter()
    res = run_study(drives, vehicles, sur, skip=args.skip, coupled_substeps=1,
                    progress=lambda s: print(s, file=sys.stderr, flush=True))
    t_study = time.perf_counter() - t0
    from roadcalc_ros.cli.measure import DEFAULT_ANTIALIAS_FRACTION
    from roadcalc_ros.core.method.coupled import _spindle_pos_vel
    from roadcalc_ros.core.models.vehicle import VehicleModel

    tire = load_config_file("tire.yaml")
    road = parse_road_spec(STUDY_ROAD, seed=0)
    # the rig: the measurement's tracks (the static car's wheel y) and its anti-alias chain
    vm = VehicleModel(ref, target_speed=50.0 / 3.6)
    y0 = _spindle_pos_vel(vm.initial_state(0.8 * 50.0 / 3.6))[0][:, 1]
    from roadcalc_ros.core.virtual.measure import antialias_filter
    rate = 1.0 / res.info["sample_period"]
    fir, _ = antialias_filter(DEFAULT_ANTIALIAS_FRACTION * rate, 4 * rate, rate=rate)
    i0, i1 = res.info["metric_samples"]
    t0 = time.perf_counter()
    report = {"duration": args.duration, "sweeps": {}}
    n_right = {s: 0 for s in sur}
    n_all = 0
    n_win = {s: 0 for s in sur}
    for name in names:
        label, unit, ref_value, values = sw.SWEEPS[name]
        vals = sorted((ref_value,) + tuple(values))
        meas = {s: {ch: ([], []) for ch in CHANNELS} for s in sur}
        est = {s: {ch: ([], []) for ch in CHANNELS} for s in sur}
        for v in vals:
            vname = "ref" if v == ref_value else sw.sweep_vehicle(ref, name, v)["name"]
            for s in sur:
                if vname == "ref":
                    e = {ch: (float(np.mean([res.metrics[s]["ref"]["virtual_road"][w][ch]["rms_error"]
                                             for w in WHEELS])), 0.0) for ch in CHANNELS}
                    ee = e
                else:
                    m = res.metrics[s][vname]
                    e = {ch: (float(np.mean([m["virtual_road"][w][ch]["rms_error"] for w in WHEELS])),
                              float(np.mean([m["baseline"][w][ch]["rms_error"] for w in WHEELS])))
                         for ch in CHANNELS}
                    pos, vel = res.motion[s][vname]
                    ee = sw.rig_estimate(tire, road, res.t, res.measured["ref"], pos, vel,
                                         res.simulated[s][vname], i0, i1, y=y0, fir=fir,
                                         road_x=res.motion[s]["ref"][0][:, :, 0])
                    for ch in CHANNELS:
                        n_right[s] += (e[ch][0] < e[ch][1]) == (ee[ch][0] < ee[ch][1])
                        n_win[s] += e[ch][0] < e[ch][1]
                    n_all += 1 if s == list(sur)[0] else 0
                for ch in CHANNELS:
                    meas[s][ch][0].append(e[ch][0]), meas[s][ch][1].append(e[ch][1])
                    est[s][ch][0].append(ee[ch][0]), est[s][ch][1].append(ee[ch][1])
        png = sw.plot_sweep(out / f"invariance_{name}.png", name, vals, meas, est)
        rep = {"values": vals, "measured": meas, "estimated": est, "score": {}}
        print(f"sweep {label} [{unit}] {vals}:")
        for s in sur:
            rep["score"][s] = {}
            cells = []
            for ch in CHANNELS:
                cm = sw.crossing(vals, *meas[s][ch], ref_value)
                ce = sw.crossing(vals, *est[s][ch], ref_value)
                rep["score"][s][ch] = {"measured": cm, "estimated": ce}
                f = lambda c: "..".join("none" if x is None else f"{x:g}" for x in c)  # noqa: E731
                cells.append(f"{ch} {f(cm)} (est. {f(ce)})")
            print(f"  {s}: " + "; ".join(cells))
        report["sweeps"][name] = rep
        print(f"  wrote {png}")
    n_pts = n_all * len(CHANNELS)
    for s in sur:
        print(f"{s}: virtual road beats the baseline at {n_win[s]}/{n_pts} channel-points "
              f"(measured); the rig estimate calls {n_right[s]}/{n_pts} of them right")
    print(f"measurements {t_meas:.0f} s, study {t_study:.0f} s, rig estimates "
          f"{time.perf_counter() - t0:.0f} s")
    with open(out / "sweep.json", "w") as fh:
        json.dump(report, fh, indent=1)


if __name__ == "__main__":
    main()
