"""Six channels, three surrogates (issue 13): per channel the number of wheel-variant pairs where
the virtual road beats the baseline (the reference's loads reused), by RMS error and by damage
ratio, for the diagonal (config/surrogate.yaml), nonlinear (config/surrogate_nl.yaml) and contact
(config/surrogate_contact.yaml) surrogates, on var1-var3 and var4-var7 (dampers +50 %, unsprung
mass +25 %, anti-roll bars x2.5, CG 0.15 m back / 50:50 loads).

The drives are virtual measurements computed in memory with the road, speed and measurement chain
of the shipped drives (``roadcalc study --measure``); the study is core.study.invariance.run_study.

With ``--sweep DIR``: the invariance score instead (core/study/sweep.py, as ``roadcalc study --sweep``): sweeps of spring rate,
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
    print("pairs won (RMS / damage (+ tied within the resolution)) | mean RMS error diagonal / nonlinear / contact / baseline | "
          "damage ratio contact / baseline")
    for ch in CHANNELS:
        won = "  ".join(f"{tab[s][ch]['rms_wins']:2d}/{tab[s][ch]['damage_wins']:2d}"
                        f"(+{tab[s][ch]['damage_ties']})" for s in sur)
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
    """The invariance score: what ``roadcalc study --sweep`` writes (cli/study.py write_sweep)."""
    from roadcalc_ros.cli.study import write_sweep
    from roadcalc_ros.core.study import sweep as sw

    out = Path(args.sweep)
    ref = load_vehicle("ref")
    names = [x for x in args.sweeps.split(",") if x]
    vehicles = {"ref": ref, **sw.sweep_variants(ref, names)}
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
    t0 = time.perf_counter()
    files = write_sweep(res, names, ref, out)
    print((out / "sweep.md").read_text())
    print(f"wrote {', '.join(files)} to {out}; measurements {t_meas:.0f} s, study {t_study:.0f} s, "
          f"rig estimates and plots {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
