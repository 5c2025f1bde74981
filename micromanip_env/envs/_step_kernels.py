"""numba kernels of one environment step over the lattice tables (private).

They implement :class:`micromanip_env.lattice.LatticeRules` (the reference twin, compared with
them in the tests) on flat arrays, so a step is one compiled call with no Python allocation.

State arrays:

- ``st`` (``int64[9]``): ``[k, c0, c1, c2, p0, p1, p2, resting, action]``: orientation index,
  each finger's contact sample (``-1`` free), each finger's park code (``-1`` home, ``j``
  backed off from sample ``j``, ``-2`` in contact), resting flag, and the action to apply
  (passed in the array: a Python int argument costs more to dispatch than the whole step).
- ``fs`` (``float64[7]``): ``[θ, θ_goal, last cost, grasp quality, number of legal actions,
  θ/θ_max and θ_goal/θ_max as the observation holds them (float32 values)]``.

Model arrays: ``flags3[a, b, c]`` (bits ``STABLE``, ``DETACH``, ``PICKUP`` of the 3-finger
tables), ``flags2[a, b]`` (``STABLE``, ``PICKUP``, ``SEPARATED``), ``per_sample[j] =
[accessible, edge, resting detach clear]``, ``attach_cost[resting, park row, j]`` (µm; with
detours an :class:`AttachCosts`, which prices the attaches around the other fingers),
``near[place, place]`` (:attr:`micromanip_env.lattice.LatticeRules.near`: fingers closer than
``2r``, back-offs passing within ``2r``; places are the rows of ``features``), the quality tables,
``features[row] = [flag, cos, sin, x/ρ, y/ρ]`` (rows: ``j`` in contact at ``j``, ``l + j``
parked after ``j``, ``2l + f`` finger ``f`` at home) and ``scalars`` (see ``SC_*``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import types
from numba.extending import overload

from .._kernels import njit
from .._path_kernels import DetourModel, attach_possible, price_attach
from ..lattice import GOAL_EPS

STABLE, DETACH_OK, PICKUP, SEPARATED = 1, 2, 4, 8
CLOSE, BACKOFF = 1, 2  #: bits of ``near`` (:data:`micromanip_env.lattice.CLOSE`, ``BACKOFF``)
K, C0, P0, RESTING, ACTION = 0, 1, 4, 7, 8
N_INTS = 9
THETA, GOAL, COST, QUALITY, N_LEGAL, THETA_SCALED, GOAL_SCALED = range(7)
N_FLOATS = 7
IN_CONTACT, HOME = -2, -1
SC_DTHETA, SC_RHO, SC_W_ROT, SC_DETACH, SC_Q_SCALE, SC_Q_LOW, SC_Q_HIGH, SC_THETA_MAX = range(8)
N_SCALARS = 8
OBS_GOAL = 8  # obs buffer: achieved_goal[0:4], desired_goal[4:8], observation[8:]
OBS_HELD = 3  # obs buffer: achieved_goal's held flag


@njit
def _wrap(j, l):
    if j < 0:
        return j + l
    if j >= l:
        return j - l
    return j


@njit
def _present(st):
    """Number of contacts and the contact samples in finger order."""
    n, a, b, c = 0, -1, -1, -1
    for f in range(3):
        j = st[C0 + f]
        if j >= 0:
            if n == 0:
                a = j
            elif n == 1:
                b = j
            else:
                c = j
            n += 1
    return n, a, b, c


@njit
def _stable(n, a, b, c, flags2, flags3):
    if n == 2:
        return (flags2[a, b] & STABLE) != 0
    if n == 3:
        return (flags3[a, b, c] & STABLE) != 0
    return False


@njit
def _place(st, f, l):
    """Row of ``near`` (and ``features``) where finger ``f`` is: its contact sample, ``l + j``
    parked after sample ``j``, ``2l + f`` at home."""
    j = st[C0 + f]
    if j >= 0:
        return j
    code = st[P0 + f]
    return 2 * l + f if code == HOME else l + code


@njit
def _near_parked(st, j, near, bit, skip, l):
    """Some free finger other than ``skip`` is at a place ``q`` with ``near[j, q] & bit``."""
    for g in range(3):  # noqa: SIM110 (a plain loop compiles; any() over a generator does not)
        if g != skip and st[C0 + g] < 0 and (near[j, _place(st, g, l)] & bit) != 0:
            return True
    return False


@njit
def _can_roll(st, direction, flags2, flags3, per_sample, near):
    """``LatticeRules.can_roll`` of the current contacts: stable, on the same edges, and no
    contact finger within ``2r`` of a parked finger after the step."""
    n, a, b, c = _present(st)
    if n < 2 or not _stable(n, a, b, c, flags2, flags3):
        return False
    l = per_sample.shape[0]
    a2, b2, c2 = _wrap(a - direction, l), _wrap(b - direction, l), -1
    if per_sample[a, 1] != per_sample[a2, 1] or per_sample[b, 1] != per_sample[b2, 1]:
        return False
    if n == 3:
        c2 = _wrap(c - direction, l)
        if per_sample[c, 1] != per_sample[c2, 1]:
            return False
    elif _near_parked(st, a2, near, CLOSE, -1, l) or _near_parked(st, b2, near, CLOSE, -1, l):
        return False
    return _stable(n, a2, b2, c2, flags2, flags3)


@njit
def _roll(st, fs, direction, dtheta, l):
    for f in range(3):
        j = st[C0 + f]
        if j >= 0:
            st[C0 + f] = _wrap(j - direction, l)
    st[K] += direction
    fs[THETA] = st[K] * dtheta


class AttachCosts(NamedTuple):
    """The attach costs the kernels read (``attach_cost``): the tabulated ``table[resting,
    park row, j]`` (µm), and with ``detours`` the two :class:`~micromanip_env._path_kernels.DetourModel`
    (held, resting) that price an attach around the other two fingers
    (:func:`~micromanip_env._path_kernels.price_attach`, as the planners)."""

    table: np.ndarray
    detours: bool
    held: DetourModel
    resting: DetourModel


def attach_price(attach_cost, st, finger, row, j):
    """The cost of attaching free ``finger`` (park row ``row``) at ``j``, µm (``inf``: no path):
    ``attach_cost`` the tabulated ``[resting, park row, j]`` array, or an :class:`AttachCosts`
    that prices the path around the other two fingers (compiled per type, see below)."""
    raise NotImplementedError("attach_price runs compiled only")  # pragma: no cover


@overload(attach_price, jit_options={"cache": True})
def _attach_price(attach_cost, st, finger, row, j):
    if isinstance(attach_cost, types.Array):
        def tabulated(attach_cost, st, finger, row, j):
            return attach_cost[1 if st[RESTING] != 0 else 0, row, j]

        return tabulated

    def around_fingers(attach_cost, st, finger, row, j):
        resting = st[RESTING] != 0
        base = attach_cost.table[1 if resting else 0, row, j]
        if not attach_cost.detours or base == math.inf:
            return base
        a, b = _other_places(st, finger, attach_cost.table.shape[2])
        return price_attach(attach_cost.resting if resting else attach_cost.held, row, j, a, b)

    return around_fingers


@njit
def _other_places(st, finger, l):
    """The places of the two fingers other than ``finger`` (the rows of the detour tables)."""
    a, b = (1, 2) if finger == 0 else ((0, 2) if finger == 1 else (0, 1))
    return _place(st, a, l), _place(st, b, l)


def attach_open(attach_cost, st, finger, row, j):
    """Whether free ``finger`` (park row ``row``) has a path to ``j``: a finite
    :func:`attach_price`, priced only where the geometry does not tell
    (:func:`~micromanip_env._path_kernels.attach_possible`)."""
    raise NotImplementedError("attach_open runs compiled only")  # pragma: no cover


@overload(attach_open, jit_options={"cache": True})
def _attach_open(attach_cost, st, finger, row, j):
    if isinstance(attach_cost, types.Array):
        def tabulated(attach_cost, st, finger, row, j):
            return attach_cost[1 if st[RESTING] != 0 else 0, row, j] < math.inf

        return tabulated

    def around_fingers(attach_cost, st, finger, row, j):
        resting = st[RESTING] != 0
        if not attach_cost.detours:
            return attach_cost.table[1 if resting else 0, row, j] < math.inf
        a, b = _other_places(st, finger, attach_cost.table.shape[2])
        return attach_possible(attach_cost.resting if resting else attach_cost.held, row, j, a, b)

    return around_fingers


@njit
def _attach_allowed(st, flags2, flags3, per_sample, attach_cost, near, finger, row, out, offset):
    """Write the attach mask of free finger ``finger`` parked at park row ``row`` into
    ``out[offset : offset + l]`` and return its number of legal samples: the samples the
    grasp allows that its path reaches (a finite ``attach_cost``), not within ``2r`` of another
    parked finger."""
    l = per_sample.shape[0]
    n, a, b, _ = _present(st)
    count = 0
    if st[RESTING] != 0:
        for j in range(l):
            ok = per_sample[j, 0] != 0
            if ok and n >= 1:
                ok = (flags2[a, j] & SEPARATED) != 0
            if ok and n >= 2:
                ok = (flags2[b, j] & SEPARATED) != 0
            if ok and n < 2:
                ok = not _near_parked(st, j, near, CLOSE, finger, l)
            if ok:
                ok = attach_open(attach_cost, st, finger, row, j)
            out[offset + j] = 1 if ok else 0
            count += 1 if ok else 0
        return count
    if n != 2 or (flags2[a, b] & STABLE) == 0:
        return 0
    for j in range(l):
        ok = (flags3[a, b, j] & STABLE) != 0 and attach_open(attach_cost, st, finger, row, j)
        out[offset + j] = 1 if ok else 0
        count += 1 if ok else 0
    return count


@njit
def refresh(st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs):
    """Recompute the action mask, the grasp quality and the observation of the state."""
    l = per_sample.shape[0]
    mask[:] = 0
    n, a, b, c = _present(st)
    resting = st[RESTING] != 0
    legal = 0
    if resting:
        if n == 2:
            mask[0] = 1 if (flags2[a, b] & PICKUP) != 0 else 0
        elif n == 3:
            mask[0] = 1 if (flags3[a, b, c] & PICKUP) != 0 else 0
        legal += mask[0]
    else:
        for slot, direction in ((1, 1), (2, -1)):
            if _can_roll(st, direction, flags2, flags3, per_sample, near):
                mask[slot] = 1
                legal += 1
        delta = fs[GOAL] - fs[THETA]
        # rotate_toward moves iff the first roll step toward the goal is legal
        if n >= 2 and abs(delta) > GOAL_EPS and mask[1 if delta > 0 else 2] != 0:
            mask[3] = 1
            legal += 1
    three_stable = n == 3 and (flags3[a, b, c] & STABLE) != 0
    for f in range(3):
        j = st[C0 + f]
        if j >= 0:
            ok = resting and per_sample[j, 2] != 0
            if ok:  # the back-off passes no other finger within 2r
                for g in range(3):
                    if g != f and (near[j, _place(st, g, l)] & BACKOFF) != 0:
                        ok = False
            if not resting and three_stable:
                r0, r1 = -1, -1
                for g in range(3):
                    if g != f:
                        if r0 < 0:
                            r0 = st[C0 + g]
                        else:
                            r1 = st[C0 + g]
                ok = (flags3[r0, r1, j] & DETACH_OK) != 0
            if ok:
                mask[4 + f] = 1
                legal += 1
        else:
            start = 7 + f * l
            code = st[P0 + f]
            legal += _attach_allowed(st, flags2, flags3, per_sample, attach_cost, near, f,
                                     l + f if code == HOME else code, mask, start)
    fs[N_LEGAL] = legal
    quality = -math.inf
    if n == 2:
        quality = q2[a, b]
    elif n == 3:
        quality = q3[a, b, c]
    fs[QUALITY] = quality
    _observe(st, fs, features, scalars, obs, quality)


@njit
def _observe(st, fs, features, scalars, obs, quality):
    l = (features.shape[0] - 3) // 2
    theta, goal, theta_max = fs[THETA], fs[GOAL], scalars[SC_THETA_MAX]
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    held = 0.0 if st[RESTING] != 0 else 1.0
    obs[0], obs[1] = cos_t, sin_t
    obs[2] = min(max(theta / theta_max, -1.0), 1.0)
    obs[OBS_HELD] = held
    obs[4], obs[5] = math.cos(goal), math.sin(goal)
    obs[6] = min(max(goal / theta_max, -1.0), 1.0)
    obs[7] = 1.0
    fs[THETA_SCALED] = obs[2]
    fs[GOAL_SCALED] = obs[6]
    o = OBS_GOAL
    obs[o], obs[o + 1], obs[o + 2] = cos_t, sin_t, 1.0 - held
    for f in range(3):
        j = st[C0 + f]
        if j >= 0:
            row = j
        elif st[P0 + f] == HOME:
            row = 2 * l + f
        else:
            row = l + st[P0 + f]
        for i in range(5):
            obs[o + 3 + 5 * f + i] = features[row, i]
    q = quality * scalars[SC_Q_SCALE]
    if not q >= scalars[SC_Q_LOW]:  # also -inf and nan
        q = scalars[SC_Q_LOW]
    obs[o + 18] = min(q, scalars[SC_Q_HIGH])


@njit
def step(st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs):
    """Apply the legal action ``st[ACTION]`` (``mask[action] == 1``, the caller checks) and
    refresh."""
    action = st[ACTION]
    l = per_sample.shape[0]
    dtheta = scalars[SC_DTHETA]
    rot_weight = scalars[SC_W_ROT] * scalars[SC_RHO]
    if action == 0:
        st[RESTING] = 0
        fs[COST] = 0.0
    elif action == 1 or action == 2:
        _roll(st, fs, 1 if action == 1 else -1, dtheta, l)
        fs[COST] = rot_weight * abs(dtheta)
    elif action == 3:
        start = fs[THETA]
        goal = fs[GOAL]
        direction = 1 if goal - start > 0 else -1
        for _ in range(l + 1):
            remaining = direction * (goal - fs[THETA])
            if not _can_roll(st, direction, flags2, flags3, per_sample, near):
                break
            if remaining <= dtheta:
                fs[THETA] = goal
                break
            _roll(st, fs, direction, dtheta, l)
        fs[COST] = rot_weight * abs(fs[THETA] - start)
    elif action < 7:
        f = action - 4
        st[P0 + f] = st[C0 + f]
        st[C0 + f] = -1
        fs[COST] = scalars[SC_DETACH]
    else:
        f = (action - 7) // l
        j = (action - 7) - f * l
        code = st[P0 + f]
        row = l + f if code == HOME else code
        fs[COST] = attach_price(attach_cost, st, f, row, j)
        st[C0 + f] = j
        st[P0 + f] = IN_CONTACT
    refresh(st, fs, flags3, flags2, per_sample, attach_cost, near, q2, q3, features, scalars, mask, obs)
