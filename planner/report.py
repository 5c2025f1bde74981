"""The report of ``micromanip bench planners``: its Markdown tables and its figure, from the
report dictionary that :mod:`planner.commands` fills (and writes as ``planners.json``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["planners_figure", "planners_markdown", "realtime_markdown", "rules_line"]


def realtime_markdown(report: dict[str, Any], rules: bool = True) -> list[str]:
    """The real-time sections of a ``bench planners`` report as Markdown lines (led by the
    rules they ran, unless ``rules`` is false: the whole report names them first)."""
    lines: list[str] = ["", f"Rules: {rules_line(report)}."] if rules else []
    if report.get("midepisode"):
        seed = report["midepisode"][0].get("seed", 0)
        lines += ["", "Mid-episode starts (goals in ±π, "
                  f"seed {seed}; no-plan verdicts included). Policy `random`: uniform masked random, 40+ episodes × "
                  "≤ 12 steps; `expert ε`: the planner's next action, a uniform legal one with probability ε "
                  "(DAgger's mixed policy, a learner's stand-in), ≤ 30 steps; "
                  + ("`gc.freeze()` after prepare" if report["midepisode"][0].get("gc_frozen") else
                     "the cyclic collector as it is") + ":", "",
                  "| object | policy | starts | resting | no plan | over budget | median ms | p95 ms | p99 ms | "
                  "max ms |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in report["midepisode"]:
            policy = r.get("policy", "random")
            if policy == "expert":
                policy = f"expert {r['epsilon']:g}"
            lines.append(f"| {r['object']} | {policy} | {r['starts']} | {r['resting_starts']} | {r['no_plan']} | "
                         f"{r['budget_hits']} | {r['median_ms']:.2f} | {r['p95_ms']:.2f} | {r['p99_ms']:.2f} | "
                         f"{r['max_ms']:.1f} |")
    if report.get("multiturn"):
        lines += ["", "Multi-turn goals from rest (±turns + dθ/3; median and max of the two):", "",
                  "| object | turns | median ms | max ms | found | over budget |", "|---|---|---|---|---|---|"]
        for r in report["multiturn"]:
            lines.append(f"| {r['object']} | {r['turns']} | {r['median_ms']:.2f} | {r['max_ms']:.1f} | "
                         f"{r['found']}/2 | {r['budget_hits']} |")
    if report.get("oracle"):
        lines += ["", "Cost-to-go oracle (`StableRotationPlanner.cost_to_go`, one batched call):", "",
                  "| object | states | cold states/s | memoised states/s | no plan |", "|---|---|---|---|---|"]
        for r in report["oracle"]:
            lines.append(f"| {r['object']} | {r['states']} | {r['cold_states_per_s']:,.0f} | "
                         f"{r['memoised_states_per_s']:,.0f} | {r['no_plan']} |")
    if report.get("reward"):
        lines += ["", "Random masked policy in `MicroHand-v0`, same run:", "",
                  "| object | dense steps/s | planner steps/s | planner / dense | vector env N | "
                  "vector planner steps/s |", "|---|---|---|---|---|---|"]
        for r in report["reward"]:
            lines.append(f"| {r['object']} | {r['dense_steps_per_s']:,.0f} | {r['planner_steps_per_s']:,.0f} | "
                         f"{r['planner_over_dense']:.2f} | {r['vector_envs']} | "
                         f"{r['vector_planner_steps_per_s']:,.0f} |")
    return lines


def rules_line(report: dict[str, Any]) -> str:
    """Which attach paths a report's planners and env charge (``detours``, the default when the
    report predates the setting)."""
    if report.get("detours", True):
        return "attach paths keep 2r from the other fingers (`detours`, the default)"
    return "attach paths around the part alone (`--no-detours`)"


def planners_markdown(report: dict[str, Any]) -> str:
    """The whole ``bench planners`` report as Markdown."""
    import numpy as np

    lines = [
        f"Planner comparison ({report['cores']} cores, w_rot = {report['w_rot']:g}; {rules_line(report)}); "
        "counts over one turn of θ, finger labels kept (see `planner/bench.py`).", "",
        "| object | samples | stable-rotation nodes (paper) | stable-grasp nodes (paper) "
        "| stable-rotation edges | stable-grasp edges | rotation / grasp nodes without park codes |",
        "|---|---|---|---|---|---|---|",
    ]
    for g in report["graphs"]:
        pr = f" ({g['paper_rotation_nodes']:,})" if "paper_rotation_nodes" in g else ""
        pg = f" ({g['paper_grasp_nodes']:,})" if "paper_grasp_nodes" in g else ""
        lines.append(f"| {g['object']} | {g['samples']} | {g['rotation_nodes_per_turn']:,}{pr} | "
                     f"{g['grasp_nodes_per_turn']:,}{pg} | {g['rotation_edges_per_turn']:,} | "
                     f"{g['grasp_edges_per_turn']:,} | {g['rotation_nodes_per_turn_without_parks']:,} / "
                     f"{g['grasp_nodes_per_turn_without_parks']:,} |")
    if report.get("growth"):
        lines += ["", "| object | samples | ×samples | stable-rotation nodes | stable-grasp nodes |",
                  "|---|---|---|---|---|"]
        for g in report["growth"]:
            lines.append(f"| {g['object']} | {g['samples']} | {g['factor']} | {g['rotation_nodes_per_turn']:,} | "
                         f"{g['grasp_nodes_per_turn']:,} |")
    lines += ["", "| object | amplitude ° | stable-rotation median ms | p95 ms | stable-grasp median ms "
              "| ratio | costs match |",
              "|---|---|---|---|---|---|---|"]
    for t in report["times"]:
        ratio = ("≥ " if t["ratio_is_lower_bound"] else "") + f"{t['ratio']:.3g}"
        budget = f" (budget {t['grasp_budget_s']:g} s)" if t["grasp_budget_hits"] else ""
        base = f"{1000 * t['grasp_median_s']:.1f}{budget}"
        hits = t["rotation_budget_hits"]
        rot = f"{1000 * t['rotation_median_s']:.2f}" + (f" (budget {hits}/{t['goals']})" if hits else "")
        if hits:
            ratio = "—"
        match = "—" if hits or t["grasp_budget_hits"] else str(t["costs_match"])
        lines.append(f"| {t['object']} | {t['amplitude_deg']:g} | {rot} | "
                     f"{1000 * t['rotation_p95_s']:.2f} | {base} | {ratio} | {match} |")
    lines += ["", "Prepare (not in the query times): graph + gait table built cold / graph built and table read "
              "from the cache; then two warm-up queries at ±360° grow the resting tree.", "",
              "| object | stable-rotation queries | median ms | p95 ms | max ms | over budget "
              "| prepare cold s | prepare cached s | warm-up s | ratio at 257° |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name in dict.fromkeys(t["object"] for t in report["times"]):
        rows = [t for t in report["times"] if t["object"] == name]
        times = np.array([x for t in rows for x in t["rotation_times_s"]])
        at257 = [t for t in rows if t["amplitude_deg"] == 257]
        ratio = "—"
        if at257 and at257[0]["rotation_budget_hits"]:
            ratio = "— (stable-rotation over budget)"
        elif at257:
            ratio = ("≥ " if at257[0]["ratio_is_lower_bound"] else "") + f"{at257[0]['ratio']:.3g}"
        lines.append(f"| {name} | {len(times)} | {1000 * np.median(times):.2f} | "
                     f"{1000 * np.percentile(times, 95):.2f} | "
                     f"{1000 * times.max():.1f} | {sum(t['rotation_budget_hits'] for t in rows)} | "
                     f"{rows[0]['prepare_s']:.1f} | {rows[0]['prepare_cached_s']:.2f} | "
                     f"{rows[0]['warm_up_s']:.2f} | {ratio} |")
    lines += realtime_markdown(report, rules=False)
    return "\n".join(lines) + "\n"


def planners_figure(report: dict[str, Any], path: Path) -> None:
    """Planning time against rotation amplitude, one panel per object (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objects = sorted({t["object"] for t in report["times"]})
    fig, axes = plt.subplots(1, len(objects), figsize=(4.5 * len(objects), 3.6), squeeze=False, sharey=True)
    for ax, name in zip(axes[0], objects, strict=True):
        rows = sorted((t for t in report["times"] if t["object"] == name), key=lambda t: t["amplitude_deg"])
        amp = [t["amplitude_deg"] for t in rows]
        ax.semilogy(amp, [t["rotation_median_s"] for t in rows], "o-", label="stable rotations (median)")
        ax.semilogy(amp, [t["rotation_p95_s"] for t in rows], ":", color="C0", alpha=0.6,
                    label="stable rotations (95th pct.)")
        ax.semilogy(amp, [t["grasp_median_s"] for t in rows], "s--", color="C1", label="stable grasps (baseline)")
        hit = [t for t in rows if t["grasp_budget_hits"]]
        if hit:
            ax.semilogy([t["amplitude_deg"] for t in hit], [t["grasp_median_s"] for t in hit], "^", color="C3",
                        markersize=9, label="baseline out of budget (a lower bound)")
        over = [t for t in rows if t["rotation_budget_hits"]]
        if over:
            ax.semilogy([t["amplitude_deg"] for t in over], [t["rotation_median_s"] for t in over], "x",
                        color="k", markersize=9, label="stable rotations out of budget")
        ax.set_title(f"object {name}")
        ax.set_xlabel("rotation amplitude (°)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("planning time (s, log)")
    labelled: dict[str, Any] = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labelled.setdefault(label, handle)
    axes[0, 0].legend(list(labelled.values()), list(labelled), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
