"""One stable-rotation query (:class:`SearchQuery`): what the compiled search
(:class:`~planner.held.CompiledSearch`) holds besides its kernel: rules, graph, bounds, the
goal's lattice index, the gait table when it covers the query, the budgets, the resting tree of
a resting start, the counters and the reason of a failure."""

from __future__ import annotations

import math
from typing import Any, Self

from micromanip_env.lattice import LatticeRules

from .graph import StableRotationGraph
from .heuristic import GaitHeuristic
from .plan import QueryBounds
from .resting import RestingTree

__all__ = ["SearchQuery"]


def expansions_exhausted(max_expansions: int) -> str:
    """The reason of a query that ran out of its expansion budget."""
    return f"budget exhausted: {max_expansions} expansions"


def time_exhausted(time_budget: float) -> str:
    """The reason of a query that ran out of its time budget."""
    return f"budget exhausted: {time_budget:g} s"


class SearchQuery:
    """What one stable-rotation query holds: the rules, graph and bounds, the goal's floor
    lattice index, the gait table when it covers the query (off-lattice goals within its
    range), the budgets, the resting tree of a resting start and the reason of a failure.

    :param rules: lattice rules.
    :param graph: the stable-rotation graph of ``rules``.
    :param bounds: goal and search bound.
    :param use_heuristic: A* (``True``) or Dijkstra (``False``).
    :param max_expansions: expansion budget.
    :param time_budget: time budget, s.
    :param gait: the gait-cost table (used by A* when it covers the query).
    """

    def __init__(
        self, rules: LatticeRules, graph: StableRotationGraph, bounds: QueryBounds, *,
        use_heuristic: bool, max_expansions: int, time_budget: float, gait: GaitHeuristic | None = None,
    ) -> None:
        self.rules, self.graph, self.bounds = rules, graph, bounds
        self.use_heuristic = use_heuristic
        #: floor of the goal's lattice index; the gait table when it covers this query
        self.goal_index = math.floor(bounds.theta_goal / bounds.dtheta)
        on_lattice = bounds.goal_direction(round(bounds.theta_goal / bounds.dtheta)) == 0
        self.gait = gait if use_heuristic and gait is not None and not on_lattice and gait.covers(
            self.goal_index, bounds.k_min, bounds.k_max) else None
        self.max_expansions, self.time_budget = max_expansions, time_budget
        #: the budgets a "budget exhausted" reason names: the whole query's, where this search
        #: got what an earlier part of the query left (:meth:`whole_budget`)
        self.reported_expansions, self.reported_seconds = max_expansions, time_budget
        self.w_rho = rules.w_rot * rules.rho
        self.step_cost = self.w_rho * rules.dtheta  #: cost of one rotation step
        #: with ``w_rot > 0`` a node's entry position is part of the state (it fixes later rotation
        #: costs); so it is where a parked finger cuts a 2-finger rolling (the entry fixes the run)
        self.keep_entry = rules.w_rot > 0 or graph.has_pair_blocks
        #: open-list bucket: ``f`` rounded down to it, deepest first among near-equal ``f`` (see ``run``)
        self.bucket = rules.detach_cost / 32 if rules.detach_cost > 0 else 1.0
        self.tree: RestingTree | None = None
        self.tree_expansions0 = 0
        self.expansions = 0
        self.relaxed = 0
        self.nodes = 0
        self.exhausted = ""

    def use_tree(self, tree: RestingTree | None) -> RestingTree:
        """Search from a resting start: the planner's resting tree rooted at it."""
        if tree is None:
            raise ValueError("a resting start needs its resting tree (StableRotationPlanner keeps one per start)")
        self.tree, self.tree_expansions0 = tree, tree.expansions
        return tree

    def _theta_h(self, k: int) -> float:
        if not self.use_heuristic:
            return 0.0
        return self.w_rho * abs(self.bounds.theta_goal - k * self.bounds.dtheta)

    def whole_budget(self, max_expansions: int, time_budget: float) -> Self:
        """Name the query's whole budgets in a "budget exhausted" reason (this search may have
        been given what is left of them); returns ``self``."""
        self.reported_expansions, self.reported_seconds = max_expansions, time_budget
        return self

    def exhausted_expansions(self) -> str:
        return expansions_exhausted(self.reported_expansions)

    def exhausted_time(self) -> str:
        return time_exhausted(self.reported_seconds)

    def failure_reason(self) -> str:
        return self.exhausted or self.bounds.unreachable_reason()

    def stats(self, seconds: float) -> dict[str, Any]:
        """``nodes``: search states created (the goal included); ``edges``: edges relaxed."""
        tree = self.tree
        grown = tree.expansions - self.tree_expansions0 if tree is not None else 0
        return {
            "nodes": self.nodes, "edges": self.relaxed, "expansions": self.expansions,
            "resting_expansions": grown, "resting_tree_size": tree.size if tree else 0,
            "seconds": seconds,
        }
