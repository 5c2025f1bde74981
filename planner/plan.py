"""The plan record, the query checks and the goal test shared by both planners (DESIGN §3.1).

Both planners search the same lattice (``micromanip_env.lattice``) and the same goal set: a
held, stable lattice state at ``θ_k`` is a goal when ``|θ_goal − θ_k| ≤ 1e-12`` (no action
needed) or when ``θ_goal`` lies within one step of ``θ_k`` and the step toward it is a legal
rotation (the final rotate-toward-goal action, cost ``w_rot·ρ·|θ_goal − θ_k|``). Orientations
are bounded by ``|θ| ≤ max(|θ_goal|, |θ_start|) + 2π`` (``|θ_goal| + 2π`` from the rest start).
In a plan's actions the rolling that ends at the goal is one rotate-toward-goal action (the
env's action 3), however many lattice steps of one stable rotation it spans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from micromanip_env.lattice import (
    ATTACH,
    DETACH,
    GOAL_EPS,
    GOAL_LIMIT,
    LIFT,
    ROTATE_CCW,
    ROTATE_CW,
    ROTATE_TO_GOAL,
    IllegalActionError,
    LatticeRules,
    LatticeState,
    attach_action,
    check_goal,
    detach_action,
)

from ._search_kernels import MOVE_GOAL, MOVE_HATTACH, MOVE_HDETACH, MOVE_LIFT

__all__ = [
    "GOAL_EPS", "MAX_GOAL", "Plan", "QueryBounds", "check_goal", "check_start", "empty_plan", "labelled_actions",
    "no_plan", "plan_from_actions", "replay_cost", "start_problem", "structural_reason",
]



@dataclass(frozen=True)
class Plan:
    """A plan, or the reason there is none.

    :param found: a plan was found.
    :param reason: why there is no plan (empty when ``found``).
    :param cost: total cost, µm (``inf`` when not found).
    :param actions: actions in the environment's vocabulary (``micromanip_env.lattice``).
    :param states: the lattice state before the first action and after each one.
    :param thetas: object orientation after each step, rad (``len(states)`` entries).
    :param fingers: ``(len(states), 3, 2)`` finger centres in the object frame, µm.
    :param stats: ``nodes`` (search states created), ``edges`` (edges relaxed),
        ``expansions``, ``seconds`` (query time) and the planner's graph sizes.
    :param theta_goal: the goal of the query, rad (``nan`` when not found).
    :param rules: the lattice rules the plan was made with (``None`` when not found).
    """

    found: bool
    reason: str
    cost: float
    actions: list[int] = field(default_factory=list)
    states: list[LatticeState] = field(default_factory=list)
    thetas: list[float] = field(default_factory=list)
    fingers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))
    stats: dict[str, Any] = field(default_factory=dict)
    theta_goal: float = field(default=math.nan, compare=False)
    rules: LatticeRules | None = field(default=None, repr=False, compare=False)

    def __bool__(self) -> bool:
        return self.found

    def trajectory(self, max_step: float = 1.0, speed: float | None = None,
                   lift_height: float | None = None) -> dict[str, Any]:
        """The plan as an executable world-frame trajectory, format ``microhand-trajectory/1``
        (:mod:`planner.trajectory`; a JSON-ready ``dict``).

        :param max_step: largest finger displacement between consecutive samples, µm (> 0).
        :param speed: finger speed of the time law, µm/s (> 0; default
            :data:`planner.trajectory.DEFAULT_SPEED`).
        :param lift_height: world height of the centroid once lifted, µm (default: high enough
            that nothing reaches the substrate in any orientation).
        """
        from .trajectory import DEFAULT_SPEED, build_trajectory

        if not self.found or self.rules is None:
            raise ValueError(f"no trajectory: the plan was not found ({self.reason or 'no rules recorded'})")
        return build_trajectory(self.rules, self, self.theta_goal, max_step,
                                DEFAULT_SPEED if speed is None else speed, lift_height)


def no_plan(reason: str, stats: dict[str, Any] | None = None) -> Plan:
    """A no-plan result that says why."""
    return Plan(False, reason, math.inf, stats=dict(stats or {}))


@dataclass(frozen=True)
class QueryBounds:
    """The goal and search bound of one query, in lattice units.

    :param theta_goal: goal orientation, rad.
    :param dtheta: lattice step, rad.
    :param k_min: smallest orientation index in the search space.
    :param k_max: largest orientation index in the search space.
    """

    theta_goal: float
    dtheta: float
    k_min: int
    k_max: int

    @classmethod
    def of(cls, rules: LatticeRules, theta_goal: float, start: LatticeState) -> QueryBounds:
        bound = max(abs(theta_goal), abs(start.theta)) + 2 * math.pi
        d = rules.dtheta
        return cls(float(theta_goal), d, math.ceil(-bound / d - 1e-12), math.floor(bound / d + 1e-12))

    @property
    def bound(self) -> float:
        return max(abs(self.k_min), abs(self.k_max)) * self.dtheta

    def final_cost(self, k: int, w_rho: float) -> float:
        """Cost of the last partial rotation from lattice ``k`` to the goal (0 when at it)."""
        d = self.theta_goal - k * self.dtheta
        return 0.0 if abs(d) <= GOAL_EPS else w_rho * abs(d)

    def goal_direction(self, k: int) -> int | None:
        """``0`` when lattice ``k`` is at the goal, ``±1`` when the goal lies within one step in
        that direction (the step must then be a legal rotation), else ``None``."""
        d = self.theta_goal - k * self.dtheta
        if abs(d) <= GOAL_EPS:
            return 0
        if abs(d) <= self.dtheta:
            return 1 if d > 0 else -1
        return None

    def unreachable_reason(self) -> str:
        """Why a search that ran out of states found no plan."""
        return (
            f"goal unreachable within the search bound |θ| ≤ {self.bound:.6g} rad "
            f"(lattice k ∈ [{self.k_min}, {self.k_max}])"
        )

    def covered(self, k_lo: int, k_hi: int) -> bool:
        """The goal is reached from inside the stable rotation over lattice ``[k_lo, k_hi]``."""
        lo, hi = k_lo * self.dtheta - GOAL_EPS, k_hi * self.dtheta + GOAL_EPS
        return lo <= self.theta_goal <= hi


def structural_reason(rules: LatticeRules, start: LatticeState) -> str:
    """Why no plan can exist whatever the goal (empty if one may): no stable grasp at all, or a
    resting start and no grasp that can lift the object."""
    tables = rules.tables
    flags = rules.__dict__.get("_any_grasps")
    if flags is None:  # once per rules: the tables are large
        flags = rules.__dict__["_any_grasps"] = (
            bool(tables.stable2.any() or tables.stable3.any()), bool(tables.pickup2.any() or tables.pickup3.any()))
    if not flags[0]:
        return "not stable anywhere: the object has no stable grasp"
    if start.resting and not flags[1]:
        return "not stable anywhere while resting: no grasp can lift the object off the substrate"
    return ""


#: the largest ``|θ_goal|`` a query accepts (ten turns, rad): one bound for the planners, the
#: environments and the command line
MAX_GOAL = GOAL_LIMIT


def _check_resting(rules: LatticeRules, start: LatticeState, contacts: tuple) -> None:
    """A resting start lies at ``θ = 0`` on accessible, pairwise separated samples."""
    if start.k != 0 or start.theta != 0.0:
        raise ValueError(
            f"a resting start lies at θ = 0 (k = 0), got k = {start.k!r}, θ = {start.theta!r}: "
            "the object rests only before it is lifted")
    present = [j for j in contacts if j is not None]
    for j in present:
        if not rules.tables.accessible[j]:
            raise ValueError(f"contacts: sample {j} is not accessible while the object rests "
                             f"(accessible samples: {np.flatnonzero(rules.tables.accessible).tolist()})")
    for a in range(len(present)):
        for b in range(a + 1, len(present)):
            if not rules.separated[present[a], present[b]]:
                raise ValueError(f"contacts: samples {present[a]} and {present[b]} are closer than two finger "
                                 "radii plus the clearance (inadmissible contacts)")


def check_start(rules: LatticeRules, start: LatticeState | None, theta_goal: float) -> LatticeState:
    """Validate a start state (``None``: the rest start); raises ``ValueError`` if it is not a
    lattice configuration the rules can reach. A held start may lie off the lattice only when it
    is already at the goal (the end of a plan); a θ within 1e-9 of ``k·dθ`` is taken at ``k·dθ``
    (the searches work on the lattice index, and the plan's costs follow it)."""
    if start is None:
        return rules.initial_state()
    if not isinstance(start, LatticeState):
        raise TypeError(f"start must be a LatticeState or None, got {type(start).__name__}")
    model = rules.model
    contacts = model.check_grasp(start.contacts)
    if len(start.parks) != 3:
        raise ValueError(f"parks must have 3 entries, got {start.parks!r}")
    for f, (j, p) in enumerate(zip(contacts, start.parks, strict=True)):
        if j is None and (isinstance(p, bool) or not isinstance(p, int | np.integer) or not -1 <= p < rules.n_samples):
            raise ValueError(f"free finger {f} needs a park code in [-1, {rules.n_samples - 1}], got {p!r}")
        if j is not None and p is not None:
            raise ValueError(f"parks[{f}] = {p!r}: finger {f} is in contact at sample {j}, so its park must be None")
    if not isinstance(start.resting, bool | np.bool_):
        raise TypeError(f"resting must be a bool, got {type(start.resting).__name__}")
    if isinstance(start.k, bool) or not isinstance(start.k, int | np.integer):
        raise TypeError(f"k must be an int, got {type(start.k).__name__}")
    if start.resting:
        _check_resting(rules, start, contacts)
    off_lattice = not math.isfinite(start.theta) or abs(start.theta - start.k * rules.dtheta) > 1e-9
    if off_lattice and not rules.at_goal(start, theta_goal):
        raise ValueError(
            f"start θ = {start.theta!r} is not the lattice orientation k·dθ = {start.k * rules.dtheta!r}; "
            "plans start from lattice states"
        )
    if not off_lattice and start.theta != rules.theta_of(start.k):  # within 1e-9 of it: taken there
        start = replace(start, theta=rules.theta_of(start.k))
    return start


def start_problem(rules: LatticeRules, start: LatticeState) -> str:
    """Why a well-formed start cannot begin a plan (empty if it can): a held grasp that is not
    stable (the object is lost), or a resting grasp on inaccessible samples."""
    present = rules.model.contacts_of(start.contacts)
    if not start.resting and not rules.model._stable(present):
        return f"the held start {start.contacts} is not a stable grasp: the object is lost"
    if start.resting and not all(rules.tables.accessible[j] for j in present):
        return f"the resting start {start.contacts} touches samples that are not accessible"
    return ""


def empty_plan(rules: LatticeRules, start: LatticeState, stats: dict[str, Any]) -> Plan:
    """The plan of a start already at the goal: no action, cost 0."""
    return Plan(True, "", 0.0, [], [start], [start.theta], rules.finger_positions(start)[None], stats,
                start.theta, rules)


def replay(rules: LatticeRules, start: LatticeState, actions: list[int],
           theta_goal: float) -> tuple[list[LatticeState], float]:
    """``actions`` replayed from ``start`` through :meth:`LatticeRules.apply`: the states (the
    start first) and the cost, µm; where an action is illegal (an attach with no path around the
    other fingers) the states stop before it and the cost is ``inf``."""
    states, cost = [start], 0.0
    for a in actions:
        try:
            new, c = rules.apply(states[-1], a, theta_goal)
        except IllegalActionError:
            return states, math.inf
        states.append(new)
        cost += c
    return states, cost


def replay_cost(rules: LatticeRules, start: LatticeState, actions: list[int], theta_goal: float) -> float:
    """The cost :func:`replay` gives ``actions`` found by a search, without its rule checks: the
    same costs summed in the same order, ``inf`` where an attach has no path around the other
    fingers (the one rule a search may have charged a lower bound for). The fingers and the
    orientation are tracked as plain values; each action is taken to be legal otherwise, as the
    searches make them, and the closing rotation toward the goal ends where
    :meth:`~micromanip_env.lattice.LatticeRules.rotate_toward` ends it. A plan with a rotation
    toward the goal before its last action goes through :func:`replay`."""
    contacts, parks = list(start.contacts), list(start.parks)
    resting, k, theta = start.resting, start.k, start.theta

    def state() -> LatticeState:
        return LatticeState(k, tuple(contacts), tuple(parks), resting, theta)  # type: ignore[arg-type]

    last = len(actions) - 1
    cost = 0.0
    for i, a in enumerate(actions):
        if a >= ATTACH:
            finger, sample = divmod(a - ATTACH, rules.n_samples)
            c = rules.attach_cost(state(), finger, sample)
            if not math.isfinite(c):
                return math.inf
            contacts[finger], parks[finger] = sample, None
        elif a >= DETACH:
            finger = a - DETACH
            contacts[finger], parks[finger] = None, contacts[finger]
            c = rules.detach_cost
        elif a == LIFT:
            resting, c = False, 0.0
        elif a == ROTATE_TO_GOAL:  # where it stops, as the replay finds it (at the goal, or at the
            # grasp's last step where the goal lies a rounding error past it)
            if i != last:
                return replay(rules, start, actions, theta_goal)[1]
            end = rules.rotate_toward(state(), theta_goal)
            if end is None:
                return math.inf
            c = rules.rotation_cost(end.theta - theta)
        else:
            direction = 1 if a == ROTATE_CCW else -1
            contacts = list(rules.model._rolled(tuple(contacts), direction))
            k += direction
            theta = rules.theta_of(k)
            c = rules.rotation_cost(rules.dtheta)
        cost += c
    return cost


def plan_from_actions(
    rules: LatticeRules, start: LatticeState, actions: list[int], theta_goal: float,
    expected_cost: float, stats: dict[str, Any], replayed: tuple[list[LatticeState], float] | None = None,
) -> Plan:
    """Replay ``actions`` through :meth:`LatticeRules.apply` (or take the ``replayed`` result of
    :func:`replay`) and build the :class:`Plan`; the replayed cost must match the search's
    ``expected_cost``."""
    states, cost = replay(rules, start, actions, theta_goal) if replayed is None else replayed
    if len(states) <= len(actions):  # pragma: no cover - a planner bug
        a = actions[len(states) - 1]
        raise RuntimeError(f"planned action {a} is illegal in {states[-1]}")
    if not math.isclose(cost, expected_cost, rel_tol=1e-9, abs_tol=1e-9):  # pragma: no cover
        raise RuntimeError(f"replayed cost {cost} differs from the searched cost {expected_cost}")
    if not rules.at_goal(states[-1], theta_goal):  # pragma: no cover
        raise RuntimeError(f"plan ends at θ = {states[-1].theta}, not at the goal {theta_goal}")
    fingers = rules.finger_positions_of(states)
    return Plan(True, "", cost, list(actions), states, [s.theta for s in states], fingers, stats,
                float(theta_goal), rules)


def final_action(bounds: QueryBounds, k: int) -> list[int]:
    """The closing action list at lattice ``k``: nothing at the goal, else rotate toward it."""
    return [] if bounds.goal_direction(k) == 0 else [ROTATE_TO_GOAL]


def labelled_actions(rules: LatticeRules, start: LatticeState, resting: list[tuple], moves: list,
                     bounds: QueryBounds) -> list[int]:
    """Labelled actions of a label-free plan: the resting moves of the tree (``("attach",
    park row, sample)``, ``("detach", sample)``), then the held moves as ``(kind, fields)`` rows
    (:data:`planner._search_MOVE_LIFT` …), tracking which finger is where (the replay of
    :func:`plan_from_actions` checks every step afterwards)."""
    n = rules.n_samples
    contacts = list(start.contacts)
    parks = list(start.parks)
    out: list[int] = []

    def attach(row: int, sample: int) -> None:
        f = next(f for f in range(3) if contacts[f] is None and rules.park_row(f, parks[f]) == row)
        out.append(attach_action(f, sample, n))
        contacts[f], parks[f] = sample, None

    def detach(sample: int) -> None:
        f = contacts.index(sample)
        out.append(detach_action(f))
        contacts[f], parks[f] = None, sample

    def roll(k_from: int, k_to: int) -> None:
        step = 1 if k_to > k_from else -1
        for _ in range(abs(k_to - k_from)):
            out.append(ROTATE_CCW if step > 0 else ROTATE_CW)
            for f in range(3):
                if contacts[f] is not None:
                    contacts[f] = (contacts[f] - step) % n

    for move in resting:
        if move[0] == "attach":
            attach(move[1], move[2])
        else:
            detach(move[1])
    for kind, m1, m2, m3, m4 in moves:
        if kind == MOVE_LIFT:
            out.append(LIFT)
        elif kind == MOVE_HDETACH:
            roll(m1, m2)
            detach(m3)
        elif kind == MOVE_HATTACH:
            roll(m1, m2)
            attach(m3, m4)
        elif kind == MOVE_GOAL:
            out.extend(final_action(bounds, m1))
    return out
