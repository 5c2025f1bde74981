"""Procedural planar micro-parts: a seeded generator of parts a user would cut from a wafer.

Families (:data:`FAMILIES`): ``L``, ``T``, ``U``, ``comb`` (2–4 teeth), ``cross``, ``star``
(5–8 points), ``gear`` (6–8 trapezoidal teeth) and ``polygon`` (a convex polygon of 3–8 corners,
some chamfered). Every part is a simple polygon (shapely-valid, checked by
:meth:`PlanarObject.from_vertices`) of 3 to 32 vertices whose largest bounding-box side, its
*extent*, lies in 100–500 µm, resting on one edge of its convex hull.

Splits are disjoint **by construction**: the extent range is cut into 10 µm bins; ``train``
parts have their extent in the even bins (100–110, 120–130, … µm), ``test`` parts in the odd
bins (110–120, 130–140, …), so no train part equals a test part (their extents differ), and
each split draws from its own seed stream (``SeedSequence([seed, split, index, attempt])``).

Every part the generator yields is checked when it is generated (:func:`check_part` with
``plans=True``): some grasp picks it up, some grasp holds it stably, and, from a grasp lifted
off the rest (two attaches and a lift, legal from rest), the planner finds plans to
``+goal_bound`` and ``−goal_bound`` (default ``±4π``). Rolling is continuous and gaits happen
at a fixed orientation, so those two plans pass through a stable grasp at every orientation in
``[−goal_bound, goal_bound]``: every goal there is reachable from rest. A
candidate that fails is replaced by the next attempt of the same index, so part ``index`` of a
``(split, seed)`` is always the same part. Verdicts are kept in memory and on disk (small JSON
files under ``cache_dir()/parts``), so a part is checked once per machine.

>>> gen = PartGenerator("test", seed=0, check=False)
>>> part = gen.part(3)
>>> part.name
'test-0-000003-T'
>>> 100 <= part.extent <= 500
True
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from .geometry import PlanarObject
from .params import HandParams
from .tables import cache_dir, table_key

__all__ = [
    "EXTENT_BIN", "EXTENT_RANGE", "FAMILIES", "PART_SAMPLES", "SPLITS", "PartCheck", "PartGenerator",
    "check_part", "family_vertices", "part_name",
]

FAMILIES = ("L", "T", "U", "comb", "cross", "star", "gear", "polygon")
SPLITS = ("train", "test")
#: contour samples of every generated part (one action-space size for all parts)
PART_SAMPLES = 64
#: the extent (largest bounding-box side) of every generated part, µm
EXTENT_RANGE = (100.0, 500.0)
#: width of the extent bins that alternate between the splits, µm
EXTENT_BIN = 10.0
#: shortest edge of a generated part, µm
MIN_EDGE = 4.0
#: attempts per index before the generator gives up (a bug, never seen)
MAX_ATTEMPTS = 64
#: bump when the generator, the check or the model it checks under (e.g. the finger-path rule) changes
#: (cached verdicts are then ignored)
PARTS_VERSION = 2

_SPLIT_CODE = {"train": 1, "test": 2}
_VERDICTS: dict[str, tuple[bool, str]] = {}
_LOCK = threading.Lock()


def part_name(split: str, seed: int, index: int, family: str) -> str:
    """The stable identifier of part ``index`` of a ``(split, seed)`` stream."""
    return f"{split}-{seed}-{index:06d}-{family}"


def _check_split(split: object) -> str:
    if split not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}")
    return str(split)


# -- the families, in unit-free coordinates (scaled to the extent afterwards) ----------------------
def _l_shape(rng: np.random.Generator) -> list[tuple[float, float]]:
    w, h = 1.0, rng.uniform(0.6, 1.4)
    t1, t2 = rng.uniform(0.25, 0.5) * h, rng.uniform(0.25, 0.5) * w
    return [(0, 0), (w, 0), (w, t1), (t2, t1), (t2, h), (0, h)]


def _t_shape(rng: np.random.Generator) -> list[tuple[float, float]]:
    w, h = 1.0, rng.uniform(0.6, 1.4)
    tb, ts = rng.uniform(0.2, 0.45) * h, rng.uniform(0.25, 0.5) * w
    x0 = (w - ts) / 2 + rng.uniform(-0.15, 0.15) * (w - ts)
    return [(x0, 0), (x0 + ts, 0), (x0 + ts, h - tb), (w, h - tb), (w, h), (0, h), (0, h - tb), (x0, h - tb)]


def _u_shape(rng: np.random.Generator) -> list[tuple[float, float]]:
    w, h = 1.0, rng.uniform(0.6, 1.2)
    t1, t2 = rng.uniform(0.2, 0.35) * w, rng.uniform(0.2, 0.35) * w
    tb = rng.uniform(0.25, 0.5) * h
    return [(0, 0), (w, 0), (w, h), (w - t2, h), (w - t2, tb), (t1, tb), (t1, h), (0, h)]


def _comb(rng: np.random.Generator) -> list[tuple[float, float]]:
    n = int(rng.integers(2, 5))
    ratio = rng.uniform(0.8, 2.0)  # tooth width / gap
    gap = 1.0 / (n * ratio + n - 1)
    tooth = ratio * gap
    h = rng.uniform(0.5, 1.0)
    tb = rng.uniform(0.3, 0.5) * h
    verts = [(0.0, 0.0), (1.0, 0.0)]
    x = 1.0
    for i in range(n):
        verts += [(x, h), (x - tooth, h)]
        x -= tooth
        if i < n - 1:
            verts += [(x, tb), (x - gap, tb)]
            x -= gap
    return verts


def _cross(rng: np.random.Generator) -> list[tuple[float, float]]:
    w, h = 1.0, rng.uniform(0.7, 1.3)
    th, tv = rng.uniform(0.25, 0.45) * h, rng.uniform(0.25, 0.45) * w
    yc = rng.uniform(0.35, 0.65) * h
    xc = rng.uniform(0.35, 0.65) * w
    y0, y1 = max(0.05 * h, yc - th / 2), min(0.95 * h, yc + th / 2)
    x0, x1 = max(0.05 * w, xc - tv / 2), min(0.95 * w, xc + tv / 2)
    return [(x0, 0), (x1, 0), (x1, y0), (w, y0), (w, y1), (x1, y1), (x1, h), (x0, h), (x0, y1), (0, y1),
            (0, y0), (x0, y0)]


def _star(rng: np.random.Generator) -> list[tuple[float, float]]:
    n = int(rng.integers(5, 9))
    inner = rng.uniform(0.45, 0.75)
    phase = rng.uniform(0, 2 * math.pi)
    verts = []
    for i in range(2 * n):
        r = 1.0 if i % 2 == 0 else inner
        a = phase + math.pi * i / n
        verts.append((r * math.cos(a), r * math.sin(a)))
    return verts


def _gear(rng: np.random.Generator) -> list[tuple[float, float]]:
    n = int(rng.integers(6, 9))
    root = rng.uniform(0.7, 0.85)
    top = rng.uniform(0.3, 0.5)  # tooth top, fraction of the pitch angle
    base = top + rng.uniform(0.1, 0.25)
    phase = rng.uniform(0, 2 * math.pi)
    pitch = 2 * math.pi / n
    verts = []
    for i in range(n):
        c = phase + i * pitch
        for r, da in ((root, -base / 2), (1.0, -top / 2), (1.0, top / 2), (root, base / 2)):
            a = c + da * pitch
            verts.append((r * math.cos(a), r * math.sin(a)))
    return verts


def _polygon(rng: np.random.Generator) -> list[tuple[float, float]]:
    n = int(rng.integers(3, 9))
    while True:
        angles = np.sort(rng.uniform(0, 2 * math.pi, n))
        gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * math.pi]))
        if gaps.min() > 0.5 * math.pi / n and gaps.max() < math.pi * 0.95:
            break
    aspect = rng.uniform(0.6, 1.0)
    pts = np.column_stack([np.cos(angles), aspect * np.sin(angles)])
    verts: list[tuple[float, float]] = []
    for i in range(n):
        p, prev, nxt = pts[i], pts[i - 1], pts[(i + 1) % n]
        if rng.random() < 0.5:
            c = rng.uniform(0.08, 0.2) * min(np.linalg.norm(p - prev), np.linalg.norm(nxt - p))
            a = p + c * (prev - p) / np.linalg.norm(prev - p)
            b = p + c * (nxt - p) / np.linalg.norm(nxt - p)
            verts += [tuple(a), tuple(b)]
        else:
            verts.append(tuple(p))
    return verts


_BUILDERS = {"L": _l_shape, "T": _t_shape, "U": _u_shape, "comb": _comb, "cross": _cross, "star": _star,
             "gear": _gear, "polygon": _polygon}


def family_vertices(family: str, rng: np.random.Generator, extent: float) -> np.ndarray:
    """The vertices (µm, counter-clockwise) of one part of ``family`` with the given extent,
    resting on an edge of its convex hull drawn by ``rng`` (along +x at ``y = 0``, from vertex
    0; a hull edge may span a concavity, e.g. between two tips of a star)."""
    if family not in _BUILDERS:
        raise ValueError(f"family must be one of {list(FAMILIES)}, got {family!r}")
    raw = np.asarray(_BUILDERS[family](rng), dtype=float)
    poly = Polygon(raw)
    if poly.exterior.is_ccw is False:
        raw = raw[::-1]
    hull = np.asarray(Polygon(raw).convex_hull.exterior.coords)[:-1]
    if Polygon(hull).exterior.is_ccw is False:
        hull = hull[::-1]
    edges = np.roll(hull, -1, axis=0) - hull
    lengths = np.linalg.norm(edges, axis=1)
    choices = np.flatnonzero(lengths >= 0.15 * lengths.max())
    e = int(choices[rng.integers(len(choices))])
    angle = -math.atan2(edges[e, 1], edges[e, 0])
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    pts = raw @ rot.T
    pts -= pts.min(axis=0)
    pts *= extent / float(np.ptp(pts, axis=0).max())
    # start the ring at the vertex where the resting hull edge begins
    start = int(np.argmin(np.linalg.norm(raw - hull[e], axis=1)))
    pts = np.roll(pts, -start, axis=0)
    pts[:, 1] -= pts[0, 1]
    return pts


# -- the check -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PartCheck:
    """The verdict of :func:`check_part`: ``ok``, or the ``reason`` the part fails."""

    ok: bool
    reason: str = ""

    def __bool__(self) -> bool:
        return self.ok


def _verdict_path(key: str) -> Path:
    return cache_dir() / "parts" / f"{key}.json"


def check_part(obj: PlanarObject, params: HandParams | None = None, n_samples: int = PART_SAMPLES, *,
               plans: bool = True, goal_bound: float = 4 * math.pi, w_rot: float = 0.01,
               time_budget: float = 10.0) -> PartCheck:
    """Whether the hand can use ``obj``: some grasp picks it up from rest and some grasp holds
    it stably (from the stability tables, computed and cached); with ``plans``, also that the
    planner finds plans from rest to ``±goal_bound`` (then every goal in between is reachable).

    :param obj: the part.
    :param params: hand parameters (default :class:`HandParams()`).
    :param n_samples: contour samples ``l``.
    :param plans: also run the planner (seconds; verdicts are cached in memory and on disk).
    :param goal_bound: the plans' goals, ``±goal_bound`` rad.
    :param w_rot: the cost's rotation weight.
    :param time_budget: the planner's budget per query, s (running out counts as a failure).
    """
    from .hand import HandModel

    params = HandParams() if params is None else params
    model = HandModel(obj, params, n_samples, progress=False)
    t = model.tables
    if not (t.pickup2.any() or t.pickup3.any()):
        return PartCheck(False, f"part {obj.name!r}: no grasp of {n_samples} contour samples picks it up from rest")
    if not (t.stable2.any() or t.stable3.any()):
        return PartCheck(False, f"part {obj.name!r}: no grasp holds it stably")
    if not plans:
        return PartCheck(True)
    payload = json.dumps({"version": PARTS_VERSION, "tables": table_key(obj, params, n_samples),
                          "goal": round(float(goal_bound), 9), "w_rot": float(w_rot)}, sort_keys=True)
    key = hashlib.sha256(payload.encode()).hexdigest()[:32]
    with _LOCK:
        cached = _VERDICTS.get(key)
    if cached is None:
        path = _verdict_path(key)
        try:
            data = json.loads(path.read_text())
            cached = (bool(data["ok"]), str(data["reason"]))
        except (OSError, ValueError, KeyError, TypeError):
            cached = _plan_check(model, goal_bound, w_rot, time_budget)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{threading.get_ident()}.tmp")
                tmp.write_text(json.dumps({"ok": cached[0], "reason": cached[1], "part": obj.name}))
                tmp.replace(path)
            except OSError:
                pass
        with _LOCK:
            _VERDICTS[key] = cached
    return PartCheck(*cached)


def _lifts(model, rules, count: int) -> list:
    """Up to ``count`` held states reached from rest by two attaches and a lift."""
    from .lattice import LIFT, attach_action

    t = model.tables
    acc = t.accessible
    pairs = np.argwhere(t.pickup2 & acc[:, None] & acc[None, :] & rules.separated)
    rest = rules.initial_state()
    lifts = []
    l = model.n_samples
    for j1, j2 in pairs.tolist():
        if not rules.is_legal(rest, attach_action(0, j1, l), 0.0):  # e.g. no free path from home
            continue
        state, _ = rules.apply(rest, attach_action(0, j1, l), 0.0)
        if not rules.is_legal(state, attach_action(1, j2, l), 0.0):
            continue
        state, _ = rules.apply(state, attach_action(1, j2, l), 0.0)
        if rules.is_legal(state, LIFT, 0.0):
            lifts.append(rules.apply(state, LIFT, 0.0)[0])
            if len(lifts) == count:
                break
    return lifts


def _plan_check(model, goal_bound: float, w_rot: float, time_budget: float) -> tuple[bool, str]:
    """Plans to ``±goal_bound`` from a state lifted off the rest (two attaches and a lift, all
    legal from rest): the resting phase, the slow part of a query from rest, is skipped."""
    from planner import StableRotationPlanner

    # a gait table over the checked goals only (the planner's default covers ten turns: seconds
    # more); the lifts are found with the planner's own rules (one set of finger-path tables)
    search = StableRotationPlanner(model, w_rot=w_rot, time_budget=time_budget, gait_goal=max(goal_bound, 1e-3))
    lifts = _lifts(model, search.rules, 3)
    if not lifts:
        return False, f"part {model.obj.name!r}: no two-finger grasp reachable from rest lifts it"
    reason = ""
    for held in lifts:
        for goal in (goal_bound, -goal_bound):
            plan = search.plan(goal, start=held)
            if not plan.found:
                reason = f"part {model.obj.name!r}: no plan to θ_goal = {goal:.4g} rad after lifting ({plan.reason})"
                break
        else:
            return True, ""
    return False, reason


# -- the generator ---------------------------------------------------------------------------------
class PartGenerator:
    """Seeded stream of checked parts of one split.

    :param split: ``"train"`` or ``"test"`` (disjoint by construction, see the module docstring).
    :param seed: the stream's seed (≥ 0).
    :param params: hand parameters the parts are checked with.
    :param n_samples: contour samples of every part.
    :param check: check each part (tables and plans) when generating it; ``False`` yields the
        raw candidates (for tests of the geometry alone).
    :param goal_bound: the check plans from rest to ``±goal_bound`` rad.
    :param families: the families drawn from (uniformly).
    """

    def __init__(self, split: str = "train", seed: int = 0, params: HandParams | None = None,
                 n_samples: int = PART_SAMPLES, *, check: bool = True, goal_bound: float = 4 * math.pi,
                 families: tuple[str, ...] = FAMILIES) -> None:
        self.split = _check_split(split)
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer ≥ 0, got {seed!r}")
        unknown = sorted(set(families) - set(FAMILIES))
        if unknown or not families:
            raise ValueError(f"families must be a non-empty subset of {list(FAMILIES)}, got {list(families)}")
        self.seed = int(seed)
        self.params = HandParams() if params is None else params
        self.n_samples = int(n_samples)
        self.check = bool(check)
        self.goal_bound = float(goal_bound)
        self.families = tuple(families)
        self._parts: dict[int, PlanarObject] = {}
        #: candidates rejected by the check so far, by reason's first words
        self.rejected = 0

    def candidate(self, index: int, attempt: int) -> PlanarObject:
        """The raw candidate ``attempt`` of part ``index`` (not checked)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, _SPLIT_CODE[self.split], index, attempt]))
        family = self.families[int(rng.integers(len(self.families)))]
        low, high = EXTENT_RANGE
        n_bins = round((high - low) / EXTENT_BIN)
        parity = 0 if self.split == "train" else 1
        b = 2 * int(rng.integers(n_bins // 2)) + parity
        extent = low + EXTENT_BIN * (b + rng.uniform(0.02, 0.98))
        verts = family_vertices(family, rng, extent)
        return PlanarObject.from_vertices(verts, name=part_name(self.split, self.seed, index, family),
                                          default_samples=self.n_samples)

    def part(self, index: int) -> PlanarObject:
        """Part ``index`` of the stream (the first of its attempts that passes the check)."""
        if isinstance(index, bool) or not isinstance(index, int | np.integer) or index < 0:
            raise ValueError(f"part index must be an integer ≥ 0, got {index!r}")
        index = int(index)
        part = self._parts.get(index)
        if part is not None:
            return part
        for attempt in range(MAX_ATTEMPTS):
            try:
                part = self.candidate(index, attempt)
            except ValueError:  # an invalid ring (never seen: the families are simple by construction)
                self.rejected += 1
                continue
            if np.linalg.norm(np.roll(part.vertices, -1, 0) - part.vertices, axis=1).min() < MIN_EDGE:
                self.rejected += 1
                continue
            if not self.check or check_part(part, self.params, self.n_samples, goal_bound=self.goal_bound):
                self._parts[index] = part
                return part
            self.rejected += 1
        raise RuntimeError(f"no part passed the check in {MAX_ATTEMPTS} attempts for index {index} of "
                           f"split {self.split!r}, seed {self.seed}")

    def __iter__(self) -> Iterator[PlanarObject]:
        index = 0
        while True:
            yield self.part(index)
            index += 1

    def parts(self, count: int, start: int = 0) -> list[PlanarObject]:
        """Parts ``start … start + count − 1``."""
        return [self.part(i) for i in range(start, start + count)]
