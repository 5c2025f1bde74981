"""Text and storyboard figure of a plan (the paper's Fig. 11). matplotlib is imported lazily."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from micromanip_env.geometry import rotation_matrix
from micromanip_env.lattice import LatticeRules, decode_action
from micromanip_env.plotting import save_figure

from .plan import Plan

__all__ = ["describe_plan", "key_frames", "save_storyboard"]


def describe_plan(rules: LatticeRules, plan: Plan, theta_goal: float) -> list[str]:
    """One line per action: what it does, its cost and the orientation after it."""
    if not plan.found:
        return [f"no plan: {plan.reason}"]
    lines = []
    total = 0.0
    for i, action in enumerate(plan.actions):
        _, cost = rules.apply(plan.states[i], action, theta_goal)
        total += cost
        after = plan.states[i + 1]
        contacts = ", ".join("-" if j is None else str(j) for j in after.contacts)
        lines.append(
            f"{i + 1:3d}. {decode_action(action, rules.n_samples)!s:<28} cost {cost:8.2f} µm"
            f"  θ = {math.degrees(after.theta):8.2f}°  contacts ({contacts})"
        )
    lines.append(f"total cost {total:.2f} µm over {len(plan.actions)} actions")
    return lines


def key_frames(plan: Plan) -> list[int]:
    """Indices of the states worth drawing: the start, each gait or lift, and the end of each
    rotation stage."""
    def fingers_in_contact(state) -> tuple[bool, ...]:
        return tuple(j is not None for j in state.contacts)

    frames = [0]
    for i in range(1, len(plan.states)):
        prev, cur = plan.states[i - 1], plan.states[i]
        nxt = plan.states[i + 1] if i + 1 < len(plan.states) else None
        changed = fingers_in_contact(prev) != fingers_in_contact(cur) or prev.resting != cur.resting
        rotation_ends = cur.theta != prev.theta and (nxt is None or nxt.theta == cur.theta)
        if changed or rotation_ends:
            frames.append(i)
    if frames[-1] != len(plan.states) - 1:
        frames.append(len(plan.states) - 1)
    return frames


def save_storyboard(rules: LatticeRules, plan: Plan, path: str | Path, title: str = "") -> Path:
    """Draw the key configurations of ``plan`` (world frame: object, substrate while resting,
    fingers in contact or free, friction cones) and save them to ``path`` (PNG).

    :param rules: the lattice rules the plan was made with.
    :param plan: a found plan.
    :param path: output file.
    :param title: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as PolygonPatch

    if not plan.found:
        raise ValueError(f"no plan to draw: {plan.reason}")
    model = rules.model
    r = model.params.finger_radius
    mu = model.params.mu
    frames = key_frames(plan)
    cols = min(4, len(frames))
    rows = math.ceil(len(frames) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    extent = 2.3 * rules.rho
    y_rest = model.obj.rest_line()
    colours = ("tab:red", "tab:green", "tab:blue")
    for ax, index in zip(axes.flat, frames, strict=False):
        state = plan.states[index]
        rot = rotation_matrix(state.theta)
        ax.add_patch(PolygonPatch(model.obj.vertices @ rot.T, closed=True, fc="0.85", ec="k"))
        if state.resting:
            ax.axhline(y_rest, color="saddlebrown", lw=2)
        centres = plan.fingers[index] @ rot.T
        for f in range(3):
            j = state.contacts[f]
            ax.add_patch(Circle(centres[f], r, fc=colours[f] if j is not None else "none",
                                ec=colours[f], alpha=0.6 if j is not None else 1.0, ls="-" if j is not None else "--"))
            if j is not None:
                p = model.samples.points[j] @ rot.T
                n = model.samples.normals[j] @ rot.T
                t = np.array([-n[1], n[0]])
                # friction cone of the finger's push (−n ± µt), drawn on the finger's side
                tips = [p - 2.2 * r * (-n + side * mu * t) / math.hypot(1.0, mu) for side in (1, -1)]
                ax.add_patch(PolygonPatch(np.array([p, *tips]), closed=True, fc=colours[f], ec=colours[f],
                                          alpha=0.25, lw=0.8))
        if index == 0:
            kind = "start"
        elif plan.states[index - 1].theta != state.theta:
            kind = f"rotate {math.degrees(state.theta - _stage_start(plan, index)):+.1f}°"
        else:
            kind = str(decode_action(plan.actions[index - 1], rules.n_samples))
        ax.set_title(f"{index}: {kind}\nθ = {math.degrees(state.theta):.1f}°", fontsize=8)
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(frames):]:
        ax.axis("off")
    fig.suptitle(title or f"plan cost {plan.cost:.1f} µm", fontsize=10)
    return save_figure(fig, path, dpi=110)


def _stage_start(plan: Plan, index: int) -> float:
    """Orientation at the start of the rotation stage that ends at state ``index``."""
    i = index
    while i > 0 and plan.states[i - 1].theta != plan.states[i].theta:
        i -= 1
    return plan.states[i].theta
