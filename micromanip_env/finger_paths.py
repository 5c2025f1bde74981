"""Exact finger paths around a part's true outline (DESIGN §3, "Finger paths").

A moving finger's centre keeps a distance ``≥ r`` from the part — its true outline, concave
parts included — and, while the part rests, a height ``≥ r`` above the substrate line. The free
space is bounded by offset segments and circular arcs of radius ``r`` around the convex vertices;
:class:`FingerPaths` replaces each arc by a circumscribed polyline (its chords are tangent to the
arc: a path along it never comes closer than ``r``) and finds shortest paths over the visibility
graph of those polyline vertices. The length of a path exceeds the exact shortest one by at most
``tan(δ/2)/(δ/2) − 1`` (``δ`` = :data:`NODE_STEP`: 1.0e-4 relative).

Paths around the part alone are tabulated by :class:`~micromanip_env.lattice.LatticeRules`
(per park point, sample and resting flag). Other fingers are obstacles too: a moving finger's
centre keeps ``≥ 2r`` from every other finger's centre. :meth:`FingerPaths.path` with
``fingers`` returns the part-only path where it keeps that distance (it is then the shortest) and
otherwise the exact detour: the circles of radius ``2r`` around the other centres are further
obstacles, their circumscribed polygons' vertices further nodes. Both searches are one A*
(``_path_kernels.finger_path``) over the *tangent* visibility graph — a shortest path bends only
at a polygon vertex it supports from both sides, so only such segments are tested — under the
part-only distance to the end as heuristic (all pairs of part nodes precomputed per part); the
tests compare it with Dijkstra over every free segment of the same nodes, and with a shapely
visibility graph. :func:`path_clearance_to_fingers` tells how close a path comes to given
finger centres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from . import _path_kernels
from .geometry import PlanarObject

__all__ = ["NODE_STEP", "FingerPaths", "path_clearance_to_fingers", "polyline_length"]

#: Largest angle between the tangent points of two neighbouring nodes on an arc, rad (2°).
NODE_STEP = math.radians(2.0)


def arc_nodes(vertices: np.ndarray, radius: float, step: float = NODE_STEP) -> np.ndarray:
    """Vertices of the circumscribed polylines of the arcs of radius ``radius`` around the convex
    vertices of the counter-clockwise polygon ``vertices`` (``(k, 2)`` µm): for a vertex turning
    by ``φ``, ``N = ⌈φ/step⌉`` nodes at distance ``r/cos(φ/2N)`` from it, at the middle angles of
    ``N`` equal sectors between its two edge normals."""
    return np.ascontiguousarray(arc_frame(vertices, radius, step)[:, :2])


def arc_frame(vertices: np.ndarray, radius: float, step: float = NODE_STEP) -> np.ndarray:
    """:func:`arc_nodes` with, per node, what the detour search's support test reads: ``(n, 9)``
    rows ``x, y`` (the node), ``x, y`` and ``x, y`` of its neighbours along the free space's
    boundary (the polyline's previous and next node; at the polyline's ends a point along the
    offset edge it lies on), ``x, y`` of the arc's vertex and the polyline's corner distance
    ``r/cos(φ/2N)`` from it."""
    v = np.asarray(vertices, dtype=float)
    out: list[np.ndarray] = []
    for i in range(len(v)):
        d_in = v[i] - v[i - 1]
        d_out = v[(i + 1) % len(v)] - v[i]
        cross = d_in[0] * d_out[1] - d_in[1] * d_out[0]
        turn = math.atan2(cross, float(np.dot(d_in, d_out)))
        if turn <= 1e-12:  # concave or straight: the offset edges meet, no arc
            continue
        start = math.atan2(-d_in[0], d_in[1])  # outward normal of the incoming edge
        count = max(1, math.ceil(turn / step - 1e-9))
        half = turn / (2 * count)
        angles = start + (2 * np.arange(count) + 1) * half
        reach = radius / math.cos(half)
        nodes = v[i] + reach * np.column_stack([np.cos(angles), np.sin(angles)])
        before = np.vstack([nodes[:1] - radius * d_in / np.linalg.norm(d_in), nodes[:-1]])
        after = np.vstack([nodes[1:], nodes[-1:] + radius * d_out / np.linalg.norm(d_out)])
        pivot = np.broadcast_to(v[i], (count, 2))
        out.append(np.column_stack([nodes, before, after, pivot, np.full(count, reach)]))
    return np.ascontiguousarray(np.vstack(out)) if out else np.zeros((0, 9))


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline ``(k, 2)``, µm."""
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def path_clearance_to_fingers(path: np.ndarray, centres: np.ndarray) -> float:
    """Smallest distance (µm) from the polyline ``path`` to the finger centres ``centres``
    (``(k, 2)``); a moving finger is blocked by another where this is below ``2r``.
    ``inf`` for no centres."""
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(c) == 0 or len(p) == 0:
        return math.inf
    a, d = p[:-1], np.diff(p, axis=0)
    if len(d) == 0:
        return float(np.linalg.norm(c - p[0], axis=1).min())
    den = np.maximum((d * d).sum(axis=1), 1e-300)
    w = c[:, None, :] - a[None]
    t = np.clip((w * d[None]).sum(axis=2) / den, 0.0, 1.0)
    gap = a[None] + t[..., None] * d[None] - c[:, None, :]
    return float(np.sqrt((gap * gap).sum(axis=2).min()))


def _all_pairs(weights: np.ndarray) -> np.ndarray:
    """``(n, n)`` shortest distances between the nodes over the visibility ``weights`` (``inf``:
    no segment), scipy's Dijkstra over the sparse graph."""
    i, j = np.nonzero(np.isfinite(weights) & ~np.eye(len(weights), dtype=bool))
    graph = csr_matrix((np.maximum(weights[i, j], 1e-12), (i, j)), shape=weights.shape)
    return np.ascontiguousarray(dijkstra(graph, directed=True))


class FingerPaths:
    """Shortest finger-centre paths around one part (object frame, µm).

    :param obj: the part.
    :param radius: finger radius ``r``, µm (> 0).
    :param floor: ``y`` of the substrate line while the part rests (default: its lowest point).
    :param step: node angle step on the arcs, rad (``0 < step ≤ π/8``); also the step of the
        circumscribed polygons around other fingers.
    """

    def __init__(self, obj: PlanarObject, radius: float, floor: float | None = None,
                 step: float = NODE_STEP) -> None:
        if not isinstance(obj, PlanarObject):
            raise TypeError(f"obj must be a PlanarObject, got {type(obj).__name__}")
        if not (isinstance(radius, int | float) and math.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be a finite number > 0 µm, got {radius!r}")
        if not (isinstance(step, int | float) and 0 < step <= math.pi / 8):
            raise ValueError(f"step must be in (0, π/8] rad, got {step!r}")
        self.obj = obj
        self.radius = float(radius)
        self.floor = obj.rest_line() if floor is None else float(floor)
        v = np.asarray(obj.vertices, dtype=float)
        self.edges = np.ascontiguousarray(np.hstack([v, np.roll(v, -1, axis=0)]))
        self.frame = arc_frame(v, self.radius, step)
        self.nodes = np.ascontiguousarray(self.frame[:, :2])
        self.finger_step = float(step)
        self._weights = {
            resting: _path_kernels.visibility_weights(self.edges, self.nodes, self.radius, self.floor, resting)
            for resting in (False, True)
        }
        #: per resting flag: the part nodes that keep the rule and the tangent segments between
        #: them (what the detours around other fingers start from)
        self._tangents = {resting: self._tangent_graph(resting) for resting in (False, True)}

    def _tangent_graph(self, resting: bool) -> tuple[np.ndarray, ...]:
        """What a detour around other fingers starts from: the part nodes that keep the rule, the
        tangent segments between them (CSR) and their part-only distances."""
        weights = self._weights[resting]
        ok = np.array([_path_kernels.point_free(self.edges, self.radius, self.floor, resting, x, y)
                       for x, y in self.nodes], dtype=bool)
        start, dst, length = _path_kernels.tangent_adjacency(self.frame, weights)
        return ok, start, dst, length, _all_pairs(weights)

    def _point(self, xy: Sequence[float] | np.ndarray, name: str) -> tuple[float, float]:
        p = np.asarray(xy, dtype=float).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"{name} must be a finite (x, y) point in µm, got {xy!r}")
        return float(p[0]), float(p[1])

    def is_free(self, xy: Sequence[float] | np.ndarray, resting: bool) -> bool:
        """A finger centre at ``xy`` keeps the rule (``≥ r`` from the part, above the floor
        while ``resting``)."""
        x, y = self._point(xy, "xy")
        return bool(_path_kernels.point_free(self.edges, self.radius, self.floor, bool(resting), x, y))

    def segment_is_free(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                        resting: bool) -> bool:
        """The straight move ``a → b`` keeps the rule at every point."""
        ax, ay = self._point(a, "a")
        bx, by = self._point(b, "b")
        return bool(_path_kernels.segment_free(self.edges, self.radius, self.floor, bool(resting), ax, ay, bx, by))

    def clearance(self, xy: Sequence[float] | np.ndarray) -> float:
        """Signed distance from ``xy`` to the part's outline (negative inside), µm."""
        x, y = self._point(xy, "xy")
        return float(_path_kernels.point_clearance(self.edges, x, y))

    def table(self, starts: np.ndarray, ends: np.ndarray, resting: bool) -> np.ndarray:
        """``(len(starts), len(ends))`` shortest path lengths, µm; ``inf`` where none exists
        (also where a start or end point breaks the rule)."""
        s = np.ascontiguousarray(np.asarray(starts, dtype=float).reshape(-1, 2))
        e = np.ascontiguousarray(np.asarray(ends, dtype=float).reshape(-1, 2))
        return _path_kernels.path_table(self.edges, self.nodes, self._weights[bool(resting)], s, e,
                                        self.radius, self.floor, bool(resting))

    def blocks(self, starts: np.ndarray, ends: np.ndarray, places: np.ndarray, resting: bool) -> np.ndarray:
        """Which ``places`` each path of :meth:`table` passes within ``2r`` of: ``uint64``
        ``(len(starts), len(ends), ⌈len(places)/64⌉)``, bit ``q % 64`` of word ``q // 64`` for
        ``places[q]`` (none where no path exists). A finger at a place whose bit is clear does not
        lengthen that path: the shortest path around it is the tabulated one."""
        s = np.ascontiguousarray(np.asarray(starts, dtype=float).reshape(-1, 2))
        e = np.ascontiguousarray(np.asarray(ends, dtype=float).reshape(-1, 2))
        q = np.ascontiguousarray(np.asarray(places, dtype=float).reshape(-1, 2))
        return _path_kernels.path_blocks(self.edges, self.nodes, self._weights[bool(resting)], s, e, q,
                                         self.radius, self.floor, bool(resting))

    def path(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
             resting: bool, fingers: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """The shortest path ``a → b`` as a polyline ``(k, 2)`` (``a`` first, ``b`` last) and its
        length; ``(empty (0, 2) array, inf)`` when there is none.

        :param fingers: centres ``(k, 2)`` (µm) of the other fingers; the path keeps ``≥ 2r``
            from each (none: the part-only path).
        """
        ax, ay = self._point(a, "a")
        bx, by = self._point(b, "b")
        centres = self._fingers(fingers)
        ok, start, dst, lengths, apsp = self._tangents[bool(resting)]
        via, length = _path_kernels.finger_path(self.edges, self.frame, start, dst, lengths, ok, apsp, self.radius,
                                                self.floor, bool(resting), ax, ay, bx, by, centres, self.finger_step)
        if not math.isfinite(length):
            return np.zeros((0, 2)), math.inf
        return np.vstack([[ax, ay], via, [bx, by]]), float(length)

    def _fingers(self, fingers: np.ndarray | None) -> np.ndarray:
        if fingers is None:
            return np.zeros((0, 2))
        c = np.asarray(fingers, dtype=float)
        if c.ndim != 2 or c.shape[1] != 2 or not np.all(np.isfinite(c)):
            raise ValueError(f"fingers must be a (k, 2) array of finite finger centres in µm, got shape {c.shape}")
        return np.ascontiguousarray(c)
