# An existing Ray cluster (`ray start --head` on this machine, or a cluster's head node):
#   stmcts run -m hydra/launcher=ray_cluster planner=uct,pareto,mpts seed='range(0,100)'
# For a private local Ray started by the launcher itself, use hydra/launcher=ray.
defaults:
  - ray

ray:
  init:
    address: auto
    # the plugin otherwise sets an object-store size, which Ray refuses when it only connects
    object_store_memory: null
  remote:
    num_cpus: 1
