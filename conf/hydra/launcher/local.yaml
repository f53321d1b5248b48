# Submitit on this machine (the Slurm code path without a cluster): one process per job.
defaults:
  - submitit_local

cpus_per_task: 1
timeout_min: 10
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
