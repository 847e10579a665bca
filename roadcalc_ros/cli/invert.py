"""``roadcalc invert``: the two-step procedure offline (paper §3.1): step 1 (system A driven by
the measured spindle loads) and step 2 (per wheel, surrogate inversion -> virtual road u_j).

Output bag (DESIGN.md): ``/spindle/<w>/wrench`` (copied), ``/spindle/<w>/state`` (step 1, or
copied when the input already holds it: step 1 is then skipped), ``/road/<w>/profile`` (u), one
message per input sample; the input's ``/truth/...`` topics are copied (they are step 1's
reference, and ``roadcalc simulate`` rebuilds the same start state from them), and
``/roadcalc/invert`` (``std_msgs/String``, one message, JSON) records the vehicle, its
parameters, the driver target speed and the system-A start state x0 of step 1, so that system AB
of the same vehicle starts exactly where step 1 started (Theorem 2).

The bag is written into a hidden temporary directory next to ``-o`` and moved there only when
complete: an interrupted run leaves no half-written output.
"""
from __future__ import annotations

from roadcalc_ros.cli.common import PROG, UsageError
from roadcalc_ros.io.meta import META_TOPIC
# the function lives in io (shared with roadcalc_ros.campaign); the name is kept here for callers
from roadcalc_ros.io.offline import invert_bag as _invert_whole


def invert_bag(bag, output, *, stream=None, window=None, guide="auto", limits=None,
               **kw) -> dict:
    """``roadcalc invert`` as a function (``io.offline.invert_bag``'s keywords); ``stream``
    True/False, None: by the drive's length (``io.invert_stream.wants_stream``, issue 10.3).

    The streamed path takes step 1's guidance as the whole one does (``--guide``: the recorded
    sensors, the truth, or none), and gives the same output."""
    from roadcalc_ros.io.invert_stream import invert_bag_stream, wants_stream
    if wants_stream(bag, stream):
        return invert_bag_stream(bag, output, window=window, setup=_guide_setup(bag, guide),
                                 limits=limits, **kw)
    return _invert_whole(bag, output, guide=guide, limits=limits, **kw)


def _guide_setup(bag, guide) -> str:
    """The step-1 set-up ``--guide`` resolves to on this bag (io.guidance.choose_setup)."""
    from roadcalc_ros.io.guidance import choose_setup
    from roadcalc_ros.io.truth import bag_topics
    return choose_setup(guide, bag_topics(bag), str(bag))


def register(sub) -> None:
    p = sub.add_parser("invert", help="steps 1 and 2 offline: spindle loads -> spindle motion -> "
                       "virtual road profiles")
    p.add_argument("bag", help="recorded drive (rosbag2 directory with /spindle/<w>/wrench)")
    p.add_argument("-o", "--output", required=True, help="output bag directory")
    p.add_argument("--vehicle", default="ref",
                   help="vehicle of the drive: name in config/vehicles or a YAML path (default ref)")
    p.add_argument("--surrogate", default=None, metavar="FILE",
                   help="tire-surrogate YAML (default config/surrogate.yaml)")
    add_guide_options(p)
    p.add_argument("--speed", type=float, default=None, metavar="KMH",
                   help="driver target speed [km/h] (default: fitted from the drive by the sensor "
                        "guidance, or the bag's /truth/info; needed only for a drive with neither)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    # streamed invert (issue 10.3): roadcalc_ros.io.invert_stream
    p.add_argument("--stream", dest="stream", action="store_true", default=None,
                   help="read, invert and write window by window (bounded memory; default "
                   "above 100000 samples per wheel)")
    p.add_argument("--no-stream", dest="stream", action="store_false",
                   help="hold the whole drive in memory")
    p.add_argument("--window", type=int, default=None, metavar="N",
                   help="samples per window when streaming (default 20000)")
    p.set_defaults(func=run)


def add_guide_options(p) -> None:
    """``--guide`` and the sensor-check limits (invert, run, study)."""
    p.add_argument("--guide", default="auto", choices=("auto", "ins", "imu", "wheels", "truth"),
                   help="what guides step 1: auto (recorded sensors, ins > imu > wheels; /truth "
                        "only for a virtual measurement without sensors), ins, imu, wheels, or "
                        "truth (the paper's verification) (default auto)")
    p.add_argument("--max-gap", type=float, default=0.05, metavar="S",
                   help="longest sensor gap bridged, and the most a sensor stream may start late "
                        "or stop early [s] (default 0.05)")
    p.add_argument("--clock-tolerance", type=float, default=0.02, metavar="S",
                   help="largest clock offset of a chassis sensor against the spindle loads [s] "
                        "(default 0.02)")


def sensor_limits(args):
    """SensorLimits from the options of :func:`add_guide_options` (UsageError naming one)."""
    from roadcalc_ros.io.sensors import SensorLimits
    try:
        return SensorLimits(max_gap=args.max_gap, clock_tolerance=args.clock_tolerance)
    except ValueError as exc:
        raise UsageError(str(exc).replace("SensorLimits: 'max_gap'", "--max-gap")
                         .replace("SensorLimits: 'clock_tolerance'", "--clock-tolerance")) from None


def guide_text(s) -> str:
    """One phrase on step 1's guidance for a command's summary line."""
    g = s.get("guide")
    if g is None:
        return ""
    if g in ("ins", "imu", "wheels"):
        b = s.get("bridged") or {}
        n = sum(b.values())
        bridged = (f", {n} sensor samples bridged ("
                   + ", ".join(f"{t} {k}" for t, k in b.items() if k) + ")") if n else ""
        sk = s.get("clock_skipped") or {}
        clock = ("; clock check skipped (" + "; ".join(f"{t}: {why}" for t, why in sk.items())
                 + ")") if sk else ""
        return (f", guided by the {g} sensors (target speed {s['target_speed'] * 3.6:.2f} km/h "
                f"fitted){bridged}{clock}")
    return {"truth": ", guided by /truth", "none": ", unguided (no sensors, no truth)"}[g]


def run(args) -> int:
    from roadcalc_ros.io.resources import resolve_bag

    from roadcalc_ros.core import kernels

    from roadcalc_ros.io.bags import shared_readers

    args.bag = resolve_bag(args.bag)
    # one-shot: only the kernels this drive calls, and the input bag opened once (issue 12)
    with kernels.on_demand(), shared_readers():
        s = invert_bag(args.bag, args.output, vehicle=args.vehicle, surrogate=args.surrogate,
                       speed_kmh=args.speed, overwrite=args.overwrite, guide=args.guide,
                       limits=sensor_limits(args), stream=args.stream, window=args.window)
    step1 = ("step 1 skipped (states in the input)" if s["step1_skipped"] else "steps 1+2") \
        + guide_text(s)
    print(f"{PROG} invert: {s['samples']} samples x 4 wheels ({s['duration']:.3f} s), {step1}, "
          f"in {s['wall']:.2f} s wall, {s['duration'] / s['wall']:.1f} x real time, "
          f"eq. 47 residual max {s['residual_max']:.2e} -> {s['output']}")
    return 0


def theorem2_check(profile_bag, *, vehicle="ref", surrogate=None, reference_bag=None,
                   guidance=None) -> str:
    """Theorem 2 on an inversion output: system AB of ``vehicle`` driven by its profiles
    against its ``/spindle/<w>/wrench``; one line with the largest relative RMS error of the
    forces and the torques (:func:`roadcalc_ros.core.metrics.rms_error`).  ``guidance``: step 1's
    sensor guidance when the output does not record it (``io.offline.simulate_bag``)."""
    import numpy as np

    from roadcalc_ros.io.offline import simulate_bag
    from roadcalc_ros.core.metrics import rms_error
    from roadcalc_ros.io.bags import read_drive

    from roadcalc_ros.io.truth import CHASSIS_TOPIC, bag_topics

    has_start = META_TOPIC in bag_topics(profile_bag) or CHASSIS_TOPIC in bag_topics(
        reference_bag if reference_bag is not None else profile_bag)
    if not has_start and not (guidance is not None and guidance.from_sensors):
        # without step 1's start state AB would start with a transient: no meaningful figure
        return (f"Theorem 2: not checked: {profile_bag} holds neither {META_TOPIC} nor "
                f"{CHASSIS_TOPIC} (step 1's start state); give the input drive as reference_bag")
    drive = read_drive(profile_bag)
    sim = simulate_bag(profile_bag, None, vehicle=vehicle, surrogate=surrogate,
                       reference_bag=reference_bag, guidance=guidance)
    W = drive.wrench_array()
    e = np.array([[rms_error(W[j, :, c], sim["wrench"][j, :, c]) for c in range(6)]
                  for j in range(4)])
    return (f"Theorem 2 (system AB of {vehicle} driven by u vs the measured loads): relative "
            f"RMS error max forces {e[:, :3].max():.2e}, torques {e[:, 3:].max():.2e}")
