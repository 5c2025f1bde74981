"""``MicroHand-v0``: turning a planar micro-part in a three-finger adhesive hand."""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .._kernels import bind
from ..hand import HandModel
from ..lattice import GOAL_LIMIT, LatticeRules, LatticeState, check_goal
from . import _disturb_kernels as dkern
from . import _env_kernels as ekern
from . import _step_kernels as kern
from ._rules import StepRecord, step_records
from .config import MicroHandConfig
from .engine import GOAL_SIZE, OBS_SIZE, LatticeEngine, engine_for
from .rewards import PlannerPotential, episode_rules, goal_rewards, goal_success

__all__ = ["MicroHandEnv", "disturbance_generator"]

ObsType = dict[str, np.ndarray]

#: spawn key of the disturbance stream: a seed's disturbances never share draws with its goals
DISTURBANCE_STREAM = 0xD157


def disturbance_generator(seed: int | None) -> np.random.Generator:
    """The disturbance generator of an environment reset with ``seed`` (``None``: entropy), a
    stream apart from the goal generator ``seeding.np_random(seed)``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(DISTURBANCE_STREAM,))))


class MicroHandEnv(gym.Env[ObsType, np.int64]):
    """
    ## Description

    A planar micro-part (100–500 µm) lies on a substrate. A hand of three cylindrical fingers,
    each only translating, must pick it up and turn it to the goal orientation ``θ_goal``
    without ever losing it, moving the fingers as little as possible off contact. At this
    scale adhesion dominates gravity: fingers pull on the part up to the pull-off force, and
    detaching a finger drags on it. The object turns by rolling without sliding (every
    contact moves along the contour) and by finger gaiting (detach a finger, re-attach it
    elsewhere). Every transition and cost is exactly the lattice of
    :class:`micromanip_env.lattice.LatticeRules` (DESIGN §3.1), so a plan of
    ``planner.StableRotationPlanner`` executed action by action reaches ``θ_goal`` with
    ``info["cost_so_far"] == plan.cost``.

    ## Action Space

    ``Discrete(7 + 3l)`` (``l`` contour samples; ``Discrete(223)`` for object ``b``).
    ``action_masks()`` and ``info["action_mask"]`` (``int8``) mark the feasible ones.

    | Num           | Action                                                             |
    |---------------|--------------------------------------------------------------------|
    | 0             | lift the object off the substrate (needs a pick-up grasp)          |
    | 1             | rotate +1 lattice step (counter-clockwise, `dθ = ds/r`)            |
    | 2             | rotate −1 lattice step                                             |
    | 3             | rotate toward `θ_goal` as far as the grasp allows, stopping exactly |
    |               | at `θ_goal` when it lies inside the stable rotation                |
    | 4 + k         | detach finger `k` (it backs off by `C` along the normal)           |
    | 7 + k·l + j   | attach finger `k` at contour sample `j`                            |

    ## Observation Space

    A ``Dict`` (goal-conditioned convention), every entry ``float32``.

    ``observation`` (19,); ``s_i`` is finger ``i``'s contact arc length, ``L`` the perimeter,
    ``ρ`` the largest centroid–contour distance; ``c`` = the largest finger-centre coordinate
    (contact, park or home point) over ``ρ`` (≥ 2), ``q`` =
    ``3√2·max(f_po, |(f_max, µ(f_max + f_po))|)/w_hold`` (a bound of ``|ε|/w_hold``):

    | Num     | Observation                                          | Min | Max | Unit  |
    |---------|------------------------------------------------------|-----|-----|-------|
    | 0, 1    | cos θ, sin θ of the object                           | -1  | 1   | 1     |
    | 2       | the object rests on the substrate                    | 0   | 1   | flag  |
    | 3 + 5i  | finger `i` in contact                                | 0   | 1   | flag  |
    | 4 + 5i  | cos(2π s_i/L) of the contact (0 when free)           | -1  | 1   | 1     |
    | 5 + 5i  | sin(2π s_i/L) of the contact (0 when free)           | -1  | 1   | 1     |
    | 6 + 5i  | finger centre x in the object frame                  | -c  | c   | ρ     |
    | 7 + 5i  | finger centre y in the object frame                  | -c  | c   | ρ     |
    | 18      | grasp quality ε (lower bound with < 2 contacts)      | -q  | q   | w_hold|

    ``achieved_goal`` and ``desired_goal`` (4,): ``(cos θ, sin θ, θ/θ_max, held)`` with
    ``θ_max`` = ``max|goal_range| + 2π`` (``θ`` clipped to ``±θ_max``) and ``held`` = 1 once
    lifted, 0 again after a drop by a disturbance (always 1 in ``desired_goal``); bounds
    ``[-1, -1, -1, 0]`` to ``[1, 1, 1, 1]``.

    ## Rewards

    Costs ``c`` (µm) are the lattice's: detach ``C``, attach the finger's path length, rotation
    ``w_rot·ρ·|Δθ|``. Success: held (every held configuration is a stable grasp) with
    ``|θ − θ_goal| ≤ goal_tolerance``.

    - ``sparse``: ``0`` on success, else ``−1``; equal to
      ``compute_reward(obs["achieved_goal"], obs["desired_goal"], info)``.
    - ``dense`` (``MicroHand-v0``): ``progress_weight·(|θ − θ_goal| before − after)
      − travel_weight·c/ρ + success_bonus·[success] − drop_penalty·[dropped or stuck]
      − infeasible_penalty·[infeasible no-op]`` (the distances from the goals' third
      components, ``θ/θ_max``); defaults 1 per rad, 1 per ``ρ`` of cost, 10, 10, 0.1.
    - ``planner``: dense plus ``γ·Φ(s') − Φ(s)``, ``Φ = −(planner's optimal cost-to-go)/ρ``
      (``Φ = 0`` at episode end), which leaves the optimal policy unchanged.

    ``compute_reward(achieved_goal, desired_goal, info)`` returns the step reward in every
    mode, vectorised; sparse needs only the goals, dense reads the step's ``info``
    (``step_cost``, ``previous_scaled_theta``, ``dropped``, ``dead_end``, ``feasible``,
    ``shaping``), so relabelled goals get their own progress and success terms.

    ## Starting State

    The object rests on the substrate at ``θ = 0``, the fingers are at their homes (radius
    ``2ρ`` at 30°, 90°, 150°) and ``θ_goal`` is drawn uniformly from ``goal_range`` with
    ``self.np_random`` (or given by ``reset(options={"theta_goal": ...})``).

    ## Episode End

    1. Termination: success.
    2. Termination: an infeasible action under ``infeasible_action="terminate"`` drops the
       object (``info["dropped"]``, failure; the last observation is the one before the drop).
    3. Termination: no action is feasible (``info["dead_end"]``, failure).
    4. Termination: a disturbance leaves an unstable grasp (``info["dropped"]`` and
       ``info["disturbance"]["dropped"]``, failure; only with disturbances on).
    5. Truncation: ``max_episode_steps`` steps (default 200).

    ## Disturbances

    Seeded and off by default (``docs/disturbances.md`` has the details). After each step's
    action, while the object is held:

    - contact slip (``slip_probability``): one contact, drawn uniformly, slides ``±1`` or
      ``±2`` samples (drawn uniformly) along its edge, stopping early before a vertex, an
      inadmissible sample or another finger; the object keeps its orientation ``θ``;
    - finger loss (``loss_probability``): one contact finger, drawn uniformly, lets go and is
      parked where a detach would park it (in a 2-contact grasp the object then always drops:
      one contact is never stable);
    - the object drops (termination, failure) when the grasp left is not stable.

    Observation noise (``theta_noise`` rad, ``contact_noise`` µm of arc length, Gaussian)
    perturbs ``cos θ, sin θ`` and the phase and centre of each contact in ``observation``;
    never ``achieved_goal`` (the reward is ``compute_reward`` of it), the state, the reward,
    the success, the mask or ``info``. The draws come from a generator of their own, seeded with
    the reset seed (goals do not change when disturbances are turned on). With a disturbance
    on, ``info["disturbance"]`` reports ``slip_finger`` (``-1``: none), ``slip`` (signed
    samples moved), ``lost_finger`` and ``dropped``.

    ## Arguments

    ```python
    import gymnasium as gym
    env = gym.make("MicroHand-v0", object="b", render_mode="rgb_array", mu=0.4)
    env = gym.make("MicroHandSparse-v0", config="configs/env/a.yaml", infeasible_action="noop")
    ```

    ``config`` is a :class:`MicroHandConfig`, a mapping or a YAML path; every other keyword is
    a field of :class:`MicroHandConfig` (object, ``n_samples``, the hand parameters, goal range
    and tolerance, reward mode and weights, infeasible-action policy, episode length,
    disturbances). Unknown
    keywords raise ``ValueError`` listing the known ones. The episode length is the field
    ``max_episode_steps``, set through ``config`` (``gym.make``'s keyword of that name only
    adds a ``TimeLimit`` wrapper, which can shorten episodes, never lengthen them).
    Environments of one configuration share one model (tables, lattice rules) per process.

    ## Version History

    * v0: initial version.

    ## Example

    >>> import gymnasium as gym
    >>> env = gym.make("MicroHand-v0", object="b")
    >>> env.action_space
    Discrete(223)
    >>> sorted(env.observation_space.spaces)
    ['achieved_goal', 'desired_goal', 'observation']
    >>> env.observation_space["observation"].shape, env.observation_space["desired_goal"].shape
    ((19,), (4,))
    >>> obs, info = env.reset(seed=0)
    >>> info["action_mask"].dtype, info["resting"], info["contacts"]
    (dtype('int8'), True, (None, None, None))
    >>> obs["observation"].dtype, env.observation_space.contains(obs)
    (dtype('float32'), True)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self, render_mode: str | None = None,
        config: MicroHandConfig | Mapping[str, Any] | str | Path | None = None, **overrides: Any,
    ) -> None:
        cfg = MicroHandConfig.resolve(config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = cfg
        self._engine = engine_for(cfg)
        e = self._engine
        self._theta_max = cfg.goal_bound + 2 * math.pi
        self._model = e.step_model(self._theta_max)
        self._refresh_tables = self._model.refresh_tables
        self._scalars = self._model.scalars
        self.action_space = spaces.Discrete(e.n_actions)
        low, high = e.observation_bounds()
        goal_low = np.array([-1, -1, -1, 0], dtype=np.float32)
        goal_high = np.ones(GOAL_SIZE, dtype=np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(low, high, dtype=np.float32),
            "achieved_goal": spaces.Box(goal_low, goal_high, dtype=np.float32),
            "desired_goal": spaces.Box(goal_low, goal_high, dtype=np.float32),
        })
        self._n_actions = e.n_actions
        #: the episode rules and reward weights (a ``_rules.RULES`` record) and the episode's record
        self._rules = episode_rules(cfg, self._theta_max, e.rho)
        self._step = step_records(1)
        self._mask_buf = np.zeros(e.n_actions, dtype=np.int8)
        self._obs_buf = np.zeros(kern.OBS_GOAL + OBS_SIZE, dtype=np.float32)
        self._st = np.zeros(kern.N_INTS, dtype=np.int64)
        self._fs = np.zeros(kern.N_FLOATS)
        self._potential = 0.0
        self._planner_potential: PlannerPotential | None = None
        if cfg.reward_mode == "planner":
            self._planner_potential = e.planner_potential(cfg.no_plan_potential)
        self._renderer: Any = None
        self._disturbed = cfg.disturbed
        self._noisy = cfg.theta_noise > 0 or cfg.contact_noise > 0
        self._dparams = np.array([cfg.slip_probability, cfg.loss_probability, cfg.theta_noise, cfg.contact_noise])
        self._obs_bound = high.astype(np.float64)
        self._draws = np.zeros(dkern.N_STEP_DRAWS)  # a step's; a reset's are the last N_RESET_DRAWS
        self._outcome = np.array([-1, 0, -1, 0], dtype=np.int64)
        self._noisy_buf = np.zeros_like(self._obs_buf)
        self._disturb_rng: np.random.Generator | None = None
        # the step and reset kernels bound to this env's argument types (its arrays keep them)
        self._restart_kernel = bind(ekern.restart, 0.0, self._st, self._fs, *self._refresh_tables,
                                    self._mask_buf, self._obs_buf, self._step)
        if self._disturbed:
            self._step_kernel = bind(ekern.step_disturbed, 0, self._st, self._fs, self._mask_buf,
                                     self._obs_buf, *self._model, self._rules, self._step, self._dparams,
                                     e.admissible, e.frames, self._obs_bound, self._draws, self._outcome,
                                     self._noisy_buf)
        else:
            self._step_kernel = bind(ekern.step_quiet, 0, self._st, self._fs, self._mask_buf, self._obs_buf,
                                     *self._model, self._rules, self._step)
        self._restart(0.0)

    # -- public views ------------------------------------------------------------------------
    @property
    def model(self) -> HandModel:
        """The shared hand model."""
        return self._engine.model

    @property
    def rules(self) -> LatticeRules:
        """The shared lattice rules (the reference semantics of every step)."""
        return self._engine.rules

    @property
    def state(self) -> LatticeState:
        """The current lattice configuration."""
        return LatticeEngine.to_state(self._st, self._fs)

    @property
    def theta_goal(self) -> float:
        """The episode's goal orientation, rad."""
        return float(self._fs[kern.GOAL])

    @property
    def cost_so_far(self) -> float:
        """Cost of the episode so far, µm."""
        return float(self._step["cost_so_far"][0])

    @property
    def disturbance_random(self) -> np.random.Generator:
        """The generator of the disturbances (seeded by ``reset(seed=...)``, apart from
        :attr:`np_random`)."""
        if self._disturb_rng is None:
            self._disturb_rng = disturbance_generator(None)
        return self._disturb_rng

    def estimate_state(self, observation: Mapping[str, np.ndarray]) -> LatticeState:
        """The lattice configuration an observation of this environment shows (with observation
        noise: the nearest one): ``θ`` from the observed ``cos θ, sin θ``, its turn (multiple
        of 2π) from ``achieved_goal``, rounded to the lattice (``0`` while resting), each
        contact at the sample nearest its observed phase, each free
        finger at the park point (or home) nearest its observed centre, resting from the flag.

        :param observation: an observation of this environment (unbatched).
        """
        try:
            vector = np.asarray(observation["observation"], dtype=np.float64)
            achieved = np.asarray(observation["achieved_goal"], dtype=np.float64)
        except (KeyError, TypeError, IndexError):
            raise ValueError("observation must be this environment's dict with 'observation' and "
                             "'achieved_goal'") from None
        if vector.shape != (OBS_SIZE,) or achieved.shape != (GOAL_SIZE,):
            raise ValueError(f"observation shapes must be ({OBS_SIZE},) and ({GOAL_SIZE},), got "
                             f"{vector.shape} and {achieved.shape}")
        e = self._engine
        l = e.n_samples
        resting = vector[2] > 0.5
        turn = float(achieved[2]) * self._theta_max
        theta = turn + (math.atan2(vector[1], vector[0]) - turn + math.pi) % (2 * math.pi) - math.pi
        k = 0 if resting else round(theta / e.dtheta)
        contacts: list[int | None] = []
        parks: list[int | None] = []
        for f in range(3):
            row = vector[3 + 5 * f : 8 + 5 * f]
            if row[0] > 0.5:
                phase = math.atan2(row[2], row[1]) % (2 * math.pi)
                contacts.append(round(phase * l / (2 * math.pi) - 0.5) % l)  # s_j = (j + ½)·L/l
                parks.append(None)
            else:
                places = e.features[l:, 3:]
                nearest = int(np.argmin(np.sum((places - row[3:]) ** 2, axis=1)))
                contacts.append(None)
                parks.append(-1 if nearest >= l else nearest)
        return LatticeState(k, tuple(contacts), tuple(parks), bool(resting), k * e.dtheta)  # type: ignore[arg-type]

    def action_masks(self) -> np.ndarray:
        """``int8`` mask of the feasible actions (the sb3-contrib ``MaskablePPO`` convention)."""
        return self._mask_buf.copy()

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """The step reward from the goals and the step's ``info``, vectorised over leading
        batch dimensions (``info``: one dict, or an array of dicts, one per goal), so HER can
        relabel goals. Sparse mode needs only the goals; the dense terms read ``step_cost``,
        ``previous_scaled_theta``, ``dropped``, ``dead_end``, ``feasible`` and ``shaping``
        from ``info`` (SB3's ``HerReplayBuffer(copy_info_dict=True)``)."""
        return goal_rewards(self._rules, achieved_goal, desired_goal, info)

    # -- episode -----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        seed = int(seed) if isinstance(seed, np.integer) else seed  # numpy ints too
        super().reset(seed=seed)
        if seed is not None:
            self._disturb_rng = disturbance_generator(seed)
        options = options or {}
        unknown = sorted(set(options) - {"theta_goal"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: ['theta_goal']")
        if "theta_goal" in options:
            goal = check_goal(options["theta_goal"], "reset option theta_goal")
            if abs(goal) > self.config.goal_bound + 1e-12:
                low, high = self.config.goal_range
                raise ValueError(
                    f"reset option theta_goal = {goal:.6g} rad is outside this env's goal bound "
                    f"±{self.config.goal_bound:.6g} rad (goal_range ({low:.6g}, {high:.6g})); make the env "
                    f"with a wider goal_range, e.g. gym.make(..., goal_range=(-{abs(goal):.4g}, {abs(goal):.4g})), "
                    f"at most ±{GOAL_LIMIT:.4f} rad"
                )
        else:
            low, high = self.config.goal_range
            goal = float(self.np_random.uniform(low, high))
        self._restart(goal)
        if self._disturbed:
            self.disturbance_random.random(out=self._draws[dkern.N_UNIFORMS :])
            self._outcome[:] = (-1, 0, -1, 0)
            self._observe_noisy()
        if self._planner_potential is not None:
            self._potential = self._planner_potential(self.state, goal)
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info(StepRecord.of(self._step), 0.0)

    def step(self, action: Any) -> tuple[ObsType, float, bool, bool, dict[str, Any]]:
        a = action if type(action) is int and 0 <= action < self._n_actions else self._action_index(action)
        if self._disturbed:
            self.disturbance_random.random(out=self._draws)
            e = self._engine
            pending = self._step_kernel(a, self._st, self._fs, self._mask_buf, self._obs_buf, *self._model,
                                        self._rules, self._step, self._dparams, e.admissible, e.frames,
                                        self._obs_bound, self._draws, self._outcome, self._noisy_buf)
        else:
            pending = self._step_kernel(a, self._st, self._fs, self._mask_buf, self._obs_buf, *self._model,
                                        self._rules, self._step)
        if pending:
            ekern.settle(self._rules, self._step, self._goal_reached(), self._outcome, self._fs)
        outcome = tuple.__new__(StepRecord, self._step.item())
        obs = self._observation()
        reward = outcome.reward
        shaping = 0.0
        if self._planner_potential is not None:
            shaping = self._shaping(outcome.terminated)
            reward += shaping
        info = self._info(outcome, shaping)
        if self.render_mode == "human":
            self.render()
        return obs, reward, outcome.terminated, outcome.truncated, info

    # -- internals ---------------------------------------------------------------------------
    def _action_index(self, action: Any) -> int:
        try:
            a = operator.index(action)
        except TypeError:
            raise TypeError(
                f"action must be an integer in [0, {self._engine.n_actions - 1}], got {action!r}"
            ) from None
        if not 0 <= a < self._engine.n_actions:
            raise ValueError(
                f"action {a} is outside the action space Discrete({self._engine.n_actions}); "
                f"valid actions are 0 … {self._engine.n_actions - 1}"
            )
        return a

    def _goal_reached(self) -> bool:
        """The success of a held step near the tolerance, decided on the float32 goals (free of
        observation noise) exactly as :meth:`compute_reward` decides."""
        buf = self._obs_buf
        return bool(goal_success(buf[0:4], buf[4:8], self.config.goal_tolerance, self._theta_max))

    def _observe_noisy(self) -> None:
        if self._noisy:
            dkern.noisy_observation(self._st, self._fs, self._draws[dkern.N_UNIFORMS :], self._dparams,
                                    self._engine.frames, self._obs_bound, self._scalars, self._obs_buf,
                                    self._noisy_buf)

    def _shaping(self, terminated: bool) -> float:
        assert self._planner_potential is not None
        new = 0.0 if terminated else self._planner_potential(self.state, self.theta_goal)
        shaping = self.config.gamma * new - self._potential
        self._potential = new
        return shaping

    def _restart(self, goal: float) -> None:
        self._restart_kernel(goal, self._st, self._fs, *self._refresh_tables, self._mask_buf, self._obs_buf,
                             self._step)

    def _refresh(self) -> None:
        kern.refresh(self._st, self._fs, *self._refresh_tables, self._mask_buf, self._obs_buf)

    def _observation(self) -> ObsType:
        buf = (self._noisy_buf if self._noisy else self._obs_buf).copy()
        return {"achieved_goal": buf[0:4], "desired_goal": buf[4:8], "observation": buf[8:]}

    def _info(self, step: StepRecord, shaping: float) -> dict[str, Any]:
        st, fs = self._st.tolist(), self._fs.tolist()
        c0, c1, c2 = st[kern.C0], st[kern.C0 + 1], st[kern.C0 + 2]
        info = {
            "is_success": step.success,
            "cost_so_far": step.cost_so_far,
            "step_cost": step.step_cost,
            "grasp_quality": fs[kern.QUALITY],
            "contacts": (None if c0 < 0 else c0, None if c1 < 0 else c1, None if c2 < 0 else c2),
            "resting": st[kern.RESTING] != 0,
            "theta": fs[kern.THETA],
            "feasible": step.feasible,
            "dropped": step.dropped,
            "dead_end": step.dead_end,
            "action_mask": self._mask_buf.copy(),
            "previous_scaled_theta": step.previous_scaled_theta,
            "shaping": shaping,
        }
        if self._disturbed:
            slip_finger, slip, lost_finger, dropped_by = self._outcome.tolist()
            info["disturbance"] = {"slip_finger": slip_finger, "slip": slip, "lost_finger": lost_finger,
                                   "dropped": dropped_by != 0}
        return info

    # -- rendering ---------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; use gym.make(..., render_mode='rgb_array')"
            )
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.rules, mode=self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.draw(self.state, self.theta_goal, self.cost_so_far, int(self._step["steps"][0]))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- pickling ----------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        return {
            "render_mode": self.render_mode, "config": self.config, "spec": self.spec,
            "st": self._st.copy(), "fs": self._fs.copy(), "step": self._step.copy(),
            "potential": self._potential, "np_random": self._np_random,
            "np_random_seed": self._np_random_seed, "disturb_rng": self._disturb_rng,
            "draws": self._draws.copy(), "outcome": self._outcome.copy(),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["render_mode"], state["config"])  # type: ignore[misc]
        self.spec = state["spec"]
        self._st[:], self._fs[:], self._step[:] = state["st"], state["fs"], state["step"]
        self._potential = state["potential"]
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        self._disturb_rng = state.get("disturb_rng")
        self._draws[:] = state.get("draws", 0.0)
        self._outcome[:] = state.get("outcome", (-1, 0, -1, 0))
        self._refresh()
        self._observe_noisy()
