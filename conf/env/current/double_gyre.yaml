# The standard double gyre (A = 0.1, eps = 0.25, omega = 2 pi/10 in its own units) stretched
# onto the field: two counter-rotating gyres side by side, their divide swaying; the time scale
# is set so the peak speed is the paper's 5 m/step. See stmcts/world/double_gyre.py.
_target_: stmcts.world.double_gyre.DoubleGyre
domain: ${env.bounds}
peak_speed: 5.0  # [m per time step]
A: 0.1
epsilon: 0.25
omega: 0.6283185307179586  # 2 pi / 10
