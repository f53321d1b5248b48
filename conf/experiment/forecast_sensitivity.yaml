# @package _global_
# How much does an imperfect forecast cost? Pareto MCTS (which ignores the forecast) and MPTS
# over 20 seeds, the forecast error's std swept from 0 to 4 m/step (the current itself is
# 5 m/step) and on to 8 and 16, under a coherent error field (L = 30 m) and a uniform bias.
#   stmcts run +experiment=forecast_sensitivity        (640 missions; scripts/forecast_sensitivity.sh plots them)
defaults:
  - override /hydra/launcher: joblib

forecast:
  error_lengthscale: 30.0
# The paper's objectives, as the study was measured (docs/forecast-error.md).
planner:
  reach: none
  information: arv

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      planner: pareto,mpts
      forecast.error: field,bias
      forecast.noise_std: 0,0.25,0.5,1,2,4,8,16
      seed: range(0,20)
  sweep:
    dir: outputs/forecast_sensitivity/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra:runtime.choices.planner}_${forecast.error}_std${forecast.noise_std}_seed${seed}
  launcher:
    n_jobs: -1
