"""Plain numpy/scipy/shapely reference twins of the numba kernels (the specification).

The kernels in ``micromanip_env._kernels`` are the speed; these are the meaning. Tests compare
the two; ``micromanip bench model`` times them side by side.
"""

from __future__ import annotations

import itertools

import numpy as np
import shapely
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from shapely.geometry import LineString, Point


def ref_triangles(points, normals, mu, f_po, f_max, rho) -> np.ndarray:
    """Wrench triangles ``[v_po, v_+, v_-]`` from the force triangle of DESIGN §2.3."""
    out = []
    for p, n in zip(np.asarray(points, float), np.asarray(normals, float), strict=True):
        t = np.array([-n[1], n[0]])
        forces = [f_po * n, -f_max * n + mu * (f_max + f_po) * t, -f_max * n - mu * (f_max + f_po) * t]
        out.append([[f[0], f[1], (p[0] * f[1] - p[1] * f[0]) / rho] for f in forces])
    return np.array(out, dtype=float)


def ref_pull_wrenches(points, normals, f_po, rho) -> np.ndarray:
    """``(N, 3)`` rows ``-[f_po·n, (p × f_po·n)/ρ]``: minus the pull-off wrench of a finger at
    each contact, which the other fingers must be able to apply for it to detach."""
    points, normals = np.asarray(points, float), np.asarray(normals, float)
    return -np.column_stack([f_po * normals, cross2(points, f_po * normals) / rho])


def vertex_sums(tri: np.ndarray) -> np.ndarray:
    """The ``3^k`` sums of one vertex per contact."""
    return np.array([np.sum(c, axis=0) for c in itertools.product(*tri)])


def _rank(points: np.ndarray) -> tuple[int, np.ndarray]:
    centred = points - points.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred)
    scale = max(np.abs(points).max(), 1e-300)
    rank = int(np.sum(sv > 1e-9 * scale * np.sqrt(len(points))))
    return rank, vt


def ref_quality(tri: np.ndarray) -> float:
    """ε-quality from scipy's ConvexHull of the vertex sums: ``min`` over facets of the facet's
    offset from the origin (positive inside). Flat sets: minus the distance to their plane;
    sets of dimension ≤ 1: minus the distance to the segment."""
    tri = np.asarray(tri, float)
    if len(tri) < 2:
        return -np.inf
    pts = vertex_sums(tri)
    rank, vt = _rank(pts)
    if rank == 3:
        hull = ConvexHull(pts)
        return float(np.min(-hull.equations[:, 3]))
    if rank == 2:
        normal = vt[2]
        return -abs(float(np.dot(normal, pts.mean(axis=0))))
    # a segment or a point
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    seg = pts[j] - pts[i]
    denom = float(np.dot(seg, seg))
    t = 0.0 if denom == 0 else float(np.clip(np.dot(-pts[i], seg) / denom, 0, 1))
    return -float(np.linalg.norm(pts[i] + t * seg))


def ref_contains(tri: np.ndarray, x: np.ndarray) -> bool:
    """Membership of ``x`` in the wrench set by linear programming: ``x = Σ λ_m s_m``,
    ``λ ≥ 0``, ``Σ λ = 1`` over the vertex sums."""
    pts = vertex_sums(np.asarray(tri, float))
    scale = max(np.abs(pts).max(), 1e-300)
    a_eq = np.vstack([pts.T / scale, np.ones(len(pts))])
    b_eq = np.concatenate([np.asarray(x, float) / scale, [1.0]])
    res = linprog(np.zeros(len(pts)), A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    return bool(res.status == 0)


def ref_admissible(vertices: np.ndarray, point, normal, edge: int, r: float, clearance: float,
                   margin: float) -> bool:
    """Single-contact admissibility with shapely distances (DESIGN §2.2)."""
    p = Point(point)
    verts = np.asarray(vertices, float)
    if min(p.distance(Point(v)) for v in verts) <= margin:
        return False
    centre = Point(np.asarray(point) + r * np.asarray(normal))
    n = len(verts)
    for e in range(n):
        if e == edge:
            continue
        seg = LineString([verts[e], verts[(e + 1) % n]])
        if shapely.distance(centre, seg) < r + clearance:
            return False
    return True


def cross2(a, b):
    """z-component of the cross product of 2-D vectors (arrays of shape (..., 2))."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
