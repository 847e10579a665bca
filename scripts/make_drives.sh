#!/usr/bin/env bash
# Regenerate the shipped virtual measurements in bags/ (issue 4 §4; documented in bags/README.md).
#
# VehicleRef and the variants var1 (+100 kg chassis), var2 (springs +50 %), var3 (springs -30 %)
# drive 10 s at 1 kHz over the same road with the same seed at 50 km/h (speed controller on the
# rear wheels, starting at 40 km/h). Measurement chain: RK4 at 4 kHz (4 substeps), every channel
# low-passed by the zero-phase Kaiser FIR anti-alias filter with corner 150 Hz (pass band to
# 100 Hz, stop band from 200 Hz, ~80 dB) and decimated to 1 kHz. Deterministic: the same command gives the same bytes
# (`roadcalc measure` has no wall-clock data in the bag).
#
# Road: ISO 8608 class C (geometric-mean Gd(n0) = 256e-6 m^3, seed 0) plus
#   - a 1 cm x 10 cm cleat on the left track only (y >= 0) at x = 35 m,
#   - a 2 cm deep, 0.4 m long, 0.5 m wide pothole on the right track (y = -0.78 m) at x = 65 m,
#   - a 15 m Belgian-block stretch from x = 95 m (blocks +-8 mm, joints 1 cm deep).
# The wheels start at x = 4.5 m (rear) and 7.2 m (front) and reach ~144 m / 146 m at t = 10 s.
#
# Sensors: each drive's /chassis/odom, /chassis/imu and /spindle/joint_states are in a second file
# <drive>_sensors.mcap (scripts/add_sensors.py, zstd chunks, error model config/sensors.yaml, seed 0).
#
# Usage: scripts/make_drives.sh [VEHICLE ...]   (default: ref var1 var2 var3), from anywhere.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-.venv/bin/python}
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"   # this source tree, not an installed copy
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

ROAD="iso8608:C+cleat@35:0.01x0.1,ymin=0+pothole@65:0.02x0.4,y=-0.78,w=0.5+belgian@95:15"
SEED=0
SPEED=50
DURATION=10
RATE=1000
SUBSTEPS=4
ANTIALIAS=150          # Hz

for v in "${@:-ref var1 var2 var3}"; do
  for vehicle in $v; do
    out="bags/${vehicle}_isoC_${SPEED}kmh_${DURATION}s"
    "$PYTHON" -m roadcalc_ros.cli measure -o "$out" --vehicle "$vehicle" --road "$ROAD" \
      --seed "$SEED" --speed "$SPEED" --duration "$DURATION" --rate "$RATE" \
      --substeps "$SUBSTEPS" --antialias "$ANTIALIAS" --sensors none --overwrite --no-progress
    # the recorded sensors (issue 9) as a second MCAP file of the bag, from its truth (seed 0):
    # the first file stays byte for byte the one shipped before the sensors existed
    "$PYTHON" scripts/add_sensors.py "$out"
  done
done
