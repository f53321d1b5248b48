#!/usr/bin/env bash
# Find it, keep it, find it again: Pareto MCTS and MPTS over 20 seeds with the paper's objectives
# (planner.reach=none planner.information=arv) and with the new ones (reach=beacon,
# information=interest: MPTS's defaults), in 15 settings: the paper's world, the four other worlds, three far starts, the
# kidnapped robot (window and transport), and each model with a perfect forecast and the default
# error. 1,200 missions (about an hour on 2 cores), then one markdown table of paired comparisons (docs/robustness.md,
# docs/models.md) and the figures of each setting.
#   scripts/reach_study.sh [OUT]            (JOBS=N for N parallel jobs; default: every core)
set -euo pipefail
cd "$(dirname "$0")/.."
make --quiet .venv/.installed
out="${1:-outputs/reach/$(date +%Y-%m-%d_%H-%M-%S)}"
start=$(date +%s)
papers=(planner.reach=none planner.information=arv)
options=(planner.reach=beacon planner.information=interest)
launcher=(hydra/launcher=joblib "hydra.launcher.n_jobs=${JOBS:--1}")

sweep() {  # NAME OVERRIDES...: the same sweep with the paper's objectives and with the new ones
    local name=$1
    shift
    for objectives in papers options; do
        local -n set="$objectives"
        .venv/bin/stmcts run -m planner=pareto,mpts "seed=range(0,20)" "$@" "${set[@]}" "${launcher[@]}" \
            "hydra.sweep.dir=$out/$name/$objectives"
    done
}

sweep paper_world
sweep vortex scenario=vortex
sweep double_gyre scenario=double_gyre
sweep two_hotspots scenario=two_hotspots
sweep diffusing scenario=diffusing
sweep far_nw "robot.start=[-60,60]"
sweep far_ne "robot.start=[60,60]"
sweep far_centre "robot.start=[0,0]"
sweep kidnapped robot.relocate_at=20
sweep kidnapped_transport robot.relocate_at=20 model=transport
for model in window transport spacetime; do
    sweep "${model}_perfect" "model=$model" forecast.noise_std=0
done
sweep transport model=transport
sweep spacetime model=spacetime

{
    echo "| setting | planner | mean RMSE, paper's → new objectives (p) | mean distance [m] (p) | lost fraction | lost for good | never found | re-acquired ≤ 12 steps |"
    echo "|---|---|---|---|---|---|---|---|"
    for dir in "$out"/*/; do
        .venv/bin/python scripts/compare_runs.py "$dir/papers" "$dir/options" --markdown "$(basename "$dir")"
    done
} > "$out/table.md"
for dir in "$out"/*/; do
    .venv/bin/stmcts plot "$dir" --out "$dir/figures" > /dev/null
done
cat "$out/table.md"
echo "study took $(( $(date +%s) - start )) s; runs in $out, the table in $out/table.md"
