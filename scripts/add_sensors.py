#!/usr/bin/env python3
"""Add the recorded chassis and wheel sensors to shipped drives, as a second MCAP file.

The shipped drives' MCAP files stay byte for byte as they are (their blobs are 130 MB; the
submission must not carry a second version): each drive directory gets one more file,
``<drive>_sensors.mcap`` with zstd chunks, holding only ``/chassis/odom``, ``/chassis/imu`` and
``/spindle/joint_states`` (DESIGN.md "Recorded sensors of a real drive"), and its metadata.yaml
lists both files (a rosbag2 multi-file bag: ``relative_file_paths``, ``files``).

The sensors come from the drive's own ground truth (``/truth/...``) through
:func:`roadcalc_ros.core.models.sensors.simulate_sensors` with the shipped error model
(``config/sensors.yaml``) and the drive's vehicle (``/truth/info``), seed ``--seed`` (default
0, the drives' seed): ``roadcalc measure --seed 0`` records the same sensors in one file.
Deterministic; running it again replaces the sensor file.

Usage: .venv/bin/python scripts/add_sensors.py [BAG ...]   (default: bags/{ref,var1,var2,var3}_*)
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def add_sensors(bag: Path, seed: int = 0, config=None) -> dict:
    from roadcalc_ros.core.models.sensors import simulate_sensors
    from roadcalc_ros.io.bags import BagWriter, add_bag_file
    from roadcalc_ros.io.config import load_vehicle
    from roadcalc_ros.io.sensors import write_sensors
    from roadcalc_ros.io.truth import read_truth

    t, truth = read_truth(bag)
    info = truth.info or {}
    vehicle = load_vehicle(info.get("vehicle", "ref"))
    rec = simulate_sensors(t, truth.chassis_pose, truth.chassis_velocity,
                           truth.chassis_acceleration, truth.spindle_pos, truth.spindle_vel,
                           truth.drive_torque, vehicle=vehicle, config=config, seed=seed)
    name = f"{bag.name}_sensors"
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=bag.parent))
    try:
        with BagWriter(tmp / name, compress="zstd") as wr:
            counts = write_sensors(wr, rec)
        path = add_bag_file(bag, tmp / name, f"{name}.mcap")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"file": path, "counts": counts, "size": path.stat().st_size}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bags", nargs="*", type=Path)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    bags = args.bags or sorted(p for v in ("ref", "var1", "var2", "var3")
                               for p in (REPO / "bags").glob(f"{v}_*") if (p / "metadata.yaml").is_file())
    for bag in bags:
        s = add_sensors(bag, args.seed)
        print(f"{bag}: + {s['file'].name} ({s['size'] / 1e6:.2f} MB): "
              + ", ".join(f"{t} {n}" for t, n in s["counts"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
