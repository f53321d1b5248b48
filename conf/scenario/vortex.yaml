# @package _global_
# The paper's hotspot and start in a solid-body vortex (spatially varying current) that
# carries the hotspot's centre round the paper's circle.
defaults:
  - override /env/current: vortex
  - override /env/field: hotspot

env:
  name: vortex
robot:
  start: [-20.0, -40.0]
  heading: 1.5707963267948966
