"""UCT: the ARV objective alone, UCB1 selection (Eq. 11), the root child of best mean."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from stmcts.components import nonnegative
from stmcts.planners.search import FinalRule, Selection
from stmcts.planners.tree import TreePlanner


@dataclass
class UCT(TreePlanner):
    """[ARV] with r̄ + c·√(2 ln n / n_k); exploration is c."""

    final: FinalRule = FinalRule.best_mean
    exploration: float = 1.0

    selection: ClassVar[Selection] = Selection.ucb1
    name: ClassVar[str] = "uct"

    def __post_init__(self) -> None:
        super().__post_init__()
        nonnegative("exploration", self.exploration)
