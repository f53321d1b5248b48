# @package _global_
# The paper's hotspot and start in the double gyre: the hotspot, near the divide between the
# gyres, is carried along the bottom of the left gyre and up its side.
defaults:
  - override /env/current: double_gyre
  - override /env/field: hotspot

env:
  name: double_gyre
robot:
  start: [-20.0, -40.0]
  heading: 1.5707963267948966
