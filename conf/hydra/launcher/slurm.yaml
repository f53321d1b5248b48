# Slurm via Submitit, sized for this workload: one mission is a single-threaded process of about
# 5 s and ~360 MB (make bench, docs/speed.md), so one CPU and 1 GB per task, one array task per job.
#   stmcts run -m hydra/launcher=slurm planner=uct,pareto,mpts seed='range(0,1000)' \
#       hydra.launcher.partition=<yours>
defaults:
  - submitit_slurm

cpus_per_task: 1
tasks_per_node: 1
mem_gb: 1
# a mission takes ~5 s here (a long-memory model ~20 s); 10 minutes leaves room for slow nodes,
# bigger budgets and a busy file system
timeout_min: 10
array_parallelism: 256
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
# BLAS threads follow the CPUs the job was given (the CLI's default of 1 would otherwise carry over)
setup:
  - export OMP_NUM_THREADS=$SLURM_CPUS_PER_TASK OPENBLAS_NUM_THREADS=$SLURM_CPUS_PER_TASK MKL_NUM_THREADS=$SLURM_CPUS_PER_TASK
