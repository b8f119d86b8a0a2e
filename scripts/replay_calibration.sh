#!/usr/bin/env bash
# ./scripts/replay_calibration.sh BAG MODULES.yaml OUT.yaml [--force] [--spin cw,ccw,...] [--rate R]
#
# The rosbag replay of a calibration through the live nodes: starts the imu_aggregator and the
# calibration node (params from ufo_bringup/config), plays BAG's /ufo/module_<i>/imu into them,
# calls /ufo/calibration/start and /ufo/calibration/finish (ufo_estimation calibration_replay)
# and leaves the calibration node's result in OUT.yaml. Its A-hat is calibrate_bag's on the same
# bag (docs/calibration.md, "Replaying a recorded calibration"). An existing OUT is replaced only
# with --force. Node logs go to a temporary directory, kept and named when something fails.
# Exit code 0 on success; 1 (one line) when the calibration failed, 2 for bad arguments.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
me=replay_calibration
usage="usage: ./scripts/replay_calibration.sh BAG MODULES.yaml OUT.yaml [--force] [--spin cw,ccw,...] [--rate R]"

fail() { echo "$me: $*" >&2; exit 2; }

positional=()
force=false
spin=""
rate=1.0
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) echo "$usage"; exit 0 ;;
    --force) force=true ;;
    --spin) [ $# -ge 2 ] || fail "--spin: needs a value (cw,ccw,... one per propelling module)"
            spin="$2"; shift ;;
    --rate) [ $# -ge 2 ] || fail "--rate: needs a value"; rate="$2"; shift ;;
    -*) fail "unknown option $1 ($usage)" ;;
    *) positional+=("$1") ;;
  esac
  shift
done
[ ${#positional[@]} -eq 3 ] || fail "expected BAG MODULES.yaml OUT.yaml, got ${#positional[@]} arguments ($usage)"
bag="${positional[0]}"; modules="${positional[1]}"; out="${positional[2]}"
[ -e "$bag" ] || fail "$bag: no such bag directory"
[ -f "$modules" ] || fail "$modules: no such modules file"
if [ -e "$out" ] && [ "$force" != true ]; then
  fail "$out: exists; pass --force to replace it"
fi
[ -d "$(dirname "$out")" ] || fail "$out: directory $(dirname "$out") does not exist"
bag="$(cd "$bag" && pwd)"
modules="$(cd "$(dirname "$modules")" && pwd)/$(basename "$modules")"
out="$(cd "$(dirname "$out")" && pwd)/$(basename "$out")"

if [ ! -f "$root/ufo_ws/install/setup.bash" ]; then
  "$root/scripts/setup.sh" >&2
fi
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
configs="$root/ufo_ws/install/ufo_bringup/share/ufo_bringup/config"
run="$root/scripts/run"

# N from the bag's module topics (one line and exit 2 for a bag calibrate_bag would refuse).
num_rotors="$("$run" ufo_estimation calibration_replay modules "$bag")" || exit 2

logs="$(mktemp -d "${TMPDIR:-/tmp}/replay_calibration.XXXXXX")"
names=()
pids=()
# Each child leads its own process group (setsid; a background job's PID is its group): the
# cleanup ends a child with whatever it started (calibration_replay's player).
start() {
  local name="$1"; shift
  setsid "$run" "$@" > "$logs/$name.log" 2>&1 &
  names+=("$name"); pids+=($!)
}
cleanup() {
  local code=$?
  trap - EXIT INT TERM HUP
  # rclpy ends a node on SIGTERM (background jobs ignore SIGINT); SIGKILL what is left after 10 s.
  for pid in "${pids[@]}"; do kill -TERM -- "-$pid" 2>/dev/null || true; done
  for _ in $(seq 100); do
    alive=false
    for pid in "${pids[@]}"; do kill -0 "$pid" 2>/dev/null && alive=true; done
    [ "$alive" = true ] || break
    sleep 0.1
  done
  for pid in "${pids[@]}"; do kill -KILL -- "-$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  if [ "$code" -eq 0 ]; then rm -rf "$logs"; fi
  exit "$code"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

spin_param=()
if [ -n "$spin" ]; then
  spin_param=(-p "spin:=[$(echo "$spin" | sed "s/[^,][^,]*/'&'/g")]")
fi
start imu_aggregator ufo_estimation imu_aggregator --ros-args \
  --params-file "$configs/imu_aggregator.yaml" -p "num_propelling_modules:=$num_rotors" \
  -p reliability:=reliable
start calibration ufo_estimation calibration --ros-args \
  --params-file "$configs/calibration.yaml" -p "modules_file:=$modules" \
  -p "output_file:=$out" -p "overwrite:=$force" "${spin_param[@]}"
# The replay's own output (start, the player's progress, finish) goes to the terminal.
setsid "$run" ufo_estimation calibration_replay run "$bag" --rate "$rate" --logs "$logs" &
replay=$!
names+=(calibration_replay); pids+=("$replay")
while kill -0 "$replay" 2>/dev/null; do
  for k in 0 1; do
    if ! kill -0 "${pids[$k]}" 2>/dev/null; then
      echo "$me: the ${names[$k]} node exited: $(tail -n 1 "$logs/${names[$k]}.log") (logs: $logs)" >&2
      exit 1
    fi
  done
  sleep 0.2
done
code=0
wait "$replay" || code=$?
[ "$code" -eq 0 ] || exit "$code"
echo "$me: calibration written to $out"
