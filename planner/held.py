"""The compiled query of :class:`~planner.rotations.StableRotationPlanner`.

:class:`CompiledSearch` runs the search of :class:`~planner.search.LabelFreeSearch` (the plain
Python reference, selected with ``engine="python"``) in one numba call
(:func:`planner._search_kernels.held_search`): same states, same heuristic, same open-list
order, same stop rule, so the same optimal cost. The goal-independent resting phase stays a
Python Dijkstra tree kept across queries; the kernel reads its settled lift states and asks for
more (the tree grows, the kernel runs again) only when its search reaches the tree's frontier.
The kernel's moves are turned into labelled actions by tracking which finger is where, and the
plan is then replayed once through the lattice rules (:func:`~planner.plan.plan_from_actions`).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from micromanip_env.lattice import (
    LIFT,
    ROTATE_CCW,
    ROTATE_CW,
    LatticeRules,
    LatticeState,
    attach_action,
    detach_action,
)

from . import _search_kernels as kernels
from .graph import StableRotationGraph
from .heuristic import GaitHeuristic
from .plan import GOAL_EPS, QueryBounds, final_action
from .resting import RestingTree
from .search import SearchQuery
from .seeds import _seed_columns

__all__ = ["CompiledSearch", "gait_offsets", "labelled_actions", "seed_orders"]

_MAX_RERUNS = 64  #: resting-tree growth rounds per query (each grows the tree past the need)


def _graph_arrays(graph: StableRotationGraph) -> tuple[np.ndarray, ...]:
    """The graph's arrays in the kernel's argument order (contiguous, kept on the graph)."""
    cached = getattr(graph, "_kernel_arrays", None)
    if cached is None:
        d, a = graph.detach_edges, graph.attach_edges
        arrays = (
            graph.tri_length, graph.pair_length, d["start"], d["q"], d["chain"], d["pos"], d["park"],
            a["start"], a["q"], a["sample"], a["chain"], a["pos"], graph.tri_reach_lo, graph.tri_reach_hi,
            graph.tri_next_cost, graph.pair_reach_lo, graph.pair_reach_hi, graph.pair_out_cost,
            graph.rules.attach_cost_held,
        )
        cached = tuple(np.ascontiguousarray(x) for x in arrays)
        graph._kernel_arrays = cached  # type: ignore[attr-defined]
    return cached


def _max_length(graph: StableRotationGraph) -> int:
    return int(max(graph.tri_length.max(initial=1), graph.pair_length.max(initial=1)))


def seed_orders(tree: RestingTree, gait: GaitHeuristic, graph: StableRotationGraph, start_k: int,
                offsets: range | None = None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The tree's settled lift states in order of their goal-independent ``f`` bound
    (:func:`planner._search_kernels.seed_orders`), per goal offset ``D`` (goal index − start
    index), kept on the tree until it grows. ``offsets``: build these now (default: none, only
    return what is kept).

    :returns: ``{D: (lift-state indices, bounds)}``.
    """
    rows = tree.seed_table(graph)
    columns = _seed_columns(tree, graph, graph.rules, rows)  # first: it resets what is kept when the tree grew
    n = len(rows["g"])
    cached = tree.derived.get("orders")
    if cached is None or cached[0] != n or cached[1] is not gait:
        cached = tree.derived["orders"] = (n, gait, {})
    orders = cached[2]
    wanted = [d for d in (offsets or ()) if d not in orders]
    if wanted:
        lo, hi = min(wanted), max(wanted)
        table = kernels.seed_table_values(
            gait.tri, gait.pair_seed, rows["tri"], columns["tri_node"], columns["pair_node"], columns["slot"],
            rows["pos"], lo, hi - lo + 1, gait.offset_lo,
        )
        start, idx, bound = kernels.seed_orders(table, rows["g"], columns["out"], rows["pos"], columns["length"], lo)
        for d in wanted:
            r = d - lo
            orders[d] = (idx[start[r]:start[r + 1]], bound[start[r]:start[r + 1]])
    return orders


def gait_offsets(gait: GaitHeuristic, start_k: int) -> range:
    """The goal offsets ``D`` of every goal the gait table covers (``|θ_goal| ≤ max_goal``)."""
    top = math.ceil(gait.max_goal / gait.graph.rules.dtheta) + 1
    return range(-top - start_k, top - start_k + 1)


class CompiledSearch(SearchQuery):
    """One query of the stable-rotation search, compiled (see the module docstring; parameters
    of :class:`~planner.search.SearchQuery`)."""

    def __init__(
        self, rules: LatticeRules, graph: StableRotationGraph, bounds: QueryBounds, *,
        use_heuristic: bool, max_expansions: int, time_budget: float, gait: GaitHeuristic | None = None,
    ) -> None:
        super().__init__(rules, graph, bounds, use_heuristic=use_heuristic, max_expansions=max_expansions,
                         time_budget=time_budget, gait=gait)
        self.nodes = self.runs = 0

    def _seeds(self, start: LatticeState, present: tuple[int, ...], parks: tuple[int, ...]) -> tuple:
        """The kernel's lift-state arguments: the tree's settled lift states, or the held start."""
        graph, rules = self.graph, self.rules
        if self.tree is None:  # held start: one state of cost 0
            if len(present) == 3:
                node, pos = graph.tri_at(present)  # type: ignore[arg-type]
                tri, park, length = True, 0, int(graph.tri_length[node])
            else:
                node, pos = graph.pair_at(present)  # type: ignore[arg-type]
                tri, park, length = False, parks[0], int(graph.pair_length[node])
            return (np.zeros(1), np.array([tri]), np.array([node], dtype=np.int64), np.array([pos], dtype=np.int64),
                    np.array([park], dtype=np.int64), np.zeros(1), np.array([length], dtype=np.int64),
                    np.zeros(0, dtype=np.int64), np.zeros(0), False, self._theta_h(start.k), start.k,
                    math.inf, True)
        tree = self.tree
        rows = tree.seed_table(graph)
        columns = _seed_columns(tree, graph, rules, rows)
        if "seed_node" not in columns:
            columns["seed_node"] = np.where(rows["tri"], columns["tri_node"], columns["pair_node"])
            columns["seed_park"] = np.where(rows["tri"], 0, rows["park"])
        order, lower, use_order = np.zeros(0, dtype=np.int64), np.zeros(0), False
        if self.gait is not None:
            d = self.goal_index - start.k
            order, lower = seed_orders(tree, self.gait, graph, start.k, range(d, d + 1))[d]
            use_order = True
        return (rows["g"], rows["tri"], columns["seed_node"], rows["pos"], columns["seed_park"], columns["out"],
                columns["length"], order, lower, use_order, self._theta_h(start.k), start.k, tree.frontier(), False)

    def run(self, start: LatticeState, tree: RestingTree | None = None) -> tuple[list[int], float] | None:
        """Search; the labelled actions and cost of the cheapest plan, or ``None``.

        :param start: the start state.
        :param tree: the resting tree rooted at ``start`` when it rests (kept by the caller).
        """
        rules, graph, b = self.rules, self.graph, self.bounds
        present = tuple(sorted(j for j in start.contacts if j is not None))
        parks = tuple(sorted(rules.park_row(f, p) for f, p in enumerate(start.parks) if start.contacts[f] is None))
        if start.resting:
            self.tree = tree if tree is not None else RestingTree(rules, (present, parks))
            self.tree_expansions0 = self.tree.expansions
        gait = self.gait
        gait_tri = gait.tri if gait is not None else np.zeros((1, 1), dtype=np.float32)
        gait_pair = gait.pair if gait is not None else np.zeros((1, 1), dtype=np.float32)
        pair_index = gait.pair_index if gait is not None else np.full((1, 1), -1, dtype=np.int64)
        deadline = time.perf_counter() + self.time_budget
        bucket = rules.detach_cost / 32 if rules.detach_cost > 0 else 1.0
        max_len = _max_length(graph)
        n_park = rules.attach_cost_held.shape[0]
        while True:
            self.runs += 1
            out = kernels.held_search(
                *_graph_arrays(graph),
                rules.detach_cost, self.w_rho, self.w_rho * rules.dtheta, b.theta_goal, b.dtheta, b.k_min, b.k_max,
                GOAL_EPS, self.goal_index, self.use_heuristic, gait is not None, gait_tri, gait_pair, pair_index,
                gait.offset_lo if gait is not None else 0, rules.w_rot > 0, bucket, max_len, n_park,
                *self._seeds(start, present, parks),
                self.max_expansions - self.expansions, deadline,
            )
            status, cost, moves, seed, expansions, relaxed, nodes, level = out
            self.expansions += int(expansions)
            self.relaxed += int(relaxed)
            self.nodes = int(nodes)
            if status == kernels.NEED_RESTING and self.runs < _MAX_RERUNS:
                assert self.tree is not None
                if math.isfinite(cost):  # settling up to the best plan's cost is enough
                    limit = cost
                else:
                    base = level if math.isfinite(level) else self.tree.frontier()
                    limit = base + max(rules.detach_cost, 0.1 * abs(base))
                self.tree.grow(limit)
                continue
            break
        if status == kernels.OUT_OF_EXPANSIONS:
            self.exhausted = f"budget exhausted: {self.max_expansions} expansions"
        elif status == kernels.OUT_OF_TIME:
            self.exhausted = f"budget exhausted: {self.time_budget:g} s"
        elif status == kernels.NEED_RESTING:  # pragma: no cover - the tree grows past the need each round
            self.exhausted = f"resting phase not settled after {_MAX_RERUNS} rounds"
        if status != kernels.FOUND:
            return None
        resting: list[tuple] = []
        if seed >= 0:
            assert self.tree is not None
            resting = self.tree.moves_to(self.tree.seeds[int(seed)][1])
        return labelled_actions(rules, start, resting, moves, b), float(cost)

    def stats(self, seconds: float) -> dict[str, Any]:
        tree = self.tree
        grown = tree.expansions - self.tree_expansions0 if tree is not None else 0
        return {
            "nodes": self.nodes, "edges": self.relaxed, "expansions": self.expansions,
            "resting_expansions": grown, "resting_tree_size": len(tree.best) if tree else 0,
            "kernel_runs": self.runs, "seconds": seconds,
        }


def labelled_actions(rules: LatticeRules, start: LatticeState, resting: list[tuple], moves: np.ndarray,
                     bounds: QueryBounds) -> list[int]:
    """Labelled actions of a label-free plan: the resting moves of the tree (``("attach",
    park row, sample)``, ``("detach", sample)``), then the kernel's held moves (rows of
    ``(kind, fields)``), tracking which finger is where (the replay of
    :func:`~planner.plan.plan_from_actions` checks every step afterwards)."""
    n = rules.n_samples
    contacts = list(start.contacts)
    parks = list(start.parks)
    out: list[int] = []

    def attach(row: int, sample: int) -> None:
        f = next(f for f in range(3) if contacts[f] is None and rules.park_row(f, parks[f]) == row)
        out.append(attach_action(f, sample, n))
        contacts[f], parks[f] = sample, None

    def detach(sample: int) -> None:
        f = contacts.index(sample)
        out.append(detach_action(f))
        contacts[f], parks[f] = None, sample

    def roll(k_from: int, k_to: int) -> None:
        step = 1 if k_to > k_from else -1
        for _ in range(abs(k_to - k_from)):
            out.append(ROTATE_CCW if step > 0 else ROTATE_CW)
            for f in range(3):
                if contacts[f] is not None:
                    contacts[f] = (contacts[f] - step) % n

    for move in resting:
        if move[0] == "attach":
            attach(move[1], move[2])
        else:
            detach(move[1])
    for kind, m1, m2, m3, m4 in moves.tolist():
        if kind == kernels.MOVE_LIFT:
            out.append(LIFT)
        elif kind == kernels.MOVE_HDETACH:
            roll(m1, m2)
            detach(m3)
        elif kind == kernels.MOVE_HATTACH:
            roll(m1, m2)
            attach(m3, m4)
        elif kind == kernels.MOVE_GOAL:
            out.extend(final_action(bounds, m1))
    return out
