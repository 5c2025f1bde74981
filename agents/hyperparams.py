"""Hyper-parameter files in the rl-zoo3 layout, without rl-zoo3.

A file ``configs/agents/<algo>.yml`` is a mapping keyed by environment id; each entry holds the
rl-zoo3 keys ``n_timesteps``, ``policy``, ``n_envs``, ``env_kwargs`` and the algorithm's own
constructor arguments, plus the evaluation and checkpoint keys of this project::

    MicroHand-v0:
      n_timesteps: !!float 3e5
      policy: MultiInputPolicy
      n_envs: 8
      env_kwargs: {object: b, max_episode_steps: 16}
      learning_rate: lin_3e-4        # rl-zoo3 linear schedule
      policy_kwargs: {net_arch: [256, 256], activation_fn: tanh}
      eval_freq: 10000               # environment steps between evaluations

The algorithm is named by the file (``maskable_ppo.yml``) or by ``--algo``. Unknown keys are
rejected with the list of the known ones; ``policy_kwargs`` is a mapping (never evaluated
code), with ``activation_fn`` given by name and ``features_extractor_class`` by a name of
:data:`agents.features.EXTRACTORS` (``bounds_scaled``) or a ``module:Class`` path.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .bc import BCConfig, pretrain_maskable_ppo

__all__ = [
    "ALGORITHMS",
    "PROJECT_KEYS",
    "VEC_ENVS",
    "ZOO_KEYS",
    "AgentConfig",
    "algorithm_class",
    "known_keys",
    "load_agent_config",
    "read_zoo_file",
]

#: algorithm name -> (module, class) of the learner; ``bc`` is this project's trainer
ALGORITHMS: dict[str, tuple[str, str]] = {
    "bc": ("agents.bc", "BCPolicy"),
    "maskable_ppo": ("sb3_contrib", "MaskablePPO"),
    "bc_maskable_ppo": ("sb3_contrib", "MaskablePPO"),
    "ppo": ("stable_baselines3", "PPO"),
    "dqn": ("stable_baselines3", "DQN"),
}
#: rl-zoo3 keys understood here
ZOO_KEYS = ("n_timesteps", "policy", "n_envs", "env_kwargs")
#: this project's keys (every RL algorithm)
PROJECT_KEYS = ("eval_freq", "eval_episodes", "eval_seed", "checkpoint_freq")
#: ``vec_env`` (RL): ``batched`` steps the ``n_envs`` copies in one numba call
#: (:class:`agents.vec_env.BatchedVecEnv`, the default where the id has one), ``dummy`` one
#: ``gym.make`` copy after the other (SB3's ``DummyVecEnv``); both play the same episodes
VEC_ENVS = ("batched", "dummy")
#: ``env_kwargs`` of ``MicroHandParts-v0`` beside the configuration's (the pool of parts)
PARTS_ENV_KEYS = ("split", "num_parts", "parts", "part_seed", "shape_points", "cache_size")
#: arguments of the BC trainers that training sets itself rather than the file
_TRAINER_ARGS = ("seed", "progress")
#: keys of behaviour cloning (``bc.yml``): the dataset, the fields of :class:`~agents.bc.BCConfig`
#: and the environment and evaluation keys
BC_KEYS = ("dataset", *(f.name for f in fields(BCConfig) if f.name not in _TRAINER_ARGS),
           "env_kwargs", "eval_episodes", "eval_seed")
#: keys of the BC pre-training of ``bc_maskable_ppo``: the dataset and the keyword arguments of
#: :func:`~agents.bc.pretrain_maskable_ppo`
PRETRAIN_KEYS = ("dataset", *(p.name for p in inspect.signature(pretrain_maskable_ppo).parameters.values()
                              if p.kind is p.KEYWORD_ONLY and p.name not in _TRAINER_ARGS))
_NOT_HYPERPARAMETERS = {"self", "policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model"}
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU", "gelu": "GELU"}


def algorithm_class(algo: str) -> Any:
    """The learner class of ``algo`` (imported on demand)."""
    import importlib

    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {sorted(ALGORITHMS)}")
    module, name = ALGORITHMS[algo]
    return getattr(importlib.import_module(module), name)


def known_keys(algo: str) -> tuple[str, ...]:
    """Every key an entry of ``algo``'s file may hold."""
    if algo == "bc":
        return BC_KEYS
    params = inspect.signature(algorithm_class(algo).__init__).parameters
    hyper = tuple(p for p in params if p not in _NOT_HYPERPARAMETERS)
    extra = ("bc_pretrain",) if algo == "bc_maskable_ppo" else ()
    return ZOO_KEYS + PROJECT_KEYS + ("vec_env",) + extra + hyper


def linear_schedule(initial: float) -> Callable[[float], float]:
    """rl-zoo3's ``lin_<value>``: from ``initial`` down to 0 over training."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _convert(key: str, value: Any) -> Any:
    """rl-zoo3 conventions: ``lin_<x>`` schedules, activation names, lists of train_freq."""
    if isinstance(value, str) and value.startswith("lin_") and key in ("learning_rate", "clip_range"):
        try:
            return linear_schedule(float(value[4:]))
        except ValueError:
            raise ValueError(f"{key}: cannot read the linear schedule {value!r}") from None
    if key == "policy_kwargs":
        if not isinstance(value, Mapping):
            raise ValueError(f"policy_kwargs must be a mapping, got {type(value).__name__} {value!r}")
        value = dict(value)
        act = value.get("activation_fn")
        if isinstance(act, str):
            import torch.nn as nn

            name = _ACTIVATIONS.get(act.lower().removeprefix("nn."), act.removeprefix("nn."))
            if not hasattr(nn, name):
                raise ValueError(f"policy_kwargs.activation_fn {act!r} is not a torch.nn activation; "
                                 f"known: {sorted(_ACTIVATIONS)}")
            value["activation_fn"] = getattr(nn, name)
        if "features_extractor_class" in value:
            from .features import resolve_extractor

            value["features_extractor_class"] = resolve_extractor(value["features_extractor_class"])
        return value
    if key == "train_freq" and isinstance(value, list):
        return tuple(value)
    return value


@dataclass(frozen=True)
class AgentConfig:
    """One entry of a hyper-parameter file, validated.

    :param algo: algorithm name (a key of :data:`ALGORITHMS`).
    :param env_id: environment id the entry is keyed by.
    :param n_timesteps: environment steps of training (RL; 0 for BC).
    :param policy: policy class name (RL).
    :param n_envs: parallel environments (RL).
    :param env_kwargs: keyword arguments of ``gym.make``.
    :param hyperparams: the algorithm's constructor arguments (converted: schedules, activations).
    :param raw: the entry as written (JSON-able; kept with the trained agent).
    :param source: the file it came from.
    :param vec_env: how the ``n_envs`` copies are stepped (:data:`VEC_ENVS`).
    """

    algo: str
    env_id: str
    n_timesteps: int
    policy: str
    n_envs: int
    env_kwargs: dict[str, Any]
    hyperparams: dict[str, Any]
    eval_freq: int = 10_000
    eval_episodes: int = 50
    eval_seed: int = 1_000_003
    checkpoint_freq: int = 50_000
    bc_pretrain: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    vec_env: str = "dummy"


def as_count(name: str, value: Any, low: int = 1) -> int:
    """An integer ≥ ``low``; an integral float (YAML's ``!!float 3e5``) is accepted."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer ≥ {low}, got {value!r}")
    return value


def _check(where: str, entry: Mapping[str, Any], known: tuple[str, ...]) -> None:
    unknown = sorted(str(k) for k in set(entry) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known keys: {sorted(known)}")


def read_zoo_file(path: Path) -> dict[str, Any]:
    """The non-empty mapping keyed by environment id of an rl-zoo3-style YAML file."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"cannot parse {path}: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f"{path}: expected a mapping keyed by environment id")
    return data


def load_agent_config(path: str | Path, algo: str | None = None, env_id: str | None = None) -> AgentConfig:
    """Read and validate one entry of an rl-zoo3-style file.

    :param path: the YAML file.
    :param algo: the algorithm; default the file's stem (``ppo.yml`` -> ``ppo``).
    :param env_id: the entry to use; default the only one, else ``MicroHand-v0``.
    """

    from micromanip_env.envs import MicroHandConfig

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hyper-parameter file not found: {path}")
    algo = algo or path.stem
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r} (from {'--algo' if algo != path.stem else path.name}); "
                         f"known: {sorted(ALGORITHMS)}")
    data = read_zoo_file(path)
    if env_id is None:
        env_id = next(iter(data)) if len(data) == 1 else "MicroHand-v0"
    if env_id not in data:
        raise ValueError(f"{path}: no entry for {env_id!r}; entries: {sorted(data)}")
    entry = data[env_id] or {}
    where = f"{path} [{env_id}]"
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected a mapping of hyper-parameters")
    _check(where, entry, known_keys(algo))
    env_kwargs = dict(entry.get("env_kwargs") or {})
    # the parts env's own keyword arguments (its pool of parts) are checked by the env itself
    own = PARTS_ENV_KEYS if env_id == "MicroHandParts-v0" else ()
    config_kwargs = {k: v for k, v in env_kwargs.items() if k not in own}
    MicroHandConfig.check_keys(config_kwargs, where=f"{where} env_kwargs")
    MicroHandConfig.from_dict(config_kwargs)  # validates the values
    specials = set(ZOO_KEYS) | set(PROJECT_KEYS) | {"bc_pretrain", "vec_env"}
    hyper = {k: _convert(k, v) for k, v in entry.items() if k not in specials}
    project = {k: as_count(f"{where}: {k}", entry[k]) for k in PROJECT_KEYS if k in entry}
    pretrain = dict(entry.get("bc_pretrain") or {})
    _check(f"{where} bc_pretrain", pretrain, PRETRAIN_KEYS)
    if algo == "bc_maskable_ppo" and "dataset" not in pretrain:
        raise ValueError(f"{where}: bc_pretrain needs a dataset id")
    if algo == "bc":
        if "dataset" not in entry:
            raise ValueError(f"{where}: bc needs a dataset id (key 'dataset')")
        return AgentConfig(algo, env_id, 0, "", 1, env_kwargs, hyper, raw=dict(entry), source=str(path),
                           **{k: v for k, v in project.items() if k in ("eval_episodes", "eval_seed")})
    for key in ("n_timesteps", "policy"):
        if key not in entry:
            raise ValueError(f"{where}: missing {key!r}")
    if not isinstance(entry["policy"], str):
        raise ValueError(f"{where}: policy must be a class name, got {entry['policy']!r}")
    from .vec_env import BATCHED_IDS

    vec_env = entry.get("vec_env", "batched" if env_id in BATCHED_IDS else "dummy")
    if vec_env not in VEC_ENVS:
        raise ValueError(f"{where}: vec_env must be one of {list(VEC_ENVS)}, got {vec_env!r}")
    if vec_env == "batched" and env_id not in BATCHED_IDS:
        raise ValueError(f"{where}: vec_env 'batched' needs one of {list(BATCHED_IDS)}, got {env_id!r}; "
                         "use vec_env: dummy")
    return AgentConfig(
        algo, env_id, as_count(f"{where}: n_timesteps", entry["n_timesteps"]), entry["policy"],
        as_count(f"{where}: n_envs", entry.get("n_envs", 1)), env_kwargs, hyper,
        bc_pretrain=pretrain, raw=dict(entry), source=str(path), vec_env=vec_env, **project,
    )
