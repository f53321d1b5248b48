# The paper's experiment (Chen & Liu, Sec. V-A). Every key and its default lives in
# stmcts/config.py; this file only picks the planner and lays out the output folders.
defaults:
  - schema
  - planner: mpts
  - _self_

hydra:
  job:
    name: stmcts
    chdir: false
  run:
    dir: outputs/runs/${now:%Y-%m-%d_%H-%M-%S}_${planner.kind}_seed${seed}
  sweep:
    dir: outputs/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    # job.num keeps two jobs from ever sharing a folder; planner and seed make it readable.
    subdir: ${hydra.job.num}_${planner.kind}_seed${seed}
