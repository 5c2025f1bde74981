"""Every optimal action of a demonstration's states: targets for behaviour cloning that do not
depend on how the planner breaks ties.

The planner's demonstrations hold *one* optimal action per state, picked by its deterministic
tie-breaking. Often several actions are optimal: two neighbouring contact samples of equal
cost, either finger of a symmetric grasp to detach, rolling one step or rolling to the end of
the rotation when the gait can happen at either place. Cloning the single label asks a policy to
reproduce the tie-breaking, which on a part it has not seen it cannot do, and counts a
different optimal action as an error.

:func:`optimal_actions` gives, for a lattice state and its goal, the optimal cost ``Q(s, a)`` of
every feasible action (its cost plus the planner's optimal cost-to-go from the state it leads
to) and the set of actions within rounding of the least. Bellman's equation is the test of it:
the least ``Q`` equals the planner's cost-to-go from ``s``, and the demonstrated action is in
the set. :func:`optimal_action_sets` replays a task dataset's episodes and returns the set of
every transition; :func:`agents.bc.train_bc` takes them as ``targets`` (the likelihood of the
set, ``log Σ_{a∈A*} π(a|s)``).
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from micromanip_env.files import write_atomic

__all__ = ["optimal_action_sets", "optimal_actions", "read_action_sets", "write_action_sets"]

RTOL, ATOL = 1e-9, 1e-6  #: ties: ``Q ≤ V·(1 + RTOL) + ATOL`` (µm)
FORMAT = "microhand-action-sets/1"


def optimal_actions(rules: Any, planner: Any, state: Any, theta_goal: float, mask: np.ndarray,
                    rtol: float = RTOL, atol: float = ATOL) -> tuple[np.ndarray, np.ndarray]:
    """``(optimal, q)`` of one state: ``q[a]`` the optimal cost after action ``a`` (its cost plus
    the cost-to-go from the next state; ``inf`` where ``mask[a]`` is 0 or no plan follows) and
    ``optimal`` the actions with ``q ≤ min q·(1 + rtol) + atol`` (all ``False`` if no action
    has a plan).

    :param rules: the :class:`~micromanip_env.lattice.LatticeRules` of the part.
    :param planner: its :class:`~planner.StableRotationPlanner` (the oracle ``cost_to_go``).
    :param state: a lattice state; ``mask`` its feasible actions (``info["action_mask"]``).
    """
    mask = np.asarray(mask)
    legal = np.flatnonzero(mask)
    q = np.full(mask.shape[0], np.inf)
    nexts, costs = [], []
    for a in legal.tolist():
        nxt, cost = rules.apply(state, a, theta_goal)
        nexts.append(nxt)
        costs.append(cost)
    if nexts:
        q[legal] = np.asarray(costs) + planner.cost_to_go(nexts, theta_goal)
    best = q.min()
    optimal = np.isfinite(q) & (q <= best * (1 + rtol) + atol) if np.isfinite(best) else np.zeros(q.shape, bool)
    return optimal, q


def optimal_action_sets(name: str, demos: Any, seed: int = 0, *, progress: bool = True) -> np.ndarray:
    """The optimal-action set of every transition of task ``name``'s dataset ``demos``
    (:func:`agents.demos.load_demonstrations`): int8 ``(n, n_actions)``.

    Episode ``i`` is replayed from ``reset(seed=seed + i)`` (how
    :func:`agents.tasks.record_task_dataset` recorded it) with its recorded actions; a replay
    whose observation differs from the dataset's raises ``ValueError`` (a dataset recorded
    another way, or by other code).
    """
    from tqdm.auto import tqdm

    from .expert import unwrap_microhand
    from .tasks import _expert_for, make_task_env

    env = make_task_env(name)
    experts = _expert_for(env)
    out = np.zeros(demos.masks.shape, dtype=np.int8)
    episodes = demos.episodes
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    ends = np.r_[starts[1:], len(episodes)]
    keys = sorted(demos.observations)
    for lo, hi in tqdm(list(zip(starts.tolist(), ends.tolist(), strict=True)), desc="optimal action sets",
                       unit="episode", disable=not progress):
        obs, _ = env.reset(seed=seed + int(episodes[lo]))
        experts.reset()
        for row in range(lo, hi):
            for k in keys:
                if not np.array_equal(np.asarray(obs[k], dtype=np.float32), demos.observations[k][row]):
                    raise ValueError(f"episode {int(episodes[lo])}, step {row - lo}: the replay's {k!r} observation "
                                     f"differs from the dataset's (was it recorded with seed {seed} + episode?)")
            if hasattr(experts, "expert"):  # MicroHandParts-v0: the current part's expert
                expert, base = experts.expert(), experts.base.inner
            else:
                expert, base = experts, unwrap_microhand(env)
            optimal, _ = optimal_actions(base.rules, expert.planner, base.state, base.theta_goal,
                                         demos.masks[row])
            if not optimal[demos.actions[row]]:
                raise ValueError(f"episode {int(episodes[lo])}, step {row - lo}: the demonstrated action "
                                 f"{int(demos.actions[row])} is not optimal by the planner's cost-to-go")
            out[row] = optimal
            obs, *_ = env.step(int(demos.actions[row]))
    env.close()
    return out


def _fingerprint(demos: Any) -> str:
    h = hashlib.sha256(f"{FORMAT} {RTOL!r} {ATOL!r}".encode())
    h.update(np.ascontiguousarray(demos.actions).tobytes())
    h.update(np.ascontiguousarray(demos.episodes).tobytes())
    h.update(np.ascontiguousarray(demos.masks).tobytes())
    return h.hexdigest()[:24]


def write_action_sets(path: str | Path, sets: np.ndarray, demos: Any) -> Path:
    """Write ``sets`` of ``demos`` to ``path`` (``.npz``, atomically: a failed write leaves an
    older file whole)."""
    fingerprint = _fingerprint(demos)
    return write_atomic(path, lambda fh: np.savez(fh, format=np.array(FORMAT), fingerprint=np.array(fingerprint),
                                                  sets=sets))


def read_action_sets(path: str | Path, demos: Any) -> np.ndarray | None:
    """The sets written by :func:`write_action_sets` for these ``demos``; ``None`` if the file is
    missing, of another dataset, or unreadable (corrupt)."""
    try:
        data = np.load(Path(path), allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a plain .npy array
            return None
        with data:
            if str(data["format"]) != FORMAT or str(data["fingerprint"]) != _fingerprint(demos):
                return None
            sets = data["sets"]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    if sets.shape != demos.masks.shape or np.any(sets[demos.masks == 0]):
        return None
    return sets.astype(np.int8)
