# @package _global_
# Two hotspots in the paper's current; the distance metric is to the nearer one.
defaults:
  - override /env/current: rotating
  - override /env/field: two_hotspots

env:
  name: two_hotspots
robot:
  start: [-20.0, -40.0]
  heading: 1.5707963267948966
