"""``micromanip bench closed-loop``: the open-loop plan against the closed-loop expert under
seeded disturbances (``docs/disturbances.md``).

For each object, disturbance kind and level ``p``, both policies play the same episodes: the
same goals (drawn up front from ``--seed``) and the same disturbance draws (episode ``i`` is
reset with seed ``seed + i``, and every step draws one block of the disturbance generator
whatever the policy does, so the two episodes see the same slips, losses and noise until their
actions differ). The environment drops the object on an infeasible action.

- *open loop*: the plan from the rest start, executed verbatim (it fails when an action has
  become infeasible, or when the plan ends short of the goal);
- *closed loop*: :class:`~agents.expert.PlannerExpert`, re-planning from wherever the hand is
  (``observe="observation"``: it plans from the configuration the observation shows, so
  observation noise reaches it).

Kinds: ``slip`` (``slip_probability = p``), ``loss`` (``loss_probability = p``), ``noise``
(``θ`` noise ``10·p·dθ`` rad and contact noise ``10·p·ds`` µm: at ``p = 0.1`` one lattice step
of standard deviation) and ``all`` (the three at once).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .expert import PlannerExpert, unwrap_microhand

__all__ = ["KINDS", "LEVELS", "RobustnessRow", "bench_closed_loop", "disturbance_settings", "markdown_table",
           "plot_rows", "write_report"]

KINDS = ("slip", "loss", "noise", "all")
LEVELS = (0.0, 0.01, 0.05, 0.1)
#: noise standard deviation per unit of ``p``, in lattice steps (``dθ`` and ``ds``)
NOISE_STEPS_PER_P = 10.0


def disturbance_settings(kind: str, p: float, dtheta: float, ds: float) -> dict[str, float]:
    """The environment's disturbance fields of ``kind`` at level ``p``.

    :param dtheta: the lattice step, rad. :param ds: the sample spacing, µm.
    """
    if kind not in KINDS:
        raise ValueError(f"disturbance kind must be one of {KINDS}, got {kind!r}")
    if isinstance(p, bool) or not (isinstance(p, int | float) and 0.0 <= p <= 1.0):
        raise ValueError(f"disturbance level p must lie in [0, 1], got {p!r}")
    out = {}
    if kind in ("slip", "all"):
        out["slip_probability"] = float(p)
    if kind in ("loss", "all"):
        out["loss_probability"] = float(p)
    if kind in ("noise", "all"):
        out["theta_noise"] = NOISE_STEPS_PER_P * p * dtheta
        out["contact_noise"] = NOISE_STEPS_PER_P * p * ds
    return out


@dataclass(frozen=True)
class RobustnessRow:
    """One (object, kind, level) of the benchmark.

    :param object: the object.
    :param kind: ``slip``, ``loss``, ``noise`` or ``all``.
    :param p: the level.
    :param episodes: episodes per policy.
    :param open_loop_success: share of the goals the open-loop plan reached.
    :param closed_loop_success: share of the goals the closed-loop expert reached.
    :param disturbed_episodes: closed-loop episodes in which a slip or a loss struck.
    :param replans: closed-loop re-plans after the state left the plan, in all.
    :param no_plan: closed-loop planner calls that found no plan (budget or none), in all.
    :param drops: closed-loop episodes that ended with the object dropped.
    :param plan_median_ms: median closed-loop planner call, ms (``nan`` without calls).
    :param plan_max_ms: slowest closed-loop planner call, ms.
    :param seconds: wall time of the row, s.
    """

    object: str
    kind: str
    p: float
    episodes: int
    open_loop_success: float
    closed_loop_success: float
    disturbed_episodes: int
    replans: int
    no_plan: int
    drops: int
    plan_median_ms: float
    plan_max_ms: float
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


class _TimedPlanner:
    """A planner that records the wall time of each call."""

    def __init__(self, planner: Any) -> None:
        self.planner = planner
        self.seconds: list[float] = []

    def plan(self, theta_goal: float, start: Any = None) -> Any:
        t0 = time.perf_counter()
        try:
            return self.planner.plan(theta_goal, start=start)
        finally:
            self.seconds.append(time.perf_counter() - t0)


def _open_loop(env: Any, actions: Sequence[int], seed: int, goal: float) -> bool:
    env.reset(seed=seed, options={"theta_goal": goal})
    for a in actions:
        _, _, terminated, truncated, info = env.step(int(a))
        if terminated or truncated:
            return bool(info["is_success"])
    return False


def _closed_loop(env: Any, expert: PlannerExpert, seed: int, goal: float) -> tuple[bool, bool, bool]:
    """``(success, disturbed, dropped)`` of one closed-loop episode."""
    obs, info = env.reset(seed=seed, options={"theta_goal": goal})
    expert.reset()
    disturbed, done = False, False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert(obs))
        d = info.get("disturbance")
        disturbed |= d is not None and (d["slip"] != 0 or d["lost_finger"] >= 0)
        done = terminated or truncated
    return bool(info["is_success"]), disturbed, bool(info["dropped"])


def bench_closed_loop(
    objects: Sequence[str] = ("a", "b", "c"), kinds: Sequence[str] = KINDS, levels: Sequence[float] = LEVELS,
    episodes: int = 20, seed: int = 0, time_budget: float = 0.25, max_steps: int = 200,
    goal_range: tuple[float, float] = (-4 * math.pi, 4 * math.pi), progress: bool = True,
) -> list[RobustnessRow]:
    """Run the benchmark (see the module docstring).

    :param objects: built-in objects or object files.
    :param kinds: disturbance kinds.
    :param levels: levels ``p`` (each in [0, 1]).
    :param episodes: goals per (object, kind, level) (≥ 1).
    :param seed: seed of the goals; episode ``i`` resets with ``seed + i``.
    :param time_budget: planner budget per query, s (> 0).
    :param max_steps: the environment's ``max_episode_steps`` (≥ 1).
    :param goal_range: goals are drawn uniformly from it, rad (the environment's
        ``goal_range``). The default ±4π needs finger gaits, so the object is held for many
        steps; plans to goals within ±π hold it only for the lift and the last rotation.
    """
    import gymnasium as gym

    import micromanip_env  # noqa: F401  (registers the environments)
    from planner import StableRotationPlanner

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer ≥ 1, got {episodes!r}")
    if not (isinstance(time_budget, int | float) and math.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time budget must be a number of seconds > 0, got {time_budget!r}")
    for kind in kinds:
        disturbance_settings(kind, 0.0, 1.0, 1.0)
    for p in levels:
        disturbance_settings(kinds[0] if kinds else "slip", p, 1.0, 1.0)
    rows = []
    base_kwargs = {"infeasible_action": "terminate", "max_episode_steps": max_steps, "reward_mode": "sparse",
                   "goal_range": tuple(goal_range)}
    for name in objects:
        calm = unwrap_microhand(gym.make("MicroHand-v0", object=name, **base_kwargs))
        model = calm.model
        planner = StableRotationPlanner(model, w_rot=calm.config.w_rot, detours=calm.config.detours)
        planner.prepare()
        low, high = calm.config.goal_range
        goals = np.random.default_rng(seed).uniform(low, high, episodes).tolist()
        # the open-loop plans are made offline, before the episodes, under the planner's default
        # budget (the first query from rest also grows the resting tree, kept for the closed loop);
        # the closed loop's queries then get the per-step budget
        plans = [planner.plan(g) for g in goals]
        missing = [g for g, plan in zip(goals, plans, strict=True) if not plan.found]
        if missing:
            raise ValueError(f"object {name!r}: no plan from rest to the goal(s) {missing} rad; "
                             "narrow --goal-range")
        planner.time_budget = float(time_budget)
        ds = model.obj.perimeter / model.n_samples
        for kind in kinds:
            for p in levels:
                t0 = time.perf_counter()
                env = gym.make("MicroHand-v0", object=name, **base_kwargs,
                               **disturbance_settings(kind, float(p), model.dtheta, ds))
                timed = _TimedPlanner(planner)
                expert = PlannerExpert(env, timed, observe="observation")
                opened = closed = disturbed = drops = replans = no_plan = 0
                for i, (goal, plan) in enumerate(zip(goals, plans, strict=True)):
                    opened += _open_loop(env, plan.actions, seed + i, goal)
                    ok, hit, dropped = _closed_loop(env, expert, seed + i, goal)
                    closed += ok
                    disturbed += hit
                    drops += dropped
                replans, no_plan = expert.n_replans, expert.n_no_plan
                times = np.array(timed.seconds) * 1000
                rows.append(RobustnessRow(
                    object=name, kind=kind, p=float(p), episodes=episodes,
                    open_loop_success=opened / episodes, closed_loop_success=closed / episodes,
                    disturbed_episodes=disturbed, replans=replans, no_plan=no_plan, drops=drops,
                    plan_median_ms=float(np.median(times)) if times.size else math.nan,
                    plan_max_ms=float(times.max()) if times.size else math.nan,
                    seconds=time.perf_counter() - t0,
                ))
                env.close()
                if progress:
                    r = rows[-1]
                    print(f"  {name} {kind:5s} p={p:<5g} open {100 * r.open_loop_success:5.1f} %  closed "
                          f"{100 * r.closed_loop_success:5.1f} %  ({r.seconds:.1f} s)", flush=True)
    return rows


def markdown_table(rows: Sequence[RobustnessRow]) -> str:
    """The benchmark's rows in Markdown."""
    lines = ["| object | disturbance | p | episodes | open-loop plan | closed-loop expert | disturbed "
             "| re-plans | no plan | drops | plan median ms | plan max ms |",
             "|" + "---|" * 12]
    for r in rows:
        med = "—" if math.isnan(r.plan_median_ms) else f"{r.plan_median_ms:.1f}"
        top = "—" if math.isnan(r.plan_max_ms) else f"{r.plan_max_ms:.0f}"
        lines.append(
            f"| {r.object} | {r.kind} | {r.p:g} | {r.episodes} | {100 * r.open_loop_success:.0f} % "
            f"| {100 * r.closed_loop_success:.0f} % | {r.disturbed_episodes} | {r.replans} | {r.no_plan} "
            f"| {r.drops} | {med} | {top} |"
        )
    return "\n".join(lines) + "\n"


def plot_rows(rows: Sequence[RobustnessRow], path: str | Path) -> Path:
    """Success against ``p``: one panel per object, one colour per kind, the closed-loop expert
    solid and the open-loop plan dashed."""
    from micromanip_env.plotting import pyplot, save_figure

    plt = pyplot()
    objects = list(dict.fromkeys(r.object for r in rows))
    kinds = list(dict.fromkeys(r.kind for r in rows))
    fig, axes = plt.subplots(1, len(objects), figsize=(4.2 * len(objects), 3.6), sharey=True, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, name in zip(axes[0], objects, strict=True):
        for c, kind in enumerate(kinds):
            sel = sorted((r for r in rows if r.object == name and r.kind == kind), key=lambda r: r.p)
            ps = [r.p for r in sel]
            colour = colours[c % len(colours)]
            ax.plot(ps, [100 * r.closed_loop_success for r in sel], "-o", color=colour, label=f"{kind}: closed loop")
            ax.plot(ps, [100 * r.open_loop_success for r in sel], "--s", color=colour, alpha=0.7,
                    label=f"{kind}: open loop")
        ax.set_title(f"object {name}")
        ax.set_xlabel("disturbance level p")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success (%)")
    axes[0][-1].legend(fontsize=7, loc="lower left")
    return save_figure(fig, path)


def write_report(rows: Sequence[RobustnessRow], out: str | Path, settings: dict[str, Any]) -> list[Path]:
    """Write ``closed_loop.md``, ``closed_loop.json`` and ``closed_loop.png`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "closed_loop.md"
    table.write_text(markdown_table(rows))
    data = out / "closed_loop.json"
    data.write_text(json.dumps({"settings": settings, "rows": [r.as_dict() for r in rows]}, indent=2) + "\n")
    return [table, data, plot_rows(rows, out / "closed_loop.png")]
