"""The procedural part generator: valid simple polygons of every family at 100–500 µm, splits
disjoint by construction, determinism, the check (pick-up, stable hold, plans from rest) and its
verdict cache; the shape encoding."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st
from shapely.geometry import Polygon

from micromanip_env.envs.shape_encoding import shape_bounds, shape_encoding, shape_size
from micromanip_env.geometry import PlanarObject
from micromanip_env.params import HandParams
from micromanip_env.parts import (
    EXTENT_BIN,
    EXTENT_RANGE,
    FAMILIES,
    MIN_EDGE,
    PART_SAMPLES,
    PartGenerator,
    check_part,
    family_vertices,
)
from micromanip_env.tables import cache_dir

splits = st.sampled_from(["train", "test"])


def _extent_bin(part: PlanarObject) -> int:
    return int((part.extent - EXTENT_RANGE[0]) // EXTENT_BIN)


@given(split=splits, seed=st.integers(0, 2**20), index=st.integers(0, 2**31 - 1))
def test_candidates_are_valid_parts_of_their_split(split: str, seed: int, index: int) -> None:
    gen = PartGenerator(split, seed, check=False)
    part = gen.part(index)
    poly = Polygon(part.vertices)
    assert poly.is_valid and poly.exterior.is_simple and poly.exterior.is_ccw
    assert 3 <= part.n_vertices <= 32
    assert EXTENT_RANGE[0] <= part.extent <= EXTENT_RANGE[1]
    assert _extent_bin(part) % 2 == (0 if split == "train" else 1)  # the splits' bins alternate
    edges = np.linalg.norm(np.roll(part.vertices, -1, 0) - part.vertices, axis=1)
    assert edges.min() >= MIN_EDGE
    family = part.name.rsplit("-", 1)[1]
    assert family in FAMILIES and part.name == f"{split}-{seed}-{index:06d}-{family}"
    # it rests on a convex-hull edge starting at vertex 0: two vertices or more on the lowest line
    low = part.vertices[:, 1].min()
    assert part.vertices[0, 1] == pytest.approx(low, abs=1e-9)
    assert np.sum(np.abs(part.vertices[:, 1] - low) <= 1e-9) >= 2
    assert part.default_samples == PART_SAMPLES
    again = PartGenerator(split, seed, check=False).part(index)
    np.testing.assert_array_equal(part.vertices, again.vertices)


@given(seed=st.integers(0, 2**20), index=st.integers(0, 2**31 - 1))
def test_train_and_test_never_share_a_part(seed: int, index: int) -> None:
    train = PartGenerator("train", seed, check=False).part(index)
    test = PartGenerator("test", seed, check=False).part(index)
    assert _extent_bin(train) != _extent_bin(test)
    assert abs(train.extent - test.extent) > 0


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_is_simple_at_both_ends_of_the_size_range(family: str) -> None:
    rng = np.random.default_rng(3)
    checked = 0
    for extent in (100.0, 499.0):
        for _ in range(40):
            verts = family_vertices(family, rng, extent)
            part = PlanarObject.from_vertices(verts, name=family)  # validates: simple, non-degenerate
            assert part.extent == pytest.approx(extent)
            assert shapely.is_valid(Polygon(part.vertices))
            checked += 1
    assert checked == 80


def test_the_stream_draws_every_family_with_3_to_16_plus_vertices() -> None:
    gen = PartGenerator("train", 0, check=False)
    parts = gen.parts(400)
    families = {p.name.rsplit("-", 1)[1] for p in parts}
    assert families == set(FAMILIES)
    counts = [p.n_vertices for p in parts]
    assert min(counts) <= 4 and max(counts) >= 16
    assert len({p.name for p in parts}) == 400
    rng = np.random.default_rng(1)
    sizes = {len(family_vertices("polygon", rng, 200.0)) for _ in range(300)}
    assert min(sizes) == 3 and max(sizes) >= 12


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="split must be one of"):
        PartGenerator("validation")
    with pytest.raises(ValueError, match="seed must be an integer"):
        PartGenerator("train", -1)
    with pytest.raises(ValueError, match="families must be"):
        PartGenerator("train", families=("L", "hexagon"))
    with pytest.raises(ValueError, match="part index must be"):
        PartGenerator("train", check=False).part(-3)
    with pytest.raises(ValueError, match="family must be one of"):
        family_vertices("hexagon", np.random.default_rng(0), 200.0)


def test_generated_parts_pass_the_check_and_plans_reach_every_goal() -> None:
    """The first parts of each split are checked when generated; each one's planner finds a
    plan from rest to ±4π (the claim of the check) and to a goal in between."""
    from micromanip_env.hand import HandModel
    from planner import StableRotationPlanner

    checked = 0
    for split in ("train", "test"):
        gen = PartGenerator(split, 0)
        for part in gen.parts(2):
            assert check_part(part)
            model = HandModel(part, HandParams(), PART_SAMPLES, progress=False)
            search = StableRotationPlanner(model, w_rot=0.01)
            for goal in (4 * math.pi, -4 * math.pi, 1.234):
                assert search.plan(goal).found, (part.name, goal)
            checked += 1
    assert checked == 4


def test_the_check_rejects_a_part_and_caches_its_verdicts() -> None:
    angles = np.linspace(0, 2 * np.pi, 200, endpoint=False)  # edges under twice the vertex margin
    knurled = PlanarObject.from_vertices(np.column_stack([80 * np.cos(angles), 80 * np.sin(angles)]), name="knurled")
    verdict = check_part(knurled, plans=False)
    assert not verdict and "knurled" in verdict.reason and "picks it up" in verdict.reason
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stuck = check_part(PlanarObject.builtin("b"), HandParams(substrate_pull_off=100.0), plans=False)
    assert not stuck and "picks it up" in stuck.reason
    part = PartGenerator("test", 0, check=False).part(0)
    first = check_part(part)
    files = sorted((cache_dir() / "parts").glob("*.json"))
    records = [json.loads(f.read_text()) for f in files]
    assert any(r["part"] == part.name and r["ok"] == first.ok for r in records)
    assert check_part(part) == first


def test_shape_encoding() -> None:
    part = PlanarObject.builtin("b")
    enc = shape_encoding(part, 0.25, points=16)
    assert enc.shape == (shape_size(16),) == (66,) and enc.dtype == np.float32
    low, high = shape_bounds(16)
    assert np.all(enc >= low) and np.all(enc <= high)
    body = enc[:64].reshape(16, 4)
    assert np.all(np.hypot(body[:, 0], body[:, 1]) <= 1 + 1e-6)  # in ρ units: inside the unit disc
    np.testing.assert_allclose(np.hypot(body[:, 2], body[:, 3]), 1.0, atol=1e-6)
    # plain reference: the point at s_k = (k + ½)·L/K walked along the edges from vertex 0
    verts, rho, L = part.vertices, part.characteristic_length, part.perimeter
    compared = 0
    for k in range(16):
        s = (k + 0.5) * L / 16
        for e in range(len(verts)):
            a, b = verts[e], verts[(e + 1) % len(verts)]
            length = float(np.linalg.norm(b - a))
            if s <= length:
                p = a + (b - a) * s / length
                t = (b - a) / length
                np.testing.assert_allclose(body[k], [p[0] / rho, p[1] / rho, t[1], -t[0]], atol=1e-6)
                compared += 1
                break
            s -= length
    assert compared == 16
    assert enc[-2] == pytest.approx(rho / 500) and enc[-1] == pytest.approx(0.25)
    other = shape_encoding(PlanarObject.builtin("a"), 0.25, points=16)
    assert not np.allclose(enc, other)
    with pytest.raises(ValueError, match="points must be"):
        shape_encoding(part, 0.25, points=2)


def test_parts_command_lists_and_exports(tmp_path, capsys) -> None:
    from agents.cli import main

    assert main(["parts", "--split", "train", "--count", "3", "--no-check", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    files = sorted(tmp_path.glob("*.yaml"))
    assert len(files) == 3 and "wrote 3 part files" in out
    gen = PartGenerator("train", 0, check=False)
    for i, path in enumerate(files):
        loaded = PlanarObject.from_file(path)
        assert loaded.name == gen.part(i).name
        np.testing.assert_allclose(loaded.vertices, gen.part(i).vertices, atol=1e-5)
