#!/usr/bin/env bash
# Set-up, build and every test: core unit tests, in-process node tests, the launch-file check and
# the end-to-end sim-in-the-loop run. Non-zero exit on any failure. Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
cd "$root"
# A private DDS domain per run keeps a developer's running graph out of the tests.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 90) + 10 ))}"
# One worker per core, a test file per worker at a time (a file's module fixtures run once).
exec python -m pytest -ra -n auto --dist loadfile "$@"
