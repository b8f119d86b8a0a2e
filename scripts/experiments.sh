#!/usr/bin/env bash
# Regenerates docs/experiments.md and docs/figures/: the paper's hover flights on A-F, the
# ablation, and 100 random platforms, in parallel across cores. Extra arguments go to
# `ufo_sim experiments` (--quick, --workers N, --out DIR).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
exec "$root/scripts/run" ufo_sim experiments "$@"
