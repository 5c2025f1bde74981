"""Admissible contacts and the adhesion contact model (public, validated wrappers).

A finger of radius ``r`` touching the contour at point ``p`` with outward normal ``n`` has its
centre at ``q = p + r·n``. Its force on the object lies in the triangle
``{f_po·n, −f_max·n ± µ(f_max + f_po)·t}`` (Coulomb friction with the cone's apex shifted
outward by the pull-off force), mapped to wrench space ``(f_x, f_y, (p × f)/ρ)``.
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from .geometry import PlanarObject
from .params import HandParams

__all__ = [
    "admissible_contacts",
    "contact_wrench_triangles",
    "finger_centres",
    "grasp_quality",
    "resists",
    "segment_distances",
]


def finger_centres(points: np.ndarray, normals: np.ndarray, radius: float) -> np.ndarray:
    """Finger centres ``p + r·n`` of contacts at ``points`` with ``normals`` (object frame)."""
    return np.asarray(points) + radius * np.asarray(normals)


def segment_distances(xy: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """``(m, e)`` distances from ``m`` points to ``e`` segments."""
    xy = np.asarray(xy, dtype=float)[:, None, :]
    d = ends - starts
    t = np.einsum("mek,ek->me", xy - starts[None], d) / np.einsum("ek,ek->e", d, d)[None]
    t = np.clip(t, 0.0, 1.0)
    nearest = starts[None] + t[..., None] * d[None]
    return np.linalg.norm(xy - nearest, axis=2)


def admissible_contacts(
    obj: PlanarObject, points: np.ndarray, normals: np.ndarray, edges: np.ndarray,
    params: HandParams,
) -> np.ndarray:
    """Which single contacts are admissible (DESIGN §2.2).

    A contact is admissible iff its point is farther than ``vertex_margin`` from every vertex
    and its finger disc touches the object there only: the finger centre is at least
    ``r + clearance`` from every other edge.
    """
    points = np.asarray(points, dtype=float)
    verts = obj.vertices
    vertex_dist = np.linalg.norm(points[:, None, :] - verts[None], axis=2).min(axis=1)
    centres = finger_centres(points, normals, params.finger_radius)
    dist = segment_distances(centres, verts, np.roll(verts, -1, axis=0))
    dist[np.arange(len(points)), np.asarray(edges)] = np.inf
    clear = dist.min(axis=1) >= params.finger_radius + params.clearance
    return (vertex_dist > params.vertex_margin) & clear


def contact_wrench_triangles(
    points: np.ndarray, normals: np.ndarray, params: HandParams, rho: float
) -> np.ndarray:
    """``(k, 3, 3)`` wrench triangles ``[v_po, v_+, v_-]`` (µN) of contacts at ``points``."""
    points = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    normals = np.ascontiguousarray(normals, dtype=float).reshape(-1, 2)
    if points.shape != normals.shape:
        raise ValueError(f"points {points.shape} and normals {normals.shape} differ in shape")
    if not rho > 0:
        raise ValueError(f"rho must be > 0, got {rho}")
    return _kernels.wrench_triangles(
        points, normals, params.mu, params.pull_off, params.max_push, float(rho)
    )


def _check_triangles(tri: np.ndarray) -> np.ndarray:
    tri = np.ascontiguousarray(tri, dtype=float)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"wrench triangles must have shape (k, 3, 3), got {tri.shape}")
    if not np.all(np.isfinite(tri)):
        raise ValueError("wrench triangles must be finite")
    return tri


def grasp_quality(tri: np.ndarray) -> float:
    """Signed ε-quality (µN) of the grasp with wrench triangles ``tri``: the smallest support
    value ``h(u)`` over the facet normals of its wrench set (``−inf`` for fewer than two)."""
    return float(_kernels.grasp_quality(_check_triangles(tri)))


def resists(tri: np.ndarray, disturbance: np.ndarray) -> bool:
    """Whether the grasp can balance the disturbance wrench ``d``: ``−d ∈ W(G)``."""
    d = np.asarray(disturbance, dtype=float).reshape(3)
    return bool(_kernels.contains(_check_triangles(tri), -d))
