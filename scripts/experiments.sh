#!/usr/bin/env bash
# Regenerates docs/experiments.md and docs/figures/ from issue 9's campaign (both sim profiles,
# ours, the paper's and SE(3) side by side) on Dask distributed: a local cluster on all cores,
# every flight appended to docs/results.jsonl as it finishes (docs/campaign.md). Extra arguments
# go to `ufo_sim experiments` (--quick, --workers N, --scheduler ADDRESS, --out DIR, --resume,
# --report-only, --kinds K,K, --profile P, --algorithm A,A).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
exec "$root/scripts/run" ufo_sim experiments "$@"
