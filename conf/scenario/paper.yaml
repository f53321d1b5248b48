# @package _global_
# The paper's world (Sec. V-A): one hotspot at (0, -50) carried round a 48 m circle by a
# uniform current turning once per 60 steps; the robot starts at (-20, -40) facing north.
defaults:
  - override /env/current: rotating
  - override /env/field: hotspot

env:
  name: paper
robot:
  start: [-20.0, -40.0]
  heading: 1.5707963267948966
