# @package _global_
# Real water: the Agulhas Bank off Cape Agulhas, South Africa, from GlobCurrent's daily L4
# surface currents (stmcts/data/agulhas, cropped by scripts/make_agulhas.py; credit in its
# SOURCE.md). The 150 m field stands for 75 km of water (1 field m = 500 m) and a step for an
# hour, so the paper's 12.5 field m a step is a vessel at 1.74 m/s and its spill (σ 7.3 field m)
# is 3.7 km in radius. The truth interpolates the daily analyses in time; the forecast holds the
# latest analysis a day old (persistence): a real forecast error, not a synthetic one. The
# coast crosses the box's north-west: land is an obstacle, and the spill stops at it.
# docs/scenarios.md gives every choice and its reason.
defaults:
  - override /env/current: file
  - override /env/field: hotspot

env:
  name: agulhas
  start_scatter: 20.0  # [field m] the spill starts per seed in the disc of 10 km about its mean
  current:
    path: pkg:agulhas/*.nc
    u: eastward_eulerian_current_velocity
    v: northward_eulerian_current_velocity
    units: m s-1  # the files give it as 'Unit', not CF's 'units'
    time_units: days since 1900-01-01
    centre: [20.25, -34.9]
    box_size: 75000.0
    start: "2002-01-03T00:00"  # the first day (with a day's analysis before it) from which 20 spills all stay in the box
    seconds_per_step: 3600.0
  field:
    hotspots:
      - mean: [10.0, -10.0]  # 15 km off the coast
        variance: 53.673  # the paper's (env.field=hotspot's default)
forecast:
  kind: persistence
  latency: 86400.0
  noise_std: 0.0  # the forecast's error is the ocean's change since its analysis; add a synthetic one on top if wanted
  # The law of that error, for forecast.correction=bias (and what a synthetic error added on top
  # would be): one vector for the box, RMS 0.54 m a step, ρ 0.95 a step, as
  # scripts/real_forecast_error.py --first 2002-02-01 measures it on February and March, apart
  # from the January missions
  error: bias
  correction_std: 0.54
  correction_persistence: 0.95
robot:
  start: [-10.0, 0.0]  # the paper's offset from the spill's mean, (-20, +10) field m (10 km west, 5 km north)
  heading: 1.5707963267948966
