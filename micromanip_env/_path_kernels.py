"""numba kernels for exact finger paths around the part's true outline (private).

A moving finger's centre keeps a distance ``≥ r`` from the part (its true, possibly concave
outline) and, while the part rests, a height ``≥ r`` above the substrate line ``y = floor``
(DESIGN §3). The free space is bounded by offset segments and circular arcs of radius ``r``
around the part's convex vertices. Each arc is replaced by the vertices of a circumscribed
polyline (chords tangent to the arc, so no chord cuts into it); those vertices are the *nodes* of
a visibility graph whose edges are the segments that keep the distance rule. The shortest path
is then Dijkstra over that graph, from the start to the end point; its length exceeds the exact
one by at most the relative excess of the circumscribed polyline (``tan(δ/2)/(δ/2) − 1``,
``δ`` the node angle step).

Inputs: ``edges`` is an ``(m, 4)`` array of the part's edges ``[x0, y0, x1, y1]`` (object
frame, µm); ``nodes`` an ``(n, 2)`` array; ``radius`` the finger radius; ``floor`` the substrate
line and ``use_floor`` whether the part rests. A distance within ``TOL`` of ``r`` counts as ``r``.
"""

from __future__ import annotations

import math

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
def segment_free(edges, radius, floor, use_floor, ax, ay, bx, by):
    """The whole segment ``AB`` keeps the rule (both ends do, and it stays ``≥ r`` from every
    edge; above the floor line a segment between two points above it stays above)."""
    if not point_free(edges, radius, floor, use_floor, ax, ay):
        return False
    if not point_free(edges, radius, floor, use_floor, bx, by):
        return False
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
            if ok[j] and segment_free(edges, radius, floor, use_floor, nodes[i, 0], nodes[i, 1],
                                      nodes[j, 0], nodes[j, 1]):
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
def shortest_path(edges, nodes, weights, radius, floor, use_floor, ax, ay, bx, by):
    """The node indices of the shortest path from ``A`` to ``B`` (empty: straight) and its
    length; length ``inf`` when there is none."""
    first = _point_to_nodes(edges, nodes, radius, floor, use_floor, ax, ay)
    dist, pred = _dijkstra(weights, first)
    to_end = _point_to_nodes(edges, nodes, radius, floor, use_floor, bx, by)
    length, last = _finish(edges, nodes, radius, floor, use_floor, dist, ax, ay, bx, by, to_end)
    chain = np.empty(nodes.shape[0], np.int64)
    h = 0
    if length < np.inf:
        node = last
        while node >= 0 and h < nodes.shape[0]:
            chain[h] = node
            h += 1
            node = pred[node]
    return chain[:h][::-1].copy(), length


# -- other fingers as obstacles ----------------------------------------------------------------


@njit
def disc_nodes(centres, reach, step):
    """Vertices of the circumscribed polygons of the circles of radius ``reach`` around
    ``centres`` (``(k, 2)``): ``N = ⌈2π/step⌉`` per circle at distance ``reach/cos(π/N)``, at
    the middle angles of ``N`` equal sectors (every side tangent to its circle)."""
    count = max(3, int(math.ceil(2.0 * math.pi / step - 1e-9)))  # noqa: RUF046 (numba's ceil)
    half = math.pi / count
    far = reach / math.cos(half)
    out = np.empty((centres.shape[0] * count, 2))
    for c in range(centres.shape[0]):
        for i in range(count):
            a = (2 * i + 1) * half
            out[c * count + i, 0] = centres[c, 0] + far * math.cos(a)
            out[c * count + i, 1] = centres[c, 1] + far * math.sin(a)
    return out


@njit
def _clear_of(centres, limit2, ax, ay, bx, by):
    """The segment ``AB`` keeps a squared distance ``≥ limit2`` from every centre."""
    for c in range(centres.shape[0]):
        if _point_segment_d2(centres[c, 0], centres[c, 1], ax, ay, bx, by) < limit2:
            return False
    return True


@njit
def detour_path(edges, nodes, weights, radius, floor, use_floor, ax, ay, bx, by, centres, step):
    """The shortest path from ``A`` to ``B`` that keeps the part rule and stays ``≥ 2r`` from
    every one of ``centres`` (other fingers): A* (straight-line heuristic) over the part's nodes
    and the circumscribed polygons of the circles of radius ``2r`` around the centres, edges
    tested as they are relaxed. Returns the nodes visited (``(k, 2)``, ``A`` and ``B`` excluded)
    and the length; length ``inf`` when there is none (also when ``A`` or ``B`` breaks a rule)."""
    limit = 2.0 * radius
    limit2 = (limit - TOL) * (limit - TOL)
    extra = disc_nodes(centres, limit, step)
    n_part = nodes.shape[0]
    total = n_part + extra.shape[0] + 2
    # the nodes that keep both rules, then A and B: their point, part-node index (-1: other)
    pts = np.empty((total, 2))
    part = np.empty(total, np.int64)
    n = 0
    for i in range(total - 2):
        if i < n_part:
            x, y = nodes[i, 0], nodes[i, 1]
        else:
            x, y = extra[i - n_part, 0], extra[i - n_part, 1]
        if _clear_of(centres, limit2, x, y, x, y) and point_free(edges, radius, floor, use_floor, x, y):
            pts[n, 0], pts[n, 1] = x, y
            part[n] = i if i < n_part else -1
            n += 1
    empty = np.zeros((0, 2))
    for x, y in ((ax, ay), (bx, by)):
        if not (_clear_of(centres, limit2, x, y, x, y) and point_free(edges, radius, floor, use_floor, x, y)):
            return empty, np.inf
    start, goal = n, n + 1
    pts[start, 0], pts[start, 1] = ax, ay
    pts[goal, 0], pts[goal, 1] = bx, by
    part[start] = part[goal] = -1
    m = n + 2
    h = np.empty(m)
    for i in range(m):
        h[i] = math.hypot(bx - pts[i, 0], by - pts[i, 1])
    dist = np.full(m, np.inf)
    pred = np.full(m, -1, np.int64)
    done = np.zeros(m, np.bool_)
    dist[start] = 0.0
    while True:
        u = -1
        best = np.inf
        for i in range(m):
            if not done[i] and dist[i] + h[i] < best:
                best = dist[i] + h[i]
                u = i
        if u < 0:
            return empty, np.inf
        if u == goal:
            break
        done[u] = True
        ux, uy, pu, du = pts[u, 0], pts[u, 1], part[u], dist[u]
        for v in range(m):
            if done[v] or v == start:
                continue
            pv = part[v]
            if pu >= 0 and pv >= 0:
                d = weights[pu, pv]
                if du + d >= dist[v]:  # also where the part blocks the segment (d = inf)
                    continue
            else:
                d = math.hypot(pts[v, 0] - ux, pts[v, 1] - uy)
                if du + d >= dist[v] or not segment_free(edges, radius, floor, use_floor, ux, uy,
                                                          pts[v, 0], pts[v, 1]):
                    continue
            if not _clear_of(centres, limit2, ux, uy, pts[v, 0], pts[v, 1]):
                continue
            dist[v] = du + d
            pred[v] = u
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
