# The paper's model: a spatial GP of the last `window` actions' samples (5: one step's worth,
# sliding); null keeps every sample. Hyperparameters: gp.*.
_target_: stmcts.models.window.WindowModel
window: 5  # [actions]
