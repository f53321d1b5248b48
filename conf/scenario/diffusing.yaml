# @package _global_
# The paper's world with a spreading hotspot (variance doubling over the mission, mass kept).
defaults:
  - override /env/current: rotating
  - override /env/field: diffusing

env:
  name: diffusing
robot:
  start: [-20.0, -40.0]
  heading: 1.5707963267948966
