"""UCT: the ARV objective alone, UCB1 selection (Eq. 11), the root child of best mean."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from stmcts.components import check, nonnegative
from stmcts.planners.reach import Information, Reach
from stmcts.planners.search import FinalRule, Selection
from stmcts.planners.tree import TreePlanner


@dataclass
class UCT(TreePlanner):
    """[ARV] with r̄ + c·√(2 ln n / n_k); exploration is c. reach and information take the
    paper's values only (UCT has no hotspot objective to steer or weight by): they are keys so
    that one override sets every planner's."""

    final: FinalRule = FinalRule.best_mean
    exploration: float = 1.0
    reach: Reach = Reach.none
    information: Information = Information.arv

    selection: ClassVar[Selection] = Selection.ucb1
    name: ClassVar[str] = "uct"

    def __post_init__(self) -> None:
        super().__post_init__()
        nonnegative("exploration", self.exploration)
        check(str(self.reach) == "none", "reach", str(self.reach), "none (UCT has no hotspot objective)")
        check(str(self.information) == "arv", "information", str(self.information), "arv (UCT has no hotspot objective)")
