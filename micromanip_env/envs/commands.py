"""The environment's command of ``micromanip``: ``bench env`` (with ``--vector``, the batched env
beside Sync/AsyncVectorEnv); ``render`` is the planner's (:mod:`planner.animation`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["register"]


def _bench_env(args: argparse.Namespace) -> int:
    from .benchmark import bench_env, bench_vector, format_bench, format_vector

    if args.vector:
        rows = bench_vector(tuple(args.sizes), n_steps=args.vector_steps, object_name=(args.objects or ["b"])[0],
                            max_seconds=args.max_seconds, async_max_envs=args.async_max_envs,
                            threads=tuple(args.threads))
        print(format_vector(rows))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=2))
            print(f"wrote {args.json}")
        return 0
    objects = tuple(args.objects or ["a", "b", "c"])
    rows = bench_env(objects, n_steps=args.steps, repeats=args.repeats, memory=not args.no_memory)
    print(format_bench(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
        print(f"wrote {args.json}")
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``env`` to ``bench``."""
    b = bench.add_parser(
        "env", help="MicroHand-v0 vs CartPole-v1 steps/s, reset time, memory; --vector: batched vs Sync/Async"
    )
    b.add_argument("--objects", nargs="+", default=None,
                   help="objects (default: a b c; with --vector: b, MicroHand-v0's default)")
    b.add_argument("--steps", type=int, default=100_000, help="timed steps per run (default: 100000)")
    b.add_argument("--repeats", type=int, default=3, help="runs per figure, median kept (default: 3)")
    b.add_argument("--no-memory", action="store_true", help="skip the per-object memory subprocesses")
    b.add_argument("--json", default=None, help="also write the figures to this JSON file")
    b.add_argument("--vector", action="store_true",
                   help="time the batched vector env beside SyncVectorEnv and AsyncVectorEnv (first --objects)")
    b.add_argument("--sizes", nargs="+", type=int, default=[1, 16, 256, 1024],
                   help="--vector: numbers of copies (default: 1 16 256 1024)")
    b.add_argument("--vector-steps", type=int, default=200_000,
                   help="--vector: environment steps per figure (default: 200000)")
    b.add_argument("--max-seconds", type=float, default=5.0,
                   help="--vector: stop each figure after this long, s (default: 5)")
    b.add_argument("--async-max-envs", type=int, default=256,
                   help="--vector: largest N timed with AsyncVectorEnv, one process per copy (default: 256)")
    b.add_argument("--threads", nargs="+", type=int, default=[1, 2],
                   help="--vector: numba thread counts of the batched env (default: 1 2)")
    b.set_defaults(handler=_bench_env)
