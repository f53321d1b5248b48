# Model-predictive tree search: [hotspot(forecast, tau steps ahead), ARV], Pareto-UCB (Eq. 5).
kind: mpts
final: pareto_front
