"""numba kernels of the planners (private).

- :func:`backward_gait_dijkstra`: the gait-cost table of :mod:`planner.heuristic`, a backward
  multi-source Dijkstra over ``(chain, anchor offset)`` states.
- :func:`first_attach_bound`: per 2-finger chain and offset, the cheapest first attach plus the
  table value of the 3-finger chain it leads to.
- :func:`pair_lookahead`: the same for one 2-finger search state with a known park row.

Every kernel has a plain Python twin in the tests.
"""

from __future__ import annotations

import heapq

import numpy as np

from micromanip_env._kernels import JIT, njit  # noqa: F401 - one policy for every kernel: cached, IEEE semantics


@njit
def backward_gait_dijkstra(
    cover_lo: np.ndarray, cover_hi: np.ndarray, rev_start: np.ndarray, rev_src: np.ndarray, rev_shift: np.ndarray,
    rev_cost: np.ndarray, offset_lo: int, n_offsets: int,
) -> np.ndarray:
    """Least gait cost ``H[u, Δ − offset_lo]`` from chain ``u`` placed with anchor offset ``Δ``
    (goal index minus anchor) to any chain that covers the goal (``cover_lo ≤ Δ < cover_hi``:
    the offsets its rolling reaches).

    A forward edge ``u → v`` with shift ``s`` (the anchor of ``v`` is the anchor of ``u`` plus
    ``s``) and cost ``c`` is listed under ``v``: ``rev_src``, ``rev_shift``, ``rev_cost`` from
    ``rev_start[v]`` to ``rev_start[v + 1]``. Offsets outside ``[offset_lo, offset_lo +
    n_offsets)`` are not visited. Unreachable states hold ``inf``.
    """
    n = len(cover_lo)
    out = np.full((n, n_offsets), np.inf)
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for v in range(n):
        for d in range(max(cover_lo[v], offset_lo), min(cover_hi[v], offset_lo + n_offsets)):
            i = d - offset_lo
            out[v, i] = 0.0
            heap.append((0.0, np.int64(v * n_offsets + i)))
    heapq.heapify(heap)
    while len(heap) > 0:
        h, state = heapq.heappop(heap)
        v = state // n_offsets
        i = state - v * n_offsets
        if h > out[v, i]:
            continue
        for e in range(rev_start[v], rev_start[v + 1]):
            j = i + rev_shift[e]  # Δ_u = Δ_v + s
            if j < 0 or j >= n_offsets:
                continue
            u = rev_src[e]
            c = h + rev_cost[e]
            if c < out[u, j]:
                out[u, j] = c
                heapq.heappush(heap, (c, np.int64(u * n_offsets + j)))
    return out


@njit
def first_attach_bound(
    table: np.ndarray, edge_start: np.ndarray, edge_dst: np.ndarray, edge_shift: np.ndarray,
    edge_cost: np.ndarray, lengths: np.ndarray, offset_lo: int,
) -> np.ndarray:
    """Per 2-finger chain ``u`` and offset ``Δ``: 0 where ``0 ≤ Δ < lengths[u]`` (the goal is
    covered), else the least ``edge_cost + table[dst, Δ − shift]`` over its attach edges
    (``inf`` where none)."""
    n, m = len(edge_start) - 1, table.shape[1]
    out = np.full((n, m), np.inf)
    for u in range(n):
        for i in range(m):
            d = i + offset_lo
            if 0 <= d < lengths[u]:
                out[u, i] = 0.0
                continue
            best = np.inf
            for e in range(edge_start[u], edge_start[u + 1]):
                j = i - edge_shift[e]
                if 0 <= j < m:
                    c = edge_cost[e] + table[edge_dst[e], j]
                    if c < best:
                        best = c
            out[u, i] = best
    return out


@njit
def pair_lookahead(
    table: np.ndarray, q: np.ndarray, pos: np.ndarray, dst: np.ndarray, cost_row: np.ndarray,
    sample: np.ndarray, q_lo: int, q_hi: int, delta: int, offset_lo: int,
) -> float:
    """Least ``cost_row[sample] + table[dst, Δ' − offset_lo]`` over the attach edges of one
    2-finger state usable at positions ``q_lo … q_hi``, ``Δ' = delta − (q − pos)`` (the goal's
    offset in the 3-finger chain reached); ``inf`` where there is none."""
    m = table.shape[1]
    best = np.inf
    for e in range(len(q)):
        if q[e] < q_lo or q[e] > q_hi:
            continue
        c = cost_row[sample[e]]
        if c >= best:
            continue
        i = delta - (q[e] - pos[e]) - offset_lo
        if 0 <= i < m and c + table[dst[e], i] < best:
            best = c + table[dst[e], i]
    return best


@njit
def seed_bound(
    g: float, pos: int, length: int, gait_bound: float, start_k: int, k_min: int, k_max: int, dtheta: float,
    theta_goal: float, goal_eps: float, rotation_bound: float,
) -> float:
    """``f`` lower bound of one lift state (cost ``g``, chain position ``pos`` at ``start_k``, the
    chain ``length`` positions long): ``g + rotation_bound``, plus ``gait_bound`` where the
    chain's span within ``[k_min, k_max]`` does not hold the goal; lowered by a relative
    ``1e-9`` so that none is released late."""
    k0 = start_k - pos
    lo = max(k0, k_min)
    hi = min(k0 + length - 1, k_max)
    f = g + rotation_bound
    if not (lo * dtheta - goal_eps <= theta_goal <= hi * dtheta + goal_eps):
        f += gait_bound
    if np.isfinite(f):
        f -= 1e-9 * max(1.0, abs(f))
    return f


@njit
def resting_lifts(lift3: np.ndarray, lift2: np.ndarray, rows: np.ndarray, contact: np.ndarray, clear: np.ndarray,
                  rest: np.ndarray, detach_cost: float) -> np.ndarray:
    """Least cost of every lift state of the resting phase from one resting start, finger by
    finger (exact when a finger never gains by stopping on the way,
    :attr:`StableRotationGraph.resting_detach_useless`).

    The start's three fingers are at park rows ``rows`` (``contact[f]``: finger ``f`` touches
    sample ``rows[f]`` instead). Finger ``f`` reaches target sample ``t`` at cost 0 if it touches
    ``t``, else ``C·contact[f] + rest[rows[f], t]``; a finger left free costs ``C·contact[f]``
    and waits at row ``rows[f]``. A finger in contact whose detach is blocked (``clear[f]``
    false) stays where it is: it reaches no other sample and is never left free. A 3-finger
    lift grasp costs the least over the 6 assignments of fingers to its samples; a 2-finger one is
    one lift state per finger left free (its park row ``rows[free]``), ``inf`` where another
    finger left free waits at the same row for less (or as little, and comes first).

    :returns: ``g`` ``(n3 + 3·n2,)``: the 3-finger lift grasps in the order of ``lift3``, then per
        2-finger one its three choices of the finger left free.
    """
    n3, n2 = lift3.shape[0], lift2.shape[0]
    to = finger_costs(rows, contact, clear, rest, detach_cost)
    g = np.empty(n3 + 3 * n2)
    for i in range(n3):
        g[i] = lift3_cost(to, lift3[i, 0], lift3[i, 1], lift3[i, 2])
    cost = np.empty(3)
    for i in range(n2):
        lift2_costs(to, lift2[i, 0], lift2[i, 1], rows, contact, clear, detach_cost, cost)
        g[n3 + 3 * i : n3 + 3 * i + 3] = cost
    return g


@njit
def finger_costs(rows: np.ndarray, contact: np.ndarray, clear: np.ndarray, rest: np.ndarray,
                 detach_cost: float) -> np.ndarray:
    """``to[f, t]``: the cost of sending finger ``f`` of a resting start to sample ``t`` (rows,
    ``contact`` and ``clear`` as in :func:`resting_lifts`): 0 where it touches ``t`` already,
    ``inf`` where it touches another sample and cannot detach, else its detach (if in contact)
    and the resting attach from its park row."""
    l = rest.shape[1]
    to = np.empty((3, l))
    for f in range(3):
        extra = detach_cost if contact[f] else 0.0
        for t in range(l):
            if contact[f] and rows[f] == t:
                to[f, t] = 0.0
            elif contact[f] and not clear[f]:
                to[f, t] = np.inf
            else:
                to[f, t] = rest[rows[f], t] + extra
    return to


@njit
def lift3_cost(to: np.ndarray, s0: int, s1: int, s2: int) -> float:
    """Least cost of sending the three fingers to samples ``s0, s1, s2`` (``to[f, t]``: finger
    ``f`` to sample ``t``), over the six assignments."""
    a0, a1, a2 = to[0, s0], to[0, s1], to[0, s2]
    b0, b1, b2 = to[1, s0], to[1, s1], to[1, s2]
    c0, c1, c2 = to[2, s0], to[2, s1], to[2, s2]
    return min(a0 + min(b1 + c2, b2 + c1), a1 + min(b0 + c2, b2 + c0), a2 + min(b0 + c1, b1 + c0))


@njit
def lift2_costs(to: np.ndarray, s0: int, s1: int, rows: np.ndarray, contact: np.ndarray, clear: np.ndarray,
                detach_cost: float, out: np.ndarray) -> None:
    """``out[free]``: least cost of sending the two fingers other than ``free`` to ``s0, s1``
    (plus ``free``'s detach when it is in contact); ``inf`` where ``free`` is in contact and its
    detach is blocked (``clear[free]`` false), or where another finger parked at the same row
    does it cheaper (or as cheaply with a lower index): one row per 2-finger lift state."""
    for free in range(3):
        a = 1 if free == 0 else 0
        b = 1 if free == 2 else 2
        if contact[free] and not clear[free]:
            out[free] = np.inf
            continue
        base = detach_cost if contact[free] else 0.0
        out[free] = base + min(to[a, s0] + to[b, s1], to[b, s0] + to[a, s1])
    dropped = 0  # bit f: finger f's row is dropped (no allocation: this runs once per lift state)
    for free in range(3):
        for other in range(3):
            if other != free and rows[other] == rows[free] and (
                    out[other] < out[free] or (out[other] == out[free] and other < free)):
                dropped |= 1 << free
    for free in range(3):
        if (dropped >> free) & 1:
            out[free] = np.inf
