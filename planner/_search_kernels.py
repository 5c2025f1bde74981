"""numba kernel of the stable-rotation planner's held search (private).

:func:`held_search` is one query of ``LabelFreeSearch`` (its plain Python reference twin in
``tests/reference_search.py``, compared in the tests) compiled whole: the release of the settled lift states
in order of ``f``, the open list ordered by ``(f bucket, −g, counter)``, the 3-finger and
2-finger expansions, the attach batches of the gait heuristic, the entry dominance test and the
stop rule. States are integers (see :func:`placement_key`), kept in growable arrays:

- ``states[s]``: kind (0: 3-finger, 1: 2-finger), node, park row (2-finger), ``k0``, entry
  position, parent state (``-1``: a root), and the move that reached it (kind and four
  fields, the tuples of the Python twin);
- ``cost[s]``: the best ``g`` found so far.

The resting tree stays in Python: the kernel sees its settled lift states and its frontier,
and returns :data:`NEED_RESTING` when the search reaches the frontier; the caller grows the
tree and runs the kernel again.
"""

from __future__ import annotations

import heapq
import time
from typing import NamedTuple

import numba
import numpy as np
from numba import types
from numba.typed import Dict

from micromanip_env._path_kernels import DetourModel, blocked_by, detour_key, price_attach

from ._kernels import JIT, finger_costs, lift2_costs, lift3_cost, pair_lookahead, seed_bound

#: the package's kernel policy; without ``nogil``, which the clock read (object mode) cannot keep
njit = numba.njit(**{**JIT, "nogil": False})

#: statuses
FOUND, NO_PLAN, NEED_RESTING, OUT_OF_EXPANSIONS, OUT_OF_TIME = 0, 1, 2, 3, 4
#: move kinds (``states[:, 6]``; fields in columns 7 … 10)
MOVE_START, MOVE_LIFT, MOVE_HDETACH, MOVE_HATTACH, MOVE_GOAL = 0, 1, 2, 3, 4
_POOL = 32  #: lift states selected per release round (as the twin's ``argpartition`` chunks)
_FRONT = 8  #: attach-batch edges put in order at a time (most batches release only their first few)
_FIRST_RUNS = 16  #: runs of lift states of least bound that :func:`lift_select` visits first
#: the clock is read every 256 expansions, and sooner once this many edges (lift-state releases
#: included) were relaxed or this many scanned since: an expansion of a 2-finger state on a or c
#: relaxes hundreds, and 256 of them took up to 50 ms; with the gait table its attaches go to a
#: batch unrelaxed (a 4-turn query on c: ~100 scanned per expansion, 256 expansions ~8 ms)
_CLOCK_EDGES = 1024
_CLOCK_SCANNED = 4096


class HeldGraph(NamedTuple):
    """The stable-rotation graph as :func:`held_search` reads it
    (:attr:`planner.graph.StableRotationGraph.kernel_arrays`): per node its length, the CSR
    detach edges of the 3-finger nodes (``d_*``: start, position ``q``, target chain, its entry
    position, park row) and attach edges of the 2-finger nodes (``a_*``: start, position ``q``,
    sample, target chain, entry position), the one-edge lookahead and the held attach costs
    ``(park row, sample)`` (lower bounds where the other fingers may block the path: the exact
    costs known so far are in the ``detours`` dict :func:`held_search` takes)."""

    tri_length: np.ndarray
    pair_length: np.ndarray
    d_start: np.ndarray
    d_q: np.ndarray
    d_chain: np.ndarray
    d_pos: np.ndarray
    d_park: np.ndarray
    a_start: np.ndarray
    a_q: np.ndarray
    a_sample: np.ndarray
    a_chain: np.ndarray
    a_pos: np.ndarray
    tri_reach_lo: np.ndarray
    tri_reach_hi: np.ndarray
    tri_next_cost: np.ndarray
    pair_reach_lo: np.ndarray
    pair_reach_hi: np.ndarray
    pair_out_cost: np.ndarray
    attach_held: np.ndarray
    a_lo: np.ndarray  #: per attach edge, the two contact samples of its 2-finger grasp (sorted)
    a_hi: np.ndarray
    pair_offset: np.ndarray
    pair_block: np.ndarray
    max_degree: int  #: the most edges out of one node (at least 1)


class GaitTable(NamedTuple):
    """The gait-cost table of :class:`planner.heuristic.GaitHeuristic` (``use_gait`` false:
    placeholder arrays, the one-edge heuristic instead)."""

    use_gait: bool
    tri: np.ndarray
    pair: np.ndarray
    pair_index: np.ndarray  #: first row of a (2-finger chain, park row)'s runs, −1 for none
    pair_stop: np.ndarray  #: one past its last row
    pair_run: np.ndarray  #: per row, the run of positions ``[a, b]`` rolling reaches
    offset_lo: int


class HeldQuery(NamedTuple):
    """One query's costs, goal, search bound, open-list policy and budgets."""

    detach_cost: float
    w_rho: float  #: ``w_rot·ρ``
    step_cost: float  #: ``w_rot·ρ·dθ``
    theta_goal: float
    dtheta: float
    k_min: int
    k_max: int
    goal_eps: float
    goal_index: int  #: floor of the goal's lattice index
    use_heuristic: bool
    keep_entry: bool  #: a node's entry position is part of the state
    bucket: float  #: open-list ``f`` bucket
    max_len: int  #: the longest node
    n_park: int  #: park rows of the held attach costs
    max_expansions: int
    deadline: float  #: ``time.perf_counter()`` past which the search stops
    #: seconds per byte to release memory and to grow an array into new memory
    #: (:func:`memory_rates`): the search keeps in hand before its deadline what releasing all
    #: it holds and growing its arrays that are nearly full would take
    free_rate: float
    grow_rate: float
    detours: bool  #: attaches cost the path around the other fingers (the :class:`DetourModel`)


class LiftSeeds(NamedTuple):
    """The search's roots: the settled lift states of the resting phase (cost ``g``, 3-finger
    or not, node, entry position, park row, one-edge bound, node length), an optional
    precomputed release order with its ``f`` lower bounds, or the held start as one root of cost
    0 (``held_start``)."""

    g: np.ndarray
    tri: np.ndarray
    node: np.ndarray
    pos: np.ndarray
    park: np.ndarray
    one_edge: np.ndarray
    length: np.ndarray
    order: np.ndarray
    lower: np.ndarray
    use_order: bool
    theta_h0: float  #: ``w_rot·ρ·|θ_goal − θ_start|`` (0 without heuristic)
    start_k: int
    frontier: float  #: cost past which the resting phase has more lift states (``inf``: none)
    held_start: bool


class HeldResult(NamedTuple):
    """What :func:`held_search` returns: ``moves`` the ``(m, 5)`` moves from the root to the
    goal (kind, fields), ``seed`` the lift state the plan starts from (``-1`` for a held start),
    ``nodes`` the search states created (the goal included), ``stop_level`` the open list's bound
    when the search needed more of the resting tree."""

    status: int
    cost: float
    moves: np.ndarray
    seed: int
    expansions: int
    relaxed: int
    nodes: int
    stop_level: float


@njit
def _grow_rows(a: np.ndarray, n: int) -> np.ndarray:
    if n < a.shape[0]:
        return a
    b = np.empty((2 * a.shape[0], a.shape[1]), a.dtype)
    b[: a.shape[0]] = a
    return b


@njit
def _grow(a: np.ndarray, n: int) -> np.ndarray:
    if n < a.shape[0]:
        return a
    b = np.empty(2 * a.shape[0], a.dtype)
    b[: a.shape[0]] = a
    return b


@njit
def _front(b_f: np.ndarray, first: int, count: int, after_f: float, after_row: int, out: np.ndarray) -> int:
    """Into ``out``, the rows of ``first … first + count − 1`` that come next after row
    ``after_row`` of cost bound ``after_f`` in order of ``(f, row)``, as many as ``out`` holds,
    in that order; returns how many."""
    n = 0
    size = len(out)
    for row in range(first, first + count):
        f = b_f[row, 0]
        if f < after_f or (f == after_f and row <= after_row):
            continue
        if n == size and not f < b_f[out[n - 1], 0]:  # ties: a later row never displaces an earlier one
            continue
        j = n if n < size else size - 1
        while j > 0 and f < b_f[out[j - 1], 0]:
            out[j] = out[j - 1]
            j -= 1
        out[j] = row
        if n < size:
            n += 1
    return n


@njit
def _lookup(d, key: int) -> int:
    """``d[key]``, or ``-1`` (numba's typed ``Dict.get`` returns an optional, unusable as an index)."""
    return d[key] if key in d else -1  # noqa: SIM401


@njit
def _covered(k_lo: int, k_hi: int, dtheta: float, theta_goal: float, eps: float) -> bool:
    return k_lo * dtheta - eps <= theta_goal <= k_hi * dtheta + eps


@njit
def _span(length: int, k0: int, k_min: int, k_max: int) -> tuple[int, int]:
    lo, hi = k_min - k0, k_max - k0
    return (lo if lo > 0 else 0), (hi if hi < length - 1 else length - 1)


@njit
def pair_run(pair_block, pair_offset, node, park, entry, lo, hi):
    """The positions ``[lo', hi'] ⊆ [lo, hi]`` of 2-finger node ``node`` that rolling reaches
    from ``entry`` while a finger is parked at row ``park``: each step must enter a position
    that the park does not block (the entry itself may be blocked: a step out of it is legal)."""
    row = pair_block[park]
    base = pair_offset[node]
    a = entry
    while a > lo and row[base + a - 1] == 0:
        a -= 1
    b = entry
    while b < hi and row[base + b + 1] == 0:
        b += 1
    return a, b


@njit
def pair_runs(pair_block, pair_offset, pair_length, node, park, entry):
    """:func:`pair_run` over a whole chain for arrays of ``(node, park, entry)``: ``(n, 2)``."""
    out = np.empty((len(node), 2), dtype=np.int64)
    for i in range(len(node)):
        out[i, 0], out[i, 1] = pair_run(pair_block, pair_offset, node[i], park[i], entry[i], 0,
                                        pair_length[node[i]] - 1)
    return out


@njit
def gait_pair_row(pair_index, pair_stop, pair_run_rows, pair_block, pair_offset, pair_length, node, park, entry):
    """The gait table's row of 2-finger chain ``node`` with a finger parked at row ``park``,
    entered at position ``entry``: the row of the run rolling reaches from there; −1 where the
    table has none."""
    first = pair_index[node, park]
    if first < 0:
        return -1
    n = pair_length[node]
    e = min(max(entry, 0), n - 1)
    a, b = pair_run(pair_block, pair_offset, node, park, e, 0, n - 1)
    for r in range(first, pair_stop[node, park]):
        if pair_run_rows[r, 0] == a and pair_run_rows[r, 1] == b:
            return r
    return -1


@njit
def _record(keys, key, s, states, cost, n_states, heap, counter, bucket, g, h, kind, node, park, k0, entry, parent,
            move, m1, m2, m3, m4):
    """Create (``s < 0``) or improve state ``s``: its fields, the move that reached it, its cost
    ``g``; queue it at ``f = g + h``. Returns the (possibly grown) arrays and the state count."""
    if s < 0:
        states = _grow_rows(states, n_states)
        cost = _grow(cost, n_states)
        s = n_states
        n_states += 1
        keys[key] = s
    row = states[s]
    row[0], row[1], row[2], row[3], row[4], row[5] = kind, node, park, k0, entry, parent
    row[6], row[7], row[8], row[9], row[10] = move, m1, m2, m3, m4
    cost[s] = g
    heapq.heappush(heap, (np.floor((g + h) / bucket) * bucket, -g, np.int64(counter), np.int64(s), g + h))
    return states, cost, n_states


@njit
def placement_key(kind: int, node: int, park: int, k0: int, k0_min: int, n_k: int, n_park: int) -> int:
    """Integer of a node placement: ``(3-finger node, k0)`` or ``(2-finger node, park, k0)``."""
    if kind == 0:
        return (node * n_k + (k0 - k0_min)) * 2
    return ((node * n_park + park) * n_k + (k0 - k0_min)) * 2 + 1


@njit
def seed_select(f: np.ndarray, rest: np.ndarray, n_rest: int, take: int) -> np.ndarray:
    """The ``take`` lift states of ``rest[:n_rest]`` with the smallest ``(f, index)``, in that
    order (a bounded max-heap over one pass)."""
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for r in range(n_rest):
        i = rest[r]
        if len(heap) < take:
            heapq.heappush(heap, (-f[i], -i))
        else:
            top_f, top_i = -heap[0][0], -heap[0][1]
            if f[i] < top_f or (f[i] == top_f and i < top_i):
                heapq.heapreplace(heap, (-f[i], -i))
    out = np.empty(len(heap), dtype=np.int64)
    for j in range(len(out) - 1, -1, -1):
        out[j] = -heapq.heappop(heap)[1]
    return out


@njit
def new_memo():
    """An empty typed ``int64 → float64`` dict (the lookahead memo), made in compiled code: a
    typed dict's methods called from Python compile once per process, this loads from cache."""
    return Dict.empty(key_type=types.int64, value_type=types.float64)


@njit
def memo_size(memo) -> int:
    """``len(memo)`` in compiled code (from Python it compiles once per process)."""
    return len(memo)


@njit
def _held_bytes(states, cost, offered, b_f, b_i, batches, fronts, heap, keys, slots) -> int:
    """About how many bytes the held search holds (its arrays, heap entries and dict entries)."""
    return (states.nbytes + cost.nbytes + offered.nbytes + b_f.nbytes + b_i.nbytes + batches.nbytes + fronts.nbytes
            + 40 * len(heap) + 48 * (len(keys) + len(slots)))


@njit
def _growth_bytes(states, cost, n_states, offered, n_offered, b_f, b_i, n_b, n_keys, keys_size, max_degree) -> int:
    """Bytes the held search would write if its arrays, or its state dict (numba's: 2/3 full,
    doubled and rehashed; ``keys_size`` its table size), that one more expansion can fill grew
    now: 0 where none is due."""
    grow = 0
    if n_states + max_degree >= states.shape[0]:
        grow += 2 * (states.nbytes + cost.nbytes)
    if n_offered + max_degree >= offered.shape[0]:
        grow += 2 * offered.nbytes
    if n_b + max_degree >= b_f.shape[0]:
        grow += 2 * (b_f.nbytes + b_i.nbytes)
    if 3 * (n_keys + max_degree) >= 2 * keys_size:
        grow += 96 * n_keys
    return grow


@njit
def memory_rates() -> tuple[float, float]:
    """Seconds per byte, measured here, of releasing memory and of growing an array (new memory
    twice the size, the old copied in): 32 MiB filled, grown to 64 MiB, both released."""
    n = 1 << 22
    a = np.empty(n)
    for i in range(n):
        a[i] = i
    t0 = read_clock()
    b = np.empty(2 * n)
    b[:n] = a
    b[n:] = 0.0
    t1 = read_clock()
    keep = b[n - 1] + a[n // 2]
    a = np.empty(1)
    b = np.empty(1)
    t2 = read_clock()
    a[0] = b[0] = keep
    return max(0.0, t2 - t1) / (24.0 * n), max(0.0, t1 - t0) / (16.0 * n)


@njit
def read_clock() -> float:
    """``time.perf_counter()`` from compiled code. Numba compiles its object-mode block once per
    process, on the first call (tenths of a second; its on-disk cache does not keep it), and
    every kernel calling this function shares that compilation:
    :meth:`~planner.rotations.StableRotationPlanner.prepare` calls it, so that no query pays it."""
    with numba.objmode(now="float64"):
        now = time.perf_counter()
    return now


@njit
def held_search(gr: HeldGraph, gt: GaitTable, hq: HeldQuery, sd: LiftSeeds, dm: DetourModel) -> HeldResult:
    """One held search (the records: :class:`HeldGraph`, :class:`GaitTable`, :class:`HeldQuery`,
    :class:`LiftSeeds`, and with ``hq.detours`` the held :class:`DetourModel`); returns a
    :class:`HeldResult`.

    With ``hq.detours`` an attach whose tabulated path passes within ``2r`` of one of the two
    contact fingers costs the path around them. Its exact cost, where :func:`price_attach` has
    not priced it yet, is paid lazily: the edge is offered at the tabulated cost (a lower bound)
    and priced when it is about to enter the search (an attach batch releases it; without the
    gait table, when it is relaxed). An edge that then costs more goes back to the open list at
    its exact cost, as a batch of its own."""
    tri_length, pair_length, attach_held = gr.tri_length, gr.pair_length, gr.attach_held
    a_lo, a_hi = gr.a_lo, gr.a_hi
    use_detours = hq.detours
    # what the attach loops read of the detour model, as locals: a helper given the whole record
    # once per edge cost about 0.2 µs an edge (0.25 ms per expansion of a 2-finger lift state on c)
    dm_blocks, dm_priced, dm_detours = dm.blocks, dm.priced, dm.detours
    dm_dims = np.array([1 if dm.resting else 0, dm.table.shape[0], dm.table.shape[1], dm.places.shape[0]], np.int64)
    d_start, d_q, d_chain, d_pos, d_park = gr.d_start, gr.d_q, gr.d_chain, gr.d_pos, gr.d_park
    a_start, a_q, a_sample, a_chain, a_pos = gr.a_start, gr.a_q, gr.a_sample, gr.a_chain, gr.a_pos
    use_gait, gait_tri, offset_lo = gt.use_gait, gt.tri, gt.offset_lo
    detach_cost, w_rho, step_cost, theta_goal, dtheta = hq.detach_cost, hq.w_rho, hq.step_cost, hq.theta_goal, hq.dtheta
    k_min, k_max, goal_eps, goal_index, use_heuristic = hq.k_min, hq.k_max, hq.goal_eps, hq.goal_index, hq.use_heuristic
    keep_entry, bucket, max_len, n_park = hq.keep_entry, hq.bucket, hq.max_len, hq.n_park
    max_expansions, deadline = hq.max_expansions, hq.deadline
    seed_g, seed_tri, seed_node, seed_pos, seed_park = sd.g, sd.tri, sd.node, sd.pos, sd.park
    seed_one_edge, seed_length, seed_order, seed_lower = sd.one_edge, sd.length, sd.order, sd.lower
    use_order, theta_h0, start_k, frontier = sd.use_order, sd.theta_h0, sd.start_k, sd.frontier
    held_start = sd.held_start
    inf = np.inf
    k0_min = k_min - max_len
    n_k = k_max - k0_min + 1
    n_e = max_len + 1
    keys = Dict.empty(key_type=types.int64, value_type=types.int64)
    slots = Dict.empty(key_type=types.int64, value_type=types.int64)
    states = np.empty((256, 11), dtype=np.int64)
    cost = np.empty(256)
    n_states = 0
    # per placement slot: offered-cost block start, its length, head of the expanded-entry list
    slot_rows = np.empty((64, 3), dtype=np.int64)
    n_slots = 0
    offered = np.empty(1024)
    n_offered = 0
    exp_entry = np.empty(64, dtype=np.int64)
    exp_g = np.empty(64)
    exp_next = np.empty(64, dtype=np.int64)
    exp_run = np.empty((64, 2), dtype=np.int64)  # the positions that entry reached
    n_exp = 0
    # attach batches: parent state, first edge row, edge count, edges released, front length, front cursor;
    # edges (in the order they were offered): f, h, g / q, sample, chain, pos. The front holds the next
    # edges in order of (f, row): the twin's stable sort, put in order a few at a time
    batches = np.empty((64, 6), dtype=np.int64)
    fronts = np.empty((64, _FRONT), dtype=np.int64)
    n_batches = 0
    b_f = np.empty((256, 3))
    b_i = np.empty((256, 6), dtype=np.int64)  # q, sample, chain, pos, edge, priced (0: a lower bound)
    n_b = 0
    heap = [(0.0, 0.0, np.int64(0), np.int64(0), 0.0)]
    heap.pop()
    counter = 0
    relaxed = 0
    scanned = 0  # edges of expanded states looked at
    clock_expansions = clock_relaxed = clock_scanned = 0  # the counts when the clock was last read
    expansions = 0
    found = inf
    goal_parent = -1
    goal_k = 0
    goal_set = False
    # lift-state release (order of f): scored prefix, pool (sorted), rest (scored, unpooled)
    n_seeds = len(seed_g)
    n_scored = 1 if use_order else max(n_seeds, 1)  # the precomputed order needs no scoring
    seed_f = np.full(n_scored, inf)
    rest = np.empty(n_scored, dtype=np.int64)
    n_rest = 0
    pool = np.empty(0, dtype=np.int64)
    cursor = 0
    block = 0
    status = NO_PLAN
    stop_level = inf
    in_pool = np.zeros(n_scored, dtype=np.bool_)
    edge_idx = np.empty(64, dtype=np.int64)
    edge_cost = np.empty(64)
    max_degree = gr.max_degree
    # a growth of the largest arrays, or of the state dict (numba's: 2/3 full, doubled and
    # rehashed), due within an expansion: timed once per capacity, and kept in hand
    keys_size = 8
    grow_checked = 0
    while True:
        # -- the next settled lift state's f (the twin's _next_settled_f) -----------------------
        pre = inf
        while not use_order:
            start = block
            lower = (seed_g[start] + theta_h0) * (1 - 1e-9) - 1e-9 if start < n_seeds else inf
            pooled = cursor < len(pool)
            if pooled and seed_f[pool[cursor]] <= lower:
                pre = seed_f[pool[cursor]]
                break
            if pooled or n_rest == 0:
                if start >= n_seeds:
                    break
                stop = min(n_seeds, start + max(64, start))
                for i in range(start, stop):
                    seed_f[i] = seed_bound(
                        seed_g[i], seed_pos[i], seed_length[i], seed_one_edge[i], start_k, k_min, k_max, dtheta,
                        theta_goal, goal_eps, theta_h0) if use_heuristic else seed_g[i]
                for j in range(cursor, len(pool)):
                    rest[n_rest] = pool[j]
                    n_rest += 1
                for i in range(start, stop):
                    if np.isfinite(seed_f[i]):
                        rest[n_rest] = i
                        n_rest += 1
                pool = np.empty(0, dtype=np.int64)
                cursor = 0
                block = stop
                continue
            take = min(n_rest, _POOL)
            if take < n_rest:
                pool = seed_select(seed_f, rest, n_rest, take)
                in_pool[pool] = True
                kept = 0
                for r in range(n_rest):
                    if not in_pool[rest[r]]:
                        rest[kept] = rest[r]
                        kept += 1
                in_pool[pool] = False
                n_rest = kept
            else:
                pool = seed_select(seed_f, rest, n_rest, n_rest)
                n_rest = 0
            cursor = 0
        if use_order and cursor < len(seed_order):  # lift states in a precomputed order of f bounds
            pre = seed_lower[cursor] + theta_h0
            pre -= 1e-9 * max(1.0, abs(pre))
        seed_cost = frontier
        top = heap[0][0] if len(heap) > 0 else inf
        if found <= min(top, pre, seed_cost):
            status = FOUND if found < inf else NO_PLAN
            break
        while 3 * len(keys) >= 2 * keys_size:
            keys_size *= 2
        capacity = states.shape[0] + offered.shape[0] + b_f.shape[0] + keys_size
        grow = _growth_bytes(states, cost, n_states, offered, n_offered, b_f, b_i, n_b, len(keys), keys_size,
                             max_degree)
        due = grow > 0 and grow_checked != capacity
        if (due or expansions - clock_expansions >= 256 or relaxed - clock_relaxed >= _CLOCK_EDGES
                or scanned - clock_scanned >= _CLOCK_SCANNED):
            if due:
                grow_checked = capacity
            clock_expansions, clock_relaxed, clock_scanned = expansions, relaxed, scanned
            held = _held_bytes(states, cost, offered, b_f, b_i, batches, fronts, heap, keys, slots)
            if read_clock() + hq.free_rate * (held + grow) + hq.grow_rate * grow > deadline:
                status = OUT_OF_TIME
                break
        # -- release a lift state into the held search (the twin's _enter_held) ------------------
        if pre < inf and pre <= top:
            i = seed_order[cursor] if use_order else pool[cursor]
            cursor += 1
            g = seed_g[i]
            pos = seed_pos[i]
            node = seed_node[i]
            k0 = start_k - pos
            if seed_tri[i]:
                kind, park = 0, 0
                h = _tri_h(node, k0, start_k, gr, gt, hq)
            else:
                kind, park = 1, seed_park[i]
                h = _pair_h(node, park, k0, start_k, gr, gt, hq)
            relaxed += 1
            if h < inf:
                key = placement_key(kind, node, park, k0, k0_min, n_k, n_park) * n_e + (pos + 1 if keep_entry else 0)
                s = _lookup(keys, key)
                if s < 0 or g < cost[s]:
                    counter += 1
                    states, cost, n_states = _record(
                        keys, key, s, states, cost, n_states, heap, counter, bucket, g, h, kind, node, park, k0, pos,
                        -1, MOVE_START if held_start else MOVE_LIFT, i, 0, 0, 0)
            continue
        if seed_cost < inf and seed_cost <= top:
            status = NEED_RESTING
            stop_level = top
            break
        _, neg_g, _, ref, f = heapq.heappop(heap)
        if f >= found:
            continue
        if ref < 0:  # the next edge of an attach batch (the twin's _release_batch_edge)
            bi = -ref - 1
            parent, first, count = batches[bi, 0], batches[bi, 1], batches[bi, 2]
            e = fronts[bi, batches[bi, 5]]
            batches[bi, 3] += 1
            batches[bi, 5] += 1
            if batches[bi, 3] < count:
                if batches[bi, 5] == batches[bi, 4]:  # the front is spent: the next edges after e
                    batches[bi, 4] = _front(b_f, first, count, b_f[e, 0], e, fronts[bi])
                    batches[bi, 5] = 0
                counter += 1
                nxt = fronts[bi, batches[bi, 5]]
                heapq.heappush(heap, (np.floor(b_f[nxt, 0] / bucket) * bucket, -b_f[nxt, 2], np.int64(counter),
                                      np.int64(ref), b_f[nxt, 0]))
            q, sample, chain, pos = b_i[e, 0], b_i[e, 1], b_i[e, 2], b_i[e, 3]
            pk0, ppark, pentry = states[parent, 3], states[parent, 2], states[parent, 4]
            nk0 = pk0 + q - pos
            c = b_f[e, 2]
            if b_i[e, 5] == 0:  # priced at the tabulated cost: its exact cost now
                ae = b_i[e, 4]
                base = attach_held[ppark, sample]
                exact = price_attach(dm, ppark, sample, a_lo[ae], a_hi[ae])
                if exact > base:  # back to the open list at its exact cost, a batch of its own
                    if exact < inf:
                        counter += 1
                        b_f, b_i, batches, fronts = _one_edge_batch(
                            b_f, b_i, batches, fronts, heap, counter, bucket, n_b, n_batches, parent, q, sample,
                            chain, pos, ae, 1, c + (exact - base), b_f[e, 1])
                        n_batches += 1
                        n_b += 1
                    continue
            key = placement_key(0, chain, 0, nk0, k0_min, n_k, n_park) * n_e + (pos + 1 if keep_entry else 0)
            s = _lookup(keys, key)
            relaxed += 1
            if s >= 0 and c >= cost[s]:
                continue
            counter += 1
            states, cost, n_states = _record(
                keys, key, s, states, cost, n_states, heap, counter, bucket, c, b_f[e, 1], 0, chain, 0, nk0, pos,
                parent, MOVE_HATTACH, pk0 + pentry, pk0 + q, ppark, sample)
            continue
        s = ref
        g = cost[s]
        if -neg_g > g:  # superseded by a cheaper entry
            continue
        expansions += 1
        if expansions > max_expansions:
            status = OUT_OF_EXPANSIONS
            break
        kind, node, park, k0, entry = states[s, 0], states[s, 1], states[s, 2], states[s, 3], states[s, 4]
        pkey = placement_key(kind, node, park, k0, k0_min, n_k, n_park)
        slot = _lookup(slots, pkey)
        if slot < 0:
            slot_rows = _grow_rows(slot_rows, n_slots)
            slot = n_slots
            n_slots += 1
            slots[pkey] = slot
            n_edges = (d_start[node + 1] - d_start[node]) if kind == 0 else (a_start[node + 1] - a_start[node])
            while n_offered + n_edges > offered.shape[0]:
                offered = _grow(offered, offered.shape[0])
            offered[n_offered:n_offered + n_edges] = inf
            slot_rows[slot, 0], slot_rows[slot, 1], slot_rows[slot, 2] = n_offered, n_edges, -1
            n_offered += n_edges
        length = tri_length[node] if kind == 0 else pair_length[node]
        lo, hi = _span(length, k0, k_min, k_max)
        if kind == 1:  # a parked finger stops the rolling
            lo, hi = pair_run(gr.pair_block, gr.pair_offset, node, park, entry, lo, hi)
        if keep_entry:  # the twin's _dominated
            dominated = False
            x = slot_rows[slot, 2]
            while x >= 0:
                if exp_run[x, 0] <= entry <= exp_run[x, 1] and exp_g[x] + step_cost * abs(entry - exp_entry[x]) <= g:
                    dominated = True
                    break
                x = exp_next[x]
            if dominated:
                continue
            exp_entry = _grow(exp_entry, n_exp)  # the twin's list, linked (its order is irrelevant)
            exp_g = _grow(exp_g, n_exp)
            exp_next = _grow(exp_next, n_exp)
            exp_run = _grow_rows(exp_run, n_exp)
            exp_entry[n_exp], exp_g[n_exp], exp_next[n_exp] = entry, g, slot_rows[slot, 2]
            exp_run[n_exp, 0], exp_run[n_exp, 1] = lo, hi
            slot_rows[slot, 2] = n_exp
            n_exp += 1
        if _covered(k0 + lo, k0 + hi, dtheta, theta_goal, goal_eps):
            d = theta_goal - (k0 + entry) * dtheta
            gg = g + (0.0 if abs(d) <= goal_eps else w_rho * abs(d))
            relaxed += 1
            if gg < found:
                found, goal_parent, goal_k, goal_set = gg, s, k0 + entry, True
        off = slot_rows[slot, 0]
        if kind == 0:  # the twin's _expand_tri
            a, b = d_start[node], d_start[node + 1]
            scanned += b - a
            for e in range(a, b):
                qq = d_q[e]
                if qq < lo or qq > hi:
                    continue
                c = g + detach_cost + step_cost * abs(qq - entry)
                if not c < offered[off + e - a]:
                    continue
                offered[off + e - a] = c
                # the twin's _enter_pair
                chain, pos, pk = d_chain[e], d_pos[e], d_park[e]
                nk0 = k0 + qq - pos
                key = placement_key(1, chain, pk, nk0, k0_min, n_k, n_park) * n_e + (pos + 1 if keep_entry else 0)
                t = _lookup(keys, key)
                relaxed += 1
                if t >= 0 and c >= cost[t]:
                    continue
                h = _pair_h(chain, pk, nk0, k0 + qq, gr, gt, hq)
                if h == inf:
                    continue
                counter += 1
                states, cost, n_states = _record(
                    keys, key, t, states, cost, n_states, heap, counter, bucket, c, h, 1, chain, pk, nk0, pos, s,
                    MOVE_HDETACH, k0 + entry, k0 + qq, pk, 0)
            continue
        # the twin's _expand_pair
        a, b = a_start[node], a_start[node + 1]
        scanned += b - a
        n_better = 0
        if edge_idx.shape[0] < b - a:
            edge_idx = np.empty(b - a, dtype=np.int64)
            edge_cost = np.empty(b - a)
        for e in range(a, b):
            qq = a_q[e]
            if qq < lo or qq > hi:
                continue
            base = attach_held[park, a_sample[e]]
            c = g + base + step_cost * abs(qq - entry)
            # offers of one edge compare at the tabulated cost: its exact cost exceeds it by
            # the same amount from every entry of the slot, known or not yet
            if not c < offered[off + e - a]:
                continue
            offered[off + e - a] = c
            # its exact cost where known to be dearer (only an attach whose path passes a contact
            # finger can be)
            if use_detours and len(dm_detours) > 0 and _blocked(dm_blocks, park, a_sample[e], a_lo[e], a_hi[e]):
                key = _held_key(dm_dims, park, a_sample[e], a_lo[e], a_hi[e])
                if key in dm_detours:
                    c += dm_detours[key] - base
                    if c == inf:
                        continue
            edge_idx[n_better] = e
            edge_cost[n_better] = c
            n_better += 1
        if use_gait:  # the twin's _batch_attaches
            bf = np.empty(n_better)
            bh = np.empty(n_better)
            n_keep = 0
            keep = np.empty(n_better, dtype=np.int64)
            for r in range(n_better):
                e = edge_idx[r]
                qq, chain, pos = a_q[e], a_chain[e], a_pos[e]
                nk0 = k0 + qq - pos
                nlo = max(0, k_min - nk0)
                nhi = min(tri_length[chain] - 1, k_max - nk0)
                if _covered(nk0 + nlo, nk0 + nhi, dtheta, theta_goal, goal_eps):
                    h = 0.0
                else:
                    t = np.float64(gait_tri[chain, goal_index - nk0 - offset_lo])
                    h = t if t > detach_cost else detach_cost
                h += w_rho * abs(theta_goal - (k0 + qq) * dtheta)
                f = edge_cost[r] + h
                bf[r], bh[r] = f, h
                if np.isfinite(f):
                    keep[n_keep] = r
                    n_keep += 1
            if n_keep == 0:
                continue
            while n_b + n_keep > b_f.shape[0]:
                b_f = _grow_rows(b_f, b_f.shape[0])
                b_i = _grow_rows(b_i, b_i.shape[0])
            for r in range(n_keep):
                o = keep[r]
                e = edge_idx[o]
                b_f[n_b + r, 0], b_f[n_b + r, 1], b_f[n_b + r, 2] = bf[o], bh[o], edge_cost[o]
                b_i[n_b + r, 0], b_i[n_b + r, 1] = a_q[e], a_sample[e]
                b_i[n_b + r, 2], b_i[n_b + r, 3] = a_chain[e], a_pos[e]
                b_i[n_b + r, 4] = e
                unpriced = use_detours and _unpriced(dm_blocks, dm_priced, dm_dims, park, a_sample[e], a_lo[e], a_hi[e])
                b_i[n_b + r, 5] = 0 if unpriced else 1
            batches = _grow_rows(batches, n_batches)
            fronts = _grow_rows(fronts, n_batches)
            batches[n_batches, 0], batches[n_batches, 1], batches[n_batches, 2] = s, n_b, n_keep
            batches[n_batches, 3], batches[n_batches, 5] = 0, 0
            batches[n_batches, 4] = _front(b_f, n_b, n_keep, -inf, -1, fronts[n_batches])
            head = fronts[n_batches, 0]
            counter += 1
            heapq.heappush(heap, (np.floor(b_f[head, 0] / bucket) * bucket, -b_f[head, 2], np.int64(counter),
                                  np.int64(-n_batches - 1), b_f[head, 0]))
            n_batches += 1
            n_b += n_keep
            continue
        for r in range(n_better):
            e = edge_idx[r]
            c = edge_cost[r]
            qq, j, chain, pos = a_q[e], a_sample[e], a_chain[e], a_pos[e]
            nk0 = k0 + qq - pos
            if use_detours and _unpriced(dm_blocks, dm_priced, dm_dims, park, j, a_lo[e], a_hi[e]):
                # at its tabulated cost, a batch of its own: priced when the open list reaches it
                h = _tri_h(chain, nk0, k0 + qq, gr, gt, hq)
                if h == inf:
                    continue
                counter += 1
                b_f, b_i, batches, fronts = _one_edge_batch(b_f, b_i, batches, fronts, heap, counter, bucket, n_b,
                                                            n_batches, s, qq, j, chain, pos, e, 0, c, h)
                n_batches += 1
                n_b += 1
                continue
            key = placement_key(0, chain, 0, nk0, k0_min, n_k, n_park) * n_e + (pos + 1 if keep_entry else 0)
            t = _lookup(keys, key)
            relaxed += 1
            if t >= 0 and c >= cost[t]:
                continue
            h = _tri_h(chain, nk0, k0 + qq, gr, gt, hq)
            if h == inf:
                continue
            counter += 1
            states, cost, n_states = _record(
                keys, key, t, states, cost, n_states, heap, counter, bucket, c, h, 0, chain, 0, nk0, pos, s,
                MOVE_HATTACH, k0 + entry, k0 + qq, park, j)
    # -- the moves of the plan, root first -----------------------------------------------------------
    seed = -1
    nodes = n_states + (1 if goal_set else 0)
    if status != FOUND:
        return HeldResult(status, found, np.zeros((0, 5), dtype=np.int64), seed, expansions, relaxed, nodes,
                          stop_level)
    n_moves = 1
    s = goal_parent
    while s >= 0:
        n_moves += 1
        s = states[s, 5]
    moves = np.zeros((n_moves, 5), dtype=np.int64)
    moves[n_moves - 1, 0], moves[n_moves - 1, 1] = MOVE_GOAL, goal_k
    s = goal_parent
    m = n_moves - 2
    while s >= 0:
        moves[m] = states[s, 6:11]
        if states[s, 5] < 0 and states[s, 6] == MOVE_LIFT:
            seed = states[s, 7]
        s = states[s, 5]
        m -= 1
    return HeldResult(status, found, moves, seed, expansions, relaxed, nodes, stop_level)


@njit
def _one_edge_batch(b_f, b_i, batches, fronts, heap, counter, bucket, n_b, n_batches, parent, q, sample, chain, pos,
                    edge, priced, c, h):
    """Append an attach batch of one edge (cost ``c``, heuristic ``h``) as row ``n_b`` of the
    edge arrays and row ``n_batches`` of the batch arrays, and put it on the open list (tie
    counter ``counter``); returns the arrays (grown)."""
    while n_b + 1 > b_f.shape[0]:
        b_f = _grow_rows(b_f, b_f.shape[0])
        b_i = _grow_rows(b_i, b_i.shape[0])
    b_i[n_b, 0], b_i[n_b, 1], b_i[n_b, 2], b_i[n_b, 3], b_i[n_b, 4], b_i[n_b, 5] = q, sample, chain, pos, edge, priced
    b_f[n_b, 0], b_f[n_b, 1], b_f[n_b, 2] = c + h, h, c
    batches = _grow_rows(batches, n_batches)
    fronts = _grow_rows(fronts, n_batches)
    batches[n_batches, 0], batches[n_batches, 1], batches[n_batches, 2] = parent, n_b, 1
    batches[n_batches, 3], batches[n_batches, 4], batches[n_batches, 5] = 0, 1, 0
    fronts[n_batches, 0] = n_b
    heapq.heappush(heap, (np.floor((c + h) / bucket) * bucket, -c, np.int64(counter), np.int64(-n_batches - 1),
                          c + h))
    return b_f, b_i, batches, fronts


@njit
def _blocked(blocks, row, sample, lo, hi):
    """:func:`~micromanip_env._path_kernels.attach_blocked` on the detour model's block bits."""
    bits = blocks[row, sample]
    return blocked_by(bits, lo) or blocked_by(bits, hi)


@njit
def _held_key(dims, row, sample, lo, hi):
    """:func:`~micromanip_env._path_kernels.model_key` from the detour model's ``dims``: its resting
    flag, rows, samples and places."""
    return detour_key(dims[0], row, sample, lo, hi, dims[1], dims[2], dims[3])


@njit
def _unpriced(blocks, priced, dims, row, sample, lo, hi):
    """The held attach's tabulated path passes within ``2r`` of a contact finger and its exact
    cost is not priced yet (the detour model's block bits, ``priced`` dict and ``dims``, not
    the record: see :func:`held_search`)."""
    return _blocked(blocks, row, sample, lo, hi) and _held_key(dims, row, sample, lo, hi) not in priced


@njit
def _tri_h(node, k0, k_entry, gr, gt, hq):
    """The twin's ``_tri_h``."""
    w_rho, theta_goal, dtheta, goal_eps, detach_cost = hq.w_rho, hq.theta_goal, hq.dtheta, hq.goal_eps, hq.detach_cost
    k_min, k_max, lengths = hq.k_min, hq.k_max, gr.tri_length
    if not hq.use_heuristic:
        return 0.0
    h = w_rho * abs(theta_goal - k_entry * dtheta)
    lo, hi = _span(lengths[node], k0, k_min, k_max)
    if _covered(k0 + lo, k0 + hi, dtheta, theta_goal, goal_eps):
        return h
    if gt.use_gait:
        t = np.float64(gt.tri[node, hq.goal_index - k0 - gt.offset_lo])
        return h + (detach_cost if detach_cost >= t else t)
    h += detach_cost
    lo, hi = gr.tri_reach_lo[node], gr.tri_reach_hi[node]
    if not (lo <= hi and _covered(k0 + lo, k0 + hi, dtheta, theta_goal, goal_eps)):
        h += gr.tri_next_cost[node]
    return h


@njit
def _pair_h(node, park, k0, k_entry, gr, gt, hq):
    """The twin's ``_pair_h``."""
    w_rho, theta_goal, dtheta, goal_eps, detach_cost = hq.w_rho, hq.theta_goal, hq.dtheta, hq.goal_eps, hq.detach_cost
    k_min, k_max, lengths = hq.k_min, hq.k_max, gr.pair_length
    goal_index, offset_lo = hq.goal_index, gt.offset_lo
    if not hq.use_heuristic:
        return 0.0
    h = w_rho * abs(theta_goal - k_entry * dtheta)
    lo, hi = _span(lengths[node], k0, k_min, k_max)
    if _covered(k0 + lo, k0 + hi, dtheta, theta_goal, goal_eps):
        return h
    if gt.use_gait:
        row = gait_pair_row(gt.pair_index, gt.pair_stop, gt.pair_run, gr.pair_block, gr.pair_offset, lengths, node,
                            park, k_entry - k0)
        if row >= 0:
            return h + np.float64(gt.pair[row, goal_index - k0 - offset_lo])
        a, b = gr.a_start[node], gr.a_start[node + 1]
        return h + pair_lookahead(gt.tri, gr.a_q[a:b], gr.a_pos[a:b], gr.a_chain[a:b], gr.attach_held[park],
                                  gr.a_sample[a:b], lo, hi, goal_index - k0, offset_lo)
    h += gr.pair_out_cost[node, park]
    lo, hi = gr.pair_reach_lo[node], gr.pair_reach_hi[node]
    if not (lo <= hi and _covered(k0 + lo, k0 + hi, dtheta, theta_goal, goal_eps)):
        h += detach_cost
    return h


@njit
def seed_table_values(
    tri_table: np.ndarray, pair_table: np.ndarray, tri: np.ndarray, tri_node: np.ndarray, pair_node: np.ndarray,
    slot: np.ndarray, pos: np.ndarray, d_lo: int, n_d: int, offset_lo: int,
) -> np.ndarray:
    """Gait-table values of lift states for goal offsets ``D = goal index − start index`` in
    ``[d_lo, d_lo + n_d)``: row ``D − d_lo`` holds each lift state's value (column ``D + pos −
    offset_lo`` of its chain's row), so that a query reads one contiguous row. Columns outside
    the table hold 0 (no information)."""
    n = len(tri)
    out = np.zeros((n_d, n), dtype=np.float32)
    m = tri_table.shape[1]
    for i in range(n):
        for r in range(n_d):
            col = d_lo + r + pos[i] - offset_lo
            if 0 <= col < m:
                out[r, i] = tri_table[tri_node[i], col] if tri[i] else pair_table[pair_node[i], slot[i], col]
    return out


@njit
def seed_orders(
    table: np.ndarray, g: np.ndarray, one_edge: np.ndarray, pos: np.ndarray, length: np.ndarray, d_lo: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per goal offset ``D = d_lo + r`` (``table`` from :func:`seed_table_values`), the lift
    states in order of a goal-independent lower bound of ``f − w_rot·ρ·|θ_goal − θ_start|``:
    ``g`` where the chain can hold a goal between lattice indices ``D`` and ``D + 1`` relative to
    the start (``−pos − 1 ≤ D ≤ length − 1 − pos``, a superset of the query's exact test), else
    ``g`` plus the larger of the one-edge bound and the gait value. States without a plan are
    left out. Returns CSR rows ``(start, index, bound)``, ties in order of index."""
    n_d, n = table.shape
    start = np.zeros(n_d + 1, dtype=np.int64)
    bound = np.empty(n)
    rows_idx = []
    rows_bound = []
    for r in range(n_d):
        d = d_lo + r
        m = 0
        idx = np.empty(n, dtype=np.int64)
        for i in range(n):
            b = g[i]
            if not (-pos[i] - 1 <= d <= length[i] - 1 - pos[i]):
                t = np.float64(table[r, i])
                b += t if t > one_edge[i] else one_edge[i]
            if np.isfinite(b):
                idx[m] = i
                bound[m] = b
                m += 1
        order = np.argsort(bound[:m], kind="mergesort")
        rows_idx.append(idx[:m][order])
        rows_bound.append(bound[:m][order])
        start[r + 1] = start[r] + m
    out_idx = np.empty(start[n_d], dtype=np.int64)
    out_bound = np.empty(start[n_d])
    for r in range(n_d):
        out_idx[start[r]:start[r + 1]] = rows_idx[r]
        out_bound[start[r]:start[r + 1]] = rows_bound[r]
    return start, out_idx, out_bound


def lift_covered(pos: np.ndarray, length: np.ndarray, d: int) -> np.ndarray:
    """Whether a lift state's chain can hold a goal at offset ``d`` (the test of
    :func:`seed_orders` and :func:`lift_select`), over arrays."""
    return (-pos - 1 <= d) & (d <= length - 1 - pos)


@njit
def _keep_least(heap, take, bnd, i):
    """Keep ``(bnd, i)`` in the max-heap ``heap`` of the ``take + 1`` least ``(bound, index)``
    pairs (stored negated): push while it has room, else replace its largest if this one is less."""
    if len(heap) <= take:
        heapq.heappush(heap, (-bnd, -np.int64(i)))
    elif bnd < -heap[0][0] or (bnd == -heap[0][0] and i < -heap[0][1]):
        heapq.heapreplace(heap, (-bnd, -np.int64(i)))


@njit
def lift_pair_part(part: float, gr: HeldGraph, gt: GaitTable, node: int, park: int, pos: int, d: int,
                   memo: Dict) -> float:
    """The larger of ``part`` and what :func:`_pair_h` gives a 2-finger lift state (chain
    ``node`` entered at ``pos``, a finger parked at row ``park``) beyond its rotation term for
    goal offset ``d`` where the chain does not hold the goal: its gait-table row's value, or
    the one-attach lookahead over the whole chain where the table has none (no more than the
    search's, which looks over the chain's span within the query's bound), kept in ``memo``
    per ``(node, park, d + pos)``."""
    if not gt.use_gait:
        return part
    row = gait_pair_row(gt.pair_index, gt.pair_stop, gt.pair_run, gr.pair_block, gr.pair_offset, gr.pair_length,
                        node, park, pos)
    if row >= 0:
        col = d + pos - gt.offset_lo
        exact = np.float64(gt.pair[row, col]) if 0 <= col < gt.pair.shape[1] else 0.0
    else:
        key = (np.int64(node) * gr.attach_held.shape[0] + park) * (1 << 24) + (d + pos + (1 << 23))
        if key in memo:
            exact = memo[key]
        else:
            a, b = gr.a_start[node], gr.a_start[node + 1]
            exact = pair_lookahead(gt.tri, gr.a_q[a:b], gr.a_pos[a:b], gr.a_chain[a:b], gr.attach_held[park],
                                   gr.a_sample[a:b], 0, gr.pair_length[node] - 1, d + pos, gt.offset_lo)
            memo[key] = exact
    return exact if exact > part else part


@njit
def lift_select(
    lift3: np.ndarray, lift2: np.ndarray, rows: np.ndarray, contact: np.ndarray, clear: np.ndarray, rest: np.ndarray,
    detach_cost: float, values: np.ndarray, by_slot: np.ndarray, node: np.ndarray, pos: np.ndarray, length: np.ndarray,
    pair_out_cost: np.ndarray, n_samples: int, d: int, take: int, tight: bool, group_start: np.ndarray,
    group_s0: np.ndarray, group_s1: np.ndarray, group_s2_min: np.ndarray, group_extra: np.ndarray, repark: bool,
    accessible: np.ndarray, clear_rest: np.ndarray, gr: HeldGraph, gt: GaitTable, memo: Dict,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """The ``take`` lift states of least ``f`` bound from one resting start, in one pass:
    :func:`planner._kernels.resting_lifts` (the costs ``g``) and the bounds of
    :func:`seed_orders` for goal offset ``d`` (a 2-finger row reading ``by_slot`` at its park's
    slot and its one-edge bound from ``pair_out_cost``) fused, the smallest kept in a bounded
    heap. A 2-finger row whose free finger is parked behind a sample reads, beyond slot 3 of
    ``by_slot`` (the least over such parks), the value the search gives it
    (:func:`lift_pair_part`, its lookaheads kept in ``memo``, a typed ``int64 → float64``
    dict the caller keeps per graph and gait table). Once the heap is full, a 3-finger row
    whose bound cannot enter it — its gait part plus the least finger cost of each of its
    samples, a lower bound of its ``g`` — is passed over
    without its ``g``, and so is a whole run of rows of one ``(s0, s1)``
    (:func:`planner.held.lift_groups`: ``group_*``, with the least gait part of the run
    ``group_extra``) by the same bound over the run; the runs of least bound go first (they
    fill the heap with good rows), which changes nothing in what is chosen.

    A row's chain holds the goal where ``−pos − 1 ≤ d ≤ length − 1 − pos`` (:func:`seed_orders`'
    test, which also holds goals on the lattice indices ``d`` and ``d + 1``), or with ``tight``
    where ``−pos ≤ d ≤ length − 2 − pos``: the search's test for a goal strictly inside
    ``(d, d + 1)`` (more than its rounding from both ends). The tight bounds are the search's own
    ``f`` at the lift state: a row whose chain cannot reach the goal is left out where its gait
    value is ``inf`` (with the loose test such rows entered the selection at their cost ``g``,
    and a search from a start without a plan asked for 8× more lift states round after round).

    With ``repark``, the 2-finger lift states whose free finger was parked again also take part
    (:func:`repark_costs`): row ``n3 + 3·n2 + p·l + s`` is 2-finger grasp ``p`` with the free
    finger parked behind sample ``s`` (``accessible[s]`` and ``clear_rest[s]``: it attached
    there and backed off), at the least cost over which finger is left free; its bound reads
    :func:`lift_pair_part` too. A whole grasp is passed over by the least such cost and slot 3.

    :returns: ``(rows, g, bound, park)`` of the chosen lift states in order of ``(bound, row)``,
        and the next bound (the least over the others; ``inf`` when none is left).
    """
    n3, n2 = lift3.shape[0], lift2.shape[0]
    l = rest.shape[1]
    cut = 1 if tight else 0
    to = finger_costs(rows, contact, clear, rest, detach_cost)  # to[f, t]: finger f to sample t
    low = np.empty(l)  # the least finger cost per sample, a little under (a lower bound of each term)
    for t in range(l):
        m = min(to[0, t], to[1, t], to[2, t])
        low[t] = m - 1e-9 * max(1.0, abs(m)) if m < np.inf else m  # under by far more than a sum's rounding
    suffix = np.empty(l + 1)  # suffix[t]: the least of low[t:]
    suffix[l] = np.inf
    for t in range(l - 1, -1, -1):
        suffix[t] = low[t] if low[t] < suffix[t + 1] else suffix[t + 1]
    n_groups = len(group_s0)
    group_low = np.empty(n_groups)
    for k in range(n_groups):
        group_low[k] = (low[group_s0[k]] + low[group_s1[k]]) + suffix[group_s2_min[k]]
        group_low[k] += group_extra[k]
    first = seed_select(group_low, np.arange(n_groups), n_groups, _FIRST_RUNS)  # the runs of least bound
    visit = np.empty(n_groups, dtype=np.int64)
    visit[:len(first)] = first
    done = np.zeros(n_groups, dtype=np.bool_)
    done[first] = True
    n_visit = len(first)
    for k in range(n_groups):
        if not done[k]:
            visit[n_visit] = k
            n_visit += 1
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for k in visit:  # 3-finger rows by runs: the cheapest few first (they fill the heap), then in order
        if len(heap) > take and group_low[k] > -heap[0][0]:
            continue  # no row of the run can enter the heap
        for i in range(group_start[k], group_start[k + 1]):
            t = np.float64(values[i])
            covered = -pos[i] - 1 + cut <= d <= length[i] - 1 - pos[i] - cut
            extra = 0.0 if covered else (t if t > detach_cost else detach_cost)
            s0, s1, s2 = lift3[i, 0], lift3[i, 1], lift3[i, 2]
            if len(heap) > take and ((low[s0] + low[s1]) + low[s2]) + extra > -heap[0][0]:
                continue  # g ≥ the sum of the least terms: the bound exceeds the heap's largest
            g = lift3_cost(to, s0, s1, s2)
            if not np.isfinite(g):
                continue
            bnd = g
            if not covered:
                bnd += extra
            if not np.isfinite(bnd):
                continue
            _keep_least(heap, take, bnd, i)
    cost = np.empty(3)
    g2 = np.empty(3 * n2)
    for p in range(n2):  # 2-finger rows, one per finger left free (resting_lifts' rule)
        lift2_costs(to, lift2[p, 0], lift2[p, 1], rows, contact, clear, detach_cost, cost)
        g2[3 * p : 3 * p + 3] = cost
    for r in range(3 * n2):
        i = n3 + r
        g = g2[r]
        if not np.isfinite(g):
            continue
        park = rows[r % 3]
        slot = park - n_samples if park >= n_samples else 3
        t = np.float64(by_slot[slot, r])
        one = pair_out_cost[node[i], park]
        bnd = g
        if not (-pos[i] - 1 + cut <= d <= length[i] - 1 - pos[i] - cut):
            part = t if t > one else one
            if park < n_samples and not (len(heap) > take and g + part > -heap[0][0]):
                part = lift_pair_part(part, gr, gt, node[i], park, pos[i], d, memo)
            bnd += part
        if not np.isfinite(bnd):
            continue
        _keep_least(heap, take, bnd, i)
    base = n3 + 3 * n2
    reach = repark_reach(to, rows, contact, accessible, clear_rest, detach_cost) if repark else np.empty((3, 0))
    if repark:
        reach_min = np.empty(3)
        for f in range(3):
            reach_min[f] = reach[f].min()
        others = np.empty(3)
        for p in range(n2):
            i2 = n3 + 3 * p
            repark_others(to, lift2[p, 0], lift2[p, 1], others)
            lb = min(others[0] + reach_min[0], others[1] + reach_min[1], others[2] + reach_min[2])
            if not np.isfinite(lb):
                continue
            covered = -pos[i2] - 1 + cut <= d <= length[i2] - 1 - pos[i2] - cut
            t = np.float64(by_slot[3, 3 * p])
            if not covered:
                lb += t if t > 0.0 else 0.0  # max(t, one edge) ≥ max(t, 0)
            if len(heap) > take and lb > -heap[0][0]:
                continue  # no re-park of this grasp can enter the heap
            for s in range(l):
                g = min(others[0] + reach[0, s], others[1] + reach[1, s], others[2] + reach[2, s])
                if not np.isfinite(g):
                    continue
                bnd = g
                if not covered:
                    one = pair_out_cost[node[i2], s]
                    part = t if t > one else one
                    if len(heap) > take and g + part > -heap[0][0]:
                        continue
                    bnd += lift_pair_part(part, gr, gt, node[i2], s, pos[i2], d, memo)
                if not np.isfinite(bnd):
                    continue
                _keep_least(heap, take, bnd, base + p * l + s)
    m = len(heap)
    out_rows = np.empty(m, dtype=np.int64)
    out_b = np.empty(m)
    for j in range(m - 1, -1, -1):
        nb, ni = heapq.heappop(heap)
        out_rows[j], out_b[j] = -ni, -nb
    nxt = np.inf
    if m > take:  # the (take + 1)-th: the frontier of the others
        nxt = out_b[m - 1]
        m = take
    rows_k = out_rows[:m]
    out_g = np.empty(m)
    out_park = np.empty(m, dtype=np.int64)
    for j in range(m):
        i = rows_k[j]
        if i < n3:
            s0, s1, s2 = lift3[i, 0], lift3[i, 1], lift3[i, 2]
            a0, a1, a2 = to[0, s0], to[0, s1], to[0, s2]
            b0, b1, b2 = to[1, s0], to[1, s1], to[1, s2]
            c0, c1, c2 = to[2, s0], to[2, s1], to[2, s2]
            out_g[j] = min(a0 + min(b1 + c2, b2 + c1), a1 + min(b0 + c2, b2 + c0), a2 + min(b0 + c1, b1 + c0))
        elif i < base:
            out_g[j] = g2[i - n3]
        else:
            p, s = (i - base) // l, (i - base) % l
            repark_others(to, lift2[p, 0], lift2[p, 1], cost)
            out_g[j] = min(cost[0] + reach[0, s], cost[1] + reach[1, s], cost[2] + reach[2, s])
        if i < n3:
            out_park[j] = -1
        elif i < base:
            out_park[j] = rows[(i - n3) % 3]
        else:
            out_park[j] = (i - base) % l
    return rows_k, out_g, out_b[:m], out_park, nxt


@njit
def repark_reach(to: np.ndarray, rows: np.ndarray, contact: np.ndarray, accessible: np.ndarray,
                 clear_rest: np.ndarray, detach_cost: float) -> np.ndarray:
    """``reach[f, s]``: the least cost of parking finger ``f`` of a resting start again behind
    sample ``s`` — its straight move there (``to[f, s]``) and its back-off ``C`` — where it can
    (``accessible[s]`` and ``clear_rest[s]``); ``inf`` elsewhere, and at its own contact (the
    closed form's lift state of a contact left free)."""
    l = to.shape[1]
    reach = np.full((3, l), np.inf)
    for f in range(3):
        for s in range(l):
            if accessible[s] and clear_rest[s] and not (contact[f] and rows[f] == s):
                reach[f, s] = to[f, s] + detach_cost
    return reach


@njit
def repark_others(to: np.ndarray, s0: int, s1: int, out: np.ndarray) -> None:
    """``out[free]``: the least cost of sending the two fingers other than ``free`` to ``s0, s1``."""
    for free in range(3):
        a = 1 if free == 0 else 0
        b = 1 if free == 2 else 2
        out[free] = min(to[a, s0] + to[b, s1], to[b, s0] + to[a, s1])
