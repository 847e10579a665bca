#!/usr/bin/env python3
"""Generate the demo durability campaign: five short events of the reference car on different
roads and speeds (virtual measurements made by ``roadcalc measure``), variants var1-var3, and one
measured var1 drive for validation. Then run it:

    .venv/bin/python scripts/make_campaign.py -o out/demo_campaign
    .venv/bin/roadcalc campaign out/demo_campaign/campaign.yaml -o out/demo_campaign/result

Writes ``DIR/drives/<vehicle>_<event>`` (rosbag2) and ``DIR/campaign.yaml`` (paths relative to
it). The drives are made in parallel (``-j``), each ``--duration`` seconds long.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: name -> (road spec of `roadcalc measure --road`, speed [km/h], repeats in the schedule)
EVENTS = {
    "rough_C_50": ("iso8608:C", 50, 300),
    "cobble_D_30": ("iso8608:D", 30, 100),
    "belgian_30": ("iso8608:A+belgian@4:30", 30, 200),
    "pothole_40": ("iso8608:B+pothole@12:0.03x0.5,y=-0.78,w=0.5", 40, 50),
    "cleats_60": ("iso8608:B+cleat@15:0.02x0.1,ymin=0+cleat@30:0.02x0.1,ymax=0", 60, 100),
}
VARIANTS = ("var1", "var2", "var3")
VALIDATION = {"rough_C_50": ("var1",)}     # measured variant drives on an event's road


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", required=True, metavar="DIR")
    ap.add_argument("--duration", type=float, default=3.0, help="seconds per drive (default 3)")
    ap.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1,
                    help="measurements at once (default: the cores)")
    args = ap.parse_args(argv)
    out = Path(args.output)
    (out / "drives").mkdir(parents=True, exist_ok=True)
    runs = [("ref", ev, road, kmh) for ev, (road, kmh, _) in EVENTS.items()]
    runs += [(v, ev, EVENTS[ev][0], EVENTS[ev][1]) for ev, vs in VALIDATION.items() for v in vs]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}

    def measure(run):
        veh, ev, road, kmh = run
        bag = out / "drives" / f"{veh}_{ev}"
        if (bag / "metadata.yaml").is_file():
            return f"{bag.name}: exists, kept"
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", "measure", "-o", str(bag),
                            "--vehicle", veh, "--road", road, "--speed", str(kmh),
                            "--duration", str(args.duration), "--no-progress"],
                           cwd=REPO, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"roadcalc measure {bag.name} failed: {r.stderr.strip()}")
        return f"{bag.name}: {road} at {kmh} km/h, {time.perf_counter() - t0:.0f} s"

    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        for line in pool.map(measure, runs):
            print(line, file=sys.stderr)
    lines = ["# Demo durability campaign (scripts/make_campaign.py): five events of the reference",
             "# car, variants var1-var3, one measured var1 drive for validation.",
             "campaign:",
             "  reference: {vehicle: ref, surrogate: config/surrogate.yaml}",
             "  events:"]
    for ev, (road, kmh, rep) in EVENTS.items():
        lines.append(f"    - name: {ev}           # {road} at {kmh} km/h")
        lines.append(f"      bag: drives/ref_{ev}")
        lines.append(f"      repeats: {rep}")
        if ev in VALIDATION:
            val = ", ".join(f"{v}: drives/{v}_{ev}" for v in VALIDATION[ev])
            lines.append(f"      validation: {{{val}}}")
    lines += [f"  variants: [{', '.join(VARIANTS)}]",
              "  metrics: {k: 5, skip: 0.5}", ""]
    (out / "campaign.yaml").write_text("\n".join(lines))
    print(f"wrote {out / 'campaign.yaml'}; run: roadcalc campaign {out / 'campaign.yaml'} "
          f"-o {out / 'result'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
