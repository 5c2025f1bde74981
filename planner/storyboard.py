"""Text and storyboard figure of a plan (the paper's Fig. 11). matplotlib is imported lazily.

The storyboard draws one panel per key configuration (:func:`key_frames`): the start, the state
after each attach, detach or lift, and the end. A panel's caption lists the steps it covers: the
rotation steps since the previous panel, summed into one turn, and the step that ends them. All
panels share one scale (a µm scale bar in each), the fingers keep one colour and number each
(one legend for the figure), each contact shows its force triangle (DESIGN §2.3) at a scale the
legend states, the exact path of each attach or detach a panel covers is drawn in its finger's
colour (``gid="finger-path"``; the path that keeps ``r`` from the true outline and, while the
part rests, above the substrate: its length is the charged cost), and the last panel carries
the goal outline.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from micromanip_env.geometry import rotation_matrix
from micromanip_env.hand import N_FINGERS
from micromanip_env.lattice import ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL, LatticeRules, decode_action

from .plan import Plan

__all__ = ["FINGER_COLOURS", "build_storyboard", "describe_plan", "finger_path", "key_frames", "save_storyboard"]

#: colour of finger 0, 1, 2 in every panel and in the legend
FINGER_COLOURS = ("tab:red", "tab:green", "tab:blue")
GOAL_COLOUR = "tab:purple"
SUBSTRATE_FILL = "#e9dcc9"
SUBSTRATE_EDGE = "saddlebrown"
OBJECT_FILL = "0.86"

_ROTATIONS = ("rotate+", "rotate-", "rotate-to-goal")
_ROTATION_ACTIONS = (ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL)
_NICE = (1, 2, 5)

# layout, inches
_PANEL = 2.4
_GAP_X = 0.2
_MARGIN_X = 0.2
_TITLE_H = 0.24
_LINE_H = 0.135  # one line of panel caption (7 pt)
_CAPTION_PAD = 0.1
_FONT_TITLE = 8.0
_FONT_STEPS = 7.0
_FONT_CAPTION = 7.5
_FONT_SUPTITLE = 10.0
_MAX_COLS = 7
#: characters per caption line under a panel (7 pt text in a 2.4 in panel and its gap)
_STEP_CHARS = 46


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
    """Indices of the states worth drawing: the start (0), the state after each action that is
    not a rotation (attach, detach, lift) and the last state. State ``i`` follows step ``i``
    (action ``i − 1``), so a panel at state ``k`` after a panel at state ``k'`` covers steps
    ``k' + 1 … k``."""
    frames = [0]
    frames += [i for i, action in enumerate(plan.actions, start=1) if int(action) not in _ROTATION_ACTIONS]
    last = len(plan.states) - 1
    if frames[-1] != last:
        frames.append(last)
    return frames


@dataclass(frozen=True)
class _Panel:
    state: int  # index into plan.states
    title: str
    steps: list[str]  # caption lines under the panel


def _turn(plan: Plan, before: int, after: int) -> float:
    """Turn from state ``before`` to state ``after``, degrees."""
    return math.degrees(plan.states[after].theta - plan.states[before].theta)


def _step_lines(rules: LatticeRules, plan: Plan, first: int, last: int) -> list[str]:
    """Steps ``first … last`` (1-based; step ``i`` leads from state ``i − 1`` to state ``i``), with
    each run of rotation steps summed into one turn."""
    lines = []
    i = first
    while i <= last:
        info = decode_action(plan.actions[i - 1], rules.n_samples)
        if info.kind not in _ROTATIONS:
            lines.append(f"{i}: {info}")
            i += 1
            continue
        j = i
        while j < last and decode_action(plan.actions[j], rules.n_samples).kind in _ROTATIONS:
            j += 1
        span = str(i) if i == j else f"{i}–{j}"
        to_goal = " to the goal" if decode_action(plan.actions[j - 1], rules.n_samples).kind == "rotate-to-goal" else ""
        rolls = "" if i == j else f" ({j - i + 1}\N{NO-BREAK SPACE}steps)"
        lines.append(f"{span}: rotate {_turn(plan, i - 1, j):+.1f}°{to_goal}{rolls}")
        i = j + 1
    return [part for line in lines for part in textwrap.wrap(line, _STEP_CHARS, subsequent_indent="   ")]


def _panels(rules: LatticeRules, plan: Plan) -> list[_Panel]:
    frames = key_frames(plan)
    panels = []
    for p, k in enumerate(frames):
        theta = f"θ = {math.degrees(plan.states[k].theta):.1f}°"
        if p == 0:
            rest = "resting on the substrate" if plan.states[0].resting else "held"
            panels.append(_Panel(k, f"start · {theta}", [f"0: {rest}"]))
            continue
        first = frames[p - 1] + 1
        title = f"after step {k} · {theta}" if first == k else f"after steps {first}–{k} · {theta}"
        panels.append(_Panel(k, title, _step_lines(rules, plan, first, k)))
    return panels


def _nice_below(value: float) -> float:
    """The largest 1, 2 or 5 × 10^n that is ≤ ``value`` (``value`` > 0)."""
    exponent = math.floor(math.log10(value))
    best = 10.0**exponent
    for m in _NICE:
        if m * 10.0**exponent <= value:
            best = m * 10.0**exponent
    return best


def _check_inputs(rules: LatticeRules, plan: Plan, theta_goal: float | None, title: str) -> float:
    if not isinstance(rules, LatticeRules):
        raise TypeError(f"rules must be LatticeRules, got {type(rules).__name__}")
    if not isinstance(plan, Plan):
        raise TypeError(f"plan must be a Plan, got {type(plan).__name__}")
    if not plan.found:
        raise ValueError(f"no plan to draw: {plan.reason}")
    if len(plan.states) != len(plan.actions) + 1 or len(plan.fingers) != len(plan.states):
        raise ValueError(
            f"plan must have one state and one finger row per step plus one: {len(plan.actions)} actions, "
            f"{len(plan.states)} states, {len(plan.fingers)} finger rows"
        )
    if not isinstance(title, str):
        raise TypeError(f"title must be a str, got {type(title).__name__}")
    if theta_goal is None:
        return float(plan.states[-1].theta)
    if isinstance(theta_goal, bool) or not isinstance(theta_goal, int | float | np.floating | np.integer):
        raise TypeError(f"theta_goal must be a real number (rad), got {type(theta_goal).__name__}")
    if not math.isfinite(theta_goal):
        raise ValueError(f"theta_goal must be finite (rad), got {theta_goal}")
    return float(theta_goal)


def build_storyboard(rules: LatticeRules, plan: Plan, title: str = "", theta_goal: float | None = None):
    """The storyboard of ``plan`` as a :class:`matplotlib.figure.Figure` on an Agg canvas (not
    registered with ``pyplot``, so nothing needs closing).

    One axes per panel (``fig.axes``, in plan order); the figure legend has one entry per
    finger (labels ``finger 0`` …) and one per other mark; each panel's scale bar is an
    artist with gid ``scale-bar``, the goal outline of the last panel a patch with gid
    ``goal-outline``.

    :param rules: the lattice rules the plan was made with.
    :param plan: a found plan.
    :param title: figure title (default: the plan's cost).
    :param theta_goal: goal orientation, rad, drawn as a dashed outline in the last panel
        (default: the orientation of the plan's last state, which is the goal).
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError("figures need matplotlib: pip install 'microhand[plot]'") from None

    goal = _check_inputs(rules, plan, theta_goal, title)
    model = rules.model
    panels = _panels(rules, plan)
    n_panels = len(panels)
    cols = min(n_panels, _MAX_COLS, max(2, math.ceil(math.sqrt(1.5 * n_panels))))
    rows = math.ceil(n_panels / cols)

    # one scale for every panel: the object and every finger position of the plan fit
    radius = model.params.finger_radius
    reach = max(float(np.linalg.norm(model.obj.vertices, axis=1).max()),
                float(np.linalg.norm(plan.fingers, axis=2).max()) + radius)
    extent = 1.06 * reach
    bar = _nice_below(0.3 * 2 * extent)
    force = float(np.abs(model.triangles[:, :, :2]).max())
    force_scale = _nice_below(0.6 * model.rho / force) if force > 0 else 0.0  # µm per µN

    width = 2 * _MARGIN_X + cols * _PANEL + (cols - 1) * _GAP_X
    caption = _caption(n_panels, len(plan.actions), bar, force_scale, goal)
    caption_lines = textwrap.wrap(caption, max(30, int(width * 72 / (0.56 * _FONT_CAPTION))))
    handles, labels = _legend_items(force_scale, goal)
    legend_cols, handles, labels = _legend_layout(width, handles, labels)
    legend_rows = math.ceil(len(labels) / legend_cols)
    step_lines = max(len(p.steps) for p in panels)
    title = title or f"plan cost {plan.cost:.1f} µm"
    title_lines = textwrap.wrap(title, max(20, int(width * 72 / (0.6 * _FONT_SUPTITLE))))
    title_h = len(title_lines) * _FONT_SUPTITLE / 72 * 1.3
    header = 0.18 + title_h + 0.08 + len(caption_lines) * _FONT_CAPTION / 72 * 1.35 + 0.1
    row_h = _TITLE_H + _PANEL + _CAPTION_PAD + step_lines * _LINE_H + 0.12
    footer = 0.15 + legend_rows * 0.2 + 0.1
    height = header + rows * row_h + footer

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    fig.suptitle("\n".join(title_lines), fontsize=_FONT_SUPTITLE, y=1 - 0.12 / height, va="top", linespacing=1.2)
    fig.text(0.5, 1 - (0.12 + title_h + 0.08) / height, "\n".join(caption_lines),
             ha="center", va="top", fontsize=_FONT_CAPTION, linespacing=1.3, gid="caption")
    for p, panel in enumerate(panels):
        row, col = divmod(p, cols)
        left = _MARGIN_X + col * (_PANEL + _GAP_X)
        top = header + row * row_h + _TITLE_H
        ax = fig.add_axes((left / width, 1 - (top + _PANEL) / height, _PANEL / width, _PANEL / height))
        _draw_panel(ax, rules, plan, panel.state, extent, force_scale)
        _draw_paths(ax, rules, plan, panels[p - 1].state + 1 if p else 0, panel.state)
        ax.set_title(panel.title, fontsize=_FONT_TITLE, pad=4)
        ax.text(0.0, -_CAPTION_PAD / _PANEL, "\n".join(panel.steps), transform=ax.transAxes, ha="left",
                va="top", fontsize=_FONT_STEPS, linespacing=1.25, gid="steps")
        _scale_bar(ax, bar)
        if p == n_panels - 1:
            ax.add_patch(_polygon(model.obj.vertices @ rotation_matrix(goal).T, fill=False, ls=(0, (4, 3)),
                                  ec=GOAL_COLOUR, lw=1.8, zorder=6, gid="goal-outline"))
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.1 / height), **_legend_style(legend_cols))
    return fig


def save_storyboard(rules: LatticeRules, plan: Plan, path: str | Path, title: str = "",
                    theta_goal: float | None = None) -> Path:
    """Draw the key configurations of ``plan`` (:func:`build_storyboard`) and save them to ``path``
    (PNG), creating its folders.

    :param rules: the lattice rules the plan was made with.
    :param plan: a found plan.
    :param path: output file.
    :param title: figure title.
    :param theta_goal: goal orientation, rad (default: the plan's last orientation).
    :returns: ``path`` as a :class:`~pathlib.Path`.
    """
    fig = build_storyboard(rules, plan, title, theta_goal)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def _caption(n_panels: int, n_steps: int, bar: float, force_scale: float, goal: float) -> str:
    steps = "1 step" if n_steps == 1 else f"{n_steps} steps"
    panels = "1 panel" if n_panels == 1 else f"{n_panels} panels"
    return (
        f"{panels} for {steps}. Each panel shows the configuration after the steps listed under it: "
        "the rotation steps since the previous panel, summed into one turn, and the attach, detach or lift "
        f"that ends them. The part is drawn turned by θ about its centroid; all panels share one scale "
        f"(bar: {bar:g} µm). Filled disc: finger in contact; dashed circle: free finger. Triangle at a "
        "contact: the force the finger can apply (friction cone with adhesion: push up to f_max, pull up to "
        f"f_po), 1 µN drawn as {force_scale:g} µm. Brown: the substrate while the part rests. Last panel: "
        f"the goal outline at θ_goal = {math.degrees(goal):.1f}°, dashed."
    )


def _legend_items(force_scale: float, goal: float):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Line2D([], [], ls="", marker="o", ms=9, mfc=c, mec=c, alpha=0.85) for c in FINGER_COLOURS
    ]
    labels = [f"finger {f}" for f in range(N_FINGERS)]
    handles += [
        Line2D([], [], ls="", marker="o", ms=9, mfc="white", mec="0.3", mew=1.0),
        Patch(fc="0.6", ec="k", lw=0.6, alpha=0.7),
        Patch(fc=SUBSTRATE_FILL, ec=SUBSTRATE_EDGE, lw=1.5),
        Line2D([], [], color=GOAL_COLOUR, lw=1.8, ls=(0, (4, 3))),
        Line2D([], [], color="0.3", lw=1.3),
    ]
    labels += [
        "free finger (dashed circle)",
        f"force triangle, 1 µN = {force_scale:g} µm",
        "substrate",
        f"goal outline, θ = {math.degrees(goal):.1f}°",
        "attach/detach path",
    ]
    return handles, labels


def _legend_layout(width: float, handles, labels) -> tuple[int, list, list]:
    """The fewest legend rows whose widest row fits ``width`` inches (measured on a scratch
    figure), with the entries reordered so that they read row by row (matplotlib fills a legend
    column by column): columns, handles, labels."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scratch = Figure(figsize=(width, 2.0))
    renderer = FigureCanvasAgg(scratch).get_renderer()
    n = len(labels)
    for rows in range(1, n + 1):
        cols = math.ceil(n / rows)
        order = [r * cols + c for c in range(cols) for r in range(rows) if r * cols + c < n]
        ordered = [handles[i] for i in order], [labels[i] for i in order]
        legend = scratch.legend(*ordered, **_legend_style(cols))
        fits = legend.get_window_extent(renderer).width <= (width - 2 * _MARGIN_X) * scratch.dpi
        legend.remove()
        if fits or cols == 1:
            return cols, *ordered
    raise AssertionError("unreachable: one column always ends the loop")


def _legend_style(cols: int) -> dict:
    return {"ncols": cols, "fontsize": _FONT_CAPTION, "frameon": False, "handlelength": 1.6,
            "columnspacing": 1.4}


def _polygon(xy: np.ndarray, **kwargs):
    from matplotlib.patches import Polygon

    return Polygon(xy, closed=True, **kwargs)


def _draw_panel(ax, rules: LatticeRules, plan: Plan, index: int, extent: float, force_scale: float) -> None:
    """The object, the substrate while resting, the fingers with their numbers and each
    contact's force triangle, in the world frame (object turned by θ about its centroid)."""
    from matplotlib.patches import Circle, Rectangle

    model = rules.model
    radius = model.params.finger_radius
    state = plan.states[index]
    rot = rotation_matrix(state.theta)
    if state.resting:
        y_rest = model.obj.rest_line()
        ax.add_patch(Rectangle((-extent, -extent), 2 * extent, y_rest + extent, fc=SUBSTRATE_FILL, ec="none",
                               zorder=1))
        ax.axhline(y_rest, color=SUBSTRATE_EDGE, lw=2, zorder=1.5)
    ax.add_patch(_polygon(model.obj.vertices @ rot.T, fc=OBJECT_FILL, ec="k", lw=1.0, zorder=2))
    centres = plan.fingers[index] @ rot.T
    for f in range(N_FINGERS):
        colour = FINGER_COLOURS[f]
        j = state.contacts[f]
        if j is None:
            ax.add_patch(Circle(centres[f], radius, fc="white", ec=colour, ls=(0, (2.5, 1.5)), lw=1.1, zorder=3))
            ax.text(*centres[f], str(f), ha="center", va="center", fontsize=7, color=colour,
                    fontweight="bold", zorder=5)
            continue
        ax.add_patch(Circle(centres[f], radius, fc=colour, ec="k", lw=0.6, alpha=0.85, zorder=3))
        ax.text(*centres[f], str(f), ha="center", va="center", fontsize=7, color="white",
                fontweight="bold", zorder=5)
        triangle = model.samples.points[j] + force_scale * model.triangles[j, :, :2]
        ax.add_patch(_polygon(triangle @ rot.T, fc=colour, ec="k", lw=0.6, alpha=0.55, zorder=4))
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def finger_path(rules: LatticeRules, plan: Plan, step: int) -> tuple[int, np.ndarray] | None:
    """The finger and object-frame polyline (µm) that step ``step`` of ``plan`` moves, for an
    attach or a detach (``None`` for other actions)."""
    info = decode_action(plan.actions[step], rules.n_samples)
    before = plan.states[step]
    if info.kind == "attach":
        assert info.finger is not None and info.sample is not None
        return info.finger, rules.attach_path(before, info.finger, info.sample)
    if info.kind == "detach":
        assert info.finger is not None
        j = before.contacts[info.finger]
        assert j is not None
        return info.finger, rules.detach_path(j)
    return None


def _draw_paths(ax, rules: LatticeRules, plan: Plan, first: int, last: int) -> None:
    """The paths of the attaches and detaches among steps ``first … last`` (1-based state
    indices: step ``i`` leads to state ``i``), turned by each step's θ."""
    for state in range(max(first, 1), last + 1):
        moved = finger_path(rules, plan, state - 1)
        if moved is None:
            continue
        finger, path = moved
        xy = path @ rotation_matrix(plan.states[state - 1].theta).T
        ax.plot(xy[:, 0], xy[:, 1], color=FINGER_COLOURS[finger], lw=1.3, alpha=0.9, zorder=2.5,
                solid_capstyle="round", gid="finger-path")


def _scale_bar(ax, length: float) -> None:
    from matplotlib.font_manager import FontProperties
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    bar = AnchoredSizeBar(ax.transData, length, f"{length:g} µm", loc="lower left", pad=0.3, borderpad=0.3,
                          sep=2, frameon=False, size_vertical=0, fontproperties=FontProperties(size=6.5))
    bar.set_gid("scale-bar")
    ax.add_artist(bar)
