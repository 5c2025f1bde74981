"""Training of every agent from its hyper-parameter file (``micromanip train``).

Reinforcement learning runs stable-baselines3 / sb3-contrib on ``n_envs`` copies of the
environment in one process (``DummyVecEnv``: same seed, same result), with a progress bar,
TensorBoard logs, checkpoints and a learning curve: every ``eval_freq`` environment steps the
greedy policy is evaluated on a fixed set of held-out goals (success rate and normalised
score against the planner, see :mod:`agents.evaluation`). Behaviour cloning trains
:class:`~agents.bc.BCPolicy` on a Minari dataset; ``bc_maskable_ppo`` first clones the
dataset into the MaskablePPO actor (:func:`~agents.bc.pretrain_maskable_ppo`), then runs PPO.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .evaluation import GoalSet, evaluate_policy, make_eval_env
from .hyperparams import AgentConfig, algorithm_class
from .runs import AGENT_FILE, BC_FILE, CURVE_FILE, MASKED, MODEL_FILE, policy_of, write_json
from .vec_env import BatchedVecEnv, evaluate_batched, make_batched_eval_env

__all__ = ["BC_CHECKPOINTS", "TrainResult", "default_run_dir", "train"]

#: A behaviour-cloning run keeps this many intermediate policies in ``checkpoints/`` (every
#: ``epochs // BC_CHECKPOINTS`` epochs), beside the final ``policy.pt``.
BC_CHECKPOINTS = 10


@dataclass(frozen=True)
class TrainResult:
    """What a training produced.

    :param run_dir: the run folder (see :mod:`agents.runs`).
    :param algo: algorithm.
    :param train_steps: environment steps of training.
    :param train_seconds: wall time of training, s.
    :param final: last evaluation (``success_rate``, ``score``) on the curve's goals.
    """

    run_dir: Path
    algo: str
    train_steps: int
    train_seconds: float
    final: dict[str, float]


def default_run_dir(config: AgentConfig, seed: int) -> Path:
    """``runs/<algo>-<object>-s<seed>``."""
    obj = Path(str(config.env_kwargs.get("object", "b"))).stem
    return Path("runs") / f"{config.algo}-{obj}-s{seed}"


def _parts_episodes(env: Any, n_episodes: int, seed: int) -> list[tuple[dict[str, Any], float]]:
    """The learning curve's episodes on ``MicroHandParts-v0``: goal ``i`` from ``default_rng(seed)``
    on part ``i mod num_parts`` of the training pool (the test parts stay for the final
    evaluation, ``micromanip tasks evaluate --task parts``), with the planner's optimal cost."""
    from .tasks import goal_episodes

    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"the number of evaluation goals must be an integer ≥ 1, got {n_episodes!r}")
    return goal_episodes(env, n_episodes, seed)


class _Curve:
    """Periodic greedy evaluation on fixed goals, kept as a learning curve."""

    def __init__(self, config: AgentConfig, folder: Path) -> None:
        self.env = make_eval_env(config.env_id, config.env_kwargs)
        #: MicroHandParts-v0: (reset options, optimal cost) of each episode, on the training pool
        self.episodes: list[tuple[dict[str, Any], float]] | None = None
        if config.env_id == "MicroHandParts-v0":
            self.episodes = _parts_episodes(self.env, config.eval_episodes, config.eval_seed)
            self.goals = GoalSet(tuple(o["theta_goal"] for o, _ in self.episodes),
                                 tuple(c for _, c in self.episodes), config.eval_seed)
        else:
            self.goals = GoalSet.draw(self.env, config.eval_episodes, config.eval_seed)
        self.algo = config.algo
        #: the goals' episodes all at once (SB3 models on an id with a batched twin)
        self.batched = make_batched_eval_env(config.env_id, len(self.goals), config.env_kwargs) \
            if config.vec_env == "batched" and config.algo != "bc" else None
        self.path = folder / CURVE_FILE
        self.data: dict[str, list[float]] = {"timesteps": [], "success_rate": [], "score": [],
                                              "mean_cost": [], "seconds": []}

    def __call__(self, model: Any, timesteps: int, seconds: float) -> dict[str, float]:
        if self.batched is not None:
            row = evaluate_batched(model, self.batched, self.goals, self.algo, self.algo, self.algo in MASKED)
        elif self.episodes is not None:
            from .evaluation import run_episode, summarise

            t0 = time.perf_counter()
            act = policy_of(model, self.algo)
            results = [run_episode(act, self.env, self.goals.seed + i, dict(options), optimal)
                       for i, (options, optimal) in enumerate(self.episodes)]
            row = summarise(self.algo, self.algo, results, time.perf_counter() - t0)
        else:
            row = evaluate_policy(policy_of(model, self.algo), self.env, self.goals, self.algo, self.algo)
        record = {"timesteps": timesteps, "success_rate": row.success_rate, "score": row.score,
                  "mean_cost": row.mean_cost, "seconds": seconds}
        for key, value in record.items():
            self.data[key].append(value)
        write_json(self.path, self.data)
        return record


def _callbacks(config: AgentConfig, curve: _Curve, folder: Path, total: int, progress: bool, t0: float) -> list:
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

    class CurveCallback(BaseCallback):
        """Evaluates every ``eval_freq`` environment steps and logs to TensorBoard."""

        def __init__(self) -> None:
            super().__init__()
            self.next_eval = config.eval_freq

        def _on_training_start(self) -> None:
            self._evaluate()

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                self.next_eval += config.eval_freq
                self._evaluate()
            return True

        def _evaluate(self) -> None:
            record = curve(self.model, int(self.num_timesteps), time.perf_counter() - t0)
            self.logger.record("eval/success_rate", record["success_rate"])
            self.logger.record("eval/normalised_score", record["score"])

    class ProgressCallback(BaseCallback):
        """A tqdm bar over environment steps."""

        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc=f"training {config.algo}", unit="step", file=sys.stderr)

        def _on_step(self) -> bool:
            self.bar.update(self.model.num_timesteps - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    callbacks = [CurveCallback(),
                 CheckpointCallback(max(1, config.checkpoint_freq // config.n_envs), str(folder / "checkpoints"),
                                    name_prefix=config.algo)]
    if progress:
        callbacks.append(ProgressCallback())
    return callbacks


def _make_vec_env(config: AgentConfig, seed: int) -> Any:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    import micromanip_env  # noqa: F401  (registers the environments)

    if config.vec_env == "batched":
        env = BatchedVecEnv(config.env_id, config.n_envs, config.env_kwargs)
        env.seed(seed)  # copy i: seed + i at the first reset, as make_vec_env seeds them
        return env
    env_id = config.env_id
    return make_vec_env(env_id, n_envs=config.n_envs, seed=seed, env_kwargs=dict(config.env_kwargs),
                        vec_env_cls=DummyVecEnv)


def _train_rl(config: AgentConfig, seed: int, steps: int, folder: Path, progress: bool) -> tuple[Any, dict]:
    from stable_baselines3.common.utils import set_random_seed

    set_random_seed(seed)
    env = _make_vec_env(config, seed)
    cls = algorithm_class(config.algo)
    model = cls(config.policy, env, seed=seed, device="cpu", verbose=0, tensorboard_log=str(folder / "tb"),
                **config.hyperparams)
    extra: dict[str, Any] = {}
    t0 = time.perf_counter()
    if config.algo == "bc_maskable_ppo":
        from .bc import pretrain_maskable_ppo
        from .demos import load_demonstrations

        options = dict(config.bc_pretrain)
        demos = load_demonstrations(options.pop("dataset"))
        history = pretrain_maskable_ppo(model, demos, seed=seed, progress=progress, **options)
        extra["bc_pretrain"] = {"transitions": len(demos), "final_accuracy": history["accuracy"][-1],
                                "seconds": time.perf_counter() - t0}
    curve = _Curve(config, folder)
    model.learn(total_timesteps=steps, callback=_callbacks(config, curve, folder, steps, progress, t0),
                tb_log_name=config.algo, progress_bar=False)
    seconds = time.perf_counter() - t0
    last = curve(model, int(model.num_timesteps), seconds) if curve.data["timesteps"][-1] != model.num_timesteps \
        else {k: v[-1] for k, v in curve.data.items()}
    model.save(folder / MODEL_FILE)
    env.close()
    return model, {"train_steps": int(model.num_timesteps), "train_seconds": seconds, "final": last, **extra}


def _train_bc(config: AgentConfig, seed: int, folder: Path, progress: bool) -> tuple[Any, dict]:
    import minari
    from torch.utils.tensorboard import SummaryWriter

    from .bc import BCConfig, train_bc
    from .demos import load_demonstrations

    options = dict(config.hyperparams)
    dataset_id = options.pop("dataset")
    dataset = minari.load_dataset(dataset_id)
    demos = load_demonstrations(dataset)
    writer = SummaryWriter(str(folder / "tb" / "bc_1"))

    def log(epoch: int, record: Mapping[str, float]) -> None:
        for key, value in record.items():
            if not math.isnan(value):
                writer.add_scalar(f"bc/{key}", value, epoch)

    bc_config = BCConfig(**options, seed=seed)
    every = max(1, bc_config.epochs // BC_CHECKPOINTS)
    checkpoints = folder / "checkpoints"
    checkpoints.mkdir(parents=True, exist_ok=True)

    def keep(epoch: int, policy: Any) -> None:
        if (epoch + 1) % every == 0 and epoch + 1 < bc_config.epochs:  # the final model is BC_FILE
            policy.save(checkpoints / f"bc_epoch_{epoch + 1:05d}.pt")

    t0 = time.perf_counter()
    policy, history = train_bc(demos, bc_config, observation_space=dataset.observation_space,
                               progress=progress, log=log, checkpoint=keep,
                               metadata={"env_id": config.env_id, "env_kwargs": config.env_kwargs,
                                         "dataset": dataset_id})
    seconds = time.perf_counter() - t0
    writer.close()
    policy.save(folder / BC_FILE)
    curve = _Curve(config, folder)
    last = curve(policy, 0, seconds)
    return policy, {"train_steps": 0, "train_seconds": seconds, "final": last, "dataset": dataset_id,
                    "transitions": len(demos), "val_accuracy": history["val_accuracy"][-1],
                    "train_accuracy": history["train_accuracy"][-1]}


def train(config: AgentConfig, *, seed: int = 0, timesteps: int | None = None, out: str | Path | None = None,
          progress: bool = True, threads: int = 1, command: str = "") -> TrainResult:
    """Train the agent of ``config`` and write its run folder.

    :param config: a validated hyper-parameter entry (:func:`agents.hyperparams.load_agent_config`).
    :param seed: seed of the networks, the environments and the batches.
    :param timesteps: environment steps (RL); default the entry's ``n_timesteps``.
    :param out: run folder; default :func:`default_run_dir`.
    :param progress: show progress bars.
    :param threads: torch intra-op threads (1 keeps runs reproducible and small machines usable).
    :param command: the command line, recorded in ``agent.json``.
    """
    import torch

    torch.set_num_threads(threads)
    if timesteps is not None and (isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1):
        raise ValueError(f"timesteps must be an integer ≥ 1, got {timesteps!r}")
    steps = int(timesteps or config.n_timesteps)
    folder = Path(out) if out is not None else default_run_dir(config, seed)
    folder.mkdir(parents=True, exist_ok=True)
    if config.algo == "bc":
        _, info = _train_bc(config, seed, folder, progress)
    else:
        _, info = _train_rl(config, seed, steps, folder, progress)
    meta = {"algo": config.algo, "env_id": config.env_id, "env_kwargs": config.env_kwargs, "seed": seed,
            "n_timesteps": steps if config.algo != "bc" else 0, "n_envs": config.n_envs, "policy": config.policy,
            "config": config.raw, "config_file": config.source, "command": command,
            "torch_threads": threads, **info}
    write_json(folder / AGENT_FILE, meta)
    return TrainResult(folder, config.algo, info["train_steps"], info["train_seconds"], info["final"])
