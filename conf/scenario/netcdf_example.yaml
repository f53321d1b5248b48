# @package _global_
# Real-shaped water from files (stmcts/data/netcdf_example, written by
# scripts/make_netcdf_example.py): the truth is a nowcast, the forecast one issued days earlier
# (the tide 40 min late and 15% weak, an eddy 600 m off and 25% weak), so the forecast error is
# the difference of two model runs, coherent in space and time. The 150 m field stands for 6 km
# of water, 500 s a step: the tide carries the hotspot about 3 field metres a step.
defaults:
  - override /env/current: file
  - override /env/field: hotspot

env:
  name: netcdf_example
  current:
    path: pkg:netcdf_example/truth.nc
    centre: [-70.70, 41.50]
    box_size: 6000.0
    seconds_per_step: 500.0
forecast:
  kind: file
  noise_std: 0.0  # the forecast's error is the files' difference; add a synthetic one on top if wanted
  file:
    _target_: stmcts.world.netcdf.FileCurrent
    path: pkg:netcdf_example/forecast.nc
    centre: ${env.current.centre}
    box_size: ${env.current.box_size}
    start: ${env.current.start}
    seconds_per_step: ${env.current.seconds_per_step}
    domain: ${env.bounds}
    steps: ${mission.steps}
robot:
  start: [-20.0, -40.0]
  heading: 1.5707963267948966
