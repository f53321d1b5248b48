# A current read from a NetCDF file (CF conventions): stmcts/world/netcdf.py. Point it at a real
# product by overriding path, centre and start (and u/v if the names are unusual).
_target_: stmcts.world.netcdf.FileCurrent
path: pkg:netcdf_example/truth.nc  # a file path (relative: to the folder you run in); pkg:NAME is a file shipped in stmcts/data/
u: u  # variable names; CF standard names (eastward_sea_water_velocity, ...) and uo/vo, water_u/water_v are recognised
v: v
centre: [-70.70, 41.50]  # the field's centre: (lon, lat) [deg], or (x, y) [m] for an x/y file
box_size: null  # [m] of water the field's width stands for, in [1, 2e7]; null: the field's own width
start: null  # ISO time of step 0; null: the file's first time
seconds_per_step: 12.5  # [s]; a robot at 1 m/s covers a step's 12.5 m
domain: ${env.bounds}
steps: ${mission.steps}
depth_index: 0  # the level, if the variables have a depth axis: 0 (the first) to its size - 1
