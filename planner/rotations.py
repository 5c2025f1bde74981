"""``StableRotationPlanner``: A* over maximal stable rotations (the paper's method, DESIGN §3).

The search runs over finger-label-free states (see :mod:`planner.graph`):

- *resting* states ``(contact samples, park rows)`` while the object lies on the substrate;
- *held* states ``(node, k0, entry)``: a stable-rotation node placed so that its position ``p``
  lies at lattice orientation ``k0 + p``, entered at position ``entry`` (with ``w_rot = 0`` the
  entry is irrelevant to the cost and dropped from the key); 2-finger nodes also hold the free
  finger's park row, which fixes the next attach cost.

Expanding a held state relaxes every edge of its node at once, from anywhere along the node's
interval (clipped to the search bound), each at ``w_rot·ρ·|Δθ|`` plus its gait cost. The goal
is reached exactly inside a node whose interval holds ``θ_goal``. The heuristic is
``w_rot·ρ·|θ_goal − θ_entry|`` plus a lower bound of the gait cost still to pay: the
goal-relative gait table of :mod:`planner.heuristic` (built once per model, cached on disk),
or, for goals outside its range, the cheapest edge out of the node (one edge ahead). Both are
admissible; ``heuristic=False`` gives Dijkstra over the same graph.

A query runs as one compiled call (:mod:`planner.held`; the tests keep its plain Python
reference); the resting phase, which does not depend on the goal,
is a Dijkstra tree kept across queries, whose lift states are ordered once per goal offset.
``stats["seconds"]`` is the whole query: search, labelling and the replay through the lattice
rules (``stats["search_seconds"]``: the search alone).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Sequence

import numpy as np

from micromanip_env.hand import HandModel
from micromanip_env.lattice import LatticeState, decode_action

from ._search_kernels import read_clock
from .graph import StableRotationGraph
from .held import CompiledSearch, gait_offsets, lift_gait_row, lookahead_memo, memory_rates, seed_orders
from .heuristic import GaitHeuristic, default_max_goal
from .plan import (
    Plan,
    no_plan,
    plan_from_actions,
    replay,
    replay_cost,
)
from .resting import (
    CompiledRestingPath,
    CompiledRestingTree,
    RestingLifts,
    RestingTree,
    resting_moves_cost,
    resting_root,
)
from .settings import PlannerSettings

__all__ = ["StableRotationPlanner"]

_COMPILED: list[bool] = []  #: the search kernels were compiled (or found in numba's cache) in this process


def _compiled_search() -> None:
    """Compile the search kernels that numba's cache lacks, once per process and before a
    query's clock starts: a first call compiles for tens of seconds, which no query budget
    should pay (kernels already cached load at their first call, in well under a second)."""
    if _COMPILED:
        return
    _COMPILED.append(True)  # first: the exercises plan too
    from micromanip_env.kernel_cache import ensure_compiled

    from .warmup import SEARCH

    ensure_compiled((SEARCH,), load=(), announce=False, progress=False)


_WARM_UP_MARGIN = 1.25  #: the rest start's resting tree is grown to this times the warm-up's costliest plan
_KEPT_TREES = 32  #: resting trees kept per planner (the rest start and recent resting starts)
#: lift states searched with the obstacles before a query turns to the resting tree: about 0.7 ms
#: each where the lower bounds are far off (the L from three resting fingers: 12–18 ms for 16,
#: 16–27 ms for 24), while the resting tree of a start that needs 17 of them takes 0.5 s
#: (22,779 states; a random-walk start of a)
_MAX_RESTING_PATHS = 24
#: expansions of a lift state's resting path the first time it is searched (most are asked once:
#: their first chunk lifts the bound past another lift state's)
_FIRST_PATH_CHUNK = 16


class StableRotationPlanner(PlannerSettings):
    """A* (or Dijkstra) over the stable-rotation graph.

    :param model: the hand model.
    :param w_rot: rotation weight of the cost ``w_rot·ρ·|Δθ|`` (≥ 0).
    :param max_expansions: expansion budget per query.
    :param time_budget: wall-clock budget per query, s.
    :param heuristic: use the admissible heuristic (``False``: Dijkstra, ``h = 0``).
    :param gait_goal: largest ``|θ_goal|`` (rad) the gait table covers; ``None`` = ten turns where
        they fit in memory (:func:`~planner.heuristic.default_max_goal`). Beyond it the planner is
        still exact, with a weaker heuristic; a smaller table builds faster and is not cached on disk.
    :param detours: attach paths keep ``2r`` from the other fingers and cost the way around them
        (:class:`~micromanip_env.lattice.LatticeRules`; the default, ``False`` the part-only
        paths). The searches charge the tabulated cost, a
        lower bound, for every attach whose exact cost is not known yet; a plan whose replay
        costs more (an attach the other fingers block) puts its exact costs in
        :attr:`LatticeRules.detours` and the query searches again, until the plan it finds costs
        what it was charged: then no plan is cheaper (lazy edge evaluation).

    The graph and the gait table are built on first use (or by :meth:`prepare`) and kept on
    the planner (``graph_seconds``, ``gait_seconds`` in the stats, never in ``seconds``).
    """

    name = "stable-rotation"
    #: the query class (:class:`~planner.held.CompiledSearch`; a subclass may run another with its interface)
    query_type: type = CompiledSearch

    def __init__(
        self, model: HandModel, w_rot: float = 0.01, max_expansions: int = 2_000_000,
        time_budget: float = 60.0, heuristic: bool = True, gait_goal: float | None = None,
        detours: bool = True,
    ) -> None:
        super().__init__(model, w_rot, max_expansions, time_budget, heuristic, detours)
        if gait_goal is not None and not (isinstance(gait_goal, int | float) and not isinstance(gait_goal, bool)
                                          and math.isfinite(gait_goal) and gait_goal > 0):
            raise ValueError(f"gait_goal must be a finite number of radians > 0 (or None), got {gait_goal!r}")
        self.gait_goal = None if gait_goal is None else float(gait_goal)
        self._graph: StableRotationGraph | None = None
        self._gait: GaitHeuristic | None = None
        self._trees: dict[tuple, RestingTree] = {}
        self._rest_lifts: RestingLifts | None = None  #: the oracle's closed-form resting phase of the rest start
        #: closed forms as lower bounds of resting starts where fingers can meet (:meth:`_bounded_query`)
        self._bound_lifts: dict[tuple, RestingLifts] = {}
        #: answers of :meth:`cost_to_go` kept, and its counters
        self.oracle_cache_size = 200_000
        self._oracle_cache: dict[tuple[LatticeState, float], float] = {}
        self.oracle_stats = {"queries": 0, "hits": 0, "budget_exhausted": 0}

    @property
    def graph(self) -> StableRotationGraph:
        """The stable-rotation graph (built once, seconds for large objects)."""
        if self._graph is None:
            self._graph = StableRotationGraph(self.rules)
        return self._graph

    @property
    def gait(self) -> GaitHeuristic:
        """The gait-cost table of the heuristic (built once, or read from the table cache)."""
        if self._gait is None:
            if self.gait_goal is None:
                self._gait = GaitHeuristic(self.graph, max_goal=default_max_goal(self.graph))
            else:
                self._gait = GaitHeuristic(self.graph, max_goal=self.gait_goal, cache=False)
        return self._gait

    def prepare(self, warm_up: Sequence[float] = ()) -> float:
        """Build the graph and, for A*, the gait table now rather than on the first query; plan
        the ``warm_up`` goals and grow the goal-independent resting tree of the rest start to
        ``1.25×`` their costliest plan, then order its lift states for every goal the gait table
        covers (so that later queries near those goals do no resting or ordering work).

        :param warm_up: goal orientations, rad.
        :returns: seconds spent.
        """
        t0 = time.perf_counter()
        read_clock()  # the search's budget clock, compiled once per process
        memory_rates()  # what the held search keeps in hand before its deadline, measured once
        if self.rules.finger_detours:  # the block tables of the attach paths, and the kernels that price them
            self.rules.load_pricing_kernels()
        _ = self.graph
        if self.heuristic:
            _ = self.gait
        costs = [self.plan(float(theta_goal)).cost for theta_goal in warm_up]
        if warm_up:
            start = self.rules.initial_state()
            tree = self._tree(start)
            found = [c for c in costs if math.isfinite(c)]
            if found:  # goals near the warm-up ones then find their lift states settled
                tree.grow(_WARM_UP_MARGIN * max(found))
            tree.seed_table(self.graph)
            if self.heuristic and self.query_type is CompiledSearch:
                seed_orders(tree, self.gait, self.graph, gait_offsets(self.gait, start.k))
                if self.graph.resting_detach_useless:  # other resting starts: their lift states' gait values
                    for d in gait_offsets(self.gait, 0):
                        lift_gait_row(self.graph, self.gait, d)
                    lookahead_memo(self.graph, self.gait)  # made now, not in the first query
            self._warm_other_start(float(warm_up[0]))
        if self._runs_bounded_queries():
            self._load_resting_path_kernels()
        return time.perf_counter() - t0

    def _runs_bounded_queries(self) -> bool:
        """Resting starts go through the search over lower bounds of their resting phase
        (:meth:`_bounded_query`): the compiled search with the gait table, where resting detaches
        never pay."""
        return bool(self.heuristic and self.query_type is CompiledSearch and self.graph.resting_detach_useless)

    def _load_resting_path_kernels(self) -> None:
        """Bind the kernels of the search of a lift state's resting moves with the obstacles
        (:class:`~planner.resting.CompiledRestingPath`: its heuristic, its A* and its open
        bound) now, on a path from the rest start to itself: numba loads them from its cache
        on their first call in a process (about 25 ms for the three), which would otherwise fall
        to the first query that needs one. The planner keeps nothing of it."""
        root = resting_root(self.rules, self.rules.initial_state())
        path = CompiledRestingPath(self.rules, root, root)
        _ = path.bound
        path.advance(1)

    def _warm_other_start(self, theta_goal: float) -> None:
        """Plan ``theta_goal`` once from a resting start other than the rest start (a finger on the
        first sample it can attach to), so that the first such query loads no kernel and builds
        no goal-independent table; the planner keeps no state of it but its trees."""
        start = self.rules.initial_state()
        legal = np.flatnonzero(self.rules.action_mask(start, theta_goal))
        attaches = [int(a) for a in legal if decode_action(int(a), self.rules.n_samples).kind == "attach"]
        if attaches:
            state, _ = self.rules.apply(start, attaches[0], theta_goal)
            self.plan(theta_goal, start=state)

    def _tree(self, start: LatticeState) -> RestingTree:
        """The resting tree rooted at a resting start, kept for later queries (a few roots)."""
        root = resting_root(self.rules, start)
        tree = self._trees.pop(root, None)
        if tree is None:
            graph = self.graph
            simple = graph.resting_is_simple(root) and not self.rules.finger_detours  # closed forms ignore detours
            if root != resting_root(self.rules, self.rules.initial_state()) and simple:
                tree = RestingLifts(self.rules, graph, root)  # every lift state at once, in closed form
            else:
                tree = CompiledRestingTree(self.rules, root, not simple)
        self._trees[root] = tree  # most recently used last
        while len(self._trees) > _KEPT_TREES:  # the oldest goes, never the rest start's (grown by prepare)
            rest = resting_root(self.rules, self.rules.initial_state())
            self._trees.pop(next(k for k in self._trees if k != rest))
        return tree

    def _oracle_tree(self, start: LatticeState) -> RestingTree:
        """The resting phase of an oracle query from a resting start: the rest start's lift
        states in closed form too where that is exact (the plans keep the rest start's
        Dijkstra tree, which :meth:`prepare` grows ahead and whose order of equal-cost lift
        states they follow; the oracle needs the costs alone), else :meth:`_tree`."""
        graph = self.graph
        root = resting_root(self.rules, start)
        if not (graph.resting_is_simple(root) and self.heuristic) or \
                root != resting_root(self.rules, self.rules.initial_state()):
            return self._tree(start)
        if self._rest_lifts is None:
            self._rest_lifts = RestingLifts(self.rules, graph, root)
        return self._rest_lifts

    def _search_within(self, query_type: type, bounds, use_heuristic: bool, gait: GaitHeuristic | None,
                       deadline: float, expansions: int = 0):
        """A search of ``query_type`` given what is left of the query's budgets (the time to
        ``deadline``, the expansions past ``expansions``; at least 1 ms and 1 expansion), whose
        "budget exhausted" reason names the whole budgets."""
        return query_type(
            self.rules, self.graph, bounds, use_heuristic=use_heuristic,
            max_expansions=max(1, self.max_expansions - expansions),
            time_budget=max(1e-3, deadline - time.perf_counter()), gait=gait,
        ).whole_budget(self.max_expansions, self.time_budget)

    def _bounded_query(self, theta_goal: float, start: LatticeState, bounds, stats: dict,
                       cost_only: bool = False, deadline: float | None = None) -> tuple | None:
        """A resting start whose resting phase the closed form does not answer exactly (fingers
        can meet there): the search over lower bounds of the resting phase — every lift state the
        fingers' straight moves reach without the obstacles, the 2-finger ones whose free finger
        was parked again behind a sample included (a park changes which rollings it cuts), each
        at the closed form's cost (exact where resting detaches never pay, and no dearer than any
        way to the same lift state). Its "no plan" is final. Where its plan's resting moves have a
        legal order it is optimal; where they have none, that lift state's least cost with the
        obstacles is searched (:class:`~planner.resting.CompiledRestingPath`, a chunk at a time: its open
        bound, then its cost, replaces the straight cost) and the search runs again. Returns
        ``(actions, cost, search)``, ``(None, inf, search)`` for no plan or a spent budget, else
        ``None`` (the caller searches the resting phase state by state: also where more than
        :data:`_MAX_RESTING_PATHS` lift states needed a search with the obstacles, a start whose
        straight moves are far from its resting costs). With ``cost_only`` the
        actions are not built (``[]``)."""
        graph = self.graph
        if not self._runs_bounded_queries():
            return None
        root = resting_root(self.rules, start)
        if graph.resting_is_simple(root) and not self.rules.finger_detours:
            return None
        lifts = self._bound_lifts.pop(root, None) or RestingLifts(self.rules, graph, root, exact_only=False,
                                                                  reparks=True)
        self._bound_lifts[root] = lifts
        while len(self._bound_lifts) > _KEPT_TREES:
            self._bound_lifts.pop(next(iter(self._bound_lifts)))
        if deadline is None:
            deadline = time.perf_counter() + self.time_budget
        expansions = 0
        kept_paths = len(lifts.paths)  # searched for earlier goals from this start (the cap is per query)
        while True:
            search = self._search_within(CompiledSearch, bounds, True, self.gait, deadline, expansions)
            if search.gait is None:  # a goal past the gait table: the lower bounds are read with it only
                return None
            search.cost_only = cost_only
            result = search.run(start, lifts)
            expansions += search.expansions
            if result is None:  # no plan even without the obstacles, or the budget is spent
                stats["bounded_search"] = "budget exhausted" if search.exhausted else "no plan"
                return None, math.inf, search
            actions, cost = result
            row = int(search.lift_rows[search.seed_row]) if search.seed_row >= 0 else -1
            known = lifts.overrides.get(row)
            # a plan holds where its resting moves have a legal order with the fingers as obstacles
            # (or were searched with them); its held part is the kernel's, legal by construction,
            # and plan_from_actions replays a whole plan
            if row >= 0 and lifts.legal_moves_from(row) is not None:
                stats["bounded_search"] = "optimal"
                stats["resting_paths"] = len(lifts.paths)
                return actions, cost, search
            if row < 0 or (known is not None and known[1] is not None):  # pragma: no cover
                stats["bounded_search"] = "a searched resting path does not replay"
                return None
            # its straight moves have no legal order: search that lift state's resting phase with
            # the obstacles, a chunk at a time (its open bound replaces the straight cost meanwhile)
            path = lifts.paths.get(row)
            if path is None and len(lifts.paths) - kept_paths >= _MAX_RESTING_PATHS:
                stats["bounded_search"] = f"over {_MAX_RESTING_PATHS} lift states without a legal order"
                stats["resting_paths"] = len(lifts.paths) - kept_paths
                return None  # the lower bounds are far off here: the resting phase state by state
            if path is None:
                path = lifts.paths[row] = CompiledRestingPath(self.rules, root, lifts.key_of(row))
                chunk = _FIRST_PATH_CHUNK
            else:
                chunk = 4 * path.counter + 64
            settled = path.expansions
            path.advance(chunk, deadline)
            expansions += path.expansions - settled  # its states count toward the budget too
            if expansions >= self.max_expansions:
                stats["bounded_search"] = "budget exhausted"
                search.exhausted = search.exhausted_expansions()
                return None, math.inf, search
            if time.perf_counter() > deadline:
                stats["bounded_search"] = "budget exhausted"
                search.exhausted = search.exhausted_time()
                return None, math.inf, search
            if path.result is not None and self.rules.finger_detours and \
                    resting_moves_cost(self.rules, root, path.result[1]) > path.result[0] * (1 + 1e-9) + 1e-9:
                # an attach of that path costs more around the other fingers (now in rules.detours):
                # search it again, its cost so far a lower bound
                lifts.paths[row] = CompiledRestingPath(self.rules, root, lifts.key_of(row))
                lifts.overrides[row] = (path.result[0], None)
                continue
            lifts.overrides[row] = path.result if path.result is not None else (path.bound, None)

    def cost_to_go(self, states: Sequence[LatticeState], goals: Sequence[float] | np.ndarray | float) -> np.ndarray:
        """The batched cost-to-go oracle: the optimal cost from each state to its goal, µm
        (``inf`` where there is no plan; also where a query ran out of its budget, counted in
        :attr:`oracle_stats`). Same costs as :meth:`plan`, without building the plans: each
        query runs the compiled search alone, and answers are memoised per ``(state, goal)``
        (:attr:`oracle_cache_size` of them, least recently used dropped first).

        :param states: lattice states (resting or held).
        :param goals: one goal per state, or one for all, rad.
        :returns: ``float64`` array ``(len(states),)``.
        """
        _compiled_search()
        n = len(states)
        goal_array = np.broadcast_to(np.asarray(goals, dtype=np.float64), (n,)) if np.ndim(goals) == 0 else \
            np.asarray(goals, dtype=np.float64)
        if goal_array.shape != (n,):
            raise ValueError(f"goals must be one value or one per state ({n}), got shape {goal_array.shape}")
        out = np.empty(n)
        cache = self._oracle_cache
        stats = self.oracle_stats
        for i in range(n):
            goal = float(goal_array[i])
            key = (states[i], goal)
            value = cache.get(key)
            if value is None:
                value = self._cost_only(goal, states[i])
                cache[key] = value
                if len(cache) > self.oracle_cache_size:
                    cache.pop(next(iter(cache)))
                stats["queries"] += 1
            else:
                cache[key] = cache.pop(key)  # most recently used last
                stats["hits"] += 1
            out[i] = value
        return out

    def _cost_only(self, theta_goal: float, start: LatticeState) -> float:
        """The optimal cost of one query, without its plan (``inf``: none, or out of budget)."""
        gait = self.gait if self.heuristic else None
        query = self._open_query(theta_goal, start, {})
        if isinstance(query, Plan):
            return float(query.cost)
        start, bounds = query
        if self.query_type is not CompiledSearch:
            return float(self.plan(theta_goal, start).cost)
        if self.rules.finger_detours:  # the actions' costs are summed to price their attaches
            result, search, _, replayed = self._priced_search(theta_goal, start, bounds, {}, cost_only=True)
            if result is None:
                if search.failure_reason().startswith("budget exhausted"):
                    self.oracle_stats["budget_exhausted"] += 1
                return math.inf
            return float(replayed[1])  # the cost plan() returns
        t0 = time.perf_counter()
        bounded = self._bounded_query(theta_goal, start, bounds, {}, cost_only=True) if start.resting else None
        if bounded is not None:
            if bounded[0] is None and bounded[2].exhausted:
                self.oracle_stats["budget_exhausted"] += 1
            return float(bounded[1])
        tree = self._oracle_tree(start) if start.resting else None  # made within the budget
        search = self._search_within(CompiledSearch, bounds, self.heuristic, gait, t0 + self.time_budget)
        search.cost_only = True
        result = search.run(start, tree)
        if result is None:
            if search.exhausted:
                self.oracle_stats["budget_exhausted"] += 1
            return math.inf
        return result[1]

    def plan(self, theta_goal: float, start: LatticeState | None = None) -> Plan:
        """The cheapest plan from ``start`` (default: the rest start) to ``theta_goal``.

        :param theta_goal: goal orientation, rad (any finite value; several turns allowed).
        :param start: a lattice state (resting or held, 2 or 3 fingers, any parks).
        :returns: the :class:`Plan`, or a no-plan result with its reason.
        """
        _compiled_search()
        graph = self.graph
        gait = self.gait if self.heuristic else None
        stats = {"planner": self.name, "graph_seconds": graph.build_seconds,
                 "gait_seconds": gait.build_seconds if gait is not None else 0.0}
        query = self._open_query(theta_goal, start, stats)
        if isinstance(query, Plan):
            return query
        start, bounds = query
        t0 = time.perf_counter()
        collecting = gc.isenabled()
        gc.disable()  # a query allocates many small objects; collect after it, not during it
        try:
            result, search, rounds, replayed = self._priced_search(theta_goal, start, bounds, stats)
        finally:
            if collecting:
                gc.enable()
        stats.update(search.stats(time.perf_counter() - t0))
        stats["detour_rounds"] = rounds
        if result is None:
            return no_plan(search.failure_reason(), stats)
        actions, cost = result
        plan = plan_from_actions(self.rules, start, actions, float(theta_goal), cost, stats, replayed)
        stats["search_seconds"] = stats["seconds"]
        stats["seconds"] = time.perf_counter() - t0  # the whole query: search, labelling and replay
        return plan

    def _priced_search(self, theta_goal: float, start: LatticeState, bounds, stats: dict,
                       cost_only: bool = False) -> tuple:
        """One query's search: ``(result, search, rounds, replayed)``, ``result`` the
        ``(actions, cost)`` found or ``None``, ``replayed`` the :func:`~planner.plan.replay` of
        its actions with detours (else ``None``; with ``cost_only``, ``(None, cost)`` from
        :func:`~planner.plan.replay_cost`, the oracle's, which skips the rule checks)."""
        gait = self.gait if self.heuristic else None
        rounds = 0
        replayed = None
        deadline = time.perf_counter() + self.time_budget
        while True:
            rounds += 1
            bounded = self._bounded_query(theta_goal, start, bounds, stats, deadline=deadline) \
                if start.resting else None
            if bounded is not None:
                actions, cost, search = bounded
                result = None if actions is None else (actions, cost)
            else:
                tree = self._tree(start) if start.resting else None  # made within the budget
                search = self._search_within(self.query_type, bounds, self.heuristic, gait, deadline)
                result = search.run(start, tree)
            if result is None or not self.rules.finger_detours:
                break
            # lazy edge evaluation: the replay prices the plan's attaches around the other
            # fingers; where one costs more than the search charged, its exact cost is now
            # in rules.detours, the resting trees grown with the lower bound go, and the
            # query searches again
            replayed = (None, replay_cost(self.rules, start, result[0], float(theta_goal))) if cost_only else \
                replay(self.rules, start, result[0], float(theta_goal))
            if replayed[1] <= result[1] * (1 + 1e-9) + 1e-9:
                break
            self._trees.clear()
            if time.perf_counter() > deadline:
                search.exhausted = search.exhausted_time()
                result = None
                break
        return result, search, rounds, replayed


