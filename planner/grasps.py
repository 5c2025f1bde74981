"""``StableGraspPlanner``: the baseline (Seon et al.), A* over stable lattice configurations.

Nodes are lattice configurations ``(θ index, contacts, park codes, resting)`` with finger labels,
exactly :class:`~micromanip_env.lattice.LatticeState`; edges are one rotation step, one attach,
one detach or the lift (DESIGN §3.1), generated lazily from the stability tables when a node is
expanded. The heuristic ``w_rot·ρ·|θ_goal − θ_k|`` is admissible (every plan must still turn the
object that far); ``heuristic=False`` gives Dijkstra.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any

import numpy as np

from micromanip_env.hand import HandModel
from micromanip_env.lattice import (
    ATTACH,
    DETACH,
    LIFT,
    ROTATE_CCW,
    ROTATE_CW,
    ROTATE_TO_GOAL,
    LatticeRules,
    LatticeState,
)

from .plan import (
    Plan,
    QueryBounds,
    no_plan,
    plan_from_actions,
)
from .query import expansions_exhausted, time_exhausted
from .settings import PlannerSettings

__all__ = ["StableGraspPlanner"]

Key = tuple[int, tuple, tuple, bool]  # (k, contacts, parks, resting)
_GOAL: Key = (0, (), (), False)


class StableGraspPlanner(PlannerSettings):
    """Lazy A* over the stable-grasp lattice graph (the baseline).

    :param model: the hand model.
    :param w_rot: rotation weight of the cost ``w_rot·ρ·|Δθ|`` (≥ 0).
    :param max_expansions: expansion budget per query.
    :param time_budget: wall-clock budget per query, s.
    :param heuristic: use the admissible heuristic (``False``: Dijkstra, ``h = 0``).
    :param detours: attach paths keep ``2r`` from the other fingers and cost the way around
        them (:class:`~micromanip_env.lattice.LatticeRules`; the default), each evaluated as it is
        relaxed.
    """

    name = "stable-grasp"

    def __init__(
        self, model: HandModel, w_rot: float = 0.01, max_expansions: int = 5_000_000,
        time_budget: float = 120.0, heuristic: bool = True, detours: bool = True,
    ) -> None:
        super().__init__(model, w_rot, max_expansions, time_budget, heuristic, detours)

    def plan(self, theta_goal: float, start: LatticeState | None = None) -> Plan:
        """The cheapest plan from ``start`` (default: the rest start) to ``theta_goal``.

        :param theta_goal: goal orientation, rad.
        :param start: a lattice state (resting or held, any parks).
        :returns: the :class:`Plan`, or a no-plan result with its reason.
        """
        stats: dict[str, Any] = {"planner": self.name}
        query = self._open_query(theta_goal, start, stats)
        if isinstance(query, Plan):
            return query
        start, bounds = query
        t0 = time.perf_counter()
        result, reason, counts = self._search(bounds, start, t0)
        stats.update(counts, seconds=time.perf_counter() - t0)
        if result is None:
            return no_plan(reason, stats)
        actions, cost = result
        return plan_from_actions(self.rules, start, actions, float(theta_goal), cost, stats)

    # -- search ----------------------------------------------------------------------------------
    def _search(self, bounds: QueryBounds, start: LatticeState, t0: float):
        search = _GraspSearch(self.rules, bounds, self.heuristic)
        root: Key = (start.k, start.contacts, start.parks, start.resting)
        search.push(root, 0.0, None, -1)
        heap, best, closed = search.heap, search.best, search.closed
        expansions = 0
        while heap:
            _, _, key = heapq.heappop(heap)
            g = best[key]
            if key == _GOAL:
                return (search.actions(), g), "", search.counts(expansions)
            if key in closed:
                continue
            closed.add(key)
            expansions += 1
            if expansions > self.max_expansions:
                return None, expansions_exhausted(self.max_expansions), search.counts(expansions)
            # the clock at every expansion: with the paths around the other fingers one expansion
            # may price a whole row of attaches (tens of ms)
            if time.perf_counter() - t0 > self.time_budget:
                return None, time_exhausted(self.time_budget), search.counts(expansions)
            if key[3]:
                search.expand_resting(key, g)
            else:
                search.expand_held(key, g)
        return None, bounds.unreachable_reason(), search.counts(expansions)


class _GraspSearch:
    """Open list, costs and the lazy successor generator of one baseline query."""

    def __init__(self, rules: LatticeRules, bounds: QueryBounds, use_heuristic: bool) -> None:
        self.rules, self.tables, self.bounds = rules, rules.tables, bounds
        self.n = rules.n_samples
        self.w_rho = rules.w_rot * rules.rho
        self.step = self.w_rho * rules.dtheta
        self.use_heuristic = use_heuristic
        self.best: dict[Key, float] = {}
        self.parent: dict[Key, tuple[Key | None, int]] = {}
        self.heap: list[tuple[float, int, Key]] = []
        self.closed: set[Key] = set()
        self.counter = 0
        self.relaxed = 0

    def h(self, k: int) -> float:
        if not self.use_heuristic:
            return 0.0
        return self.w_rho * abs(self.bounds.theta_goal - k * self.rules.dtheta)

    def push(self, key: Key, g: float, parent: Key | None, action: int) -> None:
        self.relaxed += 1
        if g < self.best.get(key, math.inf):
            self.best[key] = g
            self.parent[key] = (parent, action)
            self.counter += 1
            heapq.heappush(self.heap, (g + (0.0 if key == _GOAL else self.h(key[0])), self.counter, key))

    def expand_resting(self, key: Key, g: float) -> None:
        rules = self.rules
        k, contacts, parks, _ = key
        present = tuple(j for j in contacts if j is not None)
        if rules.model._can_pick_up(present):
            self.push((k, contacts, parks, False), g, key, LIFT)
        state = LatticeState(k, contacts, parks, True, 0.0)
        for f in range(3):
            if contacts[f] is not None and rules.can_detach(state, f):
                self.push((k, _put(contacts, f, None), _put(parks, f, contacts[f]), True),
                          g + rules.detach_cost, key, DETACH + f)
        for f in range(3):
            if contacts[f] is not None:
                continue
            for j, c in self._attach_costs(state, f, np.flatnonzero(rules.attach_mask(state, f))):
                self.push((k, _put(contacts, f, j), _put(parks, f, None), True), g + c, key, ATTACH + f * self.n + j)

    def expand_held(self, key: Key, g: float) -> None:
        rules, tables, bounds = self.rules, self.tables, self.bounds
        k, contacts, parks, _ = key
        present = tuple(j for j in contacts if j is not None)
        direction = bounds.goal_direction(k)
        state = LatticeState(k, contacts, parks, False, 0.0)

        def rolls(d: int) -> bool:
            return rules.model._can_roll(present, d) and (len(present) == 3 or rules._roll_clear(state, d))

        if direction == 0:
            self.push(_GOAL, g, key, -1)
        elif direction is not None and rolls(direction):
            self.push(_GOAL, g + bounds.final_cost(k, self.w_rho), key, ROTATE_TO_GOAL)
        for d, action in ((1, ROTATE_CCW), (-1, ROTATE_CW)):
            if bounds.k_min <= k + d <= bounds.k_max and rolls(d):
                rolled = tuple(None if j is None else (j - d) % self.n for j in contacts)
                self.push((k + d, rolled, parks, False), g + self.step, key, action)
        if len(present) == 3:
            for f in range(3):
                rest = tuple(j for i, j in enumerate(contacts) if i != f)
                if rules.detach3[rest[0], rest[1], contacts[f]]:
                    self.push((k, _put(contacts, f, None), _put(parks, f, contacts[f]), False),
                              g + rules.detach_cost, key, DETACH + f)
            return
        f = next(i for i in range(3) if contacts[i] is None)
        for j, c in self._attach_costs(state, f, np.flatnonzero(tables.stable3[present[0], present[1]])):
            self.push((k, _put(contacts, f, j), _put(parks, f, None), False), g + c, key, ATTACH + f * self.n + j)

    def _attach_costs(self, state: LatticeState, finger: int, samples: np.ndarray) -> list[tuple[int, float]]:
        """``(sample, cost)`` of attaching ``finger`` at each of ``samples`` (µm)."""
        return list(zip(samples.tolist(), self.rules.attach_costs(state, finger, samples).tolist(), strict=True))

    def counts(self, expansions: int) -> dict[str, int]:
        return {"nodes": len(self.best), "edges": self.relaxed, "expansions": expansions}

    def actions(self) -> list[int]:
        out = []
        key = _GOAL
        while True:
            par, action = self.parent[key]
            if par is None:
                break
            if action >= 0:
                out.append(action)
            key = par
        return out[::-1]


def _put(values: tuple, index: int, value: int | None) -> tuple:
    return tuple(value if i == index else v for i, v in enumerate(values))


