"""Agents on the gaiting benchmarks ``MicroHandGait-v0`` and ``MicroHandParts-v0``, against the planner.

- :class:`PartsExpert`: the closed-loop planner expert of ``MicroHandParts-v0`` (one
  :class:`~agents.expert.PlannerExpert` per part, built when the part first comes up).
- :func:`record_task_dataset`: a Minari dataset of expert episodes per task
  (:data:`TASK_DATASETS`); episode ``i`` is reset with seed ``seed + i``.
- :func:`evaluation_episodes` and :func:`run_episodes`: held-out episodes (goal, and on
  ``MicroHandParts-v0`` a *test* part) with the planner's optimal cost from rest, run in the
  task's own environment (its episode length; an infeasible action drops the object).
- :func:`stratified_bootstrap`: the mean over training seeds of a per-episode figure with a
  95 % interval (episodes resampled within each seed, as rliable's stratified bootstrap).

``micromanip tasks demos|bc|evaluate|plot`` run them (``docs/agents.md``, "Gaiting benchmarks").
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from .bc import ARCHITECTURES

__all__ = [
    "TASKS", "TASK_DATASETS", "PartsExpert", "evaluation_episodes", "goal_episodes", "make_task_env",
    "record_task_dataset",
    "register", "run_episodes", "stratified_bootstrap",
]

#: task name -> (env id, keyword arguments of the training environment)
TASKS: dict[str, tuple[str, dict[str, Any]]] = {
    "gait-b": ("MicroHandGait-v0", {"object": "b"}),
    "gait-a": ("MicroHandGait-v0", {"object": "a"}),
    "gait-c": ("MicroHandGait-v0", {"object": "c"}),
    "parts": ("MicroHandParts-v0", {"split": "train", "num_parts": 100, "cache_size": 128}),
    # the same task on a pool of 1,000 training parts (same test parts)
    "parts-1000": ("MicroHandParts-v0", {"split": "train", "num_parts": 1000, "cache_size": 128}),
}
#: task name -> Minari dataset id of its expert demonstrations
TASK_DATASETS = {name: f"micromanip/{name}/astar-expert-v0" for name in TASKS}
#: evaluation environment of each env id (the test split for the parts task)
_EVAL_KWARGS = {"MicroHandGait-v0": {}, "MicroHandParts-v0": {"split": "test", "cache_size": 128}}


def _task(name: str) -> tuple[str, dict[str, Any]]:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {sorted(TASKS)}")
    env_id, kwargs = TASKS[name]
    return env_id, dict(kwargs)


def _task_eval_kwargs(name: str) -> dict[str, Any]:
    env_id, kwargs = _task(name)
    kwargs = {k: v for k, v in kwargs.items() if k not in ("split", "num_parts")}
    kwargs.update(_EVAL_KWARGS[env_id])
    return kwargs


def make_task_env(name: str, evaluation: bool = False, **overrides: Any) -> gym.Env:
    """The training (or, with ``evaluation``, the evaluation) environment of a task."""
    import micromanip_env  # noqa: F401  (registers the environments)

    env_id, kwargs = _task(name)
    if evaluation:
        kwargs = _task_eval_kwargs(name)
    kwargs.update(overrides)
    return gym.make(env_id, **kwargs)


class PartsExpert:
    """The planner's closed-loop expert on ``MicroHandParts-v0``: the :class:`PlannerExpert`
    of the current part (kept for the last ``cache_size`` parts).

    :param env: a ``MicroHandParts-v0`` environment (wrapped or not).
    :param cache_size: parts whose planners are kept.
    """

    def __init__(self, env: gym.Env, cache_size: int = 128) -> None:
        from micromanip_env.envs.parts_env import MicroHandPartsEnv

        base = getattr(env, "unwrapped", env)
        if not isinstance(base, MicroHandPartsEnv):
            raise TypeError(f"expected a MicroHandParts-v0 environment, got {type(base).__name__}")
        self.base = base
        self.cache_size = int(cache_size)
        self._experts: OrderedDict[str, Any] = OrderedDict()

    def expert(self) -> Any:
        """The :class:`PlannerExpert` of the current part."""
        from planner import StableRotationPlanner

        from .expert import PlannerExpert

        name = self.base.part_name
        entry = self._experts.get(name)
        if entry is not None and entry.base is self.base.inner:
            self._experts.move_to_end(name)
            return entry
        inner = self.base.inner
        # a gait table over the task's goals (the default covers ten turns: seconds more per part)
        search = StableRotationPlanner(inner.model, w_rot=inner.config.w_rot, detours=inner.config.detours,
                                       gait_goal=max(inner.config.goal_bound, 1e-3))
        entry = PlannerExpert(inner, search)
        self._experts[name] = entry
        while len(self._experts) > self.cache_size:
            self._experts.popitem(last=False)
        return entry

    def __call__(self, obs: Any = None) -> int:
        return self.expert()(obs)

    def reset(self) -> None:
        self.expert().reset()

    def optimal_cost(self, theta_goal: float) -> float:
        """Optimal cost from rest on the current part, µm."""
        return self.expert().optimal_cost(theta_goal)


def _expert_for(env: gym.Env) -> Any:
    from micromanip_env.envs.parts_env import MicroHandPartsEnv

    from .expert import PlannerExpert

    if isinstance(env.unwrapped, MicroHandPartsEnv):
        return PartsExpert(env)
    return PlannerExpert(env)


def _record(env: gym.Env, expert: Any, seed: int, episode_id: int) -> Any:
    from .demos import episode_buffer

    return episode_buffer(env, expert, seed, env.unwrapped, episode_id,
                          extra_infos=lambda info: {"part_index": int(info.get("part_index", -1))})


def record_task_dataset(name: str, n_episodes: int = 500, seed: int = 0, *, overwrite: bool = False,
                        progress: bool = True) -> Any:
    """Record ``n_episodes`` expert episodes of task ``name`` as the Minari dataset
    :data:`TASK_DATASETS` ``[name]`` (infos as :mod:`agents.demos`'s, plus ``part_index``)."""
    import minari
    from tqdm.auto import tqdm

    from .demos import ALGORITHM_NAME, _author, _random_policy_score, _requirements, default_code_permalink

    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be an integer ≥ 1, got {n_episodes!r}")
    _task(name)
    dataset_id = TASK_DATASETS[name]
    if dataset_id in minari.list_local_datasets():
        if not overwrite:
            raise ValueError(f"dataset {dataset_id!r} exists; pass overwrite=True (--force) to replace it")
        minari.delete_dataset(dataset_id)
    env = make_task_env(name)
    expert = _expert_for(env)
    buffers = [_record(env, expert, seed + i, i)
               for i in tqdm(range(n_episodes), desc=f"recording {dataset_id}", disable=not progress)]
    returns = [float(np.sum(b.rewards)) for b in buffers]
    successes = sum(bool(b.infos["is_success"][-1]) for b in buffers)
    env_id, kwargs = _task(name)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*author_email.*", category=UserWarning)
        dataset = minari.create_dataset_from_buffers(
            dataset_id=dataset_id, buffer=buffers, env=env.spec, eval_env=env.spec, algorithm_name=ALGORITHM_NAME,
            author=_author(), author_email=None, code_permalink=default_code_permalink(),
            ref_min_score=_random_policy_score(env, min(n_episodes, 50), seed),
            ref_max_score=float(np.mean(returns)),
            description=(f"{n_episodes} episodes of the optimal planner (closed loop) on {env_id} with {kwargs}; "
                         f"episode i is reset with seed {seed} + i; {successes}/{n_episodes} reach the goal."),
            requirements=_requirements(),
        )
    env.close()
    return dataset


# -- evaluation --------------------------------------------------------------------------------
def evaluation_episodes(name: str, n_episodes: int, seed: int = 10_000) -> tuple[gym.Env, list[tuple]]:
    """The evaluation environment of task ``name`` and ``n_episodes`` held-out episodes
    ``(reset options, optimal cost)`` (:func:`goal_episodes`); on the parts task, test part
    ``i mod num_parts`` for episode ``i``."""
    env = make_task_env(name, evaluation=True)
    return env, goal_episodes(env, n_episodes, seed)


def goal_episodes(env: gym.Env, n_episodes: int, seed: int) -> list[tuple[dict[str, Any], float]]:
    """``n_episodes`` episodes ``(reset options, optimal cost)`` of ``env``: goal ``i`` uniform over
    the goal range from ``default_rng(seed)``, on part ``i mod num_parts`` of a parts env, each
    reset once with seed ``seed + i`` for the planner's optimal cost."""
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    low, high = base.config.goal_range
    expert = _expert_for(env)
    episodes = []
    n_parts = getattr(base, "num_parts", None)
    for i in range(n_episodes):
        options: dict[str, Any] = {"theta_goal": float(rng.uniform(low, high))}
        if n_parts is not None:
            options["part_index"] = i % n_parts
        env.reset(seed=seed + i, options=options)
        episodes.append((options, expert.optimal_cost(options["theta_goal"])))
    return episodes


def run_episodes(act: Callable[[Mapping[str, np.ndarray], np.ndarray], int], env: gym.Env,
                 episodes: Sequence[tuple], seed: int = 10_000) -> list[Any]:
    """Run ``act(obs, mask)`` on every episode; :class:`~agents.evaluation.EpisodeResult` each."""
    from .evaluation import run_episode

    return [run_episode(act, env, seed + i, options, optimal) for i, (options, optimal) in enumerate(episodes)]


def stratified_bootstrap(per_seed: Sequence[Sequence[float]], n_boot: int = 5000, seed: int = 0,
                         level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean over seeds of each seed's mean, with the percentile
    interval of ``n_boot`` resamples of the episodes within every seed."""
    arrays = [np.asarray(v, dtype=np.float64) for v in per_seed]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError("every seed needs at least one episode")
    rng = np.random.default_rng(seed)
    means = np.zeros(n_boot)
    for a in arrays:
        means += a[rng.integers(0, a.size, (n_boot, a.size))].mean(axis=1)
    means /= len(arrays)
    alpha = (1 - level) / 2
    point = float(np.mean([a.mean() for a in arrays]))
    return point, float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def _summary(results_per_seed: Sequence[Sequence[Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"seeds": len(results_per_seed), "episodes_per_seed": len(results_per_seed[0])}
    for key, value in (("success", lambda r: float(r.success)), ("score", lambda r: r.score),
                       ("length", lambda r: float(r.length))):
        mean, low, high = stratified_bootstrap([[value(r) for r in rs] for rs in results_per_seed])
        out[key] = {"mean": mean, "ci95": [low, high]}
    return out


# -- the command -------------------------------------------------------------------------------
def _demos(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    dataset = record_task_dataset(args.task, args.episodes, args.seed, overwrite=args.force,
                                  progress=not args.no_progress)
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps in "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


def _bc(args: argparse.Namespace) -> int:
    from .bc import BCConfig, train_bc
    from .demos import load_demonstrations

    out = Path(args.out) / args.task
    out.mkdir(parents=True, exist_ok=True)
    demos = load_demonstrations(TASK_DATASETS[args.task])
    space = make_task_env(args.task).observation_space
    targets = None
    if args.targets == "optimal":
        from .optimal_sets import optimal_action_sets, read_action_sets, write_action_sets

        path = out / "optimal_sets.npz"
        targets = read_action_sets(path, demos)
        if targets is None:
            t0 = time.perf_counter()
            targets = optimal_action_sets(args.task, demos, args.demo_seed, progress=True)
            write_action_sets(path, targets, demos)
            print(f"optimal action sets of {len(demos)} transitions in {time.perf_counter() - t0:.0f} s "
                  f"({np.mean(targets.sum(1) > 1):.1%} with more than one; {path})", flush=True)
    env, episodes = evaluation_episodes(args.task, args.eval_episodes)
    per_seed, curves = [], {}
    for seed in args.seeds:
        t0 = time.perf_counter()
        config = BCConfig(hidden_sizes=tuple(args.hidden), epochs=args.epochs, batch_size=args.batch_size,
                          learning_rate=args.lr, seed=seed, architecture=args.architecture)
        policy, history = train_bc(demos, config, observation_space=space, progress=False, targets=targets)
        seconds = time.perf_counter() - t0
        policy.save(out / f"bc_seed{seed}.pt")
        curves[seed] = history

        def act(obs, mask, policy=policy):
            return int(policy.predict(obs, action_masks=mask)[0])

        results = run_episodes(act, env, episodes)
        per_seed.append(results)
        print(f"seed {seed}: BC {seconds:.0f} s, val accuracy {history['val_accuracy'][-1]:.3f}, success "
              f"{np.mean([r.success for r in results]):.3f}, score {np.mean([r.score for r in results]):.3f}",
              flush=True)
    summary = {"task": args.task, "agent": "bc", "architecture": args.architecture, "targets": args.targets,
               "demo_episodes": int(demos.episodes.max()) + 1,
               "demo_steps": len(demos), "epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr,
               **_summary(per_seed), "curves": curves}
    (out / "bc.json").write_text(json.dumps(summary, indent=2))
    _print_summary(summary)
    return 0


def _dagger(args: argparse.Namespace) -> int:
    from .bc import BCConfig
    from .dagger import DaggerConfig, dagger
    from .demos import load_demonstrations

    out = Path(args.out) / args.task
    out.mkdir(parents=True, exist_ok=True)
    demos = load_demonstrations(TASK_DATASETS[args.task])
    train_env = make_task_env(args.task)
    expert = _expert_for(train_env)
    env, episodes = evaluation_episodes(args.task, args.eval_episodes)
    config = DaggerConfig(rounds=args.rounds, episodes_per_round=args.episodes_per_round, max_steps=args.max_steps,
                          rampdown_rounds=args.rampdown_rounds,
                          round_epochs=args.round_epochs if args.round_epochs > 0 else None)
    per_seed, rounds = [], {}
    for seed in args.seeds:
        bc_config = BCConfig(hidden_sizes=tuple(args.hidden), epochs=args.epochs, batch_size=args.batch_size,
                             learning_rate=args.lr, seed=seed, architecture=args.architecture)

        def report(r: int, policy: Any, record: dict[str, Any], seed: int = seed) -> None:
            print(f"seed {seed} round {r}: beta {record['beta']:.2f}, {record['transitions']} transitions "
                  f"(+{record['labelled']}), val accuracy {record['val_accuracy']:.3f}, {record['seconds']:.0f} s",
                  flush=True)

        policy, records = dagger(train_env, expert, demos, bc_config, config,
                                 observation_space=train_env.observation_space, after_round=report)
        policy.save(out / f"dagger_seed{seed}.pt")
        rounds[seed] = records

        def act(obs, mask, policy=policy):
            return int(policy.predict(obs, action_masks=mask)[0])

        results = run_episodes(act, env, episodes)
        per_seed.append(results)
        print(f"seed {seed}: DAgger success {np.mean([r.success for r in results]):.3f}, "
              f"score {np.mean([r.score for r in results]):.3f}", flush=True)
    summary = {"task": args.task, "agent": "dagger", "demo_episodes": int(demos.episodes.max()) + 1,
               "demo_steps": len(demos), "epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr,
               "hidden": args.hidden, "dagger": asdict(config),
               **_summary(per_seed), "rounds": rounds}
    (out / "dagger.json").write_text(json.dumps(summary, indent=2))
    _print_summary(summary)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    env, episodes = evaluation_episodes(args.task, args.eval_episodes)
    if not args.runs:
        expert = _expert_for(env)
        results = run_episodes(lambda obs, mask: expert(obs), env, episodes)
        _print_summary({"task": args.task, "agent": "planner (closed loop)", **_summary([results])})
        return 0
    from .runs import MASKED, load_agent, policy_of
    from .vec_env import BATCHED_IDS, _make_vector, run_batched

    env_id, _ = _task(args.task)
    per_seed = []
    for run in args.runs:
        agent = load_agent(run)
        if env_id in BATCHED_IDS and agent.algo != "bc" and not args.sequential:
            # every episode at once in the batched twin of the evaluation environment: the
            # same episodes as one after the other (agents.vec_env.run_batched)
            from .evaluation import GoalSet

            goals = GoalSet(tuple(o["theta_goal"] for o, _ in episodes), tuple(c for _, c in episodes), 10_000)
            venv = _make_vector(env_id, len(goals), _task_eval_kwargs(args.task))
            per_seed.append(run_batched(agent.model, venv, goals, agent.algo in MASKED))
        else:
            per_seed.append(run_episodes(policy_of(agent.model, agent.algo), env, episodes))
    summary = {"task": args.task, "agent": agent.algo, "runs": [str(r) for r in args.runs], **_summary(per_seed)}
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    _print_summary(summary)
    return 0


def _print_summary(summary: Mapping[str, Any]) -> None:
    def fmt(key: str) -> str:
        m = summary[key]
        return f"{m['mean']:.3f} [{m['ci95'][0]:.3f}, {m['ci95'][1]:.3f}]"

    print(f"{summary['task']} {summary['agent']}: {summary['seeds']} seed(s) × {summary['episodes_per_seed']} "
          f"episodes: success {fmt('success')}, score {fmt('score')}, length {fmt('length')} (95 % bootstrap)")


def plot_curves(bc_files: Sequence[str | Path], rl_curves: Sequence[str | Path], out: str | Path) -> Path:
    """Learning curves: BC's validation accuracy per epoch (each task and seed) and the RL runs'
    greedy success rate and normalised score against environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for path in bc_files:
        summary = json.loads(Path(path).read_text())
        for seed, history in summary["curves"].items():
            axes[0].plot(range(1, len(history["val_accuracy"]) + 1), history["val_accuracy"],
                         label=f"{summary['task']} seed {seed}")
    axes[0].set(xlabel="BC epoch", ylabel="validation accuracy (expert's action)", title="behaviour cloning")
    # one colour per agent (run folders named <agent>-s<seed>), one legend entry with its seeds
    groups: dict[str, list[Path]] = {}
    for path in rl_curves:
        name = Path(path).parent.name
        groups.setdefault(name.rsplit("-s", 1)[0] if "-s" in name else name, []).append(Path(path))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for g, (group, paths) in enumerate(groups.items()):
        style = {"color": colours[g % len(colours)], "marker": ".",
                 "linestyle": "--" if group.startswith("parts") else "-"}
        for k, path in enumerate(paths):
            curve = json.loads(Path(path).read_text())
            label = f"{group} ({len(paths)} seed{'s' if len(paths) > 1 else ''})" if k == 0 else None
            axes[1].plot(curve["timesteps"], curve["success_rate"], label=label, **style)
            axes[2].plot(curve["timesteps"], curve["score"], label=label, **style)
    axes[1].set(xlabel="environment steps", ylabel="greedy success rate", title="MaskablePPO")
    axes[2].set(xlabel="environment steps", ylabel="normalised score", title="MaskablePPO")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _plot(args: argparse.Namespace) -> int:
    print(f"wrote {plot_curves(args.bc, args.rl, args.out)}")
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``tasks demos|bc|evaluate`` to the ``micromanip`` parser."""
    p = commands.add_parser("tasks", help="gaiting benchmarks: expert datasets, BC, evaluation with 95%% intervals")
    sub = p.add_subparsers(dest="tasks_command", required=True)
    d = sub.add_parser("demos", help="record a task's expert dataset (Minari)")
    b = sub.add_parser("bc", help="train BC on a task's dataset for some seeds and evaluate it")
    g = sub.add_parser("dagger", help="DAgger from a task's dataset (the planner labels the learner's states)")
    e = sub.add_parser("evaluate", help="evaluate the closed-loop planner on a task's held-out episodes")
    for q in (d, b, g, e):
        q.add_argument("--task", choices=sorted(TASKS), default="gait-b", help="task (default: gait-b)")
    d.add_argument("--episodes", type=int, default=500, help="episodes (default: 500)")
    d.add_argument("--seed", type=int, default=0, help="seed of the first episode (default: 0)")
    d.add_argument("--force", action="store_true", help="replace an existing dataset")
    d.add_argument("--no-progress", action="store_true")
    d.set_defaults(handler=_demos)
    b.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default: 0 1 2)")
    b.add_argument("--epochs", type=int, default=100, help="BC epochs (default: 100)")
    b.add_argument("--hidden", type=int, nargs="+", default=[256, 256], help="hidden layers (default: 256 256)")
    b.add_argument("--batch-size", type=int, default=256, help="transitions per gradient step (default: 256)")
    b.add_argument("--lr", type=float, default=1e-3, help="Adam step size (default: 1e-3)")
    b.add_argument("--architecture", choices=ARCHITECTURES, default="mlp",
                   help="policy network: mlp (one output per action) or samples (each attach scored from its "
                        "sample's contour geometry; parts task) (default: mlp)")
    b.add_argument("--out", default="runs/tasks", help="output folder (default: runs/tasks)")
    for q in (b, e):
        q.add_argument("--eval-episodes", type=int, default=100, help="held-out episodes (default: 100)")
    b.set_defaults(handler=_bc)
    b.add_argument("--targets", choices=("expert", "optimal"), default="expert",
                   help="expert: the demonstrated action; optimal: every optimal action of the state, by the "
                        "planner's cost-to-go (computed once, kept in OUT/TASK/optimal_sets.npz) (default: expert)")
    b.add_argument("--demo-seed", type=int, default=0,
                   help="--targets optimal: the seed the dataset was recorded with (tasks demos --seed; default: 0)")
    for option in ("--seeds", "--epochs", "--hidden", "--batch-size", "--lr", "--architecture", "--out"):
        action = next(a for a in b._actions if option in a.option_strings)
        g.add_argument(option, type=action.type, nargs=action.nargs, default=action.default, help=action.help,
                       choices=action.choices)
    g.add_argument("--rounds", type=int, default=3, help="rounds after the demonstrations (default: 3)")
    g.add_argument("--episodes-per-round", type=int, default=200, help="learner episodes per round (default: 200)")
    g.add_argument("--max-steps", type=int, default=60, help="steps of a learner episode at most (default: 60)")
    g.add_argument("--rampdown-rounds", type=int, default=1,
                   help="the expert's share β falls to 0 over this many rounds (default: 1)")
    g.add_argument("--round-epochs", type=int, default=10,
                   help="epochs of each later round, continuing the policy (0: retrain from scratch; default: 10)")
    g.add_argument("--eval-episodes", type=int, default=100, help="held-out episodes (default: 100)")
    g.set_defaults(handler=_dagger)
    e.add_argument("--runs", nargs="*", default=[],
                   help="micromanip train run folders (one per seed) to evaluate instead of the planner")
    e.add_argument("--json", default=None, help="also write the summary to this JSON file")
    e.add_argument("--sequential", action="store_true",
                   help="run the episodes one after the other (default: all at once where the task has a batched env)")
    e.set_defaults(handler=_evaluate)
    c = sub.add_parser("plot", help="learning curves of BC runs (bc.json) and RL runs (curve JSON files)")
    c.add_argument("--bc", nargs="*", default=[], help="bc.json files of micromanip tasks bc")
    c.add_argument("--rl", nargs="*", default=[], help="learning-curve JSON files of micromanip train runs")
    c.add_argument("--out", default="task_curves.png", help="PNG to write (default: task_curves.png)")
    c.set_defaults(handler=_plot)
