"""Batched ``MicroHand-v0``: N environments stepped at once by compiled kernels.

``gym.make_vec("MicroHand-v0", num_envs=N, vectorization_mode="vector_entry_point", ...)``
builds a :class:`MicroHandVectorEnv`: the state of all N environments lives in flat arrays
and one numba call advances them all over the shared stability tables (the single
environment's step kernels, applied row by row). Its transitions, observations, rewards,
terminations, truncations, masks and infos are those of a ``SyncVectorEnv`` of N
``gym.make("MicroHand-v0", ...)`` copies; ``tests/test_env_vector.py`` checks it.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..lattice import LatticeState
from . import _disturb_kernels as dkern
from . import _step_kernels as kern
from . import _vector_kernels as vkern
from ._rules import step_records
from .config import MicroHandConfig
from .engine import LatticeEngine
from .micro_hand import MicroHandEnv, disturbance_generator
from .rewards import episode_rules, goal_rewards, goal_success

__all__ = ["MicroHandVectorEnv", "sample_masked_actions"]

ObsType = dict[str, np.ndarray]

#: Disturbance draws buffered per environment (64 steps' worth).
_STREAM = 64 * dkern.N_STEP_DRAWS

#: Info keys, in the single environment's order.
INFO_KEYS = ("is_success", "cost_so_far", "step_cost", "grasp_quality", "contacts", "resting", "theta",
             "feasible", "dropped", "dead_end", "action_mask", "previous_scaled_theta", "shaping")


def sample_masked_actions(masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One action per row, uniform over that row's feasible actions (``-1`` where none).

    :param masks: ``(N, n_actions)`` masks (``info["action_mask"]`` of a vector env).
    :param rng: draws the ``N`` uniforms, in one call.
    :return: ``int64`` array ``(N,)``.
    """
    masks = np.ascontiguousarray(masks)
    if masks.ndim != 2:
        raise ValueError(f"masks must be a (N, n_actions) array, got shape {masks.shape}")
    out = np.empty(masks.shape[0], dtype=np.int64)
    vkern.sample_masked(masks, rng.random(masks.shape[0]), out)
    return out


class MicroHandVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`MicroHandEnv` (one configuration) stepped together.

    ## Semantics

    Everything is that of ``gymnasium.vector.SyncVectorEnv`` over ``num_envs`` copies of
    ``gym.make(env_id, **kwargs)``, with autoreset mode ``NEXT_STEP``
    (``metadata["autoreset_mode"]``): after a step where environment ``i`` terminated or
    truncated, the next :meth:`step` ignores ``actions[i]``, resets environment ``i`` (a new
    ``θ_goal`` from its own generator) and returns its reset observation with reward ``0``,
    ``terminated = truncated = False`` and the reset info.

    - Seeding: ``reset(seed=s)`` seeds environment ``i`` with ``s + i``, ``reset(seed=[s_0,
      …])`` with ``s_i`` (``None``: keep its generator), so environment ``i`` plays the episodes
      of a single environment reset with that seed. Each environment draws its goals from its
      own ``np.random.Generator`` (:attr:`np_random`).
    - ``reset(options=...)``: ``theta_goal`` (rad, one value for every environment, or one per
      environment) and ``reset_mask`` (``bool`` ``(num_envs,)``: reset only those; the others
      keep their state and their observation rows, and their info entries are masked out).
    - Actions: an integer array ``(num_envs,)`` of ``Discrete(7 + 3l)`` indices
      (:attr:`single_action_space`); an index outside the space raises ``ValueError`` naming the
      environments (indices of environments being autoreset are ignored, as
      ``SyncVectorEnv`` ignores them). Infeasible actions follow ``infeasible_action``.
    - Observations: the batched ``Dict`` of :attr:`single_observation_space`, each entry
      ``float32`` ``(num_envs, dim)``.
    - Rewards: every ``reward_mode`` (``sparse``, ``dense``, ``planner``); ``planner`` looks up
      the shared planner potential of each stepped environment.
    - Infos: a dict of arrays, each key ``k`` with its ``_k`` mask (Gymnasium's vector
      convention), the keys of the single environment's info. ``action_mask`` is ``int8``
      ``(num_envs, n_actions)``; ``contacts`` is ``int64`` ``(num_envs, 3)``, ``-1`` for a free
      finger (``SyncVectorEnv`` holds the single environment's tuples, ``None`` for free).
    - :meth:`action_masks` gives the current ``(num_envs, n_actions)`` ``int8`` masks.
    - Disturbances (``slip_probability``, ``loss_probability``, ``theta_noise``,
      ``contact_noise``; off by default): those of the single environment, environment ``i``
      drawing from its own disturbance generator (seeded with ``s_i`` as the single
      environment's is); ``infos["disturbance"]`` holds ``slip_finger``, ``slip``,
      ``lost_finger`` (``int64``) and ``dropped`` (``bool``), each with its mask.
    - ``max_episode_steps`` as a keyword acts as ``gym.make``'s ``TimeLimit`` (it can only shorten
      episodes); the configuration field of that name sets the environment's own limit.
    - ``render_mode="rgb_array"``: :meth:`render` returns one picture per environment.

    :param num_envs: number of environments (≥ 1).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param config: a :class:`MicroHandConfig`, a mapping or a YAML path (as for the single env).
    :param max_episode_steps: ``TimeLimit`` steps (``None``: the configuration's limit only).
    :param threads: numba threads a step spreads the environments over (default 1: on a busy
        machine one thread is the fastest; more pay on idle cores and large ``num_envs``, and
        with numba's OpenMP layer on a shared machine want ``OMP_WAIT_POLICY=passive``).
    :param overrides: fields of :class:`MicroHandConfig`.

    >>> import gymnasium as gym
    >>> envs = gym.make_vec("MicroHand-v0", num_envs=4, vectorization_mode="vector_entry_point", object="b")
    >>> envs.single_action_space, envs.action_space
    (Discrete(223), MultiDiscrete([223 223 223 223]))
    >>> obs, infos = envs.reset(seed=0)
    >>> obs["observation"].shape, obs["observation"].dtype, envs.action_masks().shape
    ((4, 19), dtype('float32'), (4, 223))
    >>> obs, rewards, terminated, truncated, infos = envs.step(sample_masked_actions(
    ...     infos["action_mask"], np.random.default_rng(0)))
    >>> rewards.dtype, terminated.dtype, infos["contacts"].shape
    (dtype('float64'), dtype('bool'), (4, 3))
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self, num_envs: int = 1, render_mode: str | None = None,
        config: MicroHandConfig | Mapping[str, Any] | str | Path | None = None,
        max_episode_steps: int | None = None, threads: int = 1, **overrides: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer ≥ 1, got {num_envs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None for the vector env, got {render_mode!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, numbers.Integral)
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be an integer ≥ 1 or None, got {max_episode_steps!r}")
        most = numba.config.NUMBA_NUM_THREADS
        if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or not 1 <= threads <= most:
            raise ValueError(f"threads must be an integer in [1, {most}], got {threads!r}")
        self._single = MicroHandEnv(config=config, **overrides)  # spaces, rewards, shared engine
        cfg = self._single.config
        self.config = cfg
        self.num_envs = n = int(num_envs)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata)
        self._engine: LatticeEngine = self._single._engine
        self.single_action_space = self._single.action_space
        self.single_observation_space = self._single.observation_space
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._n_actions = self._engine.n_actions
        self._model = self._single._model
        self._refresh_tables = self._model.refresh_tables
        self._theta_max = self._single._theta_max
        self._rules = episode_rules(cfg, self._theta_max, self._engine.rho, max_episode_steps)
        self._potential_of = self._single._planner_potential
        self._st = np.zeros((n, kern.N_INTS), dtype=np.int64)
        self._fs = np.zeros((n, kern.N_FLOATS))
        self._masks = np.zeros((n, self._n_actions), dtype=np.int8)
        self._obs = np.zeros((n, kern.OBS_GOAL + self._single.observation_space["observation"].shape[0]),
                             dtype=np.float32)
        #: each environment's episode counters and last step (``_rules.STEP`` records)
        self._records = step_records(n)
        self._potentials = np.zeros(n)
        self._autoreset = np.zeros(n, dtype=bool)
        self._goals = np.zeros(n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._rng_seeds: list[int | None] = [None] * n
        self._threads = threads
        self._needs_reset = True
        self._renderer: Any = None
        self._disturbed = cfg.disturbed
        self._noisy = self._single._noisy
        self._disturb_rngs: list[np.random.Generator | None] = [None] * n
        #: each environment's stream of disturbance uniforms and the position of its next unused one
        self._draws = np.zeros((n, _STREAM if self._disturbed else dkern.N_STEP_DRAWS))
        self._cursor = np.full(n, self._draws.shape[1], dtype=np.int64)
        self._outcome = np.zeros((n, dkern.N_OUTCOME), dtype=np.int64)
        self._noisy_obs = np.zeros_like(self._obs)
        self._dparams = self._single._dparams
        self._obs_bound = self._single._obs_bound
        self._reset_rows(np.arange(n), np.zeros(n))

    def _reset_rows(self, rows: np.ndarray, goals: np.ndarray) -> None:
        vkern.reset_rows(rows, goals, self._st, self._fs, self._masks, self._obs, *self._refresh_tables,
                         self._records, self._dparams, self._engine.frames, self._obs_bound, self._draws,
                         self._cursor, self._outcome, self._noisy_obs)

    # -- public views ------------------------------------------------------------------------
    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """Each environment's generator of goals (unseeded ones are seeded from entropy)."""
        return tuple(self._rng(i) for i in range(self.num_envs))

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """Each environment's seed (``-1`` where a generator was set without one)."""
        for i in range(self.num_envs):
            self._rng(i)
        return tuple(-1 if s is None else int(s) for s in self._rng_seeds)

    @property
    def theta_goal(self) -> np.ndarray:
        """Each environment's goal orientation, rad."""
        return self._fs[:, kern.GOAL].copy()

    @property
    def cost_so_far(self) -> np.ndarray:
        """Each environment's episode cost so far, µm."""
        return self._records["cost_so_far"].copy()

    def state(self, index: int) -> LatticeState:
        """The lattice configuration of environment ``index``."""
        if not 0 <= index < self.num_envs:
            raise IndexError(f"environment index {index} outside [0, {self.num_envs - 1}]")
        return LatticeEngine.to_state(self._st[index], self._fs[index])

    def action_masks(self) -> np.ndarray:
        """``int8`` ``(num_envs, n_actions)`` masks of the feasible actions."""
        return self._masks.copy()

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """:meth:`MicroHandEnv.compute_reward` of the shared configuration (goals with leading
        batch dimensions; ``info`` one dict or one dict per goal)."""
        return goal_rewards(self._rules, achieved_goal, desired_goal, info)

    # -- episode -----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None,
    ) -> tuple[ObsType, dict[str, Any]]:
        """Reset every environment (or those of ``options["reset_mask"]``); see the class
        docstring for the seeds and options."""
        n = self.num_envs
        seeds = self._seed_list(seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"theta_goal", "reset_mask"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: ['reset_mask', 'theta_goal']")
        reset_mask = self._check_reset_mask(options.get("reset_mask"))
        rows = np.arange(n) if reset_mask is None else np.flatnonzero(reset_mask)
        goals = self._option_goals(options["theta_goal"]) if "theta_goal" in options else None
        for i in rows.tolist():
            if seeds[i] is not None:
                self._rngs[i], self._rng_seeds[i] = seeding.np_random(int(seeds[i]))
                self._disturb_rngs[i] = disturbance_generator(int(seeds[i]))
                self._cursor[i] = self._draws.shape[1]  # the old stream's draws are dropped
            if goals is None:
                self._goals[i] = self._draw_goal(i)
            else:
                self._goals[i] = goals[i]
        if self._disturbed:
            self._refill(rows, dkern.N_RESET_DRAWS)
        self._reset_rows(rows, self._goals[rows])
        self._autoreset[rows] = False
        self._needs_reset = False
        if self._potential_of is not None:
            for i in rows.tolist():
                self._potentials[i] = self._potential_of(self.state(i), float(self._fs[i, kern.GOAL]))
        return self._observation(), self._infos(np.zeros(n), reset_mask)

    def step(self, actions: Any) -> tuple[ObsType, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every environment by its action (autoresetting those that ended at the
        previous step). Returns batched ``(obs, rewards, terminated, truncated, infos)``."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call step() before calling reset()")
        chosen = self._check_actions(actions)
        autoreset = self._autoreset
        restarted = np.flatnonzero(autoreset).tolist()
        for i in restarted:
            self._goals[i] = self._draw_goal(i)
        if self._disturbed:
            self._refill(np.arange(self.num_envs), np.where(autoreset, dkern.N_RESET_DRAWS, dkern.N_STEP_DRAWS))
        records, engine = self._records, self._engine
        previous = numba.get_num_threads()
        numba.set_num_threads(self._threads)
        try:
            step = vkern.step_batch_serial if engine.rules.finger_detours else vkern.step_batch
            step(chosen, autoreset, self._goals, self._st, self._fs, self._masks, self._obs,
                 *self._model, self._rules, records, self._dparams, engine.admissible, engine.frames,
                 self._obs_bound, self._draws, self._cursor, self._outcome, self._noisy_obs)
        finally:
            numba.set_num_threads(previous)
        pending = np.flatnonzero(records["pending"])
        if pending.size:
            self._finish_pending(pending)
        rewards = records["reward"].copy()
        terminated = records["terminated"].copy()
        truncated = records["truncated"].copy()
        shaping = np.zeros(self.num_envs)
        if self._potential_of is not None:
            self._shape(rewards, shaping, terminated, autoreset, restarted)
        infos = self._infos(shaping, None)
        self._autoreset = terminated | truncated
        return self._observation(), rewards, terminated, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` picture per environment."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; use render_mode='rgb_array'")
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self._single.rules, mode="rgb_array", fps=self.metadata["render_fps"])
        return tuple(
            self._renderer.draw(self.state(i), float(self._fs[i, kern.GOAL]),
                                float(self._records["cost_so_far"][i]), int(self._records["steps"][i]))
            for i in range(self.num_envs)
        )

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- internals ---------------------------------------------------------------------------
    def _rng(self, i: int) -> np.random.Generator:
        rng = self._rngs[i]
        if rng is None:
            rng, self._rng_seeds[i] = seeding.np_random()
            self._rngs[i] = rng
        return rng

    def _disturb_rng(self, i: int) -> np.random.Generator:
        rng = self._disturb_rngs[i]
        if rng is None:
            rng = self._disturb_rngs[i] = disturbance_generator(None)
        return rng

    def _refill(self, rows: np.ndarray, need: int | np.ndarray) -> None:
        """Make sure each of ``rows`` has ``need`` unused draws: a row running short keeps its
        unused draws and appends new ones from its generator (the uniforms are the ones the
        single environment draws step by step, however they are chunked)."""
        size = self._draws.shape[1]
        short = rows[self._cursor[rows] + need > size]
        for i in short.tolist():
            start = int(self._cursor[i])
            kept = size - start
            self._draws[i, :kept] = self._draws[i, start:].copy()
            self._disturb_rng(i).random(out=self._draws[i, kept:])
            self._cursor[i] = 0

    def _draw_goal(self, i: int) -> float:
        low, high = self.config.goal_range
        return float(self._rng(i).uniform(low, high))

    def _seed_list(self, seed: Any) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        if isinstance(seed, str) or not isinstance(seed, Sequence | np.ndarray):
            raise TypeError(f"seed must be an int, a list of {n} ints/None or None, got {seed!r}")
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"a list of seeds must have num_envs={n} entries, got {len(seeds)}")
        return seeds

    def _check_reset_mask(self, mask: Any) -> np.ndarray | None:
        if mask is None:
            return None
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},)")
        if not mask.any():
            raise ValueError("options['reset_mask'] must select at least one environment")
        return mask

    def _option_goals(self, value: Any) -> np.ndarray:
        goals = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.num_envs,)).copy()
        bound = self.config.goal_bound
        bad = ~(np.isfinite(goals) & (np.abs(goals) <= bound + 1e-12))
        if bad.any():
            raise ValueError(f"theta_goal {goals[bad][0]} rad outside ±{bound} (widen goal_range)")
        return goals

    def _check_actions(self, actions: Any) -> np.ndarray:
        chosen = np.asarray(actions)
        if chosen.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {chosen.shape}")
        if not np.issubdtype(chosen.dtype, np.integer):
            raise TypeError(f"actions must be integers in [0, {self._n_actions - 1}], got dtype {chosen.dtype}")
        chosen = np.ascontiguousarray(chosen, dtype=np.int64)
        bad = ((chosen < 0) | (chosen >= self._n_actions)) & ~self._autoreset
        if bad.any():
            where = np.flatnonzero(bad)
            raise ValueError(
                f"action(s) {chosen[where[:5]].tolist()} of environment(s) {where[:5].tolist()} "
                f"outside the action space Discrete({self._n_actions}); valid actions are "
                f"0 … {self._n_actions - 1}"
            )
        return chosen

    def _finish_pending(self, rows: np.ndarray) -> None:
        """Decide the success of rows near the tolerance on the float32 goals, as
        :meth:`MicroHandEnv._goal_reached` does, and complete them."""
        tol = self.config.goal_tolerance
        successes = np.array(
            [bool(goal_success(self._obs[i, 0:4], self._obs[i, 4:8], tol, self._theta_max)) for i in rows.tolist()],
            dtype=np.uint8,
        )
        vkern.finish_rows(rows, successes, self._fs, self._rules, self._records, self._outcome)

    def _shape(self, rewards: np.ndarray, shaping: np.ndarray, terminated: np.ndarray,
               autoreset: np.ndarray, restarted: list[int]) -> None:
        """Planner mode: add ``γ·Φ(s') − Φ(s)`` to the stepped environments' rewards and
        restart the potential of the reset ones."""
        potential = self._potential_of
        assert potential is not None
        gamma = self.config.gamma
        goals = self._fs[:, kern.GOAL]
        stepped = np.flatnonzero(~autoreset)
        live = stepped[~terminated[stepped]]
        rows = np.concatenate([live, np.asarray(restarted, dtype=np.int64)])
        values = potential.many([self.state(i) for i in rows.tolist()], goals[rows]) if len(rows) else np.zeros(0)
        new = np.zeros(self.num_envs)
        new[rows] = values
        shaping[stepped] = gamma * new[stepped] - self._potentials[stepped]
        self._potentials[stepped] = new[stepped]
        rewards[stepped] = rewards[stepped] + shaping[stepped]
        restarted_rows = rows[len(live):]
        self._potentials[restarted_rows] = values[len(live):]

    def _observation(self) -> ObsType:
        buf = self._noisy_obs if self._noisy else self._obs
        return {"achieved_goal": buf[:, 0:4].copy(), "desired_goal": buf[:, 4:8].copy(),
                "observation": buf[:, kern.OBS_GOAL:].copy()}

    def _infos(self, shaping: np.ndarray, rows: np.ndarray | None) -> dict[str, Any]:
        """The info arrays; ``rows`` (a bool mask) keeps only those environments' entries."""
        st, fs, records = self._st, self._fs, self._records
        values = (
            records["success"].copy(), records["cost_so_far"].copy(), records["step_cost"].copy(),
            fs[:, kern.QUALITY].copy(), st[:, kern.C0 : kern.C0 + 3].copy(), st[:, kern.RESTING] != 0,
            fs[:, kern.THETA].copy(), records["feasible"].copy(), records["dropped"].copy(),
            records["dead_end"].copy(), self._masks.copy(), records["previous_scaled_theta"].copy(), shaping,
        )
        present = np.ones(self.num_envs, dtype=bool) if rows is None else rows
        infos: dict[str, Any] = {}
        for key, value in zip(INFO_KEYS, values, strict=True):
            if rows is not None:
                value[~rows] = 0
            infos[key] = value
            infos[f"_{key}"] = present.copy()
        if self._disturbed:
            outcome = self._outcome
            disturbance: dict[str, Any] = {}
            for key, value in (("slip_finger", outcome[:, dkern.OUT_SLIP_FINGER].copy()),
                               ("slip", outcome[:, dkern.OUT_SLIP_SHIFT].copy()),
                               ("lost_finger", outcome[:, dkern.OUT_LOST_FINGER].copy()),
                               ("dropped", outcome[:, dkern.OUT_DROPPED] != 0)):
                if rows is not None:
                    value[~rows] = 0
                disturbance[key] = value
                disturbance[f"_{key}"] = present.copy()
            infos["disturbance"] = disturbance
            infos["_disturbance"] = present.copy()
        return infos
