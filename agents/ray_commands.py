"""The ``micromanip train-rllib`` command: RLlib PPO with action masking on Ray."""

from __future__ import annotations

import argparse
from pathlib import Path

from planner.distributed import add_ray_option, require_ray

__all__ = ["register"]


def _train_rllib_command(args: argparse.Namespace) -> int:
    require_ray()  # before the work; without Ray, main() prints the one line naming the extra
    from .rllib import train_rllib

    run = train_rllib(args.config, args.timesteps, args.seed, args.ray, args.out, env_id=args.env_id)
    last = run.curve[-1]
    print(f"{run.settings.env_id}: {last.env_steps} steps, {last.episodes} episodes, "
          f"return {last.episode_return_mean:.3f}, success {last.success_rate:.3f}, "
          f"infeasible actions {last.infeasible_actions:.0f}, {last.seconds:.1f} s")
    print(f"checkpoint: {run.checkpoint}")
    print(f"learning curve: {run.out / 'curve.csv'}")
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``train-rllib`` to the ``micromanip`` command line (Ray is imported when it runs)."""
    parser = commands.add_parser(
        "train-rllib",
        help="train PPO with action masking on Ray/RLlib (needs the 'ray' extra)",
        description="Train RLlib PPO with action masking on MicroHand-v0 from an RLlib config "
                    "(rl-zoo3 layout, keyed by env id). Writes checkpoints and the learning curve.",
    )
    parser.add_argument("config", type=Path, help="RLlib PPO config, e.g. configs/agents/rllib_ppo.yaml")
    add_ray_option(parser, help="Ray cluster to run on: HOST:PORT of its head, 'auto' (RAY_ADDRESS or the "
                                "cluster on this machine), or nothing/'local' for a local instance (default)")
    parser.add_argument("--timesteps", type=int, default=None, metavar="N",
                        help="environment steps (default: the config's n_timesteps)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="seed (default 0)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="run folder (default runs/rllib_ppo/<env id>-seed<S>)")
    parser.add_argument("--env-id", default=None, metavar="ID",
                        help="entry of the config to train on, when it has several")
    parser.set_defaults(handler=_train_rllib_command)
