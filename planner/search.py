"""The label-free A* behind :class:`~planner.rotations.StableRotationPlanner`, in plain Python:
the reference of the compiled search (:mod:`planner.held`, the default ``engine="numba"``),
and the planner's ``engine="python"``.

States (keys of the search):

- ``("r", contacts, parks)``: resting; ``contacts`` the sorted contact samples, ``parks`` the
  sorted park rows of the free fingers; orientation = the start's.
- ``("t", node, k0, entry)``: held by the 3-finger node ``node`` placed at ``k0``.
- ``("p", node, park, k0, entry)``: held by the 2-finger node ``node``, free finger at ``park``.

``entry`` is the position the node was entered at, or ``-1`` when ``w_rot = 0`` (then every
position of a node costs the same). Each key records its parent and the move that reached it;
:meth:`LabelFreeSearch.actions` turns the moves back into labelled actions
(:func:`~planner.plan.labelled_actions`).

The open list is ordered by ``f`` rounded down to a bucket of ``C/32`` µm and, inside a
bucket, deepest (largest ``g``) first, which breaks the many near-ties of an exact heuristic
toward finishing a plan. The order is then not exactly by ``f``, so a state is re-expanded when
a cheaper path to it turns up, and the search stops only once nothing left (open list, lift
states not yet released, the resting frontier) can undercut the best goal found: the cost is
exactly optimal. The attach edges of a 2-finger expansion are queued as one batch in order of
``f`` and become states only when the open list reaches them.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any

import numpy as np

from micromanip_env.hand import HandModel
from micromanip_env.lattice import LatticeRules, LatticeState

from . import _kernels
from ._search_kernels import MOVE_GOAL, MOVE_HATTACH, MOVE_HDETACH, MOVE_LIFT
from .graph import StableRotationGraph
from .heuristic import GaitHeuristic
from .plan import (
    Plan,
    QueryBounds,
    check_goal,
    check_start,
    empty_plan,
    labelled_actions,
    no_plan,
    start_problem,
    structural_reason,
)
from .resting import RestingTree, resting_root
from .seeds import SettledSeeds, covered_many

__all__ = ["LabelFreeSearch", "PlannerSettings", "SearchQuery", "check_budget"]

_GOAL = ("goal",)
#: the held moves' kinds as the labelling (and the compiled search) number them
_MOVE_KINDS = {"lift": MOVE_LIFT, "hdetach": MOVE_HDETACH, "hattach": MOVE_HATTACH, "goal": MOVE_GOAL}


def check_budget(max_expansions: int, time_budget: float) -> None:
    """Validate a search budget."""
    if isinstance(max_expansions, bool) or not isinstance(max_expansions, int) or max_expansions < 1:
        raise ValueError(f"max_expansions must be an int ≥ 1, got {max_expansions!r}")
    if not (isinstance(time_budget, int | float) and math.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be a finite number of seconds > 0, got {time_budget!r}")


class PlannerSettings:
    """What both planners hold: the lattice rules (costs, legality), the search budgets and
    whether the heuristic is used (``False``: Dijkstra)."""

    def __init__(
        self, model: HandModel, w_rot: float, max_expansions: int, time_budget: float, heuristic: bool,
    ) -> None:
        self.rules = LatticeRules(model, w_rot)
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


class SearchQuery:
    """What one stable-rotation query holds whichever engine runs it: the rules, graph and
    bounds, the goal's floor lattice index, the gait table when it covers the query (off-lattice
    goals within its range), the budgets, the resting tree of a resting start and the reason of
    a failure.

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
        self.w_rho = rules.w_rot * rules.rho
        self.step_cost = self.w_rho * rules.dtheta  #: cost of one rotation step
        #: with ``w_rot > 0`` a node's entry position is part of the state (it fixes later rotation costs)
        self.keep_entry = rules.w_rot > 0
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


class LabelFreeSearch(SearchQuery, SettledSeeds):
    """One A* query over the stable-rotation graph, in plain Python (parameters of
    :class:`SearchQuery`)."""

    def __init__(
        self, rules: LatticeRules, graph: StableRotationGraph, bounds: QueryBounds, *,
        use_heuristic: bool, max_expansions: int, time_budget: float, gait: GaitHeuristic | None = None,
    ) -> None:
        super().__init__(rules, graph, bounds, use_heuristic=use_heuristic, max_expansions=max_expansions,
                         time_budget=time_budget, gait=gait)
        self.seed_index = self.seed_settled = 0
        self.seed_rows: dict[str, np.ndarray] = {}
        self.seed_fixed: dict[str, Any] = {}
        self.seed_f = np.zeros(0)
        self.seed_block = 0  #: settled lift states scored so far (a prefix in order of g)
        self.seed_rest = np.zeros(0, dtype=np.int64)  #: scored, not yet pooled
        self.seed_pool: list[int] = []  #: the cheapest scored ones, in order of f
        self.seed_cursor = 0
        self.theta_h0 = 0.0
        #: per node placement, the cheapest cost offered so far to each of its edges
        self.offered: dict[tuple, np.ndarray] = {}
        #: queued attach batches: ``[next index, batch]`` (see :meth:`_batch_attaches`)
        self.batches: list[list] = []
        self.expanded: dict[tuple, list[tuple[int, float]]] = {}
        self.best: dict[tuple, float] = {}
        self.parent: dict[tuple, tuple[tuple | None, tuple]] = {}
        self.entry: dict[tuple, int] = {}
        #: open list ``(f bucket, −g, counter, key, f)``: ``f`` rounded down to ``bucket``, so that
        #: among near-equal ``f`` the deepest state comes first (see :meth:`run`)
        self.heap: list[tuple[float, float, int, tuple, float]] = []
        self.counter = 0
        self.start_k = 0

    # -- bookkeeping -----------------------------------------------------------------------------
    def _push(self, key: tuple, g: float, h: float, parent: tuple | None, move: tuple) -> None:
        self.relaxed += 1
        if h == math.inf:  # the goal cannot be reached from there
            return
        if g < self.best.get(key, math.inf):
            self.best[key] = g
            self.parent[key] = (parent, move)
            if key is not _GOAL:
                self._queue(key, g, g + h)

    def _queue(self, key: tuple, g: float, f: float) -> None:
        self.counter += 1
        heapq.heappush(self.heap, (math.floor(f / self.bucket) * self.bucket, -g, self.counter, key, f))

    def _tri_h(self, node: int, k0: int, k_entry: int) -> float:
        """A 3-finger node not holding the goal must detach (``C``); if no 2-finger node it
        leads to can hold the goal either, one more attach follows."""
        if not self.use_heuristic:
            return 0.0
        h = self._theta_h(k_entry)
        g = self.graph
        lo, hi = self._span(int(g.tri_length[node]), k0)
        if self.bounds.covered(k0 + lo, k0 + hi):
            return h
        if self.gait is not None:
            gait = self.gait
            return h + max(self.rules.detach_cost, float(gait.tri[node, self.goal_index - k0 - gait.offset_lo]))
        h += self.rules.detach_cost
        if not self.bounds.covered(k0 + int(g.tri_reach_lo[node]), k0 + int(g.tri_reach_hi[node])):
            h += float(g.tri_next_cost[node])
        return h

    def _pair_h(self, node: int, park: int, k0: int, k_entry: int) -> float:
        """A 2-finger node not holding the goal must attach; if no 3-finger node it leads to
        can hold the goal either, a detach follows. With the gait table: its row of the node
        and park, or one attach ahead where it has none."""
        if not self.use_heuristic:
            return 0.0
        h = self._theta_h(k_entry)
        g = self.graph
        lo, hi = self._span(int(g.pair_length[node]), k0)
        if self.bounds.covered(k0 + lo, k0 + hi):
            return h
        if self.gait is not None:
            row = int(self.gait.pair_index[node, park])
            if row >= 0:  # a (2-finger chain, park row) node of the chain graph
                return h + float(self.gait.pair[row, self.goal_index - k0 - self.gait.offset_lo])
            e = g.attach_edges
            a, b = e["start"][node], e["start"][node + 1]
            return h + _kernels.pair_lookahead(
                self.gait.tri, e["q"][a:b], e["pos"][a:b], e["chain"][a:b], self.rules.attach_cost_held[park],
                e["sample"][a:b], lo, hi, self.goal_index - k0, self.gait.offset_lo,
            )
        h += float(g.pair_out_cost[node, park])
        if not self.bounds.covered(k0 + int(g.pair_reach_lo[node]), k0 + int(g.pair_reach_hi[node])):
            h += self.rules.detach_cost
        return h

    def _span(self, length: int, k0: int) -> tuple[int, int]:
        """Usable positions of a node placed at ``k0``, clipped to the search bound."""
        lo, hi = self.bounds.k_min - k0, self.bounds.k_max - k0
        return (lo if lo > 0 else 0), (hi if hi < length - 1 else length - 1)

    # -- entry points ----------------------------------------------------------------------------
    def _enter_held(self, present: tuple[int, ...], parks: tuple[int, ...], k: int, g: float,
                    parent: tuple | None, move: tuple) -> None:
        graph = self.graph
        if len(present) == 3:
            node, pos = graph.tri_at(present)  # type: ignore[arg-type]
            k0 = k - pos
            h = self._tri_h(node, k0, k)
            key = ("t", node, k0, pos if self.keep_entry else -1)
        else:
            node, pos = graph.pair_at(present)  # type: ignore[arg-type]
            k0 = k - pos
            h = self._pair_h(node, parks[0], k0, k)
            key = ("p", node, parks[0], k0, pos if self.keep_entry else -1)
        if g < self.best.get(key, math.inf):
            self.entry[key] = pos
        self._push(key, g, h, parent, move)

    def _next_seed_cost(self) -> float:
        """Cost bound of the next lift state to release: its cost when settled, else the resting
        tree's frontier (``inf`` when no lift state is left)."""
        tree = self.tree
        if tree is None:
            return math.inf
        if self.seed_index < len(tree.seeds):
            return tree.seeds[self.seed_index][0]
        return tree.frontier()

    def _step_resting(self) -> None:
        """Release the next settled lift state into the held search, or settle one more
        resting state. A lift state enters with ``f ≥ g``, so it is never released late."""
        tree = self.tree
        assert tree is not None
        if self.seed_index < len(tree.seeds):
            g, (present, parks) = tree.seeds[self.seed_index]
            self.seed_index += 1
            self._enter_held(present, parks, self.start_k, g, ("r", present, parks), ("lift",))
        else:
            tree.settle_one()

    def run(self, start: LatticeState, tree: RestingTree | None = None) -> tuple[list[int], float] | None:
        """Search; the labelled actions and cost of the cheapest plan, or ``None``.

        :param start: the start state.
        :param tree: the resting tree rooted at ``start`` when it rests (kept by the caller).
        """
        self.start_k = start.k
        present, parks = resting_root(self.rules, start)
        if start.resting:
            self.use_tree(tree)
            self._order_settled_seeds()
        else:
            self._enter_held(present, parks, start.k, 0.0, None, ("start",))
        t0 = time.perf_counter()
        heap = self.heap
        while True:
            pre = self._next_settled_f()
            seed_cost = self._next_seed_cost()
            top = heap[0][0] if heap else math.inf
            found = self.best.get(_GOAL, math.inf)
            if found <= min(top, pre, seed_cost):  # nothing left can be cheaper
                self.nodes = len(self.best)
                return None if found == math.inf else (self.actions(start), found)
            if pre < math.inf and pre <= top:
                self._release_settled_seed()
                continue
            if seed_cost < math.inf and seed_cost <= top:
                self._step_resting()
                continue
            _, neg_g, _, key, f = heapq.heappop(heap)
            if f >= found:
                continue
            if key[0] == "batch":
                self._release_batch_edge(key[1])
                continue
            g = self.best[key]
            if -neg_g > g:  # superseded by a cheaper entry
                continue
            self.expansions += 1
            if self.expansions > self.max_expansions:
                self.exhausted = f"budget exhausted: {self.max_expansions} expansions"
                self.nodes = len(self.best)
                return None
            if self.expansions % 256 == 0 and time.perf_counter() - t0 > self.time_budget:
                self.exhausted = f"budget exhausted: {self.time_budget:g} s"
                self.nodes = len(self.best)
                return None
            if self.keep_entry and self._dominated(key, g):
                continue
            if key[0] == "t":
                self._expand_tri(key, g)
            else:
                self._expand_pair(key, g)

    # -- expansions ------------------------------------------------------------------------------
    def _placed_edges(self, key: tuple, g: float, length: int, edges: dict[str, np.ndarray]) -> tuple:
        """Offer the goal when the expanded node holds it; its entry position and its edges
        ``a … b`` (positions ``q``) with the ones usable within the search bound (``idx``)."""
        node, k0 = key[1], key[-2]
        entry = self.entry[key]
        lo, hi = self._span(length, k0)
        if self.bounds.covered(k0 + lo, k0 + hi):
            self._push(_GOAL, g + self.bounds.final_cost(k0 + entry, self.w_rho), 0.0, key, ("goal", k0 + entry))
        a, b = edges["start"][node], edges["start"][node + 1]
        q = edges["q"][a:b]
        return entry, a, b, q, np.flatnonzero((q >= lo) & (q <= hi))

    def _expand_tri(self, key: tuple, g: float) -> None:
        graph, rules = self.graph, self.rules
        _, node, k0, _ = key
        e = graph.detach_edges
        entry, a, b, q, idx = self._placed_edges(key, g, int(graph.tri_length[node]), e)
        costs = g + rules.detach_cost + self.step_cost * np.abs(q[idx] - entry)
        better = self._improving(("t", node, k0), b - a, idx, costs)
        idx, costs = idx[better], costs[better]
        for qq, chain, pos, park, c in zip(
            q[idx].tolist(), e["chain"][a:b][idx].tolist(), e["pos"][a:b][idx].tolist(),
            e["park"][a:b][idx].tolist(), costs.tolist(), strict=True,
        ):
            self._enter_pair(chain, pos, park, k0 + qq, c, key, ("hdetach", k0 + entry, k0 + qq, park))

    def _dominated(self, key: tuple, g: float) -> bool:
        """An earlier expansion of the same node placement, entered at ``e`` with cost ``g'``,
        reaches this entry for ``g' + w_rot·ρ·dθ·|entry − e| ≤ g``: everything this one offers,
        it offered no dearer."""
        placement = key[:-1]
        entry = self.entry[key]
        earlier = self.expanded.setdefault(placement, [])
        step = self.step_cost
        for e, ge in earlier:
            if ge + step * abs(entry - e) <= g:
                return True
        earlier.append((entry, g))
        return False

    def _improving(self, placement: tuple, n_edges: int, idx: np.ndarray, costs: np.ndarray) -> np.ndarray:
        """Which of a placed node's edges ``idx`` this expansion offers more cheaply than any
        earlier entry into the same placement (the others cannot improve anything)."""
        offered = self.offered.get(placement)
        if offered is None:
            offered = self.offered[placement] = np.full(n_edges, math.inf)
        better = costs < offered[idx]
        offered[idx[better]] = costs[better]
        return better

    def _enter_pair(self, node: int, pos: int, park: int, k: int, g: float, parent: tuple, move: tuple) -> None:
        k0 = k - pos
        new_key = ("p", node, park, k0, pos if self.keep_entry else -1)
        if g >= self.best.get(new_key, math.inf):
            self.relaxed += 1
            return
        h = self._pair_h(node, park, k0, k)
        self.entry[new_key] = pos
        self._push(new_key, g, h, parent, move)

    def _expand_pair(self, key: tuple, g: float) -> None:
        graph, rules = self.graph, self.rules
        _, node, park, k0, _ = key
        e = graph.attach_edges
        entry, a, b, q, idx = self._placed_edges(key, g, int(graph.pair_length[node]), e)
        samples = e["sample"][a:b][idx]
        costs = g + rules.attach_cost_held[park, samples] + self.step_cost * np.abs(q[idx] - entry)
        better = self._improving(("p", node, park, k0), b - a, idx, costs)
        idx, costs, samples = idx[better], costs[better], samples[better]
        if self.gait is not None:
            self._batch_attaches(key, q[idx], samples, e["chain"][a:b][idx], e["pos"][a:b][idx], costs)
            return
        for qq, j, chain, pos, c in zip(
            q[idx].tolist(), samples.tolist(), e["chain"][a:b][idx].tolist(),
            e["pos"][a:b][idx].tolist(), costs.tolist(), strict=True,
        ):
            nk0 = k0 + qq - pos
            new_key = ("t", chain, nk0, pos if self.keep_entry else -1)
            if c >= self.best.get(new_key, math.inf):
                self.relaxed += 1
                continue
            h = self._tri_h(chain, nk0, k0 + qq)
            self.entry[new_key] = pos
            self._push(new_key, c, h, key, ("hattach", k0 + entry, k0 + qq, park, j))

    def _batch_attaches(self, key: tuple, q: np.ndarray, samples: np.ndarray, chains: np.ndarray,
                        pos: np.ndarray, costs: np.ndarray) -> None:
        """Queue a 2-finger expansion's attach edges as one batch ordered by ``f`` (heuristic
        from the gait table, vectorised): an edge becomes a search state only when the open list
        reaches its ``f``, so the many edges beyond the optimal cost are never materialised."""
        gait, b = self.gait, self.bounds
        assert gait is not None
        k0 = key[3]
        nk0 = k0 + q - pos
        length = self.graph.tri_length[chains]
        lo = np.maximum(0, b.k_min - nk0)
        hi = np.minimum(length - 1, b.k_max - nk0)
        covered = covered_many(b, nk0 + lo, nk0 + hi)
        table = gait.tri[chains, self.goal_index - nk0 - gait.offset_lo].astype(np.float64)
        h = np.where(covered, 0.0, np.maximum(table, self.rules.detach_cost))
        h += self.w_rho * np.abs(b.theta_goal - (k0 + q) * b.dtheta)
        f = costs + h
        keep = np.flatnonzero(np.isfinite(f))
        if not len(keep):
            return
        order = keep[np.argsort(f[keep], kind="stable")]
        entry = self.entry[key]
        batch = (key, entry, f[order].tolist(), h[order].tolist(), costs[order].tolist(), q[order].tolist(),
                 samples[order].tolist(), chains[order].tolist(), pos[order].tolist())
        self.batches.append([0, batch])
        self._queue(("batch", len(self.batches) - 1), batch[4][0], batch[2][0])

    def _release_batch_edge(self, index: int) -> None:
        """Materialise the next edge of a queued batch and queue the batch's remainder."""
        slot = self.batches[index]
        i, (key, entry, f, h, costs, q, samples, chains, pos) = slot
        slot[0] = i + 1
        if i + 1 < len(f):
            self._queue(("batch", index), costs[i + 1], f[i + 1])
        k0, park = key[3], key[2]
        new_key = ("t", chains[i], k0 + q[i] - pos[i], pos[i] if self.keep_entry else -1)
        if costs[i] >= self.best.get(new_key, math.inf):
            self.relaxed += 1
            return
        self.entry[new_key] = pos[i]
        self._push(new_key, costs[i], h[i], key, ("hattach", k0 + entry, k0 + q[i], park, samples[i]))

    # -- plan ------------------------------------------------------------------------------------
    def moves(self) -> tuple[list[tuple], list[tuple[int, int, int, int, int]]]:
        """Moves from the start to the goal: the resting moves of the tree, then the held ones as
        ``(kind, fields)`` rows (the kinds of :mod:`planner._search_kernels`)."""
        out = []
        key: tuple | None = _GOAL
        while key is not None and key[0] != "r":
            parent, move = self.parent[key]
            if move[0] != "start":
                out.append((_MOVE_KINDS[move[0]], *move[1:], *(0,) * (5 - len(move))))
            key = parent
        resting = []
        if key is not None:
            assert self.tree is not None
            resting = self.tree.moves_to((key[1], key[2]))
        return resting, out[::-1]

    def actions(self, start: LatticeState) -> list[int]:
        """Labelled actions of the found plan from ``start``."""
        resting, held = self.moves()
        return labelled_actions(self.rules, start, resting, held, self.bounds)
