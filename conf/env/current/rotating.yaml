# The paper's current (Eq. 9 without noise): uniform, speed 5 m/step, turning once per period.
_target_: stmcts.world.currents.RotatingUniformCurrent
speed: 5.0  # [m per time step]
period: 60  # [time steps per revolution]
