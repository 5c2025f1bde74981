"""``micromanip render``: a planned ``MicroHand-v0`` episode as a GIF or an MP4 (the planner's
plan executed action by action in the environment, every lattice step drawn)."""

from __future__ import annotations

import argparse
import importlib.util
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
    from micromanip_env.envs.rendering import Renderer
    from micromanip_env.finger_paths import polyline_length
    from micromanip_env.lattice import ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL, decode_action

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
        from micromanip_env.extras import missing_extra_message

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

    from micromanip_env.commands import model_config
    from micromanip_env.envs.registration import register_envs
    from micromanip_env.lattice import check_goal

    from .rotations import StableRotationPlanner

    register_envs()
    goal = check_goal(math.radians(args.rotate), "--rotate")
    overrides: dict[str, Any] = {"goal_range": (goal, goal), "max_episode_steps": 10_000}
    if args.w_rot is not None:
        overrides["w_rot"] = args.w_rot
    config = model_config(args, **overrides)
    env = gym.make("MicroHand-v0", config=config)
    env.reset(seed=0, options={"theta_goal": goal})
    plan = StableRotationPlanner(env.unwrapped.model, w_rot=config.w_rot, detours=config.detours).plan(goal)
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


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``render`` to ``commands``."""
    from micromanip_env.commands import add_model_options

    p = commands.add_parser("render", help="save a GIF/MP4 of a planned MicroHand-v0 episode")
    add_model_options(p)
    p.add_argument("--rotate", type=float, default=229.0, help="goal orientation, degrees (default: 229)")
    p.add_argument("--out", default="plan.gif", help="output .gif or .mp4 (default: plan.gif)")
    p.add_argument("--w-rot", type=float, default=None,
                   help="rotation cost weight (default: the --config's, else 0.01)")
    p.add_argument("--fps", type=int, default=8, help="frames per second (default: 8)")
    p.add_argument("--size", type=int, default=600, help="picture side in px (default: 600)")
    p.set_defaults(handler=_render)
