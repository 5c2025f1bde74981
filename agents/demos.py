"""Expert demonstrations of ``MicroHand-v0`` as Minari datasets (DESIGN §5).

Episodes are recorded whole with :class:`PlannerExpert` and written with
``minari.create_dataset_from_buffers`` (the ``hdf5`` extra alone suffices; the step-by-step
``DataCollector`` needs jax). Episode ``i`` is reset with seed ``seed + i``, so a dataset is
reproduced by its seed. Each episode stores, beside observations, actions, rewards and the
termination flags, the infos of its ``n + 1`` observations (the reset's first):

=================  =======  ======================================================
info               dtype    meaning
=================  =======  ======================================================
``action_mask``    int8     feasible actions at that observation
``is_success``     bool     the goal is reached
``cost_so_far``    float64  cost of the episode so far, µm
``step_cost``      float64  cost of the step that led there, µm
``theta``          float64  object orientation, rad
``theta_goal``     float64  the episode's goal, rad
=================  =======  ======================================================

The environment spec is the registered one (a string entry point), with the keyword
arguments the episodes were recorded with, so ``dataset.recover_environment()`` rebuilds the
environment in any process.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import subprocess
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from planner.distributed import distributed_map

from .expert import PlannerExpert, unwrap_microhand

__all__ = [
    "INFO_KEYS",
    "Demonstrations",
    "dataset_id_for",
    "default_code_permalink",
    "load_demonstrations",
    "record_episode",
    "record_expert_dataset",
]

INFO_KEYS = ("action_mask", "is_success", "cost_so_far", "step_cost", "theta", "theta_goal")
ALGORITHM_NAME = "A* over maximal stable rotations (planner.StableRotationPlanner), closed loop"


def dataset_id_for(object_name: str) -> str:
    """The dataset id of an object's expert demonstrations: ``micromanip/<object>/astar-expert-v0``."""
    name = Path(object_name).stem if Path(object_name).suffix else object_name
    return f"micromanip/{name}/astar-expert-v0"


def default_code_permalink() -> str:
    """A link to the code that records the datasets: the package's project URL when it has
    one, else the git remote and commit of this checkout, else the package and version."""
    try:
        meta = importlib.metadata.metadata("microhand")
        urls = [u.split(",", 1)[-1].strip() for u in (meta.get_all("Project-URL") or [])]
        if meta.get("Home-page"):
            urls.insert(0, meta["Home-page"])
        if urls:
            return f"{urls[0]}/blob/main/agents/demos.py"
        version = meta["Version"]
    except importlib.metadata.PackageNotFoundError:
        version = "0+unknown"
    root = Path(__file__).resolve().parent.parent
    try:
        remote = _git(root, "remote", "get-url", "origin")
        commit = _git(root, "rev-parse", "HEAD")
        return f"{remote.removesuffix('.git')}/blob/{commit}/agents/demos.py"
    except (OSError, subprocess.CalledProcessError):
        return f"microhand {version}: agents/demos.py"


def _git(root: Path, *args: str) -> str:
    out = subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, text=True)
    return out.stdout.strip()


def _author() -> str:
    try:
        return importlib.metadata.metadata("microhand").get("Author") or "MicroHand developers"
    except importlib.metadata.PackageNotFoundError:
        return "MicroHand developers"


def _info_row(info: Mapping[str, Any], theta_goal: float) -> dict[str, Any]:
    return {
        "action_mask": np.asarray(info["action_mask"], dtype=np.int8).copy(),
        "is_success": bool(info["is_success"]),
        "cost_so_far": float(info["cost_so_far"]),
        "step_cost": float(info["step_cost"]),
        "theta": float(info["theta"]),
        "theta_goal": float(theta_goal),
    }


def record_episode(env: gym.Env, expert: PlannerExpert, seed: int, episode_id: int | None = None) -> Any:
    """Run one expert episode from ``env.reset(seed=seed)`` and return its ``minari.EpisodeBuffer``."""
    return episode_buffer(env, expert, seed, unwrap_microhand(env), episode_id)


def episode_buffer(env: gym.Env, expert: Any, seed: int, base: Any, episode_id: int | None = None,
                   extra_infos: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None) -> Any:
    """One episode of ``expert`` in ``env`` from ``env.reset(seed=seed)`` as a ``minari.EpisodeBuffer``.

    :param base: the environment under the wrappers (its ``theta_goal`` goes into the infos).
    :param extra_infos: from the last step's ``info``, more info columns, each value repeated over
        the episode's rows (``int64``).
    """
    from minari.data_collector import EpisodeBuffer

    obs, info = env.reset(seed=seed)
    expert.reset()
    observations = [obs]
    infos = [_info_row(info, base.theta_goal)]
    actions: list[int] = []
    rewards: list[float] = []
    terminations: list[bool] = []
    truncations: list[bool] = []
    done = False
    while not done:
        action = expert(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(_info_row(info, base.theta_goal))
        actions.append(action)
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        done = terminated or truncated
    columns = {key: np.stack([row[key] for row in infos]) for key in INFO_KEYS}
    for key, value in (extra_infos(info) if extra_infos is not None else {}).items():
        columns[key] = np.full(len(infos), value, dtype=np.int64)
    return EpisodeBuffer(
        id=episode_id,
        seed=seed,
        observations={key: np.stack([o[key] for o in observations]) for key in observations[0]},
        actions=np.asarray(actions, dtype=np.int64),
        rewards=rewards,
        terminations=terminations,
        truncations=truncations,
        infos=columns,
    )


@functools.lru_cache(maxsize=4)
def _episode_recorder(env_id: str, env_kwargs_json: str) -> tuple[gym.Env, PlannerExpert]:
    """One environment and expert per configuration and process (Ray workers reuse them)."""
    import micromanip_env  # noqa: F401  (registers the environments)

    env = gym.make(env_id, **json.loads(env_kwargs_json))
    return env, PlannerExpert(env)


def expert_episode(env_id: str, env_kwargs_json: str, seed: int, episode_id: int) -> Any:
    """The expert episode reset with ``seed`` as a ``minari.EpisodeBuffer`` (a pure function of
    its arguments, so it can run in any process)."""
    env, expert = _episode_recorder(env_id, env_kwargs_json)
    return record_episode(env, expert, seed, episode_id=episode_id)


def _random_policy_score(env: gym.Env, n_episodes: int, seed: int) -> float:
    """Mean return of the uniformly random policy (Minari's ``ref_min_score``), seeded."""
    rng = np.random.default_rng(seed)
    returns = []
    for i in range(n_episodes):
        env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def record_expert_dataset(
    dataset_id: str | None = None,
    *,
    env_id: str = "MicroHand-v0",
    n_episodes: int = 500,
    seed: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
    ray_address: str | None = None,
) -> Any:
    """Record ``n_episodes`` seeded expert episodes as a Minari dataset and return it.

    :param dataset_id: Minari id; default :func:`dataset_id_for` of the configured object.
    :param env_id: registered environment id.
    :param n_episodes: episodes to record (≥ 1); episode ``i`` is reset with ``seed + i``.
    :param seed: seed of the first episode.
    :param env_kwargs: keyword arguments of ``gym.make`` (object, ``n_samples``, …).
    :param overwrite: replace an existing dataset of the same id (else ``ValueError``).
    :param progress: show a progress bar.
    :param author: dataset author; default the package's author.
    :param author_email: contact of the author (optional).
    :param code_permalink: link to the recording code; default :func:`default_code_permalink`.
    :param ray_address: record the episodes as Ray tasks on this cluster (``"local"``,
        ``"auto"``, ``"HOST:PORT"``; see :mod:`planner.distributed`); ``None`` records them here.
        The dataset is the same either way: each episode is a pure function of its seed.
    :returns: the ``minari.MinariDataset``. ``ref_max_score`` is the expert's mean return over
        the recorded episodes, ``ref_min_score`` the uniformly random policy's (same seeds).
    """
    import minari

    import micromanip_env  # noqa: F401  (registers the environments)

    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be an integer ≥ 1, got {n_episodes!r}")
    env_kwargs = dict(env_kwargs or {})
    env = gym.make(env_id, **env_kwargs)
    base = unwrap_microhand(env)
    dataset_id = dataset_id or dataset_id_for(base.config.object_name)
    if dataset_id in minari.list_local_datasets():
        if not overwrite:
            raise ValueError(f"dataset {dataset_id!r} exists; pass overwrite=True (--force) to replace it")
        minari.delete_dataset(dataset_id)
    kwargs_json = json.dumps(env_kwargs, sort_keys=True)
    items = [(env_id, kwargs_json, seed + i, i) for i in range(n_episodes)]
    buffers = distributed_map(
        expert_episode, items, ray_address, progress, star=True, chunksize=max(1, n_episodes // 16),
        desc=f"recording {dataset_id}",
    )
    returns = [float(np.sum(buffer.rewards)) for buffer in buffers]
    successes = sum(bool(buffer.infos["is_success"][-1]) for buffer in buffers)
    ref_min = _random_policy_score(env, min(n_episodes, 100), seed)
    description = (
        f"{n_episodes} episodes of the optimal planner (closed loop, re-planning off-plan) on "
        f"{env_id} with {env_kwargs or 'the default configuration'}; episode i is reset with seed "
        f"{seed} + i; {successes}/{n_episodes} reach the goal. Infos hold the action mask of every "
        f"observation (feasible actions) and the running cost in µm."
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*author_email.*", category=UserWarning)
        dataset = minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env.spec,
            eval_env=env.spec,
            algorithm_name=ALGORITHM_NAME,
            author=author or _author(),
            author_email=author_email,
            code_permalink=code_permalink or default_code_permalink(),
            ref_min_score=ref_min,
            ref_max_score=float(np.mean(returns)),
            description=description,
            requirements=_requirements(),
        )
    env.close()
    return dataset


def _requirements() -> list[str]:
    try:
        return [f"microhand>={importlib.metadata.version('microhand')}"]
    except importlib.metadata.PackageNotFoundError:
        return []


class Demonstrations(NamedTuple):
    """Transitions of a demonstration dataset, flattened over episodes.

    :param observations: per key of the ``Dict`` observation, ``(n, ...)`` float32 arrays.
    :param actions: ``(n,)`` int64 actions.
    :param masks: ``(n, n_actions)`` int8 feasible-action masks of the observations.
    :param rewards: ``(n,)`` reward of each transition.
    :param episodes: ``(n,)`` index of each transition's episode (episodes are contiguous).
    """

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    masks: np.ndarray
    rewards: np.ndarray
    episodes: np.ndarray

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def returns_to_go(self) -> np.ndarray:
        """``(n,)`` undiscounted return from each observation to its episode's end."""
        return self.discounted_returns(1.0)

    def discounted_returns(self, gamma: float) -> np.ndarray:
        """``(n,)`` discounted return from each observation to its episode's end."""
        out = np.zeros(len(self), dtype=np.float64)
        running = 0.0
        for i in range(len(self) - 1, -1, -1):
            if i == len(self) - 1 or self.episodes[i + 1] != self.episodes[i]:
                running = 0.0
            running = float(self.rewards[i]) + gamma * running
            out[i] = running
        return out.astype(np.float32)


def load_demonstrations(dataset: Any) -> Demonstrations:
    """Every transition of a Minari dataset (or dataset id) with its action mask.

    The mask comes from the infos' ``action_mask`` (see the module docstring); a dataset
    without it gets all-ones masks.
    """
    import minari

    if isinstance(dataset, str):
        dataset = minari.load_dataset(dataset)
    n_actions = int(dataset.action_space.n)
    obs_parts: dict[str, list[np.ndarray]] = {}
    actions, masks, rewards_all, episodes = [], [], [], []
    for index, episode in enumerate(dataset.iterate_episodes()):
        n = len(episode.actions)
        for key, value in episode.observations.items():
            obs_parts.setdefault(key, []).append(np.asarray(value[:n], dtype=np.float32))
        actions.append(np.asarray(episode.actions, dtype=np.int64))
        infos = episode.infos or {}
        if "action_mask" in infos:
            masks.append(np.asarray(infos["action_mask"][:n], dtype=np.int8))
        else:
            masks.append(np.ones((n, n_actions), dtype=np.int8))
        rewards_all.append(np.asarray(episode.rewards, dtype=np.float64))
        episodes.append(np.full(n, index, dtype=np.int64))
    if not actions:
        raise ValueError("the dataset holds no transitions")
    return Demonstrations(
        {k: np.concatenate(v) for k, v in obs_parts.items()}, np.concatenate(actions),
        np.concatenate(masks), np.concatenate(rewards_all).astype(np.float32), np.concatenate(episodes),
    )
