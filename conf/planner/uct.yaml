# UCT: ARV only, UCB1 selection (Eq. 11), the root child with the highest mean return.
kind: uct
final: best_mean
