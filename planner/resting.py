"""The resting phase: placing fingers while the object lies on the substrate, before the lift.

The resting phase happens at one orientation and does not depend on the goal, so its shortest
paths are a Dijkstra tree rooted at the resting start, grown only as far as a query needs and
kept by the planner for the next query. Its *lift states* (a pick-up grasp) become the seeds of
the held search, released in order of cost.

Resting states are label free: ``(sorted contact samples, sorted park rows of the free
fingers)`` (rows as in :attr:`LatticeRules.park_points`).
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
import weakref
from collections.abc import Sequence

import numpy as np

from micromanip_env._kernels import call_compiled
from micromanip_env.lattice import BACKOFF, CLOSE, LatticeRules, LatticeState

from . import _kernels

__all__ = [
    "CompiledRestingPath",
    "CompiledRestingTree",
    "RestingKey",
    "RestingLifts",
    "RestingPath",
    "RestingTree",
    "lift_grasps",
    "resting_moves",
    "resting_moves_cost",
    "resting_root",
    "straight_costs",
]

RestingKey = tuple[tuple[int, ...], tuple[int, ...]]


def resting_root(rules: LatticeRules, start: LatticeState) -> RestingKey:
    """The label-free key of a start: its sorted contact samples and the sorted park rows of its
    free fingers."""
    present = tuple(sorted(j for j in start.contacts if j is not None))
    parks = tuple(sorted(rules.park_row(f, p) for f, p in enumerate(start.parks) if start.contacts[f] is None))
    return present, parks


def _empty_seed_table() -> dict[str, np.ndarray]:
    return {"g": np.zeros(0), "tri": np.zeros(0, dtype=bool), "node": np.zeros(0, dtype=np.int64),
            "pos": np.zeros(0, dtype=np.int64), "park": np.zeros(0, dtype=np.int64)}


def backoff_clear(rules: LatticeRules, j: int, others: Sequence[int]) -> bool:
    """Whether a resting detach from sample ``j`` is legal with the other fingers at places
    ``others`` (as in :attr:`LatticeRules.near`): its straight back-off clear of the part and
    the substrate, and not within ``2r`` of another finger."""
    return bool(rules.detach_clear_resting[j]) and not any(rules.near[j, q] & BACKOFF for q in others)


def attach_end_clear(rules: LatticeRules, t: int, others: Sequence[int]) -> bool:
    """Whether a resting attach may end at accessible sample ``t`` with the other fingers at
    places ``others``: separated from every contact, not within ``2r`` of a parked finger."""
    l = rules.n_samples
    return not any(not rules.separated[t, q] if q < l else rules.near[t, q] & CLOSE for q in others)


def straight_cost(rules: LatticeRules, place: int, want: int) -> float:
    """One finger's straight cost from place ``place`` to place ``want`` (as in
    :attr:`LatticeRules.near`) while the object rests, without the other fingers: to a contact,
    its detach (if it touches another sample) and the attach; to the park behind sample ``s``,
    its straight cost to ``s`` and the back-off (``inf`` where ``s`` is not accessible or its
    back-off is blocked, or ``want`` is a home). The closed form's ``finger_costs``, per place."""
    if place == want:
        return 0.0
    l = rules.n_samples
    if want < l:  # a contact
        if place < l:
            return rules.detach_cost + float(rules.attach_cost_resting[place, want]) \
                if rules.detach_clear_resting[place] else math.inf
        return float(rules.attach_cost_resting[place - l, want])
    row = want - l  # parked behind sample ``row``: touch it, then back off
    if row >= l or not (rules.detach_clear_resting[row] and rules.tables.accessible[row]):
        return math.inf
    if place == row:
        return rules.detach_cost
    return straight_cost(rules, place, row) + rules.detach_cost


def resting_moves_cost(rules: LatticeRules, root: RestingKey, moves: Sequence[tuple]) -> float:
    """The exact cost of resting ``moves`` (``("attach", park row, j)``, ``("detach", j)``) from
    ``root``, each attach priced around the other two fingers
    (:meth:`LatticeRules.exact_attach_cost`)."""
    l = rules.n_samples
    places = [*root[0], *(l + row for row in root[1])]
    cost = 0.0
    for move in moves:
        if move[0] == "detach":
            places[places.index(move[1])] = l + move[1]
            cost += rules.detach_cost
            continue
        i = places.index(l + move[1])
        others = places[:i] + places[i + 1:]
        cost += rules.exact_attach_cost(True, move[1], move[2], others[0], others[1])
        places[i] = move[2]
    return cost


def check_key(name: str, key: RestingKey) -> None:
    """A resting key as :func:`resting_root` makes it: sorted contacts, sorted park rows, three
    fingers; else ``ValueError`` naming ``name``."""
    present, parks = key
    if len(present) + len(parks) != 3 or list(present) != sorted(present) or list(parks) != sorted(parks):
        raise ValueError(f"{name} must be a resting key (sorted contacts, sorted park rows, three fingers), "
                         f"got {key!r}")


def added(values) -> float:
    """The sum of ``values`` added left to right from ``0.0``, as the kernels add (the builtin
    ``sum`` of floats compensates its rounding from Python 3.12 on, and ties would then break
    otherwise than in the compiled twins)."""
    total = 0.0
    for v in values:
        total += v
    return total


def straight_costs(rules: LatticeRules) -> np.ndarray:
    """:func:`straight_cost` for every pair of places, ``(2l + 3, 2l + 3)`` (places as in
    :attr:`LatticeRules.near`: ``[place, want]``), in the same arithmetic."""
    l, c = rules.n_samples, float(rules.detach_cost)
    attach = np.asarray(rules.attach_cost_resting, dtype=float)  # [park row, sample], l + 3 rows
    clear = np.asarray(rules.detach_clear_resting, dtype=bool)
    n = 2 * l + 3
    out = np.full((n, n), np.inf)
    out[:l, :l] = np.where(clear[:, None], c + attach[:l], np.inf)  # contact → contact: detach, attach
    out[l:, :l] = attach  # park → contact
    parkable = clear & np.asarray(rules.tables.accessible, dtype=bool)
    to_row = out[:, :l].copy()
    np.fill_diagonal(to_row[:l], 0.0)  # the place touching ``row`` already
    out[:, l:2 * l] = np.where(parkable[None, :], to_row + c, np.inf)  # park behind ``row``: touch, back off
    out[np.arange(l), l + np.arange(l)] = np.where(parkable, c, np.inf)
    np.fill_diagonal(out, 0.0)
    return out


_RESTING_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
#: lift selections a closed form keeps (:attr:`RestingLifts.selected`)
SELECTED_KEPT = 256


def resting_model(rules: LatticeRules):
    """The tables the resting kernels read (:class:`planner._resting_kernels.RestingModel`) and
    the straight-cost matrix (:func:`straight_costs`), made once per rules."""
    cached = _RESTING_MODELS.get(rules)
    if cached is None:
        from . import _resting_kernels as rk

        t = rules.tables
        model = rk.RestingModel(
            accessible=np.ascontiguousarray(t.accessible, dtype=np.bool_),
            separated=np.ascontiguousarray(rules.separated, dtype=np.bool_),
            pickup2=np.ascontiguousarray(t.pickup2, dtype=np.bool_),
            pickup3=np.ascontiguousarray(t.pickup3, dtype=np.bool_),
            clear=np.ascontiguousarray(rules.detach_clear_resting, dtype=np.bool_),
            near=np.ascontiguousarray(rules.near, dtype=np.uint8),
            attach=np.ascontiguousarray(rules.attach_cost_resting, dtype=np.float64),
            detach_cost=float(rules.detach_cost),
            detours=rules.detours if rules.finger_detours else rk.no_detours())
        cached = _RESTING_MODELS[rules] = (model, np.ascontiguousarray(straight_costs(rules)))
    return cached


def _tree_arrays(key: int, size: int = 1024):
    """Empty :class:`planner._resting_kernels.TreeArrays` holding the root ``key`` (state 0,
    cost 0, on the heap with counter 0) and its index."""
    from . import _resting_kernels as rk

    ar = rk.TreeArrays(
        key=np.zeros(size, np.int64), g=np.zeros(size), parent=np.full(size, -1, np.int64),
        move=np.zeros((size, 3), np.int64), closed=np.zeros(size, np.bool_), heap_g=np.zeros(size),
        heap_c=np.zeros(size, np.int64), heap_s=np.zeros(size, np.int64), seeds=np.zeros(size, np.int64),
        counts=np.zeros(6, np.int64))
    ar.key[0] = key
    ar.counts[rk.N_STATES] = 1
    ar.counts[rk.N_HEAP] = 1
    return ar, rk.new_index(key)


def _moves_of(ar, state: int) -> list[tuple]:
    """The resting moves from the root to ``state`` along the compiled arrays' parents."""
    out = []
    while ar.parent[state] >= 0:
        kind, a, b = ar.move[state].tolist()
        out.append(("detach", a) if kind == 1 else ("attach", a, b))
        state = int(ar.parent[state])
    return out[::-1]


def moves_back(parent: dict[RestingKey, tuple[RestingKey | None, tuple]], key: RestingKey) -> list[tuple]:
    """The moves from the root to ``key`` along ``parent`` (``key → (its parent, the move that
    reached it)``, the root's parent ``None`` and its move a placeholder left out)."""
    out = []
    cur: RestingKey | None = key
    while cur is not None:
        prev, move = parent[cur]
        out.append(move)
        cur = prev
    return out[::-1][1:]


def resting_moves(rules: LatticeRules, key: RestingKey, detaches: bool = True) -> list[tuple[RestingKey, float, tuple]]:
    """The legal resting moves out of resting state ``key``, with the fingers as obstacles of
    each other: ``(next key, cost, move)``, the detaches first (``("detach", j)``: a contact
    whose straight back-off is clear of the part, the substrate and every other finger), then per
    distinct park row the attaches (``("attach", row, j)``: an accessible sample separated from
    the contacts, not within ``2r`` of another parked finger)."""
    present, parks = key
    near, l = rules.near, rules.n_samples
    out: list[tuple[RestingKey, float, tuple]] = []
    for j in present if detaches else ():
        if not backoff_clear(rules, j, [x for x in present if x != j] + [l + row for row in parks]):
            continue
        new = (tuple(x for x in present if x != j), tuple(sorted((*parks, j))))
        out.append((new, rules.detach_cost, ("detach", j)))
    if not parks:
        return out
    samples = np.flatnonzero(rules.resting_attach_mask(present))
    for i, row in enumerate(parks):
        if i and row == parks[i - 1]:
            continue
        rest = parks[:i] + parks[i + 1:]
        ends = samples
        for other in rest:  # no attach ends within 2r of a parked finger
            ends = ends[(near[ends, l + other] & CLOSE) == 0]
        costs = rules.attach_cost_resting[row, ends].tolist()
        if rules.finger_detours and len(rules.detours):  # exact costs known to be dearer (as the kernels)
            others = [*present, *(l + other for other in rest)]
            for i, j in enumerate(ends.tolist()):
                costs[i] = rules.detours.get(rules.detour_key(True, row, j, others[0], others[1]), costs[i])
        for j, c in zip(ends.tolist(), costs, strict=True):
            out.append(((tuple(sorted((*present, j))), rest), c, ("attach", row, j)))
    return out


class RestingPath:
    """The cheapest legal resting moves from ``root`` to resting state ``target``, with the
    fingers as obstacles of each other: A* over resting states (:func:`resting_moves`) guided by
    the fingers' straight moves without the obstacles, least over the assignments of fingers to
    the target's places (consistent where resting detaches never pay,
    :attr:`StableRotationGraph.resting_detach_useless`: each finger's straight cost obeys the
    triangle inequality), resumable: :meth:`advance` runs it on, and between runs :attr:`bound`
    is a lower bound of the answer (the least ``f`` still open).

    A target no legal move can enter last (an attach ending ``2r`` clear of its parked fingers,
    or a clear back-off into one of its parks) is unreachable at once.
    """

    def __init__(self, rules: LatticeRules, root: RestingKey, target: RestingKey) -> None:
        check_key("root", root)
        check_key("target", target)
        self.rules, self.root, self.target = rules, root, target
        l = rules.n_samples
        self._goal = [*target[0], *(l + row for row in target[1])]
        self.best = {root: 0.0}
        self.parent: dict[RestingKey, tuple[RestingKey | None, tuple]] = {root: (None, ("start",))}
        self.closed: set[RestingKey] = set()
        self.heap: list[tuple[float, int, RestingKey]] = []
        self.counter = 0
        #: ``(cost, moves)`` once settled (``(inf, [])``: unreachable), else ``None``
        self.result: tuple[float, list[tuple]] | None = None
        h0 = self._h(root) if self._enterable() else math.inf
        if math.isfinite(h0):
            self.heap.append((h0, 0, root))
        else:
            self.result = (math.inf, [])

    def _enterable(self) -> bool:
        """A necessary condition for reaching the target: some legal move can enter it last, and
        every two of its fingers could have come together — the later of the two arrived by an
        attach that ends ``2r`` clear of a parked finger, or by a back-off clear of the other
        finger — unless they were together at the root already."""
        rules, (present, parks) = self.rules, self.target
        near, l = rules.near, rules.n_samples
        if (present, parks) == self.root:
            return True
        root = [*self.root[0], *(l + row for row in self.root[1])]
        places = [*present, *(l + row for row in parks)]

        def arrives_beside(p: int, q: int) -> bool:  # p arrives (attach or back-off) while q is there
            if p < l:
                return not (q >= l and near[p, q] & CLOSE)
            row = p - l
            return row < l and bool(rules.detach_clear_resting[row]) and not near[row, q] & BACKOFF

        for a in range(3):
            for b in range(a + 1, 3):
                p, q = places[a], places[b]
                together = p in root and q in root and (p != q or root.count(p) > 1)
                if not (together or arrives_beside(p, q) or arrives_beside(q, p)):
                    return False
        for t in present:  # the last move attached ``t``
            if not any(near[t, l + row] & CLOSE for row in parks):
                return True
        for i, row in enumerate(parks):  # the last move backed off into park ``row``
            if row < l and backoff_clear(rules, row, list(present) + [l + r for k, r in enumerate(parks) if k != i]):
                return True
        return False

    def _h(self, key: RestingKey) -> float:
        l = self.rules.n_samples
        places = [*key[0], *(l + row for row in key[1])]
        return min(added(straight_cost(self.rules, p, t) for p, t in zip(places, order, strict=True))
                   for order in itertools.permutations(self._goal))

    @property
    def expansions(self) -> int:
        """Resting states expanded so far."""
        return len(self.closed)

    @property
    def bound(self) -> float:
        """A lower bound of the cost (the cost once settled)."""
        if self.result is not None:
            return self.result[0]
        heap = self.heap
        while heap and heap[0][2] in self.closed:
            heapq.heappop(heap)
        return heap[0][0] if heap else math.inf

    def advance(self, max_expansions: int, deadline: float = math.inf) -> tuple[float, list[tuple]] | None:
        """Run on for at most ``max_expansions`` states (or until ``deadline``); the
        :attr:`result` once settled, else ``None``."""
        heap, closed, best = self.heap, self.closed, self.best
        done = 0
        while self.result is None:
            if not heap:
                self.result = (math.inf, [])
                break
            _, _, key = heapq.heappop(heap)
            if key in closed:
                continue
            if key == self.target:
                self.result = (best[key], moves_back(self.parent, key))
                break
            closed.add(key)
            g = best[key]
            for new, cost, move in resting_moves(self.rules, key):
                ng = g + cost
                if ng < best.get(new, math.inf) and new not in closed:
                    hn = self._h(new)
                    if not math.isfinite(hn):
                        continue
                    best[new] = ng
                    self.parent[new] = (key, move)
                    self.counter += 1
                    heapq.heappush(heap, (ng + hn, self.counter, new))
            done += 1
            if done >= max_expansions or (done % 16 == 0 and time.perf_counter() > deadline):
                break
        return self.result


class CompiledRestingPath(RestingPath):
    """:class:`RestingPath` run by a numba kernel (:func:`planner._resting_kernels.path_advance`,
    the A* its plain twin): the same states expanded in the same order, the same cost and
    moves, the same open bound between runs; the planner's search of one lift state's resting
    phase (:meth:`~planner.rotations.StableRotationPlanner._bounded_query`). Its states live in
    the kernel's arrays: it has the twin's :attr:`result`, :attr:`bound`, :attr:`counter` and
    :attr:`expansions`, not its ``best``, ``parent``, ``closed`` and ``heap``."""

    def __init__(self, rules: LatticeRules, root: RestingKey, target: RestingKey) -> None:
        from . import _resting_kernels as rk

        check_key("root", root)
        check_key("target", target)
        self.rules, self.root, self.target = rules, root, target
        self._rk = rk
        self._model, self._sc = resting_model(rules)
        l = rules.n_samples
        self._base = 2 * l + 3
        places = [*root[0], *(l + row for row in root[1])]
        goal = [*target[0], *(l + row for row in target[1])]
        self._goal = np.array(goal, dtype=np.int64)
        self._target = int(rk.encode(*goal, self._base))
        self.result: tuple[float, list[tuple]] | None = None
        # places sorted
        h0 = float(call_compiled(rk.path_h, self._sc, *places, self._goal)) if self._enterable() else math.inf
        if not math.isfinite(h0):  # unreachable at once: no arrays
            self.result = (math.inf, [])
            self._ar = None
            return
        self._ar, self._index = _tree_arrays(int(rk.encode(*places, self._base)))
        self._ar.heap_g[0] = h0

    @property
    def counter(self) -> int:  # type: ignore[override]
        """States pushed so far (the twin's counter)."""
        return int(self._ar.counts[self._rk.COUNTER]) if self._ar is not None else 0

    @property
    def expansions(self) -> int:
        return int(self._ar.counts[self._rk.EXPANSIONS]) if self._ar is not None else 0

    @property
    def bound(self) -> float:
        if self.result is not None:
            return self.result[0]
        return float(call_compiled(self._rk.frontier, self._ar))

    def advance(self, max_expansions: int, deadline: float = math.inf) -> tuple[float, list[tuple]] | None:
        if self.result is not None:
            return self.result
        rk = self._rk
        self._ar, status, found = call_compiled(rk.path_advance, self._ar, self._index, self._model, self._sc,
                                                self._goal, self._target, int(max_expansions), float(deadline))
        if status == rk.PATH_FOUND:
            self.result = (float(self._ar.g[found]), _moves_of(self._ar, int(found)))
        elif status == rk.PATH_NONE:
            self.result = (math.inf, [])
        return self.result


class RestingTree:
    """Dijkstra over resting states from ``root``, grown on demand.

    :param rules: lattice rules (costs, tables).
    :param root: the resting start ``(contacts, park rows)``.
    :param detaches: relax resting detaches (``False`` only where they can never pay, see
        :attr:`StableRotationGraph.resting_detach_useless`).
    """

    def __init__(self, rules: LatticeRules, root: RestingKey, detaches: bool = True) -> None:
        self.rules = rules
        self.root = root
        self.detaches = detaches
        self.best: dict[RestingKey, float] = {root: 0.0}
        self.parent: dict[RestingKey, tuple[RestingKey | None, tuple]] = {root: (None, ("start",))}
        self.heap: list[tuple[float, int, RestingKey]] = [(0.0, 0, root)]
        self.closed: set[RestingKey] = set()
        #: settled lift states in order of cost: ``(g, key)``
        self.seeds: list[tuple[float, RestingKey]] = []
        self._table = _empty_seed_table()
        self.counter = 0
        self.expansions = 0
        self.relaxed = 0
        #: goal-independent columns the search derives from :meth:`seed_table`
        self.derived: dict = {}

    @property
    def size(self) -> int:
        """Resting states reached so far."""
        return len(self.best)

    def seed_table(self, graph) -> dict[str, np.ndarray]:
        """The settled lift states as arrays (cost, 3-finger?, node, position, park row or
        −1), converted once and extended as the tree grows.

        :param graph: the :class:`~planner.graph.StableRotationGraph` of the same rules.
        """
        done = len(self._table["g"])
        if done < len(self.seeds):
            rows = {"g": [], "tri": [], "node": [], "pos": [], "park": []}
            for g, (present, parks) in self.seeds[done:]:
                if len(present) == 3:
                    node, pos = graph.tri_at(present)
                    park = -1
                else:
                    node, pos = graph.pair_at(present)
                    park = parks[0]
                for name, value in zip(rows, (g, len(present) == 3, node, pos, park), strict=True):
                    rows[name].append(value)
            for name, values in rows.items():
                old = self._table[name]
                self._table[name] = np.concatenate([old, np.asarray(values, dtype=old.dtype)])
        return self._table

    def frontier(self) -> float:
        """Smallest cost not yet settled (``inf`` once the whole resting phase is settled)."""
        heap = self.heap
        while heap and heap[0][2] in self.closed:
            heapq.heappop(heap)
        return heap[0][0] if heap else math.inf

    def grow(self, limit: float, deadline: float = math.inf) -> None:
        """Settle every resting state of cost ≤ ``limit`` (stop early past ``deadline``, a
        ``time.perf_counter`` value: the caller then reports its budget exhausted)."""
        count = 0
        while self.frontier() <= limit and self.heap:
            self.settle_one()
            count += 1
            if count % 32 == 0 and time.perf_counter() > deadline:  # as the kernel
                return

    def settle_one(self) -> None:
        """Settle the cheapest unsettled resting state (call only when :meth:`frontier` is
        finite): record it if it can lift, relax its attaches and detaches."""
        rules = self.rules
        g, _, key = heapq.heappop(self.heap)
        self.closed.add(key)
        self.expansions += 1
        if rules.model._can_pick_up(key[0]):
            self.seeds.append((g, key))
        for new, c, move in resting_moves(rules, key, self.detaches):
            self._push(new, g + c, key, move)

    def _push(self, key: RestingKey, g: float, parent: RestingKey, move: tuple) -> None:
        self.relaxed += 1
        if g < self.best.get(key, math.inf):
            self.best[key] = g
            self.parent[key] = (parent, move)
            self.counter += 1
            heapq.heappush(self.heap, (g, self.counter, key))

    def moves_to(self, key: RestingKey) -> list[tuple]:
        """The resting moves from the root to a settled state."""
        return moves_back(self.parent, key)


class CompiledRestingTree(RestingTree):
    """:class:`RestingTree` grown by a numba kernel (:func:`planner._resting_kernels.grow`, the
    tree its plain twin): the same states settled in the same order (ties by the order they
    were reached), the same lift states, costs and moves; the planner's resting phase wherever
    the closed form is not exact.

    :param rules: lattice rules (costs, tables).
    :param root: the resting start ``(contacts, park rows)``.
    :param detaches: relax resting detaches (as :class:`RestingTree`).
    """

    def __init__(self, rules: LatticeRules, root: RestingKey, detaches: bool = True) -> None:
        from . import _resting_kernels as rk

        self.rules = rules
        self.root = root
        self.detaches = detaches
        self._rk = rk
        l = rules.n_samples
        self._base = 2 * l + 3
        present, parks = root
        check_key("root", root)
        places = [*present, *(l + row for row in parks)]
        self._model = resting_model(rules)[0]
        self._ar, self._index = _tree_arrays(int(rk.encode(*places, self._base)))
        self._table = _empty_seed_table()
        self.derived: dict = {}

    # -- the twin's counters and views -------------------------------------------------------------
    @property
    def size(self) -> int:
        return int(self._ar.counts[self._rk.N_STATES])

    @property
    def expansions(self) -> int:  # type: ignore[override]
        return int(self._ar.counts[self._rk.EXPANSIONS])

    @property
    def relaxed(self) -> int:  # type: ignore[override]
        return int(self._ar.counts[self._rk.RELAXED])

    def _key_of(self, state: int) -> RestingKey:
        base, l = self._base, self.rules.n_samples
        code = int(self._ar.key[state])
        places = (code // (base * base), (code // base) % base, code % base)
        return tuple(p for p in places if p < l), tuple(p - l for p in places if p >= l)

    @property
    def seeds(self) -> Sequence[tuple[float, RestingKey]]:  # type: ignore[override]
        """Settled lift states in order of cost: ``(g, key)`` (a view: an item is decoded when read)."""
        return _CompiledSeedView(self)

    def seed_table(self, graph) -> dict[str, np.ndarray]:
        """:meth:`RestingTree.seed_table` read from the kernel's arrays at once (the same rows)."""
        done, n = len(self._table["g"]), int(self._ar.counts[self._rk.N_SEEDS])
        if done < n:
            states = self._ar.seeds[done:n]
            code = self._ar.key[states]
            base, l = self._base, self.rules.n_samples
            p0, p1, p2 = code // (base * base), (code // base) % base, code % base  # sorted: contacts first
            tri = p2 < l
            row3 = graph.tri_lookup[p0, p1, np.where(tri, p2, 0)]
            row2 = graph.pair_lookup[p0, p1]
            add = {"g": self._ar.g[states], "tri": tri,
                   "node": np.where(tri, graph.tri_chain[row3], graph.pair_chain[row2]),
                   "pos": np.where(tri, graph.tri_pos[row3], graph.pair_pos[row2]),
                   "park": np.where(tri, -1, p2 - l)}
            for name, values in add.items():
                old = self._table[name]
                self._table[name] = np.concatenate([old, values.astype(old.dtype)])
        return self._table

    def frontier(self) -> float:
        return float(call_compiled(self._rk.frontier, self._ar))

    def grow(self, limit: float, deadline: float = math.inf) -> None:
        self._ar = call_compiled(self._rk.grow, self._ar, self._index, self._model, bool(self.detaches),
                                 float(limit), float(deadline), int(np.iinfo(np.int64).max))

    def settle_one(self) -> None:
        self._ar = call_compiled(self._rk.grow, self._ar, self._index, self._model, bool(self.detaches), math.inf,
                                 math.inf, 1)

    def moves_to(self, key: RestingKey) -> list[tuple]:
        present, parks = key
        l = self.rules.n_samples
        code = int(self._rk.encode(*[*present, *(l + row for row in parks)], self._base))
        state = int(self._rk.state_of(self._index, code))
        if state < 0 or not self._ar.closed[state]:
            raise KeyError(f"{key} is not a settled resting state")
        return _moves_of(self._ar, state)


class _CompiledSeedView(Sequence):
    """``seeds[i]`` of a :class:`CompiledRestingTree`: ``(g, key)`` of its ``i``-th settled lift state."""

    def __init__(self, tree: CompiledRestingTree) -> None:
        self._tree = tree

    def __len__(self) -> int:
        return int(self._tree._ar.counts[self._tree._rk.N_SEEDS])

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"seed {i} out of range: {n} settled lift states")
        state = int(self._tree._ar.seeds[i % n])
        return float(self._tree._ar.g[state]), self._tree._key_of(state)


def lift_grasps(graph) -> dict[str, np.ndarray]:
    """The grasps the object can be lifted in from a resting state (accessible samples, pairwise
    separated, a pick-up grasp), with their stable-rotation node and position; kept on ``graph``.

    :returns: ``tri3`` ``(n3, 3)`` and ``pair2`` ``(n2, 2)`` sorted samples; per lift state row of
        :func:`planner._kernels.resting_lifts` (3-finger grasps, then each 2-finger grasp thrice,
        once per finger left free): ``tri``, ``node``, ``pos``, ``free`` (2-finger rows) and
        ``targets`` ``(n, 3)`` (samples, −1 padded).
    """
    cached = graph.__dict__.get("_lift_grasps")
    if cached is not None:
        return cached
    rules = graph.rules
    t = rules.tables
    sep = rules.separated
    p3 = np.argwhere(t.pickup3)
    p3 = p3[(p3[:, 0] < p3[:, 1]) & (p3[:, 1] < p3[:, 2])]
    p3 = p3[t.accessible[p3].all(axis=1) & sep[p3[:, 0], p3[:, 1]] & sep[p3[:, 0], p3[:, 2]] & sep[p3[:, 1], p3[:, 2]]]
    p2 = np.argwhere(t.pickup2)
    p2 = p2[p2[:, 0] < p2[:, 1]]
    p2 = p2[t.accessible[p2].all(axis=1) & sep[p2[:, 0], p2[:, 1]]]
    rows3 = graph.tri_lookup[p3[:, 0], p3[:, 1], p3[:, 2]] if len(p3) else np.zeros(0, dtype=np.int64)
    rows2 = graph.pair_lookup[p2[:, 0], p2[:, 1]] if len(p2) else np.zeros(0, dtype=np.int64)
    if np.any(rows3 < 0) or np.any(rows2 < 0):  # pragma: no cover - a pick-up grasp is stable
        raise RuntimeError("a pick-up grasp is not a stable grasp of the graph")
    n3, n2 = len(p3), len(p2)
    targets = np.full((n3 + 3 * n2, 3), -1, dtype=np.int64)
    targets[:n3] = p3
    targets[n3:, :2] = np.repeat(p2, 3, axis=0)
    out = {
        "tri3": np.ascontiguousarray(p3, dtype=np.int64), "pair2": np.ascontiguousarray(p2, dtype=np.int64),
        # per lift state row of :func:`planner._kernels.resting_lifts`
        "tri": np.concatenate([np.ones(n3, dtype=bool), np.zeros(3 * n2, dtype=bool)]),
        "node": np.concatenate([graph.tri_chain[rows3], np.repeat(graph.pair_chain[rows2], 3)]).astype(np.int64),
        "pos": np.concatenate([graph.tri_pos[rows3], np.repeat(graph.pair_pos[rows2], 3)]).astype(np.int64),
        "length": np.concatenate([graph.tri_length[graph.tri_chain[rows3]],
                                  np.repeat(graph.pair_length[graph.pair_chain[rows2]], 3)]).astype(np.int64),
        "free": np.concatenate([np.full(n3, -1), np.tile(np.arange(3), n2)]).astype(np.int64), "targets": targets,
    }
    graph.__dict__["_lift_grasps"] = out
    return out


class _SeedView(Sequence):
    """``seeds[i]`` of a :class:`RestingLifts`: ``(g, key)`` of its ``i``-th settled lift state."""

    def __init__(self, lifts: RestingLifts) -> None:
        self._lifts = lifts

    def __len__(self) -> int:
        return len(self._lifts._settled)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        lifts = self._lifts
        row = int(lifts._settled[i])
        key = lifts.key_of(row)
        lifts._row_of[key] = row
        return float(lifts.g[row]), key


class RestingLifts:
    """The resting phase from ``root`` in closed form: every lift state and its least cost at once.

    Exact from a start where no finger can meet another
    (:meth:`StableRotationGraph.resting_is_simple`: no contact, every finger parked ``2r`` clear
    of every contact centre and back-off — with the fingers as obstacles of each other the order
    of the fingers' moves matters elsewhere) and where a finger never gains by stopping on the way
    (it attaches at most once: :attr:`StableRotationGraph.resting_detach_useless`). There the
    cheapest way from a resting start to a lift grasp sends each finger straight to its target
    (its detach first, if it touches another sample) and the cost is the sum over fingers, least
    over the ≤ 6 assignments of fingers to targets (:func:`planner._kernels.resting_lifts`).
    Separated targets can be attached in any order after the detaches. The result is the
    :class:`RestingTree`'s set of lift states with the same costs (compared in the tests), with its
    interface: lift states settle in order of cost as a query asks for more (:meth:`grow`).

    :param rules: lattice rules.
    :param graph: the stable-rotation graph of ``rules`` (its lift grasps).
    :param root: the resting start ``(contacts, park rows)``.
    :param exact_only: refuse a start where the closed form is not exact (where fingers can meet,
        :meth:`StableRotationGraph.resting_is_simple`); ``False`` builds it anyway, as the kernels'
        tests do.
    """

    def __init__(self, rules: LatticeRules, graph, root: RestingKey, exact_only: bool = True,
                 reparks: bool = False) -> None:
        if exact_only and not graph.resting_is_simple(root):
            raise ValueError(f"the closed form is exact only from a resting start where no finger can meet another "
                             f"(StableRotationGraph.resting_is_simple); {root} is not one")
        if reparks and exact_only:
            raise ValueError("reparks=True is for the closed form as lower bounds (exact_only=False)")
        self.rules = rules
        self.root = root
        self.detaches = True
        #: the 2-finger lift states whose free finger was parked again behind a sample take part
        #: (rows past the closed form's, :func:`planner._search_kernels.lift_select`; the
        #: compiled search with the gait table reads them)
        self.reparks = bool(reparks)
        #: lift state rows whose straight moves have no legal order, searched with the obstacles
        #: (:class:`RestingPath`): ``row -> (cost or lower bound so far, resting moves or None)``
        self.overrides: dict[int, tuple[float, list[tuple] | None]] = {}
        #: :func:`planner._search_kernels.lift_select`'s answers per ``(goal offset, count, tight)``: they
        #: read the closed form's costs and the gait table, not the overrides (at most
        #: :data:`SELECTED_KEPT`, the oldest dropped first)
        self.selected: dict[tuple[int, int, bool], tuple] = {}
        #: their searches, kept to run on
        self.paths: dict[int, RestingPath] = {}
        #: per lift state row asked so far, its fingers' chains of straight moves and their legal
        #: order (``None``: none); they depend on the row alone (the bounded query asks for each
        #: plan's row, and the plan's actions ask again)
        self._chain_memo: dict[int, list[list[tuple]]] = {}
        self._legal: dict[int, list[tuple] | None] = {}
        present, parks = root
        self._rows = np.array([*present, *parks], dtype=np.int64)
        self._contact = np.array([True] * len(present) + [False] * len(parks))
        #: per finger: a contact whose straight back-off is clear (always true for a park)
        self._clear = np.array([bool(rules.detach_clear_resting[j]) for j in present] + [True] * len(parks))
        lifts = self._lifts = lift_grasps(graph)
        self.tri, self.node, self.pos = lifts["tri"], lifts["node"], lifts["pos"]
        self._g: np.ndarray | None = None  # every lift state's cost, computed when first asked for
        self._settled = np.zeros(0, dtype=np.int64)
        self._row_of: dict[RestingKey, int] = {}
        self.seeds = _SeedView(self)
        self.expansions = 0
        self.relaxed = 0
        self.derived: dict = {}
        self._table: dict[str, np.ndarray] | None = None
        self._full: dict[str, np.ndarray] | None = None

    def _costs(self) -> None:
        lifts, rules = self._lifts, self.rules
        self._g = _kernels.resting_lifts(lifts["tri3"], lifts["pair2"], self._rows, self._contact, self._clear,
                                         rules.attach_cost_resting, rules.detach_cost)
        n3 = len(lifts["tri3"])
        self._park = np.full(len(self._g), -1, dtype=np.int64)
        self._park[n3:] = self._rows[lifts["free"][n3:]]
        self._pending = np.flatnonzero(np.isfinite(self._g))
        self._frontier = float(self._g[self._pending].min()) if len(self._pending) else math.inf

    @property
    def g(self) -> np.ndarray:
        """Every lift state's least cost (rows of :func:`planner._kernels.resting_lifts`)."""
        if self._g is None:
            self._costs()
        return self._g  # type: ignore[return-value]

    @property
    def park(self) -> np.ndarray:
        """Every lift state's park row of the finger left free (−1 for 3 fingers)."""
        if self._g is None:
            self._costs()
        return self._park

    @property
    def rows(self) -> np.ndarray:
        """The start's fingers: park rows, or contact samples (:attr:`contact`)."""
        return self._rows

    @property
    def contact(self) -> np.ndarray:
        return self._contact

    @property
    def clear(self) -> np.ndarray:
        """Per finger: its detach is allowed (a contact with a clear back-off, or a park)."""
        return self._clear

    @property
    def lifts(self) -> dict[str, np.ndarray]:
        """The graph's lift grasps (:func:`lift_grasps`)."""
        return self._lifts

    @property
    def size(self) -> int:
        """Lift states of the resting phase (all known from the start; their costs are not
        computed for this)."""
        return len(self._lifts["tri"])

    @property
    def repark_base(self) -> int:
        """The first re-parked lift state's row: ``n3 + 3·n2 + p·l + s`` is 2-finger grasp ``p``
        with its free finger parked behind sample ``s``."""
        return len(self._lifts["tri"])

    def grasp_row(self, rows: np.ndarray) -> np.ndarray:
        """Per lift state row, the closed form's row of its grasp (a re-parked one: its
        2-finger grasp's first row; the others are their own)."""
        rows = np.asarray(rows, dtype=np.int64)
        base, n3, l = self.repark_base, len(self._lifts["tri3"]), self.rules.n_samples
        return np.where(rows < base, rows, n3 + 3 * ((rows - base) // l))

    def key_of(self, row: int) -> RestingKey:
        """The label-free key ``(contacts, park rows)`` of lift state ``row``."""
        if row >= self.repark_base:
            p, s = divmod(row - self.repark_base, self.rules.n_samples)
            return tuple(int(x) for x in self._lifts["pair2"][p]), (int(s),)
        targets = tuple(int(x) for x in self._lifts["targets"][row] if x >= 0)
        parks = () if self.tri[row] else (int(self._rows[self._lifts["free"][row]]),)
        return targets, parks

    def frontier(self) -> float:
        """Smallest cost not yet settled (``inf`` once every lift state is settled)."""
        if self._g is None:
            self._costs()
        return self._frontier

    def grow(self, limit: float, deadline: float = math.inf) -> None:
        """Settle every lift state of cost ≤ ``limit``, in order of cost (ties: by row)."""
        g = self.g
        pending = self._pending
        take = g[pending] <= limit
        if not take.any():
            return
        new = pending[take]
        new = new[np.lexsort((new, g[new]))]
        self._pending = pending = pending[~take]
        self._frontier = float(g[pending].min()) if len(pending) else math.inf
        self._settled = np.concatenate([self._settled, new])
        self.expansions += len(new)
        self.relaxed += len(new)
        self._table = None

    def settle_one(self) -> None:
        """Settle the cheapest lift states not yet settled (those of the frontier's cost)."""
        self.grow(self.frontier())

    def seed_table(self, graph=None) -> dict[str, np.ndarray]:
        """The settled lift states as arrays, in order of cost (see :meth:`RestingTree.seed_table`)."""
        if self.reparks:
            raise ValueError("the re-parked lift states are read by the compiled search with the gait table only")
        if self._table is None:
            rows = self._settled
            self._table = {"g": self.g[rows], "tri": self.tri[rows], "node": self.node[rows], "pos": self.pos[rows],
                           "park": self.park[rows]}
        return self._table

    def full_table(self, graph) -> dict[str, np.ndarray]:
        """Every lift state as arrays (rows of :func:`planner._kernels.resting_lifts`), with the
        columns the search derives from them (:func:`planner.held.seed_columns`)."""
        cached = self._full
        if cached is None:
            lifts, rules = self._lifts, self.rules
            n3 = len(lifts["tri3"])
            out = np.full(len(self.g), rules.detach_cost)
            out[n3:] = graph.pair_out_cost[self.node[n3:], self.park[n3:]]
            slot = np.full(len(self.g), 3, dtype=np.int64)
            slot[n3:] = np.where(self.park[n3:] >= rules.n_samples, self.park[n3:] - rules.n_samples, 3)
            cached = self._full = {"g": self.g, "tri": self.tri, "node": self.node, "pos": self.pos,
                                   "park": self.park, "out": out, "slot": slot, "length": lifts["length"]}
        return cached

    def moves_to(self, key: RestingKey) -> list[tuple]:
        """The resting moves from the root to a settled lift state."""
        row = self._row_of.get(key)
        if row is None:
            settled = [int(r) for r in self._settled if self.key_of(int(r)) == key]
            if not settled:
                raise KeyError(f"{key} is not a settled lift state")
            row = settled[0]
        return self.moves_from(row)

    def moves_from(self, row: int) -> list[tuple]:
        """The resting moves from the root to lift state ``row``: per finger, its detach if it
        leaves a contact, its attach to its target (a re-parked free finger: its attach and its
        back-off there), the fingers' moves interleaved in a legal order (:meth:`_legal_order`;
        the chains one after the other when none is: the replay then refuses them)."""
        order = self.legal_moves_from(row)
        return order if order is not None else [move for ch in self._row_chains(row) for move in ch]

    def legal_moves_from(self, row: int) -> list[tuple] | None:
        """:meth:`moves_from` where its moves have a legal order with the fingers as obstacles
        (or lift state ``row``'s moves were searched with them), else ``None``."""
        known = self.overrides.get(row)
        if known is not None:  # its least cost with the obstacles, searched (or a bound only)
            return list(known[1]) if known[1] is not None else None
        if row not in self._legal:
            self._legal[row] = self._legal_order(self._row_chains(row))
        order = self._legal[row]
        return None if order is None else list(order)

    def _row_chains(self, row: int) -> list[list[tuple]]:
        """:meth:`_chains`, once per row."""
        chains = self._chain_memo.get(row)
        if chains is None:
            chains = self._chain_memo[row] = self._chains(row)
        return chains

    def _chains(self, row: int) -> list[list[tuple]]:
        """Per finger that moves, its chain of resting moves to lift state ``row``."""
        rows, contact = self._rows.tolist(), self._contact.tolist()
        rules, l = self.rules, self.rules.n_samples
        places = [r if k else l + r for r, k in zip(rows, contact, strict=True)]

        def to(f: int, t: int) -> float:  # as planner._kernels.finger_costs
            return straight_cost(rules, places[f], t)

        repark = None
        if row >= self.repark_base:  # the free finger parks again behind a sample
            p, repark = divmod(row - self.repark_base, l)
            targets = [int(x) for x in self._lifts["pair2"][p]]

            def parked_again(f: int) -> float:  # as planner._search_kernels.repark_reach and repark_others
                a, b = (g for g in range(3) if g != f)
                reach = math.inf if contact[f] and rows[f] == repark else straight_cost(rules, places[f], l + repark)
                return min(to(a, targets[0]) + to(b, targets[1]), to(b, targets[0]) + to(a, targets[1])) + reach

            free = min(range(3), key=parked_again)
        else:
            targets = [int(x) for x in self._lifts["targets"][row] if x >= 0]
            free = None if self.tri[row] else int(self._lifts["free"][row])
        fingers = [f for f in range(3) if f != free]
        best = min(itertools.permutations(fingers), key=lambda order: added(map(to, order, targets)))
        assigned = dict(zip(best, targets, strict=True))
        if repark is not None:
            assigned[free] = repark
        chains: list[list[tuple]] = []
        for f in range(3):
            if contact[f] and assigned.get(f) == rows[f]:
                continue  # stays on its contact
            chain: list[tuple] = [("detach", rows[f])] if contact[f] else []
            if f in assigned:
                chain.append(("attach", rows[f], assigned[f]))
            if f == free and repark is not None:
                chain.append(("detach", repark))
            if chain:
                chains.append(chain)
        return chains

    def _legal_order(self, chains: list[list[tuple]]) -> list[tuple] | None:
        """The fingers' move chains interleaved, each in its order, in the first order (depth
        first, earlier chains first) whose every move is legal with the fingers as obstacles of
        each other (back-offs and attach ends ``2r`` clear of the other fingers, attach ends
        separated from the contacts); ``None`` when none is."""
        rules, l = self.rules, self.rules.n_samples
        start = tuple(int(r) if c else l + int(r) for r, c in zip(self._rows, self._contact, strict=True))
        failed: set[tuple[int, ...]] = set()
        order: list[tuple] = []

        def legal(places: list[int], move: tuple) -> bool:
            here, there = (move[1], l + move[1]) if move[0] == "detach" else (l + move[1], move[2])
            if here not in places:
                return False
            i = places.index(here)
            others = places[:i] + places[i + 1:]
            ok = backoff_clear(rules, here, others) if move[0] == "detach" else attach_end_clear(rules, there, others)
            if ok and move[0] == "attach" and rules.finger_detours:  # its path keeps 2r from the others
                ok = rules.exact_attach_cost(True, move[1], there, others[0], others[1]) \
                    <= rules.attach_cost_resting[move[1], there]
            if not ok:
                return False
            places[i] = there
            return True

        def search(progress: tuple[int, ...], places: tuple[int, ...]) -> bool:
            if all(k == len(ch) for k, ch in zip(progress, chains, strict=True)):
                return True
            if progress in failed:
                return False
            for n, ch in enumerate(chains):
                k = progress[n]
                if k == len(ch):
                    continue
                now = list(places)
                if legal(now, ch[k]):
                    order.append(ch[k])
                    if search((*progress[:n], k + 1, *progress[n + 1:]), tuple(now)):
                        return True
                    order.pop()
            failed.add(progress)
            return False

        if search((0,) * len(chains), start):
            return order
        return None
