"""``MicroHandParts-v0``: a new part at every reset, from the procedural generator or a user's library.

Each reset draws a part (:mod:`micromanip_env.parts`: ``split="train"|"test"``, or the
``parts=[…]`` a user gives) and plays one ``MicroHand-v0`` episode on it. The observation is
``MicroHand-v0``'s plus ``shape``, the fixed-size encoding of the part
(:mod:`.shape_encoding`); the action space is ``Discrete(7 + 3l)`` for every part, with the
same ``l`` contour samples on each (default :data:`~micromanip_env.parts.PART_SAMPLES` = 64,
spaced evenly by arc length from vertex 0: attach action ``7 + k·l + j`` puts finger ``k`` at
arc length ``(j + ½)·L/l`` of whatever part is held). ``docs/parts.md`` has the details.

Tables per part are computed on first use and cached in memory (the last ``cache_size`` parts)
and on disk (the stability-table cache, :mod:`micromanip_env.tables`).
"""

from __future__ import annotations

import math
import numbers
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import SyncVectorEnv

from ..geometry import PlanarObject
from ..parts import PART_SAMPLES, PartGenerator, check_part
from .config import MicroHandConfig
from .gait import gait_config
from .micro_hand import MicroHandEnv
from .shape_encoding import SHAPE_POINTS, shape_bounds, shape_encoding

__all__ = ["CENTRE_BOUND", "TEST_PARTS", "MicroHandPartsEnv", "MicroHandPartsVectorEnv", "load_part"]

#: parts of the ``test`` split (fixed: parts 0 … TEST_PARTS − 1 of the test stream of seed 0)
TEST_PARTS = 100
#: bound of the finger-centre entries of the observation, ρ (a part's own bound must not exceed it)
CENTRE_BOUND = 4.0
#: the index range a training part is drawn from when ``num_parts`` is ``None``
_ENDLESS = 2**31

ObsType = dict[str, np.ndarray]


def load_part(entry: Any, where: str) -> PlanarObject:
    """A library entry as a :class:`PlanarObject`: a ``PlanarObject``, a built-in name or the
    path of a part file (``.yaml``, ``.json``, ``.dxf``)."""
    if isinstance(entry, PlanarObject):
        return entry
    if isinstance(entry, str | Path):
        try:
            return PlanarObject.from_spec(str(entry))
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    raise TypeError(f"{where} must be a PlanarObject, a built-in name or a part file path, got {type(entry).__name__}")


class MicroHandPartsEnv(gym.Env[ObsType, np.int64]):
    """``MicroHandParts-v0``: one ``MicroHand-v0`` episode per reset, each on a part drawn anew.

    ## Parts

    - ``split="train"`` (default): parts of the generator's training stream; ``num_parts=N``
      fixes a pool (parts ``0 … N−1``), ``None`` draws from ``2³¹`` of them (a new part at
      nearly every reset).
    - ``split="test"``: the fixed test set, parts ``0 … num_parts−1`` (default
      :data:`TEST_PARTS`) of the test stream, disjoint from every training part by
      construction (``docs/parts.md``).
    - ``parts=[…]``: a user's library (``PlanarObject``s, part files or built-in names), each
      checked at construction: a part no grasp can pick up or hold stably raises ``ValueError``
      naming it; an empty list raises ``ValueError``.
    - ``part_seed``: the generator's seed (default 0; the test set is that of seed 0).

    Every reset draws the part index uniformly with ``self.np_random`` (or takes
    ``options["part_index"]``), then ``θ_goal`` from ``goal_range`` (or
    ``options["theta_goal"]``). ``info["part"]`` is the part's stable identifier (its name:
    ``"train-0-000042-comb"``, a file's stem, a ``PlanarObject``'s name), ``info["part_index"]``
    its index in the split or library.

    ## Spaces

    - actions: ``Discrete(7 + 3l)`` with ``l = n_samples`` (default 64) for every part;
      ``action_masks()`` as in ``MicroHand-v0``;
    - observation: ``MicroHand-v0``'s ``observation`` (19,), ``achieved_goal``,
      ``desired_goal`` (4,), and ``shape`` (:func:`~.shape_encoding.shape_encoding`, 130 floats
      with the default 32 points); the finger-centre bounds are ``±CENTRE_BOUND`` ρ for all
      parts.

    Every other keyword is a :class:`MicroHandConfig` field (not ``object``); rewards,
    terminations and disturbances are ``MicroHand-v0``'s on the part drawn. ``compute_reward``
    uses the current part's ``ρ`` (dense terms of relabelled goals from other parts would be
    off; the sparse reward needs no part).

    :param split: ``"train"`` or ``"test"`` (not with ``parts``).
    :param num_parts: parts in the pool (``None``: the whole training stream, or
        :data:`TEST_PARTS` for ``test``).
    :param parts: a user's library (instead of a split).
    :param part_seed: the generator's seed.
    :param shape_points: contour points ``K`` of the shape encoding.
    :param cache_size: parts whose tables stay in memory.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self, render_mode: str | None = None,
        config: MicroHandConfig | Mapping[str, Any] | str | Path | None = None, *,
        split: str | None = None, num_parts: int | None = None, parts: Sequence[Any] | None = None,
        part_seed: int = 0, shape_points: int = SHAPE_POINTS, cache_size: int = 64, **overrides: Any,
    ) -> None:
        if "object" in overrides or (isinstance(config, Mapping) and "object" in config):
            raise ValueError("MicroHandParts-v0 draws its parts: pass parts=[...] (files or PlanarObjects) "
                             "instead of object")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if isinstance(cache_size, bool) or not isinstance(cache_size, numbers.Integral) or cache_size < 1:
            raise ValueError(f"cache_size must be an integer ≥ 1, got {cache_size!r}")
        self.render_mode = render_mode
        self.config = gait_config(config, overrides, {"n_samples": PART_SAMPLES})
        if self.config.n_samples is None:
            raise ValueError("n_samples must be an integer ≥ 8 for MicroHandParts-v0 (one action space for every "
                             f"part), got None; the default is {PART_SAMPLES}")
        self.shape_points = int(shape_points)
        self._cache: OrderedDict[str, tuple[MicroHandEnv, np.ndarray]] = OrderedDict()
        self._cache_size = int(cache_size)
        self._library: list[PlanarObject] | None = None
        self._generator: PartGenerator | None = None
        if parts is not None:
            if split is not None:
                raise ValueError("give split or parts, not both")
            self._init_library(parts, num_parts)
        else:
            split = "train" if split is None else split
            if split not in ("train", "test"):
                raise ValueError(f"split must be 'train' or 'test', got {split!r}")
            if num_parts is not None and (isinstance(num_parts, bool) or not isinstance(num_parts, numbers.Integral)
                                          or num_parts < 1):
                raise ValueError(f"num_parts must be an integer ≥ 1 or None, got {num_parts!r}")
            if split == "test" and num_parts is None:
                num_parts = TEST_PARTS
            self._generator = PartGenerator(split, part_seed, self.config.hand_params(), self.config.n_samples,
                                            goal_bound=max(4 * math.pi, self.config.goal_bound))
            self.num_parts = None if num_parts is None else int(num_parts)
        self.split = split
        first, first_encoding = self._episode_env(0)
        self._inner = first
        self._encoding = first_encoding
        self._index = 0
        self.action_space = first.action_space
        inner_space = first.observation_space
        low = inner_space["observation"].low.copy()
        high = inner_space["observation"].high.copy()
        for f in range(3):
            low[6 + 5 * f : 8 + 5 * f] = -CENTRE_BOUND
            high[6 + 5 * f : 8 + 5 * f] = CENTRE_BOUND
        shape_low, shape_high = shape_bounds(self.shape_points)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(low, high, dtype=np.float32),
            "achieved_goal": inner_space["achieved_goal"],
            "desired_goal": inner_space["desired_goal"],
            "shape": spaces.Box(shape_low, shape_high, dtype=np.float32),
        })

    def _init_library(self, parts: Sequence[Any], num_parts: int | None) -> None:
        if isinstance(parts, str | Path | PlanarObject) or not isinstance(parts, Sequence):
            raise TypeError(f"parts must be a list of part files or PlanarObjects, got {type(parts).__name__}")
        if len(parts) == 0:
            raise ValueError("parts must hold at least one part, got an empty list")
        library = [load_part(entry, f"parts[{i}]") for i, entry in enumerate(parts)]
        names = [p.name for p in library]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"parts: the names {duplicates} occur more than once; each part needs its own name "
                             "(info['part'] identifies it)")
        if num_parts is not None and num_parts != len(library):
            raise ValueError(f"num_parts={num_parts} disagrees with the {len(library)} parts given")
        params = self.config.hand_params()
        for i, part in enumerate(library):
            verdict = check_part(part, params, self.config.n_samples, plans=False)
            if not verdict:
                raise ValueError(f"parts[{i}]: {verdict.reason}; the hand cannot use this part")
        self._library = library
        self.num_parts = len(library)
        for i in range(len(library)):  # the centre bound of each part, and its tables, now
            self._episode_env(i)

    # -- parts -------------------------------------------------------------------------------
    def part_at(self, index: int) -> PlanarObject:
        """Part ``index`` of the library or split."""
        if self._library is not None:
            if not 0 <= index < len(self._library):
                raise ValueError(f"part_index {index} outside [0, {len(self._library) - 1}]")
            return self._library[index]
        assert self._generator is not None
        bound = _ENDLESS if self.num_parts is None else self.num_parts
        if not 0 <= index < bound:
            raise ValueError(f"part_index {index} outside [0, {bound - 1}]")
        return self._generator.part(index)

    def _episode_env(self, index: int) -> tuple[MicroHandEnv, np.ndarray]:
        part = self.part_at(index)
        entry = self._cache.get(part.name)
        if entry is not None:
            self._cache.move_to_end(part.name)
            return entry
        inner = MicroHandEnv(self.render_mode, self.config.replace(object=part))
        bound = inner._engine.centre_bound
        if bound > CENTRE_BOUND:
            raise ValueError(f"part {part.name!r}: finger centres reach {bound:.3g} ρ from its centroid, beyond the "
                             f"±{CENTRE_BOUND:g} ρ of the observation (the part is small for the fingers: "
                             f"{part.extent:.4g} µm across)")
        entry = (inner, shape_encoding(part, inner.model.dtheta, self.shape_points))
        self._cache[part.name] = entry
        while len(self._cache) > self._cache_size:
            _, (old, _) = self._cache.popitem(last=False)
            _release(old)
        return entry

    @property
    def part(self) -> PlanarObject:
        """The current part."""
        return self._inner.model.obj

    @property
    def part_name(self) -> str:
        """The current part's identifier (``info["part"]``)."""
        return self._inner.model.obj.name

    @property
    def shape(self) -> np.ndarray:
        """The current part's shape encoding."""
        return self._encoding.copy()

    # -- the episode env's views -------------------------------------------------------------
    @property
    def inner(self) -> MicroHandEnv:
        """The ``MicroHand-v0`` environment of the current part."""
        return self._inner

    @property
    def model(self):
        return self._inner.model

    @property
    def rules(self):
        return self._inner.rules

    @property
    def state(self):
        return self._inner.state

    @property
    def theta_goal(self) -> float:
        return self._inner.theta_goal

    @property
    def cost_so_far(self) -> float:
        return self._inner.cost_so_far

    def action_masks(self) -> np.ndarray:
        return self._inner.action_masks()

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        return self._inner.compute_reward(achieved_goal, desired_goal, info)

    # -- episode -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[ObsType, dict[str, Any]]:
        seed = int(seed) if isinstance(seed, np.integer) else seed
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"theta_goal", "part_index"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: ['part_index', 'theta_goal']")
        if "part_index" in options:
            index = options["part_index"]
            if isinstance(index, bool) or not isinstance(index, numbers.Integral):
                raise ValueError(f"reset option part_index must be an integer, got {index!r}")
            index = int(index)
        else:
            index = int(self.np_random.integers(_ENDLESS if self.num_parts is None else self.num_parts))
        self._inner, self._encoding = self._episode_env(index)
        self._index = index
        if "theta_goal" in options:
            goal = options["theta_goal"]
        else:
            low, high = self.config.goal_range
            goal = float(self.np_random.uniform(low, high))
        inner_seed = int(self.np_random.integers(2**63))
        obs, info = self._inner.reset(seed=inner_seed, options={"theta_goal": goal})
        return self._observe(obs), self._describe(info)

    def step(self, action: Any) -> tuple[ObsType, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self._inner.step(action)
        return self._observe(obs), reward, terminated, truncated, self._describe(info)

    def _observe(self, obs: ObsType) -> ObsType:
        obs["shape"] = self._encoding.copy()
        return obs

    def _describe(self, info: dict[str, Any]) -> dict[str, Any]:
        info["part"] = self.part_name
        info["part_index"] = self._index
        return info

    def render(self) -> np.ndarray | None:
        return self._inner.render()

    def close(self) -> None:
        for inner, _ in self._cache.values():
            inner.close()


def _release(env: MicroHandEnv) -> None:
    """Drop a part's engine and tables from the process-wide caches (the disk cache keeps them)."""
    from .. import hand
    from . import engine

    env.close()
    key = env.model.key
    with engine._LOCK:
        for k in [k for k, e in engine._ENGINES.items() if e is env._engine]:
            engine._ENGINES.pop(k, None)
    with hand._SHARED_LOCK:
        hand._SHARED.pop(key, None)


class MicroHandPartsVectorEnv(SyncVectorEnv):
    """The batched ``MicroHandParts-v0``: ``num_envs`` copies, each drawing its own parts
    (``gym.make_vec(..., vectorization_mode="vector_entry_point")``), stepped one after the
    other (Gymnasium's ``SyncVectorEnv``, autoreset ``NEXT_STEP``); ``reset(seed=s)`` seeds copy
    ``i`` with ``s + i``. :meth:`action_masks` stacks the copies' masks; ``infos["part"]``
    holds each copy's part.

    :param num_envs: copies (≥ 1).
    :param max_episode_steps: an outer ``TimeLimit`` (``None``: the configuration's limit).
    :param kwargs: the keywords of :class:`MicroHandPartsEnv`.
    """

    def __init__(self, num_envs: int = 1, render_mode: str | None = None,
                 config: MicroHandConfig | Mapping[str, Any] | str | Path | None = None,
                 max_episode_steps: int | None = None, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer ≥ 1, got {num_envs!r}")

        def make() -> gym.Env:
            env: gym.Env = MicroHandPartsEnv(render_mode, config, **kwargs)
            if max_episode_steps is not None:
                env = gym.wrappers.TimeLimit(env, max_episode_steps)
            return env

        super().__init__([make for _ in range(int(num_envs))])

    def action_masks(self) -> np.ndarray:
        """``int8`` ``(num_envs, n_actions)`` masks of the feasible actions."""
        return np.stack([env.unwrapped.action_masks() for env in self.envs])
