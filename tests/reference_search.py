"""The plain Python reference of the compiled stable-rotation search: :class:`LabelFreeSearch`,
run by :class:`ReferencePlanner` (a :class:`~planner.rotations.StableRotationPlanner` whose
queries run it). Tests compare the compiled search with it (same costs; from held starts the
same open-list order, so the same actions); plain Dijkstra over lattice states
(``tests/test_planner_realtime.py``) is the independent check of both.

The label-free A* behind :class:`~planner.rotations.StableRotationPlanner`, in plain Python:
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

from micromanip_env.lattice import LatticeRules, LatticeState
from planner import _kernels
from planner._search_kernels import MOVE_GOAL, MOVE_HATTACH, MOVE_HDETACH, MOVE_LIFT
from planner.graph import StableRotationGraph
from planner.held import seed_columns
from planner.heuristic import GaitHeuristic
from planner.plan import GOAL_EPS, QueryBounds, labelled_actions
from planner.query import SearchQuery
from planner.resting import RestingTree, resting_root
from planner.rotations import StableRotationPlanner

__all__ = ["LabelFreeSearch", "ReferencePlanner", "covered_many", "seed_bounds"]

_GOAL = ("goal",)
#: the held moves' kinds as the labelling (and the compiled search) number them
_MOVE_KINDS = {"lift": MOVE_LIFT, "hdetach": MOVE_HDETACH, "hattach": MOVE_HATTACH, "goal": MOVE_GOAL}


def covered_many(bounds: QueryBounds, k_lo: np.ndarray, k_hi: np.ndarray) -> np.ndarray:
    """:meth:`QueryBounds.covered` over arrays of lattice spans."""
    d, goal = bounds.dtheta, bounds.theta_goal
    return (k_lo * d - GOAL_EPS <= goal) & (goal <= k_hi * d + GOAL_EPS)


def seed_bounds(
    g: np.ndarray, pos: np.ndarray, tri: np.ndarray, tri_node: np.ndarray, pair_node: np.ndarray,
    slot: np.ndarray, one_edge: np.ndarray, length: np.ndarray, start_k: int, k_min: int, k_max: int,
    dtheta: float, theta_goal: float, goal_eps: float, goal_index: int, offset_lo: int,
    tri_table: np.ndarray, pair_table: np.ndarray, use_table: bool, rotation_bound: float,
) -> np.ndarray:
    """``f`` lower bounds of lift states (numpy; the kernel's is
    :func:`planner._kernels.seed_bound`): ``g + rotation_bound``, plus the larger of the one-edge
    bound and (``use_table``) the gait table's value where the chain's span within ``[k_min,
    k_max]`` does not hold the goal; lowered by a relative ``1e-9``."""
    bound = one_edge.astype(np.float64)
    if use_table and len(g):
        col = goal_index - (start_k - pos) - offset_lo
        table = np.where(tri, tri_table[tri_node, col], pair_table[pair_node, slot, col]).astype(np.float64)
        bound = np.where(table > bound, table, bound)
    k0 = start_k - pos
    lo = np.maximum(k0, k_min)
    hi = np.minimum(k0 + length - 1, k_max)
    f = g + rotation_bound
    covered = (lo * dtheta - goal_eps <= theta_goal) & (theta_goal <= hi * dtheta + goal_eps)
    f = np.where(covered, f, f + bound)
    finite = np.isfinite(f)
    f[finite] -= 1e-9 * np.maximum(1.0, np.abs(f[finite]))
    return f


class LabelFreeSearch(SearchQuery):
    """One A* query over the stable-rotation graph, in plain Python (parameters of
    :class:`~planner.query.SearchQuery`)."""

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

    # -- lift states settled before the query, released in order of f --------------------------------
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
        self.seed_fixed = seed_columns(tree, self.graph, self.rules, self.seed_rows) if self.use_heuristic else {}
        self.theta_h0 = self._theta_h(self.start_k)

    def _seed_f(self, lo: int, hi: int) -> np.ndarray:
        """``f`` lower bounds of the settled lift states ``lo … hi − 1`` (``inf``: no plan)."""
        rows = self.seed_rows
        if not self.use_heuristic:
            return rows["g"][lo:hi].copy()
        fixed, b, gait = self.seed_fixed, self.bounds, self.gait
        span = slice(lo, hi)
        empty3 = np.zeros((1, 1, 1), dtype=np.float32)
        return seed_bounds(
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
            row = self.gait.pair_row(node, park, k_entry - k0)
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

    def _run(self, key: tuple) -> tuple[int, int]:
        """The positions the state ``key`` reaches by rolling: its node's span within the search
        bound, and for a 2-finger node the run that its parked finger leaves around the entry."""
        graph = self.graph
        if key[0] == "t":
            return self._span(int(graph.tri_length[key[1]]), key[-2])
        lo, hi = self._span(int(graph.pair_length[key[1]]), key[-2])
        lo, hi = graph.pair_run(key[1], key[2], self.entry[key], lo, hi)
        return int(lo), int(hi)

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
                self.exhausted = self.exhausted_expansions()
                self.nodes = len(self.best)
                return None
            if self.expansions % 256 == 0 and time.perf_counter() - t0 > self.time_budget:
                self.exhausted = self.exhausted_time()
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
        lo, hi = self._run(key)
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
        """An earlier expansion of the same node placement, entered at ``e`` with cost ``g'``
        (whose rolling reaches this entry: a parked finger may cut it), reaches this entry for
        ``g' + w_rot·ρ·dθ·|entry − e| ≤ g``: everything this one offers,
        it offered no dearer."""
        placement = key[:-1]
        entry = self.entry[key]
        earlier = self.expanded.setdefault(placement, [])
        step = self.step_cost
        for e, ge, lo, hi in earlier:
            if lo <= entry <= hi and ge + step * abs(entry - e) <= g:
                return True
        earlier.append((entry, g, *self._run(key)))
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
        base = rules.attach_cost_held[park, samples]
        costs = g + base + self.step_cost * np.abs(q[idx] - entry)
        # offers compare at the tabulated cost (an edge's exact cost exceeds it by one amount)
        better = self._improving(("p", node, park, k0), b - a, idx, costs)
        costs = costs + (graph.attach_prices(park, a, b)[idx] - base)
        better &= np.isfinite(costs)
        idx, costs, samples = idx[better], costs[better], samples[better]
        lo, hi = e["lo"][a:b][idx].tolist(), e["hi"][a:b][idx].tolist()  # the contacts of each edge
        priced = [not rules.finger_detours or rules.is_priced(False, park, j, x, y)
                  for j, x, y in zip(samples.tolist(), lo, hi, strict=True)]
        if self.gait is not None:
            self._batch_attaches(key, q[idx], samples, e["chain"][a:b][idx], e["pos"][a:b][idx], costs, lo, hi, priced)
            return
        for qq, j, chain, pos, c, x, y, known in zip(
            q[idx].tolist(), samples.tolist(), e["chain"][a:b][idx].tolist(),
            e["pos"][a:b][idx].tolist(), costs.tolist(), lo, hi, priced, strict=True,
        ):
            nk0 = k0 + qq - pos
            if not known:  # at its tabulated cost, a batch of its own: priced when the open list reaches it
                h = self._tri_h(chain, nk0, k0 + qq)
                if h < math.inf:
                    self.batches.append([0, (key, self.entry[key], [c + h], [h], [c], [qq], [j], [chain], [pos], [x],
                                             [y], [False])])
                    self._queue(("batch", len(self.batches) - 1), c, c + h)
                continue
            new_key = ("t", chain, nk0, pos if self.keep_entry else -1)
            if c >= self.best.get(new_key, math.inf):
                self.relaxed += 1
                continue
            h = self._tri_h(chain, nk0, k0 + qq)
            self.entry[new_key] = pos
            self._push(new_key, c, h, key, ("hattach", k0 + entry, k0 + qq, park, j))

    def _batch_attaches(self, key: tuple, q: np.ndarray, samples: np.ndarray, chains: np.ndarray,
                        pos: np.ndarray, costs: np.ndarray, lo: list[int], hi: list[int], priced: list[bool]) -> None:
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
        pick = order.tolist()
        batch = (key, entry, f[order].tolist(), h[order].tolist(), costs[order].tolist(), q[order].tolist(),
                 samples[order].tolist(), chains[order].tolist(), pos[order].tolist(), [lo[i] for i in pick],
                 [hi[i] for i in pick], [priced[i] for i in pick])
        self.batches.append([0, batch])
        self._queue(("batch", len(self.batches) - 1), batch[4][0], batch[2][0])

    def _release_batch_edge(self, index: int) -> None:
        """Materialise the next edge of a queued batch and queue the batch's remainder."""
        slot = self.batches[index]
        i, (key, entry, f, h, costs, q, samples, chains, pos, lo, hi, priced) = slot
        slot[0] = i + 1
        if i + 1 < len(f):
            self._queue(("batch", index), costs[i + 1], f[i + 1])
        k0, park = key[3], key[2]
        if not priced[i]:  # offered at the tabulated cost: priced around the contact fingers now
            rules = self.rules
            j = samples[i]
            extra = rules.exact_attach_cost(False, park, j, lo[i], hi[i]) - float(rules.attach_cost_held[park, j])
            if extra > 0:  # dearer: back to the open list at its exact cost, a batch of its own
                if extra < math.inf:
                    c = costs[i] + extra
                    self.batches.append([0, (key, entry, [c + h[i]], [h[i]], [c], [q[i]], [samples[i]], [chains[i]],
                                             [pos[i]], [lo[i]], [hi[i]], [True])])
                    self._queue(("batch", len(self.batches) - 1), c, c + h[i])
                return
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


class ReferencePlanner(StableRotationPlanner):
    """:class:`~planner.rotations.StableRotationPlanner` whose queries run :class:`LabelFreeSearch`
    (its oracle too, through :meth:`plan`)."""

    query_type = LabelFreeSearch
