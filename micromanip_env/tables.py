"""Stability tables of every 2- and 3-finger lattice grasp, with an on-disk cache.

The tables are computed by the parallel numba kernels of :mod:`micromanip_env._kernels` and
cached under ``$MICROMANIP_CACHE`` (default ``~/.cache/micromanip``), keyed by a hash of every
parameter that changes them. Writes are atomic; a corrupt, truncated or stale file is detected
(checksums and key) and recomputed, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _kernels
from .contact import admissible_contacts, contact_wrench_triangles, finger_centres
from .files import write_atomic
from .geometry import PlanarObject
from .params import HandParams

__all__ = ["StabilityTables", "cache_dir", "cache_path", "compute_tables", "load_tables", "table_key"]

#: Bump when the meaning of a table changes, so old cache files become stale.
TABLES_VERSION = 3

_ARRAYS = (
    "admissible", "accessible", "quality2", "stable2", "quality3", "stable3",
    "detach3", "pickup2", "pickup3",
)


@dataclass(frozen=True, eq=False)
class StabilityTables:
    """Every lattice grasp of one object, hand and sample count.

    Index arrays by contact samples; every table is symmetric under permutation of its grasp
    indices. ``quality*`` is ``nan`` where the grasp is not admissible.

    - ``admissible[j]``: sample ``j`` admits a contact.
    - ``accessible[j]``: sample ``j`` can be touched while the object rests on the substrate.
    - ``quality2[i, j]``, ``stable2[i, j]``: 2-finger ε-quality (µN) and stability.
    - ``quality3[i, j, k]``, ``stable3[i, j, k]``: the same for 3 fingers.
    - ``detach3[a, b, k]``: from the stable grasp ``{a, b, k}`` the finger at ``k`` may detach.
    - ``pickup2``, ``pickup3``: the grasp can lift the object off the substrate.
    """

    key: str
    admissible: np.ndarray
    accessible: np.ndarray
    quality2: np.ndarray
    stable2: np.ndarray
    quality3: np.ndarray
    stable3: np.ndarray
    detach3: np.ndarray
    pickup2: np.ndarray
    pickup3: np.ndarray

    @property
    def n_samples(self) -> int:
        return len(self.admissible)

    def counts(self) -> dict[str, int]:
        """Numbers of admissible and stable unordered grasps."""
        q2, q3 = self.quality2, self.quality3
        return {
            "admissible_samples": int(self.admissible.sum()),
            "admissible2": int(np.isfinite(q2).sum() // 2),
            "stable2": int(self.stable2.sum() // 2),
            "admissible3": int(np.isfinite(q3).sum() // 6),
            "stable3": int(self.stable3.sum() // 6),
            "pickup2": int(self.pickup2.sum() // 2),
            "pickup3": int(self.pickup3.sum() // 6),
        }


def cache_dir() -> Path:
    """The table cache folder: ``$MICROMANIP_CACHE`` or ``~/.cache/micromanip``."""
    env = os.environ.get("MICROMANIP_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "micromanip"


def table_key(obj: PlanarObject, params: HandParams, n_samples: int) -> str:
    """sha256 of every input that changes the tables."""
    payload = {
        "version": TABLES_VERSION,
        "vertices": obj.fingerprint(),
        "params": params.as_dict(),
        "n_samples": int(n_samples),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def accessible_samples(
    obj: PlanarObject, points: np.ndarray, normals: np.ndarray, params: HandParams
) -> np.ndarray:
    """Samples a finger can reach while the object rests at ``θ = 0``: farther than
    ``substrate_band`` above the substrate line, with the finger disc above it."""
    y0 = obj.rest_line()
    centres = finger_centres(points, normals, params.finger_radius)
    return (points[:, 1] - y0 >= params.substrate_band) & (
        centres[:, 1] - y0 >= params.finger_radius
    )


def _pull_wrenches(points: np.ndarray, normals: np.ndarray, f_po: float, rho: float) -> np.ndarray:
    """``−d_k`` for each sample: minus the wrench of ``f_po·n_k`` applied at ``p_k``."""
    force = f_po * normals
    moment = (points[:, 0] * force[:, 1] - points[:, 1] * force[:, 0]) / rho
    return -np.column_stack([force, moment])


def lift_wrench(obj: PlanarObject, params: HandParams) -> np.ndarray:
    """``−d_sub``: minus the wrench of the substrate's pull ``f_sub`` (toward ``−y``) applied at
    the centre of the resting contact."""
    centre = obj.resting_contact_centre(params.substrate_band)
    force = np.array([0.0, -params.substrate_pull_off])
    moment = (centre[0] * force[1] - centre[1] * force[0]) / obj.characteristic_length
    return -np.array([force[0], force[1], moment])


def _balanced_rows(n: int, chunks: int) -> list[np.ndarray]:
    """Row indices ``i`` of the triangular 3-finger loop, paired (i, n−1−i) so every chunk and
    every thread gets about the same work."""
    order = []
    for t in range((n + 1) // 2):
        order.append(t)
        if n - 1 - t != t:
            order.append(n - 1 - t)
    order = np.array(order, dtype=np.int64)
    return [c for c in np.array_split(order, max(1, chunks)) if len(c)]


def compute_tables(
    obj: PlanarObject, params: HandParams, n_samples: int, *, progress: bool = True
) -> StabilityTables:
    """Compute every table (parallel numba kernels), showing a progress bar."""
    from tqdm.auto import tqdm

    smp = obj.samples(n_samples)
    rho = obj.characteristic_length
    l = n_samples
    tri = contact_wrench_triangles(smp.points, smp.normals, params, rho)
    admissible = admissible_contacts(obj, smp.points, smp.normals, smp.edges, params)
    accessible = accessible_samples(obj, smp.points, smp.normals, params) & admissible
    centres = np.ascontiguousarray(finger_centres(smp.points, smp.normals, params.finger_radius))
    min_sep = 2 * params.finger_radius + params.clearance

    q2 = np.empty((l, l))
    s2 = np.empty((l, l), dtype=np.bool_)
    q3 = np.full((l, l, l), np.nan)
    s3 = np.zeros((l, l, l), dtype=np.bool_)
    d3 = np.empty((l, l, l), dtype=np.bool_)
    p2 = np.empty((l, l), dtype=np.bool_)
    p3 = np.empty((l, l, l), dtype=np.bool_)
    rows = _balanced_rows(l, 24)
    with tqdm(
        total=len(rows) + 3, desc=f"stability tables {obj.name} l={l}", unit="part",
        disable=not progress, leave=False,
    ) as bar:
        _kernels.pair_tables(tri, admissible, centres, min_sep, params.hold_wrench, q2, s2)
        bar.update()
        for chunk in rows:
            _kernels.triple_tables(tri, admissible, centres, min_sep, params.hold_wrench, q3, s3, chunk)
            bar.update()
        pulls = np.ascontiguousarray(_pull_wrenches(smp.points, smp.normals, params.pull_off, rho))
        _kernels.detach_table(tri, s2, s3, pulls, d3)
        bar.update()
        _kernels.pickup_tables(tri, accessible, s2, s3, lift_wrench(obj, params), p2, p3)
        bar.update()
    return StabilityTables(table_key(obj, params, l), admissible, accessible, q2, s2, q3, s3, d3, p2, p3)


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _write_atomic(path: Path, tables: StabilityTables) -> None:
    arrays = {name: getattr(tables, name) for name in _ARRAYS}
    meta = json.dumps({"key": tables.key, "checksum": _checksum(arrays)})
    write_atomic(path, lambda fh: np.savez(fh, meta=np.array(meta), **arrays))


def _read(path: Path, key: str, n_samples: int) -> StabilityTables | None:
    """The cached tables, or ``None`` (with a warning saying why) if the file is unusable."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: data[name] for name in _ARRAYS}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        warnings.warn(f"stability cache {path} is corrupt ({exc}); recomputing", stacklevel=3)
        return None
    if meta.get("key") != key:
        warnings.warn(f"stability cache {path} is stale (key mismatch); recomputing", stacklevel=3)
        return None
    if arrays["admissible"].shape != (n_samples,) or meta.get("checksum") != _checksum(arrays):
        warnings.warn(f"stability cache {path} is corrupt (checksum mismatch); recomputing", stacklevel=3)
        return None
    return StabilityTables(key, **arrays)


def load_tables(
    obj: PlanarObject, params: HandParams, n_samples: int, *, cache: bool = True,
    progress: bool = True,
) -> StabilityTables:
    """The tables from the disk cache, computing and caching them when missing or unusable."""
    key = table_key(obj, params, n_samples)
    if not cache:
        return compute_tables(obj, params, n_samples, progress=progress)
    path = cache_path(obj, params, n_samples)
    if path.exists():
        tables = _read(path, key, n_samples)
        if tables is not None:
            return tables
    tables = compute_tables(obj, params, n_samples, progress=progress)
    try:
        _write_atomic(path, tables)
    except OSError as exc:
        warnings.warn(f"could not write stability cache {path}: {exc}", stacklevel=2)
    return tables


def cache_path(obj: PlanarObject, params: HandParams, n_samples: int) -> Path:
    """Where the tables of this object, hand and sample count are cached."""
    key = table_key(obj, params, n_samples)
    safe_name = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in obj.name)
    return cache_dir() / f"{safe_name}-l{n_samples}-{key[:20]}.npz"
