"""numba kernels against their numpy/scipy reference twins (tests/reference_model.py)."""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from numba import types
from numba.typed import Dict

from micromanip_env import HandParams, PlanarObject, _kernels
from micromanip_env.contact import admissible_contacts, contact_wrench_triangles, grasp_quality, resists

from reference_model import ref_admissible, ref_contains, ref_quality, ref_triangles
from strategies import random_polygon, star_polygons

P = HandParams()


def _triangles_on(obj, s, params=P):
    pts, nrm, _, _ = obj.contour_point(np.asarray(s, float))
    return contact_wrench_triangles(pts, nrm, params, obj.characteristic_length), pts, nrm


def _close(a, b, rel=1e-9):
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


def test_wrench_triangles_match_reference(rng):
    obj = PlanarObject.builtin("c")
    s = rng.uniform(0, obj.perimeter, 50)
    tri, pts, nrm = _triangles_on(obj, s)
    ref = ref_triangles(pts, nrm, P.mu, P.pull_off, P.max_push, obj.characteristic_length)
    np.testing.assert_allclose(tri, ref, rtol=1e-13, atol=1e-13)
    # the pull vertex points outward with magnitude f_po; the push edges have |f_t| = µ(f_n + f_po)
    np.testing.assert_allclose(tri[:, 0, :2], P.pull_off * nrm)


def test_kernel_matches_reference_on_ten_thousand_grasps():
    """≥ 10,000 random 2- and 3-finger grasps over the built-ins and random polygons."""
    rng = np.random.default_rng(2024)
    objects = [PlanarObject.builtin(n) for n in ("square120", "a", "b", "c")]
    objects += [PlanarObject.from_vertices(random_polygon(rng)) for _ in range(16)]
    checked = worst = 0.0
    verdicts = 0
    for obj in objects:
        for _ in range(500):
            k = int(rng.integers(2, 4))
            tri, _, _ = _triangles_on(obj, rng.uniform(0, obj.perimeter, k))
            q_kernel = grasp_quality(tri)
            q_ref = ref_quality(tri)
            assert _close(q_kernel, q_ref), (obj.name, q_kernel, q_ref)
            worst = max(worst, abs(q_kernel - q_ref) / max(1.0, abs(q_ref)))
            verdicts += (q_kernel >= P.hold_wrench) == (q_ref >= P.hold_wrench)
            checked += 1
    assert checked >= 10_000
    assert verdicts == checked
    assert worst < 1e-9


def test_batch_quality_matches_single_calls(models):
    m = models["b"]
    rng = np.random.default_rng(7)
    grasps = np.stack([rng.choice(m.n_samples, 3, replace=False) for _ in range(300)]).astype(np.int64)
    grasps[:150, 1] = -1
    batch = _kernels.batch_quality(m.triangles, grasps)
    single = [m.grasp_quality(tuple(None if j < 0 else int(j) for j in g)) for g in grasps]
    np.testing.assert_array_equal(batch, single)


@st.composite
def grasps_on_polygons(draw):
    vertices = draw(star_polygons())
    obj = PlanarObject.from_vertices(vertices)
    k = draw(st.integers(2, 3))
    kind = draw(st.sampled_from(["random", "coincident", "same-edge", "near-vertex"]))
    if kind == "random":
        s = draw(st.lists(st.floats(0, obj.perimeter, exclude_max=True), min_size=k, max_size=k))
    elif kind == "coincident":
        s0 = draw(st.floats(0, obj.perimeter, exclude_max=True))
        s = [s0] * k
    else:  # on one edge: collinear contact points, or just past its start vertex
        e = draw(st.integers(0, obj.n_vertices - 1))
        start = float(np.concatenate([[0], np.cumsum(obj.edge_lengths)])[e])
        if kind == "same-edge":
            s = [start + f * obj.edge_lengths[e] for f in
                 draw(st.lists(st.floats(0.05, 0.95), min_size=k, max_size=k))]
        else:
            s = [start + draw(st.floats(1e-6, 1.0)) for _ in range(k)]
    mu = draw(st.sampled_from([0.0, 0.05, 0.3, 1.0]))
    f_po = draw(st.sampled_from([0.0, 0.2, 1.0, 3.0]))
    params = HandParams(mu=mu, pull_off=f_po)
    return obj, np.array(s), params


@given(grasps_on_polygons())
def test_quality_and_verdict_agree_including_degenerate_grasps(case):
    obj, s, params = case
    tri, _, _ = _triangles_on(obj, s, params)
    q_kernel = grasp_quality(tri)
    q_ref = ref_quality(tri)
    assert _close(q_kernel, q_ref), (q_kernel, q_ref)
    assert (q_kernel >= params.hold_wrench) == (q_ref >= params.hold_wrench)


@given(grasps_on_polygons(), st.integers(0, 2**32 - 1))
def test_membership_agrees_with_linear_programming(case, seed):
    obj, s, params = case
    tri, _, _ = _triangles_on(obj, s, params)
    # flat or empty-interior sets are left out: membership is only used on stable grasps
    assume(ref_quality(tri) > 1e-6)
    rng = np.random.default_rng(seed)
    scale = np.abs(tri).max()
    compared = 0
    for x in rng.normal(0, 0.5 * scale, (8, 3)):
        margin = _kernels._directions_test(tri, np.arange(len(tri)), len(tri), x, False)
        if abs(margin) < 1e-6 * scale:
            continue  # too close to the boundary for the LP's tolerance
        assert bool(_kernels.contains(tri, x)) == ref_contains(tri, x)
        compared += 1
    assert compared >= 4  # points near the boundary are rare


def test_membership_of_origin_matches_quality_sign(models):
    m = models["a"]
    rng = np.random.default_rng(3)
    for _ in range(300):
        ids = rng.choice(m.n_samples, 3, replace=False)
        tri = m.triangles[ids]
        q = grasp_quality(tri)
        if abs(q) > 1e-9:
            assert resists(tri, np.zeros(3)) == (q > 0)


def test_quality_of_fewer_than_two_contacts_is_minus_infinity(models):
    m = models["b"]
    assert grasp_quality(m.triangles[:1]) == -np.inf
    assert m.grasp_quality((3, None, None)) == -np.inf


def _ref_admissible_samples(obj, smp, params) -> list[bool]:
    """:func:`ref_admissible` of every sample of ``smp``."""
    return [ref_admissible(obj.vertices, smp.points[j], smp.normals[j], smp.edges[j],
                           params.finger_radius, params.clearance, params.vertex_margin) for j in range(len(smp.edges))]


@pytest.mark.parametrize("name", ["square120", "b", "c"])
def test_admissibility_matches_shapely_reference(models, name):
    m = models[name]
    obj, smp, p = m.obj, m.samples, m.params
    mine = admissible_contacts(obj, smp.points, smp.normals, smp.edges, p)
    ref = _ref_admissible_samples(obj, smp, p)
    np.testing.assert_array_equal(mine, ref)
    assert 0 < mine.sum() < m.n_samples  # corners exclude some samples


@given(star_polygons(), st.integers(12, 60))
def test_admissibility_on_random_polygons(vertices, n):
    obj = PlanarObject.from_vertices(vertices)
    smp = obj.samples(n)
    mine = admissible_contacts(obj, smp.points, smp.normals, smp.edges, P)
    ref = _ref_admissible_samples(obj, smp, P)
    np.testing.assert_array_equal(mine, ref)


# -- call_compiled: the entry point of the overload the arguments' types choose -----------------
class _Record(NamedTuple):
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    e: np.ndarray
    f: np.ndarray
    g: np.ndarray
    h: np.ndarray  # eight fields: its layout is kept by id
    scale: float


@numba.njit
def _weighted(rec, extra):
    return rec.scale * (rec.a.sum() + rec.h.sum()) + extra


@numba.njit
def _total(values):
    return values.sum()


def _record(dtype=np.float64, scale=2.0):
    fields = [np.arange(4, dtype=dtype) + k for k in range(8)]
    return _Record(*fields, scale)


def test_call_compiled_agrees_with_the_dispatcher_for_every_layout():
    """Each layout of the arguments gets its own overload: float32 fields, an int scale, a
    read-only field and a typed dict argument each give the dispatcher's answer, and a record
    whose arrays changed in place is read afresh."""
    rec = _record()
    assert _kernels.call_compiled(_weighted, rec, 1.0) == _weighted(rec, 1.0) == 2.0 * (6 + 34) + 1.0
    assert _kernels.call_compiled(_weighted, rec, 1.0) == 81.0  # now through the entry point
    assert any(key[0] is _weighted for key in _kernels._ENTRIES)
    rec.a[:] = 10.0  # same record, new values
    assert _kernels.call_compiled(_weighted, rec, 1.0) == 2.0 * (40 + 34) + 1.0
    small = _record(np.float32)
    assert _kernels.call_compiled(_weighted, small, 1.0) == pytest.approx(_weighted(small, 1.0))
    assert _kernels.call_compiled(_weighted, rec, 3) == _weighted(rec, 3)  # an int: another overload
    frozen = _record()
    frozen.h.flags.writeable = False
    assert _kernels.call_compiled(_weighted, frozen, 0.5) == _weighted(frozen, 0.5)
    layouts = {key[1] for key in _kernels._ENTRIES if key[0] is _weighted}
    assert len(layouts) == 4  # float64, float32, int extra, read-only h
    assert _kernels.call_compiled(_weighted, rec, True) == _weighted(rec, True)  # a bool is not an int
    assert len({key[1] for key in _kernels._ENTRIES if key[0] is _weighted}) == 5
    for _ in range(6):  # fresh records: the last few kept per argument position
        fresh = _record(scale=1.0)
        assert _kernels.call_compiled(_weighted, fresh, 0.0) == 40.0
    kept = _kernels._LAST[(_weighted, 0)]
    assert len(kept) == _kernels._KEPT_PER_POSITION and kept[id(fresh)][0] is fresh
    native, swapped = np.arange(4.0), np.arange(4, dtype=">f8")
    assert _kernels.call_compiled(_total, native) == 6.0
    with pytest.raises(numba.core.errors.NumbaError):  # another byte order: refused, as the dispatcher does
        _total(swapped)
    with pytest.raises(numba.core.errors.NumbaError):  # not read through the native binding
        _kernels.call_compiled(_total, swapped)

    assert len({_weighted.typeof_pyval(r) for r in (rec, small, frozen)}) == 3


def test_call_compiled_reads_typed_containers_by_their_type():
    @numba.njit
    def total(d):
        s = 0.0
        for v in d.values():
            s += v
        return s

    floats = Dict.empty(key_type=types.int64, value_type=types.float64)
    floats[1] = 2.5
    ints = Dict.empty(key_type=types.int64, value_type=types.int64)
    ints[1] = 7
    assert _kernels.call_compiled(total, floats) == _kernels.call_compiled(total, floats) == 2.5
    assert _kernels.call_compiled(total, ints) == _kernels.call_compiled(total, ints) == 7.0
