"""The plan storyboard: one legend entry per finger, a µm scale bar in every panel, the goal outline
in the last panel, every step covered by exactly one panel, and no two texts overlapping, for a
short and a long plan (checked through matplotlib's artists and their rendered extents)."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.colors import to_rgba
from matplotlib.patches import Circle, Polygon
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from micromanip_env.geometry import rotation_matrix
from micromanip_env.lattice import ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL
from planner import Plan, StableRotationPlanner
from planner.storyboard import FINGER_COLOURS, build_storyboard, key_frames, save_storyboard

from strategies import small_model

#: (label, goal in degrees): b at l = 20 gives 8 actions at 229° and 38 actions at 720°
PLANS = [("short", 229.0), ("long", 720.0)]


@pytest.fixture(scope="module")
def planned():
    model = small_model("b", 20)
    planner = StableRotationPlanner(model)
    out = {}
    for label, degrees in PLANS:
        plan = planner.plan(math.radians(degrees))
        assert plan.found, plan.reason
        out[label] = (planner.rules, plan, math.radians(degrees))
    return out


def _overlap(a, b) -> bool:
    """Bounding boxes overlap with positive area (touching edges do not count)."""
    return min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5 and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5


def test_long_plan_has_many_panels(planned):
    """The two plans really differ in size, so the layout is exercised on many panels."""
    short, long = (planned[label][1] for label, _ in PLANS)
    assert len(key_frames(short)) <= 8 < 20 <= len(key_frames(long))
    assert len(long.actions) >= 30


@pytest.mark.parametrize(("label", "degrees"), PLANS)
def test_key_frames_cover_every_gait_step(planned, label, degrees):
    _, plan, _ = planned[label]
    frames = key_frames(plan)
    assert frames[0] == 0 and frames[-1] == len(plan.states) - 1
    assert all(a < b for a, b in itertools.pairwise(frames))
    gaits = [i for i, a in enumerate(plan.actions, start=1) if a not in (ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL)]
    assert gaits and set(gaits) <= set(frames)
    assert set(frames) - set(gaits) <= {0, len(plan.states) - 1}


@given(st.lists(st.integers(0, 7 + 3 * 20 - 1), max_size=60))
def test_key_frames_of_any_action_sequence(actions):
    """Frames: 0, then exactly the states after a non-rotation action, then the last state."""
    plan = Plan(True, "", 0.0, actions=actions, states=[None] * (len(actions) + 1))
    frames = key_frames(plan)
    after_gaits = [i for i, a in enumerate(actions, start=1) if a not in (ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL)]
    last = len(actions)
    assert frames == sorted({0, *after_gaits, last})


@pytest.mark.parametrize(("label", "degrees"), PLANS)
def test_storyboard_is_readable(planned, label, degrees):
    rules, plan, goal = planned[label]
    fig = build_storyboard(rules, plan, f"b: {degrees:g}°", theta_goal=goal)
    renderer = fig.canvas.get_renderer()
    panels = fig.axes
    frames = key_frames(plan)
    assert len(panels) == len(frames)

    # one legend for the figure, one entry per finger in the finger's colour
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in panels)
    legend = fig.legends[0]
    labels = [t.get_text() for t in legend.get_texts()]
    fingers = [i for i, t in enumerate(labels) if t.startswith("finger ")]
    assert [labels[i] for i in fingers] == ["finger 0", "finger 1", "finger 2"]
    for f, i in enumerate(fingers):
        assert to_rgba(legend.legend_handles[i].get_markerfacecolor())[:3] == to_rgba(FINGER_COLOURS[f])[:3]

    # every panel draws each finger as a disc of its colour, filled exactly when in contact
    discs = 0
    for ax, index in zip(panels, frames, strict=True):
        circles = [p for p in ax.patches if isinstance(p, Circle)]
        assert len(circles) == 3
        for f, circle in enumerate(circles):
            contact = plan.states[index].contacts[f] is not None
            colour = circle.get_facecolor() if contact else circle.get_edgecolor()
            assert colour[:3] == to_rgba(FINGER_COLOURS[f])[:3]
            assert circle.get_radius() == rules.model.params.finger_radius
            discs += 1
    assert discs == 3 * len(frames)

    # a µm scale bar in every panel, its drawn length the one its label states
    bars = 0
    for ax in panels:
        found = [a for a in ax.artists if isinstance(a, AnchoredSizeBar) and a.get_gid() == "scale-bar"]
        assert len(found) == 1
        text = found[0].txt_label.get_text()
        match = re.fullmatch(r"(\d+) µm", text)
        assert match, text
        (rect,) = found[0].size_bar.get_children()
        assert rect.get_width() == pytest.approx(float(match.group(1)))
        bars += 1
    assert bars == len(panels)

    # the goal outline (the part at θ_goal) in the last panel only
    outlines = [[p for p in ax.patches if p.get_gid() == "goal-outline"] for ax in panels]
    assert [len(o) for o in outlines] == [0] * (len(panels) - 1) + [1]
    (outline,) = outlines[-1]
    assert isinstance(outline, Polygon) and not outline.get_fill() and outline.get_linestyle() != "-"
    expected = rules.model.obj.vertices @ rotation_matrix(goal).T
    assert np.allclose(outline.get_xy()[: len(expected)], expected, atol=1e-9)

    # every step appears in exactly one panel caption, and the caption says how many
    steps = []
    for ax in panels[1:]:
        (caption,) = [t for t in ax.texts if t.get_gid() == "steps"]
        for first, last in re.findall(r"^(\d+)(?:–(\d+))?:", caption.get_text(), flags=re.M):
            steps += range(int(first), int(last or first) + 1)
    assert steps == list(range(1, len(plan.actions) + 1))
    (fig_caption,) = [t for t in fig.texts if t.get_gid() == "caption"]
    assert f"{len(panels)} panels for {len(plan.actions)} steps" in fig_caption.get_text()

    # no two titles overlap, nor any title, caption, legend or axes box another one
    titles = [ax.title.get_window_extent(renderer) for ax in panels]
    title_pairs = 0
    for a, b in itertools.combinations(titles, 2):
        assert not _overlap(a, b)
        title_pairs += 1
    assert title_pairs == len(panels) * (len(panels) - 1) // 2
    boxes = [*titles, fig._suptitle.get_window_extent(renderer), fig_caption.get_window_extent(renderer),
             legend.get_window_extent(renderer)]
    boxes += [t.get_window_extent(renderer) for ax in panels for t in ax.texts if t.get_gid() == "steps"]
    boxes += [ax.get_window_extent(renderer) for ax in panels]
    pairs = 0
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b)
        pairs += 1
    assert pairs == len(boxes) * (len(boxes) - 1) // 2
    figure_box = fig.bbox
    for box in boxes:
        assert figure_box.x0 <= box.x0 and box.x1 <= figure_box.x1
        assert figure_box.y0 <= box.y0 and box.y1 <= figure_box.y1

    # a sensible size: at most 7 panels a row, rows of 2.4-inch panels
    width, height = fig.get_size_inches()
    cols = round((width - 0.2) / 2.6)
    assert cols <= 7 and math.ceil(len(panels) / cols) * 2.4 < height < math.ceil(len(panels) / cols) * 4.0


def test_one_panel_plan_and_long_title_fit(planned):
    """A plan that starts at its goal (no actions) gives one narrow panel; a long title wraps."""
    rules, plan, _ = planned["short"]
    at_goal = StableRotationPlanner(rules.model).plan(plan.states[-1].theta, start=plan.states[-1])
    assert at_goal.found and at_goal.actions == []
    fig = build_storyboard(rules, at_goal, "a title far longer than one narrow panel is wide " * 3)
    renderer = fig.canvas.get_renderer()
    (caption,) = [t for t in fig.texts if t.get_gid() == "caption"]
    assert caption.get_text().startswith("1 panel for 0 steps")
    (ax,) = fig.axes
    assert [p.get_gid() for p in ax.patches].count("goal-outline") == 1
    boxes = [fig._suptitle.get_window_extent(renderer), caption.get_window_extent(renderer),
             fig.legends[0].get_window_extent(renderer), ax.title.get_window_extent(renderer),
             ax.get_window_extent(renderer)]
    boxes += [t.get_window_extent(renderer) for t in ax.texts if t.get_gid() == "steps"]
    pairs = 0
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b)
        pairs += 1
    assert pairs == 15
    for box in boxes:
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1 and fig.bbox.y0 <= box.y0 and box.y1 <= fig.bbox.y1


def test_save_storyboard_writes_png(planned, tmp_path):
    rules, plan, goal = planned["short"]
    out = save_storyboard(rules, plan, tmp_path / "deep" / "plan.png", "b", theta_goal=goal)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs_are_named(planned):
    rules, plan, _ = planned["short"]
    with pytest.raises(ValueError, match="no plan to draw"):
        build_storyboard(rules, Plan(False, "nothing found", math.inf))
    with pytest.raises(ValueError, match="theta_goal must be finite"):
        build_storyboard(rules, plan, theta_goal=math.nan)
    with pytest.raises(TypeError, match="theta_goal must be a real number"):
        build_storyboard(rules, plan, theta_goal="1.0")
    with pytest.raises(TypeError, match="title must be a str"):
        build_storyboard(rules, plan, title=3)
    with pytest.raises(TypeError, match="rules must be LatticeRules"):
        build_storyboard(rules.model, plan)
