#!/usr/bin/env bash
# Reproduce the paper's comparison end to end: the 60-mission sweep, then its figures and table.
#   scripts/reproduce_paper.sh [extra Hydra overrides...]
# Prints the folder that holds the runs and figures.
set -euo pipefail
cd "$(dirname "$0")/.."
make --quiet .venv/.installed
stamp=$(date +%Y-%m-%d_%H-%M-%S)
out="outputs/paper/$stamp"
start=$(date +%s)
.venv/bin/stmcts run +experiment=paper "hydra.sweep.dir=$out" "$@"
.venv/bin/stmcts plot "$out" --out "$out/figures"
echo "sweep took $(( $(date +%s) - start )) s; runs in $out, figures and summary in $out/figures"
