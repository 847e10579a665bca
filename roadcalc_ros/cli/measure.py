"""``roadcalc measure``: virtual measurement (paper §3.2) written as a recorded-drive bag.

The vehicle (``--vehicle``, ``config/vehicles``) with four detailed tires (``config/tire.yaml``)
drives straight over the road ``--road SPEC``; the speed controller accelerates from 80 % of
``--speed`` and holds it (:func:`roadcalc_ros.core.virtual.measure.virtual_measurement`). The bag holds
``/spindle/<w>/wrench`` (WrenchStamped, the "measured" loads, with ``--noise`` if given) and the
ground truth under ``/truth/`` (:mod:`roadcalc_ros.io.truth`), and the chassis/wheel sensors of
``--sensors`` (``/chassis/odom``, ``/chassis/imu``, ``/spindle/joint_states``, DESIGN.md "Recorded
sensors of a real drive"; :func:`roadcalc_ros.core.models.sensors.simulate_sensors` from the
truth with the error model ``config/sensors.yaml`` overlaid by ``--sensor-errors``).

Measurement chain (default, like a wheel-force transducer's acquisition): the model is
integrated with ``--substeps 4`` RK4 steps per sample (4 kHz for ``--rate 1000``), every recorded
channel (loads and truth alike) is low-passed by a zero-phase Kaiser-window FIR anti-alias filter
with corner ``--antialias`` (default 0.15 x ``--rate`` = 150 Hz: pass band to 100 Hz, stop band
from 200 Hz, ~80 dB) and decimated to ``--rate``
(:func:`roadcalc_ros.core.virtual.measure.antialias_filter`). ``--antialias off`` records the raw
integration samples.

Seeds: ``--seed N`` seeds both the road's random terms (ISO 8608, Belgian block) and the sensor
noise; the same command gives the same bag, byte for byte.

Interruption: the bag is written into a hidden temporary directory next to the output and moved
to ``-o`` only when complete. Ctrl-C (or any failure) before that writes nothing: no output bag,
the temporary directory removed, an existing output (``--overwrite``) left untouched.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from roadcalc_ros.cli.common import PROG, UsageError

#: default road of ``roadcalc measure``
DEFAULT_ROAD = "iso8608:C"
#: default RK4 steps per sample of ``roadcalc measure``
DEFAULT_SUBSTEPS = 4
#: default anti-alias corner as a fraction of ``--rate``
DEFAULT_ANTIALIAS_FRACTION = 0.15


class _HelpFormatter(argparse.HelpFormatter):
    """Appends the road grammar (core.models.road.ROAD_SPEC_HELP) to ``--road`` only when help is
    printed, so that registering the subcommand stays cheap (no numpy/scipy import)."""

    def _get_help_string(self, action):
        text = super()._get_help_string(action)
        if action.dest == "road":
            from roadcalc_ros.core.models.road import ROAD_SPEC_HELP
            text += ": " + ROAD_SPEC_HELP.replace("%", "%%")
        return text


def register(sub) -> None:
    p = sub.add_parser("measure", help="virtual measurement: vehicle + detailed tires on a digital "
                       "road -> recorded-drive bag with ground truth",
                       description="Virtual measurement (Burger 2013, §3.2): the vehicle with four "
                       "detailed tires drives straight over a digital road; writes "
                       "/spindle/<w>/wrench and the ground truth /truth/... (bags/README.md).",
                       formatter_class=_HelpFormatter)
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--vehicle", default="ref",
                   help="vehicle name in config/vehicles (ref, var1, ...) or a YAML path (default ref)")
    p.add_argument("--road", default=DEFAULT_ROAD, metavar="SPEC",
                   help=f"road specification (default {DEFAULT_ROAD})")
    p.add_argument("--speed", type=float, default=50.0, metavar="KMH",
                   help="target speed [km/h] (default 50)")
    p.add_argument("--start-speed", type=float, default=None, metavar="KMH",
                   help="initial speed [km/h] (default 80 %% of --speed)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S",
                   help="recorded time [s] (default 10)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="sample rate [Hz] (default 1000)")
    p.add_argument("--substeps", type=int, default=DEFAULT_SUBSTEPS, metavar="N",
                   help=f"RK4 steps per sample; the channels are computed at rate x N and "
                        f"filtered before decimation (default {DEFAULT_SUBSTEPS})")
    p.add_argument("--antialias", default=None, metavar="HZ|off",
                   help=f"corner frequency of the zero-phase anti-alias FIR filter applied to every "
                        f"recorded channel before decimation to --rate (stop band from 4/3 of it, "
                        f"must be <= rate/2), or 'off' (default {DEFAULT_ANTIALIAS_FRACTION:g} x "
                        f"--rate, 150 Hz at 1 kHz)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the road's random terms and of the sensor noise (default 0)")
    p.add_argument("--noise", default=None, metavar="STD[,offset=O]",
                   help="sensor model added to the recorded loads: Gaussian std STD and constant "
                        "offset O, the same on every channel [N, N m] (e.g. 5 or 5,offset=20 or "
                        "std=5,offset=20); the noise-free loads go to /truth/<w>/wrench")
    p.add_argument("--tire", default=None, metavar="FILE",
                   help="detailed-tire parameters (default config/tire.yaml)")
    p.add_argument("--sensors", default="ins,imu,wheels", metavar="LIST",
                   help="recorded chassis/wheel sensors, comma-separated from ins (/chassis/odom), "
                        "imu (/chassis/imu), wheels (/spindle/joint_states), or 'none' "
                        "(default ins,imu,wheels); error model config/sensors.yaml, noise seeded "
                        "by --seed")
    p.add_argument("--sensor-errors", default=None, metavar="FILE",
                   help="sensor error-model YAML overlaying config/sensors.yaml (rates, time "
                        "offsets, noise densities, biases, INS wander, encoder resolution)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.add_argument("--no-progress", action="store_true", help="no progress output on stderr")
    p.set_defaults(func=run)


def parse_noise(text):
    """``--noise`` text -> ``None`` or ``{"std": s, "offset": o}`` (numbers) for the core.

    Accepted: ``S``, ``std=S``, ``offset=O``, ``S,offset=O``, ``std=S,offset=O`` (finite; S >= 0).
    """
    if text is None:
        return None
    out = {}
    for i, part in enumerate(p.strip() for p in str(text).split(",")):
        key, sep, val = part.partition("=")
        if not sep:
            key, val = ("std" if i == 0 else ""), part
        key = key.strip()
        if key not in ("std", "offset"):
            raise UsageError(f"--noise {text!r}: item {i} {part!r}: expected STD, std=S or offset=O")
        if key in out:
            raise UsageError(f"--noise {text!r}: '{key}' given twice")
        try:
            x = float(val)
        except ValueError:
            raise UsageError(f"--noise {text!r}: item {i}: {val.strip()!r} is not a number") from None
        if not math.isfinite(x) or (key == "std" and x < 0):
            raise UsageError(f"--noise {text!r}: {key} must be finite{' and >= 0' if key == 'std' else ''}, "
                             f"got {val.strip()}")
        out[key] = x
    return out or None


def parse_antialias(text, rate):
    """``--antialias`` text -> corner frequency [Hz] or ``None`` (``off``).

    ``None`` (option not given) -> ``DEFAULT_ANTIALIAS_FRACTION * rate``.
    """
    if text is None:
        return DEFAULT_ANTIALIAS_FRACTION * rate
    if str(text).strip().lower() in ("off", "none", "0"):
        return None
    try:
        fc = float(text)
    except ValueError:
        raise UsageError(f"--antialias {text!r}: expected a corner frequency in Hz or 'off'") from None
    if not math.isfinite(fc) or fc <= 0:
        raise UsageError(f"--antialias must be a finite frequency > 0 or 'off', got {text}")
    from roadcalc_ros.core.virtual.measure import ANTIALIAS_WIDTH
    fmax = 0.5 * rate / (1.0 + 0.5 * ANTIALIAS_WIDTH)
    if fc > fmax:
        raise UsageError(f"--antialias {fc:g} Hz: the stop band (from {fc * (1 + 0.5 * ANTIALIAS_WIDTH):g} "
                         f"Hz) must lie below the Nyquist frequency {0.5 * rate:g} Hz of --rate; "
                         f"at most {fmax:g} Hz")
    return fc


def parse_sensors(text) -> tuple[str, ...]:
    """``--sensors`` text -> tuple of sensor kinds (``()`` for ``none``)."""
    from roadcalc_ros.core.models.sensors import SENSOR_KINDS
    items = [x.strip() for x in str(text).split(",") if x.strip()]
    if items == ["none"]:
        return ()
    bad = [x for x in items if x not in SENSOR_KINDS]
    if bad or not items:
        raise UsageError(f"--sensors {text!r}: {', '.join(map(repr, bad)) or 'empty'} not a sensor "
                         f"(choose from {', '.join(SENSOR_KINDS)}, comma-separated, or none)")
    return tuple(k for k in SENSOR_KINDS if k in items)


def _check_args(args):
    """Bad values -> UsageError naming the option (before anything is computed)."""
    for opt, val, zero_ok in (("--speed", args.speed, False), ("--duration", args.duration, False),
                              ("--rate", args.rate, False)):
        if not math.isfinite(val) or val < 0 or (val == 0 and not zero_ok):
            raise UsageError(f"{opt} must be a finite number > 0, got {val:g}")
    if args.start_speed is not None and not (math.isfinite(args.start_speed) and args.start_speed > 0):
        raise UsageError(f"--start-speed must be a finite number > 0, got {args.start_speed:g}")
    if args.substeps < 1:
        raise UsageError(f"--substeps must be an integer >= 1, got {args.substeps}")
    if args.seed < 0:
        raise UsageError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.duration * args.rate < 1.0:
        raise UsageError(f"--duration {args.duration:g} s at --rate {args.rate:g} Hz gives fewer "
                         "than 2 samples")
    # the run keeps every integration step in memory (states, derivatives, loads: ~1.7 kB each)
    steps = (args.duration + 1.0) * args.rate * args.substeps
    need = steps * 1.7e3
    try:
        avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        avail = 8e9
    if need > 0.5 * avail:
        raise UsageError(f"--duration {args.duration:g} s at --rate {args.rate:g} Hz x "
                         f"{args.substeps} substeps needs about {need / 1e9:.3g} GB of memory, more "
                         f"than half of this machine's {avail / 1e9:.1f} GB; record shorter drives")
    from roadcalc_ros.io.outputs import check_output, config_inputs

    out = check_output(args.output, config_inputs(args.vehicle, None, args.tire),
                       overwrite=args.overwrite)
    if not out.absolute().parent.is_dir():
        raise UsageError(f"{out}: parent directory {out.parent} does not exist")
    return out


class Progress:
    """Progress on stderr: a bar redrawn in place on a TTY, else a line every 25 %."""

    def __init__(self, duration, stream=None, enabled=True):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.duration = duration
        self.t0 = time.perf_counter()
        self.next_line = 0.25
        self.done = False

    def __call__(self, frac):
        if not self.enabled or self.done:
            return
        wall = time.perf_counter() - self.t0
        if self.tty:
            width = 30
            fill = int(round(width * frac))
            eta = wall * (1.0 - frac) / frac if frac > 0 else float("nan")
            self.stream.write(f"\r{PROG} measure [{'#' * fill}{'.' * (width - fill)}] "
                              f"{100 * frac:5.1f} %  elapsed {wall:5.1f} s, ETA {eta:4.0f} s ")
            self.stream.flush()
            if frac >= 1.0:
                self.stream.write("\n")
                self.done = True
        elif frac + 1e-12 >= self.next_line:
            self.stream.write(f"{PROG} measure: {100 * frac:3.0f} % of the run ({self.duration:g} s "
                              f"+ settling), elapsed {wall:.1f} s\n")
            self.stream.flush()
            while self.next_line <= frac + 1e-12:
                self.next_line += 0.25
            self.done = frac >= 1.0

    def abort(self):
        """End a bar left half drawn (interrupt)."""
        if self.tty and not self.done:
            self.stream.write("\n")
            self.stream.flush()
        self.done = True


def measure_info(args, vehicle, road, result) -> dict:
    """Settings stored in ``/truth/info`` (deterministic: no wall-clock times)."""
    info = result.info
    return {
        "command": "roadcalc measure",
        "vehicle": args.vehicle, "vehicle_name": vehicle.get("name", args.vehicle),
        "road_spec": args.road, "road": road.describe(), "seed": int(args.seed),
        "speed_kmh": float(args.speed), "start_speed_kmh": float(info["start_speed_kmh"]),
        "duration_s": float(info["duration"]), "rate_hz": float(info["rate"]),
        "step_s": float(info["step"]), "substeps": int(info["substeps"]),
        "settle_s": float(info["settle"]), "integrator": info["integrator"],
        "tire": args.tire or "config/tire.yaml", "tire_mode": str(info.get("tire_mode", "")),
        "noise": parse_noise(args.noise),
        "antialias": info.get("antialias"),
    }


def write_measurement_bag(out, result, truth, *, overwrite=False, sensors=None):
    """Write ``/spindle/<w>/wrench`` and the truth topics into ``out`` through a temporary
    directory that replaces ``out`` only once complete (nothing half-written on interrupt).

    Returns
    -------
    dict[str, int]
        Messages per topic.
    """
    from roadcalc_ros.io.bags import BagWriter
    from roadcalc_ros.io.truth import write_truth

    from roadcalc_ros.io.outputs import AtomicOutput

    with AtomicOutput(out, overwrite=overwrite) as dest:
        with BagWriter(dest.path) as writer:
            writer.write_wrenches(result.t, result.wrench)
            counts = {**writer.message_counts(), **write_truth(writer, result.t, truth)}
            if sensors is not None:
                from roadcalc_ros.io.sensors import write_sensors
                counts.update(write_sensors(writer, sensors))
        dest.commit()
    return counts


def run(args) -> int:
    import numpy as np

    from roadcalc_ros.core.virtual.measure import virtual_measurement
    from roadcalc_ros.core.models.road import parse_road_spec
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.io.config import load_config_file, load_vehicle, load_yaml
    from roadcalc_ros.io.truth import Truth

    out = _check_args(args)
    kinds = parse_sensors(args.sensors)
    sensor_cfg = None
    if args.sensor_errors:
        from roadcalc_ros.core.models.sensors import sensor_error_model
        sensor_cfg = load_yaml(args.sensor_errors)
        try:
            sensor_error_model(sensor_cfg)
        except ValueError as exc:
            raise UsageError(f"--sensor-errors {args.sensor_errors}: {exc}") from None
    noise = parse_noise(args.noise)
    antialias = parse_antialias(args.antialias, args.rate)
    vehicle = load_vehicle(args.vehicle)
    tire = load_yaml(args.tire) if args.tire else load_config_file("tire.yaml")
    road = parse_road_spec(args.road, seed=args.seed)
    model = VehicleModel(vehicle, target_speed=args.speed / 3.6)   # checks the parameters early
    from roadcalc_ros.core.method.rates import check_step1_rate
    try:   # system A with tires is at least as stiff as system A alone (measured: see README)
        check_step1_rate(vehicle, args.rate * args.substeps, where="--rate x --substeps",
                         what="integration rate")
    except ValueError as exc:
        raise UsageError(str(exc).replace("resample the drive to", "choose --rate x --substeps")) from None
    progress = Progress(args.duration, enabled=not args.no_progress)
    try:
        # a diverging run is reported by the core (FloatingPointError), not by numpy warnings
        with np.errstate(over="ignore", invalid="ignore"):
            result = virtual_measurement(vehicle, tire, road, speed_kmh=args.speed,
                                         duration=args.duration, rate=args.rate, seed=args.seed,
                                         noise=noise, progress=progress,
                                         start_speed_kmh=args.start_speed,
                                         substeps=args.substeps, antialias=antialias)
    except FloatingPointError as exc:      # the run diverged: a failed run, not bad input
        progress.abort()
        print(f"{PROG} measure: failed: {exc} (nothing written)", file=sys.stderr)
        return 1
    except BaseException:
        progress.abort()
        raise
    progress(1.0)
    truth = Truth.from_measurement(result, model.drive_share,
                                   info=measure_info(args, vehicle, road, result))
    records = None
    if kinds:
        from roadcalc_ros.core.models.sensors import simulate_sensors
        records = simulate_sensors(result.t, truth.chassis_pose, truth.chassis_velocity,
                                   truth.chassis_acceleration, truth.spindle_pos,
                                   truth.spindle_vel, truth.drive_torque, vehicle=vehicle,
                                   config=sensor_cfg, seed=args.seed, sensors=kinds)
    t0 = time.perf_counter()
    counts = write_measurement_bag(out, result, truth, overwrite=args.overwrite, sensors=records)
    t_write = time.perf_counter() - t0
    fz = result.wrench_true[:, :, 2]
    lift = int(np.count_nonzero(result.wheel_load <= 0.0))
    size = sum(p.stat().st_size for p in out.iterdir()) / 1e6
    aa = result.info.get("antialias")
    chain = (f"RK4 at {args.rate * args.substeps:g} Hz, anti-alias FIR {aa['corner_hz']:g} Hz "
             f"(pass <= {aa['passband_hz']:g} Hz, stop >= {aa['stopband_hz']:g} Hz, {aa['taps']} taps), "
             f"decimated to {args.rate:g} Hz" if aa else
             f"RK4 at {args.rate * args.substeps:g} Hz, no anti-alias filter")
    print(f"real-time factor {result.real_time_factor:.3f} (compute {result.compute_time:.2f} s for "
          f"{args.duration:g} s simulated; bag written in {t_write:.2f} s); {chain}")
    print(f"wrote {out}: {vehicle.get('name', args.vehicle)}, road {args.road} (seed {args.seed}), "
          f"{result.n_samples} samples x 4 wheels at {args.rate:g} Hz, {len(counts)} topics, "
          f"{size:.1f} MB; speed {result.speed[0] * 3.6:.1f} -> {result.speed[-1] * 3.6:.1f} km/h, "
          f"mean sum Fz {fz.sum(axis=0).mean():.0f} N, min wheel load {result.wheel_load.min():.0f} N, "
          f"lift-off (Fz = 0) in {lift} of {result.wheel_load.size} wheel-samples")
    return 0


__all__ = ["register", "run", "parse_noise", "parse_antialias", "DEFAULT_SUBSTEPS",
           "DEFAULT_ANTIALIAS_FRACTION", "write_measurement_bag", "measure_info", "Progress",
           "DEFAULT_ROAD"]
