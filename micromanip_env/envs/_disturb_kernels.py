"""numba kernels of the seeded disturbances of ``MicroHand-v0`` (private).

The environment draws ``N_STEP_DRAWS`` uniforms in [0, 1) per step from its disturbance
generator (five for the slip and the loss, then four that Box–Muller turns into the noise's
four standard normals) and ``N_RESET_DRAWS`` per reset (the noise's); these kernels turn them
into the disturbance. Uniforms come off a generator in sequence however they are chunked, so
the batched environment can draw many steps' worth at once and still match the single one. ``docs/disturbances.md``
states the rules; ``tests/test_env_disturbances.py`` holds their plain Python twin.

Arrays:

- ``dparams`` (``float64[4]``): slip and loss probabilities, ``θ`` noise (rad) and contact
  noise (µm), indexed by ``D_*``.
- ``admissible`` (``uint8[l]``): sample ``j`` admits a contact (held object).
- ``frames`` (``float64[l, 4]``): per sample ``[2π s_j/L, 2π/L, t_x/ρ, t_y/ρ]`` (the contact's
  phase, the phase per µm of arc length and the unit tangent over ``ρ``).
- ``outcome`` (``int64[4]``): ``[slipping finger, samples it moved (signed), lost finger,
  dropped]``, ``-1`` for no finger, indexed by ``OUT_*``.
"""

from __future__ import annotations

import math

from .._kernels import njit
from . import _step_kernels as kern

D_SLIP, D_LOSS, D_THETA_NOISE, D_CONTACT_NOISE = range(4)
N_DPARAMS = 4
U_SLIP, U_SLIP_FINGER, U_SLIP_SHIFT, U_LOSS, U_LOSS_FINGER = range(5)
N_UNIFORMS = 5
N_NORMALS = 4  # θ, then one per finger
N_RESET_DRAWS = N_NORMALS
N_STEP_DRAWS = N_UNIFORMS + N_NORMALS
OUT_SLIP_FINGER, OUT_SLIP_SHIFT, OUT_LOST_FINGER, OUT_DROPPED = range(4)
N_OUTCOME = 4
#: the signed jumps of a slip, drawn uniformly
SLIP_SHIFTS = (-2, -1, 1, 2)


@njit
def _nth_contact(st, index):
    """The finger of the ``index``-th contact in finger order."""
    seen = 0
    for f in range(3):
        if st[kern.C0 + f] >= 0:
            if seen == index:
                return f
            seen += 1
    return -1


@njit
def _pick(u, n):
    """``⌊u·n⌋`` clipped to ``n − 1`` (uniform over ``0 … n−1`` for ``u`` in [0, 1))."""
    return min(int(u * n), n - 1)


@njit
def _slip_target(st, finger, shift, admissible, per_sample, flags2):
    """The sample finger ``finger``'s contact slides to when it jumps ``shift`` samples: step by
    step along its edge, stopping before a sample that lies on another edge (a vertex), is not
    admissible or is not separated from another contact."""
    l = per_sample.shape[0]
    j = st[kern.C0 + finger]
    edge = per_sample[j, 1]
    step = 1 if shift > 0 else -1
    for _ in range(abs(shift)):
        nxt = kern._wrap(j + step, l)
        if per_sample[nxt, 1] != edge or admissible[nxt] == 0:
            break
        clear = True
        for g in range(3):
            other = st[kern.C0 + g]
            if g != finger and other >= 0 and (flags2[nxt, other] & kern.SEPARATED) == 0:
                clear = False
        if not clear:
            break
        j = nxt
    return j


@njit
def disturb(st, uniforms, dparams, admissible, per_sample, flags2, flags3, outcome):
    """Apply a slip and then a finger loss to a held object, as the draws ``uniforms`` decide
    (read only where a probability is above 0); write ``outcome`` and return whether the
    contacts changed (the caller then refreshes)."""
    outcome[OUT_SLIP_FINGER] = -1
    outcome[OUT_SLIP_SHIFT] = 0
    outcome[OUT_LOST_FINGER] = -1
    outcome[OUT_DROPPED] = 0
    if st[kern.RESTING] != 0:
        return False
    n, _, _, _ = kern._present(st)
    if n < 2:
        return False
    changed = False
    if dparams[D_SLIP] > 0.0 and uniforms[U_SLIP] < dparams[D_SLIP]:
        finger = _nth_contact(st, _pick(uniforms[U_SLIP_FINGER], n))
        shift = SLIP_SHIFTS[_pick(uniforms[U_SLIP_SHIFT], 4)]
        j0 = st[kern.C0 + finger]
        j = _slip_target(st, finger, shift, admissible, per_sample, flags2)
        l = per_sample.shape[0]
        moved = j - j0
        if moved > 2:
            moved -= l
        elif moved < -2:
            moved += l
        outcome[OUT_SLIP_FINGER] = finger
        outcome[OUT_SLIP_SHIFT] = moved
        if moved != 0:
            st[kern.C0 + finger] = j
            changed = True
            n, a, b, c = kern._present(st)
            if not kern._stable(n, a, b, c, flags2, flags3):
                outcome[OUT_DROPPED] = 1
                return True
    if dparams[D_LOSS] > 0.0 and uniforms[U_LOSS] < dparams[D_LOSS]:
        finger = _nth_contact(st, _pick(uniforms[U_LOSS_FINGER], n))
        st[kern.P0 + finger] = st[kern.C0 + finger]  # parked where a detach would park it
        st[kern.C0 + finger] = -1
        outcome[OUT_LOST_FINGER] = finger
        changed = True
        n, a, b, c = kern._present(st)
        if not kern._stable(n, a, b, c, flags2, flags3):
            outcome[OUT_DROPPED] = 1
    return changed


@njit
def standard_normal(draws, i):
    """Normal ``i`` (0 … 3) of the Box–Muller transform of the uniforms ``draws[0:4]`` (pairs
    ``(0, 1)`` and ``(2, 3)``: ``√(−2 ln(1 − u)) · (cos, sin)(2π v)``)."""
    pair = 2 * (i // 2)
    radius = math.sqrt(-2.0 * math.log(1.0 - draws[pair]))
    angle = 2.0 * math.pi * draws[pair + 1]
    return radius * (math.cos(angle) if i % 2 == 0 else math.sin(angle))


@njit
def noisy_observation(st, fs, draws, dparams, frames, bounds, scalars, clean, noisy):
    """``noisy`` = the observation buffer ``clean`` with the ``θ`` noise ``dparams[D_THETA_NOISE]
    · z_0`` on ``cos θ, sin θ`` of the ``observation`` entry (the achieved goal stays exact: the
    reward is computed from it) and the arc-length noise
    ``dparams[D_CONTACT_NOISE] · z_{1+f}`` on the contact position (phase and finger centre) of
    each finger ``f`` in contact, ``z`` the normals of the uniforms ``draws[0:4]``;
    ``bounds[i]`` clips observation entry ``i`` to ``±bounds[i]``."""
    noisy[:] = clean
    o = kern.OBS_GOAL
    sigma_theta = dparams[D_THETA_NOISE]
    if sigma_theta > 0.0:
        theta = fs[kern.THETA] + sigma_theta * standard_normal(draws, 0)
        noisy[o], noisy[o + 1] = math.cos(theta), math.sin(theta)
    sigma_s = dparams[D_CONTACT_NOISE]
    if sigma_s > 0.0:
        for f in range(3):
            j = st[kern.C0 + f]
            if j < 0:
                continue
            shift = sigma_s * standard_normal(draws, 1 + f)  # µm along the contour
            phase = frames[j, 0] + shift * frames[j, 1]
            base = o + 3 + 5 * f
            noisy[base + 1] = math.cos(phase)
            noisy[base + 2] = math.sin(phase)
            for axis in range(2):
                i = base + 3 + axis
                value = clean[i] + shift * frames[j, 2 + axis]
                noisy[i] = min(max(value, -bounds[i - o]), bounds[i - o])
