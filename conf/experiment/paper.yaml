# @package _global_
# The paper's comparison (Sec. V): 3 planners x 20 seeds at the paper's settings, in parallel.
#   stmcts run +experiment=paper
# Jobs default to every core; pass hydra.launcher.n_jobs=N to change it.
defaults:
  - override /hydra/launcher: joblib

# The paper's literal reading of Eq. (9): forecast noise i.i.d. per grid cell and time step.
forecast:
  error: cell
# The paper's objectives (MPTS's defaults find a lost hotspot again: docs/robustness.md).
planner:
  reach: none
  information: arv

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      planner: uct,pareto,mpts
      seed: range(0,20)
  sweep:
    dir: outputs/paper/${now:%Y-%m-%d_%H-%M-%S}
  launcher:
    n_jobs: -1
