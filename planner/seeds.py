"""Release of the resting phase's lift states into the held search, in order of ``f``.

The resting tree (:mod:`planner.resting`) settles lift states in order of their cost ``g``; a
query scores them (numpy) against its goal only as far as its search reaches, and releases them
into the open list when the open list's ``f`` reaches theirs (:class:`SettledSeeds`, a part of
:class:`~planner.search.LabelFreeSearch`).
"""

from __future__ import annotations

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
    cached.clear()
    cached.update(
        n=len(table["g"]), tri_node=tri_node, pair_node=pair_node,
        length=np.where(tri, graph.tri_length[tri_node], graph.pair_length[pair_node]),
        slot=np.where(park >= rules.n_samples, park - rules.n_samples, 3),
        out=np.where(tri, rules.detach_cost, graph.pair_out_cost[pair_node, park]),
    )
    return cached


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
    seed_f: np.ndarray
    seed_block: int
    seed_rest: np.ndarray
    seed_pool: list[int]
    seed_cursor: int
    theta_h0: float

    def _theta_h(self, k: int) -> float:  # pragma: no cover - provided by the search
        raise NotImplementedError

    def _enter_held(self, *args: Any) -> None:  # pragma: no cover - provided by the search
        raise NotImplementedError

    def _order_settled_seeds(self) -> None:
        """Prepare the release of the lift states the resting tree has already settled, in
        order of their ``f``. They are settled in order of cost ``g`` and ``f ≥ g + w_rot·ρ·
        |θ_goal − θ_start|``, so they are scored (numpy) in blocks of increasing ``g`` only as
        far as the search reaches; among the scored ones, chunks of the cheapest are selected
        (``argpartition``) and sorted as needed."""
        tree = self.tree
        assert tree is not None
        self.seed_rows = tree.seed_table(self.graph)
        self.seed_index = self.seed_settled = len(self.seed_rows["g"])
        self.seed_f = np.full(self.seed_settled, np.inf)
        self.seed_fixed = _seed_columns(tree, self.graph, self.rules, self.seed_rows) if self.use_heuristic else {}
        self.theta_h0 = self._theta_h(self.start_k)

    def _seed_f(self, lo: int, hi: int) -> np.ndarray:
        """``f`` lower bounds of the settled lift states ``lo … hi − 1`` (``inf``: no plan)."""
        rows = self.seed_rows
        if not self.use_heuristic:
            return rows["g"][lo:hi].copy()
        fixed, b, gait = self.seed_fixed, self.bounds, self.gait
        span = slice(lo, hi)
        empty3 = np.zeros((1, 1, 1), dtype=np.float32)
        return _kernels.seed_bounds(
            rows["g"][span], rows["pos"][span], rows["tri"][span], fixed["tri_node"][span],
            fixed["pair_node"][span], fixed["slot"][span], fixed["out"][span], fixed["length"][span],
            self.start_k, b.k_min, b.k_max, b.dtheta, b.theta_goal, GOAL_EPS, self.goal_index,
            gait.offset_lo if gait is not None else 0, gait.tri if gait is not None else empty3[0],
            gait.pair_seed if gait is not None else empty3, gait is not None, self.theta_h0,
        )

    def _next_settled_f(self) -> float:
        """``f`` of the next settled lift state to release (``inf`` when none is left)."""
        if self.tree is None:
            return math.inf
        g = self.seed_rows["g"]
        while True:
            start = self.seed_block
            lower = (g[start] + self.theta_h0) * (1 - 1e-9) - 1e-9 if start < self.seed_settled else math.inf
            pooled = self.seed_cursor < len(self.seed_pool)
            if pooled and self.seed_f[self.seed_pool[self.seed_cursor]] <= lower:
                return float(self.seed_f[self.seed_pool[self.seed_cursor]])
            if pooled or not len(self.seed_rest):
                if start >= self.seed_settled:
                    return math.inf
                stop = min(self.seed_settled, start + max(64, start))
                self.seed_f[start:stop] = self._seed_f(start, stop)
                block = start + np.flatnonzero(np.isfinite(self.seed_f[start:stop]))
                pooled_rest = np.asarray(self.seed_pool[self.seed_cursor:], dtype=np.int64)
                self.seed_rest = np.concatenate([self.seed_rest, pooled_rest, block])
                self.seed_pool, self.seed_cursor, self.seed_block = [], 0, stop
                continue
            rest = self.seed_rest
            take = min(len(rest), 32)
            if take < len(rest):
                part = np.argpartition(self.seed_f[rest], take - 1)
                chosen, self.seed_rest = rest[part[:take]], rest[part[take:]]
            else:
                chosen, self.seed_rest = rest, rest[:0]
            self.seed_pool = chosen[np.lexsort((chosen, self.seed_f[chosen]))].tolist()
            self.seed_cursor = 0

    def _release_settled_seed(self) -> None:
        assert self.tree is not None
        index = self.seed_pool[self.seed_cursor]
        self.seed_cursor += 1
        g, (present, parks) = self.tree.seeds[index]
        self._enter_held(present, parks, self.start_k, g, ("r", present, parks), ("lift",))
