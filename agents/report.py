"""``micromanip evaluate``: saved agents and the planner on the same goals, as tables and curves.

:func:`evaluate_agents` loads each run folder, evaluates its greedy policy and the planner on
one :class:`~agents.evaluation.GoalSet`, and writes ``results.md`` (a Markdown table),
``results.json`` (the rows, the goals and their optimal costs, the settings) and
``learning_curves.png`` (success rate and normalised score against environment steps, from
each run's periodic evaluations; agents trained without environment steps, and the planner,
as horizontal lines).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .evaluation import EVAL_OVERRIDES, EvalRow, GoalSet, evaluate_policy, make_eval_env, planner_policy
from .expert import PlannerExpert
from .runs import LoadedAgent, load_agent, write_json

__all__ = ["evaluate_agents", "markdown_table", "plot_learning_curves"]

_NAMES = {"bc": "BC", "maskable_ppo": "MaskablePPO", "bc_maskable_ppo": "BC + MaskablePPO", "ppo": "PPO",
          "dqn": "DQN", "planner": "planner (A*)"}


def _fmt(value: float, digits: int, percent: bool = False) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{100 * value:.{digits}f} %" if percent else f"{value:.{digits}f}"


def _budget(row: EvalRow) -> str:
    """``300,032 env steps``, ``2,000 expert steps``, or both."""
    parts = []
    if row.train_steps:
        parts.append(f"{row.train_steps:,} env steps")
    if row.demo_steps:
        parts.append(f"{row.demo_steps:,} expert steps")
    return " + ".join(parts) or "—"


def markdown_table(rows: Sequence[EvalRow]) -> str:
    """The results table in Markdown."""
    head = ("| agent | algorithm | success | mean cost (µm) | normalised score | score on successes "
            "| mean length | training budget | training wall (s) | evaluation wall (s) |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {r.agent} | {_NAMES.get(r.algo, r.algo)} | {_fmt(r.success_rate, 1, True)} | {_fmt(r.mean_cost, 1)} "
            f"| {_fmt(r.score, 3)} | {_fmt(r.score_on_successes, 3)} | {_fmt(r.mean_length, 2)} | {_budget(r)} "
            f"| {_fmt(r.train_seconds, 0)} | {_fmt(r.eval_seconds, 1)} |"
        )
    return "\n".join(lines) + "\n"


def plot_learning_curves(agents: Sequence[LoadedAgent], rows: Sequence[EvalRow], path: Path) -> Path | None:
    """Success rate and normalised score against environment steps (``None`` without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    by_name = {r.agent: r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    for ax, key, label in zip(axes, ("success_rate", "score"), ("success rate", "normalised score"), strict=True):
        for agent in agents:
            curve = agent.curve
            steps = curve.get("timesteps", [])
            if len(steps) > 1 and max(steps) > 0:
                ax.plot(steps, curve[key], marker=".", label=f"{agent.name} ({_NAMES.get(agent.algo, agent.algo)})")
            elif agent.name in by_name:
                value = by_name[agent.name].success_rate if key == "success_rate" else by_name[agent.name].score
                ax.axhline(value, linestyle="--", color="grey", label=f"{agent.name} (offline)")
        planner = by_name.get("planner")
        if planner is not None:
            ax.axhline(planner.success_rate if key == "success_rate" else planner.score, color="black",
                       linestyle=":", label="planner (A*)")
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.set_ylim(-0.02, 1.05)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(4, max(1, len(labels))), fontsize=8)
    fig.suptitle("Periodic greedy evaluation during training (held-out goals)")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def evaluate_agents(
    run_dirs: Sequence[str | Path], *, n_episodes: int = 200, seed: int = 2024, out: str | Path = "results",
    object_name: str | None = None, include_planner: bool = True, progress: bool = True, threads: int = 1,
) -> list[EvalRow]:
    """Evaluate saved agents and the planner on the same goals and write the report files.

    :param run_dirs: run folders of ``micromanip train``.
    :param n_episodes: goals (one episode each).
    :param seed: seed of the goals.
    :param out: folder of ``results.md``, ``results.json`` and ``learning_curves.png``.
    :param object_name: object when no agent is given (planner only); must match the agents'.
    :param include_planner: add the planner's row.
    :param progress: show a progress bar over the agents.
    :param threads: torch intra-op threads (1: the networks are small, more threads only wait
        on each other).
    """
    import torch
    from tqdm.auto import tqdm

    torch.set_num_threads(threads)
    agents = [load_agent(p) for p in run_dirs]
    if not agents and object_name is None:
        raise ValueError("give at least one run folder, or an object for a planner-only table")
    env_id = agents[0].env_id if agents else "MicroHand-v0"
    base_kwargs = dict(agents[0].env_kwargs) if agents else {"object": object_name}
    reference = make_eval_env(env_id, base_kwargs)
    ref_cfg = reference.unwrapped.config
    envs = [make_eval_env(agent.env_id, agent.env_kwargs) for agent in agents]
    for agent, env in zip(agents, envs, strict=True):
        cfg = env.unwrapped.config
        if (cfg.object, cfg.n_samples, cfg.hand_params(), cfg.w_rot) != (ref_cfg.object, ref_cfg.n_samples,
                                                                           ref_cfg.hand_params(), ref_cfg.w_rot):
            raise ValueError(f"agent {agent.name} was trained on another task ({cfg.object}, n_samples="
                             f"{cfg.n_samples}) than {agents[0].name if agents else object_name}")
    planner = PlannerExpert(reference).planner  # one planner for the optimal costs and the planner's row
    goals = GoalSet.draw(reference, n_episodes, seed, planner)
    rows: list[EvalRow] = []
    if include_planner:
        rows.append(evaluate_policy(planner_policy(reference, planner), reference, goals, "planner", "planner"))
    for agent, env in tqdm(zip(agents, envs, strict=True), total=len(agents), desc="evaluating", unit="agent",
                           disable=not progress):
        rows.append(evaluate_policy(agent.policy, env, goals, agent.name, agent.algo,
                                    agent.train_steps, agent.train_seconds, agent.demo_steps))
        env.close()
    reference.close()
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "results.md").write_text(markdown_table(rows))
    write_json(folder / "results.json", _report(rows, agents, goals, env_id, base_kwargs))
    plot_learning_curves(agents, rows, folder / "learning_curves.png")
    return rows


def _report(rows: Sequence[EvalRow], agents: Sequence[LoadedAgent], goals: GoalSet, env_id: str,
            env_kwargs: dict[str, Any]) -> dict[str, Any]:
    return {
        "env_id": env_id,
        "env_kwargs": {k: v for k, v in env_kwargs.items()},
        "eval_overrides": EVAL_OVERRIDES,
        "seed": goals.seed,
        "goals": list(goals.goals),
        "optimal_costs": list(goals.optimal_costs),
        "rows": [r.as_dict() for r in rows],
        "agents": {a.name: {"algo": a.algo, "config": a.meta.get("config_file"), "seed": a.meta.get("seed"),
                            "command": a.meta.get("command")} for a in agents},
    }
