"""Environment commands of ``micromanip``: ``render`` (a planned episode as GIF/MP4) and
``bench env`` (with ``--vector``, the batched env beside Sync/AsyncVectorEnv)."""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plan_frames", "register", "save_animation"]


def plan_frames(env: Any, actions: list[int], size: int = 600,
                path_frames: int = 6) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Execute ``actions`` in ``env`` (freshly reset) and draw every configuration on the
    way, each lattice step of a rotation included, and ``path_frames`` frames of each attach or
    detach with its finger moving along its exact path (the path drawn).

    :param env: a ``MicroHand`` env (wrapped or not) after ``reset``.
    :param actions: the plan's actions.
    :param size: picture side, px.
    :return: the frames and the last step's ``info``.
    """
    from ..finger_paths import polyline_length
    from ..lattice import ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL, decode_action
    from .rendering import Renderer

    u = env.unwrapped
    renderer = Renderer(u.rules, mode="rgb_array", size=size)
    goal = u.theta_goal
    frames = [renderer.draw(u.state, goal, 0.0, 0)]
    info: dict[str, Any] = {}
    for step, action in enumerate(actions, start=1):
        before = u.state
        cost_before = u.cost_so_far
        _, _, terminated, truncated, info = env.step(int(action))
        if not info["feasible"]:
            raise ValueError(f"step {step}: action {action} is not feasible in the environment")
        if action in (ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL):
            after = u.state
            direction = 1 if after.theta >= before.theta else -1
            cur = before
            while cur.k != after.k:  # the lattice steps the rotation rolled through
                cur, _ = u.rules.apply(cur, ROTATE_CCW if direction > 0 else ROTATE_CW, goal)
                if cur.k != after.k or cur.theta != after.theta:
                    frames.append(renderer.draw(cur, goal, cost_before, step))
        path = None
        kind = decode_action(int(action), u.rules.n_samples)
        if kind.kind in ("attach", "detach") and path_frames > 0:
            finger = kind.finger
            assert finger is not None
            j = before.contacts[finger]
            path = (u.rules.attach_path(before, finger, kind.sample) if kind.kind == "attach"
                    else u.rules.detach_path(j))
            total = polyline_length(path)
            along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
            for i in range(1, path_frames):
                at = total * i / path_frames
                point = np.array([np.interp(at, along, path[:, 0]), np.interp(at, along, path[:, 1])])
                frames.append(renderer.draw(before, goal, cost_before, step, path=path, moving=(finger, point)))
        frames.append(renderer.draw(u.state, goal, info["cost_so_far"], step, path=path))
        if terminated or truncated:
            break
    return frames, info


def save_animation(frames: list[np.ndarray], out: str | Path, fps: int) -> Path:
    """Write ``frames`` as a GIF or an MP4 (by the file suffix) with imageio."""
    try:
        import imageio.v3 as iio
    except ImportError:  # pragma: no cover - depends on the install
        from ..extras import missing_extra_message

        raise ImportError(f"writing animations {missing_extra_message('imageio')}") from None
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"--out must end in .gif or .mp4, got {out.name!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack(frames)
    if suffix == ".gif":
        iio.imwrite(out, stack, duration=1000.0 / fps, loop=0)
        return out
    if importlib.util.find_spec("av") is not None:
        iio.imwrite(out, stack, plugin="pyav", fps=fps, codec="libx264")
    elif importlib.util.find_spec("imageio_ffmpeg") is not None:
        iio.imwrite(out, stack, plugin="FFMPEG", fps=fps, codec="libx264")
    else:
        raise ValueError(
            "writing MP4 needs an imageio video plugin: pip install 'imageio[ffmpeg]' "
            "(or 'imageio[pyav]'), or write a .gif"
        )
    return out


def _render(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from planner import StableRotationPlanner

    from ..commands import model_config
    from ..lattice import check_goal
    from .registration import register_envs

    register_envs()
    goal = check_goal(math.radians(args.rotate), "--rotate")
    overrides: dict[str, Any] = {"goal_range": (goal, goal), "max_episode_steps": 10_000}
    if args.w_rot is not None:
        overrides["w_rot"] = args.w_rot
    config = model_config(args, **overrides)
    env = gym.make("MicroHand-v0", config=config)
    env.reset(seed=0, options={"theta_goal": goal})
    plan = StableRotationPlanner(env.unwrapped.model, w_rot=config.w_rot).plan(goal)
    if not plan.found:
        raise ValueError(f"no plan to {args.rotate}° for object {config.object_name!r}: {plan.reason}")
    frames, info = plan_frames(env, list(plan.actions), size=args.size)
    frames.extend([frames[-1]] * max(1, args.fps))  # hold the last picture for a second
    out = save_animation(frames, args.out, args.fps)
    print(
        f"{config.object_name}: {len(plan.actions)} actions, cost {plan.cost:.3f} µm "
        f"(env {info['cost_so_far']:.3f} µm, success {info['is_success']}); "
        f"{len(frames)} frames -> {out}"
    )
    return 0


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


def register(commands: Any, bench: Any) -> None:
    """Add ``render`` to ``commands`` and ``env`` to ``bench`` (argparse sub-parser sets)."""
    from ..commands import add_model_options

    p = commands.add_parser("render", help="save a GIF/MP4 of a planned MicroHand-v0 episode")
    add_model_options(p)
    p.add_argument("--rotate", type=float, default=229.0, help="goal orientation, degrees (default: 229)")
    p.add_argument("--out", default="plan.gif", help="output .gif or .mp4 (default: plan.gif)")
    p.add_argument("--w-rot", type=float, default=None,
                   help="rotation cost weight (default: the --config's, else 0.01)")
    p.add_argument("--fps", type=int, default=8, help="frames per second (default: 8)")
    p.add_argument("--size", type=int, default=600, help="picture side in px (default: 600)")
    p.set_defaults(handler=_render)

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
