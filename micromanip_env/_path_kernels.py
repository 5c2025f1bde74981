"""numba kernels for finger paths around the surrounding polygon (private).

The surrounding polygon ``H`` is convex and counter-clockwise, given as an ``(m, 2)`` array.
A free finger travels from ``A`` to ``B`` along the shortest path that does not enter ``H``:
the straight segment when it misses ``H``'s interior, else the shorter of the two chains of
``hull(H ∪ {A, B})`` between ``A`` and ``B`` (or, while the object rests, the chain that stays
above the substrate line).
"""

from __future__ import annotations

import math

import numpy as np

from ._kernels import njit

_EPS = 1e-9


@njit
def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit
def inside_convex(poly, x, y):
    """``(x, y)`` lies strictly inside the convex CCW polygon."""
    m = poly.shape[0]
    for i in range(m):
        j = (i + 1) % m
        if _cross(poly[i, 0], poly[i, 1], poly[j, 0], poly[j, 1], x, y) <= _EPS:
            return False
    return True


@njit
def nearest_on_boundary(poly, x, y):
    """Nearest point of the polygon's boundary to ``(x, y)``."""
    m = poly.shape[0]
    best = np.inf
    bx, by = x, y
    for i in range(m):
        j = (i + 1) % m
        dx, dy = poly[j, 0] - poly[i, 0], poly[j, 1] - poly[i, 1]
        t = ((x - poly[i, 0]) * dx + (y - poly[i, 1]) * dy) / (dx * dx + dy * dy)
        t = min(1.0, max(0.0, t))
        px, py = poly[i, 0] + t * dx, poly[i, 1] + t * dy
        d = (px - x) ** 2 + (py - y) ** 2
        if d < best:
            best, bx, by = d, px, py
    return bx, by


@njit
def segment_crosses(poly, ax, ay, bx, by):
    """The open segment ``AB`` passes through the polygon's interior (Cyrus–Beck clipping)."""
    m = poly.shape[0]
    t0, t1 = 0.0, 1.0
    dx, dy = bx - ax, by - ay
    for i in range(m):
        j = (i + 1) % m
        ex, ey = poly[j, 0] - poly[i, 0], poly[j, 1] - poly[i, 1]
        # inside: cross(e, p - p_i) > 0
        num = ex * (ay - poly[i, 1]) - ey * (ax - poly[i, 0])
        den = ex * dy - ey * dx
        if abs(den) < 1e-15:
            if num <= _EPS:
                return False
            continue
        t = -num / den
        if den > 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t1 - t0 <= _EPS:
            return False
    return t1 - t0 > _EPS


@njit
def _hull_with(poly, ax, ay, bx, by):
    """Jarvis march over ``poly ∪ {A, B}``: CCW hull as indices (``m`` = A, ``m+1`` = B)."""
    m = poly.shape[0]
    n = m + 2
    px = np.empty(n)
    py = np.empty(n)
    px[:m] = poly[:, 0]
    py[:m] = poly[:, 1]
    px[m], py[m], px[m + 1], py[m + 1] = ax, ay, bx, by
    start = 0
    for i in range(n):
        if px[i] < px[start] or (px[i] == px[start] and py[i] < py[start]):
            start = i
    hull = np.empty(n, np.int64)
    h = 0
    cur = start
    while True:
        hull[h] = cur
        h += 1
        cand = (cur + 1) % n
        for i in range(n):
            if i == cur:
                continue
            c = _cross(px[cur], py[cur], px[cand], py[cand], px[i], py[i])
            if c < 0 or (
                c == 0
                and (px[i] - px[cur]) ** 2 + (py[i] - py[cur]) ** 2
                > (px[cand] - px[cur]) ** 2 + (py[cand] - py[cur]) ** 2
            ):
                cand = i
        cur = cand
        if cur == start or h >= n:
            break
    return hull[:h], px, py


@njit
def _push_out(poly, x, y):
    """Project a point inside ``H`` to its boundary, nudged outward by 1e-7 µm so it is a strict
    hull vertex; returns the point and its distance from the input."""
    if not inside_convex(poly, x, y):
        return x, y, 0.0
    bx, by = nearest_on_boundary(poly, x, y)
    d = math.hypot(bx - x, by - y)
    cx, cy = 0.0, 0.0
    m = poly.shape[0]
    for i in range(m):
        cx += poly[i, 0] / m
        cy += poly[i, 1] / m
    ox, oy = bx - cx, by - cy
    on = math.hypot(ox, oy)
    return bx + 1e-7 * ox / on, by + 1e-7 * oy / on, d


@njit
def path_length(poly, ax, ay, bx, by, use_above):
    """Length of the finger path from ``A`` to ``B`` around ``poly`` (the attach cost, µm).

    End points inside ``poly`` first go straight to their nearest boundary point. With
    ``use_above`` the path takes the way round whose lowest point is highest: the one above the
    substrate line while the object rests on it.
    """
    ax2, ay2, da = _push_out(poly, ax, ay)
    bx2, by2, db = _push_out(poly, bx, by)
    extra = da + db
    if not segment_crosses(poly, ax2, ay2, bx2, by2):
        return extra + math.hypot(bx2 - ax2, by2 - ay2)
    hull, px, py = _hull_with(poly, ax2, ay2, bx2, by2)
    h = hull.shape[0]
    m = poly.shape[0]
    ia, ib = -1, -1
    for i in range(h):
        if hull[i] == m:
            ia = i
        elif hull[i] == m + 1:
            ib = i
    if ia < 0 or ib < 0:  # an end point on the hull boundary but not a vertex: go straight
        return extra + math.hypot(bx2 - ax2, by2 - ay2)
    lengths = np.zeros(2)
    lows = np.full(2, np.inf)
    for way in range(2):
        step = 1 if way == 0 else -1
        i = ia
        while i != ib:
            j = (i + step) % h
            lengths[way] += math.hypot(px[hull[j]] - px[hull[i]], py[hull[j]] - py[hull[i]])
            lows[way] = min(lows[way], py[hull[j]])
            i = j
    if use_above:
        return extra + (lengths[0] if lows[0] >= lows[1] else lengths[1])
    return extra + min(lengths[0], lengths[1])


@njit
def path_table(poly, starts, ends, use_above):
    """``(len(starts), len(ends))`` path lengths."""
    out = np.empty((starts.shape[0], ends.shape[0]))
    for i in range(starts.shape[0]):
        for j in range(ends.shape[0]):
            out[i, j] = path_length(poly, starts[i, 0], starts[i, 1], ends[j, 0], ends[j, 1], use_above)
    return out
