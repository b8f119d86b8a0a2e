#!/usr/bin/env bash
# The main job: calibrate a platform in the PyBullet sim, take off to (0, 0, 0.8) m, hover, land.
#   ./scripts/demo.sh [--platform A..F|FILE.yaml] [--calibration-seconds 60] [--flight-seconds 120]
#                     [--seed S] [--out DIR] [--real-time]
# Runs the set-up first when needed. Results: DIR/summary.json, DIR/flight.mcap/, DIR/*.png.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh" >&2
# A private DDS domain keeps the demo's graph apart from anything else on the machine.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 90) + 10 ))}"
exec "$root/scripts/run" ufo_sim demo "$@"
