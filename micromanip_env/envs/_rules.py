"""The rules of a ``MicroHand-v0`` step after its transition (numba, private): success,
termination, truncation and reward, written once and called by the single environment's step,
every row of the batched environment's step and ``compute_reward``.

Two named records (numpy structured arrays, read by field name in the kernels and in Python):

- :data:`RULES` (one per configuration): the episode rules and the reward weights.
- :data:`STEP` (one per environment): the episode's counters and the outcome of its last step.

The reference twin of these rules is ``tests/test_env_rules.py``'s plain Python.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._kernels import njit
from . import _step_kernels as kern

#: The rules of one configuration (``goal_tolerance``, rad; ``sure_success``/``sure_failure``: the
#: distance to the goal, rad, at or below which a held step succeeds / above which it fails, in
#: between the caller decides on the float32 goals; ``time_limit``: a ``TimeLimit`` wrapper's
#: steps, 0 for none).
RULES = np.dtype([
    ("sparse", np.bool_), ("drop_on_infeasible", np.bool_), ("max_steps", np.int64), ("time_limit", np.int64),
    ("goal_tolerance", np.float64), ("sure_success", np.float64), ("sure_failure", np.float64),
    ("theta_max", np.float64), ("rho", np.float64),
    ("progress_weight", np.float64), ("travel_weight", np.float64), ("success_bonus", np.float64),
    ("drop_penalty", np.float64), ("infeasible_penalty", np.float64),
], align=True)

#: One environment's episode counters (``steps``, ``cost_so_far`` µm) and its last step
#: (``previous_scaled_theta``: ``θ/θ_max`` before it; ``pending``: its success is left to the caller).
STEP = np.dtype([
    ("steps", np.int64), ("cost_so_far", np.float64), ("reward", np.float64), ("step_cost", np.float64),
    ("previous_scaled_theta", np.float64), ("feasible", np.bool_), ("success", np.bool_), ("dropped", np.bool_),
    ("dead_end", np.bool_), ("terminated", np.bool_), ("truncated", np.bool_), ("pending", np.bool_),
], align=True)


class StepRecord(NamedTuple):
    """A :data:`STEP` record as Python values (:meth:`of`)."""

    steps: int
    cost_so_far: float
    reward: float
    step_cost: float
    previous_scaled_theta: float
    feasible: bool
    success: bool
    dropped: bool
    dead_end: bool
    terminated: bool
    truncated: bool
    pending: bool

    @classmethod
    def of(cls, record: np.ndarray) -> StepRecord:
        """The values of a one-element :data:`STEP` array."""
        return tuple.__new__(cls, record.item())


assert StepRecord._fields == STEP.names

#: :func:`success_of` answers
FAILED, SUCCEEDED, UNDECIDED = 0, 1, 2


def rules_record(**fields: float) -> np.ndarray:
    """A one-element :data:`RULES` array, every field given by name."""
    if sorted(fields) != sorted(RULES.names):
        raise ValueError(f"the rules record has the fields {list(RULES.names)}, got {sorted(fields)}")
    out = np.zeros(1, dtype=RULES)
    for name, value in fields.items():
        out[name] = value
    return out


def step_records(n: int) -> np.ndarray:
    """``n`` fresh :data:`STEP` records (as after a reset: feasible, nothing else)."""
    out = np.zeros(n, dtype=STEP)
    out["feasible"] = True
    return out


@njit
def success_of(rules, feasible, resting, dropped, distance):
    """Whether a step ending ``distance`` rad from its goal succeeded: ``FAILED``,
    ``SUCCEEDED``, or ``UNDECIDED`` near the tolerance (the caller decides on the float32 goals
    with :func:`~micromanip_env.envs.rewards.goal_success`, as ``compute_reward`` does)."""
    if not feasible or resting or dropped:
        return FAILED
    if distance <= rules.sure_success:
        return SUCCEEDED
    if distance > rules.sure_failure:
        return FAILED
    return UNDECIDED


@njit
def reward(rules, success, before, after, goal, cost, failed, noop, shaping):
    """The step reward. Dense: ``progress_weight·θ_max·(|b − g| − |a − g|) − travel_weight·cost/ρ
    + success_bonus·[success] − drop_penalty·[failed] − infeasible_penalty·[noop] + shaping`` with
    ``b``, ``a``, ``g`` the scaled orientations (third goal components) before and after the step
    and of the goal, ``cost`` µm; sparse: ``[success] − 1``."""
    if rules.sparse:
        return 0.0 if success else -1.0
    value = (rules.progress_weight * ((abs(before - goal) - abs(after - goal)) * rules.theta_max)
             - rules.travel_weight * cost / rules.rho)
    if success:
        value += rules.success_bonus
    if failed:
        value -= rules.drop_penalty
    if noop:
        value -= rules.infeasible_penalty
    return value + shaping


@njit
def finish(rules, step, success, disturbance_drop, n_legal, after, goal):
    """Termination, truncation and reward of a step whose ``steps``, ``feasible``, ``step_cost``
    and ``previous_scaled_theta`` are in ``step`` (a :data:`STEP` record, written in place);
    ``n_legal``: the actions legal after it; ``after``/``goal``: the scaled orientations."""
    feasible = step.feasible
    action_drop = (not feasible) and rules.drop_on_infeasible
    dropped = action_drop or disturbance_drop
    dead_end = (not success) and n_legal == 0.0
    terminated = success or dropped or dead_end
    truncated = (not terminated) and step.steps >= rules.max_steps
    if rules.time_limit > 0 and step.steps >= rules.time_limit:
        truncated = True  # gym.make's TimeLimit wrapper
    noop = (not feasible) and (not action_drop)
    # the shaping of reward_mode="planner" is added by the caller (it calls the planner)
    step.reward = reward(rules, success, step.previous_scaled_theta, after, goal, step.step_cost,
                         dropped or dead_end, noop, 0.0)
    step.success = success
    step.dropped = dropped
    step.dead_end = dead_end
    step.terminated = terminated
    step.truncated = truncated
    step.pending = False


@njit
def finish_state(rules, step, success, disturbance_drop, fs):
    """:func:`finish` with the values of the state array ``fs`` (:mod:`._step_kernels`)."""
    finish(rules, step, success, disturbance_drop, fs[kern.N_LEGAL], fs[kern.THETA_SCALED], fs[kern.GOAL_SCALED])


@njit
def start(step, fs):
    """The record of a fresh episode at the state ``fs``."""
    step.steps = 0
    step.cost_so_far = 0.0
    step.reward = 0.0
    step.step_cost = 0.0
    step.previous_scaled_theta = fs[kern.THETA_SCALED]
    step.feasible = True
    step.success = False
    step.dropped = False
    step.dead_end = False
    step.terminated = False
    step.truncated = False
    step.pending = False


@njit
def rewards(rules, success, before, after, goal, cost, failed, noop, shaping, out):
    """:func:`reward` of each element of flat arrays (``compute_reward``)."""
    r = rules[0]
    for i in range(out.shape[0]):
        out[i] = reward(r, success[i], before[i], after[i], goal[i], cost[i], failed[i], noop[i], shaping[i])
