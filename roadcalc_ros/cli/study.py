"""``roadcalc study -o DIR``: the paper's invariance study (SS 3.2-3.3) with table and figures.

From the shipped virtual measurements ``bags/ref_*``, ``bags/var1_*``, ``var2_*``, ``var3_*`` (or,
with ``--measure``, new ones computed in memory with the road and speed of
``scripts/make_drives.sh``): inversion of the reference drive (two-step), system AB of each
variant with the reference's profiles, comparison with the variants' measurements and with the
baseline (the reference's loads reused), for the linear surrogate (``config/surrogate.yaml``)
and the nonlinear one (``config/surrogate_nl.yaml``). Writes ``DIR/report.md``,
``DIR/metrics.json`` and PNG figures (:mod:`roadcalc_ros.core.study.figures`).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from roadcalc_ros.cli.common import UsageError

#: road of the shipped drives (scripts/make_drives.sh)
STUDY_ROAD = ("iso8608:C+cleat@35:0.01x0.1,ymin=0+pothole@65:0.02x0.4,y=-0.78,w=0.5"
              "+belgian@95:15")
STUDY_SPEED_KMH = 50.0
VEHICLES = ("ref", "var1", "var2", "var3")


def register(sub) -> None:
    p = sub.add_parser("study", help="invariance study: reference inversion, variants driven by "
                       "the virtual road vs baseline, report.md, metrics.json, figures")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--bags", default=None, metavar="DIR",
                   help="directory with the drives ref_*, var1_*, var2_*, var3_* (default: the "
                        "package's bags/)")
    p.add_argument("--measure", action="store_true",
                   help="compute the virtual measurements instead of reading the bags "
                        f"(road {STUDY_ROAD}, {STUDY_SPEED_KMH:g} km/h, seed 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of the drives used (default: all of the bags; 10 s with "
                        "--measure)")
    p.add_argument("--skip", type=float, default=0.5, metavar="S",
                   help="start transient excluded from the metrics [s] (default 0.5)")
    p.add_argument("--align", choices=("position", "time"), default="position",
                   help="compare the variants at the reference's wheel positions (default) or "
                        "sample by sample")
    p.add_argument("--substeps", type=int, default=1,
                   help="RK4 steps per sample of system AB (default 1)")
    p.add_argument("-k", type=float, default=5.0, help="Basquin exponent (default 5)")
    p.add_argument("--surrogate", default=None, metavar="FILE",
                   help="linear surrogate YAML (default config/surrogate.yaml)")
    p.add_argument("--surrogate-nl", default=None, metavar="FILE",
                   help="nonlinear surrogate YAML (default config/surrogate_nl.yaml; any "
                        "surrogate model, by the file's model: key)")
    p.add_argument("--surrogate-contact", default=None, metavar="FILE",
                   help="contact surrogate YAML (model: contact; default "
                        "config/surrogate_contact.yaml, the output of roadcalc fit-surrogate)")
    p.add_argument("--no-contact", action="store_true",
                   help="study the diagonal and nonlinear surrogates only")
    p.add_argument("--vehicles", default=",".join(VEHICLES), metavar="LIST",
                   help="reference and variants, comma-separated names of config/vehicles "
                        f"(default {','.join(VEHICLES)}; the first must be ref; variants "
                        "without a shipped bag (var4-var7) need --measure)")
    p.set_defaults(func=run)


def _say(line):
    print(line, file=sys.stderr, flush=True)


def _find_bag(folder: Path, vehicle: str) -> Path:
    cands = sorted(p for p in folder.glob(f"{vehicle}_*") if (p / "metadata.yaml").is_file())
    if not cands:
        raise UsageError(f"{folder}: no drive {vehicle}_* (a rosbag2 directory); use --measure "
                         "to compute one")
    return cands[0]


def drive_from_bag(path, name, duration=None):
    """:class:`~roadcalc_ros.core.study.invariance.StudyDrive` from a virtual-measurement bag."""
    import numpy as np

    from roadcalc_ros.core.study.invariance import StudyDrive
    from roadcalc_ros.io.bags import BagError, read_drive
    from roadcalc_ros.io.truth import read_truth

    drive = read_drive(path)
    t_truth, truth = read_truth(path, parts=["chassis", "state", "drive_torque", "road"])
    if t_truth.shape != drive.t.shape or np.abs(t_truth - drive.t).max() > 1e-9:
        raise BagError(f"{path}: truth stamps differ from the wrench stamps")
    info = truth.info or {}
    speed = info.get("speed_kmh")
    n = drive.n
    if duration is not None:
        n = min(n, int(round(duration / drive.sample_period)) + 1)
    sl = slice(0, n)
    return StudyDrive(
        name=name, t=drive.t[sl], wrench=drive.wrench_array()[:, sl],
        chassis_pose=truth.chassis_pose[sl], chassis_velocity=truth.chassis_velocity[sl],
        spindle_pos=truth.spindle_pos[:, sl], spindle_vel=truth.spindle_vel[:, sl],
        drive_torque=np.sum(truth.drive_torque, axis=0)[sl],
        road_height=truth.road_point[:, sl, 2],
        target_speed=None if speed is None else float(speed) / 3.6)


def _measure(vehicles, duration):
    from roadcalc_ros.core.virtual.measure import virtual_measurement
    from roadcalc_ros.core.models.road import parse_road_spec
    from roadcalc_ros.core.study.invariance import StudyDrive
    from roadcalc_ros.io.config import load_config_file

    from roadcalc_ros.cli.measure import DEFAULT_ANTIALIAS_FRACTION, DEFAULT_SUBSTEPS

    road = parse_road_spec(STUDY_ROAD, seed=0)
    tire = load_config_file("tire.yaml")
    rate = 1000.0
    out = {}
    for name, veh in vehicles.items():
        t0 = time.perf_counter()
        # the measurement chain of `roadcalc measure` / scripts/make_drives.sh (RK4 substeps,
        # anti-alias filter at 0.15 x rate)
        res = virtual_measurement(veh, tire, road, speed_kmh=STUDY_SPEED_KMH, duration=duration,
                                  rate=rate, substeps=DEFAULT_SUBSTEPS,
                                  antialias=DEFAULT_ANTIALIAS_FRACTION * rate)
        _say(f"virtual measurement {name}: {duration:g} s in {time.perf_counter() - t0:.1f} s")
        out[name] = StudyDrive.from_measurement(name, res)
    return out


def write_study(result, out_dir) -> list:
    """report.md, metrics.json and the figures of a StudyResult into out_dir; returns names."""
    from roadcalc_ros.core.study.figures import study_figures
    from roadcalc_ros.core.study.invariance import metrics_json, report_markdown

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = study_figures(result, out)
    (out / "report.md").write_text(report_markdown(result, figs))
    with open(out / "metrics.json", "w") as fh:
        json.dump(metrics_json(result), fh, indent=1, allow_nan=False)
    return ["report.md", "metrics.json", *figs]


def run(args) -> int:
    from roadcalc_ros.core.study.invariance import run_study
    from roadcalc_ros.io.config import config_dir, load_surrogate, load_vehicle, load_yaml

    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration: must be > 0, got {args.duration}")
    if args.substeps < 1:
        raise UsageError(f"--substeps: must be >= 1, got {args.substeps}")
    t_start = time.perf_counter()
    names = [v.strip() for v in str(args.vehicles).split(",") if v.strip()]
    if not names or names[0] != "ref" or len(set(names)) != len(names) or len(names) < 2:
        raise UsageError(f"--vehicles: expected ref followed by distinct variants, got "
                         f"{args.vehicles!r}")
    vehicles = {v: load_vehicle(v) for v in names}
    lin = load_surrogate(args.surrogate)
    nl = load_yaml(args.surrogate_nl or (config_dir() / "surrogate_nl.yaml"))
    for d in (lin, nl):
        d.pop("_source", None)
    sur = {"linear": lin, "nonlinear": nl}
    paths = {"linear": args.surrogate or "config/surrogate.yaml",
             "nonlinear": args.surrogate_nl or "config/surrogate_nl.yaml"}
    if not args.no_contact:
        ct = load_yaml(args.surrogate_contact or (config_dir() / "surrogate_contact.yaml"))
        ct.pop("_source", None)
        sur["contact"] = ct
        paths["contact"] = args.surrogate_contact or "config/surrogate_contact.yaml"
    from roadcalc_ros.core.models.surrogates import from_config
    for label, d in sur.items():
        try:
            from_config(d)                      # any registered model (its model: key)
        except ValueError as exc:
            raise UsageError(f"{paths[label]}: {exc}") from None
    if args.measure:
        drives = _measure(vehicles, args.duration or 10.0)
    else:
        folder = Path(args.bags) if args.bags else Path(__file__).resolve().parents[2] / "bags"
        if not folder.is_dir():
            raise UsageError(f"{folder}: no such directory (give --bags DIR or --measure)")
        drives = {}
        for v in names:
            p = _find_bag(folder, v)
            _say(f"reading {p} ...")
            drives[v] = drive_from_bag(p, v, args.duration)
    result = run_study(drives, vehicles, sur, skip=args.skip,
                       k=args.k, coupled_substeps=args.substeps, align=args.align, progress=_say)
    names = write_study(result, args.output)
    _say(f"wrote {', '.join(names)} to {args.output} ({time.perf_counter() - t_start:.0f} s)")
    return 0
