#!/usr/bin/env bash
# The main job: calibrate a platform in the PyBullet sim, take off to (0, 0, 0.8) m, hover, land.
#   ./scripts/demo.sh [--platform A..F|FILE.yaml] [--calibration-seconds 60] [--flight-seconds 120]
#                     [--seed S] [--out DIR] [--real-time] [--profile ideal|hardware]
#                     [--namespace NAME]
# Runs the set-up first when needed. Results: DIR/summary.json, DIR/flight.mcap/, DIR/*.png.
# SIGTERM, SIGHUP and SIGINT stop it cleanly: during the set-up they end the set-up's whole process
# group (colcon and its builders, which set -m puts in a group of their own); afterwards this
# shell is the demo (exec), which stops its nodes (ufo_sim/demo.py).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
set -m
"$root/scripts/setup.sh" >&2 &
setup_pid=$!
stop_setup() {    # SIGNAL EXIT_CODE: the set-up's process group first, then this shell
  kill "-$1" -- "-$setup_pid" 2>/dev/null || true
  wait "$setup_pid" 2>/dev/null || true
  exit "$2"
}
trap 'stop_setup TERM 143' TERM
trap 'stop_setup HUP 129' HUP
trap 'stop_setup INT 130' INT
wait "$setup_pid"
trap - TERM HUP INT
set +m
# $ROS_DOMAIN_ID when set (demos of different --namespace share one); else a private DDS domain
# keeps the demo's graph apart from anything else on the machine.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 90) + 10 ))}"
exec "$root/scripts/run" ufo_sim demo "$@"
