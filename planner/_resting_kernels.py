"""numba kernels of the resting phase (private): :func:`grow` settles resting states in order
of cost, as :meth:`planner.resting.RestingTree.settle_one` does (its plain Python twin, compared
in the tests), for :class:`planner.resting.CompiledRestingTree`; :func:`path_advance` runs the
A* toward one resting state of :class:`planner.resting.RestingPath` (its twin) for
:class:`planner.resting.CompiledRestingPath`. Both read one move generator (:func:`_moves`).

A resting state is label free: the sorted *places* of the three fingers (rows of
:attr:`micromanip_env.lattice.LatticeRules.places`: a contact sample ``j < l``, or ``l`` + a
park row), encoded as one integer ``p0·B² + p1·B + p2`` (``p0 ≤ p1 ≤ p2``, ``B = 2l + 3``).

The tree lives in growable arrays that the caller keeps between calls (:class:`TreeArrays`):
per state its key, cost, parent, the move that reached it (kind ``1`` detach of sample ``a``,
``2`` attach from park row ``a`` to sample ``b``) and whether it is settled; the open list is a
binary heap of ``(cost, counter, state)``, ties broken by the counter like the twin's
``heapq``; ``seeds`` lists the settled states that can lift, in the order they settled.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import types
from numba.typed import Dict

from micromanip_env._path_kernels import detour_key

from ._kernels import JIT
from ._search_kernels import read_clock

njit = numba.njit(**{**JIT, "nogil": False})

#: bits of :attr:`micromanip_env.lattice.LatticeRules.near`
_CLOSE, _BACKOFF = 1, 2
#: ``counts`` entries
N_STATES, N_HEAP, COUNTER, N_SEEDS, EXPANSIONS, RELAXED = range(6)


class TreeArrays(NamedTuple):
    """The tree's arrays (see the module docstring); ``counts``: the entries ``N_STATES …
    RELAXED``."""

    key: np.ndarray
    g: np.ndarray
    parent: np.ndarray
    move: np.ndarray
    closed: np.ndarray
    heap_g: np.ndarray
    heap_c: np.ndarray
    heap_s: np.ndarray
    seeds: np.ndarray
    counts: np.ndarray


class RestingModel(NamedTuple):
    """The lattice tables the resting moves read."""

    accessible: np.ndarray
    separated: np.ndarray
    pickup2: np.ndarray
    pickup3: np.ndarray
    clear: np.ndarray  #: a resting detach's back-off keeps the part and substrate rule
    near: np.ndarray
    attach: np.ndarray  #: resting attach costs ``[park row, sample]``
    detach_cost: float
    #: exact attach costs known to exceed ``attach`` (:attr:`micromanip_env.lattice.LatticeRules.detours`)
    detours: object


def no_detours() -> Dict:
    """An empty dict of exact attach costs, for rules without detours."""
    return Dict.empty(key_type=types.int64, value_type=types.float64)


@njit
def encode(a, b, c, base):
    """The key of the places ``a, b, c`` (any order)."""
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    return (a * base + b) * base + c


@njit
def new_index(key: int):
    """A typed ``int64 → int64`` dict holding ``key → 0`` (the root's state), made in compiled
    code: a typed dict's methods called from Python compile once per process (about a second
    on 2 cores), this function loads from numba's cache."""
    index = Dict.empty(key_type=types.int64, value_type=types.int64)
    index[key] = 0
    return index


@njit
def state_of(index, key: int) -> int:
    """The state of ``key`` in ``index``, −1 where it has none (compiled: see :func:`new_index`)."""
    return index[key] if key in index else -1  # noqa: SIM401 - as in path_advance


@njit
def _grow1(a):
    b = np.empty(2 * a.shape[0], a.dtype)
    b[: a.shape[0]] = a
    return b


@njit
def _grow2(a):
    b = np.empty((2 * a.shape[0], a.shape[1]), a.dtype)
    b[: a.shape[0]] = a
    return b


@njit
def _less(hg, hc, i, j):
    return hg[i] < hg[j] or (hg[i] == hg[j] and hc[i] < hc[j])


@njit
def _swap(hg, hc, hs, i, j):
    hg[i], hg[j] = hg[j], hg[i]
    hc[i], hc[j] = hc[j], hc[i]
    hs[i], hs[j] = hs[j], hs[i]


@njit
def _heap_pop(hg, hc, hs, n):
    """Remove the heap's top (the caller read it); returns the new size."""
    n -= 1
    hg[0], hc[0], hs[0] = hg[n], hc[n], hs[n]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        m = left
        if left + 1 < n and _less(hg, hc, left + 1, left):
            m = left + 1
        if not _less(hg, hc, m, i):
            break
        _swap(hg, hc, hs, i, m)
        i = m
    return n


@njit
def _frontier(closed, hg, hc, hs, counts):
    """Drop settled states from the heap's top; the least cost not yet settled (``inf``: none)."""
    while counts[N_HEAP] > 0 and closed[hs[0]]:
        counts[N_HEAP] = _heap_pop(hg, hc, hs, counts[N_HEAP])
    return hg[0] if counts[N_HEAP] > 0 else np.inf


@njit
def frontier(ar: TreeArrays) -> float:
    """:meth:`planner.resting.RestingTree.frontier`."""
    return _frontier(ar.closed, ar.heap_g, ar.heap_c, ar.heap_s, ar.counts)


@njit
def _push(st, heap, counts, index, key, g, f, parent, kind, a, b):
    """The twin's ``_push`` into the state arrays ``st`` (cost ``g``) and the heap ``heap``
    (ordered by ``f``: ``g`` for the tree, ``g + h`` for the path search); returns both (grown
    where full)."""
    s_key, s_g, s_parent, s_move, s_closed = st
    hg, hc, hs = heap
    counts[RELAXED] += 1
    s = -1
    best = np.inf
    if key in index:
        s = index[key]
        best = s_g[s]
    if not g < best:
        return st, heap
    if s < 0:
        s = counts[N_STATES]
        if s == s_key.shape[0]:
            s_key, s_g, s_parent = _grow1(s_key), _grow1(s_g), _grow1(s_parent)
            s_move, s_closed = _grow2(s_move), _grow1(s_closed)
        s_key[s] = key
        s_closed[s] = False
        index[key] = s
        counts[N_STATES] += 1
    s_g[s] = g
    s_parent[s] = parent
    s_move[s, 0], s_move[s, 1], s_move[s, 2] = kind, a, b
    counts[COUNTER] += 1
    n = counts[N_HEAP]
    if n == hg.shape[0]:
        hg, hc, hs = _grow1(hg), _grow1(hc), _grow1(hs)
    hg[n], hc[n], hs[n] = f, counts[COUNTER], s
    i = n
    while i > 0:
        up = (i - 1) // 2
        if not _less(hg, hc, i, up):
            break
        _swap(hg, hc, hs, i, up)
        i = up
    counts[N_HEAP] = n + 1
    return (s_key, s_g, s_parent, s_move, s_closed), (hg, hc, hs)


@njit
def _moves(md: RestingModel, places, n_present, detaches, out_key, out_cost, out_move) -> int:
    """The legal resting moves out of the resting state with sorted ``places`` (its first
    ``n_present`` are contacts), in the twin's order (:func:`planner.resting.resting_moves`):
    next keys, costs and moves (kind ``1`` detach of sample ``a``, ``2`` attach from park row
    ``a`` to sample ``b``) written into the ``out_*`` buffers (``3 + 3·l`` rows); returns
    their count."""
    l = md.attach.shape[1]
    base = 2 * l + 3
    n = 0
    if detaches:
        for i in range(n_present):
            j = places[i]
            if not md.clear[j]:
                continue
            ok = True
            for o in range(3):
                if o != i and (md.near[j, places[o]] & _BACKOFF) != 0:
                    ok = False
            if not ok:
                continue
            a, b = places[(i + 1) % 3], places[(i + 2) % 3]
            out_key[n], out_cost[n] = encode(a, b, l + j, base), md.detach_cost
            out_move[n, 0], out_move[n, 1], out_move[n, 2] = 1, j, 0
            n += 1
    for i in range(n_present, 3):
        if i > n_present and places[i] == places[i - 1]:
            continue  # the same park row twice: the twin relaxes it once
        row = places[i] - l
        a, b = places[(i + 1) % 3], places[(i + 2) % 3]
        for j in range(l):
            if not md.accessible[j]:
                continue
            ok = True
            for o in range(3):
                if o == i:
                    continue
                q = places[o]
                if q < l:
                    if not md.separated[j, q]:
                        ok = False
                elif (md.near[j, q] & _CLOSE) != 0:
                    ok = False
            if ok:
                price = md.attach[row, j]
                if len(md.detours) > 0:
                    key = detour_key(1, row, j, a, b, l + 3, l, base)
                    if key in md.detours:
                        price = md.detours[key]
                out_key[n], out_cost[n] = encode(a, b, j, base), price
                out_move[n, 0], out_move[n, 1], out_move[n, 2] = 2, row, j
                n += 1
    return n


@njit
def _move_buffers(l: int):
    """The buffers :func:`_moves` writes into (at most ``3 + 3·l`` moves)."""
    return np.empty(3 + 3 * l, np.int64), np.empty(3 + 3 * l), np.empty((3 + 3 * l, 3), np.int64)


@njit
def _decode(key, base, l, places) -> int:
    """Write the sorted places of ``key`` into ``places``; returns how many are contacts."""
    places[0], places[1], places[2] = key // (base * base), (key // base) % base, key % base
    n_present = 0
    for i in range(3):
        n_present += places[i] < l
    return n_present


@njit
def grow(ar: TreeArrays, index, md: RestingModel, detaches: bool, limit: float, deadline: float,
         max_settle: int) -> TreeArrays:
    """Settle every state of cost ≤ ``limit`` (at most ``max_settle`` of them; stop early past
    ``deadline``, a ``time.perf_counter`` value): the twin's ``grow`` and
    ``settle_one``. Returns the arrays (grown where full); the clock is read every 32 states."""
    l = md.attach.shape[1]
    base = 2 * l + 3
    settled = 0
    places = np.empty(3, np.int64)
    out_key, out_cost, out_move = _move_buffers(l)
    st = (ar.key, ar.g, ar.parent, ar.move, ar.closed)
    heap = (ar.heap_g, ar.heap_c, ar.heap_s)
    seeds, counts = ar.seeds, ar.counts
    while settled < max_settle:
        top = _frontier(st[4], heap[0], heap[1], heap[2], counts)
        if counts[N_HEAP] == 0 or not top <= limit:  # settled to the end, or up to the limit
            break
        s = heap[2][0]
        g = heap[0][0]
        counts[N_HEAP] = _heap_pop(heap[0], heap[1], heap[2], counts[N_HEAP])
        st[4][s] = True
        counts[EXPANSIONS] += 1
        settled += 1
        n_present = _decode(st[0][s], base, l, places)
        # the places are sorted: the contacts first
        can_lift = (n_present == 2 and md.pickup2[places[0], places[1]]) or (
            n_present == 3 and md.pickup3[places[0], places[1], places[2]])
        if can_lift:
            if counts[N_SEEDS] == seeds.shape[0]:
                seeds = _grow1(seeds)
            seeds[counts[N_SEEDS]] = s
            counts[N_SEEDS] += 1
        n = _moves(md, places, n_present, detaches, out_key, out_cost, out_move)
        for m in range(n):
            ng = g + out_cost[m]
            st, heap = _push(st, heap, counts, index, out_key[m], ng, ng, s, out_move[m, 0], out_move[m, 1],
                             out_move[m, 2])
        if settled % 32 == 0 and read_clock() > deadline:  # a state relaxes up to 3 + 3·l moves
            break
    return TreeArrays(st[0], st[1], st[2], st[3], st[4], heap[0], heap[1], heap[2], seeds, counts)


@njit
def path_h(sc: np.ndarray, p0: int, p1: int, p2: int, goal: np.ndarray) -> float:
    """The twin's ``RestingPath._h``: the least over the six assignments of the places
    ``p0, p1, p2`` to the target's places ``goal`` of the sum of straight costs ``sc[place,
    want]`` (:func:`planner.resting.straight_costs`), summed in the twin's order."""
    g0, g1, g2 = goal[0], goal[1], goal[2]
    best = ((0.0 + sc[p0, g0]) + sc[p1, g1]) + sc[p2, g2]
    best = min(best, ((0.0 + sc[p0, g0]) + sc[p1, g2]) + sc[p2, g1])
    best = min(best, ((0.0 + sc[p0, g1]) + sc[p1, g0]) + sc[p2, g2])
    best = min(best, ((0.0 + sc[p0, g1]) + sc[p1, g2]) + sc[p2, g0])
    best = min(best, ((0.0 + sc[p0, g2]) + sc[p1, g0]) + sc[p2, g1])
    return min(best, ((0.0 + sc[p0, g2]) + sc[p1, g1]) + sc[p2, g0])


#: :func:`path_advance` statuses
PATH_OPEN, PATH_FOUND, PATH_NONE = 0, 1, 2


@njit
def path_advance(ar: TreeArrays, index, md: RestingModel, sc: np.ndarray, goal: np.ndarray, target: int,
                 max_expansions: int, deadline: float) -> tuple[TreeArrays, int, int]:
    """Run the A* of :class:`planner.resting.RestingPath` (its plain twin) on for at most
    ``max_expansions`` states, or until ``deadline`` (read every 16): the heap holds ``f``,
    the state arrays ``g``; a state is recorded only where its heuristic (:func:`path_h`
    toward ``goal``) is finite, and never again once settled. Returns the arrays, the status
    (:data:`PATH_OPEN`, :data:`PATH_FOUND`, :data:`PATH_NONE`) and the target's state (found)."""
    l = md.attach.shape[1]
    base = 2 * l + 3
    places = np.empty(3, np.int64)
    nxt = np.empty(3, np.int64)
    out_key, out_cost, out_move = _move_buffers(l)
    st = (ar.key, ar.g, ar.parent, ar.move, ar.closed)
    heap = (ar.heap_g, ar.heap_c, ar.heap_s)
    counts = ar.counts
    done = 0
    status, found = PATH_OPEN, -1
    while True:
        if counts[N_HEAP] == 0:
            status = PATH_NONE
            break
        s = heap[2][0]
        counts[N_HEAP] = _heap_pop(heap[0], heap[1], heap[2], counts[N_HEAP])
        if st[4][s]:
            continue
        if st[0][s] == target:
            status, found = PATH_FOUND, s
            break
        st[4][s] = True
        counts[EXPANSIONS] += 1
        g = st[1][s]
        n_present = _decode(st[0][s], base, l, places)
        n = _moves(md, places, n_present, True, out_key, out_cost, out_move)
        for m in range(n):
            ng = g + out_cost[m]
            key = out_key[m]
            t = state_of(index, key)
            if t >= 0 and (st[4][t] or not ng < st[1][t]):
                continue
            _decode(key, base, l, nxt)
            h = path_h(sc, nxt[0], nxt[1], nxt[2], goal)
            if not np.isfinite(h):
                continue
            st, heap = _push(st, heap, counts, index, key, ng, ng + h, s, out_move[m, 0], out_move[m, 1],
                             out_move[m, 2])
        done += 1
        if done >= max_expansions or (done % 16 == 0 and read_clock() > deadline):
            break
    return TreeArrays(st[0], st[1], st[2], st[3], st[4], heap[0], heap[1], heap[2], ar.seeds, counts), status, found
