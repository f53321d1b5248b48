"""The simulated world: the grid, the hotspot ground truth, ocean currents, the forecast of the
current and its error models, and the sensor.

Everything here is a pure function of its arguments or a frozen parameter object. Randomness
enters only through ``SeedSequence`` keys (:mod:`stmcts.world.streams`), so that the forecast
error of step t and the sensor noise of sample i of action s at step t are functions of the seed
and those indices alone: UCT, Pareto MCTS and MPTS face the same draws for the same seed
whatever they did before (common random numbers).
"""
