"""RLlib PPO training of ``MicroHand-v0`` on Ray (the command is :mod:`agents.ray_commands`).

RLlib's current API stack takes an action mask inside the observation: the environment is
wrapped in :class:`MaskedObservation` (``{"action_mask": ..., "observations": ...}``) and the
policy is RLlib's action-masking PPO module (``ActionMaskingTorchRLModule``), which adds
``log(mask)`` to the logits, so a masked action is never sampled. Ray workers do not see
Gymnasium's registry of the driver: the environment reaches them through
``ray.tune.registry.register_env`` and :func:`make_rllib_env`, which imports the package.

Hyper-parameters come from a YAML file in the rl-zoo3 layout, keyed by environment id
(``configs/agents/rllib_ppo.yaml``); unknown keys are rejected with the list of known ones.
A run writes, under its output folder: ``checkpoints/`` (RLlib checkpoints, every
``checkpoint_every`` iterations and ``final``), ``curve.csv`` and ``curve.json`` (one row per
training iteration, see :class:`TrainingPoint`; the JSON also holds the settings). It writes
nothing else: the log folder RLlib's ``Algorithm`` makes (by default an empty
``~/ray_results/<date><random>``) goes into the run folder, as ``logs/``, and is removed at the
end when it stayed empty.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from planner.distributed import connect, require_ray

from .bc import flatten_observation
from .hyperparams import as_count, read_zoo_file
from .runs import write_json

__all__ = [
    "RLLIB_ENV",
    "MaskedObservation",
    "RLlibPPOSettings",
    "RLlibRun",
    "TrainingPoint",
    "build_ppo_config",
    "join_observation",
    "load_rllib_config",
    "make_rllib_env",
    "register_rllib_env",
    "rllib_policy",
    "train_rllib",
]

#: the name the environment creator is registered under with ``register_env``
RLLIB_ENV = "microhand-masked"
#: the parts of a MicroHand observation, in the order :class:`MaskedObservation` joins them
OBSERVATION_PARTS = ("observation", "achieved_goal", "desired_goal")
ACTIVATIONS = ("tanh", "relu", "swish", "silu", "elu", "linear")
SUCCESS_RATE = "success_rate"
INFEASIBLE_ACTIONS = "infeasible_actions"
#: the folder of a run that takes the log folder of RLlib's ``Algorithm`` (``~/ray_results`` by default)
LOG_FOLDER = "logs"


class MaskedObservation(gym.ObservationWrapper):
    """A MicroHand environment whose observation carries its action mask, as RLlib expects.

    The observation becomes a ``Dict`` of ``action_mask`` (``float32``, shape ``(n,)``, 1 for a
    feasible action, from ``action_masks()``) and ``observations`` (``float32``: the parts
    ``observation``, ``achieved_goal``, ``desired_goal`` of the original ``Dict``, joined in
    that order, with their bounds).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        original = env.observation_space
        if not isinstance(original, spaces.Dict) or not isinstance(env.action_space, spaces.Discrete):
            raise TypeError("MaskedObservation wraps a MicroHand environment (Dict observation, Discrete actions)")
        parts = [original[name] for name in OBSERVATION_PARTS]
        low = np.concatenate([part.low for part in parts]).astype(np.float32)
        high = np.concatenate([part.high for part in parts]).astype(np.float32)
        n_actions = int(env.action_space.n)
        self.observation_space = spaces.Dict({
            "action_mask": spaces.Box(0.0, 1.0, (n_actions,), dtype=np.float32),
            "observations": spaces.Box(low, high, dtype=np.float32),
        })

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        mask = self.env.unwrapped.action_masks().astype(np.float32)
        return {"action_mask": mask, "observations": join_observation(observation)}


def join_observation(observation: Mapping[str, np.ndarray]) -> np.ndarray:
    """The parts of a MicroHand observation joined into one ``float32`` vector, as
    :class:`MaskedObservation` hands them to the policy."""
    return flatten_observation(observation, OBSERVATION_PARTS)


def make_rllib_env(env_config: Mapping[str, Any]) -> gym.Env:
    """The environment creator handed to ``register_env``: runs in every Ray worker.

    :param env_config: ``{"env_id": ..., "config": {...}}`` (RLlib's ``EnvContext``), the id
        registered by :mod:`micromanip_env` and the fields of its ``MicroHandConfig``.
    """
    import micromanip_env  # noqa: F401  (registers the ids in this worker process)

    return MaskedObservation(gym.make(env_config["env_id"], config=dict(env_config["config"])))


def register_rllib_env() -> str:
    """Register :func:`make_rllib_env` with Ray Tune's registry under :data:`RLLIB_ENV` (needed
    before ``Algorithm.from_checkpoint`` of a checkpoint of :func:`train_rllib`); return the name."""
    require_ray()
    from ray.tune.registry import register_env

    register_env(RLLIB_ENV, make_rllib_env)
    return RLLIB_ENV


def _real(name: str, value: Any, low: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < low:
        raise ValueError(f"{name} must be a finite number ≥ {low}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class RLlibPPOSettings:
    """One entry of an RLlib PPO configuration file (names and meanings as in RLlib's ``PPOConfig``).

    :param env_id: the environment id (the key of the entry), ``MicroHand-v0`` or another id
        registered by :mod:`micromanip_env`.
    :param n_timesteps: environment steps to train for (the last iteration may overshoot).
    :param env_kwargs: keyword arguments of ``gym.make`` (``MicroHandConfig`` fields, or
        ``config``: a YAML path read on the driver).
    :param num_env_runners: Ray actors that sample episodes (0: sample in the driver).
    :param num_envs_per_env_runner: environment copies each runner steps.
    :param num_cpus_per_env_runner: CPUs Ray reserves per runner.
    :param train_batch_size: environment steps per training iteration.
    :param minibatch_size: steps per SGD minibatch.
    :param num_epochs: SGD passes over each batch.
    :param lr: Adam learning rate.
    :param gamma: discount factor.
    :param lambda_: GAE λ.
    :param clip_param: PPO ratio clip ε.
    :param vf_clip_param: value-loss clip, in reward units.
    :param entropy_coeff: entropy bonus weight.
    :param vf_loss_coeff: value-loss weight.
    :param kl_coeff: initial KL penalty weight (0 turns the KL loss off).
    :param grad_clip: gradient-norm clip (``None``: none).
    :param fcnet_hiddens: hidden layer widths of the policy and value networks.
    :param fcnet_activation: their activation.
    :param vf_share_layers: the value head shares the policy's hidden layers.
    :param checkpoint_every: iterations between checkpoints (0: only the final one).
    """

    env_id: str = "MicroHand-v0"
    n_timesteps: int = 200_000  # env steps
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    num_env_runners: int = 1  # actors
    num_envs_per_env_runner: int = 1  # envs
    num_cpus_per_env_runner: float = 1.0  # CPUs
    train_batch_size: int = 4000  # env steps
    minibatch_size: int = 128  # env steps
    num_epochs: int = 10  # passes
    lr: float = 3e-4  # 1
    gamma: float = 0.99  # 1
    lambda_: float = 0.95  # 1
    clip_param: float = 0.2  # 1
    vf_clip_param: float = 10.0  # reward
    entropy_coeff: float = 0.0  # 1
    vf_loss_coeff: float = 0.5  # 1
    kl_coeff: float = 0.2  # 1
    grad_clip: float | None = 0.5  # gradient norm
    fcnet_hiddens: tuple[int, ...] = (256, 256)  # units
    fcnet_activation: str = "tanh"
    vf_share_layers: bool = False
    checkpoint_every: int = 10  # iterations

    def __post_init__(self) -> None:
        from micromanip_env.envs import ENV_IDS

        if self.env_id not in ENV_IDS:
            raise ValueError(f"unknown environment id {self.env_id!r}; known ids: {sorted(ENV_IDS)}")
        if not isinstance(self.env_kwargs, Mapping):
            raise ValueError(f"env_kwargs must be a mapping, got {self.env_kwargs!r}")
        for name in ("n_timesteps", "num_envs_per_env_runner", "train_batch_size", "minibatch_size", "num_epochs"):
            object.__setattr__(self, name, as_count(name, getattr(self, name)))
        for name in ("num_env_runners", "checkpoint_every"):
            object.__setattr__(self, name, as_count(name, getattr(self, name), 0))
        if self.minibatch_size > self.train_batch_size:
            raise ValueError(
                f"minibatch_size {self.minibatch_size} exceeds train_batch_size {self.train_batch_size}"
            )
        for name in ("num_cpus_per_env_runner", "lr", "clip_param", "vf_clip_param", "entropy_coeff",
                     "vf_loss_coeff", "kl_coeff"):
            object.__setattr__(self, name, _real(name, getattr(self, name), 0.0))
        for name in ("gamma", "lambda_"):
            value = _real(name, getattr(self, name), 0.0)
            if value > 1:
                raise ValueError(f"{name} must lie in [0, 1], got {value}")
            object.__setattr__(self, name, value)
        if self.grad_clip is not None:
            object.__setattr__(self, "grad_clip", _real("grad_clip", self.grad_clip, 0.0))
        hiddens = self.fcnet_hiddens
        if isinstance(hiddens, str | int) or not hiddens:
            raise ValueError(f"fcnet_hiddens must be a non-empty list of layer widths, got {hiddens!r}")
        object.__setattr__(self, "fcnet_hiddens", tuple(as_count("fcnet_hiddens", w) for w in hiddens))
        if self.fcnet_activation not in ACTIVATIONS:
            raise ValueError(f"fcnet_activation must be one of {ACTIVATIONS}, got {self.fcnet_activation!r}")
        if not isinstance(self.vf_share_layers, bool):
            raise ValueError(f"vf_share_layers must be true or false, got {self.vf_share_layers!r}")
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, env_id: str, values: Mapping[str, Any], where: str = "RLlib PPO settings") -> RLlibPPOSettings:
        """Build the entry of ``env_id``, rejecting unknown keys with the list of known ones."""
        if not isinstance(values, Mapping):
            raise ValueError(f"{where}: the entry of {env_id!r} must be a mapping of settings")
        known = [name for name in cls.field_names() if name != "env_id"]
        unknown = sorted(str(key) for key in set(values) - set(known))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown} under {env_id!r}; known keys: {known}")
        return cls(env_id=env_id, **values)

    def environment_config(self) -> dict[str, Any]:
        """The ``env_config`` of :func:`make_rllib_env`: the id and every ``MicroHandConfig``
        field, resolved and validated here on the driver (workers read no files)."""
        from micromanip_env.envs import ENV_IDS, MicroHandConfig

        kwargs = {**ENV_IDS[self.env_id], **self.env_kwargs}
        config = MicroHandConfig.resolve(kwargs.pop("config", None), kwargs)
        return {"env_id": self.env_id, "config": config.as_dict()}

    def as_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(self)
        values["fcnet_hiddens"] = list(self.fcnet_hiddens)
        return values


def load_rllib_config(path: str | Path, env_id: str | None = None) -> RLlibPPOSettings:
    """Read one entry of an RLlib PPO configuration file (a YAML mapping keyed by env id).

    :param env_id: the entry to read; may be left out when the file has only one.
    """

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"RLlib config not found: {path}")
    data = read_zoo_file(path)
    if env_id is None:
        if len(data) != 1:
            raise ValueError(f"{path} holds several environments {sorted(data)}: choose one (env_id)")
        env_id = next(iter(data))
    if env_id not in data:
        raise ValueError(f"{path} has no entry {env_id!r}; entries: {sorted(data)}")
    return RLlibPPOSettings.from_dict(env_id, data[env_id] or {}, where=str(path))


def _count_infeasible(*, episode: Any, metrics_logger: Any = None, **_: Any) -> None:
    """``on_episode_step``: count actions the environment found infeasible (none when the mask holds)."""
    if metrics_logger is not None:
        info = episode.get_infos(-1)
        metrics_logger.log_value(INFEASIBLE_ACTIONS, int(not info.get("feasible", True)), reduce="lifetime_sum")


def _log_success(*, episode: Any, metrics_logger: Any = None, **_: Any) -> None:
    """``on_episode_end``: the success rate over the last 100 episodes."""
    if metrics_logger is not None:
        info = episode.get_infos(-1)
        metrics_logger.log_value(SUCCESS_RATE, float(bool(info.get("is_success", False))), reduce="mean", window=100)


def _masking_module() -> type:
    try:
        from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule
    except ImportError as exc:
        raise ImportError(
            f"this Ray has no ActionMaskingTorchRLModule ({exc}); install a Ray release that ships "
            "ray.rllib.examples.rl_modules.classes.action_masking_rlm"
        ) from None
    return ActionMaskingTorchRLModule


def build_ppo_config(settings: RLlibPPOSettings, seed: int = 0) -> Any:
    """The RLlib ``PPOConfig`` of ``settings`` on the masked MicroHand environment, seeded."""
    require_ray()
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    model = DefaultModelConfig(fcnet_hiddens=list(settings.fcnet_hiddens), fcnet_activation=settings.fcnet_activation,
                               vf_share_layers=settings.vf_share_layers)
    return (
        PPOConfig()
        .environment(RLLIB_ENV, env_config=settings.environment_config())
        .env_runners(num_env_runners=settings.num_env_runners, num_envs_per_env_runner=settings.num_envs_per_env_runner,
                     num_cpus_per_env_runner=settings.num_cpus_per_env_runner)
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=settings.train_batch_size, minibatch_size=settings.minibatch_size,
                  num_epochs=settings.num_epochs, lr=settings.lr, gamma=settings.gamma, lambda_=settings.lambda_,
                  clip_param=settings.clip_param, vf_clip_param=settings.vf_clip_param,
                  entropy_coeff=settings.entropy_coeff, vf_loss_coeff=settings.vf_loss_coeff,
                  kl_coeff=settings.kl_coeff, use_kl_loss=settings.kl_coeff > 0, grad_clip=settings.grad_clip)
        .rl_module(rl_module_spec=RLModuleSpec(module_class=_masking_module(), model_config=model))
        .callbacks(on_episode_step=_count_infeasible, on_episode_end=_log_success)
        .debugging(seed=seed)
    )


class TrainingPoint(NamedTuple):
    """One training iteration of the learning curve (``nan`` where RLlib reported nothing yet)."""

    iteration: int
    env_steps: int  # lifetime
    episodes: int  # lifetime
    episode_return_mean: float  # over the last 100 episodes
    episode_len_mean: float  # steps
    success_rate: float  # over the last 100 episodes
    infeasible_actions: float  # lifetime count; 0 when the mask is honoured
    policy_loss: float
    vf_loss: float
    entropy: float  # nats
    seconds: float  # wall clock since the start of training

    @classmethod
    def from_result(cls, result: Mapping[str, Any], seconds: float) -> TrainingPoint:
        from ray.rllib.core import DEFAULT_MODULE_ID
        from ray.rllib.utils.metrics import (
            ENV_RUNNER_RESULTS,
            EPISODE_LEN_MEAN,
            EPISODE_RETURN_MEAN,
            LEARNER_RESULTS,
            NUM_ENV_STEPS_SAMPLED_LIFETIME,
            NUM_EPISODES_LIFETIME,
        )

        runners = result.get(ENV_RUNNER_RESULTS, {})
        learner = result.get(LEARNER_RESULTS, {}).get(DEFAULT_MODULE_ID, {})

        def number(source: Mapping[str, Any], key: str) -> float:
            value = source.get(key, math.nan)
            return float(value) if isinstance(value, int | float | np.number) else math.nan

        return cls(
            iteration=int(result["training_iteration"]),
            env_steps=int(number(result, NUM_ENV_STEPS_SAMPLED_LIFETIME)),
            episodes=int(np.nan_to_num(number(runners, NUM_EPISODES_LIFETIME))),
            episode_return_mean=number(runners, EPISODE_RETURN_MEAN),
            episode_len_mean=number(runners, EPISODE_LEN_MEAN),
            success_rate=number(runners, SUCCESS_RATE),
            infeasible_actions=number(runners, INFEASIBLE_ACTIONS),
            policy_loss=number(learner, "policy_loss"),
            vf_loss=number(learner, "vf_loss"),
            entropy=number(learner, "entropy"),
            seconds=seconds,
        )


class RLlibRun(NamedTuple):
    """What :func:`train_rllib` produced."""

    out: Path  # the run folder
    checkpoint: Path  # the final RLlib checkpoint (``Algorithm.from_checkpoint``)
    curve: list[TrainingPoint]
    settings: RLlibPPOSettings
    seed: int


@contextlib.contextmanager
def _algorithm_logs_in(folder: Path) -> Iterator[None]:
    """While building an ``Algorithm``: its log folder goes under ``folder``, not ``~/ray_results``.

    An ``Algorithm`` built outside Tune is a Tune ``Trainable`` without storage, which makes a
    fresh folder under ``ray.tune.trainable.trainable.DEFAULT_STORAGE_PATH`` (``~/ray_results``)
    when it is constructed; that module-level name is pointed at ``folder`` meanwhile.
    """
    from ray.tune.trainable import trainable

    default = trainable.DEFAULT_STORAGE_PATH
    trainable.DEFAULT_STORAGE_PATH = str(folder)
    try:
        yield
    finally:
        trainable.DEFAULT_STORAGE_PATH = default


def _remove_empty_folders(folder: Path) -> None:
    """Remove ``folder`` and the folders below it that hold no file."""
    if not folder.is_dir():
        return
    for below in sorted(folder.rglob("*"), key=lambda path: len(path.parts), reverse=True):
        if below.is_dir() and not any(below.iterdir()):
            below.rmdir()
    if not any(folder.iterdir()):
        folder.rmdir()


def _write_curve(out: Path, curve: list[TrainingPoint], settings: RLlibPPOSettings, seed: int) -> None:
    with (out / "curve.csv").open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(TrainingPoint._fields)
        writer.writerows(curve)
    summary = {"settings": settings.as_dict(), "seed": seed, "curve": [point._asdict() for point in curve]}
    write_json(out / "curve.json", summary)  # null where the CSV says nan


def train_rllib(
    config_path: str | Path,
    timesteps: int | None = None,
    seed: int = 0,
    address: str | None = None,
    out: str | Path | None = None,
    *,
    env_id: str | None = None,
    progress: bool = True,
) -> RLlibRun:
    """Train RLlib PPO with action masking on a MicroHand environment.

    :param config_path: an RLlib PPO configuration file (``configs/agents/rllib_ppo.yaml``).
    :param timesteps: environment steps, overriding the file's ``n_timesteps``.
    :param seed: seed of the environments, the networks and the sampling.
    :param address: the Ray cluster, as in :func:`planner.distributed.connect` (default: a local
        Ray instance); the env runners run on its nodes.
    :param out: the run folder (default ``runs/rllib_ppo/<env id>-seed<seed>``); the run
        writes nowhere else (see the module).
    :param env_id: the file's entry to train on, when it has several.
    :param progress: show a ``tqdm`` bar of environment steps.
    """
    settings = load_rllib_config(config_path, env_id)
    if timesteps is not None:
        settings = dataclasses.replace(settings, n_timesteps=as_count("timesteps", timesteps))
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer ≥ 0, got {seed!r}")
    out = Path(out) if out is not None else Path("runs") / "rllib_ppo" / f"{settings.env_id}-seed{seed}"
    out = out.resolve()
    config = build_ppo_config(settings, seed)
    from tqdm.auto import tqdm

    connect(address)
    register_rllib_env()
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    try:
        with _algorithm_logs_in(out / LOG_FOLDER):
            algo = config.build_algo()
    except BaseException:
        _remove_empty_folders(out / LOG_FOLDER)
        raise
    curve: list[TrainingPoint] = []
    start = time.perf_counter()
    try:
        with tqdm(total=settings.n_timesteps, unit="step", desc="train-rllib", disable=not progress) as bar:
            while not curve or curve[-1].env_steps < settings.n_timesteps:
                point = TrainingPoint.from_result(algo.train(), time.perf_counter() - start)
                bar.update(min(point.env_steps, settings.n_timesteps) - bar.n)
                bar.set_postfix(ret=f"{point.episode_return_mean:.2f}", success=f"{point.success_rate:.2f}")
                curve.append(point)
                _write_curve(out, curve, settings, seed)
                if settings.checkpoint_every and point.iteration % settings.checkpoint_every == 0:
                    algo.save_to_path(out / "checkpoints" / f"iter_{point.iteration:06d}")
        final = Path(algo.save_to_path(out / "checkpoints" / "final"))
    finally:
        algo.stop()
        _remove_empty_folders(out / LOG_FOLDER)
    return RLlibRun(out, final, curve, settings, seed)


def rllib_policy(checkpoint: str | Path) -> Callable[[Mapping[str, np.ndarray], np.ndarray], int]:
    """The greedy policy of a trained module, as ``act(observation, action_mask) -> action``.

    :param checkpoint: a checkpoint written by :func:`train_rllib` (``checkpoints/final``) or
        the folder of its RLModule.
    :returns: a function of a MicroHand observation (the ``Dict``) and the action mask that
        returns the feasible action of highest probability (the ``Policy`` of
        :mod:`agents.evaluation`). The module runs in this process; Ray need not be initialised.
    """
    require_ray()
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    path = Path(checkpoint)
    module_dir = path / "learner_group" / "learner" / "rl_module" / DEFAULT_MODULE_ID
    if not (module_dir.is_dir() or (path / "class_and_ctor_args.pkl").is_file()):
        raise FileNotFoundError(f"no RLlib checkpoint at {path}")
    module = RLModule.from_checkpoint(module_dir if module_dir.is_dir() else path)

    def act(observation: Mapping[str, np.ndarray], action_mask: np.ndarray) -> int:
        mask = torch.as_tensor(np.asarray(action_mask, dtype=np.float32))[None]
        joined = torch.as_tensor(join_observation(observation))[None]
        batch = {Columns.OBS: {"action_mask": mask, "observations": joined}}
        with torch.no_grad():
            logits = module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS][0]
        return int(torch.argmax(logits))

    return act
