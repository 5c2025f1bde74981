"""What both planners share: the lattice rules, the search budgets and the heuristic switch
(:class:`PlannerSettings`, the base of :class:`~planner.rotations.StableRotationPlanner` and
:class:`~planner.grasps.StableGraspPlanner`), and the checks every query begins with."""

from __future__ import annotations

import math
from typing import Any

from micromanip_env.hand import HandModel
from micromanip_env.lattice import LatticeRules, LatticeState

from .plan import (
    Plan,
    QueryBounds,
    check_goal,
    check_start,
    empty_plan,
    no_plan,
    start_problem,
    structural_reason,
)

__all__ = ["PlannerSettings", "check_budget"]


def check_budget(max_expansions: int, time_budget: float) -> None:
    """Validate a search budget."""
    if isinstance(max_expansions, bool) or not isinstance(max_expansions, int) or max_expansions < 1:
        raise ValueError(f"max_expansions must be an int ≥ 1, got {max_expansions!r}")
    if not (isinstance(time_budget, int | float) and math.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be a finite number of seconds > 0, got {time_budget!r}")


class PlannerSettings:
    """What both planners hold: the lattice rules (costs, legality; ``detours``: attach paths
    around the other fingers, :class:`~micromanip_env.lattice.LatticeRules`), the search budgets
    and whether the heuristic is used (``False``: Dijkstra)."""

    def __init__(
        self, model: HandModel, w_rot: float, max_expansions: int, time_budget: float, heuristic: bool,
        detours: bool = True,
    ) -> None:
        self.rules = LatticeRules(model, w_rot, detours)
        check_budget(max_expansions, time_budget)
        self.model = model
        self.w_rot = self.rules.w_rot
        self.max_expansions = int(max_expansions)
        self.time_budget = float(time_budget)
        self.heuristic = bool(heuristic)

    def _open_query(self, theta_goal: float, start: LatticeState | None,
                    stats: dict[str, Any]) -> Plan | tuple[LatticeState, QueryBounds]:
        """The checks every query begins with: a real goal (``TypeError`` otherwise) that is
        finite and within :data:`~planner.plan.MAX_GOAL` (``ValueError``), a valid start
        (``ValueError``). Returns the finished :class:`Plan` when no search is needed (a start
        already at the goal, a start or object that cannot begin any plan), else the start and
        the query's bounds."""
        check_goal(theta_goal)
        start = check_start(self.rules, start, float(theta_goal))
        if self.rules.at_goal(start, float(theta_goal)):
            return empty_plan(self.rules, start, stats | {"nodes": 0, "edges": 0, "expansions": 0, "seconds": 0.0})
        reason = start_problem(self.rules, start) or structural_reason(self.rules, start)
        if reason:
            return no_plan(reason, stats)
        return start, QueryBounds.of(self.rules, float(theta_goal), start)
