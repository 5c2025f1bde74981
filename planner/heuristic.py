"""The goal-relative gait heuristic of :class:`~planner.rotations.StableRotationPlanner`.

Stability lives in the object frame, so the held search is periodic in the orientation index:
a node of the stable-rotation graph (a rolling chain) placed with its first position at lattice
index ``a`` (its *anchor*) offers the same edges wherever it is placed, each shifting the anchor
by a fixed amount. Whether, and at what gait cost, a chain placed at ``a`` leads to a chain
holding the goal index ``K`` depends only on the *offset* ``Δ = K − a``.

:class:`GaitHeuristic` holds, per 3-finger chain and offset, a lower bound of the gait cost
(attaches and detaches) of every plan from there to the goal: the shortest path in the *chain
graph* (3-finger chains and ``(2-finger chain, park row)`` pairs; edges: detach at cost ``C``,
attach at its cost from the park row), found by a backward multi-source Dijkstra from the goal-covering
``(chain, Δ)`` states (:func:`planner._kernels.backward_gait_dijkstra`). The table is for
goals strictly between lattice indices ``K`` and ``K + 1``, held by the chains that cover both
(a goal on the lattice uses the one-edge lookahead heuristic). Every plan's cost is its gait
cost plus its rotation cost, so

``h = table[chain, K − a] + w_rot·ρ·|θ_goal − θ|``

is admissible, and consistent (each edge lowers the table by at most its gait cost). 2-finger
states, whose park row fixes the next attach cost and whose parked finger may cut their rolling
short, read the same table's rows of the chain graph's ``(2-finger chain, park row, run)`` nodes
(:attr:`GaitHeuristic.pair`, found by :meth:`GaitHeuristic.pair_row` from the state's entry
position); those it lacks (lift states and starts parked elsewhere)
look one attach ahead (:func:`planner._kernels.pair_lookahead`). Values are stored as
``float32``, scaled down by a relative margin that keeps them consistent despite the rounding.

The table covers goals with ``|θ_goal| ≤ max_goal`` (default ``4π``) and search bounds up to
``max_goal + 2π``; queries beyond it fall back to the one-edge lookahead heuristic. It does not
depend on ``w_rot``, is built once per model (seconds) and cached on disk beside the stability
tables when those are cached.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from micromanip_env.files import write_atomic
from micromanip_env.lattice import LatticeRules
from micromanip_env.tables import cache_path

from . import _kernels
from ._search_kernels import GaitTable, pair_runs
from .graph import StableRotationGraph

__all__ = ["GaitHeuristic", "chain_graph", "default_max_goal"]

HEURISTIC_VERSION = 6
DEFAULT_MAX_GOAL = 4 * math.pi  #: rad
MAX_TABLE_TURNS = 10  #: the widest goal range a planner's gait table covers, turns
GAIT_TABLE_BYTES = 96e6  #: the largest gait table a planner builds for a wider range (:func:`default_max_goal`)


def chain_graph(graph: StableRotationGraph) -> dict[str, np.ndarray]:
    """The chain graph: nodes ``0 … n_tri − 1`` are the 3-finger chains, then one node per
    2-finger chain, park row and *run* that a detach edge leads to (the park fixes the next
    attach cost, and cuts the chain's rolling to the run of positions around the landing that
    no parked finger blocks, :meth:`StableRotationGraph.pair_run`); one edge per ``(source,
    target, anchor shift)`` with its least gait cost: ``C`` for a detach, the attach cost from the
    node's park row for an attach from a position of its run.

    :returns: ``src``, ``dst``, ``shift``, ``cost`` arrays, per node the offsets it covers
        (``cover_lo ≤ Δ < cover_hi``: a goal between two lattice indices its rolling reaches,
        ``lengths`` the chain's length) and, per 2-finger node, its ``pair_chain``, ``park`` row
        and run ``run_lo … run_hi``.
    """
    rules = graph.rules
    n_tri, n_pair = len(graph.tri_length), len(graph.pair_length)
    held = rules.attach_cost_held
    d, a = graph.detach_edges, graph.attach_edges
    d_src = d["src"]
    runs = pair_runs(graph.pair_block, graph.pair_offset, graph.pair_length.astype(np.int64),
                     d["chain"].astype(np.int64), d["park"].astype(np.int64), d["pos"].astype(np.int64))
    keys = np.column_stack([d["chain"], d["park"], runs]).astype(np.int64).reshape(-1, 4)
    pair_node, inverse = np.unique(keys, axis=0, return_inverse=True)
    pair_node = pair_node.reshape(-1, 4)
    d_dst = (n_tri + inverse.reshape(-1)).astype(np.int64)
    detaches = _least_per_edge(d_src, d_dst, d["q"] - d["pos"], np.full(len(d_src), rules.detach_cost))
    src, dst, shift, cost = ([part] for part in detaches)
    # attach edges of each 2-finger chain, grouped by (target chain, shift): from park row x,
    # the group costs the cheapest of its samples attachable from the node's run
    a_src = a["src"]
    a_shift = a["q"] - a["pos"]
    order = np.lexsort((a_shift, a["chain"], a_src))
    g_src, g_dst, g_shift, g_sample, g_q = a_src[order], a["chain"][order], a_shift[order], a["sample"][order], \
        a["q"][order]
    new_group = np.ones(len(order), dtype=bool)
    new_group[1:] = (g_src[1:] != g_src[:-1]) | (g_dst[1:] != g_dst[:-1]) | (g_shift[1:] != g_shift[:-1])
    heads = np.flatnonzero(new_group)
    chain_heads = np.searchsorted(g_src[heads], np.arange(n_pair + 1))
    edge_start = np.searchsorted(g_src, np.arange(n_pair + 1))
    parks_start = np.searchsorted(pair_node[:, 0], np.arange(n_pair + 1))
    for chain in range(n_pair):
        nodes = np.arange(parks_start[chain], parks_start[chain + 1])
        groups = heads[chain_heads[chain]:chain_heads[chain + 1]]
        if not len(nodes) or not len(groups):
            continue
        lo, hi = edge_start[chain], edge_start[chain + 1]
        q = g_q[lo:hi]
        usable = (q[None] >= pair_node[nodes, 2][:, None]) & (q[None] <= pair_node[nodes, 3][:, None])
        costs = np.where(usable, held[pair_node[nodes, 1]][:, g_sample[lo:hi]], np.inf)
        costs = np.minimum.reduceat(costs, groups - lo, axis=1).ravel()
        keep = np.isfinite(costs)
        src.append(np.repeat(n_tri + nodes, len(groups))[keep])
        dst.append(np.tile(g_dst[groups], len(nodes))[keep])
        shift.append(np.tile(g_shift[groups], len(nodes))[keep])
        cost.append(costs[keep])
    lengths = np.concatenate([graph.tri_length, graph.pair_length[pair_node[:, 0]]]).astype(np.int64)
    cover_lo = np.concatenate([np.zeros(n_tri, dtype=np.int64), pair_node[:, 2]]).astype(np.int64)
    cover_hi = np.concatenate([graph.tri_length - 1, pair_node[:, 3]]).astype(np.int64)
    return {
        "src": np.concatenate(src).astype(np.int64), "dst": np.concatenate(dst).astype(np.int64),
        "shift": np.concatenate(shift).astype(np.int64), "cost": np.concatenate(cost).astype(np.float64),
        "lengths": lengths, "cover_lo": cover_lo, "cover_hi": cover_hi,
        "pair_chain": pair_node[:, 0].copy(), "park": pair_node[:, 1].copy(),
        "run_lo": pair_node[:, 2].copy(), "run_hi": pair_node[:, 3].copy(),
    }


def default_max_goal(graph: StableRotationGraph, max_bytes: float = GAIT_TABLE_BYTES) -> float:
    """The goal range of the gait table a planner builds: :data:`MAX_TABLE_TURNS` turns where the
    table fits in ``max_bytes``, else the most whole turns that fit, at least
    :data:`DEFAULT_MAX_GOAL` (the table's size grows linearly with its range)."""
    d = graph.detach_edges
    n_rows = len(graph.tri_length) + len(np.unique(np.column_stack([d["chain"], d["park"]]), axis=0))
    n_rows += 4 * len(graph.pair_length)  # the lift states' first-attach rows
    dtheta = graph.rules.dtheta
    turns = MAX_TABLE_TURNS
    while turns > DEFAULT_MAX_GOAL / (2 * math.pi):
        goal = 2 * math.pi * turns
        n_offsets = 2 * (math.ceil(goal / dtheta) + 1 + math.floor((goal + 2 * math.pi) / dtheta + 1e-12)) \
            + graph.max_length + 3
        if 4 * n_rows * n_offsets <= max_bytes:
            return goal
        turns -= 1
    return DEFAULT_MAX_GOAL


def _least_per_edge(src, dst, shift, cost) -> tuple[np.ndarray, ...]:
    """One edge per ``(src, dst, shift)``: the cheapest."""
    if not len(src):
        return src, dst, shift, cost.astype(np.float64)
    order = np.lexsort((cost, shift, dst, src))
    src, dst, shift, cost = src[order], dst[order], shift[order], cost[order]
    first = np.ones(len(src), dtype=bool)
    first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1]) | (shift[1:] != shift[:-1])
    return (src[first].astype(np.int64), dst[first].astype(np.int64), shift[first].astype(np.int64),
            cost[first].astype(np.float64))


def _reverse_csr(n: int, src, dst, shift, cost) -> tuple[np.ndarray, ...]:
    order = np.argsort(dst, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(dst, minlength=n))]).astype(np.int64)
    return start, src[order], shift[order], cost[order]


class GaitHeuristic:
    """Lower bounds of the gait cost to the goal, per chain and anchor offset (see the module
    docstring).

    :param graph: the stable-rotation graph.
    :param max_goal: largest ``|θ_goal|`` the table covers, rad.
    :param cache: read and write the table beside the model's cached stability tables.
    """

    def __init__(self, graph: StableRotationGraph, max_goal: float = DEFAULT_MAX_GOAL, cache: bool = True) -> None:
        t0 = time.perf_counter()
        rules: LatticeRules = graph.rules
        self.graph = graph
        dtheta = rules.dtheta
        self.max_goal = float(max_goal)
        goal = math.ceil(self.max_goal / dtheta) + 1
        self.max_bound_index = math.floor((self.max_goal + 2 * math.pi) / dtheta + 1e-12)
        length = graph.max_length
        # offsets Δ = K − a of every state a query within these bounds can create (and Δ + 1)
        self.offset_lo = -(goal + self.max_bound_index) - 1
        self.n_offsets = 2 * (goal + self.max_bound_index) + length + 3
        self.n_tri = len(graph.tri_length)
        path = self._path() if cache else None
        loaded = self._load(path) if path is not None else None
        self.from_cache = loaded is not None
        if loaded is None:
            self.tri, self.pair_seed, self.pair, self.pair_index, self.pair_stop, self.pair_run = self._build()
            if path is not None:
                self._save(path)
        else:
            self.tri, self.pair_seed, self.pair, self.pair_index, self.pair_stop, self.pair_run = loaded
        self.build_seconds = time.perf_counter() - t0

    # -- build -----------------------------------------------------------------------------------
    def _build(self) -> tuple[np.ndarray, np.ndarray]:
        g = chain_graph(self.graph)
        n = len(g["lengths"])
        rev = _reverse_csr(n, g["src"], g["dst"], g["shift"], g["cost"])
        # a goal between lattice indices K and K + 1 is held by chains covering both
        full = _kernels.backward_gait_dijkstra(g["cover_lo"], g["cover_hi"], *rev, self.offset_lo, self.n_offsets)
        tri = _round_down(full[: self.n_tri], g["cost"])
        # 2-finger states reached by a detach: the chain graph's (2-finger chain, park row, run)
        # nodes, the runs of one (chain, park) in consecutive rows
        pair = _round_down(full[self.n_tri:], g["cost"])
        shape = (len(self.graph.pair_length), self.graph.rules.attach_cost_held.shape[0])
        pair_index = np.full(shape, -1, dtype=np.int64)
        pair_stop = np.zeros(shape, dtype=np.int64)
        _, first, count = np.unique(g["pair_chain"] * shape[1] + g["park"], return_index=True, return_counts=True)
        pair_index[g["pair_chain"][first], g["park"][first]] = first  # rows sorted by (chain, park, run)
        pair_stop[g["pair_chain"][first], g["park"][first]] = first + count
        pair_run = np.column_stack([g["run_lo"], g["run_hi"]]).astype(np.int64).reshape(-1, 2)
        # 2-finger lift states: the first attach from each home, or the cheapest from any row
        a = self.graph.attach_edges
        rules = self.graph.rules
        held = rules.attach_cost_held
        n_pair = len(self.graph.pair_length)
        a_src = a["src"]
        rows = [*held[rules.n_samples:rules.n_samples + 3], held.min(axis=0)]
        pair_seed = np.empty((n_pair, len(rows), self.n_offsets), dtype=np.float32)
        table = tri.astype(np.float64)
        for slot, row in enumerate(rows):
            src, dst, shift, cost = _least_per_edge(a_src, a["chain"], a["q"] - a["pos"], row[a["sample"]])
            start = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n_pair))]).astype(np.int64)
            bound = _kernels.first_attach_bound(
                table, start, dst, shift, cost, self.graph.pair_length.astype(np.int64) - 1, self.offset_lo,
            )
            pair_seed[:, slot] = _round_down(bound, g["cost"])
        return tri, pair_seed, pair, pair_index, pair_stop, pair_run

    # -- queries ---------------------------------------------------------------------------------
    @functools.cached_property
    def kernel_table(self) -> GaitTable:
        """The table as the search kernels read it (:class:`~planner._search_kernels.GaitTable`),
        one record for every query."""
        return GaitTable(use_gait=True, tri=self.tri, pair=self.pair, pair_index=self.pair_index,
                         pair_stop=self.pair_stop, pair_run=self.pair_run, offset_lo=int(self.offset_lo))

    def pair_row(self, node: int, park: int, entry: int) -> int:
        """The row of :attr:`pair` of 2-finger chain ``node`` with a finger parked at row
        ``park``, entered at position ``entry`` (the run of positions its rolling reaches from
        there, :meth:`StableRotationGraph.pair_run`); −1 where the table has none (plain twin
        of :func:`planner._search_kernels.gait_pair_row`)."""
        first = int(self.pair_index[node, park])
        if first < 0:
            return -1
        n = int(self.graph.pair_length[node])
        run = self.graph.pair_run(node, park, min(max(entry, 0), n - 1), 0, n - 1)
        for r in range(first, int(self.pair_stop[node, park])):
            if tuple(int(x) for x in self.pair_run[r]) == run:
                return r
        return -1

    def covers(self, goal_index: int, k_min: int, k_max: int) -> bool:
        """Whether every state of a query with floor goal index ``goal_index`` (a goal between
        it and the next index) and lattice bound ``[k_min, k_max]`` has its offset in the table."""
        lo, hi = goal_index - k_max, goal_index - k_min + self.graph.max_length - 1
        return lo >= self.offset_lo and hi < self.offset_lo + self.n_offsets - 1

    # -- cache -----------------------------------------------------------------------------------
    def _path(self) -> Path | None:
        model = self.graph.rules.model
        tables = cache_path(model.obj, model.params, model.n_samples)
        if not tables.exists():
            return None
        return tables.with_name(f"{tables.stem}-gait{HEURISTIC_VERSION}-{self._meta()['offsets']}.npz")

    def _meta(self) -> dict:
        g = self.graph
        return {
            "version": HEURISTIC_VERSION, "key": g.rules.model.key, "offsets": f"{self.offset_lo}+{self.n_offsets}",
            "tri": int(self.n_tri), "pair": len(g.pair_length),
            "detach_edges": len(g.detach_edges["q"]), "attach_edges": len(g.attach_edges["q"]),
            "attach_costs": hashlib.sha256(g.rules.attach_cost_held.tobytes()).hexdigest()[:20],
            "pair_block": hashlib.sha256(np.ascontiguousarray(g.pair_block).tobytes()).hexdigest()[:20],
        }

    def _load(self, path: Path) -> tuple[np.ndarray, ...] | None:
        try:
            with np.load(path, allow_pickle=False) as data:
                if json.loads(str(data["meta"])) != self._meta():
                    return None
                tri, pair_seed, pair, pair_index = data["tri"], data["pair_seed"], data["pair"], data["pair_index"]
                pair_stop, pair_run = data["pair_stop"], data["pair_run"]
        except (OSError, ValueError, KeyError, json.JSONDecodeError):
            return None
        n_pair, n_rows = len(self.graph.pair_length), self.graph.rules.attach_cost_held.shape[0]
        if (tri.shape != (self.n_tri, self.n_offsets) or pair_seed.shape != (n_pair, 4, self.n_offsets)
                or pair.ndim != 2 or pair.shape[1] != self.n_offsets or pair_index.shape != (n_pair, n_rows)
                or pair_index.dtype != np.int64 or pair_index.max(initial=-1) >= len(pair)
                or pair_stop.shape != (n_pair, n_rows) or pair_stop.dtype != np.int64
                or pair_stop.max(initial=0) > len(pair) or pair_run.shape != (len(pair), 2)
                or pair_run.dtype != np.int64):
            return None
        return tri, pair_seed, pair, pair_index, pair_stop, pair_run

    def _save(self, path: Path) -> None:
        meta = np.array(json.dumps(self._meta()))
        with contextlib.suppress(OSError):  # the cache is optional: a failed write keeps the table in memory
            write_atomic(path, lambda fh: np.savez(fh, meta=meta, tri=self.tri, pair_seed=self.pair_seed,
                                                   pair=self.pair, pair_index=self.pair_index,
                                                   pair_stop=self.pair_stop, pair_run=self.pair_run))


def _round_down(values: np.ndarray, edge_costs: np.ndarray) -> np.ndarray:
    """``float32`` values never above ``values``, scaled down by a margin that keeps a consistent
    table consistent despite the rounding (the margin on the cheapest edge exceeds the rounding
    error on the largest value)."""
    finite = values[np.isfinite(values)]
    top = float(finite.max()) if len(finite) else 0.0
    cheapest = float(edge_costs[edge_costs > 0].min()) if np.any(edge_costs > 0) else 1.0
    margin = max(1e-7, 2.0**-20 * top / cheapest)
    out = (values * (1.0 - margin)).astype(np.float32)
    over = out.astype(np.float64) > values
    out[over] = np.nextafter(out[over], np.float32(-np.inf))
    return out
