"""``roadcalc simulate``: system AB (paper eq. 38), a vehicle with the tire surrogate at each
wheel driven by the virtual road profiles of an inversion output (``roadcalc invert``).

Start state and guidance (:mod:`roadcalc_ros.core.method.coupled`):

* the vehicle that made the inversion (``--vehicle`` equal to the one recorded in
  ``/roadcalc/invert``, or, without that record, the vehicle named in the drive's
  ``/truth/info``): system AB starts from step 1's start state, the surrogates from the
  inversion's start state (steady state of the first sample), and system A carries step 1's
  drift guidance towards the drive's ``/truth`` chassis pose and spin when the bag holds it -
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

from roadcalc_ros.cli.common import PROG
from roadcalc_ros.io.offline import simulate_bag  # shared with the campaign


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


def run(args) -> int:
    s = simulate_bag(args.profile_bag, args.output, vehicle=args.vehicle,
                     surrogate=args.surrogate, overwrite=args.overwrite)
    how = ("vehicle of the inversion, step-1 start" + (" and guidance" if s["guided"] else "")
           if s["same_vehicle"] else "variant start, unguided")
    print(f"{PROG} simulate: system AB of {args.vehicle} ({how}), {s['samples']} samples "
          f"({s['duration']:.3f} s) in {s['wall']:.2f} s wall, "
          f"{s['duration'] / s['wall']:.2f} x real time -> {s['output']}")
    return 0
