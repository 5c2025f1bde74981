"""Exact finger paths around the part's true outline: the numba kernels against an independent
shapely visibility graph (scipy Dijkstra), on the built-ins, a hook and random concave polygons."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point, Polygon, box

from micromanip_env import HandParams, PlanarObject
from micromanip_env.finger_paths import FingerPaths, arc_nodes, path_clearance_to_fingers, polyline_length
from micromanip_env.lattice import LatticeRules

from env_arrays import kernel_arrays
from strategies import star_polygons

R = 35.0
QUAD_SEGS = 32
#: a C-shaped hook whose mouth (to the right) opens low, just above the lower bar
HOOK = [(0, 0), (300, 0), (300, 70), (100, 70), (100, 180), (300, 180), (300, 250), (0, 250)]


class Twin:
    """Shortest paths of a disc centre ``≥ r`` from ``part`` (and, resting, ``≥ r`` above
    ``floor``): Dijkstra over the vertices of shapely's buffer (points on the arcs), visibility
    tested against a slightly thinner buffer so the buffer's own chords stay visible."""

    def __init__(self, vertices, radius: float, floor: float, fingers=()) -> None:
        """``fingers``: centres of other fingers, each the centre of a further obstacle of radius
        ``2r`` (a moving centre keeps ``≥ 2r`` from it)."""
        self.part = Polygon(vertices)
        self.radius, self.floor = radius, floor
        self.fingers = np.asarray(fingers, dtype=float).reshape(-1, 2)
        sag = radius * (1 - math.cos(math.pi / (4 * QUAD_SEGS)))
        outer = self.part.buffer(radius, quad_segs=QUAD_SEGS)
        inner = self.part.buffer(radius - 2 * sag - 1e-6, quad_segs=QUAD_SEGS)
        for c in self.fingers:
            disc = Point(c)
            outer = outer.union(disc.buffer(2 * radius, quad_segs=QUAD_SEGS // 2))
            inner = inner.union(disc.buffer(2 * radius - 16 * sag - 1e-6, quad_segs=QUAD_SEGS // 2))
        rings = [r for g in getattr(outer, "geoms", [outer]) for r in (g.exterior, *g.interiors)]
        self.base = np.unique(np.vstack([np.asarray(r.coords)[:-1] for r in rings]), axis=0)
        minx, _, maxx, _ = self.part.bounds
        self.obstacle = {False: inner,
                         True: inner.union(box(minx - 1e4, floor - 1e4, maxx + 1e4, floor + radius - 1e-6))}
        for o in self.obstacle.values():
            shapely.prepare(o)

    def valid(self, xy, resting: bool) -> bool:
        p = Point(xy)
        if resting and xy[1] < self.floor + self.radius - 1e-6:
            return False
        if len(self.fingers) and np.linalg.norm(self.fingers - np.asarray(xy), axis=1).min() < 2 * self.radius - 1e-6:
            return False
        return not self.part.contains(p) and self.part.distance(p) >= self.radius - 1e-6

    def lengths(self, a, ends, resting: bool) -> np.ndarray:
        """Shortest lengths from ``a`` to each of ``ends`` (``inf``: none)."""
        return self.table(np.asarray(a, dtype=float)[None], ends, resting)[0]

    def table(self, starts, ends, resting: bool) -> np.ndarray:
        """Shortest lengths ``(len(starts), len(ends))`` over one visibility graph (any valid
        point may be a node of another's path)."""
        nodes = self.base if not resting else self.base[self.base[:, 1] >= self.floor + self.radius - 1e-9]
        starts, ends = np.asarray(starts, dtype=float).reshape(-1, 2), np.asarray(ends, dtype=float).reshape(-1, 2)
        pts = np.vstack([starts, ends, nodes])
        k = len(starts) + len(ends)
        ok = np.array([self.valid(p, resting) for p in pts[:k]] + [True] * len(nodes))
        n = len(pts)
        i, j = np.triu_indices(n, 1)
        keep = ok[i] & ok[j]
        i, j = i[keep], j[keep]
        lines = shapely.linestrings(np.stack([pts[i], pts[j]], axis=1))
        free = ~shapely.intersects(lines, self.obstacle[resting])
        w = np.zeros((n, n))
        d = np.maximum(np.linalg.norm(pts[i] - pts[j], axis=1), 1e-12)
        w[i[free], j[free]] = d[free]
        w[j[free], i[free]] = d[free]
        out = dijkstra(w, directed=False, indices=np.arange(len(starts)))[:, len(starts):k]
        out[:, ~ok[len(starts):k]] = np.inf
        out[~ok[:len(starts)]] = np.inf
        return out


def _compare(got: np.ndarray, want: np.ndarray) -> int:
    """Both infinite, or equal within the arcs' polyline approximations; returns the count of
    finite pairs compared."""
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    assert np.all(got[fin] >= want[fin] - 1e-6)  # the kernel's polylines lie outside the arcs
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-3, atol=1e-3)
    return int(fin.sum())


@pytest.mark.parametrize("name", ["square120", "a", "b", "c"])
def test_attach_costs_match_shapely_twin(models, name):
    model = models[name]
    rules = LatticeRules(model)
    twin = Twin(model.obj.vertices, model.params.finger_radius, model.obj.rest_line())
    rng = np.random.default_rng(1)
    rows = np.r_[rng.choice(model.n_samples, 10, replace=False), model.n_samples + np.arange(3)]
    compared = 0
    for row in rows:
        a = rules.park_points[row]
        for resting, table in ((False, rules.attach_cost_held), (True, rules.attach_cost_resting)):
            compared += _compare(table[row], twin.lengths(a, model.centres, resting))
    assert compared > 8 * model.n_samples  # of 26 rows (held and resting), many have paths


def _edge_contacts(v: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` finger centres touching random edges of the polygon ``v`` (at ``r`` along the
    outward normal of a random point of the edge)."""
    edge = rng.integers(0, len(v), n)
    t = rng.uniform(0.05, 0.95, (n, 1))
    tangent = np.roll(v, -1, axis=0)[edge] - v[edge]
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]]) / np.linalg.norm(tangent, axis=1)[:, None]
    return v[edge] + t * tangent + R * normal


@settings(max_examples=25, deadline=None)
@given(star_polygons(min_vertices=4, max_vertices=9), st.integers(0, 2**32 - 1))
def test_paths_around_random_concave_polygons(vertices, seed):
    obj = PlanarObject.from_vertices(vertices)
    paths = FingerPaths(obj, R)
    twin = Twin(obj.vertices, R, obj.rest_line())
    rng = np.random.default_rng(seed)
    contacts = _edge_contacts(obj.vertices, rng, 6)
    ends = np.vstack([contacts, rng.uniform(-450, 450, (6, 2))])
    starts = rng.uniform(-450, 450, (3, 2))
    compared = 0
    for resting in (False, True):
        table = paths.table(starts, ends, resting)
        for a, row in zip(starts, table, strict=True):
            compared += _compare(row, twin.lengths(a, ends, resting)) + 1
    assert compared >= 6


def _detour_lengths(paths: FingerPaths, a, ends, resting: bool, fingers) -> np.ndarray:
    return np.array([paths.path(a, b, resting, fingers)[1] for b in ends])


def _check_detour(paths: FingerPaths, part: Polygon, a, b, resting: bool, fingers) -> float:
    """The detour's polyline: from ``a`` to ``b``, ``≥ r`` from the part (above the floor while
    resting), ``≥ 2r`` from every finger, as long as its reported length; returns the length."""
    path, length = paths.path(a, b, resting, fingers)
    if not math.isfinite(length):
        assert len(path) == 0
        return length
    assert polyline_length(path) == pytest.approx(length, rel=1e-9)
    np.testing.assert_allclose(path[[0, -1]], [a, b])
    line = LineString(path) if len(path) > 1 else Point(path[0])
    assert part.distance(line) >= paths.radius - 1e-6
    for c in np.asarray(fingers).reshape(-1, 2):
        assert line.distance(Point(c)) >= 2 * paths.radius - 1e-6
    if resting:
        assert path[:, 1].min() >= paths.floor + paths.radius - 1e-6
    return length


def _held_cases(model, rules, rng, count):
    """(park row, target, the two contacts' centres) of held attaches onto stable pairs that keep
    the attach-end rule, from a park point ``≥ 2r`` from both contacts."""
    l, r = model.n_samples, model.params.finger_radius
    pairs = np.argwhere(np.triu(model.tables.stable2))
    out = []
    while len(out) < count:
        a, b = pairs[rng.integers(len(pairs))]
        row, j = int(rng.integers(len(rules.park_points))), int(rng.integers(l))
        fingers = model.centres[[a, b]]
        if (not np.isfinite(rules.attach_cost_held[row, j]) or j in (a, b)
                or np.linalg.norm(fingers - model.centres[j], axis=1).min() < 2 * r
                or np.linalg.norm(fingers - rules.park_points[row], axis=1).min() < 2 * r):
            continue
        out.append((row, j, fingers))
    return out


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_detours_around_contact_fingers_match_shapely_twin(models, name):
    """Held attaches onto a stable pair, the pair's fingers as obstacles: the kernel's length
    against the twin's (part ∪ two discs of radius 2r), and the detour polylines keep every
    rule; a detour is never shorter than the part-only path, and many are longer."""
    model = models[name]
    rules = LatticeRules(model)
    part = Polygon(model.obj.vertices)
    rng = np.random.default_rng(3)
    longer = compared = 0
    for row, j, fingers in _held_cases(model, rules, rng, 20):
        a, b = rules.park_points[row], model.centres[j]
        twin = Twin(model.obj.vertices, model.params.finger_radius, model.obj.rest_line(), fingers)
        got = _check_detour(rules.paths, part, a, b, False, fingers)
        compared += _compare(np.array([got]), twin.lengths(a, b[None], False))
        assert got >= rules.attach_cost_held[row, j] - 1e-9
        longer += got > rules.attach_cost_held[row, j] * (1 + 1e-6)
    assert compared >= 15 and longer >= 4


def _part_with_fingers(vertices, seed: int, n: int):
    """A part from ``vertices``, its paths, an rng, fingers on two of ``n`` random edge contacts
    that keep the rule and a third off the part, and the other contacts (ends); no ends when
    fewer than three contacts keep the rule."""
    obj = PlanarObject.from_vertices(vertices)
    paths = FingerPaths(obj, R)
    rng = np.random.default_rng(seed)
    contacts = _edge_contacts(obj.vertices, rng, n)
    contacts = contacts[[paths.is_free(c, False) for c in contacts]]
    if len(contacts) < 3:
        return obj, paths, rng, np.zeros((0, 2)), np.zeros((0, 2))
    fingers = np.vstack([contacts[:2], rng.uniform(-450, 450, (1, 2))])
    return obj, paths, rng, fingers, contacts[2:]


@settings(max_examples=15, deadline=None)
@given(star_polygons(min_vertices=4, max_vertices=9), st.integers(0, 2**32 - 1))
def test_detours_around_random_concave_polygons(vertices, seed):
    """Random parts, two fingers touching random edges and a third parked off the part: the
    detours of random moves to contact centres, resting and held, against the twin."""
    obj, paths, rng, fingers, ends = _part_with_fingers(vertices, seed, 8)
    if len(ends) == 0:
        return
    part = Polygon(obj.vertices)
    starts = rng.uniform(-450, 450, (3, 2))
    compared = 0
    twin = Twin(obj.vertices, R, obj.rest_line(), fingers)
    for resting in (False, True):
        want = twin.table(starts, ends, resting)
        for a, row in zip(starts, want, strict=True):
            got = np.array([_check_detour(paths, part, a, b, resting, fingers) for b in ends])
            compared += _compare(got, row) + 1
            assert np.all(got >= paths.table(a[None], ends, resting)[0] - 1e-9)
    assert compared >= 6


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points ``p`` to segments ``a → b`` (broadcast over the leading axes)."""
    d = b - a
    den = np.maximum((d * d).sum(-1), 1e-300)
    t = np.clip(((p - a) * d).sum(-1) / den, 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * d - p, axis=-1)


def _segments_distance(a, b, c, d) -> np.ndarray:
    """Distances between segments ``a → b`` and ``c → d`` (broadcast), 0 where they cross."""
    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    cross = (o1 * o2 < 0) & (o3 * o4 < 0)
    near = np.minimum(np.minimum(_point_segment_distance(a, c, d), _point_segment_distance(b, c, d)),
                      np.minimum(_point_segment_distance(c, a, b), _point_segment_distance(d, a, b)))
    return np.where(cross, 0.0, near)


def _dense_detour(paths: FingerPaths, a, b, resting: bool, fingers) -> float:
    """The detour search's graph without its pruning: every segment between the part's nodes, the
    vertices of the fingers' circumscribed polygons, ``A`` and ``B`` that keeps the rules (numpy),
    shortest path by scipy's Dijkstra."""
    r, tol = paths.radius, 1e-7
    sides = max(3, math.ceil(2 * math.pi / paths.finger_step - 1e-9))
    angles = (2 * np.arange(sides) + 1) * math.pi / sides
    ring = 2 * r / math.cos(math.pi / sides) * np.column_stack([np.cos(angles), np.sin(angles)])
    fingers = np.asarray(fingers, dtype=float).reshape(-1, 2)
    pts = np.vstack([paths.nodes, *(c + ring for c in fingers), a, b])
    part = Polygon(paths.obj.vertices)
    e0, e1 = paths.edges[:, :2], paths.edges[:, 2:]
    clearance = _point_segment_distance(pts[:, None], e0[None], e1[None]).min(axis=1)
    ok = (clearance >= r - tol) & ~shapely.contains_xy(part, pts[:, 0], pts[:, 1])
    if resting:
        ok &= pts[:, 1] >= paths.floor + r - tol
    if len(fingers):
        ok &= np.linalg.norm(pts[:, None] - fingers[None], axis=2).min(axis=1) >= 2 * r - tol
    if not (ok[-1] and ok[-2]):
        return math.inf
    idx = np.flatnonzero(ok)
    i, j = np.triu_indices(len(idx), 1)
    i, j = idx[i], idx[j]
    free = np.ones(len(i), dtype=bool)
    for k in range(0, len(i), 20000):
        p, q = pts[i[k:k + 20000], None], pts[j[k:k + 20000], None]
        gap = _segments_distance(p, q, e0[None], e1[None]).min(axis=1)
        keep = gap >= r - tol
        if len(fingers):
            keep &= _point_segment_distance(fingers[None], p, q).min(axis=1) >= 2 * r - tol
        free[k:k + 20000] = keep
    w = np.zeros((len(pts), len(pts)))
    length = np.maximum(np.linalg.norm(pts[i] - pts[j], axis=1), 1e-12)
    w[i[free], j[free]] = w[j[free], i[free]] = length[free]
    return float(dijkstra(w, directed=False, indices=len(pts) - 2)[len(pts) - 1])


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_detour_search_finds_the_shortest_path_of_its_whole_graph(models, name):
    """The detour search relaxes only segments that support the polygons at both ends, under a
    part-only heuristic: its lengths equal Dijkstra's over every free segment of the same nodes
    (held attaches onto stable pairs, and the same moves while the part rests)."""
    model = models[name]
    rules = LatticeRules(model)
    rng = np.random.default_rng(5)
    compared = longer = 0
    for row, j, fingers in _held_cases(model, rules, rng, 8):
        a, b = rules.park_points[row], model.centres[j]
        for resting in (False, True):
            got = rules.paths.path(a, b, resting, fingers)[1]
            want = _dense_detour(rules.paths, a, b, resting, fingers)
            assert math.isinf(got) == math.isinf(want)
            if math.isfinite(want):
                assert got == pytest.approx(want, rel=1e-9)
                compared += 1
                longer += got > (rules.attach_cost_resting if resting else rules.attach_cost_held)[row, j] + 1e-6
    assert compared >= 8 and longer >= 2


@settings(max_examples=10, deadline=None)
@given(star_polygons(min_vertices=4, max_vertices=9), st.integers(0, 2**32 - 1))
def test_detour_search_matches_its_whole_graph_on_random_polygons(vertices, seed):
    """Random concave parts, two fingers on random edges and one off the part: the pruned search
    against Dijkstra over every free segment, resting and held, from random points to contact
    centres on random edges."""
    _, paths, rng, fingers, ends = _part_with_fingers(vertices, seed, 6)
    for b in ends:
        a = rng.uniform(-450, 450, 2)
        for resting in (False, True):
            got = paths.path(a, b, resting, fingers)[1]
            want = _dense_detour(paths, a, b, resting, fingers)
            assert math.isinf(got) == math.isinf(want)
            if math.isfinite(want):
                assert got == pytest.approx(want, rel=1e-9)


def test_detour_to_an_end_on_an_arc_beside_a_finger_matches_its_whole_graph():
    """An end on a vertex's arc, 0.01 µm from another finger's circle: few of the arc's nodes see
    it, and the shortest path reaches it bending at a vertex of the finger's polygon that does
    not support that polygon (it bends around the arc). The search finds it (as Dijkstra over
    every free segment does), not the way round the part (336.6 µm)."""
    obj = PlanarObject.from_vertices([[100.55558892979798, 105.16665944059802],
                                      [-93.56966297053528, 165.9191952812937],
                                      [-50.862527793526425, -141.0586538786044],
                                      [32.32386282707859, -207.1630872890196]])
    paths = FingerPaths(obj, R)
    a, b = np.array([-293.0544877425299, -13.316433825572744]), np.array([-99.66264588740059, 200.38476591598342])
    fingers = np.array([[-39.80388719544111, 163.79802767304432], [88.57781306645346, -113.65193784031685]])
    assert paths.clearance(b) == pytest.approx(R, abs=1e-9)  # on the arc
    want = _dense_detour(paths, a, b, False, fingers)
    assert want == pytest.approx(293.471, abs=1e-3)
    assert paths.path(a, b, False, fingers)[1] == pytest.approx(want, rel=1e-9)
    assert paths.path(b, a, False, fingers)[1] == pytest.approx(want, rel=1e-4)  # another bend, 0.01 µm longer


def test_detour_around_one_finger_in_the_open_is_exact():
    """Far from the part, around one finger's circle of radius 2r: two tangents and the arc."""
    sq = PlanarObject.from_vertices([[0, 0], [20, 0], [20, 20], [0, 20]])
    paths = FingerPaths(sq, 10.0)
    c = np.array([0.0, 300.0])
    a, b = c + np.array([-100.0, 0.0]), c + np.array([100.0, 0.0])
    length = paths.path(a, b, False, c[None])[1]
    rho = 20.0  # 2r
    exact = 2 * math.sqrt(100.0**2 - rho**2) + rho * (math.pi - 2 * math.acos(rho / 100.0))
    assert length >= exact - 1e-9
    assert length == pytest.approx(exact, rel=2e-4)
    assert paths.path(a, b, False)[1] == pytest.approx(200.0)  # straight without the finger
    assert paths.path(a, b, False, np.zeros((0, 2)))[1] == pytest.approx(200.0)
    assert paths.path(a, c + np.array([10.0, 0.0]), False, c[None])[1] == math.inf  # the end within 2r
    walled = c + np.array([[0.0, 30.0 * k] for k in range(-12, 13)])  # a wall of fingers
    assert paths.path(a, b, False, walled)[1] > 400.0
    with pytest.raises(ValueError, match=r"fingers must be a \(k, 2\) array"):
        paths.path(a, b, False, np.array([1.0, 2.0, 3.0]))


def test_a_detour_around_one_finger_that_meets_another_goes_around_both():
    """The part-only path meets one finger (A, 5 µm above the line a → b); the way round it
    below passes 17 µm from a second (B, under A, the two too close to pass between). The
    search is first run around A alone and must then add B: the path goes round above A, as
    long as Dijkstra's over every free segment with both fingers, clear of both, in either
    order of the fingers."""
    sq = PlanarObject.from_vertices([[0, 0], [20, 0], [20, 20], [0, 20]])
    paths = FingerPaths(sq, 10.0)
    a, b = np.array([-100.0, 300.0]), np.array([100.0, 300.0])
    A, B = np.array([0.0, 305.0]), np.array([0.0, 268.0])
    around_a, length_a = paths.path(a, b, False, A[None])
    assert path_clearance_to_fingers(around_a, B[None]) == pytest.approx(17.0)  # below A, into B
    path, length = paths.path(a, b, False, np.array([A, B]))
    assert length == pytest.approx(_dense_detour(paths, a, b, False, np.array([A, B])), rel=1e-9)
    assert length > length_a + 1.0
    assert path[:, 1].max() == pytest.approx(325.0)  # over the top of A
    assert path_clearance_to_fingers(path, np.array([A, B])) >= 20.0 - 1e-6
    assert polyline_length(path) == pytest.approx(length, rel=1e-12)
    assert paths.path(a, b, False, np.array([B, A]))[1] == length


@pytest.mark.parametrize("name", ["a", "c"])
def test_path_polylines_keep_the_rule_and_have_the_tabulated_length(models, name):
    model = models[name]
    rules = LatticeRules(model)
    part = Polygon(model.obj.vertices)
    floor = model.obj.rest_line()
    rng = np.random.default_rng(2)
    checked = 0
    for row in rng.choice(len(rules.park_points), 12, replace=False):
        for j in rng.choice(model.n_samples, 12, replace=False):
            for resting, table in ((False, rules.attach_cost_held), (True, rules.attach_cost_resting)):
                path, length = rules.paths.path(rules.park_points[row], model.centres[j], resting)
                assert length == pytest.approx(table[row, j], rel=1e-12) or (math.isinf(length)
                                                                              and math.isinf(table[row, j]))
                if not math.isfinite(length):
                    continue
                assert polyline_length(path) == pytest.approx(length, rel=1e-9)
                np.testing.assert_allclose(path[0], rules.park_points[row])
                np.testing.assert_allclose(path[-1], model.centres[j])
                line = LineString(path) if len(path) > 1 else Point(path[0])
                assert part.distance(line) >= model.params.finger_radius - 1e-6
                if resting:
                    assert path[:, 1].min() >= floor + model.params.finger_radius - 1e-6
                checked += 1
    assert checked > 100


def test_concave_parts_reach_into_corners_the_short_way():
    """Into the L's inner corner the path goes straight, not around the convex hull."""
    obj = PlanarObject.builtin("a")
    paths = FingerPaths(obj, R)
    v = obj.vertices  # the inner corner is vertex 3 (140, 120) before centring
    corner = v[3]
    a = corner + np.array([150.0, 150.0])
    b = corner + np.array([60.0, R])  # on the inner horizontal face's offset line
    path, length = paths.path(a, b, resting=False)
    assert length == pytest.approx(np.linalg.norm(a - b))
    assert len(path) == 2


def test_hook_mouth_opening_low_is_entered_above_the_substrate():
    obj = PlanarObject.from_vertices(HOOK)
    paths = FingerPaths(obj, R)
    twin = Twin(obj.vertices, R, obj.rest_line())
    inner_top_of_lower_bar = np.array([200.0, 70.0 + R]) - np.asarray(Polygon(HOOK).centroid.coords[0])
    home = np.array([0.0, 2 * obj.characteristic_length])
    got = paths.table(home[None], inner_top_of_lower_bar[None], True)[0]
    want = twin.lengths(home, inner_top_of_lower_bar[None], True)
    assert _compare(got, want) == 1
    path, _ = paths.path(home, inner_top_of_lower_bar, True)
    assert path[:, 1].min() >= obj.rest_line() + R - 1e-6


def test_a_start_breaking_the_rule_has_no_path():
    obj = PlanarObject.builtin("square120")
    paths = FingerPaths(obj, R)
    inside, near = np.zeros(2), np.array([60.0 + R / 2, 0.0])
    far = np.array([200.0, 0.0])
    assert np.isinf(paths.table(np.array([inside, near]), far[None], False)).all()
    assert paths.path(near, far, False)[1] == math.inf
    below = np.array([200.0, obj.rest_line() + R / 2])
    assert math.isinf(paths.table(below[None], far[None] + [0, 100], True)[0, 0])
    assert math.isfinite(paths.table(below[None], far[None] + [0, 100], False)[0, 0])


def test_arc_nodes_circumscribe_the_arcs():
    sq = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    nodes = arc_nodes(sq, 5.0, math.radians(10))
    assert len(nodes) == 4 * 9
    ring = LineString(np.vstack([nodes, nodes[:1]]))
    assert Polygon(sq).distance(ring) == pytest.approx(5.0, abs=1e-9)  # chords tangent to the arcs


def test_straight_when_the_segment_keeps_clear_and_around_otherwise():
    sq = PlanarObject.from_vertices([[0, 0], [100, 0], [100, 100], [0, 100]])
    paths = FingerPaths(sq, 10.0)
    a, b = np.array([-60.0, -65.0]), np.array([60.0, -65.0])
    assert paths.path(a, b, False)[1] == pytest.approx(120.0)
    # straight through is forbidden: around a quarter arc of radius 10 on the nearer side
    a, b = np.array([-80.0, 0.0]), np.array([80.0, 0.0])
    length = paths.path(a, b, False)[1]
    exact = _around_square(80.0, 50.0, 10.0)
    assert length == pytest.approx(exact, rel=2e-4)
    assert length >= exact - 1e-9


def _around_square(x: float, half: float, r: float) -> float:
    """Exact shortest path from (−x, 0) to (x, 0) around the centred square of half-side ``half``
    buffered by ``r``: a tangent to the top-left corner's arc, the arc up to the offset top
    edge, that edge, and the mirror image."""
    cx, cy = x - half, half  # from the start to the corner
    d = math.hypot(cx, cy)
    turn = math.atan2(cy, cx) + math.asin(r / d)  # direction of the tangent line, turned on the arc
    return 2 * math.sqrt(d * d - r * r) + 2 * r * turn + 2 * half


def test_detach_back_off_legality_matches_shapely(models):
    compared = 0
    for name in ("a", "c"):
        model = models[name]
        rules = LatticeRules(model)
        part = Polygon(model.obj.vertices)
        r = model.params.finger_radius
        floor = model.obj.rest_line()
        for j in range(model.n_samples):
            seg = LineString([model.centres[j], rules.park_points[j]])
            clear = part.distance(seg) >= r - 1e-6
            assert rules.detach_clear_held[j] == clear
            assert rules.detach_clear_resting[j] == (clear and rules.park_points[j, 1] >= floor + r - 1e-6
                                                    and model.centres[j, 1] >= floor + r - 1e-6)
            compared += 1
    blocked = ~rules.detach_clear_held & model.tables.admissible
    assert blocked.sum() == 2  # the comb's notch: backing off from either face meets the other
    for j in np.flatnonzero(blocked):
        assert not rules.detach3[:, :, j].any()
    assert compared == models["a"].n_samples + models["c"].n_samples


def test_path_clearance_to_fingers():
    path = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]])
    assert path_clearance_to_fingers(path, np.array([[50.0, 30.0], [130.0, 50.0]])) == pytest.approx(30.0)
    assert path_clearance_to_fingers(path, np.zeros((0, 2))) == math.inf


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


def test_finger_paths_reject_bad_input():
    obj = PlanarObject.builtin("b")
    with pytest.raises(ValueError, match="radius"):
        FingerPaths(obj, -1.0)
    with pytest.raises(ValueError, match="step"):
        FingerPaths(obj, R, step=1.0)
    with pytest.raises(TypeError, match="PlanarObject"):
        FingerPaths("b", R)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        FingerPaths(obj, R).path([np.nan, 0], [0, 300], False)


def test_a_blocked_resting_detach_is_illegal_everywhere(models):
    """From a resting start touching a notch face of the comb, neither planner detaches it, and
    the env's step kernel masks the detach like the rules."""
    from micromanip_env.envs.engine import LatticeEngine
    from micromanip_env.lattice import DETACH, LatticeState
    from planner import StableGraspPlanner, StableRotationPlanner

    model = models["c"]
    rules = LatticeRules(model)
    engine = LatticeEngine(rules)
    blocked = np.flatnonzero(~rules.detach_clear_resting & model.tables.accessible)
    clear = np.flatnonzero(rules.detach_clear_resting & model.tables.accessible)
    assert len(blocked) == 2 and len(clear) > 50
    checked = 0
    for j in [*blocked, clear[0]]:
        start = LatticeState(0, (int(j), None, None), (None, -1, -1), True, 0.0)
        want = rules.action_mask(start, 1.0)
        assert want[DETACH] == (j in clear)
        np.testing.assert_array_equal(_kernel_mask(engine, start), want)
        if j in blocked:
            goal = math.radians(90)
            # the part-only paths: the baseline prices every attach around the other fingers as
            # it relaxes it, minutes on the comb at full resolution (the detach rule is the same)
            plans = [StableRotationPlanner(model, heuristic=False, detours=False).plan(goal, start=start),
                     StableGraspPlanner(model, time_budget=300, detours=False).plan(goal, start=start)]
            assert plans[0].found == plans[1].found and plans[0].cost == pytest.approx(plans[1].cost)
            assert all(DETACH not in plan.actions for plan in plans)
        checked += 1
    assert checked == 3


def test_env_masks_leave_out_attaches_without_a_path(models):
    """A free finger parked where its path cannot reach a sample (an infinite attach cost) may not
    attach there: the env's step kernel masks those attaches like the rules, per finger, resting
    and held."""
    from micromanip_env.envs.engine import LatticeEngine
    from micromanip_env.lattice import LatticeState, attach_action

    compared = unreachable = differs = 0
    for name in ("a", "c"):
        model = models[name]
        rules = LatticeRules(model)
        engine = LatticeEngine(rules)
        l = rules.n_samples
        acc = np.flatnonzero(model.tables.accessible)
        pairs = np.argwhere(model.tables.stable2)
        starts = []
        for row in range(l):  # resting: finger 0 parked behind sample `row`, the others at home
            if np.isinf(rules.attach_cost_resting[row, acc]).any():
                starts.append(LatticeState(0, (None, None, None), (row, -1, -1), True, 0.0))
        for a, b in pairs[:: max(1, len(pairs) // 40)]:  # held: two contacts, finger 2 parked behind a sample
            for row in range(0, l, 7):
                if rules.separated[a, b] and np.isinf(rules.attach_cost_held[row][model.tables.stable3[a, b]]).any():
                    starts.append(LatticeState(0, (int(a), int(b), None), (None, None, row), False, 0.0))
        for start in starts:
            want = rules.action_mask(start, 1.0)
            np.testing.assert_array_equal(_kernel_mask(engine, start), want)
            # with every path feasible, more attaches would be allowed
            differs += not np.array_equal(_kernel_mask(engine, start, np.zeros_like(engine.attach_table)), want)
            f = 0 if start.resting else 2
            costs = engine.attach_table[1 if start.resting else 0, start.parks[f]]
            allowed = [j for j in range(l) if want[attach_action(f, j, l)]]
            assert all(np.isfinite(costs[allowed]))
            unreachable += int(np.isinf(costs).sum())
            compared += 1
    assert compared >= 20 and unreachable > 0 and differs >= 10, (compared, unreachable, differs)


def _kernel_mask(engine, start, attach_cost=None) -> np.ndarray:
    """The env step kernel's action mask of lattice state ``start`` (goal 1 rad), refreshed with
    ``engine``'s tables (``attach_cost`` in place of the engine's when given)."""
    from micromanip_env.envs import _step_kernels as kern
    from micromanip_env.envs.engine import OBS_SIZE

    st, fs = kernel_arrays(start, 1.0)
    mask = np.zeros(engine.n_actions, dtype=np.int8)
    obs = np.zeros(kern.OBS_GOAL + OBS_SIZE, dtype=np.float32)
    cost = engine.attach_cost if attach_cost is None else attach_cost
    kern.refresh(st, fs, engine.flags3, engine.flags2, engine.per_sample, cost, engine.near, engine.quality2,
                 engine.quality3,
                 engine.features, engine.scalars(4 * math.pi), mask, obs)
    return mask
