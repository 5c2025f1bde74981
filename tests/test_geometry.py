"""Objects: built-ins, validation, loading from YAML/JSON/DXF, contour sampling."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon

from micromanip_env import BUILTIN_OBJECTS, PlanarObject
from micromanip_env.geometry import rotation_matrix

from reference_model import cross2
from strategies import star_polygons


@pytest.mark.parametrize("name", sorted(BUILTIN_OBJECTS))
def test_builtin_vertices_are_design_values_in_centroid_frame(name):
    obj = PlanarObject.builtin(name)
    given_vertices = np.array(BUILTIN_OBJECTS[name][0], float)
    np.testing.assert_allclose(obj.vertices + obj.origin, given_vertices, atol=1e-9)
    np.testing.assert_allclose(Polygon(obj.vertices).centroid.coords[0], (0, 0), atol=1e-9)
    assert Polygon(obj.vertices).exterior.is_ccw
    # rests on the edge from vertex 0 to vertex 1: both on the lowest line
    assert obj.vertices[0, 1] == pytest.approx(obj.rest_line())
    assert obj.vertices[1, 1] == pytest.approx(obj.rest_line())


def test_builtin_default_samples_and_perimeter():
    assert PlanarObject.builtin("a").default_samples == 148
    assert PlanarObject.builtin("b").default_samples == 72
    assert PlanarObject.builtin("c").default_samples == 172
    b = PlanarObject.builtin("b")
    assert b.perimeter == pytest.approx(300 + 150 + 2 * np.hypot(150, 130) + 150)
    assert b.characteristic_length == pytest.approx(np.linalg.norm(b.vertices, axis=1).max())


def test_unknown_builtin_lists_known():
    with pytest.raises(ValueError, match=r"unknown built-in object 'z'.*'b'"):
        PlanarObject.builtin("z")


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        ([[0, 0], [1, 0]], "at least 3 vertices"),
        ([[0, 0], [100, 0], [200, 0]], "zero area"),
        ([[0, 0], [100, 100], [100, 0], [0, 100]], r"self-intersects near \(50, 50\)"),
        ([[0, 0], [100, 0], [np.nan, 50]], "non-finite"),
        ([[0, 0], [100, 0], [np.inf, 50]], "non-finite"),
        ([[0, 0], [100, 0], [100, 0], [0, 100]], "coincide"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], r"shape \(n, 2\)"),
        ("abc", "list of"),
    ],
)
def test_invalid_polygons_are_rejected_with_the_defect_named(vertices, message):
    with pytest.raises(ValueError, match=message):
        PlanarObject.from_vertices(vertices)


def test_polygon_with_hole_is_rejected():
    outer = [(0, 0), (300, 0), (300, 300), (0, 300)]
    hole = [(100, 100), (200, 100), (200, 200), (100, 200)]
    with pytest.raises(ValueError, match="hole"):
        PlanarObject.from_polygon(Polygon(outer, [hole]))


def test_clockwise_input_is_reversed_keeping_vertex_zero():
    cw = [(0, 0), (0, 100), (200, 100), (200, 0)]
    obj = PlanarObject.from_vertices(cw)
    assert Polygon(obj.vertices).exterior.is_ccw
    np.testing.assert_allclose(obj.vertices[0] + obj.origin, (0, 0))
    np.testing.assert_allclose(obj.vertices[1] + obj.origin, (200, 0))


def test_closed_ring_input_drops_the_repeated_vertex():
    ring = [(0, 0), (100, 0), (0, 100), (0, 0)]
    assert PlanarObject.from_vertices(ring).n_vertices == 3


def test_from_yaml_json_and_errors(tmp_path):
    verts = BUILTIN_OBJECTS["b"][0]
    (tmp_path / "b.json").write_text(json.dumps([list(v) for v in verts]))
    (tmp_path / "b.yaml").write_text("name: house\nn_samples: 40\nvertices:\n" +
                                     "".join(f"  - [{x}, {y}]\n" for x, y in verts))
    a = PlanarObject.from_file(tmp_path / "b.json")
    b = PlanarObject.from_file(tmp_path / "b.yaml")
    np.testing.assert_allclose(a.vertices, PlanarObject.builtin("b").vertices)
    assert b.name == "house" and b.default_samples == 40
    (tmp_path / "bad.yaml").write_text("vertices: [[0, 0], [1, 1], [1, 0], [0, 1]]\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: polygon self-intersects"):
        PlanarObject.from_file(tmp_path / "bad.yaml")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(ValueError, match="cannot parse"):
        PlanarObject.from_file(tmp_path / "junk.json")
    (tmp_path / "extra.yaml").write_text("vertices: [[0, 0], [1, 0], [0, 1]]\ncolour: red\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['colour'\]"):
        PlanarObject.from_file(tmp_path / "extra.yaml")
    with pytest.raises(ValueError, match="unsupported object file type"):
        PlanarObject.from_file(_touch(tmp_path / "part.step"))
    with pytest.raises(FileNotFoundError):
        PlanarObject.from_file(tmp_path / "missing.yaml")


def _touch(path):
    path.write_text("")
    return path


def test_from_dxf_lwpolyline_with_and_without_arcs(tmp_path):
    ezdxf = pytest.importorskip("ezdxf")
    doc = ezdxf.new()
    doc.modelspace().add_lwpolyline(BUILTIN_OBJECTS["c"][0], close=True)
    doc.saveas(tmp_path / "c.dxf")
    c = PlanarObject.from_file(tmp_path / "c.dxf")
    np.testing.assert_allclose(c.vertices, PlanarObject.builtin("c").vertices, atol=1e-9)
    # a rounded part: one edge is a half-circle arc (bulge 1), flattened to a fine polygon
    doc = ezdxf.new()
    doc.modelspace().add_lwpolyline([(0, 0, 0, 0, 0), (200, 0, 0, 0, 1), (200, 100, 0, 0, 0), (0, 100)],
                                    format="xyseb", close=True)
    doc.saveas(tmp_path / "round.dxf")
    rounded = PlanarObject.from_file(tmp_path / "round.dxf")
    assert rounded.n_vertices > 8
    assert rounded.area == pytest.approx(200 * 100 + np.pi * 50**2 / 2, rel=1e-2)
    # two closed polylines (e.g. an outline and a hole) are ambiguous
    doc.modelspace().add_lwpolyline([(10, 10), (20, 10), (20, 20)], close=True)
    doc.saveas(tmp_path / "two.dxf")
    with pytest.raises(ValueError, match="exactly one closed LWPOLYLINE"):
        PlanarObject.from_file(tmp_path / "two.dxf")
    (tmp_path / "corrupt.dxf").write_text("0\nSECTION\n2\nENTITIES\nthis is not dxf")
    with pytest.raises(ValueError, match=r"corrupt\.dxf"):
        PlanarObject.from_file(tmp_path / "corrupt.dxf")


@pytest.mark.parametrize("bad", [0, 7, -3])
def test_sample_count_range(bad):
    with pytest.raises(ValueError, match="n_samples must be ≥ 8"):
        PlanarObject.builtin("b").samples(bad)
    with pytest.raises(TypeError):
        PlanarObject.builtin("b").samples(12.5)


@given(star_polygons(), st.integers(8, 200))
def test_samples_are_on_the_contour_with_outward_normals(vertices, n):
    obj = PlanarObject.from_vertices(vertices)
    smp = obj.samples(n)
    np.testing.assert_allclose(smp.s, (np.arange(n) + 0.5) * obj.perimeter / n)
    poly = Polygon(obj.vertices)
    assert all(poly.exterior.distance(Point(p)) < 1e-7 for p in smp.points)
    np.testing.assert_allclose(np.linalg.norm(smp.normals, axis=1), 1.0)
    np.testing.assert_allclose(np.sum(smp.normals * smp.tangents, axis=1), 0.0, atol=1e-12)
    # a step along the outward normal leaves the polygon, a step inward enters it (away from
    # the other edges)
    edges = [LineString([obj.vertices[e], obj.vertices[(e + 1) % obj.n_vertices]]) for e in range(obj.n_vertices)]
    for p, nrm, e in zip(smp.points, smp.normals, smp.edges, strict=True):
        if min(seg.distance(Point(p)) for i, seg in enumerate(edges) if i != e) > 1.0:
            assert not poly.contains(Point(p + 0.5 * nrm))
            assert poly.contains(Point(p - 0.5 * nrm))
    # the sample's edge contains the sample
    starts = obj.vertices[smp.edges]
    cross = cross2(smp.tangents, smp.points - starts)
    np.testing.assert_allclose(cross, 0.0, atol=1e-7)


def test_rotation_matrix_is_counter_clockwise_radians():
    np.testing.assert_allclose(rotation_matrix(np.pi / 2) @ [1, 0], [0, 1], atol=1e-15)
