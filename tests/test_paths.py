"""Finger paths around the surrounding polygon: the numba kernel against a visibility graph."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import shapely.ops
from hypothesis import given
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point, Polygon, box

from micromanip_env import HandParams, PlanarObject, _path_kernels
from micromanip_env.lattice import LatticeRules

from strategies import star_polygons


def _snap(poly: Polygon, xy):
    """An end point inside the polygon goes to its nearest boundary point first."""
    p = Point(xy)
    if poly.buffer(-1e-9).contains(p):
        q = shapely.ops.nearest_points(poly.exterior, p)[0]
        return np.array(q.coords[0]), p.distance(q)
    return np.asarray(xy, float), 0.0


def ref_path(poly: Polygon, a, b, floor: float | None = None) -> float:
    """Shortest path from a to b that does not enter ``poly`` (nor, with ``floor``, go below
    ``y = floor``), by Dijkstra over the visibility graph."""
    a2, da = _snap(poly, a)
    b2, db = _snap(poly, b)
    obstacle = poly
    if floor is not None:
        minx, miny, maxx, maxy = poly.bounds
        obstacle = poly.union(box(minx - 1e4, miny - 1e4, maxx + 1e4, floor))
        poly_nodes = np.asarray(poly.intersection(box(minx - 1, floor, maxx + 1, maxy + 1)).exterior.coords)[:-1]
    else:
        poly_nodes = np.asarray(poly.exterior.coords)[:-1]
    nodes = np.vstack([[a2, b2], poly_nodes])
    inner = obstacle.buffer(-1e-6)
    n = len(nodes)
    w = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            seg = LineString([nodes[i], nodes[j]])
            if seg.length == 0 or not seg.intersects(inner):
                w[i, j] = w[j, i] = max(seg.length, 1e-12)
    return float(dijkstra(w, indices=0)[1]) + da + db


@pytest.mark.parametrize("name", ["square120", "a", "b", "c"])
def test_attach_costs_match_visibility_graph(models, name):
    rules = LatticeRules(models[name])
    poly = rules.surround_polygon
    rng = np.random.default_rng(1)
    starts = rng.choice(len(rules.park_points), 8, replace=False)
    ends = rng.choice(rules.n_samples, 8, replace=False)
    floor = models[name].obj.rest_line()
    for i in starts:
        for j in ends:
            a, b = rules.park_points[i], models[name].centres[j]
            assert rules.attach_cost_held[i, j] == pytest.approx(ref_path(poly, a, b), rel=1e-6, abs=1e-5)
            if a[1] > floor + 1 and b[1] > floor + 1 and models[name].tables.accessible[j]:
                want = ref_path(poly, a, b, floor=floor)
                assert rules.attach_cost_resting[i, j] == pytest.approx(want, rel=1e-6, abs=1e-5)


@given(star_polygons(), st.integers(0, 2**32 - 1))
def test_paths_around_random_convex_polygons(vertices, seed):
    obj = PlanarObject.from_vertices(vertices)
    hull = shapely.geometry.polygon.orient(Polygon(obj.vertices).convex_hull.buffer(37.0), 1.0)
    coords = np.ascontiguousarray(np.asarray(hull.exterior.coords)[:-1])
    rng = np.random.default_rng(seed)
    for _ in range(5):
        a, b = rng.uniform(-400, 400, (2, 2))
        got = _path_kernels.path_length(coords, a[0], a[1], b[0], b[1], False)
        assert got == pytest.approx(ref_path(hull, a, b), rel=1e-6, abs=1e-5)
        assert got >= np.linalg.norm(a - b) - 1e-9


def test_path_is_straight_when_it_misses_the_polygon():
    sq = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    assert _path_kernels.path_length(sq, -5, -5, 20, -5, False) == pytest.approx(25)
    # straight through is forbidden: around the nearer side
    assert _path_kernels.path_length(sq, -5, 5, 15, 5, False) == pytest.approx(2 * np.hypot(5, 5) + 10)


def test_home_positions_and_park_points(models):
    m = models["b"]
    rules = LatticeRules(m)
    np.testing.assert_allclose(np.linalg.norm(rules.home, axis=1), 2 * m.rho)
    np.testing.assert_allclose(np.degrees(np.arctan2(rules.home[:, 1], rules.home[:, 0])), [30, 90, 150])
    p = HandParams()
    np.testing.assert_allclose(
        rules.park_points[:m.n_samples],
        m.samples.points + (p.finger_radius + p.detach_distance) * m.samples.normals,
    )
