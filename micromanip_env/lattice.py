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
contact's finger centre around the surrounding polygon; rotation ``w_rot·ρ·|Δθ|``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from . import _path_kernels
from .hand import N_FINGERS, Grasp, HandModel

__all__ = [
    "ATTACH",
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


class LatticeRules:
    """Legality, effect and cost of every action on a :class:`HandModel` (DESIGN §3.1).

    :param model: the hand model.
    :param w_rot: weight of rotation in the cost, ``w_rot·ρ·|Δθ|`` (≥ 0).
    """

    def __init__(self, model: HandModel, w_rot: float = 0.01) -> None:
        if not isinstance(model, HandModel):
            raise TypeError(f"model must be a HandModel, got {type(model).__name__}")
        if not (isinstance(w_rot, int | float) and math.isfinite(w_rot) and w_rot >= 0):
            raise ValueError(f"w_rot must be a finite number ≥ 0, got {w_rot!r}")
        self.model = model
        self.w_rot = float(w_rot)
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
        #: where a finger can be: rows 0..l-1 the contact centres, then the rows of ``park_points``
        self._places = np.vstack([model.centres, self.park_points])
        hull = orient(Polygon(model.obj.vertices).convex_hull.buffer(p.finger_radius + p.clearance), 1.0)
        self.surround = np.ascontiguousarray(np.asarray(hull.exterior.coords)[:-1])
        self.surround_polygon = hull
        centres = np.ascontiguousarray(model.centres)
        starts = np.ascontiguousarray(self.park_points)
        self.attach_cost_held = _path_kernels.path_table(self.surround, starts, centres, False)
        self.attach_cost_resting = _path_kernels.path_table(self.surround, starts, centres, True)
        min_sep = 2 * p.finger_radius + p.clearance
        gap = np.linalg.norm(model.centres[:, None] - model.centres[None], axis=2)
        self.separated = gap >= min_sep  # (l, l); False on the diagonal
        self.tables = model.tables

    # -- states ------------------------------------------------------------------------------
    def initial_state(self) -> LatticeState:
        """Object resting at ``θ = 0``, every finger free at its home position."""
        return LatticeState(0, (None, None, None), (HOME, HOME, HOME), True, 0.0)

    def theta_of(self, k: int) -> float:
        return k * self.dtheta

    def park_row(self, finger: int, code: int) -> int:
        """Row of :attr:`park_points` for a free finger's park code."""
        return self.n_samples + finger if code == HOME else code

    def attach_cost(self, state: LatticeState, finger: int, sample: int) -> float:
        table = self.attach_cost_resting if state.resting else self.attach_cost_held
        code = state.parks[finger]
        assert code is not None
        return float(table[self.park_row(finger, code), sample])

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
        return self._places[np.array(rows, dtype=np.int64).reshape(len(states), N_FINGERS)]

    # -- rules -------------------------------------------------------------------------------
    def _stable(self, contacts: tuple[int, ...]) -> bool:
        return self.model._stable(contacts)

    def _contacts_can_roll(self, contacts: Grasp, direction: int) -> bool:
        """:meth:`HandModel.can_roll` on contacts already validated (the hot path of plans)."""
        return self.model._can_roll(tuple(j for j in contacts if j is not None), direction)

    def can_roll(self, state: LatticeState, direction: int) -> bool:
        return not state.resting and self._contacts_can_roll(state.contacts, direction)

    def _rolled(self, state: LatticeState, direction: int) -> LatticeState:
        k = state.k + direction
        return LatticeState(k, self.model._rolled(state.contacts, direction), state.parks, False, self.theta_of(k))

    def rotate_toward(self, state: LatticeState, theta_goal: float) -> LatticeState | None:
        """Where action 3 ends: at ``θ_goal`` if it lies inside the current stable rotation, else
        at the lattice limit toward it; ``None`` if the object cannot turn toward it at all."""
        if state.resting or state.n_contacts < 2:
            return None
        cur = state
        delta = theta_goal - cur.theta
        if abs(delta) <= GOAL_EPS:
            return None
        direction = 1 if delta > 0 else -1
        moved = False
        for _ in range(self.n_samples + 1):
            remaining = direction * (theta_goal - cur.theta)
            if not self._contacts_can_roll(cur.contacts, direction):
                break
            if remaining <= self.dtheta:
                return replace(cur, theta=float(theta_goal))
            cur = self._rolled(cur, direction)
            moved = True
        return cur if moved else None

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
            if not state.resting and not self.model.can_detach(c, finger):
                raise IllegalActionError(f"finger {finger} may not detach from {c}")
            contacts = tuple(None if f == finger else x for f, x in enumerate(c))
            parks = tuple(j if f == finger else p for f, p in enumerate(state.parks))
            return replace(state, contacts=contacts, parks=parks), self.detach_cost  # type: ignore[arg-type]
        # attach
        j = info.sample
        assert j is not None
        if c[finger] is not None:
            raise IllegalActionError(f"finger {finger} is already in contact")
        if not self.attach_mask(state, finger)[j]:
            present = tuple(x for x in c if x is not None)
            raise IllegalActionError(f"finger {finger} cannot attach at sample {j} to {present}")
        cost = self.attach_cost(state, finger, j)
        contacts = tuple(j if f == finger else x for f, x in enumerate(c))
        parks = tuple(None if f == finger else p for f, p in enumerate(state.parks))
        return replace(state, contacts=contacts, parks=parks), cost  # type: ignore[arg-type]

    def attach_mask(self, state: LatticeState, finger: int) -> np.ndarray:
        """Samples where free finger ``finger`` may attach (bool ``(l,)``)."""
        t = self.tables
        if state.contacts[finger] is not None:
            return np.zeros(self.n_samples, dtype=bool)
        present = [j for j in state.contacts if j is not None]
        if state.resting:
            return self.resting_attach_mask(present)
        if len(present) != 2 or not t.stable2[present[0], present[1]]:
            return np.zeros(self.n_samples, dtype=bool)
        return t.stable3[present[0], present[1]].copy()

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
            mask[ROTATE_CCW] = self._contacts_can_roll(c, 1)
            mask[ROTATE_CW] = self._contacts_can_roll(c, -1)
            mask[ROTATE_TO_GOAL] = self.rotate_toward(state, theta_goal) is not None
        for f in range(N_FINGERS):
            if c[f] is not None:
                mask[DETACH + f] = state.resting or self.model.can_detach(c, f)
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
