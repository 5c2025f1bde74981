"""numba kernels of the batched environment (private).

They apply the single-environment kernels of :mod:`._step_kernels` to every row of flat
``(N, ·)`` state arrays, so one compiled call advances every environment: transition, action
mask, observation, success, termination, truncation and reward.

Batch arrays: ``st`` (``int64[N, 9]``) and ``fs`` (``float64[N, 7]``) as in
:mod:`._step_kernels`, ``masks`` (``int8[N, n_actions]``), ``obs`` (``float32[N, 27]``, the
single environment's observation buffer per row), ``steps`` (``int64[N]``) and ``costs``
(``float64[N]``, cost so far). ``model`` is the tuple ``(flags3, flags2, per_sample,
attach_cost, q2, q3, features, scalars)`` and ``params`` a ``float64`` array indexed by the
``P_*`` constants.

Per-step outputs (``out_f``: ``float64[N, 3]`` = reward, step cost, previous scaled ``θ``;
``out_b``: ``uint8[N, 7]`` indexed by the ``O_*`` constants).

Disturbances (:mod:`._disturb_kernels`): ``disturbance`` is the tuple ``(dparams, admissible,
frames, bounds, draws, cursor, outcome, noisy)``: the single environment's settings and model
arrays, each row's stream of uniforms (``float64[N, S]``, filled by the caller from that
environment's generator) and the position of its next unused draw (``int64[N]``; a step takes
``N_STEP_DRAWS``, a reset ``N_RESET_DRAWS``, and the caller refills a row before it runs out),
each row's outcome (``int64[N, 4]``) and noisy observation (``float32[N, 27]``, written only when
a noise level is on). With every setting 0 the draws are never read.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._kernels import njit, njit_parallel
from . import _disturb_kernels as dkern
from . import _step_kernels as kern

P_SPARSE, P_DROP_ON_INFEASIBLE, P_MAX_STEPS, P_TIME_LIMIT = 0, 1, 2, 3
P_SURE_SUCCESS, P_SURE_FAILURE, P_THETA_MAX, P_RHO = 4, 5, 6, 7
P_PROGRESS, P_TRAVEL, P_BONUS, P_DROP, P_NOOP = 8, 9, 10, 11, 12
N_PARAMS = 13

F_REWARD, F_STEP_COST, F_PREVIOUS = 0, 1, 2
O_TERMINATED, O_TRUNCATED, O_SUCCESS, O_FEASIBLE, O_DROPPED, O_DEAD_END, O_PENDING = range(7)
N_FLAGS = 7


@njit
def _reset_row(i, goal, st, fs, masks, obs, steps, costs, model):
    """``LatticeEngine.initial_arrays(goal)`` then ``refresh`` into row ``i``."""
    flags3, flags2, per_sample, _, q2, q3, features, scalars = model
    st[i, kern.K] = 0
    for f in range(3):
        st[i, kern.C0 + f] = -1
        st[i, kern.P0 + f] = kern.HOME
    st[i, kern.RESTING] = 1
    st[i, kern.ACTION] = 0
    fs[i, kern.THETA] = 0.0
    fs[i, kern.GOAL] = goal
    fs[i, kern.COST] = 0.0
    fs[i, kern.QUALITY] = -math.inf
    fs[i, kern.N_LEGAL] = 0.0
    fs[i, kern.THETA_SCALED] = 0.0
    fs[i, kern.GOAL_SCALED] = 0.0
    steps[i] = 0
    costs[i] = 0.0
    kern.refresh(st[i], fs[i], flags3, flags2, per_sample, q2, q3, features, scalars, masks[i], obs[i])


@njit
def _finish_row(i, success, st, fs, steps, params, out_f, out_b, outcome):
    """Termination, truncation and reward of row ``i`` once its success is known
    (``MicroHandEnv.step`` and ``RewardTerms.step``, the same operations in the same order)."""
    feasible = out_b[i, O_FEASIBLE] != 0
    action_drop = (not feasible) and params[P_DROP_ON_INFEASIBLE] != 0.0
    dropped = action_drop or outcome[i, dkern.OUT_DROPPED] != 0
    dead_end = (not success) and fs[i, kern.N_LEGAL] == 0.0
    terminated = success or dropped or dead_end
    truncated = (not terminated) and steps[i] >= params[P_MAX_STEPS]
    if params[P_TIME_LIMIT] > 0.0 and steps[i] >= params[P_TIME_LIMIT]:
        truncated = True  # gym.make's TimeLimit wrapper
    noop = (not feasible) and (not action_drop)
    if params[P_SPARSE] != 0.0:
        reward = 0.0 if success else -1.0
    else:
        before, after, goal = out_f[i, F_PREVIOUS], fs[i, kern.THETA_SCALED], fs[i, kern.GOAL_SCALED]
        reward = (params[P_PROGRESS] * ((abs(before - goal) - abs(after - goal)) * params[P_THETA_MAX])
                  - params[P_TRAVEL] * out_f[i, F_STEP_COST] / params[P_RHO])
        if success:
            reward += params[P_BONUS]
        if dropped or dead_end:
            reward -= params[P_DROP]
        if noop:
            reward -= params[P_NOOP]
        # RewardTerms.step's `+ shaping` with shaping 0.0 (not a no-op: it turns -0.0 into 0.0);
        # planner mode adds the real shaping term in the caller
        reward = reward + 0.0
    out_f[i, F_REWARD] = reward
    out_b[i, O_TERMINATED] = terminated
    out_b[i, O_TRUNCATED] = truncated
    out_b[i, O_SUCCESS] = success
    out_b[i, O_DROPPED] = dropped
    out_b[i, O_DEAD_END] = dead_end
    out_b[i, O_PENDING] = 0


@njit
def _clear_outcome(i, outcome):
    outcome[i, dkern.OUT_SLIP_FINGER] = -1
    outcome[i, dkern.OUT_SLIP_SHIFT] = 0
    outcome[i, dkern.OUT_LOST_FINGER] = -1
    outcome[i, dkern.OUT_DROPPED] = 0


@njit
def _take_draws(i, disturbance, count):
    """The next ``count`` draws of row ``i`` (``None`` of them when every setting is 0)."""
    dparams, _, _, _, draws, cursor, _, _ = disturbance
    start = cursor[i]
    for k in range(dparams.shape[0]):
        if dparams[k] > 0.0:
            cursor[i] = start + count
            break
    return draws[i, start : start + count]


@njit
def _observe_noisy(i, st, fs, obs, model, disturbance, noise_draws):
    dparams, _, frames, bounds, _, _, _, noisy = disturbance
    if dparams[dkern.D_THETA_NOISE] > 0.0 or dparams[dkern.D_CONTACT_NOISE] > 0.0:
        dkern.noisy_observation(st[i], fs[i], noise_draws, dparams, frames, bounds, model[7], obs[i], noisy[i])


@njit
def _advance_row(i, actions, autoreset, goals, st, fs, masks, obs, steps, costs, model, params, out_f, out_b,
                 disturbance):
    """One environment's share of a vector step: an autoreset to ``goals[i]``, or ``actions[i]``."""
    dparams, admissible, _, _, _, _, outcome, _ = disturbance
    _clear_outcome(i, outcome)
    if autoreset[i]:
        _reset_row(i, goals[i], st, fs, masks, obs, steps, costs, model)
        _observe_noisy(i, st, fs, obs, model, disturbance, _take_draws(i, disturbance, dkern.N_RESET_DRAWS))
        out_f[i, F_REWARD] = 0.0
        out_f[i, F_STEP_COST] = 0.0
        out_f[i, F_PREVIOUS] = fs[i, kern.THETA_SCALED]
        for k in range(N_FLAGS):
            out_b[i, k] = 0
        out_b[i, O_FEASIBLE] = 1
        return
    flags3, flags2, per_sample, attach_cost, q2, q3, features, scalars = model
    action = actions[i]
    out_f[i, F_PREVIOUS] = fs[i, kern.THETA_SCALED]
    feasible = masks[i, action] != 0
    if feasible:
        st[i, kern.ACTION] = action
        kern.step(st[i], fs[i], flags3, flags2, per_sample, attach_cost, q2, q3, features, scalars,
                  masks[i], obs[i])
        costs[i] += fs[i, kern.COST]
        out_f[i, F_STEP_COST] = fs[i, kern.COST]
    else:
        out_f[i, F_STEP_COST] = 0.0
    steps[i] += 1
    out_b[i, O_FEASIBLE] = feasible
    action_drop = (not feasible) and params[P_DROP_ON_INFEASIBLE] != 0.0
    draws = _take_draws(i, disturbance, dkern.N_STEP_DRAWS)
    # with both probabilities 0 (disturbances off or noise only) this reads no draw and changes nothing
    if not action_drop and dkern.disturb(st[i], draws, dparams, admissible, per_sample, flags2, flags3,
                                         outcome[i]):
        kern.refresh(st[i], fs[i], flags3, flags2, per_sample, q2, q3, features, scalars, masks[i], obs[i])
    _observe_noisy(i, st, fs, obs, model, disturbance, draws[dkern.N_UNIFORMS :])
    success = False
    if feasible and st[i, kern.RESTING] == 0 and outcome[i, dkern.OUT_DROPPED] == 0:
        distance = abs(fs[i, kern.THETA] - fs[i, kern.GOAL])
        if distance <= params[P_SURE_SUCCESS]:
            success = True
        elif not distance > params[P_SURE_FAILURE]:
            # decided by the caller on the float32 goals, as the single environment does
            out_b[i, O_PENDING] = 1
            return
    _finish_row(i, success, st, fs, steps, params, out_f, out_b, outcome)


@njit_parallel
def step_batch(actions, autoreset, goals, st, fs, masks, obs, steps, costs, model, params, out_f, out_b,
               disturbance):
    """Advance every environment, the rows spread over numba's threads (the caller sets how
    many; compiled as a parallel loop, it is also the fastest form on one thread)."""
    for i in numba.prange(st.shape[0]):
        _advance_row(i, actions, autoreset, goals, st, fs, masks, obs, steps, costs, model, params, out_f, out_b,
                     disturbance)


@njit
def finish_rows(rows, successes, st, fs, steps, params, out_f, out_b, outcome):
    """Complete the rows left pending by a step, given their success."""
    for n in range(rows.shape[0]):
        _finish_row(rows[n], successes[n] != 0, st, fs, steps, params, out_f, out_b, outcome)


@njit
def reset_rows(rows, goals, st, fs, masks, obs, steps, costs, model, disturbance):
    """Reset the listed rows to the resting start with goals ``goals`` (one per listed row)."""
    outcome = disturbance[6]
    for n in range(rows.shape[0]):
        i = rows[n]
        _reset_row(i, goals[n], st, fs, masks, obs, steps, costs, model)
        _clear_outcome(i, outcome)
        _observe_noisy(i, st, fs, obs, model, disturbance, _take_draws(i, disturbance, dkern.N_RESET_DRAWS))


@njit
def sample_masked(masks, uniforms, out):
    """``out[i]`` = the ``⌊uniforms[i]·m⌋``-th of the ``m`` nonzero entries of ``masks[i]``
    (``-1`` where none), i.e. uniform over the feasible actions for ``uniforms`` in [0, 1)."""
    n_actions = masks.shape[1]
    for i in range(masks.shape[0]):
        count = 0
        for a in range(n_actions):
            count += masks[i, a] != 0
        out[i] = -1
        if count == 0:
            continue
        target = min(int(uniforms[i] * count), count - 1)
        for a in range(n_actions):
            if masks[i, a] != 0:
                if target == 0:
                    out[i] = a
                    break
                target -= 1


def empty_outputs(n_envs: int) -> tuple[np.ndarray, np.ndarray]:
    """Fresh ``(out_f, out_b)`` arrays for ``n_envs`` environments."""
    return np.zeros((n_envs, 3)), np.zeros((n_envs, N_FLAGS), dtype=np.uint8)
