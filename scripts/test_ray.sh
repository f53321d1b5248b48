#!/usr/bin/env bash
# `make test-ray`: a tiny sweep on a one-machine Ray cluster, then the figures, then stop Ray.
# Uses its own environment (.venv-ray): the Ray launcher pins cloudpickle<3 and joblib<1.6.
set -euo pipefail
cd "$(dirname "$0")/.."
RAY=.venv-ray/bin
out=$(mktemp -d)
trap '"$RAY/ray" stop > /dev/null 2>&1 || true; rm -rf "$out"' EXIT
"$RAY/ray" start --head --num-cpus 2 --disable-usage-stats > /dev/null
"$RAY/stmcts" run -m hydra/launcher=ray_cluster planner=uct,pareto,mpts seed=0,1 \
    mission.steps=2 mission.actions_per_step=2 planner.iterations=5 "hydra.sweep.dir=$out/sweep"
"$RAY/stmcts" plot "$out/sweep" --out "$out/figs" > "$out/plot.txt"
for planner in UCT "Pareto MCTS" MPTS; do
    grep -q "| $planner | 2 |" "$out/figs/summary.md" || { echo "test-ray: $planner missing from the summary" >&2; exit 1; }
done
n=$(grep -l '"status": "completed"' "$out"/sweep/*/manifest.json | wc -l)
[ "$n" -eq 6 ] || { echo "test-ray: $n of 6 jobs completed" >&2; exit 1; }
echo "test-ray: 6 jobs on a one-machine Ray cluster completed and plotted"
