"""``roadcalc study -o DIR``: the paper's invariance study (SS 3.2-3.3) with table and figures.

From the shipped virtual measurements ``bags/ref_*``, ``bags/var1_*``, ``var2_*``, ``var3_*`` (or,
with ``--measure``, new ones computed in memory with the road and speed of
``scripts/make_drives.sh``): inversion of the reference drive (two-step), system AB of each
variant with the reference's profiles, comparison with the variants' measurements and with the
baseline (the reference's loads reused), for the linear surrogate (``config/surrogate.yaml``)
and the nonlinear one (``config/surrogate_nl.yaml``). Writes ``DIR/report.md``,
``DIR/metrics.json`` and PNG figures (:mod:`roadcalc_ros.core.study.figures`).

``--sweep``: the invariance score instead (issue 13, :mod:`roadcalc_ros.core.study.sweep`): the
reference and the steps of the ``--sweeps`` (spring rate, chassis mass, unsprung mass) measured
in memory, the study over all of them, per step the measured errors and the rig's estimate
from the profiles and the surrogate; ``DIR/sweep.md``, ``sweep.json``, ``invariance_<sweep>.png``.
"""
from __future__ import annotations

import argparse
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
    p.add_argument("--skip", type=float, default=None, metavar="S",
                   help="start transient excluded from the metrics [s] (default 0.5; 1 with "
                        "--sweep, as benchmarks/bench_six_channels.py)")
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
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing output directory (one a study wrote)")
    p.add_argument("--surrogate-contact", default=None, metavar="FILE",
                   help="contact surrogate YAML (model: contact; default "
                        "config/surrogate_contact.yaml, the output of roadcalc fit-surrogate)")
    p.add_argument("--no-contact", action="store_true",
                   help="study the diagonal and nonlinear surrogates only")
    p.add_argument("--vehicles", default=",".join(VEHICLES), metavar="LIST",
                   help="reference and variants, comma-separated names of config/vehicles "
                        f"(default {','.join(VEHICLES)}; the first must be ref; variants "
                        "without a shipped bag (var4-var7) need --measure)")
    p.add_argument("--sweep", action="store_true",
                   help="invariance score instead: sweeps of vehicle parameters (variants of "
                        "ref measured in memory, 3 s unless --duration), measured and estimated "
                        "from the profiles on the tire rig; DIR/sweep.md, sweep.json, "
                        "invariance_<sweep>.png")
    p.add_argument("--sweeps", default="spring,mass,unsprung", metavar="LIST",
                   help="with --sweep: which sweeps (default spring,mass,unsprung: spring rate "
                        "x0.3-x3, chassis mass +150-+800 kg, unsprung mass x0.5-x2)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="processes: 2 computes the RK4 limits of system AB and draws the figures "
                        "in a second process, 1 everything in this one (default 2 unless the "
                        "1-minute load average is >= CPUs + 1; the same files either way)")
    from roadcalc_ros.cli.invert import add_guide_options
    add_guide_options(p)
    p.add_argument("--sensors", dest="guide", choices=("ins", "imu", "wheels", "truth"),
                   default=argparse.SUPPRESS,
                   help="the same as --guide (issue 9's name)")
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


def sensor_step1(bag, ref, vehicle, guide, args=None):
    """Step 1 of the reference drive ``ref`` (a StudyDrive read from ``bag``) guided by the
    bag's recorded sensors (``--guide``, as roadcalc invert), or None when the truth guides."""
    from types import SimpleNamespace

    from roadcalc_ros.cli.invert import sensor_limits
    from roadcalc_ros.io.guidance import prepare_guidance, run_step1

    drive = SimpleNamespace(t=ref.t, wrench_array=lambda: ref.wrench,
                            sample_period=ref.sample_period)
    g = prepare_guidance(bag, drive, guide, vehicle,
                         limits=None if args is None else sensor_limits(args))
    if not g.from_sensors:
        _say(f"step 1 guided by {'/truth' if g.setup == 'truth' else 'nothing'} of {bag}")
        return None
    _say(f"step 1 guided by the {g.setup} sensors of {bag} (target speed "
         f"{g.target_speed * 3.6:.2f} km/h fitted)")
    pos, vel, acc = run_step1(g.model, ref.sample_period, g.x0, g.guide, ref.t, ref.wrench)
    return {"pos": pos, "vel": vel, "acc": acc, "x0": g.x0, "target_speed": g.target_speed,
            "setup": g.setup}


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


def write_sweep(result, sweeps, ref_vehicle, out_dir) -> list:
    """The invariance score of a study over the sweep variants: ``sweep.md``, ``sweep.json``
    and ``invariance_<sweep>.png`` into out_dir (core.study.sweep); returns the names."""
    import numpy as np

    from roadcalc_ros.cli.measure import DEFAULT_ANTIALIAS_FRACTION
    from roadcalc_ros.core.method.coupled import _spindle_pos_vel
    from roadcalc_ros.core.models.road import parse_road_spec
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.core.study import sweep as sw
    from roadcalc_ros.core.virtual.measure import antialias_filter
    from roadcalc_ros.io.config import load_config_file
    from roadcalc_ros.io.outputs import MARKER

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("roadcalc study --sweep\n")
    # the rig: the measurement's tracks (the static car's wheel y at the start speed of
    # core.virtual.measure) and its anti-alias chain (as _measure records the drives)
    v = STUDY_SPEED_KMH / 3.6
    y0 = _spindle_pos_vel(VehicleModel(ref_vehicle, target_speed=v).initial_state(0.8 * v))[0][:, 1]
    rate = 1.0 / result.info["sample_period"]
    fir, _ = antialias_filter(DEFAULT_ANTIALIAS_FRACTION * rate, 4 * rate, rate=rate)
    t0 = time.perf_counter()
    rep = sw.evaluate_sweeps(result, sweeps, load_config_file("tire.yaml"),
                             parse_road_spec(STUDY_ROAD, seed=0), y=y0, fir=fir, progress=_say)
    _say(f"  rig estimates: {time.perf_counter() - t0:.1f} s")
    files = []
    for name, r in rep["sweeps"].items():
        png = out / f"invariance_{name}.png"
        sw.plot_sweep(png, name, r["values"], r["measured"], r["estimated"])
        files.append(png.name)
    dur = float(result.t[-1] - result.t[0])
    head = [f"# Invariance score: {dur:g} s drives ({STUDY_ROAD}, {STUDY_SPEED_KMH:g} km/h), "
            f"metrics from {result.skip:g} s on", ""]
    (out / "sweep.md").write_text("\n".join(head + sw.sweep_markdown(rep)
                                            + [f"![{n}]({n})" for n in files] + [""]))
    with open(out / "sweep.json", "w") as fh:
        json.dump({"duration": dur, "skip": result.skip, **rep}, fh, indent=1,
                  default=lambda o: float(o) if isinstance(o, np.floating) else str(o))
    return ["sweep.md", "sweep.json", *files]


def write_study(result, out_dir, rendered=None) -> list:
    """report.md, metrics.json and the figures of a StudyResult into out_dir; returns names.
    ``rendered``: the figures' ``[(file name, PNG bytes)]`` drawn elsewhere (core.study.figures)."""
    from roadcalc_ros.core.study.figures import study_figures
    from roadcalc_ros.core.study.invariance import metrics_json, report_markdown

    from roadcalc_ros.io.outputs import MARKER

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("roadcalc study\n")   # a roadcalc output: --overwrite may replace it
    figs = study_figures(result, out, rendered=rendered)
    (out / "report.md").write_text(report_markdown(result, figs))
    with open(out / "metrics.json", "w") as fh:
        json.dump(metrics_json(result), fh, indent=1, allow_nan=False)
    return ["report.md", "metrics.json", *figs]


def _ab_limits_task(pairs):
    """Background task: system AB's RK4 limits (core.method.rates.ab_min_rate) of the
    (vehicle parameters, surrogate) pairs, as rates' cache entries."""
    def task(_inbox):
        from roadcalc_ros.core.method import rates
        for veh, sur in pairs:
            rates.ab_min_rate(veh, sur)
        return dict(rates._AB_CACHE)
    return task


def _figures_task(inverted):
    """Background task: the figures of the reference's inversion from the StudyResult of stage
    "inverted", then each vehicle's loads figure from the front-left loads the parent sends as
    the vehicle's system AB runs are done (stage "vehicle"), in the order of the drives, and
    the metrics of the vehicles it gets all loads of (core.study.invariance.vehicle_metrics).
    Returns ``{"figures": [(name, PNG bytes)], "metrics": {vehicle: metrics}}``."""
    def task(inbox):
        from roadcalc_ros.core.study.figures import force_figure, profile_figures
        from roadcalc_ros.core.study.invariance import vehicle_metrics
        out = profile_figures(inverted)
        metrics = {}
        for _ in inverted.measured:
            part = inbox.get()
            out.append(force_figure(part, part.vehicle, part.index))
            if part.full is not None:
                measured, simulated, h, k = part.full
                metrics[part.vehicle] = vehicle_metrics(part.vehicle, measured, simulated,
                                                        part.surrogates, slice(None), h, k)
        return {"figures": out, "metrics": metrics}
    return task


def _front_left(result, full=False):
    """What core.study.figures.force_figure reads of the StudyResult of stage "vehicle": the
    front-left loads of that vehicle (and of ref), its name and place among the variants; with
    ``full`` also all its loads over the metrics' samples (and ref's measured), for
    core.study.invariance.vehicle_metrics."""
    from types import SimpleNamespace
    v = result.info["vehicle"]
    variants = [x for x in result.measured if x != "ref"]
    keep = ("ref", v)
    whole = None
    if full:
        sl = slice(*result.info["metric_samples"])
        whole = ({x: a[:, sl] for x, a in result.measured.items() if x in keep},
                 {s: {v: d[v][:, sl]} for s, d in result.simulated.items()},
                 result.info["sample_period"], result.info["k"])
    return SimpleNamespace(t=result.t, skip=result.skip, surrogates=result.surrogates,
                           vehicle=v, index=variants.index(v) if v != "ref" else 0,
                           measured={x: a[:1] for x, a in result.measured.items() if x in keep},
                           simulated={s: {x: a[:1] for x, a in d.items() if x == v}
                                      for s, d in result.simulated.items()}, full=whole)


def run(args) -> int:
    from roadcalc_ros.cli.background import cpus, idle_cpus

    if args.jobs is not None and args.jobs not in (1, 2):
        raise UsageError(f"--jobs: expected 1 or 2, got {args.jobs}")
    # default: a second process unless the machine is busy, 1-minute load average >= CPUs + 1
    # (make -l; on 2 CPUs this process's CPU time, the critical path, is ~40 % less, but at
    # load 5-11 the wall was ~10 % longer than with one process)
    parallel = (args.jobs or (2 if cpus() >= 2 and idle_cpus() > -1.0 else 1)) == 2
    background = []
    try:
        return _run(args, parallel, background)
    finally:
        for b in background:            # an error before a result was collected
            b.cancel()


def _run(args, parallel, background) -> int:
    from roadcalc_ros.cli.background import Background, BackgroundFailed
    from roadcalc_ros.core.study.invariance import run_study
    from roadcalc_ros.io.config import config_dir, load_surrogate, load_vehicle, load_yaml

    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration: must be > 0, got {args.duration}")
    if args.substeps < 1:
        raise UsageError(f"--substeps: must be >= 1, got {args.substeps}")
    from roadcalc_ros.io.outputs import AtomicOutput, check_output, config_inputs
    from roadcalc_ros.io.resources import bags_dir

    folder = None
    if not args.measure:
        folder = Path(args.bags) if args.bags else bags_dir()
        if not folder.is_dir():
            raise UsageError(f"{folder}: no such directory (give --bags DIR or --measure)")
    out = check_output(args.output, [folder, *config_inputs(None, args.surrogate, args.surrogate_nl,
                                                            getattr(args, "surrogate_contact", None))],
                       overwrite=args.overwrite)
    t_start = time.perf_counter()
    names = [v.strip() for v in str(args.vehicles).split(",") if v.strip()]
    if not names or names[0] != "ref" or len(set(names)) != len(names) or len(names) < 2:
        raise UsageError(f"--vehicles: expected ref followed by distinct variants, got "
                         f"{args.vehicles!r}")
    if args.sweep:
        from roadcalc_ros.core.study.sweep import SWEEPS
        sweeps = [x.strip() for x in str(args.sweeps).split(",") if x.strip()]
        bad = [x for x in sweeps if x not in SWEEPS]
        if not sweeps or bad:
            raise UsageError(f"--sweeps: unknown sweep {(bad or [''])[0]!r} (expected a "
                             f"comma-separated list of {', '.join(SWEEPS)})")
        if args.guide not in ("auto", "truth"):
            raise UsageError(f"--guide {args.guide}: the sweep's in-memory virtual measurements "
                             "record no sensors (use --guide truth)")
        names = ["ref"]
    vehicles = {v: load_vehicle(v) for v in names}
    if args.skip is None:
        args.skip = 1.0 if args.sweep else 0.5
    if args.sweep:
        from roadcalc_ros.core.study.sweep import sweep_variants
        vehicles.update(sweep_variants(vehicles["ref"], sweeps))
        args.measure = True
        if args.duration is None:
            args.duration = 3.0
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
    limits = None
    if parallel:                        # the RK4 limits of the checks below, meanwhile
        # what the limits need and this process imports later anyway (scipy.optimize for the
        # equilibria: ~0.5-0.9 s) imported before the fork, so that the child does not repeat
        # it: its limits then come before this process needs them (issue 12)
        import scipy.optimize  # noqa: F401

        from roadcalc_ros.core.method import coupled, rates  # noqa: F401
        from roadcalc_ros.core.numerics import stability  # noqa: F401
        limits = Background(_ab_limits_task([(vehicles[v], d) for d in sur.values()
                                             for v in names]))
        background.append(limits)
    if args.measure:
        drives = _measure(vehicles, args.duration or 10.0)
    else:
        drives = {}
        for v in names:
            p = _find_bag(folder, v)
            _say(f"reading {p} ...")
            drives[v] = drive_from_bag(p, v, args.duration)
    step1 = None
    if args.measure:
        if args.guide not in ("auto", "truth"):
            raise UsageError(f"--guide {args.guide}: the in-memory virtual measurements of "
                             f"--measure record no sensors (use the bags, or --guide truth)")
    else:
        step1 = sensor_step1(_find_bag(folder, "ref"), drives["ref"], vehicles["ref"],
                             args.guide, args)
    # issue 14: system AB's RK4 limit, checked before system AB runs (after step 1: with
    # --jobs 2 the limits come from the second process meanwhile, and they are waited for only
    # after the reference's inversion, stage "inverted", right before system AB)
    from roadcalc_ros.core.method import rates
    from roadcalc_ros.core.method.rates import check_ab_rate
    rate = 1.0 / drives["ref"].sample_period

    def check_limits():
        if limits is not None:
            try:
                rates._AB_CACHE.update(limits.result())
            except BackgroundFailed:
                pass                    # computed here by the checks
        for label, d in sur.items():
            for v in names:
                check_ab_rate(vehicles[v], d, rate, where=f"{_find_bag(folder, 'ref') if folder else '--measure'}"
                              f" ({label} surrogate)", substeps=args.substeps,
                              hint="drives sampled at", substeps_option="--substeps")
    staged = parallel and not args.sweep
    if not staged:
        check_limits()
    figs, got = [], []
    # the metrics of the first half of the drives in the second process too (it waits for
    # the vehicles' runs meanwhile), the others' here while it draws the last figures
    away = tuple(names[:len(names) // 2]) if staged else ()

    def stages(stage, part):            # the figures in a second process (background.py)
        if stage == "inverted":
            check_limits()
            figs.append(Background(_figures_task(part)))
            background.append(figs[-1])
        elif stage == "vehicle" and figs:
            figs[0].send(_front_left(part, full=part.info["vehicle"] in away))

    def collect():
        """The second process's figures and metrics (None: it failed, all done here)."""
        if figs and not got:
            try:
                got.append(figs[0].result())
            except BackgroundFailed:
                got.append(None)
        return got[0] if got else None

    result = run_study(drives, vehicles, sur, skip=args.skip,
                       k=args.k, coupled_substeps=args.substeps, align=args.align, progress=_say,
                       step1=step1, stages=stages if staged else None,
                       elsewhere=(away, lambda: (collect() or {}).get("metrics")) if away else None)
    rendered = (collect() or {}).get("figures")     # None: drawn here by write_study
    with AtomicOutput(out, overwrite=args.overwrite) as dest:
        if args.sweep:
            files = write_sweep(result, sweeps, vehicles["ref"], dest.path)
        else:
            files = write_study(result, dest.path, rendered=rendered)
        dest.commit()
    _say(f"wrote {', '.join(files)} to {args.output} ({time.perf_counter() - t_start:.0f} s)")
    return 0
