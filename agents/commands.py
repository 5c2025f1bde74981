"""Agent commands of ``micromanip``: ``demos``, ``train``, ``evaluate`` and ``bench closed-loop``.

Heavy imports (torch, stable-baselines3, minari) happen inside the handlers.

.. code-block:: console

    $ micromanip demos --env MicroHand-v0 --object b --episodes 500 --seed 0
    $ micromanip train configs/agents/bc.yml --seed 0 --out runs/bc-b
    $ micromanip train configs/agents/maskable_ppo.yml --seed 0 --out runs/maskable_ppo-b
    $ micromanip evaluate runs/bc-b runs/maskable_ppo-b --episodes 200 --seed 2024 --out results/b
    $ micromanip bench closed-loop --objects a b c --episodes 20 --time-budget 0.25
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from typing import Any

from planner.distributed import add_ray_option

__all__ = ["parse_env_kwargs", "register"]


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """A YAML/JSON mapping of environment keyword arguments (``'{max_episode_steps: 32}'``)."""
    if not text:
        return {}
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"--env-kwargs: cannot parse {text!r}: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"--env-kwargs must be a mapping, got {text!r}")
    return value


def _demos(args: argparse.Namespace) -> int:
    from .demos import record_expert_dataset

    env_kwargs = {"object": args.object, **parse_env_kwargs(args.env_kwargs)}
    if args.samples is not None:
        env_kwargs["n_samples"] = args.samples
    dataset = record_expert_dataset(
        args.dataset_id, env_id=args.env, n_episodes=args.episodes, seed=args.seed, env_kwargs=env_kwargs,
        overwrite=args.force, progress=not args.no_progress, author=args.author,
        author_email=args.author_email, code_permalink=args.code_permalink, ray_address=args.ray,
    )
    meta = dataset.storage.metadata
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"(ref_max_score {meta['ref_max_score']:.3f}, ref_min_score {meta['ref_min_score']:.3f}) "
          f"at {dataset.spec.data_path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from .hyperparams import load_agent_config
    from .training import train

    config = load_agent_config(args.config, algo=args.algo, env_id=args.env)
    command = "micromanip " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else ""
    result = train(config, seed=args.seed, timesteps=args.timesteps, out=args.out, progress=not args.no_progress,
                   threads=args.threads, command=command)
    final = result.final
    print(f"{result.algo}: {result.train_steps:,} env steps in {result.train_seconds:.0f} s; "
          f"greedy evaluation on {config.eval_episodes} goals: success {100 * final['success_rate']:.1f} %, "
          f"normalised score {final['score']:.3f}; wrote {result.run_dir}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from .report import evaluate_agents

    rows = evaluate_agents(args.runs, n_episodes=args.episodes, seed=args.seed, out=args.out,
                           object_name=args.object, include_planner=not args.no_planner,
                           progress=not args.no_progress, threads=args.threads)
    from .report import markdown_table

    print(markdown_table(rows))
    print(f"wrote {args.out}/results.md, results.json, learning_curves.png")
    return 0


def _bench_closed_loop(args: argparse.Namespace) -> int:
    from planner.distributed import available_cpus

    from .robustness import bench_closed_loop, markdown_table, write_report

    rows = bench_closed_loop(args.objects, kinds=args.kinds, levels=args.levels, episodes=args.episodes,
                             seed=args.seed, time_budget=args.time_budget, max_steps=args.max_steps,
                             goal_range=(math.radians(args.goal_range[0]), math.radians(args.goal_range[1])),
                             progress=not args.no_progress)
    settings = {"objects": args.objects, "kinds": args.kinds, "levels": args.levels, "episodes": args.episodes,
                "seed": args.seed, "time_budget_s": args.time_budget, "max_steps": args.max_steps,
                "goal_range_deg": args.goal_range,
                "cores": available_cpus()}
    print(markdown_table(rows))
    paths = write_report(rows, args.out, settings)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``demos``, ``train``, ``evaluate`` and ``bench closed-loop`` to the ``micromanip`` sub-parsers."""
    p = commands.add_parser("demos", help="record expert (planner) episodes as a Minari dataset")
    p.add_argument("--env", default="MicroHand-v0", help="environment id (default %(default)s)")
    p.add_argument("--object", default="b", help="built-in object or object file (default %(default)s)")
    p.add_argument("--episodes", type=int, default=500, help="episodes to record (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode i uses seed+i")
    p.add_argument("--samples", type=int, default=None, help="contour samples (default: the object's)")
    p.add_argument("--n-samples", type=int, dest="samples", help=argparse.SUPPRESS)  # older spelling
    p.add_argument("--env-kwargs", default=None, help="more environment keyword arguments, a YAML mapping")
    p.add_argument("--dataset-id", default=None, help="Minari id (default micromanip/<object>/astar-expert-v0)")
    p.add_argument("--force", action="store_true", help="replace an existing dataset of that id")
    p.add_argument("--author", default=None, help="dataset author (default: the package's)")
    p.add_argument("--author-email", default=None, help="contact of the dataset author")
    p.add_argument("--code-permalink", default=None, help="link to the recording code (default: from git)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_ray_option(p)
    p.set_defaults(handler=_demos)

    p = commands.add_parser("train", help="train an agent from an rl-zoo3-style hyper-parameter file")
    p.add_argument("config", help="YAML file keyed by env id, e.g. configs/agents/maskable_ppo.yml")
    p.add_argument("--algo", default=None,
                   help="bc, maskable_ppo, bc_maskable_ppo, ppo or dqn (default: the file's name)")
    p.add_argument("--env", default=None, help="entry of the file (default: its only one, else MicroHand-v0)")
    p.add_argument("--seed", type=int, default=0, help="seed (default %(default)s)")
    p.add_argument("--timesteps", type=int, default=None, help="environment steps (default: n_timesteps)")
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>-<object>-s<seed>)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_train)

    p = commands.add_parser("evaluate", help="evaluate saved agents and the planner on the same held-out goals")
    p.add_argument("runs", nargs="*", help="run folders written by `micromanip train`")
    p.add_argument("--episodes", type=int, default=200, help="held-out goals (default %(default)s)")
    p.add_argument("--seed", type=int, default=2024, help="seed of the goals (default %(default)s)")
    p.add_argument("--out", default="results", help="output folder (default %(default)s)")
    p.add_argument("--object", default=None, help="object of a planner-only evaluation (no run folders)")
    p.add_argument("--no-planner", action="store_true", help="leave the planner's row out")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_evaluate)

    p = bench.add_parser("closed-loop",
                         help="open-loop plan vs closed-loop expert success under seeded disturbances")
    p.add_argument("--objects", nargs="+", default=["a", "b", "c"], help="objects (default %(default)s)")
    p.add_argument("--kinds", nargs="+", default=["slip", "loss", "noise", "all"],
                   choices=["slip", "loss", "noise", "all"], help="disturbance kinds (default: all four)")
    p.add_argument("--levels", nargs="+", type=float, default=[0.0, 0.01, 0.05, 0.1],
                   help="disturbance levels p (default %(default)s)")
    p.add_argument("--episodes", type=int, default=20, help="goals per object, kind and level (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the goals; episode i resets with seed+i")
    p.add_argument("--time-budget", type=float, default=0.25, help="planner budget per query, s (default %(default)s)")
    p.add_argument("--max-steps", type=int, default=200, help="episode length limit (default %(default)s)")
    p.add_argument("--goal-range", nargs=2, type=float, default=[-720.0, 720.0], metavar=("LOW", "HIGH"),
                   help="goals drawn uniformly from this range, degrees (default %(default)s)")
    p.add_argument("--out", default="results/closed_loop", help="output folder (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no per-row progress lines")
    p.set_defaults(handler=_bench_closed_loop)
