"""The compiled query of :class:`~planner.rotations.StableRotationPlanner`.

:class:`CompiledSearch` runs the search of the plain Python reference (``LabelFreeSearch`` in
``tests/reference_search.py``) in one numba call
(:func:`planner._search_kernels.held_search`): same states, same heuristic, same open-list
order, same stop rule, so the same optimal cost. The goal-independent resting phase stays a
Python Dijkstra tree kept across queries; the kernel reads its settled lift states and asks for
more (the tree grows, the kernel runs again) only when its search reaches the tree's frontier.
The kernel's moves are turned into labelled actions by tracking which finger is where, and the
plan is then replayed once through the lattice rules (:func:`~planner.plan.plan_from_actions`).
"""

from __future__ import annotations

import functools
import math
import time
import weakref
from typing import Any

import numpy as np
from numba.typed import Dict

from micromanip_env._kernels import call_compiled
from micromanip_env._path_kernels import placeholder_detour_model
from micromanip_env.lattice import LatticeRules, LatticeState

from . import _search_kernels as kernels
from .graph import StableRotationGraph
from .heuristic import GaitHeuristic
from .plan import GOAL_EPS, QueryBounds, labelled_actions
from .query import SearchQuery
from .resting import SELECTED_KEPT, RestingLifts, RestingTree, lift_grasps, resting_root

__all__ = ["CompiledSearch", "gait_offsets", "seed_columns", "seed_orders"]

_MAX_RERUNS = 64  #: resting-tree growth rounds per query (each grows the tree past the need)
#: a goal this far (rad) from both lattice indices around it is held exactly where the search's
#: test says (:func:`~planner._search_kernels.lift_select`'s ``tight``): far above its rounding
_INSIDE_CELL = 1e-9
_MEMORY_RATES: list[tuple[float, float]] = []


def seed_columns(tree: RestingTree | None, graph: StableRotationGraph, rules: LatticeRules,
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


def seed_orders(tree: RestingTree, gait: GaitHeuristic, graph: StableRotationGraph,
                offsets: range | None = None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The tree's settled lift states in order of their goal-independent ``f`` bound
    (:func:`planner._search_kernels.seed_orders`), per goal offset ``D`` (goal index − the
    tree's start index), kept on the tree until it grows. ``offsets``: build these now
    (default: none, only return what is kept).

    :returns: ``{D: (lift-state indices, bounds)}``.
    """
    rows = tree.seed_table(graph)
    columns = seed_columns(tree, graph, graph.rules, rows)  # first: it resets what is kept when the tree grew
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


def lift_gait_row(graph: StableRotationGraph, gait: GaitHeuristic, d: int) -> tuple[np.ndarray, ...]:
    """Gait-table values of every lift state row of :func:`planner.resting.lift_grasps` for goal
    offset ``D = d`` (:func:`planner._search_kernels.seed_table_values`; a 2-finger row reads
    the slot of the park its finger left free would have: its home, or the least over rows), kept
    on the graph per ``D`` (a query from any resting start reads one contiguous row).

    :returns: ``(values, by_slot, group_extra)``: every row's value, the 2-finger rows' values
        per slot ``(4, n2)`` and per run of :func:`lift_groups` the least gait part of a
        3-finger row's bound (0 where its chain holds the goal, else its value or ``C``).
    """
    lifts = lift_grasps(graph)
    cached = lifts.get("gait_rows")
    if cached is None or cached[0] is not gait:
        cached = lifts["gait_rows"] = (gait, {})
    rows = cached[1]
    row = rows.get(d)
    if row is None:
        n3 = len(lifts["tri3"])
        tri = lifts["tri"]
        slot = np.full(len(tri), 3, dtype=np.int64)  # 2-finger rows: per finger left free, filled in below
        node = lifts["node"]
        values = kernels.seed_table_values(
            gait.tri, gait.pair_seed, tri, np.where(tri, node, 0), np.where(tri, 0, node), slot, lifts["pos"],
            d, 1, gait.offset_lo)[0]
        # 2-finger rows: the four slots (homes 0-2, least over rows 3); the park picks one per query
        pair = np.arange(n3, len(tri))
        by_slot = np.stack([kernels.seed_table_values(
            gait.tri, gait.pair_seed, tri[pair], np.zeros(len(pair), dtype=np.int64), node[pair],
            np.full(len(pair), k, dtype=np.int64), lifts["pos"][pair], d, 1, gait.offset_lo)[0] for k in range(4)])
        groups = lift_groups(graph)
        extra = np.where(kernels.lift_covered(lifts["pos"][:n3], lifts["length"][:n3], d), 0.0,
                         np.maximum(values[:n3].astype(np.float64), graph.rules.detach_cost))
        group_extra = np.minimum.reduceat(extra, groups["start"][:-1]) if len(extra) else np.zeros(0)
        row = rows[d] = (values, by_slot, group_extra)
    return row


#: lookaheads kept per graph (:func:`lookahead_memo`) before the memo starts again
_MEMO_SIZE = 1 << 20


_MEMOS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def lookahead_memo(graph: StableRotationGraph, gait: GaitHeuristic) -> Dict:
    """The one-attach lookaheads :func:`planner._search_kernels.lift_select` has computed for
    2-finger lift states the gait table has no row of: a typed dict per graph and gait table,
    emptied past :data:`_MEMO_SIZE` entries (kept beside the graph, not in it: a typed dict
    does not pickle)."""
    cached = _MEMOS.get(graph)
    if cached is not None and cached[0] is gait and kernels.memo_size(cached[1]) <= _MEMO_SIZE:
        return cached[1]
    cached = _MEMOS[graph] = (gait, kernels.new_memo())
    return cached[1]


def lift_groups(graph: StableRotationGraph) -> dict[str, np.ndarray]:
    """The 3-finger lift states in runs of one ``(s0, s1)`` (their first two samples; the rows
    of :func:`planner.resting.lift_grasps` are in lexicographic order): ``start`` (CSR, ``n + 1``),
    ``s0``, ``s1`` and ``s2_min`` (the least third sample of the run), kept on the graph."""
    lifts = lift_grasps(graph)
    out = lifts.get("groups")
    if out is None:
        tri3 = lifts["tri3"]
        head = np.flatnonzero(np.any(tri3[1:, :2] != tri3[:-1, :2], axis=1)) + 1 if len(tri3) else np.zeros(0, int)
        start = np.concatenate([[0], head, [len(tri3)]]).astype(np.int64) if len(tri3) else np.zeros(1, np.int64)
        first = start[:-1]
        s2_min = np.minimum.reduceat(tri3[:, 2], first) if len(tri3) else np.zeros(0, np.int64)
        out = lifts["groups"] = {"start": start, "s0": np.ascontiguousarray(tri3[first, 0]),
                                 "s1": np.ascontiguousarray(tri3[first, 1]), "s2_min": s2_min.astype(np.int64)}
    return out


def gait_offsets(gait: GaitHeuristic, start_k: int) -> range:
    """The goal offsets ``D`` of every goal the gait table covers (``|θ_goal| ≤ max_goal``)."""
    top = math.ceil(gait.max_goal / gait.graph.rules.dtheta) + 1
    return range(-top - start_k, top - start_k + 1)


def memory_rates() -> tuple[float, float]:
    """This machine's seconds per byte of releasing memory and of growing an array
    (:func:`planner._search_kernels.memory_rates`, the median of three measurements: one
    hiccup of a loaded machine does not set them), measured once per process: a held search
    stops before its deadline by what releasing its arrays and growing the nearly full ones
    would take."""
    if not _MEMORY_RATES:
        runs = [kernels.memory_rates() for _ in range(3)]
        _MEMORY_RATES.append((float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))))
    return _MEMORY_RATES[0]


@functools.cache
def no_gait_table() -> kernels.GaitTable:
    """The kernels' placeholder gait table (``use_gait`` false: the one-edge heuristic), one
    record for every query."""
    return kernels.GaitTable(
        use_gait=False, tri=np.zeros((1, 1), dtype=np.float32), pair=np.zeros((1, 1), dtype=np.float32),
        pair_index=np.full((1, 1), -1, dtype=np.int64), pair_stop=np.zeros((1, 1), dtype=np.int64),
        pair_run=np.zeros((1, 2), dtype=np.int64), offset_lo=0)


class CompiledSearch(SearchQuery):
    """One query of the stable-rotation search, compiled (see the module docstring; parameters
    of :class:`~planner.query.SearchQuery`)."""

    def __init__(
        self, rules: LatticeRules, graph: StableRotationGraph, bounds: QueryBounds, *,
        use_heuristic: bool, max_expansions: int, time_budget: float, gait: GaitHeuristic | None = None,
    ) -> None:
        super().__init__(rules, graph, bounds, use_heuristic=use_heuristic, max_expansions=max_expansions,
                         time_budget=time_budget, gait=gait)
        self.runs = 0
        #: lift states of a closed-form resting phase given to the kernel first (8× more each time
        #: its open list reaches the next one's bound); most resting queries use the first few
        self.lift_take = 16
        self.cost_only = False  #: :meth:`run` returns the cost alone (no labelled actions)
        self.lift_rows = np.zeros(0, dtype=np.int64)  #: the lift states given to the kernel (rows)
        self.seed_row = -1

    def _seeds(self, start: LatticeState) -> kernels.LiftSeeds:
        """The kernel's lift-state arguments: the tree's settled lift states, or the held start."""
        graph = self.graph
        if self.tree is None:  # held start: one state of cost 0
            present, parks = resting_root(self.rules, start)
            if len(present) == 3:
                node, pos = graph.tri_at(present)  # type: ignore[arg-type]
                tri, park, length = True, 0, int(graph.tri_length[node])
            else:
                node, pos = graph.pair_at(present)  # type: ignore[arg-type]
                tri, park, length = False, parks[0], int(graph.pair_length[node])
            return kernels.LiftSeeds(
                g=np.zeros(1), tri=np.array([tri]), node=np.array([node], dtype=np.int64),
                pos=np.array([pos], dtype=np.int64), park=np.array([park], dtype=np.int64), one_edge=np.zeros(1),
                length=np.array([length], dtype=np.int64), order=np.zeros(0, dtype=np.int64), lower=np.zeros(0),
                use_order=False, theta_h0=self._theta_h(start.k), start_k=start.k, frontier=math.inf,
                held_start=True)
        tree = self.tree
        if isinstance(tree, RestingLifts) and self.gait is not None:
            return self._lift_seeds(tree, start)
        rows = tree.seed_table(graph)
        columns = seed_columns(tree, graph, self.rules, rows)
        order, lower, use_order = np.zeros(0, dtype=np.int64), np.zeros(0), False
        if self.gait is not None:
            d = self.goal_index - start.k
            order, lower = seed_orders(tree, self.gait, graph, range(d, d + 1))[d]
            use_order = True
        return kernels.LiftSeeds(
            g=rows["g"], tri=rows["tri"], node=rows["node"], pos=rows["pos"], park=rows["park"],
            one_edge=columns["out"], length=columns["length"], order=order, lower=lower, use_order=use_order,
            theta_h0=self._theta_h(start.k), start_k=start.k, frontier=tree.frontier(), held_start=False)

    def _gait_table(self) -> kernels.GaitTable:
        """The gait table as the kernels read it (placeholders without one)."""
        return no_gait_table() if self.gait is None else self.gait.kernel_table

    def _lift_seeds(self, tree: RestingLifts, start: LatticeState) -> kernels.LiftSeeds:
        """The kernel's lift-state arguments from a closed-form resting phase with the gait table:
        the ``self.lift_take`` lift states of least ``f`` bound (the bounds of
        :func:`seed_orders`) in that order, found in one pass over every lift state
        (:func:`planner._search_kernels.lift_select`, its answer kept on ``tree`` per goal offset
        and count: the rounds of one bounded query and later goals at the same offset read it
        again), and the next one's bound as the frontier (the kernel asks for more past it)."""
        graph, gait, rules = self.graph, self.gait, self.rules
        d = self.goal_index - start.k
        values, by_slot, group_extra = lift_gait_row(graph, gait, d)
        lifts, groups = tree.lifts, lift_groups(graph)
        # the search's own test of which chains hold the goal, where the goal lies well inside
        # its lattice cell (else the test that also holds a goal on either end of it)
        theta, dtheta = self.bounds.theta_goal, self.bounds.dtheta
        tight = min(theta - self.goal_index * dtheta, (self.goal_index + 1) * dtheta - theta) > _INSIDE_CELL
        key = (d, self.lift_take, tight)
        known_select = tree.selected.get(key)
        if known_select is None:
            while len(tree.selected) >= SELECTED_KEPT:
                tree.selected.pop(next(iter(tree.selected)))
            known_select = tree.selected[key] = call_compiled(
                kernels.lift_select,
                lifts["tri3"], lifts["pair2"], tree.rows, tree.contact, tree.clear, rules.attach_cost_resting,
                rules.detach_cost,
                values, by_slot, lifts["node"], lifts["pos"], lifts["length"], graph.pair_out_cost, rules.n_samples,
                d, self.lift_take, tight, groups["start"], groups["s0"], groups["s1"], groups["s2_min"], group_extra,
                tree.reparks, rules.tables.accessible, rules.detach_clear_resting, graph.kernel_arrays,
                self._gait_table(), lookahead_memo(graph, gait))
        chosen, g, lower, park, nxt = known_select
        g, lower = g.copy(), lower.copy()  # the overrides below change them; the kept answer stays
        if tree.overrides:  # lift states whose least cost with the obstacles is known: that cost
            for j, row in enumerate(chosen.tolist()):
                known = tree.overrides.get(row)
                if known is not None:
                    lower[j] += known[0] - g[j]
                    g[j] = known[0]
            keep = np.flatnonzero(np.isfinite(g))
            keep = keep[np.lexsort((chosen[keep], lower[keep]))]
            chosen, g, lower, park = chosen[keep], g[keep], lower[keep], park[keep]
        self.lift_rows = chosen
        theta_h0 = self._theta_h(start.k)
        frontier = nxt + theta_h0
        if math.isfinite(frontier):
            frontier -= 1e-9 * max(1.0, abs(frontier))
        grasp = tree.grasp_row(chosen)  # a re-parked lift state reads its 2-finger grasp's row
        tri = lifts["tri"][grasp]
        node = lifts["node"][grasp]
        out = np.where(tri, rules.detach_cost, graph.pair_out_cost[np.where(tri, 0, node), np.maximum(park, 0)])
        return kernels.LiftSeeds(
            g=g, tri=tri, node=node, pos=lifts["pos"][grasp], park=park, one_edge=out, length=lifts["length"][grasp],
            order=np.arange(len(chosen), dtype=np.int64), lower=lower, use_order=True, theta_h0=theta_h0,
            start_k=start.k, frontier=frontier, held_start=False)

    def run(self, start: LatticeState, tree: RestingTree | None = None) -> tuple[list[int], float] | None:
        """Search; the labelled actions and cost of the cheapest plan, or ``None``.

        :param start: the start state.
        :param tree: the resting tree rooted at ``start`` when it rests (kept by the caller).
        """
        rules, graph, b = self.rules, self.graph, self.bounds
        if start.resting:
            self.use_tree(tree)
        table = self._gait_table()
        rates = memory_rates()
        detour_model = rules.detour_model(False) if rules.finger_detours else placeholder_detour_model()
        deadline = time.perf_counter() + self.time_budget
        while True:
            self.runs += 1
            query = kernels.HeldQuery(
                detach_cost=float(rules.detach_cost), w_rho=float(self.w_rho), step_cost=float(self.step_cost),
                theta_goal=float(b.theta_goal), dtheta=float(b.dtheta), k_min=int(b.k_min), k_max=int(b.k_max),
                goal_eps=GOAL_EPS, goal_index=int(self.goal_index), use_heuristic=bool(self.use_heuristic),
                keep_entry=bool(self.keep_entry), bucket=float(self.bucket), max_len=int(graph.max_length),
                n_park=int(rules.attach_cost_held.shape[0]), max_expansions=int(self.max_expansions - self.expansions),
                deadline=deadline, free_rate=rates[0], grow_rate=rates[1], detours=rules.finger_detours)
            out = call_compiled(kernels.held_search, graph.kernel_arrays, table, query, self._seeds(start),
                                detour_model)
            status, cost, moves, seed = out.status, out.cost, out.moves, out.seed
            self.seed_row = int(seed)  #: the kernel's seed index of the plan found (−1: a held start)
            expansions, relaxed, nodes, level = out.expansions, out.relaxed, out.nodes, out.stop_level
            self.expansions += int(expansions)
            self.relaxed += int(relaxed)
            self.nodes = int(nodes)
            if status != kernels.NEED_RESTING or self.runs >= _MAX_RERUNS:
                break
            assert self.tree is not None
            if isinstance(self.tree, RestingLifts) and self.gait is not None:
                self.lift_take *= 8  # more of the lift states, in order of their f bound
                continue
            if math.isfinite(cost):  # settling up to the best plan's cost is enough
                limit = cost
            else:
                base = level if math.isfinite(level) else self.tree.frontier()
                limit = base + max(rules.detach_cost, 0.1 * abs(base))
            self.tree.grow(limit, deadline)
            if time.perf_counter() > deadline:  # the resting phase spent the budget
                status = kernels.OUT_OF_TIME
                break
        if status == kernels.OUT_OF_EXPANSIONS:
            self.exhausted = self.exhausted_expansions()
        elif status == kernels.OUT_OF_TIME:
            self.exhausted = self.exhausted_time()
        elif status == kernels.NEED_RESTING:  # pragma: no cover - the tree grows past the need each round
            self.exhausted = f"resting phase not settled after {_MAX_RERUNS} rounds"
        if status != kernels.FOUND:
            return None
        if self.cost_only:
            return [], float(cost)
        resting: list[tuple] = []
        if seed >= 0:
            assert self.tree is not None
            if isinstance(self.tree, RestingLifts) and self.gait is not None:
                resting = self.tree.moves_from(int(self.lift_rows[int(seed)]))
            else:
                resting = self.tree.moves_to(self.tree.seeds[int(seed)][1])
        return labelled_actions(rules, start, resting, moves.tolist(), b), float(cost)

    def stats(self, seconds: float) -> dict[str, Any]:
        return super().stats(seconds) | {"kernel_runs": self.runs}
