"""Stability tables: against the reference definitions, and the disk cache's robustness."""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import numpy as np
import pytest

from micromanip_env import HandParams, PlanarObject, tables
from micromanip_env.contact import admissible_contacts
from micromanip_env.tables import cache_path, compute_tables, lift_wrench, load_tables

from reference_model import ref_contains, ref_pull_wrenches, ref_quality, ref_triangles


@pytest.fixture
def private_cache(tmp_path, monkeypatch) -> None:
    """``MICROMANIP_CACHE`` set to the test's own empty folder, ``tmp_path``."""
    monkeypatch.setenv("MICROMANIP_CACHE", str(tmp_path))


@pytest.fixture(scope="module")
def small():
    obj = PlanarObject.builtin("b")
    params = HandParams()
    return obj, params, compute_tables(obj, params, 24, progress=False)


def test_tables_match_reference_definitions(small):
    obj, p, t = small
    smp = obj.samples(24)
    tri = ref_triangles(smp.points, smp.normals, p.mu, p.pull_off, p.max_push, obj.characteristic_length)
    adm = admissible_contacts(obj, smp.points, smp.normals, smp.edges, p)
    centres = smp.points + p.finger_radius * smp.normals
    sep = np.linalg.norm(centres[:, None] - centres[None], axis=2) >= 2 * p.finger_radius + p.clearance
    np.testing.assert_array_equal(t.admissible, adm)
    for i, j in itertools.permutations(range(24), 2):
        ok = adm[i] and adm[j] and sep[i, j]
        assert np.isfinite(t.quality2[i, j]) == ok
        if ok:
            assert t.quality2[i, j] == pytest.approx(ref_quality(tri[[i, j]]), rel=1e-9, abs=1e-9)
        assert t.stable2[i, j] == (ok and ref_quality(tri[[i, j]]) >= p.hold_wrench)
    lift = lift_wrench(obj, p)
    pulls = ref_pull_wrenches(smp.points, smp.normals, p.pull_off, obj.characteristic_length)
    for i, j, k in itertools.combinations(range(24), 3):
        ok = adm[i] and adm[j] and adm[k] and sep[i, j] and sep[i, k] and sep[j, k]
        q = ref_quality(tri[[i, j, k]]) if ok else np.nan
        stable = ok and q >= p.hold_wrench
        for perm in itertools.permutations((i, j, k)):
            assert t.stable3[perm] == stable
        if ok:
            assert t.quality3[i, j, k] == pytest.approx(q, rel=1e-9, abs=1e-9)
        for a, b, c in ((i, j, k), (i, k, j), (j, k, i)):
            want = stable and t.stable2[a, b] and ref_contains(tri[[a, b]], pulls[c])
            assert t.detach3[a, b, c] == want == t.detach3[b, a, c]
        want_pick = stable and all(t.accessible[[i, j, k]]) and ref_contains(tri[[i, j, k]], lift)
        assert t.pickup3[i, j, k] == want_pick
    for i, j in itertools.combinations(range(24), 2):
        want = t.stable2[i, j] and t.accessible[i] and t.accessible[j] and ref_contains(tri[[i, j]], lift)
        assert t.pickup2[i, j] == want


def test_accessible_samples_respect_substrate_band(small):
    obj, p, t = small
    smp = obj.samples(24)
    y0 = obj.rest_line()
    low = smp.points[:, 1] - y0 < p.substrate_band
    assert low.any() and not t.accessible[low].any()
    centre_low = smp.points[:, 1] + p.finger_radius * smp.normals[:, 1] - y0 < p.finger_radius
    assert not t.accessible[centre_low].any()


def test_default_hand_makes_object_b_non_trivial():
    """On b with 72 samples about a fifth of random 2-finger and two fifths of random 3-finger
    grasps are stable (the defaults the benchmarks are defined on)."""
    t = compute_tables(PlanarObject.builtin("b"), HandParams(), 72, progress=False)
    c = t.counts()
    frac2 = c["stable2"] / (72 * 71 / 2)
    frac3 = c["stable3"] / (72 * 71 * 70 / 6)
    assert 0.15 <= frac2 <= 0.30
    assert 0.32 <= frac3 <= 0.50
    assert c["pickup2"] > 0


@pytest.mark.usefixtures("private_cache")
def test_cache_round_trip_and_env_var(tmp_path):
    obj, p = PlanarObject.builtin("square120"), HandParams()
    first = load_tables(obj, p, 16, progress=False)
    path = cache_path(obj, p, 16)
    assert path.parent == tmp_path and path.exists()
    second = load_tables(obj, p, 16, progress=False)
    for name in tables._ARRAYS:
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))


def test_cache_key_changes_with_every_parameter():
    obj = PlanarObject.builtin("b")
    base = tables.table_key(obj, HandParams(), 72)
    assert tables.table_key(obj, HandParams(), 73) != base
    for field in HandParams.field_names():
        changed = HandParams(**{field: getattr(HandParams(), field) * 1.1 + 0.1})
        assert tables.table_key(obj, changed, 72) != base, field
    moved = PlanarObject.from_vertices(obj.vertices * 1.01)
    assert tables.table_key(moved, HandParams(), 72) != base


@pytest.mark.usefixtures("private_cache")
@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip-bytes", "stale-key"])
def test_corrupt_truncated_or_stale_cache_is_recomputed(damage):
    obj, p = PlanarObject.builtin("square120"), HandParams()
    good = load_tables(obj, p, 16, progress=False)
    path = cache_path(obj, p, 16)
    raw = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a numpy file at all")
    elif damage == "flip-bytes":  # silent corruption inside an array: caught by the checksum
        data = dict(np.load(path))
        data["stable2"] = ~data["stable2"]
        np.savez(path, **data)
    else:
        data = dict(np.load(path))
        data["meta"] = np.array('{"key": "0000", "checksum": "x"}')
        np.savez(path, **data)
    with pytest.warns(UserWarning, match="recomputing"):
        again = load_tables(obj, p, 16, progress=False)
    np.testing.assert_array_equal(again.stable3, good.stable3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_tables(obj, p, 16, progress=False)  # rewritten whole


@pytest.mark.usefixtures("private_cache")
def test_failed_write_leaves_the_old_file_whole(tmp_path, monkeypatch):
    obj, p = PlanarObject.builtin("square120"), HandParams()
    t = load_tables(obj, p, 16, progress=False)
    path = cache_path(obj, p, 16)
    before = path.read_bytes()

    def broken_savez(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(tables.np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        tables._write_atomic(path, t)
    assert path.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == [path.name]  # no temporary left behind


def test_unwritable_cache_still_gives_tables(tmp_path, monkeypatch):
    target = tmp_path / "file-not-dir"
    target.write_text("")
    monkeypatch.setenv("MICROMANIP_CACHE", str(target))
    with pytest.warns(UserWarning, match="could not write"):
        t = load_tables(PlanarObject.builtin("square120"), HandParams(), 16, progress=False)
    assert t.n_samples == 16


def test_cache_dir_default(monkeypatch):
    monkeypatch.delenv("MICROMANIP_CACHE", raising=False)
    assert tables.cache_dir() == Path.home() / ".cache" / "micromanip"
