"""Release of the resting phase's lift states into the held search, in order of ``f``.

The resting tree (:mod:`planner.resting`) settles lift states in order of their cost ``g``; a
query releases them into the open list in order of ``(f, index)`` when the open list's ``f``
reaches theirs (:class:`SettledSeeds`, a part of :class:`~planner.search.LabelFreeSearch`),
walking an order of them by a goal-cell bound of ``f`` that is kept on the tree, so that only
those near the released ones are scored exactly.
"""

from __future__ import annotations

import heapq
import math
from typing import Any

import numpy as np

from micromanip_env.lattice import LatticeRules

from . import _kernels
from .graph import StableRotationGraph
from .plan import GOAL_EPS, QueryBounds
from .resting import RestingTree

__all__ = ["SettledSeeds", "covered_many"]


def covered_many(bounds: QueryBounds, k_lo: np.ndarray, k_hi: np.ndarray) -> np.ndarray:
    """:meth:`QueryBounds.covered` over arrays of lattice spans."""
    d, goal = bounds.dtheta, bounds.theta_goal
    return (k_lo * d - GOAL_EPS <= goal) & (goal <= k_hi * d + GOAL_EPS)


def _seed_columns(tree: RestingTree | None, graph: StableRotationGraph, rules: LatticeRules,
                  table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Goal-independent columns of a resting tree's lift-state table, kept on the tree until it
    grows: chain rows, lengths, park slot of the seed bound and the one-edge bound."""
    cached = tree.derived if tree is not None else {}
    if cached.get("n") == len(table["g"]):
        return cached
    tri = table["tri"]
    tri_node, pair_node = np.where(tri, table["node"], 0), np.where(tri, 0, table["node"])
    park = np.where(tri, 0, table["park"])
    orders = cached.get("orders", {})  # built for a prefix of the lift states: kept as it grows
    cached.clear()
    cached.update(
        n=len(table["g"]), tri_node=tri_node, pair_node=pair_node,
        length=np.where(tri, graph.tri_length[tri_node], graph.pair_length[pair_node]),
        slot=np.where(park >= rules.n_samples, park - rules.n_samples, 3),
        out=np.where(tri, rules.detach_cost, graph.pair_out_cost[pair_node, park]), orders=orders,
    )
    return cached


_ORDERS_KEPT = 16  #: seed orders kept per resting tree (one per start index, goal index, table use)


class SettledSeeds:
    """The lift states settled before a query, released in order of ``f`` (mixin of the
    search: it provides ``tree``, ``graph``, ``rules``, ``bounds``, ``gait``, ``start_k``,
    ``goal_index``, ``use_heuristic``, ``_theta_h`` and ``_enter_held``)."""

    tree: RestingTree | None
    graph: StableRotationGraph
    rules: LatticeRules
    bounds: QueryBounds
    gait: Any
    start_k: int
    goal_index: int
    use_heuristic: bool
    seed_index: int
    seed_settled: int
    seed_rows: dict[str, np.ndarray]
    seed_fixed: dict[str, Any]
    seed_heap: list[tuple[float, int]]
    seed_walk: dict[str, Any]
    seed_cursor: int
    theta_h0: float

    def _theta_h(self, k: int) -> float:  # pragma: no cover - provided by the search
        raise NotImplementedError

    def _enter_held(self, *args: Any) -> None:  # pragma: no cover - provided by the search
        raise NotImplementedError

    def _order_settled_seeds(self) -> None:
        """Prepare the release of the lift states the resting tree has already settled, in
        order of ``(f, index)``. Without the heuristic ``f = g``, their order. With it, ``f =
        g + w_rot·ρ·|θ_goal − θ_start| + B`` where the chain does not hold the goal, ``B``
        depending on the goal only through its lattice index: per start index, goal index and
        table use, the lift states are sorted once by ``g + B`` (kept on the tree) and walked
        in that order while ``g + B`` could undercut the cheapest exact ``f`` waiting in a
        heap; those whose chain may hold the goal, and those settled since, are scored
        exactly (:func:`~planner._kernels.seed_bounds`) and wait in the heap from the start."""
        tree = self.tree
        assert tree is not None
        rows = self.seed_rows = tree.seed_table(self.graph)
        n = self.seed_index = self.seed_settled = len(rows["g"])
        self.theta_h0 = self._theta_h(self.start_k)
        self.seed_cursor = 0
        self.seed_heap = []
        if not self.use_heuristic:
            self.seed_fixed = {}
            self.seed_walk = {"order": None, "n": n}
            return
        fixed = self.seed_fixed = _seed_columns(tree, self.graph, self.rules, rows)
        walk = self._seed_order(fixed, rows)
        self.seed_walk = walk
        exact = np.concatenate([walk["maybe"], np.arange(walk["n"], n, dtype=np.int64)])
        if len(exact):
            f = self._seed_f(exact)
            keep = np.flatnonzero(np.isfinite(f))
            self.seed_heap = list(zip(f[keep].tolist(), exact[keep].tolist(), strict=True))
            heapq.heapify(self.seed_heap)

    def _seed_order(self, fixed: dict[str, Any], rows: dict[str, np.ndarray]) -> dict[str, Any]:
        """The lift states in order of ``g + B`` for this query's start index, goal index and
        table use (and search bound, for a goal inside its lattice cell; kept on the tree, rebuilt
        once many lift states have been settled since), less those whose chain may hold the goal
        where that depends on more than the goal's cell."""
        gait, b, gi = self.gait, self.bounds, self.goal_index
        # strictly inside its lattice cell, the goal is held by a chain spanning the cell: then
        # it is known which chains hold it (B = 0 for them) and every lift state is walked
        margin = 4 * GOAL_EPS + 1e-9 * max(1.0, abs(b.theta_goal))
        interior = gi * b.dtheta + margin < b.theta_goal < (gi + 1) * b.dtheta - margin
        key = (self.start_k, gi, gait is not None) + ((b.k_min, b.k_max) if interior else ())
        orders = fixed["orders"]
        walk = orders.pop(key, None)
        n = len(rows["g"])
        if walk is None or n - walk["n"] > 256 + walk["n"] // 32:  # (re)built when many are new
            empty3 = np.zeros((1, 1, 1), dtype=np.float32)
            bound = _kernels.seed_gait_bounds(
                rows["pos"], rows["tri"], fixed["tri_node"], fixed["pair_node"], fixed["slot"], fixed["out"],
                self.start_k, self.goal_index, gait.offset_lo if gait is not None else 0,
                gait.tri if gait is not None else empty3[0], gait.pair_seed if gait is not None else empty3,
                gait is not None,
            )
            k0 = self.start_k - rows["pos"]
            if interior:
                covered = (np.maximum(k0, b.k_min) <= gi) & (np.minimum(k0 + fixed["length"] - 1, b.k_max) >= gi + 1)
                bound[covered] = 0.0
                maybe = np.zeros(len(k0), dtype=bool)
            else:  # a chain can hold the goal only when it reaches the goal's cell (margin 2)
                maybe = (k0 <= gi + 2) & (k0 + fixed["length"] - 1 >= gi - 2)
            key_f = rows["g"] + bound
            rest = np.flatnonzero(~maybe & np.isfinite(key_f))
            order = rest[np.argsort(key_f[rest])]
            walk = {"n": n, "order": order, "key": key_f[order], "bound": bound,
                    "maybe": np.flatnonzero(maybe)}
        orders[key] = walk  # most recently used last
        while len(orders) > _ORDERS_KEPT:
            orders.pop(next(iter(orders)))
        return walk

    def _seed_f(self, index: np.ndarray) -> np.ndarray:
        """``f`` lower bounds of the settled lift states ``index`` (``inf``: no plan)."""
        rows = self.seed_rows
        fixed, b, gait = self.seed_fixed, self.bounds, self.gait
        empty3 = np.zeros((1, 1, 1), dtype=np.float32)
        return _kernels.seed_bounds(
            rows["g"][index], rows["pos"][index], rows["tri"][index], fixed["tri_node"][index],
            fixed["pair_node"][index], fixed["slot"][index], fixed["out"][index], fixed["length"][index],
            self.start_k, b.k_min, b.k_max, b.dtheta, b.theta_goal, GOAL_EPS, self.goal_index,
            gait.offset_lo if gait is not None else 0, gait.tri if gait is not None else empty3[0],
            gait.pair_seed if gait is not None else empty3, gait is not None, self.theta_h0,
        )

    def _next_settled_f(self) -> float:
        """``f`` of the next settled lift state to release (``inf`` when none is left)."""
        if self.tree is None:
            return math.inf
        walk, heap = self.seed_walk, self.seed_heap
        order = walk["order"]
        if order is None:  # without the heuristic: f = g, in order
            return float(self.seed_rows["g"][self.seed_cursor]) if self.seed_cursor < walk["n"] else math.inf
        top = heap[0][0] if heap else math.inf
        key, bound, g = walk["key"], walk["bound"], self.seed_rows["g"]
        r = self.theta_h0
        cursor, n = self.seed_cursor, len(order)
        # f = (g + r) + B lowered by 1e-9 relative (seed_bounds) ≥ this bound of g + B
        while cursor < n and (float(key[cursor]) + r) * (1 - 4e-9) - 4e-9 <= top:
            i = int(order[cursor])
            cursor += 1
            f = float(g[i]) + r
            f += float(bound[i])
            f -= 1e-9 * max(1.0, abs(f))
            heapq.heappush(heap, (f, i))
            top = heap[0][0]
        self.seed_cursor = cursor
        return top

    def _release_settled_seed(self) -> None:
        assert self.tree is not None
        if self.seed_walk["order"] is None:
            index = self.seed_cursor
            self.seed_cursor += 1
        else:
            index = heapq.heappop(self.seed_heap)[1]
        g, (present, parks) = self.tree.seeds[index]
        self._enter_held(present, parks, self.start_k, g, ("r", present, parks), ("lift",))
