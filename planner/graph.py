"""The stable-rotation graph of one hand model (DESIGN §3, the paper's method).

A node is a **maximal stable rotation**: a stable grasp (2 or 3 contacts) together with every
grasp it rolls to, step by step, while each step stays legal — the segment of contact space
between its two limit grasps. Its states are numbered by *position* ``p = 0 … L−1`` from the
clockwise limit (``p + 1`` = one step counter-clockwise: every contact moves one sample back).

Nodes are finger-label free: a grasp is the set of its contact samples, and a free finger is the
*park row* it waits at (``LatticeRules.park_points``: row ``j < l`` after leaving sample ``j``,
rows ``l … l+2`` the homes). Costs depend only on these, so the search is exact on the labelled
lattice, and plans are turned back into labelled actions afterwards.

Edges leave a node anywhere along it:

- 3-finger node, position ``q``: detach the contact at sample ``x`` (``detach3``), reaching the
  2-finger node of the remaining pair, the free finger parked at row ``x``; cost ``C``.
- 2-finger node, position ``q``: attach the free finger at sample ``j`` (``stable3``), reaching a
  3-finger node; cost ``attach_cost_held[park row, j]``.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from micromanip_env.lattice import CLOSE, LatticeRules

from ._search_kernels import HeldGraph, pair_run

__all__ = ["StableRotationGraph"]


def _chains(stable: np.ndarray, ids: np.ndarray, edges: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """Maximal rolling chains of the sorted grasps ``ids`` (``(s, m)`` samples, ``m`` = 2 or 3).

    :returns: ``chain[s]``, ``pos[s]`` per grasp, and per chain its length.
    """
    s = len(ids)
    rolled = (ids - 1) % n  # one step counter-clockwise
    same_edges = np.all(edges[ids] == edges[rolled], axis=1)
    has_next = same_edges & stable[tuple(rolled.T)]
    back = (ids + 1) % n
    has_prev = np.all(edges[ids] == edges[back], axis=1) & stable[tuple(back.T)]
    # grasps are located through a dense code over sorted samples
    codes = _codes(ids, n)
    order = np.argsort(codes)
    sorted_codes = codes[order]
    next_code = _codes(np.sort(rolled, axis=1), n)
    nxt = np.full(s, -1, dtype=np.int64)
    where = np.searchsorted(sorted_codes, next_code[has_next])
    nxt[has_next] = order[where]
    heads = np.flatnonzero(~has_prev)  # clockwise limits
    chain = np.full(s, -1, dtype=np.int64)
    pos = np.full(s, -1, dtype=np.int64)
    cur = heads.copy()
    lengths = np.zeros(len(heads), dtype=np.int64)
    alive = np.ones(len(heads), dtype=bool)
    step = 0
    while alive.any():
        idx = np.flatnonzero(alive)
        chain[cur[idx]] = idx
        pos[cur[idx]] = step
        lengths[idx] += 1
        following = nxt[cur[idx]]
        alive[idx[following < 0]] = False
        cur[idx[following >= 0]] = following[following >= 0]
        step += 1
        if step > n + 1:  # a closed loop of rolls would be a full turn; never happens on polygons
            raise RuntimeError("stable rolling chain longer than a turn")
    if np.any(chain < 0):  # pragma: no cover - every grasp has a head behind it
        raise RuntimeError("rolling chain without a clockwise limit")
    return chain, pos, lengths


def _codes(ids: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(len(ids), dtype=np.int64)
    for col in range(ids.shape[1]):
        out = out * n + ids[:, col]
    return out


class StableRotationGraph:
    """Nodes and edges of the stable-rotation graph, built once from the stability tables.

    :param rules: the lattice rules (model, costs) the graph is built for.
    """

    def __init__(self, rules: LatticeRules) -> None:
        t0 = time.perf_counter()
        self.rules = rules
        tables = rules.tables
        n = self.n_samples = rules.n_samples
        edges = rules.model.samples.edges
        # -- 3-finger nodes -------------------------------------------------------------------
        tri = np.argwhere(tables.stable3)
        tri = tri[(tri[:, 0] < tri[:, 1]) & (tri[:, 1] < tri[:, 2])]
        self.tri_ids = tri
        self.tri_chain, self.tri_pos, self.tri_length = _chains(tables.stable3, tri, edges, n)
        self.tri_lookup = np.full((n, n, n), -1, dtype=np.int64)  # grasp -> row of tri_ids
        for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
            self.tri_lookup[tri[:, perm[0]], tri[:, perm[1]], tri[:, perm[2]]] = np.arange(len(tri))
        # -- 2-finger nodes -------------------------------------------------------------------
        pair = np.argwhere(tables.stable2)
        pair = pair[pair[:, 0] < pair[:, 1]]
        self.pair_ids = pair
        self.pair_chain, self.pair_pos, self.pair_length = _chains(tables.stable2, pair, edges, n)
        self.pair_lookup = np.full((n, n), -1, dtype=np.int64)
        self.pair_lookup[pair[:, 0], pair[:, 1]] = np.arange(len(pair))
        self.pair_lookup[pair[:, 1], pair[:, 0]] = np.arange(len(pair))
        #: 2-finger positions, flat: node ``u``'s position ``p`` is ``pair_offset[u] + p``
        self.pair_offset = np.concatenate([[0], np.cumsum(self.pair_length)]).astype(np.int64)
        #: ``pair_block[park row, flat position]``: a contact finger of that 2-finger grasp is
        #: within ``2r`` of a finger parked at that row, so rolling cannot enter it (DESIGN §3)
        l = rules.n_samples
        close = (rules.near[:l, l:] & CLOSE) != 0  # [sample, park row]
        flat = self.pair_offset[self.pair_chain] + self.pair_pos
        self.pair_block = np.zeros((close.shape[1], len(pair)), dtype=np.uint8)
        self.pair_block[:, flat] = (close[pair[:, 0]] | close[pair[:, 1]]).T
        #: some rolling of a 2-finger grasp is cut short by a parked finger
        self.has_pair_blocks = bool(self.pair_block.any())
        self._build_detach_edges(rules.detach3)
        self._build_attach_edges(tables.stable3)
        held = rules.attach_cost_held
        #: ``(2-finger node, park row)``: cheapest edge out of that node (heuristic bound)
        e = self.attach_edges
        self.pair_out_cost = np.full((len(self.pair_length), held.shape[0]), np.inf)
        for node in range(len(self.pair_length)):
            samples = np.unique(e["sample"][e["start"][node]:e["start"][node + 1]])
            if len(samples):
                self.pair_out_cost[node] = held[:, samples].min(axis=1)
        self._build_lookahead()
        self.resting_detach_useless = _resting_detach_useless(rules)
        #: per park row: a finger parked there never meets another finger (no contact centre
        #: within ``2r`` of it, no back-off passing within ``2r``)
        self.quiet_park = ~(rules.near[:l, l:] != 0).any(axis=0)
        #: the longest rolling chain (positions)
        self.max_length = int(max(self.tri_length.max(initial=1), self.pair_length.max(initial=1)))
        self.build_seconds = time.perf_counter() - t0

    @functools.cached_property
    def kernel_arrays(self) -> HeldGraph:
        """The graph as :func:`planner._search_kernels.held_search` reads it (contiguous)."""
        d, a = self.detach_edges, self.attach_edges
        c = np.ascontiguousarray
        return HeldGraph(
            tri_length=c(self.tri_length), pair_length=c(self.pair_length),
            d_start=c(d["start"]), d_q=c(d["q"]), d_chain=c(d["chain"]), d_pos=c(d["pos"]), d_park=c(d["park"]),
            a_start=c(a["start"]), a_q=c(a["q"]), a_sample=c(a["sample"]), a_chain=c(a["chain"]), a_pos=c(a["pos"]),
            tri_reach_lo=c(self.tri_reach_lo), tri_reach_hi=c(self.tri_reach_hi),
            tri_next_cost=c(self.tri_next_cost), pair_reach_lo=c(self.pair_reach_lo),
            pair_reach_hi=c(self.pair_reach_hi), pair_out_cost=c(self.pair_out_cost),
            attach_held=c(self.rules.attach_cost_held), a_lo=c(a["lo"]), a_hi=c(a["hi"]),
            pair_offset=c(self.pair_offset), pair_block=c(self.pair_block),
            max_degree=int(max(1, np.diff(d["start"]).max(initial=0), np.diff(a["start"]).max(initial=0))),
        )

    def pair_run(self, node: int, park: int, entry: int, lo: int, hi: int) -> tuple[int, int]:
        """The positions of 2-finger node ``node`` that rolling reaches from ``entry`` within
        ``[lo, hi]`` while a finger is parked at row ``park``: the run of positions around
        ``entry`` that no parked finger blocks (:attr:`pair_block`)."""
        return pair_run(self.pair_block, self.pair_offset, node, park, entry, lo, hi)

    def _build_lookahead(self) -> None:
        """One-edge lookahead for the heuristic: relative to a node's placement, the lattice
        span covered by the nodes its edges lead to, and the cheapest edge out of those."""
        d, a = self.detach_edges, self.attach_edges
        n_tri, n_pair = len(self.tri_length), len(self.pair_length)
        src = d["src"]
        shift = d["q"] - d["pos"]
        top, bottom = np.iinfo(np.int64).max, np.iinfo(np.int64).min  # no edge: nothing reachable
        self.tri_reach_lo = _group(np.minimum, src, shift, n_tri, top)
        self.tri_reach_hi = _group(np.maximum, src, shift + self.pair_length[d["chain"]] - 1, n_tri, bottom)
        nxt = self.pair_out_cost[d["chain"], d["park"]] if len(src) else np.zeros(0)
        self.tri_next_cost = _group(np.minimum, src, nxt, n_tri, np.inf)
        src = a["src"]
        shift = a["q"] - a["pos"]
        self.pair_reach_lo = _group(np.minimum, src, shift, n_pair, top)
        self.pair_reach_hi = _group(np.maximum, src, shift + self.tri_length[a["chain"]] - 1, n_pair, bottom)

    # -- edges -----------------------------------------------------------------------------------
    def _build_detach_edges(self, detach3: np.ndarray) -> None:
        tri = self.tri_ids
        src, q, dst_chain, dst_pos, park = [], [], [], [], []
        for leave in range(3):
            keep = [c for c in range(3) if c != leave]
            a, b, x = tri[:, keep[0]], tri[:, keep[1]], tri[:, leave]
            ok = detach3[a, b, x]
            rows = self.pair_lookup[a[ok], b[ok]]
            src.append(self.tri_chain[ok])
            q.append(self.tri_pos[ok])
            dst_chain.append(self.pair_chain[rows])
            dst_pos.append(self.pair_pos[rows])
            park.append(x[ok])
        self.detach_edges = _csr(
            len(self.tri_length), np.concatenate(src), q=q, chain=dst_chain, pos=dst_pos, park=park
        )

    def _build_attach_edges(self, stable3: np.ndarray) -> None:
        pair = self.pair_ids
        rows, samples = np.nonzero(stable3[pair[:, 0], pair[:, 1]])
        grasp = self.tri_lookup[pair[rows, 0], pair[rows, 1], samples]
        self.attach_edges = _csr(
            len(self.pair_length), self.pair_chain[rows], q=[self.pair_pos[rows]],
            sample=[samples], chain=[self.tri_chain[grasp]], pos=[self.tri_pos[grasp]],
            lo=[pair[rows, 0]], hi=[pair[rows, 1]],
        )

    def attach_prices(self, park: int, a: int, b: int) -> np.ndarray:
        """What the held search charges for the attach edges ``a … b−1`` from park row ``park``:
        the tabulated cost, or the exact one where :attr:`LatticeRules.detours` knows it (the
        plain twin of the kernel's read)."""
        e, rules = self.attach_edges, self.rules
        samples = e["sample"][a:b]
        out = rules.attach_cost_held[park, samples].astype(float)
        if rules.finger_detours and len(rules.detours):
            for i in range(b - a):
                key = rules.detour_key(False, park, int(samples[i]), int(e["lo"][a + i]), int(e["hi"][a + i]))
                if key in rules.detours:
                    out[i] = rules.detours[key]
        return out

    def resting_is_simple(self, root: tuple[tuple[int, ...], tuple[int, ...]]) -> bool:
        """From the resting start ``root`` (sorted contacts, sorted park rows), resting detaches
        never pay and every lift state's cost is the closed form of
        :class:`~planner.resting.RestingLifts`: :attr:`resting_detach_useless`, no contact, and
        every finger parked where it meets no other finger (:attr:`quiet_park`). Then a plan's
        resting detaches can be dropped: each finger waits where it is parked until its last
        attach, which no other finger's move comes near."""
        present, parks = root
        return self.resting_detach_useless and not present and bool(self.quiet_park[list(parks)].all())

    # -- lookups ---------------------------------------------------------------------------------
    def tri_at(self, contacts: tuple[int, int, int]) -> tuple[int, int]:
        """``(node, position)`` of a stable 3-finger grasp."""
        row = int(self.tri_lookup[contacts])
        return int(self.tri_chain[row]), int(self.tri_pos[row])

    def pair_at(self, contacts: tuple[int, int]) -> tuple[int, int]:
        """``(node, position)`` of a stable 2-finger grasp."""
        row = int(self.pair_lookup[contacts])
        return int(self.pair_chain[row]), int(self.pair_pos[row])

    # -- counts ----------------------------------------------------------------------------------
    def counts(self) -> dict[str, int | float]:
        """Node and edge counts. ``*_nodes``: finger-label free, per node of the graph;
        ``labelled_*_per_turn``: with finger labels (3-finger ×6, 2-finger ×6 with the free
        finger's park code: home or one of the ``l`` samples), placed at each of the ``m =
        ⌈2π/dθ⌉`` lattice orientations of one turn — the count comparable with Table I."""
        n = self.n_samples
        m = math.ceil(2 * math.pi / self.rules.dtheta)
        n_tri, n_pair = len(self.tri_length), len(self.pair_length)
        park_codes = n + 1
        det = len(self.detach_edges["q"])  # each position parks the finger elsewhere: distinct edges
        a = self.attach_edges
        src = a["src"]
        # an attach edge joins two rotations at a fixed relative shift, usable anywhere along
        # their overlap: count each (2-finger node, 3-finger node, shift) once
        att = len(np.unique(np.column_stack([src, a["chain"], a["q"] - a["pos"]]), axis=0)) if len(src) else 0
        return {
            "orientations_per_turn": m,
            "three_finger_nodes": n_tri,
            "two_finger_nodes": n_pair,
            "two_finger_nodes_with_park": n_pair * (n + 3),
            "detach_edges": det,
            "attach_edges": att,
            "attach_edge_positions": len(a["q"]),
            "labelled_nodes_per_turn": m * 6 * (n_tri + n_pair * park_codes),
            "labelled_nodes_per_turn_without_parks": m * 6 * (n_tri + n_pair),
            # each label-free edge: 6 labellings (×park codes for attach from a 2-finger state)
            "labelled_edges_per_turn": m * 6 * (det + att * park_codes),
            "build_seconds": self.build_seconds,
        }


def _resting_detach_useless(rules: LatticeRules) -> bool:
    """Whether a finger that attaches while the object rests never gains by detaching again:
    for every park row ``r``, accessible ``j`` and any later contact ``j'``,
    ``attach(r→j) + C + attach(j→j') ≥ attach(r→j')`` (resting and held tables). Then a
    plan's resting detaches can be dropped at no extra cost (dropping a contact only relaxes
    the separation of later attaches), and the resting search from a start without contacts
    skips them."""
    acc = np.flatnonzero(rules.tables.accessible)
    if not len(acc):
        return True
    rest, held, c = rules.attach_cost_resting, rules.attach_cost_held, rules.detach_cost
    first = rest[:, acc][:, :, None] + c
    again_resting = first + rest[acc][:, acc][None] >= rest[:, acc][:, None, :]
    again_held = first + held[acc][None] >= held[:, None, :]
    return bool(again_resting.all() and again_held.all())


def _group(ufunc: np.ufunc, src: np.ndarray, values: np.ndarray, n: int, empty: float) -> np.ndarray:
    """Per source node, ``ufunc``-reduction of ``values`` (``empty`` where a node has none)."""
    out = np.full(n, empty, dtype=np.result_type(values, type(empty)) if len(values) else type(empty))
    ufunc.at(out, src, values)
    return out


def _csr(n_nodes: int, src: np.ndarray, **columns: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Edges grouped by source node: ``start[v] … start[v+1]`` index every column (``src``: the
    source node of each edge)."""
    order = np.argsort(src, kind="stable")
    out = {name: np.concatenate(parts)[order].astype(np.int64) for name, parts in columns.items()}
    out["src"] = np.asarray(src, dtype=np.int64)[order]
    out["start"] = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n_nodes))]).astype(np.int64)
    return out
