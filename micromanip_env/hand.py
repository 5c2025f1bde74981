"""``HandModel``: one object, one hand, one sample count — grasps, stability, rolling.

Grasps are 3-tuples, one entry per finger: the contact sample index, or ``None`` when that
finger is free. Rotations are counter-clockwise positive; one lattice step is
``dθ = ds / r`` and moves every contact by exactly one sample (clockwise along the contour).
"""

from __future__ import annotations

import math
import threading
import warnings
from collections.abc import Sequence

import numpy as np

from . import _kernels
from .contact import admissible_contacts, contact_wrench_triangles, finger_centres
from .geometry import ContourSamples, PlanarObject
from .params import HandParams
from .tables import StabilityTables, lift_wrench, load_tables, table_key

__all__ = ["N_FINGERS", "PART_SCALE_RANGE", "Grasp", "HandModel", "PartScaleWarning", "check_part_scale"]

#: Part sizes the model is meant for, in finger radii: a part's largest extent (bounding-box
#: side) between 2 r and 50 r (100–500 µm parts with r = 35 µm fingers lie well inside).
PART_SCALE_RANGE = (2.0, 50.0)


class PartScaleWarning(UserWarning):
    """A part is much smaller or much larger than the fingers: probably not in µm."""


def check_part_scale(obj: PlanarObject, params: HandParams, *, stacklevel: int = 2) -> bool:
    """Warn (:class:`PartScaleWarning`) when ``obj`` is outside :data:`PART_SCALE_RANGE` finger
    radii; returns whether it is inside."""
    r = params.finger_radius
    size = obj.extent
    low, high = PART_SCALE_RANGE
    if low * r <= size <= high * r:
        return True
    which = "smaller" if size < low * r else "larger"
    warnings.warn(
        f"part {obj.name!r} is {size:.4g} µm across, {size / r:.3g}× the finger radius r = {r:g} µm: "
        f"{which} than the {low:g}–{high:g} r ({low * r:g}–{high * r:g} µm) the model is meant for. "
        "Coordinates are in µm (a 300 µm part is 300, not 0.3 or 300000).",
        PartScaleWarning, stacklevel=stacklevel + 1,
    )
    return False

N_FINGERS = 3
Grasp = tuple[int | None, int | None, int | None]

_SHARED: dict[str, StabilityTables] = {}
_SHARED_LOCK = threading.Lock()


class HandModel:
    """The hand model of one object: samples, stability tables and the grasp predicates.

    :param obj: a :class:`PlanarObject` or the name of a built-in one.
    :param params: hand and contact parameters (defaults: :class:`HandParams()`).
    :param n_samples: number of contour samples ``l`` (default: the object's own).
    :param cache: read and write the on-disk table cache.
    :param progress: show a progress bar while tables are computed.

    Models of the same object, parameters and sample count share their tables in one process.
    """

    def __init__(
        self, obj: PlanarObject | str, params: HandParams | None = None,
        n_samples: int | None = None, *, cache: bool = True, progress: bool = True,
    ) -> None:
        if isinstance(obj, str):
            obj = PlanarObject.builtin(obj)
        if not isinstance(obj, PlanarObject):
            raise TypeError(f"obj must be a PlanarObject or a built-in name, got {type(obj).__name__}")
        params = HandParams() if params is None else params
        if not isinstance(params, HandParams):
            raise TypeError(f"params must be HandParams, got {type(params).__name__}")
        check_part_scale(obj, params, stacklevel=2)
        self.obj = obj
        self.params = params
        self.samples: ContourSamples = obj.samples(obj.default_samples if n_samples is None else n_samples)
        self.n_samples = len(self.samples.s)
        self.rho = obj.characteristic_length
        self.dtheta = self.samples.ds / params.finger_radius
        self.centres = finger_centres(self.samples.points, self.samples.normals, params.finger_radius)
        self.triangles = contact_wrench_triangles(self.samples.points, self.samples.normals, params, self.rho)
        edges = self.samples.edges
        #: a contact at sample j stays on its edge when rolling +dθ (to j−1) / −dθ (to j+1)
        self._same_edge_ccw: list[bool] = (edges == np.roll(edges, 1)).tolist()
        self._same_edge_cw: list[bool] = (edges == np.roll(edges, -1)).tolist()
        key = table_key(obj, params, self.n_samples)
        with _SHARED_LOCK:
            tables = _SHARED.get(key)
            if tables is None:
                tables = load_tables(obj, params, self.n_samples, cache=cache, progress=progress)
                _SHARED[key] = tables
        self.tables: StabilityTables = tables
        self.key = key

    def __repr__(self) -> str:
        return f"HandModel({self.obj.name!r}, n_samples={self.n_samples}, dθ={math.degrees(self.dtheta):.2f}°)"

    def __reduce__(self):
        return (_rebuild_model, (self.obj, self.params, self.n_samples))

    # -- validation ---------------------------------------------------------------------------
    def check_grasp(self, grasp: Sequence[int | None]) -> Grasp:
        """Validate a grasp tuple and return it normalised to plain ints / None."""
        if not isinstance(grasp, Sequence) or len(grasp) != N_FINGERS:
            raise ValueError(f"a grasp is a tuple of {N_FINGERS} entries (sample or None), got {grasp!r}")
        out: list[int | None] = []
        for finger, j in enumerate(grasp):
            if j is None:
                out.append(None)
                continue
            if isinstance(j, bool) or not isinstance(j, int | np.integer):
                raise TypeError(f"finger {finger}: contact must be an int sample or None, got {j!r}")
            if not 0 <= int(j) < self.n_samples:
                raise ValueError(f"finger {finger}: sample {j} outside [0, {self.n_samples - 1}]")
            out.append(int(j))
        used = [j for j in out if j is not None]
        if len(set(used)) != len(used):
            raise ValueError(f"two fingers on the same sample in {grasp!r}")
        return tuple(out)  # type: ignore[return-value]

    def _finger(self, finger: int) -> int:
        if isinstance(finger, bool) or not isinstance(finger, int | np.integer) or not 0 <= finger < N_FINGERS:
            raise ValueError(f"finger must be 0, 1 or 2, got {finger!r}")
        return int(finger)

    @staticmethod
    def contacts_of(grasp: Grasp) -> tuple[int, ...]:
        return tuple(j for j in grasp if j is not None)

    # -- grasp predicates ---------------------------------------------------------------------
    def grasp_quality(self, grasp: Sequence[int | None]) -> float:
        """Signed ε-quality (µN) of the grasp's wrench set; ``−inf`` for fewer than 2 contacts."""
        ids = np.array(self.contacts_of(self.check_grasp(grasp)), dtype=np.int64)
        if len(ids) < 2:
            return -math.inf
        return float(_kernels.quality_ids(self.triangles, ids, len(ids)))

    def is_admissible(self, grasp: Sequence[int | None]) -> bool:
        """Every contact admissible and finger discs pairwise separated by ``clearance``."""
        c = self.contacts_of(self.check_grasp(grasp))
        if not all(self.tables.admissible[j] for j in c):
            return False
        min_sep = 2 * self.params.finger_radius + self.params.clearance
        for a in range(len(c)):
            for b in range(a + 1, len(c)):
                if np.linalg.norm(self.centres[c[a]] - self.centres[c[b]]) < min_sep:
                    return False
        return True

    def is_stable(self, grasp: Sequence[int | None]) -> bool:
        """Admissible, 2 or 3 contacts, and quality ≥ ``hold_wrench``."""
        return self._stable(self.contacts_of(self.check_grasp(grasp)))

    def _stable(self, c: tuple[int, ...]) -> bool:
        if len(c) == 2:
            return bool(self.tables.stable2[c])
        if len(c) == 3:
            return bool(self.tables.stable3[c])
        return False

    def _can_pick_up(self, c: tuple[int, ...]) -> bool:
        """:meth:`can_pick_up` of the contacts ``c`` of a validated grasp."""
        if len(c) == 2:
            return bool(self.tables.pickup2[c])
        if len(c) == 3:
            return bool(self.tables.pickup3[c])
        return False

    def _can_roll(self, c: tuple[int, ...], direction: int) -> bool:
        """:meth:`can_roll` of the contacts ``c`` of a validated grasp, ``direction`` +1 or −1
        (the hot path of plans)."""
        if len(c) < 2 or not self._stable(c):
            return False
        same_edge = self._same_edge_ccw if direction == 1 else self._same_edge_cw
        if not all(same_edge[j] for j in c):
            return False
        return self._stable(tuple((j - direction) % self.n_samples for j in c))

    def _rolled(self, grasp: Grasp, steps: int) -> Grasp:
        """:meth:`roll` of a validated grasp by an int number of ``steps``."""
        l = self.n_samples
        return tuple(None if j is None else (j - steps) % l for j in grasp)  # type: ignore[return-value]

    def can_detach(self, grasp: Sequence[int | None], finger: int) -> bool:
        """Finger ``finger`` may leave the held, stable 3-finger grasp: the remaining pair is
        stable and resists the detaching pull ``f_po·n`` at the leaving contact."""
        g = self.check_grasp(grasp)
        finger = self._finger(finger)
        c = self.contacts_of(g)
        if len(c) != 3 or g[finger] is None or not self.tables.stable3[c]:
            return False
        rest = tuple(j for i, j in enumerate(g) if i != finger and j is not None)
        return bool(self.tables.detach3[rest[0], rest[1], g[finger]])

    def can_attach(self, grasp: Sequence[int | None], finger: int, sample: int) -> bool:
        """Free finger ``finger`` may touch the held, stable 2-finger grasp at ``sample``: the
        3-finger result is stable."""
        g = self.check_grasp(grasp)
        finger = self._finger(finger)
        c = self.contacts_of(g)
        if g[finger] is not None or len(c) != 2 or not self.tables.stable2[c]:
            return False
        new = list(g)
        new[finger] = sample
        self.check_grasp(new)
        return bool(self.tables.stable3[(*c, int(sample))])

    def can_pick_up(self, grasp: Sequence[int | None]) -> bool:
        """The grasp (2 or 3 fingers on accessible samples, object resting at ``θ = 0``) is
        stable and resists the substrate pull-off, so it can lift the object."""
        return self._can_pick_up(self.contacts_of(self.check_grasp(grasp)))

    def is_accessible(self, sample: int) -> bool:
        """Sample can be touched while the object rests on the substrate."""
        self.check_grasp((sample, None, None))
        return bool(self.tables.accessible[sample])

    # -- rolling -----------------------------------------------------------------------------
    def roll(self, grasp: Sequence[int | None], steps: int) -> Grasp:
        """Contacts after rotating by ``steps`` lattice steps (``+`` = counter-clockwise): each
        contact index moves by ``−steps`` modulo ``l``. Validity is :meth:`can_roll`'s job."""
        g = self.check_grasp(grasp)
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer):
            raise TypeError(f"steps must be an int, got {steps!r}")
        return self._rolled(g, int(steps))

    def can_roll(self, grasp: Sequence[int | None], direction: int) -> bool:
        """One lattice step in ``direction`` (+1 CCW, −1 CW) from a stable grasp is legal: no
        contact crosses a vertex and the rolled grasp is stable."""
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        return self._can_roll(self.contacts_of(self.check_grasp(grasp)), direction)

    def rotation_limits(self, grasp: Sequence[int | None]) -> tuple[int, int]:
        """Lattice limits ``(n_cw, n_ccw)`` of the stable rotation through a stable grasp: it can
        rotate by ``−n_cw·dθ … +n_ccw·dθ`` by rolling, each step stable."""
        g = self.check_grasp(grasp)
        if not self.is_stable(g):
            raise ValueError(f"grasp {g} is not stable: it has no stable rotation")
        out = []
        for direction in (-1, 1):
            n, cur = 0, g
            while n < self.n_samples and self.can_roll(cur, direction):
                cur = self.roll(cur, direction)
                n += 1
            out.append(n)
        return out[0], out[1]

    def stable_at(self, grasp: Sequence[int | None], phi: float) -> bool:
        """Whether the grasp, rolled continuously by ``phi`` rad from its lattice position, is
        still on the same edges, admissible and stable (off-lattice check)."""
        c = self.contacts_of(self.check_grasp(grasp))
        if len(c) < 2:
            return False
        s0 = self.samples.s[list(c)]
        edges0 = self.samples.edges[list(c)]
        s = s0 - self.params.finger_radius * phi
        cum = np.concatenate([[0.0], np.cumsum(self.obj.edge_lengths)])
        if np.any(s < cum[edges0]) or np.any(s > cum[edges0 + 1]):
            return False
        pts, nrm, _, edges = self.obj.contour_point(s)
        if np.any(edges != edges0) or not np.all(admissible_contacts(self.obj, pts, nrm, edges, self.params)):
            return False
        centres = finger_centres(pts, nrm, self.params.finger_radius)
        min_sep = 2 * self.params.finger_radius + self.params.clearance
        for a in range(len(c)):
            for b in range(a + 1, len(c)):
                if np.linalg.norm(centres[a] - centres[b]) < min_sep:
                    return False
        tri = contact_wrench_triangles(pts, nrm, self.params, self.rho)
        return bool(_kernels.grasp_quality(tri) >= self.params.hold_wrench)

    # -- geometry helpers ---------------------------------------------------------------------
    def lift_wrench(self) -> np.ndarray:
        """``−d_sub``, the wrench a lifting grasp must be able to apply (µN)."""
        return lift_wrench(self.obj, self.params)


def _rebuild_model(obj: PlanarObject, params: HandParams, n_samples: int) -> HandModel:
    return HandModel(obj, params, n_samples, progress=False)
