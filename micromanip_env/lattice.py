"""The lattice semantics shared by both planners and the environment (DESIGN §3, §3.1).

One action vocabulary, one set of legality rules, one cost model:

====================  ==========================================================
action                meaning
====================  ==========================================================
``0``                 lift the object off the substrate (resting only)
``1``                 rotate ``+dθ`` (counter-clockwise) by rolling
``2``                 rotate ``−dθ`` (clockwise) by rolling
``3``                 rotate toward ``θ_goal`` as far as the grasp allows
``4 + k``             detach finger ``k``
``7 + k·l + j``       attach finger ``k`` at sample ``j``
====================  ==========================================================

Costs (µm): detach ``C``; attach = length of the finger's path from its park point to the
contact's finger centre that keeps ``≥ r`` from the part's true outline (and, while it rests,
``≥ r`` above the substrate line), ``inf`` (illegal) where none exists; rotation ``w_rot·ρ·|Δθ|``.
The attach path also keeps ``≥ 2r`` from the other two fingers (``detours``, the default; DESIGN
§3): where the tabulated path passes within ``2r`` of one of them (:attr:`LatticeRules.blocks`),
the cost is that of the path around them (:meth:`LatticeRules.exact_attach_cost`), evaluated
once per (park row, sample, the other fingers' places) and kept in :attr:`LatticeRules.detours`.

Fingers as obstacles of each other (DESIGN §3): a rotation step that brings a contact finger
within ``2r`` of a parked finger is illegal (the rotation stops there), a detach whose straight
back-off passes within ``2r`` of another finger is illegal, and an attach may not end within
``2r`` of a parked finger. Both read :attr:`LatticeRules.near`, a table over the *places* a
finger can be (rows of :attr:`LatticeRules.places`).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numba import types
from numba.typed import Dict

from . import _path_kernels
from ._kernels import call_compiled
from .finger_paths import FingerPaths
from .hand import N_FINGERS, Grasp, HandModel

__all__ = [
    "ATTACH",
    "BACKOFF",
    "CLOSE",
    "DETACH",
    "GOAL_EPS",
    "GOAL_LIMIT",
    "LIFT",
    "ROTATE_CCW",
    "ROTATE_CW",
    "ROTATE_TO_GOAL",
    "ActionInfo",
    "IllegalActionError",
    "LatticeRules",
    "LatticeState",
    "attach_action",
    "check_goal",
    "decode_action",
    "detach_action",
    "n_actions",
]

LIFT, ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL = 0, 1, 2, 3
DETACH = 4  # 4 + finger
ATTACH = 7  # 7 + finger·l + sample
HOME = -1  #: park code of a finger at its home position
HOME_ANGLES_DEG = (30.0, 90.0, 150.0)
#: bits of :attr:`LatticeRules.near`
CLOSE = 1  #: the two places' centres are less than ``2r`` apart
BACKOFF = 2  #: the back-off segment of sample ``p`` (row ``p < l``) passes within ``2r`` of place ``q``
GOAL_EPS = 1e-12  #: a lattice state this close to the goal is at the goal, rad
#: Largest goal amplitude ``|θ_goal|`` the planners and environments accept: ten turns, rad.
GOAL_LIMIT = 20.0 * math.pi


def check_goal(theta_goal: object, name: str = "theta_goal") -> float:
    """``theta_goal`` as a float, or ``ValueError``/``TypeError`` naming the problem: not a real
    number, NaN, infinite, or out of the range ±:data:`GOAL_LIMIT` (ten turns)."""
    if isinstance(theta_goal, bool) or not isinstance(theta_goal, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number of rad, got {type(theta_goal).__name__}")
    goal = float(theta_goal)
    accepted = f"|{name}| ≤ {GOAL_LIMIT:.4f} rad (±3600°, ten turns)"
    if math.isnan(goal):
        raise ValueError(f"{name} is NaN, not a finite number; accepted: {accepted}")
    if math.isinf(goal):
        raise ValueError(f"{name} = {goal} is not finite; accepted: {accepted}")
    if abs(goal) > GOAL_LIMIT:
        raise ValueError(f"{name} = {goal:.6g} rad ({math.degrees(goal):.6g}°) is out of range; accepted: {accepted}")
    return goal


def n_actions(n_samples: int) -> int:
    """Size of the action vocabulary, ``7 + 3·l``."""
    return ATTACH + N_FINGERS * n_samples


def detach_action(finger: int) -> int:
    return DETACH + finger


def attach_action(finger: int, sample: int, n_samples: int) -> int:
    return ATTACH + finger * n_samples + sample


class ActionInfo(NamedTuple):
    """A decoded action: ``kind`` in {lift, rotate+, rotate-, rotate-to-goal, detach, attach}."""

    kind: str
    finger: int | None = None
    sample: int | None = None

    def __str__(self) -> str:
        if self.kind == "attach":
            return f"attach finger {self.finger} at sample {self.sample}"
        if self.kind == "detach":
            return f"detach finger {self.finger}"
        return self.kind


def decode_action(action: int, n_samples: int) -> ActionInfo:
    """Decode an action index; raises ``ValueError`` outside ``[0, 7 + 3·l)``."""
    if isinstance(action, bool) or not isinstance(action, int | np.integer):
        raise TypeError(f"action must be an int, got {type(action).__name__}")
    action = int(action)
    if not 0 <= action < n_actions(n_samples):
        raise ValueError(f"action {action} outside the action space [0, {n_actions(n_samples) - 1}]")
    if action < DETACH:
        return ActionInfo(("lift", "rotate+", "rotate-", "rotate-to-goal")[action])
    if action < ATTACH:
        return ActionInfo("detach", action - DETACH)
    finger, sample = divmod(action - ATTACH, n_samples)
    return ActionInfo("attach", finger, sample)


class IllegalActionError(ValueError):
    """An action that §3.1's rules do not allow in the current configuration."""


@dataclass(frozen=True)
class LatticeState:
    """A lattice configuration.

    :param k: orientation index, ``θ = k·dθ`` (any integer).
    :param contacts: per finger, its contact sample or ``None``.
    :param parks: per free finger, where it is parked: ``-1`` = its home position, ``j ≥ 0`` =
        backed off from sample ``j``; ``None`` for fingers in contact.
    :param resting: the object still rests on the substrate.
    :param theta: the orientation in rad; equal to ``k·dθ`` except after the final partial
        rotation that ends exactly at the goal.
    """

    k: int
    contacts: Grasp
    parks: tuple[int | None, int | None, int | None]
    resting: bool
    theta: float

    @property
    def n_contacts(self) -> int:
        return sum(j is not None for j in self.contacts)


def finger_proximity(centres: np.ndarray, backed_off: np.ndarray, places: np.ndarray,
                     radius: float) -> np.ndarray:
    """The :attr:`LatticeRules.near` table (``uint8`` ``(len(places), len(places))``): bit
    :data:`CLOSE` where two places are less than ``2·radius`` apart, and, for row ``p <
    len(centres)``, bit :data:`BACKOFF` where the segment ``centres[p] → backed_off[p]`` passes
    within ``2·radius`` of place ``q`` (a distance within 1e-7 µm of ``2r`` counts as ``2r``)."""
    limit = 2 * radius - 1e-7
    gap = np.linalg.norm(places[:, None] - places[None], axis=2)
    near = np.where(gap < limit, CLOSE, 0).astype(np.uint8)
    a, b = centres[:, None, :], backed_off[:, None, :]  # (l, 1, 2)
    d = b - a
    den = np.maximum((d * d).sum(-1), 1e-300)
    t = np.clip(((places[None] - a) * d).sum(-1) / den, 0.0, 1.0)  # (l, places)
    dist = np.linalg.norm(a + t[..., None] * d - places[None], axis=2)
    near[: len(centres)] |= np.where(dist < limit, BACKOFF, 0).astype(np.uint8)
    return near


_SHARED_DETOURS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _new_detours() -> dict:
    return {"detours": Dict.empty(key_type=types.int64, value_type=types.float64),
            "priced": Dict.empty(key_type=types.int64, value_type=types.float64), "models": {}}


def _shared_detours(model: HandModel) -> dict:
    """The priced attaches and block tables of ``model``, one set per model in the process."""
    shared = _SHARED_DETOURS.get(model)
    if shared is None:
        shared = _SHARED_DETOURS[model] = _new_detours()
    return shared


class LatticeRules:
    """Legality, effect and cost of every action on a :class:`HandModel` (DESIGN §3.1).

    :param model: the hand model.
    :param w_rot: weight of rotation in the cost, ``w_rot·ρ·|Δθ|`` (≥ 0).
    :param detours: an attach's path keeps ``≥ 2r`` from the other two fingers too, and costs
        the path around them where they block the tabulated one (the default; ``False``: the
        part-only path, the rule before the fingers were obstacles along a path).
    """

    def __init__(self, model: HandModel, w_rot: float = 0.01, detours: bool = True) -> None:
        if not isinstance(model, HandModel):
            raise TypeError(f"model must be a HandModel, got {type(model).__name__}")
        if not (isinstance(w_rot, int | float) and math.isfinite(w_rot) and w_rot >= 0):
            raise ValueError(f"w_rot must be a finite number ≥ 0, got {w_rot!r}")
        if not isinstance(detours, bool | np.bool_):
            raise TypeError(f"detours must be True or False, got {detours!r}")
        self.model = model
        self.w_rot = float(w_rot)
        self.finger_detours = bool(detours)
        p = model.params
        smp = model.samples
        self.n_samples = l = model.n_samples
        self.n_actions = n_actions(l)
        self.dtheta = model.dtheta
        self.rho = model.rho
        self.detach_cost = float(p.detach_distance)
        angles = np.radians(HOME_ANGLES_DEG)
        self.home = 2 * self.rho * np.column_stack([np.cos(angles), np.sin(angles)])
        #: rows 0..l-1: park point after leaving sample j; rows l..l+2: the fingers' homes
        self.park_points = np.vstack([smp.points + (p.finger_radius + p.detach_distance) * smp.normals, self.home])
        #: where a finger can be (its *place*): rows ``0..l-1`` the contact centres, then row
        #: ``l + i`` for row ``i`` of :attr:`park_points`
        self.places = np.vstack([model.centres, self.park_points])
        #: ``near[p, q]``: bit :data:`CLOSE` where places ``p`` and ``q`` are less than ``2r``
        #: apart; for ``p < l``, bit :data:`BACKOFF` where the back-off of sample ``p`` (its
        #: contact centre to its park point) passes within ``2r`` of place ``q``
        self.near = finger_proximity(model.centres, self.park_points[:l], self.places, p.finger_radius)
        #: exact part-only finger paths (DESIGN §3): ``≥ r`` from the true outline, and ``≥ r``
        #: above the substrate line while the object rests
        self.paths = FingerPaths(model.obj, p.finger_radius)
        centres = np.ascontiguousarray(model.centres)
        starts = np.ascontiguousarray(self.park_points)
        #: ``[park row, j]`` attach costs (µm); ``inf`` where no path exists (an illegal attach)
        self.attach_cost_held = self.paths.table(starts, centres, resting=False)
        self.attach_cost_resting = self.paths.table(starts, centres, resting=True)
        #: per sample: the straight back-off of a detach keeps the path rule (held / resting)
        self.detach_clear_held = self._detach_clear(resting=False)
        self.detach_clear_resting = self._detach_clear(resting=True)
        #: ``detach3[a, b, x]``: the stability tables' detach test of leaving ``x`` from
        #: ``{a, b, x}``, and its back-off clear (what planners and the env read)
        #: the back-off of ``x`` does not pass within ``2r`` of the other two contacts' fingers
        backoff_free = (self.near[:l, :l] & BACKOFF) == 0  # [x, a]
        self.detach3 = (model.tables.detach3 & self.detach_clear_held[None, None, :]
                        & backoff_free.T[:, None, :] & backoff_free.T[None, :, :])
        min_sep = 2 * p.finger_radius + p.clearance
        gap = np.linalg.norm(model.centres[:, None] - model.centres[None], axis=2)
        self.separated = gap >= min_sep  # (l, l); False on the diagonal
        self.tables = model.tables
        #: the exact attach costs evaluated so far that exceed the tabulated one (``inf``: no
        #: path around the other fingers), keyed by :func:`micromanip_env._path_kernels.detour_key`;
        #: the planners' searches read the tabulated cost, a lower bound, for any other attach
        #: (shared by every ``detours=True`` rules of the same model: the costs do not depend on
        #: ``w_rot``; the rules without detours keep theirs apart, and their searches never read them)
        shared = _shared_detours(model) if self.finger_detours else _new_detours()
        self.detours = shared["detours"]
        #: every attach priced around the other fingers so far, its exact cost (same keys)
        self.priced = shared["priced"]
        self._detour_models: dict[bool, _path_kernels.DetourModel] = shared["models"]

    def __getstate__(self) -> dict:
        # numba's typed dicts do not pickle: a copy starts with the priced attaches of its
        # process (the block tables are made again on first use)
        state = self.__dict__.copy()
        for name in ("detours", "priced", "_detour_models"):
            del state[name]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        shared = _shared_detours(self.model) if self.finger_detours else _new_detours()
        self.detours, self.priced, self._detour_models = shared["detours"], shared["priced"], shared["models"]

    # -- attach costs around the other fingers ------------------------------------------------
    def blocks(self, resting: bool) -> np.ndarray:
        """``uint64`` ``(l + 3, l, ⌈len(places)/64⌉)``: bit ``q`` of ``[park row, j]`` where the
        tabulated attach path passes within ``2r`` of place ``q`` (:meth:`FingerPaths.blocks`);
        computed on first use."""
        return self.detour_model(resting).blocks

    def detour_model(self, resting: bool) -> _path_kernels.DetourModel:
        """What the kernels that price attaches around the other fingers read
        (:class:`micromanip_env._path_kernels.DetourModel`), made on first use (the block table
        takes 0.1–1 s on the built-ins)."""
        resting = bool(resting)
        dm = self._detour_models.get(resting)
        if dm is None:
            paths, c = self.paths, np.ascontiguousarray
            ok, start, dst, length, apsp = paths._tangents[resting]
            table = self.attach_cost_resting if resting else self.attach_cost_held
            dm = self._detour_models[resting] = _path_kernels.DetourModel(
                resting=resting, blocks=paths.blocks(self.park_points, self.model.centres, self.places, resting),
                table=c(table, dtype=np.float64), park_points=c(self.park_points, dtype=np.float64),
                centres=c(self.model.centres, dtype=np.float64), places=c(self.places, dtype=np.float64),
                edges=paths.edges, frame=paths.frame, adj_start=start, adj_dst=dst, adj_len=length, node_ok=ok,
                apsp=apsp, radius=paths.radius, floor=paths.floor, step=paths.finger_step,
                runs=_path_kernels.place_runs(paths.edges, paths.radius, paths.floor, resting,
                                              c(self.places, dtype=np.float64), paths.finger_step),
                priced=self.priced, detours=self.detours)
        return dm

    def load_pricing_kernels(self) -> None:
        """Bind the entry points of the kernels that price attaches around the other fingers
        (:meth:`exact_attach_cost`, :meth:`attach_possible`, :meth:`attach_costs`, the masks)
        now: numba loads each from its cache on its first call in a process (3–25 ms), which
        would otherwise fall to the first query or mask that prices an attach. Each is called
        where it returns at once, on an attach no finger at place 0 blocks (or an empty list of
        samples): nothing is priced and :attr:`priced` is unchanged."""
        if not self.finger_detours:
            return
        none = np.zeros(0, dtype=np.int64)
        for resting in (False, True):
            dm = self.detour_model(resting)
            self._detour_call(_path_kernels.price_many, resting, 0, none, 0, 0)
            self._detour_call(_path_kernels.attach_possible_many, resting, 0, none, 0, 0)
            clear = np.argwhere((dm.blocks[..., 0] & np.uint64(1)) == 0) if dm.blocks.size else np.zeros((0, 2))
            if len(clear):
                row, sample = (int(x) for x in clear[0])
                self._detour_call(_path_kernels.price_attach, resting, row, sample, 0, 0)
                self._detour_call(_path_kernels.attach_possible, resting, row, sample, 0, 0)

    def detour_key(self, resting: bool, row: int, sample: int, place_a: int, place_b: int) -> int:
        """The key of an attach in :attr:`detours`."""
        return int(_path_kernels.detour_key(int(resting), row, sample, place_a, place_b, len(self.park_points),
                                            self.n_samples, len(self.places)))

    def other_places(self, state: LatticeState, finger: int) -> tuple[int, int]:
        """The places (rows of :attr:`places`) of the two fingers other than ``finger``."""
        l = self.n_samples
        out = [j if j is not None else l + self.park_row(f, state.parks[f])  # type: ignore[arg-type]
               for f, j in enumerate(state.contacts) if f != finger]
        return out[0], out[1]

    def exact_attach_cost(self, resting: bool, row: int, sample: int, place_a: int, place_b: int) -> float:
        """The attach cost from park row ``row`` to ``sample`` with the other two fingers at
        places ``place_a`` and ``place_b``: the tabulated cost where its path keeps ``2r`` from
        both, else the length of the shortest path around them (:meth:`FingerPaths.path`; ``inf``
        where none exists). Evaluated once per key (:attr:`priced`) by
        :func:`micromanip_env._path_kernels.price_attach`, the kernel the searches call too; a
        cost above the tabulated one goes to :attr:`detours`."""
        dm = self.detour_model(resting)
        base = float(dm.table[row, sample])
        if not math.isfinite(base) or not self.attach_blocked(resting, row, sample, place_a, place_b):
            return base
        return float(self._detour_call(_path_kernels.price_attach, resting, row, sample, place_a, place_b))

    def _detour_call(self, kernel, resting: bool, *args):
        """``kernel(detour_model(resting), *args)`` through its compiled entry point
        (:func:`~micromanip_env._kernels.call_compiled`: numba's dispatcher types the model's
        many arrays on every call, about 0.3 ms; the entry point about 5 µs). Sample arrays go
        in as aligned, writable, C-contiguous int64 and the other arguments as Python ints, so
        that the one overload the warm-up compiles serves every caller."""
        args = tuple(np.require(a, np.int64, ("C", "A", "W")) if isinstance(a, np.ndarray) else int(a) for a in args)
        return call_compiled(kernel, self.detour_model(resting), *args)

    def attach_blocked(self, resting: bool, row: int, sample: int, place_a: int, place_b: int) -> bool:
        """The tabulated path of that attach passes within ``2r`` of place ``place_a`` or
        ``place_b`` (:meth:`blocks`; the kernels' ``attach_blocked``)."""
        bits = self.detour_model(resting).blocks[row, sample]
        return any(int(bits[q >> 6]) >> (q & 63) & 1 for q in (int(place_a), int(place_b)))

    def attach_possible(self, resting: bool, row: int, sample: int, place_a: int, place_b: int) -> bool:
        """Whether that attach has a path around the other two fingers (a finite
        :meth:`exact_attach_cost`), priced only where the geometry does not tell
        (:func:`micromanip_env._path_kernels.attach_possible`, the env's masks too)."""
        return bool(self._detour_call(_path_kernels.attach_possible, resting, row, sample, place_a, place_b))

    def is_priced(self, resting: bool, row: int, sample: int, place_a: int, place_b: int) -> bool:
        """That attach's exact cost is known without pricing it: its tabulated path keeps ``2r``
        from the other fingers, or it was priced already (:attr:`priced`)."""
        return not self.attach_blocked(resting, row, sample, place_a, place_b) or \
            self.detour_key(resting, row, sample, place_a, place_b) in self.priced

    # -- states ------------------------------------------------------------------------------
    def initial_state(self) -> LatticeState:
        """Object resting at ``θ = 0``, every finger free at its home position."""
        return LatticeState(0, (None, None, None), (HOME, HOME, HOME), True, 0.0)

    def theta_of(self, k: int) -> float:
        return k * self.dtheta

    def park_row(self, finger: int, code: int) -> int:
        """Row of :attr:`park_points` for a free finger's park code."""
        return self.n_samples + finger if code == HOME else code

    def attach_costs(self, state: LatticeState, finger: int, samples: np.ndarray) -> np.ndarray:
        """:meth:`attach_cost` of free ``finger`` at each of ``samples`` (float64 array, µm),
        priced in one kernel call with detours."""
        code = state.parks[finger]
        assert code is not None
        row = self.park_row(finger, code)
        if self.finger_detours:
            return self._detour_call(_path_kernels.price_many, state.resting, row, samples,
                                     *self.other_places(state, finger))
        table = self.attach_cost_resting if state.resting else self.attach_cost_held
        return np.asarray(table[row, samples], dtype=np.float64)

    def attach_cost(self, state: LatticeState, finger: int, sample: int) -> float:
        """The cost of attaching free finger ``finger`` at ``sample`` (µm, ``inf``: no path)."""
        code = state.parks[finger]
        assert code is not None
        row = self.park_row(finger, code)
        if self.finger_detours:
            return self.exact_attach_cost(state.resting, row, sample, *self.other_places(state, finger))
        table = self.attach_cost_resting if state.resting else self.attach_cost_held
        return float(table[row, sample])

    def rotation_cost(self, dtheta: float) -> float:
        return self.w_rot * self.rho * abs(dtheta)

    def finger_positions(self, state: LatticeState) -> np.ndarray:
        """``(3, 2)`` finger centres in the object frame (µm): contact centre or park point."""
        return self.finger_positions_of([state])[0]

    def finger_positions_of(self, states: Sequence[LatticeState]) -> np.ndarray:
        """:meth:`finger_positions` of several states: ``(len(states), 3, 2)``."""
        l = self.n_samples
        rows = [
            [j if j is not None else l + self.park_row(f, s.parks[f])  # type: ignore[arg-type]
             for f, j in enumerate(s.contacts)]
            for s in states
        ]
        return self.places[np.array(rows, dtype=np.int64).reshape(len(states), N_FINGERS)]

    # -- rules -------------------------------------------------------------------------------
    def _stable(self, contacts: tuple[int, ...]) -> bool:
        return self.model._stable(contacts)

    def _contacts_can_roll(self, contacts: Grasp, direction: int) -> bool:
        """:meth:`HandModel.can_roll` on contacts already validated (the hot path of plans)."""
        return self.model._can_roll(tuple(j for j in contacts if j is not None), direction)

    def can_roll(self, state: LatticeState, direction: int) -> bool:
        """One rolling step ``direction`` (±1) is legal: held, a stable grasp that stays stable
        on the same edges, and no contact finger comes within ``2r`` of a parked finger."""
        return (not state.resting and self._contacts_can_roll(state.contacts, direction)
                and self._roll_clear(state, direction))

    def _free_places(self, state: LatticeState, skip: int = -1) -> list[int]:
        """The places (rows of :attr:`places`) of the free fingers other than ``skip``."""
        l = self.n_samples
        return [l + self.park_row(f, code) for f, code in enumerate(state.parks)
                if code is not None and f != skip and state.contacts[f] is None]

    def _roll_clear(self, state: LatticeState, direction: int) -> bool:
        """After one rolling step no contact finger is within ``2r`` of a parked finger."""
        return self._contacts_clear(state.contacts, self._free_places(state), direction)

    def _contacts_clear(self, contacts: Grasp, parked: list[int], direction: int) -> bool:
        """:meth:`_roll_clear` of ``contacts`` with the fingers parked at places ``parked``."""
        if not parked:
            return True
        l = self.n_samples
        near = self.near
        return not any(near[(j - direction) % l, q] & CLOSE for j in contacts if j is not None for q in parked)

    def _rolled(self, state: LatticeState, direction: int) -> LatticeState:
        k = state.k + direction
        return LatticeState(k, self.model._rolled(state.contacts, direction), state.parks, False, self.theta_of(k))

    def rotate_toward(self, state: LatticeState, theta_goal: float) -> LatticeState | None:
        """Where action 3 ends: at ``θ_goal`` if it lies inside the current stable rotation, else
        at the lattice limit toward it; ``None`` if the object cannot turn toward it at all."""
        if state.resting or state.n_contacts < 2:
            return None
        delta = theta_goal - state.theta
        if abs(delta) <= GOAL_EPS:
            return None
        direction = 1 if delta > 0 else -1
        parked = self._free_places(state)  # the parks stay while the object rolls
        contacts, k, theta = state.contacts, state.k, state.theta
        for _ in range(self.n_samples + 1):
            if not (self._contacts_can_roll(contacts, direction)
                    and self._contacts_clear(contacts, parked, direction)):
                break
            if direction * (theta_goal - theta) <= self.dtheta:
                return LatticeState(k, contacts, state.parks, False, float(theta_goal))
            k += direction
            contacts, theta = self.model._rolled(contacts, direction), self.theta_of(k)
        return None if k == state.k else LatticeState(k, contacts, state.parks, False, theta)

    def is_legal(self, state: LatticeState, action: int, theta_goal: float) -> bool:
        try:
            self.apply(state, action, theta_goal)
        except IllegalActionError:
            return False
        return True

    def apply(self, state: LatticeState, action: int, theta_goal: float) -> tuple[LatticeState, float]:
        """The configuration after ``action`` and its cost (µm); raises
        :class:`IllegalActionError` if §3.1 does not allow it, ``ValueError`` if the index is
        outside the action space."""
        info = decode_action(action, self.n_samples)
        c = state.contacts
        if info.kind == "lift":
            if not state.resting or not self.model.can_pick_up(c):
                raise IllegalActionError("lift needs the resting object in a pick-up grasp")
            return replace(state, resting=False), 0.0
        if info.kind in ("rotate+", "rotate-"):
            direction = 1 if info.kind == "rotate+" else -1
            if not self.can_roll(state, direction):
                raise IllegalActionError(f"cannot roll one step {info.kind[-1]} from {c}")
            return self._rolled(state, direction), self.rotation_cost(self.dtheta)
        if info.kind == "rotate-to-goal":
            new = self.rotate_toward(state, theta_goal)
            if new is None:
                raise IllegalActionError("cannot rotate toward the goal from this grasp")
            return new, self.rotation_cost(new.theta - state.theta)
        finger = info.finger
        assert finger is not None
        if info.kind == "detach":
            j = c[finger]
            if j is None:
                raise IllegalActionError(f"finger {finger} is not in contact")
            if not self.can_detach(state, finger):
                raise IllegalActionError(f"finger {finger} may not detach from {c}")
            contacts = tuple(None if f == finger else x for f, x in enumerate(c))
            parks = tuple(j if f == finger else p for f, p in enumerate(state.parks))
            return replace(state, contacts=contacts, parks=parks), self.detach_cost  # type: ignore[arg-type]
        # attach
        j = info.sample
        assert j is not None
        if c[finger] is not None:
            raise IllegalActionError(f"finger {finger} is already in contact")
        cost = self.attach_cost(state, finger, j) if self._tabulated_attach_mask(state, finger)[j] else math.inf
        if not math.isfinite(cost):
            present = tuple(x for x in c if x is not None)
            raise IllegalActionError(f"finger {finger} cannot attach at sample {j} to {present}")
        contacts = tuple(j if f == finger else x for f, x in enumerate(c))
        parks = tuple(None if f == finger else p for f, p in enumerate(state.parks))
        return replace(state, contacts=contacts, parks=parks), cost  # type: ignore[arg-type]

    def attach_mask(self, state: LatticeState, finger: int) -> np.ndarray:
        """Samples where free finger ``finger`` may attach (bool ``(l,)``)."""
        mask = self._tabulated_attach_mask(state, finger)
        if self.finger_detours:  # a path around the other fingers exists
            code = state.parks[finger]
            row = self.park_row(finger, HOME if code is None else code)
            samples = np.flatnonzero(mask)
            mask[samples] = self._detour_call(_path_kernels.attach_possible_many, state.resting, row, samples,
                                              *self.other_places(state, finger))
        return mask

    def _tabulated_attach_mask(self, state: LatticeState, finger: int) -> np.ndarray:
        """:meth:`attach_mask` with the tabulated (part-only) paths."""
        t = self.tables
        if state.contacts[finger] is not None:
            return np.zeros(self.n_samples, dtype=bool)
        present = [j for j in state.contacts if j is not None]
        code = state.parks[finger]
        row = self.park_row(finger, HOME if code is None else code)
        if state.resting:
            mask = self.resting_attach_mask(present) & np.isfinite(self.attach_cost_resting[row])
        elif len(present) != 2 or not t.stable2[present[0], present[1]]:
            return np.zeros(self.n_samples, dtype=bool)
        else:
            mask = t.stable3[present[0], present[1]] & np.isfinite(self.attach_cost_held[row])
        for q in self._free_places(state, skip=finger):  # no attach ends within 2r of a parked finger
            mask &= (self.near[: self.n_samples, q] & CLOSE) == 0
        return mask

    def resting_attach_mask(self, present: Sequence[int]) -> np.ndarray:
        """Samples where a free finger may attach to the resting object touched at the samples
        ``present``: accessible and separated from every present contact (bool ``(l,)``)."""
        mask = self.tables.accessible.copy()
        for j in present:
            mask &= self.separated[j]
        return mask

    def action_mask(self, state: LatticeState, theta_goal: float) -> np.ndarray:
        """``int8`` mask of the legal actions."""
        mask = np.zeros(self.n_actions, dtype=np.int8)
        c = state.contacts
        if state.resting:
            mask[LIFT] = self.model.can_pick_up(c)
        else:
            mask[ROTATE_CCW] = self.can_roll(state, 1)
            mask[ROTATE_CW] = self.can_roll(state, -1)
            mask[ROTATE_TO_GOAL] = self.rotate_toward(state, theta_goal) is not None
        for f in range(N_FINGERS):
            if c[f] is not None:
                mask[DETACH + f] = self.can_detach(state, f)
            else:
                start = ATTACH + f * self.n_samples
                mask[start : start + self.n_samples] = self.attach_mask(state, f)
        return mask

    def at_goal(self, state: LatticeState, theta_goal: float, tolerance: float = 1e-9) -> bool:
        """Held in a stable grasp within ``tolerance`` rad of the goal."""
        present = tuple(j for j in state.contacts if j is not None)
        return (
            not state.resting and self._stable(present) and abs(state.theta - theta_goal) <= tolerance
        )

    def can_detach(self, state: LatticeState, finger: int) -> bool:
        """Finger ``finger`` (in contact) may detach: its straight back-off keeps the path rule
        (the part, the substrate while resting, ``≥ 2r`` from the other fingers), and, while held,
        :meth:`HandModel.can_detach` allows it."""
        j = state.contacts[finger]
        if j is None:
            return False
        others = [x for f, x in enumerate(state.contacts) if x is not None and f != finger]
        if any(self.near[j, q] & BACKOFF for q in [*others, *self._free_places(state)]):
            return False  # the back-off passes within 2r of another finger
        if state.resting:
            return bool(self.detach_clear_resting[j])
        return bool(self.detach_clear_held[j]) and self.model.can_detach(state.contacts, finger)

    def _detach_clear(self, resting: bool) -> np.ndarray:
        l = self.n_samples
        return np.array([self.paths.segment_is_free(self.model.centres[j], self.park_points[j], resting)
                         for j in range(l)], dtype=bool)

    def attach_path(self, state: LatticeState, finger: int, sample: int) -> np.ndarray:
        """The object-frame polyline (µm) finger ``finger`` travels from its park point to the
        contact centre of ``sample`` (its length is the attach cost); empty if none exists."""
        code = state.parks[finger]
        if code is None:
            raise ValueError(f"finger {finger} is in contact, it has no attach path")
        start = self.park_points[self.park_row(finger, code)]
        fingers = self.places[list(self.other_places(state, finger))] if self.finger_detours else None
        return self.paths.path(start, self.model.centres[sample], state.resting, fingers)[0]

    def detach_path(self, sample: int) -> np.ndarray:
        """The straight back-off (µm, object frame) from sample ``sample``'s contact centre to its
        park point, ``(2, 2)``."""
        return np.vstack([self.model.centres[sample], self.park_points[sample]])
