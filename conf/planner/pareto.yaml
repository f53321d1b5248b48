# Pareto MCTS: [hotspot(current estimate), ARV], Pareto-UCB selection (Eq. 5).
kind: pareto
final: pareto_front
