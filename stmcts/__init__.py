"""stmcts: spatiotemporal informative planning with UCT, Pareto MCTS and model-predictive tree
search (Chen & Liu). See README.md; the mission runs with ``stmcts run``."""

__version__ = "0.1.0"
