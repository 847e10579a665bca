"""``roadcalc fit-surrogate``: the contact surrogate's parameters from virtual rig tests of the
detailed tire at the drive's speed and wheel load (issue 13; core/models/surrogates/identify.py).

Writes the commented YAML that ``--surrogate`` takes (``model: contact``;
``config/surrogate_contact.yaml`` is this command's output for the reference car at 50 km/h)
and prints the fit report: per test the residual (relative RMS of the fitted surrogate against
the tire) and every parameter with its standard error.
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from roadcalc_ros.cli.common import UsageError


def register(sub) -> None:
    p = sub.add_parser("fit-surrogate", help="fit the contact tire surrogate to the detailed "
                       "tire (virtual rig tests) and write its YAML")
    p.add_argument("-o", "--output", default=None, metavar="FILE",
                   help="surrogate YAML to write (default: print the report only)")
    p.add_argument("--tire", default=None, metavar="FILE",
                   help="detailed-tire YAML (default config/tire.yaml)")
    p.add_argument("--speed", type=float, default=50.0, help="drive speed [km/h] (default 50)")
    p.add_argument("--load", type=float, default=None,
                   help="wheel load [N] (default: the mean static wheel load of --vehicle)")
    p.add_argument("--vehicle", default="ref", help="vehicle for the default load (default ref)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.set_defaults(func=run)


def run(args) -> int:
    from roadcalc_ros.core.models.surrogates.identify import fit_contact, yaml_text
    from roadcalc_ros.io.config import load_config_file, load_vehicle, load_yaml

    out = Path(args.output) if args.output else None
    if out is not None:
        if out.exists() and not args.overwrite:
            raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
        if not out.parent.is_dir():
            raise UsageError(f"{out}: directory {out.parent} does not exist")
    if not (math.isfinite(args.speed) and args.speed > 3.6):
        raise UsageError(f"--speed: must be a number > 3.6 km/h, got {args.speed}")
    tire = load_yaml(args.tire) if args.tire else load_config_file("tire.yaml")
    if args.load is None:
        from roadcalc_ros.core.models.vehicle import VehicleModel
        load = float(VehicleModel(load_vehicle(args.vehicle), target_speed=args.speed / 3.6)
                     .static_wheel_loads()[:, 2].mean())
    else:
        load = float(args.load)
        if not (math.isfinite(load) and load > 100.0):
            raise UsageError(f"--load: must be a number > 100 N, got {args.load}")
    try:
        cp, rep = fit_contact(tire, args.speed / 3.6, load)
    except ValueError as exc:
        raise UsageError(f"{args.tire or 'config/tire.yaml'}: {exc}") from None
    if args.json:
        json.dump({"operating_point": rep.operating_point, "tests": rep.tests,
                   "params": cp.to_dict()}, sys.stdout, indent=2)
        print()
    else:
        print("\n".join(rep.lines()))
    if out is not None:
        src = (f"--speed {args.speed:g}" + (f" --load {args.load:g}" if args.load is not None
                                            else f" --vehicle {args.vehicle}")
               + (f" --tire {args.tire}" if args.tire else ""))
        tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
        try:
            tmp.write_text(yaml_text(cp, rep, source=src), encoding="utf-8")
            os.replace(tmp, out)
        finally:
            if tmp.exists():
                tmp.unlink()
        print(f"wrote {out}")
    return 0
