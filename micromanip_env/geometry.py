"""Planar micro-parts: validation, built-in shapes, loading from files, contour sampling.

Every object lives in its **object frame**: origin at the centroid, vertices counter-clockwise.
The contour is parametrised by arc length ``s ∈ [0, L)`` from vertex 0.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

__all__ = [
    "AUTO_SAMPLE_SPACING",
    "BUILTIN_OBJECTS",
    "MAX_AUTO_SAMPLES",
    "ContourSamples",
    "PlanarObject",
    "SampleCountWarning",
    "rotation_matrix",
]

#: Contour length per sample of the automatic sample count, µm.
AUTO_SAMPLE_SPACING = 14.0
#: Largest automatic sample count: the 3-finger tables grow as ``l³`` (300 samples: 27 M grasps,
#: minutes of precompute); pass ``n_samples`` (or ``default_samples``) to go beyond it.
MAX_AUTO_SAMPLES = 300


class SampleCountWarning(UserWarning):
    """The automatic contour sample count of a part was capped."""

#: Built-in objects (µm, CCW, each resting on its edge from vertex 0 to vertex 1) and their
#: default sample counts.
BUILTIN_OBJECTS: dict[str, tuple[tuple[tuple[float, float], ...], int]] = {
    "square120": (((0, 0), (120, 0), (120, 120), (0, 120)), 48),
    "a": (((0, 0), (400, 0), (400, 120), (140, 120), (140, 320), (0, 320)), 148),
    "b": (((0, 0), (300, 0), (300, 150), (150, 280), (0, 150)), 72),
    "c": (
        (
            (0, 0), (360, 0), (360, 100), (260, 100), (260, 220), (360, 220),
            (360, 320), (0, 320), (0, 200), (100, 160), (0, 120),
        ),
        172,
    ),
}


def rotation_matrix(theta: float) -> np.ndarray:
    """2×2 matrix of a counter-clockwise rotation by ``theta`` rad (about the object origin)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


class ContourSamples(NamedTuple):
    """The ``l`` contour samples ``s_j = (j + 1/2)·L/l`` of an object, in the object frame."""

    s: np.ndarray  # (l,) arc length, µm
    points: np.ndarray  # (l, 2) µm
    normals: np.ndarray  # (l, 2) outward unit normals
    tangents: np.ndarray  # (l, 2) unit tangents (direction of increasing s)
    edges: np.ndarray  # (l,) int64 edge index (edge e goes from vertex e to vertex e+1)
    ds: float  # spacing L/l, µm


def _as_vertex_array(vertices: object) -> np.ndarray:
    try:
        arr = np.asarray(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"vertices must be a list of [x, y] pairs of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"vertices must have shape (n, 2), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0][0]
        raise ValueError(f"vertex {bad} has a non-finite coordinate: {arr[bad].tolist()}")
    if len(arr) >= 2 and np.allclose(arr[0], arr[-1]):
        arr = arr[:-1]  # an explicitly closed ring
    if len(arr) < 3:
        raise ValueError(f"a polygon needs at least 3 vertices, got {len(arr)}")
    return arr


def _auto_samples(perimeter: float, name: str) -> int:
    """One sample per :data:`AUTO_SAMPLE_SPACING` µm of contour, at least 16, at most
    :data:`MAX_AUTO_SAMPLES` (with a :class:`SampleCountWarning` saying why)."""
    wanted = max(16, round(perimeter / AUTO_SAMPLE_SPACING))
    if wanted <= MAX_AUTO_SAMPLES:
        return wanted
    warnings.warn(
        f"part {name!r}: contour of {perimeter:.0f} µm would get {wanted} samples (one per "
        f"{AUTO_SAMPLE_SPACING:g} µm); capped at {MAX_AUTO_SAMPLES}, since the 3-finger stability table "
        f"grows as l³. Check the units (µm); pass n_samples (or default_samples) to use more.",
        SampleCountWarning, stacklevel=3,
    )
    return MAX_AUTO_SAMPLES


def _validate_ring(arr: np.ndarray) -> None:
    edge_len = np.linalg.norm(np.roll(arr, -1, axis=0) - arr, axis=1)
    if np.any(edge_len <= 1e-9 * max(1.0, float(np.abs(arr).max()))):
        i = int(np.argmin(edge_len))
        raise ValueError(
            f"vertices {i} and {(i + 1) % len(arr)} coincide at ({arr[i][0]:g}, {arr[i][1]:g})"
        )
    extent = max(1.0, float(np.ptp(arr, axis=0).max()))
    if np.linalg.svd(arr - arr.mean(axis=0), compute_uv=False)[-1] <= 1e-9 * extent:
        raise ValueError("polygon has zero area (its vertices are collinear)")
    poly = Polygon(arr)
    if not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        where = ""
        if "[" in reason:
            coords = reason[reason.index("[") + 1 : reason.index("]")].split()
            where = f" near ({float(coords[0]):g}, {float(coords[1]):g})"
            reason = reason[: reason.index("[")]
        if "intersection" in reason.lower():
            raise ValueError(f"polygon self-intersects{where}")
        raise ValueError(f"invalid polygon: {reason}{where}")
    if abs(poly.area) <= 1e-12 * extent**2:
        raise ValueError("polygon has zero area")


@dataclass(frozen=True, eq=False)
class PlanarObject:
    """A planar micro-part: a simple polygon in its object frame (centroid origin, CCW).

    Build one with :meth:`builtin`, :meth:`from_vertices` or :meth:`from_file`.

    :param name: a label, used in cache keys, figures and dataset names.
    :param vertices: ``(n, 2)`` vertices in µm, object frame, counter-clockwise.
    :param origin: the centroid in the coordinates the vertices were given in, µm.
    :param default_samples: the sample count used when none is given.
    """

    name: str
    vertices: np.ndarray
    origin: np.ndarray
    default_samples: int = 72

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_vertices(
        cls, vertices: Sequence[Sequence[float]] | np.ndarray, name: str = "custom",
        default_samples: int | None = None,
    ) -> PlanarObject:
        """Validate a vertex list (µm) and move it to the object frame.

        The polygon must be simple (no self-intersection), have ≥ 3 distinct vertices, a
        non-zero area and finite coordinates. A clockwise list is reversed, keeping vertex 0
        first, so the object still rests on the edge that starts at vertex 0.
        """
        arr = _as_vertex_array(vertices)
        _validate_ring(arr)
        # signed area (shoelace): negative means clockwise
        x, y = arr[:, 0], arr[:, 1]
        signed = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if signed < 0:
            arr = np.vstack([arr[:1], arr[:0:-1]])
        centroid = np.array(Polygon(arr).centroid.coords[0])
        local = arr - centroid
        if default_samples is None:
            perimeter = float(np.sum(np.linalg.norm(np.roll(local, -1, 0) - local, axis=1)))
            default_samples = _auto_samples(perimeter, str(name))
        if not isinstance(default_samples, int) or default_samples < 8:
            raise ValueError(f"default_samples must be an integer ≥ 8, got {default_samples}")
        local.setflags(write=False)
        centroid.setflags(write=False)
        return cls(str(name), local, centroid, default_samples)

    @classmethod
    def from_polygon(cls, polygon: Polygon, name: str = "custom") -> PlanarObject:
        """From a shapely ``Polygon`` (µm); polygons with holes are rejected."""
        if not isinstance(polygon, Polygon):
            raise TypeError(f"expected a shapely Polygon, got {type(polygon).__name__}")
        if polygon.is_empty:
            raise ValueError("polygon is empty")
        if len(polygon.interiors) > 0:
            raise ValueError(
                f"polygon has {len(polygon.interiors)} hole(s); only simple polygons without holes are supported"
            )
        return cls.from_vertices(np.asarray(polygon.exterior.coords), name=name)

    @classmethod
    def builtin(cls, name: str) -> PlanarObject:
        """One of the built-in objects: ``square120``, ``a`` (L), ``b`` (house), ``c`` (comb)."""
        if name not in BUILTIN_OBJECTS:
            raise ValueError(f"unknown built-in object {name!r}; known: {sorted(BUILTIN_OBJECTS)}")
        verts, samples = BUILTIN_OBJECTS[name]
        return cls.from_vertices(verts, name=name, default_samples=samples)

    @classmethod
    def from_spec(cls, spec: str) -> PlanarObject:
        """A built-in object by its name, or a part loaded from the path (with its suffix) of a
        YAML/JSON vertex list or a DXF drawing (:meth:`from_file`); ``ValueError`` otherwise."""
        if spec in BUILTIN_OBJECTS:
            return cls.builtin(spec)
        if Path(spec).suffix:
            return cls.from_file(spec)
        raise ValueError(f"unknown object {spec!r}: use a built-in {sorted(BUILTIN_OBJECTS)} or a file path")

    @classmethod
    def from_file(cls, path: str | Path, name: str | None = None) -> PlanarObject:
        """Load a part from a YAML/JSON vertex list or a DXF drawing (closed LWPOLYLINE).

        YAML/JSON: either a list of ``[x, y]`` pairs or a mapping with ``vertices`` (and
        optionally ``name``, ``n_samples``). DXF: the single closed LWPOLYLINE of the model
        space; arcs (bulges) are flattened to 0.5 µm chord error. Coordinates in µm.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"object file not found: {path}")
        suffix = path.suffix.lower()
        samples = None
        if suffix in (".yaml", ".yml", ".json"):
            text = path.read_text()
            try:
                if suffix == ".json":
                    data = json.loads(text)
                else:
                    import yaml

                    data = yaml.safe_load(text)
            except Exception as exc:
                raise ValueError(f"cannot parse {path}: {exc}") from None
            if isinstance(data, dict):
                unknown = sorted(set(data) - {"vertices", "name", "n_samples"})
                if unknown:
                    raise ValueError(
                        f"{path}: unknown key(s) {unknown}; known: ['name', 'n_samples', 'vertices']"
                    )
                if "vertices" not in data:
                    raise ValueError(f"{path}: mapping has no 'vertices' key")
                name = name or data.get("name")
                samples = data.get("n_samples")
                data = data["vertices"]
            verts = data
        elif suffix == ".dxf":
            verts = _read_dxf(path)
        else:
            raise ValueError(f"unsupported object file type {suffix!r}; use .yaml, .yml, .json or .dxf")
        try:
            return cls.from_vertices(verts, name=name or path.stem, default_samples=samples)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    # -- derived geometry ----------------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def polygon(self) -> Polygon:
        poly = Polygon(self.vertices)
        shapely.prepare(poly)
        return poly

    @property
    def edge_vectors(self) -> np.ndarray:
        return np.roll(self.vertices, -1, axis=0) - self.vertices

    @property
    def edge_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.edge_vectors, axis=1)

    @property
    def perimeter(self) -> float:
        return float(self.edge_lengths.sum())

    @property
    def characteristic_length(self) -> float:
        """``ρ``: largest distance from the centroid to the contour, µm (reached at a vertex)."""
        return float(np.linalg.norm(self.vertices, axis=1).max())

    @property
    def extent(self) -> float:
        """Largest side of the part's axis-aligned bounding box in its object frame, µm."""
        return float(np.ptp(self.vertices, axis=0).max())

    @property
    def area(self) -> float:
        return float(Polygon(self.vertices).area)

    def contour_point(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Point, outward normal, tangent and edge index at arc length(s) ``s`` (wrapped mod L)."""
        s_arr = np.mod(np.atleast_1d(np.asarray(s, dtype=float)), self.perimeter)
        cum = np.concatenate([[0.0], np.cumsum(self.edge_lengths)])
        edges = np.clip(np.searchsorted(cum, s_arr, side="right") - 1, 0, self.n_vertices - 1)
        tangents = self.edge_vectors[edges] / self.edge_lengths[edges, None]
        points = self.vertices[edges] + (s_arr - cum[edges])[:, None] * tangents
        normals = np.stack([tangents[:, 1], -tangents[:, 0]], axis=1)
        return points, normals, tangents, edges.astype(np.int64)

    def samples(self, n_samples: int) -> ContourSamples:
        """The contour samples ``s_j = (j + 1/2)·L/l``, ``j = 0 … l−1``."""
        if not isinstance(n_samples, int | np.integer) or isinstance(n_samples, bool):
            raise TypeError(f"n_samples must be an integer, got {type(n_samples).__name__}")
        if n_samples < 8:
            raise ValueError(f"n_samples must be ≥ 8, got {n_samples}")
        ds = self.perimeter / n_samples
        s = (np.arange(n_samples) + 0.5) * ds
        points, normals, tangents, edges = self.contour_point(s)
        return ContourSamples(s, points, normals, tangents, edges, ds)

    def convex_hull(self) -> Polygon:
        return Polygon(self.vertices).convex_hull

    def rest_line(self) -> float:
        """y of the substrate line while the object rests at ``θ = 0`` (its lowest point), µm."""
        return float(self.vertices[:, 1].min())

    def resting_contact_centre(self, band: float) -> np.ndarray:
        """Centre of the object–substrate contact: midway between the leftmost and rightmost
        points of the contour lying within ``band`` of the substrate line."""
        y0 = self.rest_line()
        ring = LineString(np.vstack([self.vertices, self.vertices[:1]]))
        strip = shapely.box(
            self.vertices[:, 0].min() - 1.0, y0 - 1.0, self.vertices[:, 0].max() + 1.0, y0 + band
        )
        low = ring.intersection(strip)
        xs = shapely.get_coordinates(low)[:, 0] if not low.is_empty else self.vertices[:, 0]
        return np.array([0.5 * (xs.min() + xs.max()), y0])

    def __repr__(self) -> str:
        return (
            f"PlanarObject({self.name!r}, {self.n_vertices} vertices, "
            f"L={self.perimeter:.1f} µm, ρ={self.characteristic_length:.1f} µm)"
        )

    def fingerprint(self) -> list[list[float]]:
        """Vertices rounded to 1e-9 µm, for cache keys."""
        return np.round(self.vertices, 9).tolist()


def _read_dxf(path: Path) -> np.ndarray:
    from .extras import missing_extra_message

    try:
        import ezdxf
        from ezdxf import path as dxf_path
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError(f"reading DXF files {missing_extra_message('ezdxf')}") from None
    try:
        doc = ezdxf.readfile(str(path))
    except (OSError, ezdxf.DXFStructureError) as exc:
        raise ValueError(f"cannot read DXF file {path}: {exc}") from None
    polylines = [e for e in doc.modelspace().query("LWPOLYLINE") if e.closed]
    if len(polylines) != 1:
        raise ValueError(
            f"{path}: expected exactly one closed LWPOLYLINE in the model space, found {len(polylines)}"
        )
    pl = polylines[0]
    if any(abs(b) > 0 for (b,) in pl.get_points("b")):
        pts = [(v.x, v.y) for v in dxf_path.make_path(pl).flattening(0.5)]
    else:
        pts = [(x, y) for x, y in pl.get_points("xy")]
    return np.asarray(pts, dtype=float)
