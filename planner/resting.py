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
import math

import numpy as np

from micromanip_env.lattice import LatticeRules, LatticeState

__all__ = ["RestingKey", "RestingTree", "resting_root"]

RestingKey = tuple[tuple[int, ...], tuple[int, ...]]


def resting_root(rules: LatticeRules, start: LatticeState) -> RestingKey:
    """The label-free key of a start: its sorted contact samples and the sorted park rows of its
    free fingers."""
    present = tuple(sorted(j for j in start.contacts if j is not None))
    parks = tuple(sorted(rules.park_row(f, p) for f, p in enumerate(start.parks) if start.contacts[f] is None))
    return present, parks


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
        self._table = {
            "g": np.zeros(0), "tri": np.zeros(0, dtype=bool), "node": np.zeros(0, dtype=np.int64),
            "pos": np.zeros(0, dtype=np.int64), "park": np.zeros(0, dtype=np.int64),
        }
        self.counter = 0
        self.expansions = 0
        self.relaxed = 0
        #: goal-independent columns the search derives from :meth:`seed_table`
        self.derived: dict = {}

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

    def grow(self, limit: float) -> None:
        """Settle every resting state of cost ≤ ``limit``."""
        while self.frontier() <= limit:
            self.settle_one()

    def settle_one(self) -> None:
        """Settle the cheapest unsettled resting state (call only when :meth:`frontier` is
        finite): record it if it can lift, relax its attaches and detaches."""
        rules = self.rules
        g, _, key = heapq.heappop(self.heap)
        self.closed.add(key)
        self.expansions += 1
        present, parks = key
        if rules.model._can_pick_up(present):
            self.seeds.append((g, key))
        for j in present if self.detaches else ():
            new = (tuple(x for x in present if x != j), tuple(sorted((*parks, j))))
            self._push(new, g + rules.detach_cost, key, ("detach", j))
        if not parks:
            return
        samples = np.flatnonzero(rules.resting_attach_mask(present))
        for i, row in enumerate(parks):
            if i and row == parks[i - 1]:
                continue
            rest = parks[:i] + parks[i + 1:]
            costs = (g + rules.attach_cost_resting[row, samples]).tolist()
            for j, c in zip(samples.tolist(), costs, strict=True):
                self._push((tuple(sorted((*present, j))), rest), c, key, ("attach", row, j))

    def _push(self, key: RestingKey, g: float, parent: RestingKey, move: tuple) -> None:
        self.relaxed += 1
        if g < self.best.get(key, math.inf):
            self.best[key] = g
            self.parent[key] = (parent, move)
            self.counter += 1
            heapq.heappush(self.heap, (g, self.counter, key))

    def moves_to(self, key: RestingKey) -> list[tuple]:
        """The resting moves from the root to a settled state."""
        out = []
        cur: RestingKey | None = key
        while cur is not None:
            parent, move = self.parent[cur]
            out.append(move)
            cur = parent
        return out[::-1][1:]
