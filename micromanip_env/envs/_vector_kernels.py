"""numba kernels of the batched environment (private).

They apply the single environment's step and reset (:mod:`._env_kernels`) to every row of flat
``(N, ·)`` arrays, so one compiled call advances every environment: transition, disturbance,
action mask, observation, success, termination, truncation and reward.

Batch arrays: ``st`` (``int64[N, 9]``) and ``fs`` (``float64[N, 7]``) as in
:mod:`._step_kernels`, ``masks`` (``int8[N, n_actions]``), ``obs`` (``float32[N, 27]``, the
single environment's observation buffer per row) and ``steps`` (``N`` :data:`._rules.STEP`
records: each environment's counters and last step). The model tables ``flags3 … scalars`` and
the record ``rules`` (a one-element :data:`._rules.RULES` array) are those of the single
environment.

Disturbances (:mod:`._disturb_kernels`): ``dparams, admissible, frames, bounds`` are the single
environment's; ``draws`` (``float64[N, S]``) holds each row's stream of uniforms (filled by the
caller from that environment's generator) and ``cursor`` (``int64[N]``) the position of its next
unused draw (a step takes ``N_STEP_DRAWS``, a reset ``N_RESET_DRAWS``, and the caller refills a
row before it runs out); ``outcome`` (``int64[N, 4]``) and ``noisy`` (``float32[N, 27]``, written
only when a noise level is on) are each row's. With every setting 0 the draws are never read.
A row whose part a disturbance drops reports ``held`` = 0 in its achieved goal, as the single
environment does (:func:`._env_kernels.advance`).
"""

from __future__ import annotations

import numba

from .._kernels import njit, njit_parallel
from . import _disturb_kernels as dkern
from . import _env_kernels as ekern
from . import _rules as rules_kern


@njit
def _take_draws(i, dparams, draws, cursor, count):
    """The next ``count`` draws of row ``i`` (``None`` of them read when every setting is 0)."""
    start = cursor[i]
    for k in range(dparams.shape[0]):
        if dparams[k] > 0.0:
            cursor[i] = start + count
            break
    return draws[i, start : start + count]


@njit
def _reset_row(i, goal, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
               steps, dparams, frames, bounds, draws, cursor, outcome, noisy):
    ekern.reset_state(goal, st[i], fs[i], flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
                      masks[i], obs[i], steps[i])
    ekern.clear_outcome(outcome[i])
    ekern.observe_noisy(st[i], fs[i], obs[i], scalars, dparams, frames, bounds,
                        _take_draws(i, dparams, draws, cursor, dkern.N_RESET_DRAWS), noisy[i])


@njit
def _step_row(i, actions, autoreset, goals, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2,
              q3, features, scalars, rules, steps, dparams, admissible, frames, bounds, draws, cursor, outcome, noisy):
    """Row ``i`` of :func:`step_batch`."""
    if autoreset[i]:
        _reset_row(i, goals[i], st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features,
                   scalars, steps, dparams, frames, bounds, draws, cursor, outcome, noisy)
    else:
        ekern.advance(actions[i], st[i], fs[i], masks[i], obs[i], flags3, flags2, per_sample, attach_cost, near,
                      q2, q3, features, scalars, rules[0], steps[i], dparams, admissible, frames, bounds,
                      _take_draws(i, dparams, draws, cursor, dkern.N_STEP_DRAWS), outcome[i], noisy[i])


@njit_parallel
def step_batch(actions, autoreset, goals, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3,
               features, scalars, rules, steps, dparams, admissible, frames, bounds, draws, cursor, outcome, noisy):
    """Advance every environment: row ``i`` is reset to ``goals[i]`` where ``autoreset[i]``,
    else stepped by ``actions[i]``; the rows are spread over numba's threads (the caller sets
    how many; compiled as a parallel loop, it is also the fastest form on one thread)."""
    for i in numba.prange(st.shape[0]):  # (a record hoisted out of a parallel loop does not compile)
        _step_row(i, actions, autoreset, goals, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2,
                  q3, features, scalars, rules, steps, dparams, admissible, frames, bounds, draws, cursor, outcome,
                  noisy)


@njit
def step_batch_serial(actions, autoreset, goals, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near,
                      q2, q3, features, scalars, rules, steps, dparams, admissible, frames, bounds, draws, cursor,
                      outcome, noisy):
    """:func:`step_batch` one row after another: with detours (an :class:`~._step_kernels.AttachCosts`,
    whose pricing writes into shared dicts and which a parallel loop cannot take)."""
    for i in range(st.shape[0]):
        _step_row(i, actions, autoreset, goals, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2,
                  q3, features, scalars, rules, steps, dparams, admissible, frames, bounds, draws, cursor, outcome,
                  noisy)


@njit
def finish_rows(rows, successes, fs, rules, steps, outcome):
    """Complete the rows left pending by a step, given their success."""
    r = rules[0]
    for n in range(rows.shape[0]):
        i = rows[n]
        rules_kern.finish_state(r, steps[i], successes[n] != 0, outcome[i, dkern.OUT_DROPPED] != 0, fs[i])


@njit
def reset_rows(rows, goals, st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features,
               scalars, steps, dparams, frames, bounds, draws, cursor, outcome, noisy):
    """Reset the listed rows to the resting start with goals ``goals`` (one per listed row)."""
    for n in range(rows.shape[0]):
        _reset_row(rows[n], goals[n], st, fs, masks, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3,
                   features, scalars, steps, dparams, frames, bounds, draws, cursor, outcome, noisy)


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
