#!/usr/bin/env bash
# The forecast-error sensitivity study end to end: 640 missions, then the sensitivity figure and
# table (summary.md: one group per error model and noise level, paired tests against MPTS).
#   scripts/forecast_sensitivity.sh [extra Hydra overrides...]
set -euo pipefail
cd "$(dirname "$0")/.."
make --quiet .venv/.installed
out="outputs/forecast_sensitivity/$(date +%Y-%m-%d_%H-%M-%S)"
start=$(date +%s)
.venv/bin/stmcts run +experiment=forecast_sensitivity "hydra.sweep.dir=$out" "$@"
.venv/bin/stmcts plot "$out" --out "$out/figures"
echo "sweep took $(( $(date +%s) - start )) s; runs in $out, figures and summary in $out/figures"
