"""numba kernels for exact finger paths around the part's true outline (private).

A moving finger's centre keeps a distance ``≥ r`` from the part (its true, possibly concave
outline) and, while the part rests, a height ``≥ r`` above the substrate line ``y = floor``
(DESIGN §3). The free space is bounded by offset segments and circular arcs of radius ``r``
around the part's convex vertices. Each arc is replaced by the vertices of a circumscribed
polyline (chords tangent to the arc, so no chord cuts into it); those vertices are the *nodes* of
a visibility graph whose edges are the segments that keep the distance rule. The tables
(:func:`path_table`) run Dijkstra over that graph from each start; one path
(:func:`finger_path`, other fingers as further obstacles) runs A* over its tangent segments
(below). A path's length exceeds the exact one by at most the relative excess of the
circumscribed polyline (``tan(δ/2)/(δ/2) − 1``, ``δ`` the node angle step).

Inputs: ``edges`` is an ``(m, 4)`` array of the part's edges ``[x0, y0, x1, y1]`` (object
frame, µm); ``nodes`` an ``(n, 2)`` array; ``radius`` the finger radius; ``floor`` the substrate
line and ``use_floor`` whether the part rests. A distance within ``TOL`` of ``r`` counts as ``r``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from ._kernels import njit, njit_parallel

#: A distance within this much of the rule (µm) keeps it (rounding of tangent chords).
TOL = 1e-7


@njit
def _point_segment_d2(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / den
        t = min(1.0, max(0.0, t))
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return ex * ex + ey * ey


@njit
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit
def segment_segment_distance(ax, ay, bx, by, cx, cy, dx, dy):
    """Distance between the closed segments ``AB`` and ``CD``."""
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    if ((o1 > 0 and o2 < 0) or (o1 < 0 and o2 > 0)) and ((o3 > 0 and o4 < 0) or (o3 < 0 and o4 > 0)):
        return 0.0
    d2 = min(
        min(_point_segment_d2(ax, ay, cx, cy, dx, dy), _point_segment_d2(bx, by, cx, cy, dx, dy)),
        min(_point_segment_d2(cx, cy, ax, ay, bx, by), _point_segment_d2(dx, dy, ax, ay, bx, by)),
    )
    return math.sqrt(d2)


@njit
def inside_part(edges, x, y):
    """``(x, y)`` lies inside the part (crossing number over its edges)."""
    inside = False
    for e in range(edges.shape[0]):
        x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        if (y0 > y) != (y1 > y):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if xc > x:
                inside = not inside
    return inside


@njit
def point_clearance(edges, x, y):
    """Signed distance from ``(x, y)`` to the part's outline: negative inside the part, µm."""
    best = np.inf
    for e in range(edges.shape[0]):
        best = min(best, _point_segment_d2(x, y, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]))
    d = math.sqrt(best)
    return -d if inside_part(edges, x, y) else d


@njit
def point_free(edges, radius, floor, use_floor, x, y):
    """The finger centre ``(x, y)`` keeps the rule: ``≥ r`` from the part (outside it) and, with
    ``use_floor``, ``≥ r`` above the substrate line."""
    if use_floor and y < floor + radius - TOL:
        return False
    return point_clearance(edges, x, y) >= radius - TOL


@njit
def _keeps_rule(clearance, y, radius, floor, use_floor):
    """:func:`point_free` of a point at height ``y`` whose :func:`point_clearance` is known."""
    return clearance >= radius - TOL and (not use_floor or y >= floor + radius - TOL)


@njit
def segment_free(edges, radius, floor, use_floor, ax, ay, bx, by):
    """The whole segment ``AB`` keeps the rule (both ends do, and it stays ``≥ r`` from every
    edge; above the floor line a segment between two points above it stays above)."""
    if not point_free(edges, radius, floor, use_floor, ax, ay):
        return False
    if not point_free(edges, radius, floor, use_floor, bx, by):
        return False
    return segment_clear(edges, radius, ax, ay, bx, by)


@njit
def segment_clear(edges, radius, ax, ay, bx, by):
    """:func:`segment_free` of a segment whose two ends are known to keep the rule: it stays
    ``≥ r`` from every edge (then it stays outside the part, and above the floor line)."""
    limit = radius - TOL
    for e in range(edges.shape[0]):
        if segment_segment_distance(ax, ay, bx, by, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]) < limit:
            return False
    return True


@njit
def visibility_weights(edges, nodes, radius, floor, use_floor):
    """``(n, n)`` node-to-node segment lengths, ``inf`` where the segment breaks the rule."""
    n = nodes.shape[0]
    out = np.full((n, n), np.inf)
    ok = np.empty(n, np.bool_)
    for i in range(n):
        ok[i] = point_free(edges, radius, floor, use_floor, nodes[i, 0], nodes[i, 1])
    for i in range(n):
        out[i, i] = 0.0
        if not ok[i]:
            continue
        for j in range(i + 1, n):
            if ok[j] and segment_clear(edges, radius, nodes[i, 0], nodes[i, 1], nodes[j, 0], nodes[j, 1]):
                d = math.hypot(nodes[j, 0] - nodes[i, 0], nodes[j, 1] - nodes[i, 1])
                out[i, j] = d
                out[j, i] = d
    return out


@njit
def _point_to_nodes(edges, nodes, radius, floor, use_floor, x, y):
    """Lengths from ``(x, y)`` to every node, ``inf`` where not visible (all ``inf`` when the
    point itself breaks the rule)."""
    n = nodes.shape[0]
    out = np.full(n, np.inf)
    if not point_free(edges, radius, floor, use_floor, x, y):
        return out
    for i in range(n):
        if segment_free(edges, radius, floor, use_floor, x, y, nodes[i, 0], nodes[i, 1]):
            out[i] = math.hypot(nodes[i, 0] - x, nodes[i, 1] - y)
    return out


@njit
def _dijkstra(weights, first):
    """Dense Dijkstra from a virtual source with edge lengths ``first`` to the nodes: the
    distances and the predecessors (``-1``: straight from the source)."""
    n = weights.shape[0]
    dist = first.copy()
    pred = np.full(n, -1, np.int64)
    done = np.zeros(n, np.bool_)
    for _ in range(n):
        u = -1
        best = np.inf
        for i in range(n):
            if not done[i] and dist[i] < best:
                best = dist[i]
                u = i
        if u < 0:
            break
        done[u] = True
        for v in range(n):
            w = weights[u, v]
            if not done[v] and w < np.inf and best + w < dist[v]:
                dist[v] = best + w
                pred[v] = u
    return dist, pred


@njit
def _finish(edges, nodes, radius, floor, use_floor, dist, ax, ay, bx, by, to_end):
    """Length of the best path that reaches ``B`` straight from ``A`` or from a node, and the
    last node (``-1``: straight from ``A``; ``-2``: no path)."""
    if not point_free(edges, radius, floor, use_floor, ax, ay):
        return np.inf, -2
    if segment_free(edges, radius, floor, use_floor, ax, ay, bx, by):
        return math.hypot(bx - ax, by - ay), -1
    best = np.inf
    last = -2
    for i in range(nodes.shape[0]):
        c = dist[i] + to_end[i]
        if c < best:
            best = c
            last = i
    return best, last


@njit_parallel
def path_table(edges, nodes, weights, starts, ends, radius, floor, use_floor):
    """``(len(starts), len(ends))`` shortest path lengths (µm), ``inf`` where no path exists."""
    n_start, n_end, n = starts.shape[0], ends.shape[0], nodes.shape[0]
    to_end = np.empty((n_end, n))
    for j in prange(n_end):
        to_end[j] = _point_to_nodes(edges, nodes, radius, floor, use_floor, ends[j, 0], ends[j, 1])
    out = np.empty((n_start, n_end))
    for i in prange(n_start):
        ax, ay = starts[i, 0], starts[i, 1]
        first = _point_to_nodes(edges, nodes, radius, floor, use_floor, ax, ay)
        dist, _ = _dijkstra(weights, first)
        for j in range(n_end):
            out[i, j] = _finish(edges, nodes, radius, floor, use_floor, dist, ax, ay, ends[j, 0], ends[j, 1],
                                to_end[j])[0]
    return out


@njit
def detour_key(resting, row, sample, place_a, place_b, n_rows, n_samples, n_places):
    """The key of an attach (``resting`` flag, park row, sample) with the other two fingers at
    places ``place_a`` and ``place_b`` (any order) in the tables of exact attach costs
    (:attr:`micromanip_env.lattice.LatticeRules.detours`)."""
    lo, hi = (place_a, place_b) if place_a <= place_b else (place_b, place_a)
    return (((np.int64(resting) * n_rows + row) * n_samples + sample) * n_places + lo) * n_places + hi


@njit
def blocked_by(bits, place):
    """Bit ``place`` of one :func:`path_blocks` row ``bits`` (``uint64`` words)."""
    return (bits[place >> 6] >> np.uint64(place & 63)) & np.uint64(1) != np.uint64(0)


class DetourModel(NamedTuple):
    """What pricing an attach around the other fingers reads, for one resting flag
    (:meth:`micromanip_env.lattice.LatticeRules.detour_model`): the block table of the
    tabulated paths (:func:`path_blocks`), the tabulated costs, the park points, contact centres
    and places, the tangent graph of :func:`finger_path`, per place the :func:`obstacle_runs` of
    its finger's polygon (``runs``, read by :func:`attach_possible`), and two dicts shared by every reader:
    ``priced`` (every attach priced so far, its exact cost) and ``detours`` (those whose exact
    cost exceeds the tabulated one: what a search reads in place of the table)."""

    resting: bool
    blocks: np.ndarray
    table: np.ndarray
    park_points: np.ndarray
    centres: np.ndarray
    places: np.ndarray
    edges: np.ndarray
    frame: np.ndarray
    adj_start: np.ndarray
    adj_dst: np.ndarray
    adj_len: np.ndarray
    node_ok: np.ndarray
    apsp: np.ndarray
    radius: float
    floor: float
    step: float
    runs: np.ndarray
    priced: object
    detours: object


_PLACEHOLDER: list[DetourModel] = []


def placeholder_detour_model() -> DetourModel:
    """An empty :class:`DetourModel` of the right types, for kernels run without detours."""
    if not _PLACEHOLDER:
        from numba import types
        from numba.typed import Dict

        f2, i1, f1 = np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(0)
        _PLACEHOLDER.append(DetourModel(
            resting=False, blocks=np.zeros((0, 0, 0), dtype=np.uint64), table=np.zeros((0, 0)), park_points=f2,
            centres=f2, places=f2, edges=np.zeros((0, 4)), frame=np.zeros((0, 9)), adj_start=i1, adj_dst=i1,
            adj_len=f1, node_ok=np.zeros(0, dtype=np.bool_), apsp=np.zeros((0, 0)), radius=1.0, floor=0.0, step=0.1,
            runs=i1,
            priced=Dict.empty(key_type=types.int64, value_type=types.float64),
            detours=Dict.empty(key_type=types.int64, value_type=types.float64)))
    return _PLACEHOLDER[0]


@njit
def attach_blocked(dm, row, sample, place_a, place_b):
    """The tabulated path from park row ``row`` to ``sample`` passes within ``2r`` of place
    ``place_a`` or ``place_b`` (:func:`path_blocks`)."""
    bits = dm.blocks[row, sample]
    return blocked_by(bits, place_a) or blocked_by(bits, place_b)


@njit
def model_key(dm, row, sample, place_a, place_b):
    """:func:`detour_key` of an attach of ``dm``'s resting flag and tables."""
    return detour_key(1 if dm.resting else 0, row, sample, place_a, place_b, dm.table.shape[0], dm.table.shape[1],
                      dm.places.shape[0])


@njit
def price_attach(dm, row, sample, place_a, place_b):
    """The exact cost of an attach from park row ``row`` to ``sample`` with the other two
    fingers at places ``place_a`` and ``place_b``: the tabulated cost where its path keeps
    ``2r`` from both, else the shortest path around them (:func:`finger_path`, no less than the
    tabulated cost; ``inf`` where none exists), evaluated once per key (``dm.priced``); a cost
    above the tabulated one also goes to ``dm.detours``."""
    base = dm.table[row, sample]
    if base == np.inf or not attach_blocked(dm, row, sample, place_a, place_b):
        return base
    key = model_key(dm, row, sample, place_a, place_b)
    if key in dm.priced:
        return dm.priced[key]
    lo, hi = (place_a, place_b) if place_a <= place_b else (place_b, place_a)
    centres = np.empty((2, 2))
    centres[0, 0], centres[0, 1] = dm.places[lo, 0], dm.places[lo, 1]
    centres[1, 0], centres[1, 1] = dm.places[hi, 0], dm.places[hi, 1]
    _, length = finger_path(dm.edges, dm.frame, dm.adj_start, dm.adj_dst, dm.adj_len, dm.node_ok, dm.apsp,
                            dm.radius, dm.floor, dm.resting, dm.park_points[row, 0], dm.park_points[row, 1],
                            dm.centres[sample, 0], dm.centres[sample, 1], centres, dm.step)
    cost = length if length > base else base
    dm.priced[key] = cost
    if cost > base:
        dm.detours[key] = cost
    return cost


@njit_parallel
def path_blocks(edges, nodes, weights, starts, ends, places, radius, floor, use_floor):
    """Which places each tabulated path passes near: ``uint64`` ``(len(starts), len(ends), W)``,
    ``W = ⌈len(places)/64⌉``, bit ``q % 64`` of word ``q // 64`` set where the shortest path of
    :func:`path_table` from ``starts[i]`` to ``ends[j]`` comes within ``2r`` of ``places[q]``
    (squared distance below ``(2r − TOL)²``, as :func:`finger_path` tests). No bit is set where no
    path exists. Where no bit of the other fingers' places is set, that path keeps ``2r`` from
    them, so the path around them is the tabulated one."""
    n_start, n_end, n_places = starts.shape[0], ends.shape[0], places.shape[0]
    words = (n_places + 63) // 64
    limit2 = (2.0 * radius - TOL) * (2.0 * radius - TOL)
    to_end = np.empty((n_end, nodes.shape[0]))
    for j in prange(n_end):
        to_end[j] = _point_to_nodes(edges, nodes, radius, floor, use_floor, ends[j, 0], ends[j, 1])
    out = np.zeros((n_start, n_end, words), dtype=np.uint64)
    for i in prange(n_start):
        ax, ay = starts[i, 0], starts[i, 1]
        first = _point_to_nodes(edges, nodes, radius, floor, use_floor, ax, ay)
        dist, pred = _dijkstra(weights, first)
        for j in range(n_end):
            bx, by = ends[j, 0], ends[j, 1]
            length, u = _finish(edges, nodes, radius, floor, use_floor, dist, ax, ay, bx, by, to_end[j])
            if u == -2 or length == np.inf:
                continue
            x, y = bx, by  # walk back from B: B ← u ← pred[u] ← … ← A
            while True:
                px, py = (nodes[u, 0], nodes[u, 1]) if u >= 0 else (ax, ay)
                for q in range(n_places):
                    if _point_segment_d2(places[q, 0], places[q, 1], px, py, x, y) < limit2:
                        out[i, j, q >> 6] |= np.uint64(1) << np.uint64(q & 63)
                if u < 0:
                    break
                x, y = px, py
                u = pred[u]
    return out


@njit
def _clear_of(centres, limit2, ax, ay, bx, by):
    """The segment ``AB`` keeps a squared distance ``≥ limit2`` from every centre."""
    for c in range(centres.shape[0]):
        if _point_segment_d2(centres[c, 0], centres[c, 1], ax, ay, bx, by) < limit2:
            return False
    return True


# -- whether an attach has a path around the other fingers, without pricing it ----------------
#
# Another finger is an obstacle of the moving one: the circumscribed polygon of its circle of
# radius 2r (as :func:`detour_path` builds it). Where that polygon's boundary meets the part-only
# free space in at most one connected run, removing the polygon disconnects nothing: a path that
# crosses it enters and leaves it on that run, and can follow the run round instead. Two such
# polygons apart from each other disconnect nothing either, so an attach whose part-only path
# exists has a path around them. Only the other cases need :func:`price_attach` to tell.


@njit
def finger_polygon(radius, step):
    """The circumscribed polygon of another finger's circle of radius ``2r``, as every detour
    kernel builds it: its number of sides ``⌈2π/step⌉`` (at least 3), half the angle of a side,
    and its circumradius."""
    sides = max(3, int(math.ceil(2.0 * math.pi / step - 1e-9)))  # noqa: RUF046 (numba's ceil)
    half = math.pi / sides
    return sides, half, 2.0 * radius / math.cos(half)


@njit
def _side_roots(edges, radius, floor, use_floor, sx, sy, dx, dy, out):
    """The parameters ``t ∈ (0, 1)`` where the segment ``S + t·D`` may cross the boundary of the
    part-only free space (distance ``r`` from an edge's line or end, the line ``r`` above the
    floor), written to ``out``; returns their number (a superset of the crossings)."""
    n = 0
    a2 = dx * dx + dy * dy
    for e in range(edges.shape[0]):
        x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        for cx, cy in ((x0, y0), (x1, y1)):  # |S + tD − C|² = r²
            fx, fy = sx - cx, sy - cy
            b = 2.0 * (fx * dx + fy * dy)
            c = fx * fx + fy * fy - radius * radius
            disc = b * b - 4.0 * a2 * c
            if disc >= 0.0:
                root = math.sqrt(disc)
                for t in ((-b - root) / (2.0 * a2), (-b + root) / (2.0 * a2)):
                    if 0.0 < t < 1.0:
                        out[n] = t
                        n += 1
        ex, ey = x1 - x0, y1 - y0
        length = math.hypot(ex, ey)
        if length > 0.0:
            nx, ny = -ey / length, ex / length  # n·(S + tD − P0) = ±r
            nd = nx * dx + ny * dy
            if nd != 0.0:
                base = nx * (sx - x0) + ny * (sy - y0)
                for side in (-radius, radius):
                    t = (side - base) / nd
                    if 0.0 < t < 1.0:
                        out[n] = t
                        n += 1
    if use_floor and dy != 0.0:
        t = (floor + radius - sy) / dy
        if 0.0 < t < 1.0:
            out[n] = t
            n += 1
    return n


@njit
def obstacle_runs(edges, radius, floor, use_floor, cx, cy, step):
    """The number of connected runs in which the boundary of the circumscribed polygon of the
    circle of radius ``2r`` around ``(cx, cy)`` (``⌈2π/step⌉`` sides, as :func:`detour_path`)
    keeps the part rule: 0 (none of it does), 1 (one run, or the whole boundary), or more (the
    polygon may split the free space). Each side is cut at every parameter where it may cross
    the free space's boundary; each piece is classified at its middle."""
    sides, half, far = finger_polygon(radius, step)
    roots = np.empty(6 * edges.shape[0] + 2)
    first = -1  # classification of the boundary's first piece, of the last one, free→blocked count
    last = -1
    starts = 0
    for i in range(sides):
        a0, a1 = (2 * i + 1) * half, (2 * i + 3) * half
        sx, sy = cx + far * math.cos(a0), cy + far * math.sin(a0)
        dx, dy = cx + far * math.cos(a1) - sx, cy + far * math.sin(a1) - sy
        n = _side_roots(edges, radius, floor, use_floor, sx, sy, dx, dy, roots)
        ts = np.sort(roots[:n])
        prev = 0.0
        for k in range(n + 1):
            t = ts[k] if k < n else 1.0
            if t <= prev:
                continue
            mid = 0.5 * (prev + t)
            free = 1 if point_free(edges, radius, floor, use_floor, sx + mid * dx, sy + mid * dy) else 0
            if first < 0:
                first = free
            elif free == 1 and last == 0:
                starts += 1
            last = free
            prev = t
    if first < 0:
        return 0
    if first == 1 and last == 0:
        starts += 1  # the run that wraps round to the first piece
    if starts == 0:
        return 1 if first == 1 else 0
    return starts


@njit
def place_runs(edges, radius, floor, use_floor, places, step):
    """:func:`obstacle_runs` of every place (``(n,)`` int64)."""
    out = np.empty(places.shape[0], dtype=np.int64)
    for q in range(places.shape[0]):
        out[q] = obstacle_runs(edges, radius, floor, use_floor, places[q, 0], places[q, 1], step)
    return out


@njit
def attach_possible(dm, row, sample, place_a, place_b):
    """Whether an attach from park row ``row`` to ``sample`` has a path around the other two
    fingers at places ``place_a`` and ``place_b`` (``price_attach(…) < inf``), pricing it only
    where the geometry does not already tell: its part-only path exists, and either keeps ``2r``
    from both, or both fingers' polygons split nothing (``dm.runs ≤ 1``), lie apart from each
    other and from both ends of the path."""
    if dm.table[row, sample] == np.inf:
        return False
    if not attach_blocked(dm, row, sample, place_a, place_b):
        return True
    key = model_key(dm, row, sample, place_a, place_b)
    if key in dm.priced:  # a price known decides (the masks and the step costs always agree)
        return dm.priced[key] < np.inf
    if dm.runs[place_a] <= 1 and dm.runs[place_b] <= 1:
        far = finger_polygon(dm.radius, dm.step)[2]
        ax, ay, bx, by = dm.places[place_a, 0], dm.places[place_a, 1], dm.places[place_b, 0], dm.places[place_b, 1]
        apart = math.hypot(ax - bx, ay - by) > 2.0 * far + 2.0 * TOL
        for px, py in ((dm.park_points[row, 0], dm.park_points[row, 1]),
                       (dm.centres[sample, 0], dm.centres[sample, 1])):
            apart = apart and math.hypot(px - ax, py - ay) > far + TOL and math.hypot(px - bx, py - by) > far + TOL
        if apart:
            return True
    return price_attach(dm, row, sample, place_a, place_b) < np.inf


@njit
def price_many(dm, row, samples, place_a, place_b):
    """:func:`price_attach` of each of ``samples``."""
    out = np.empty(samples.shape[0])
    for i in range(samples.shape[0]):
        out[i] = price_attach(dm, row, samples[i], place_a, place_b)
    return out


@njit
def attach_possible_many(dm, row, samples, place_a, place_b):
    """:func:`attach_possible` of each of ``samples`` (one call per mask)."""
    out = np.empty(samples.shape[0], dtype=np.bool_)
    for i in range(samples.shape[0]):
        out[i] = attach_possible(dm, row, samples[i], place_a, place_b)
    return out


# -- other fingers as obstacles ----------------------------------------------------------------
#
# A shortest path bends only at a vertex of an obstacle's polygon (a part node, or a vertex of
# the circumscribed polygon around another finger) and only where the segment into it and the
# segment out of it both *support* that polygon there: the vertex's two neighbours on its polygon
# lie on one side of the segment's line. The detour search below relaxes only such segments (the
# tangent visibility graph): a part node's neighbours among the part nodes are fixed per part
# (:func:`tangent_adjacency`), the vertices of a finger's polygon that support it from a point are
# found in closed form around the circle's tangent angles. A point inside a polygon's corner
# (between the circle and its polygon, or an arc and its polyline) bends anywhere there: the test
# is skipped for it.

#: Sine below which three points count as collinear in the support test.
SUPPORT_TOL = 1e-9
#: Relative margin of the detour search's heuristic below the part-only distance (the polylines
#: round the arcs by at most 1.0e-4 relative, the part-only distance may exceed an exact one
#: by that much).
HEURISTIC_MARGIN = 2e-4
#: Neighbours either side of the vertex nearest a tangent angle offered as supporting vertices
#: of a finger's polygon (:func:`_disc_candidates`), and the most candidates one call gives.
TANGENT_WINDOW = 1
_CANDIDATES = 3 * (2 * TANGENT_WINDOW + 1)
#: Gap (µm) below which the part and another finger's circle count as meeting: the nodes of each
#: there bend around the other (their polygons stand off the true outlines by up to 0.01 µm,
#: an end on an arc sees few of its nodes).
NEAR_GAP = 4.0


@njit
def _supports(px, py, wx, wy, ax, ay, bx, by):
    """The line through ``P`` and ``W`` leaves ``W``'s neighbours ``A`` and ``B`` on one side (or
    within :data:`SUPPORT_TOL` of it, as a sine): a path from ``P`` can bend at ``W`` around
    ``W``'s polygon."""
    dx, dy = wx - px, wy - py
    ux, uy = ax - wx, ay - wy
    vx, vy = bx - wx, by - wy
    s1 = dx * uy - dy * ux
    s2 = dx * vy - dy * vx
    if (s1 > 0.0) == (s2 > 0.0) or s1 == 0.0 or s2 == 0.0:
        return True
    d2 = dx * dx + dy * dy
    tol2 = SUPPORT_TOL * SUPPORT_TOL * d2
    return s1 * s1 <= tol2 * (ux * ux + uy * uy) or s2 * s2 <= tol2 * (vx * vx + vy * vy)


@njit
def _in_corner(frame, w, x, y):
    """``(x, y)`` lies within the corner distance of part node ``w``'s arc vertex (between the
    arc and its polyline, or on the arc)."""
    ex, ey = x - frame[w, 6], y - frame[w, 7]
    return ex * ex + ey * ey < frame[w, 8] * frame[w, 8]


@njit
def _part_supports(frame, w, px, py):
    """A path from ``P`` can bend at part node ``w`` (``frame``: the node table of
    :func:`tangent_adjacency`)."""
    if _in_corner(frame, w, px, py):  # P in the arc's corner
        return True
    return _supports(px, py, frame[w, 0], frame[w, 1], frame[w, 2], frame[w, 3], frame[w, 4], frame[w, 5])


@njit
def tangent_adjacency(frame, weights):
    """The part-node segments a shortest path can use (free of the part, supporting at both
    ends): CSR ``(start, dst, length)``. ``frame[i]``: node ``x, y``, its neighbours on the
    polyline ``x, y, x, y``, the arc's pivot ``x, y`` and the polyline's corner radius."""
    n = frame.shape[0]
    count = np.zeros(n + 1, np.int64)
    keep = np.zeros((n, n), np.bool_)
    for i in range(n):
        for j in range(n):
            if i != j and weights[i, j] < np.inf and _part_supports(frame, j, frame[i, 0], frame[i, 1]) \
                    and _part_supports(frame, i, frame[j, 0], frame[j, 1]):
                keep[i, j] = True
                count[i + 1] += 1
    start = np.cumsum(count)
    dst = np.empty(start[n], np.int64)
    length = np.empty(start[n])
    h = 0
    for i in range(n):
        for j in range(n):
            if keep[i, j]:
                dst[h] = j
                length[h] = weights[i, j]
                h += 1
    return start, dst, length


@njit
def _heap_push(keys, vals, size, key, val):
    if size == keys.shape[0]:
        keys = np.concatenate((keys, np.empty_like(keys)))
        vals = np.concatenate((vals, np.empty_like(vals)))
    i = size
    keys[i], vals[i] = key, val
    while i > 0:
        up = (i - 1) // 2
        if keys[up] < keys[i] or (keys[up] == keys[i] and vals[up] <= vals[i]):
            break
        keys[up], keys[i] = keys[i], keys[up]
        vals[up], vals[i] = vals[i], vals[up]
        i = up
    return keys, vals, size + 1


@njit
def _heap_pop(keys, vals, size):
    key, val = keys[0], vals[0]
    size -= 1
    keys[0], vals[0] = keys[size], vals[size]
    i = 0
    while True:
        lo, hi, best = 2 * i + 1, 2 * i + 2, i
        if lo < size and (keys[lo] < keys[best] or (keys[lo] == keys[best] and vals[lo] < vals[best])):
            best = lo
        if hi < size and (keys[hi] < keys[best] or (keys[hi] == keys[best] and vals[hi] < vals[best])):
            best = hi
        if best == i:
            break
        keys[best], keys[i] = keys[i], keys[best]
        vals[best], vals[i] = vals[i], vals[best]
        i = best
    return key, val, size


@njit
def detour_path(edges, frame, adj_start, adj_dst, adj_len, node_ok, apsp, radius, floor, use_floor,
                ax, ay, bx, by, centres, step):
    """The shortest path from ``A`` to ``B`` that keeps the part rule and stays ``≥ 2r`` from
    every one of ``centres`` (other fingers): A* over the part's nodes (``frame``, ``node_ok``
    the ones that keep the rule) and the vertices of the circumscribed polygons (``N =
    ⌈2π/step⌉`` sides) of the circles of radius ``2r`` around the centres, along the segments
    that support the polygons at both ends (the part's from ``adj_*``, see
    :func:`tangent_adjacency`). A part node's heuristic is its part-only distance to ``B``
    (``apsp``: the part nodes' part-only distances, ``FingerPaths``), a polygon vertex's the
    straight line; both are lower bounds (scaled by ``1 − HEURISTIC_MARGIN`` against the
    polylines' rounding), a node improved after its expansion is expanded again. Returns the
    nodes visited (``(k, 2)``, ``A`` and ``B`` excluded) and the length; length ``inf`` when there
    is none (also when ``A`` or ``B`` breaks a rule)."""
    limit = 2.0 * radius
    limit2 = (limit - TOL) * (limit - TOL)
    empty = np.zeros((0, 2))
    for x, y in ((ax, ay), (bx, by)):
        if not (_clear_of(centres, limit2, x, y, x, y) and point_free(edges, radius, floor, use_floor, x, y)):
            return empty, np.inf
    if segment_free(edges, radius, floor, use_floor, ax, ay, bx, by) and _clear_of(
            centres, limit2, ax, ay, bx, by):
        return empty, math.hypot(bx - ax, by - ay)  # straight
    n_part = frame.shape[0]
    n_disc = centres.shape[0]
    sides, half, far = finger_polygon(radius, step)
    total = n_part + n_disc * sides + 2
    start, goal = total - 2, total - 1
    pts = np.empty((total, 2))
    state = np.zeros(total, np.int8)  # 1: the node keeps every rule
    for i in range(n_part):
        pts[i, 0], pts[i, 1] = frame[i, 0], frame[i, 1]
        state[i] = 1 if node_ok[i] and _clear_of(centres, limit2, frame[i, 0], frame[i, 1],
                                                 frame[i, 0], frame[i, 1]) else 0
    for c in range(n_disc):
        for i in range(sides):
            a = (2 * i + 1) * half
            pts[n_part + c * sides + i, 0] = centres[c, 0] + far * math.cos(a)
            pts[n_part + c * sides + i, 1] = centres[c, 1] + far * math.sin(a)
    pts[start, 0], pts[start, 1] = ax, ay
    pts[goal, 0], pts[goal, 1] = bx, by
    state[start] = state[goal] = 1
    # where the part and a finger's circle come within NEAR_GAP of each other, the nodes of one
    # polygon serve as the bends around the other: they bend anywhere and are offered from
    # every node (``near``)
    loose = np.zeros(total, np.bool_)
    near = np.empty(total, np.int64)
    n_near = 0
    if n_disc > 0:
        gap2 = (limit + NEAR_GAP) * (limit + NEAR_GAP)
        for i in range(n_part):
            if state[i] == 1 and not _clear_of(centres, gap2, pts[i, 0], pts[i, 1], pts[i, 0], pts[i, 1]):
                loose[i] = True
                near[n_near] = i
                n_near += 1
        for w in range(n_part, start):
            x, y = pts[w, 0], pts[w, 1]
            clearance = point_clearance(edges, x, y)
            if _keeps_rule(clearance, y, radius, floor, use_floor) and _clear_of(centres, limit2, x, y, x, y):
                state[w] = 1
                if clearance < radius + NEAR_GAP:
                    loose[w] = True
                    near[n_near] = w
                    n_near += 1
    # the part nodes a part-only path can leave for B from (supporting, free of the part)
    last = np.empty(n_part, np.int64)
    n_last = 0
    for t in range(n_part):
        if node_ok[t] and _part_supports(frame, t, bx, by) and segment_clear(
                edges, radius, frame[t, 0], frame[t, 1], bx, by):
            last[n_last] = t
            n_last += 1
    # an end inside an arc's corner (on the arc: a contact centre) sees few of the arc's nodes;
    # a path may reach or leave it bending at any node nearby, a finger's vertex included
    a_corner = _in_part_corner(frame, ax, ay)
    b_corner = _in_part_corner(frame, bx, by)
    h = np.full(total, -1.0)
    h[goal] = 0.0
    dist = np.full(total, np.inf)
    pred = np.full(total, -1, np.int64)
    cand = np.empty(_CANDIDATES, np.int64)
    built = np.zeros(n_disc, np.bool_)
    bucket_start = np.zeros((n_disc, sides + 1), np.int64)
    bucket = np.empty((n_disc, _CANDIDATES * n_part), np.int64)
    keys = np.empty(256)
    vals = np.empty(256, np.int64)
    size = 0
    dist[start] = 0.0
    h[start] = 0.0
    keys, vals, size = _heap_push(keys, vals, size, 0.0, start)
    while size > 0:
        key, u, size = _heap_pop(keys, vals, size)
        if key > dist[u] + h[u]:
            continue  # stale
        if u == goal:
            break
        ux, uy = pts[u, 0], pts[u, 1]
        own = (u - n_part) // sides if n_part <= u < start else -1
        free_bend = u == start and a_corner  # the first bend, from a start inside an arc's corner
        # the goal, straight
        if _shorter(pts, dist, u, goal) and (b_corner or _bend_ok(frame, pts, centres, n_part, sides, far, u, bx,
                                                                  by, loose)):
            keys, vals, size = _improve(keys, vals, size, edges, radius, floor, use_floor, centres, limit2, pts,
                                        dist, pred, h, u, goal, -1.0, apsp, last, n_last)
        # part nodes
        if u < n_part:
            for e in range(adj_start[u], adj_start[u + 1]):
                w = adj_dst[e]
                if state[w] == 1:
                    keys, vals, size = _improve(keys, vals, size, edges, radius, floor, use_floor, centres, limit2,
                                                pts, dist, pred, h, u, w, adj_len[e], apsp, last, n_last)
        else:
            # from a polygon's vertex: the part nodes it may support the polygon from (the
            # polygon's buckets, made at its first vertex expanded)
            if own >= 0 and not built[own]:
                _fill_buckets(centres, own, far, sides, half, pts, state, n_part, cand, bucket_start, bucket)
                built[own] = True
            lo, hi = 0, n_part
            if own >= 0:
                i = u - n_part - own * sides
                lo, hi = bucket_start[own, i], bucket_start[own, i + 1]
            for e in range(lo, hi):
                w = bucket[own, e] if own >= 0 else e
                if state[w] == 1 and _shorter(pts, dist, u, w) \
                        and (free_bend or loose[w] or _part_supports(frame, w, ux, uy)) \
                        and _bend_ok(frame, pts, centres, n_part, sides, far, u, pts[w, 0], pts[w, 1], loose):
                    keys, vals, size = _improve(keys, vals, size, edges, radius, floor, use_floor, centres, limit2,
                                                pts, dist, pred, h, u, w, -1.0, apsp, last, n_last)
        # the nodes where the part and a finger nearly meet
        for t in range(n_near):
            w = near[t]
            if w != u and _shorter(pts, dist, u, w) \
                    and _bend_ok(frame, pts, centres, n_part, sides, far, u, pts[w, 0], pts[w, 1], loose):
                keys, vals, size = _improve(keys, vals, size, edges, radius, floor, use_floor, centres, limit2,
                                            pts, dist, pred, h, u, w, -1.0, apsp, last, n_last)
        # vertices of the fingers' polygons
        for c in range(n_disc):
            n_cand = 0
            if c == own:
                i = u - n_part - c * sides
                cand[0] = n_part + c * sides + (i + 1) % sides
                cand[1] = n_part + c * sides + (i - 1) % sides
                n_cand = 2
            else:
                n_cand = _disc_candidates(centres, c, far, sides, half, ux, uy, n_part, cand)
            for t in range(n_cand):
                w = cand[t]
                if state[w] == 1 and _shorter(pts, dist, u, w) and (c == own or (
                        (free_bend or loose[w] or _disc_supports(pts, centres, n_part, sides, far, w, ux, uy))
                        and _bend_ok(frame, pts, centres, n_part, sides, far, u, pts[w, 0], pts[w, 1], loose))):
                    keys, vals, size = _improve(keys, vals, size, edges, radius, floor, use_floor, centres, limit2,
                                                pts, dist, pred, h, u, w, -1.0, apsp, last, n_last)
    if not dist[goal] < np.inf:
        return empty, np.inf
    hops = 0
    node = pred[goal]
    while node != start:
        hops += 1
        node = pred[node]
    out = np.empty((hops, 2))
    node = pred[goal]
    for k in range(hops - 1, -1, -1):
        out[k] = pts[node]
        node = pred[node]
    return out, dist[goal]


@njit
def _shorter(pts, dist, u, w):
    """Node ``w`` is reached shorter through ``u`` than so far (straight segment; the test
    :func:`_improve` starts with, done first where the bend tests would come before it)."""
    return dist[u] + math.hypot(pts[w, 0] - pts[u, 0], pts[w, 1] - pts[u, 1]) < dist[w]


@njit
def _disc_supports(pts, centres, n_part, sides, far, w, px, py):
    """A path from ``P`` can bend at vertex ``w`` of a finger's polygon."""
    c = (w - n_part) // sides
    ex, ey = px - centres[c, 0], py - centres[c, 1]
    if ex * ex + ey * ey < far * far:  # P in the polygon's corner
        return True
    i = w - n_part - c * sides
    a = n_part + c * sides + (i - 1) % sides
    b = n_part + c * sides + (i + 1) % sides
    return _supports(px, py, pts[w, 0], pts[w, 1], pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1])


@njit
def _in_part_corner(frame, x, y):
    """``(x, y)`` lies in the corner of one of the part's arcs (:func:`_in_corner`)."""
    for w in range(frame.shape[0]):  # noqa: SIM110 (numba compiles no generator into any())
        if _in_corner(frame, w, x, y):
            return True
    return False


@njit
def _bend_ok(frame, pts, centres, n_part, sides, far, u, x, y, loose):
    """The segment from node ``u`` to ``(x, y)`` supports ``u``'s polygon at ``u`` (always from
    the start and from a node that bends anywhere)."""
    if loose[u]:
        return True
    if u < n_part:
        return _part_supports(frame, u, x, y)
    if u < n_part + centres.shape[0] * sides:
        return _disc_supports(pts, centres, n_part, sides, far, u, x, y)
    return True


@njit
def _disc_candidates(centres, c, far, sides, half, px, py, n_part, cand):
    """Vertices of finger ``c``'s polygon that may support it from ``P``: the vertex nearest
    each of the circle's two tangent angles and its :data:`TANGENT_WINDOW` neighbours either side
    (and around ``P``'s own angle when ``P`` is in a corner). The polygon lies between the
    circle and its circumcircle, so a supporting vertex lies within two half-angles of the
    circle's tangent angle: the nearest vertex and one neighbour either side cover it."""
    dx, dy = px - centres[c, 0], py - centres[c, 1]
    d = math.hypot(dx, dy)
    phi = math.atan2(dy, dx)
    inner = far * math.cos(half)
    spread = math.acos(min(1.0, inner / max(d, 1e-300)))
    h = 0
    for k in range(3 if d < far else 2):
        a = phi + spread if k == 0 else (phi - spread if k == 1 else phi)
        mid = int(math.floor(a / (2.0 * half)))  # noqa: RUF046 (numba's floor)
        for j in range(mid - TANGENT_WINDOW, mid + TANGENT_WINDOW + 1):
            cand[h] = n_part + c * sides + j % sides
            h += 1
    return h


@njit
def _fill_buckets(centres, c, far, sides, half, pts, state, n_part, cand, bucket_start, bucket):
    """Per vertex of finger ``c``'s polygon, the part nodes (that keep the rules) from which it
    may support the polygon (:func:`_disc_candidates`, each node once per vertex): CSR rows
    ``bucket_start[c]``, ``bucket[c]`` (one pass counts, the second fills)."""
    base = n_part + c * sides
    count = np.zeros(sides + 1, np.int64)
    fill = np.zeros(sides, np.int64)
    for filling in (False, True):
        seen = np.full(sides, -1, np.int64)
        for w in range(n_part):
            if state[w] != 1:
                continue
            for t in range(_disc_candidates(centres, c, far, sides, half, pts[w, 0], pts[w, 1], n_part, cand)):
                i = cand[t] - base
                if seen[i] == w:
                    continue
                seen[i] = w
                if filling:
                    bucket[c, fill[i]] = w
                    fill[i] += 1
                else:
                    count[i + 1] += 1
        if not filling:
            for i in range(sides):
                count[i + 1] += count[i]
            bucket_start[c] = count
            fill[:] = count[:sides]


@njit
def _heuristic(edges, radius, floor, use_floor, pts, h, w, apsp, last, n_last, direct):
    """Node ``w``'s lower bound of its distance to the goal (the last row of ``pts``), memoised
    in ``h``: a part node's part-only distance through a node of ``last`` (or, with ``direct``,
    straight where it sees the goal: a path from it may bend at a finger's polygon), a polygon
    vertex's straight line. Without ``direct`` (no fingers) a path leaves a part node along a
    segment that supports its polyline, so its last bend is a node of ``last``."""
    if h[w] < 0.0:
        goal = pts.shape[0] - 1
        bx, by = pts[goal, 0], pts[goal, 1]
        x, y = pts[w, 0], pts[w, 1]
        best = math.hypot(bx - x, by - y)
        if w < apsp.shape[0] and not (direct and segment_clear(edges, radius, x, y, bx, by)):
            best = np.inf
            for k in range(n_last):
                t = last[k]
                best = min(best, apsp[w, t] + math.hypot(bx - pts[t, 0], by - pts[t, 1]))
        h[w] = best * (1.0 - HEURISTIC_MARGIN) if best < np.inf else np.inf
    return h[w]


@njit
def _improve(keys, vals, size, edges, radius, floor, use_floor, centres, limit2, pts, dist, pred, h, u, w,
             length, apsp, last, n_last):
    """Relax ``u → w`` if the segment keeps every rule (``length < 0``: its length and the part
    rule still to test), and push ``w`` where it improved."""
    ux, uy, wx, wy = pts[u, 0], pts[u, 1], pts[w, 0], pts[w, 1]
    d = length if length >= 0.0 else math.hypot(wx - ux, wy - uy)
    if dist[u] + d >= dist[w]:
        return keys, vals, size
    if not _clear_of(centres, limit2, ux, uy, wx, wy):
        return keys, vals, size
    if length < 0.0 and not segment_clear(edges, radius, ux, uy, wx, wy):
        return keys, vals, size
    f = _heuristic(edges, radius, floor, use_floor, pts, h, w, apsp, last, n_last, centres.shape[0] > 0)
    if f == np.inf:
        return keys, vals, size  # no part-only path to the goal: none around the fingers either
    dist[w] = dist[u] + d
    pred[w] = u
    return _heap_push(keys, vals, size, dist[w] + f, w)


@njit
def _mark_met(centres, limit2, ax, ay, via, bx, by, used):
    """Mark in ``used`` every centre the polyline ``A, via…, B`` passes within ``2r`` of
    (squared distance below ``limit2``); returns how many were newly marked."""
    added = 0
    for c in range(centres.shape[0]):
        if used[c]:
            continue
        one = centres[c:c + 1]
        x, y = ax, ay
        for k in range(via.shape[0] + 1):
            nx, ny = (via[k, 0], via[k, 1]) if k < via.shape[0] else (bx, by)
            if not _clear_of(one, limit2, x, y, nx, ny):
                used[c] = True
                added += 1
                break
            x, y = nx, ny
    return added


@njit
def finger_path(edges, frame, adj_start, adj_dst, adj_len, node_ok, apsp, radius, floor, use_floor,
                ax, ay, bx, by, centres, step):
    """The shortest path from ``A`` to ``B`` that keeps the part rule and ``2r`` from every one of
    ``centres``: the part-only path where it keeps that distance, else :func:`detour_path` around
    the fingers that path meets, and again around those and the ones each new path meets, until
    a path keeps clear of all of them. A path around some of the fingers is no longer than the
    shortest around all of them (fewer obstacles), so the first one that keeps clear of the rest
    is that shortest path, up to the search's own rounding where a finger's circle nearly meets
    the part (the nodes that bend anywhere there, ``NEAR_GAP``, are those of the fingers
    searched around). Most detours meet one finger and are searched around its polygon alone
    (``micromanip bench model``: 0.50 against 0.69 ms per held attach of c; bit-identical
    lengths on 7,376 attaches of a, b and c)."""
    none = np.zeros((0, 2))
    via, length = detour_path(edges, frame, adj_start, adj_dst, adj_len, node_ok, apsp, radius, floor, use_floor,
                              ax, ay, bx, by, none, step)
    if length == np.inf or centres.shape[0] == 0:
        return via, length
    limit2 = (2.0 * radius - TOL) * (2.0 * radius - TOL)
    used = np.zeros(centres.shape[0], np.bool_)
    while _mark_met(centres, limit2, ax, ay, via, bx, by, used) > 0:  # a path around all of them meets none
        via, length = detour_path(edges, frame, adj_start, adj_dst, adj_len, node_ok, apsp, radius, floor,
                                  use_floor, ax, ay, bx, by, centres[used], step)
        if length == np.inf:  # none around some of the fingers: none around all of them
            return via, length
    return via, length
