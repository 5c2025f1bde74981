"""numba kernels of one ``MicroHand-v0`` environment step and reset (private): the lattice
transition (:mod:`._step_kernels`), the disturbance (:mod:`._disturb_kernels`) and the rules
(:mod:`._rules`) composed once, for the single environment (:func:`step_quiet`,
:func:`step_disturbed`, :func:`restart`) and for each row of the batched one
(:mod:`._vector_kernels`).

Arguments, by name everywhere: the state ``st``, ``fs`` and the ``mask`` and ``obs`` buffers of
:mod:`._step_kernels`; the model tables ``flags3, flags2, per_sample, attach_cost, near, q2, q3,
features, scalars`` (:class:`~micromanip_env.envs.engine.StepModel`); the records ``rules`` and
``step`` of :mod:`._rules`; the disturbance arrays ``dparams, admissible, frames, bounds`` (model
and settings), ``draws`` (this step's uniforms), ``outcome`` and ``noisy`` (the noisy observation
buffer) of :mod:`._disturb_kernels`.
"""

from __future__ import annotations

import math

from .._kernels import njit
from . import _disturb_kernels as dkern
from . import _rules as rules_kern
from . import _step_kernels as kern


@njit
def clear_outcome(outcome):
    outcome[dkern.OUT_SLIP_FINGER] = -1
    outcome[dkern.OUT_SLIP_SHIFT] = 0
    outcome[dkern.OUT_LOST_FINGER] = -1
    outcome[dkern.OUT_DROPPED] = 0


@njit
def observe_noisy(st, fs, obs, scalars, dparams, frames, bounds, draws, noisy):
    """The noisy observation from the noise draws ``draws`` (when a noise level is on)."""
    if dparams[dkern.D_THETA_NOISE] > 0.0 or dparams[dkern.D_CONTACT_NOISE] > 0.0:
        dkern.noisy_observation(st, fs, draws, dparams, frames, bounds, scalars, obs, noisy)


@njit
def reset_state(goal, st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs,
                step):
    """The resting start (every finger at home, ``θ = 0``) with goal ``goal`` rad, refreshed,
    and a fresh episode record."""
    st[kern.K] = 0
    for f in range(3):
        st[kern.C0 + f] = -1
        st[kern.P0 + f] = kern.HOME
    st[kern.RESTING] = 1
    st[kern.ACTION] = 0
    fs[kern.THETA] = 0.0
    fs[kern.GOAL] = goal
    fs[kern.COST] = 0.0
    fs[kern.QUALITY] = -math.inf
    fs[kern.N_LEGAL] = 0.0
    fs[kern.THETA_SCALED] = 0.0
    fs[kern.GOAL_SCALED] = 0.0
    kern.refresh(st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs)
    rules_kern.start(step, fs)


@njit
def advance(action, st, fs, mask, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
            rules, step, dparams, admissible, frames, bounds, draws, outcome, noisy):
    """One step by ``action`` (any index of the action space; an infeasible one changes no
    state): the transition, the disturbance (compiled out when ``dparams`` is ``None``), the
    success and, when it is decided, :func:`._rules.finish`. Returns whether the success is
    left undecided (``step.pending``; the caller completes the step with
    :func:`._rules.finish_state`)."""
    step.previous_scaled_theta = fs[kern.THETA_SCALED]
    feasible = mask[action] != 0
    if feasible:
        st[kern.ACTION] = action
        kern.step(st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs)
        step.cost_so_far += fs[kern.COST]
        step.step_cost = fs[kern.COST]
    else:
        step.step_cost = 0.0
    step.steps += 1
    step.feasible = feasible
    dropped = False
    if dparams is not None:
        clear_outcome(outcome)
        action_drop = (not feasible) and rules.drop_on_infeasible
        # with both probabilities 0 (disturbances off or noise only) this reads no draw and changes nothing
        if not action_drop and dkern.disturb(st, draws, dparams, admissible, per_sample, flags2, flags3, outcome):
            kern.refresh(st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs)
        dropped = outcome[dkern.OUT_DROPPED] != 0
        if dropped:  # a dropped part is not held: the achieved goal says so (compute_reward reads it)
            obs[kern.OBS_HELD] = 0.0
        observe_noisy(st, fs, obs, scalars, dparams, frames, bounds, draws[dkern.N_UNIFORMS :], noisy)
    verdict = rules_kern.success_of(rules, feasible, st[kern.RESTING] != 0, dropped,
                                    abs(fs[kern.THETA] - fs[kern.GOAL]))
    if verdict == rules_kern.UNDECIDED:
        step.pending = True
        return True
    rules_kern.finish_state(rules, step, verdict == rules_kern.SUCCEEDED, dropped, fs)
    return False


# -- the single environment's entry points (records as one-element arrays) -------------------
@njit
def step_quiet(action, st, fs, mask, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
               rules, step):
    """:func:`advance` without disturbances."""
    return advance(action, st, fs, mask, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
                   rules[0], step[0], None, None, None, None, None, None, None)


@njit
def step_disturbed(action, st, fs, mask, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
                   rules, step, dparams, admissible, frames, bounds, draws, outcome, noisy):
    """:func:`advance` with the disturbance of the uniforms ``draws`` (``N_STEP_DRAWS``)."""
    return advance(action, st, fs, mask, obs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars,
                   rules[0], step[0], dparams, admissible, frames, bounds, draws, outcome, noisy)


@njit
def settle(rules, step, success, outcome, fs):
    """Complete a step left undecided, given its ``success``."""
    rules_kern.finish_state(rules[0], step[0], success, outcome[dkern.OUT_DROPPED] != 0, fs)


@njit
def restart(goal, st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs, step):
    """:func:`reset_state` of the single environment."""
    reset_state(goal, st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs,
                step[0])
