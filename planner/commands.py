"""``micromanip plan``, ``micromanip verify`` and ``micromanip bench planners`` (its tables and figure:
:mod:`planner.report`)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from micromanip_env.commands import add_model_options, model_config
from micromanip_env.lattice import GOAL_LIMIT, check_goal

from .bench import EXPERT_EPSILON, START_POLICIES
from .distributed import add_ray_option, available_cpus

__all__ = ["register"]

_AMPLITUDES = sorted([float(a) for a in range(30, 361, 30)] + [257.0])  # 257°: the paper's ratio


def _share(text: str) -> float:
    """An argparse type: a share in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {value}")
    return value


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``plan`` to ``commands`` and ``planners`` to ``bench``."""
    p = commands.add_parser("plan", help="plan a rotation, print the steps, draw a storyboard")
    add_model_options(p)
    p.add_argument("--rotate", type=float, required=True,
                   help=f"goal rotation, degrees (CCW +, within ±{math.degrees(GOAL_LIMIT):g}°)")
    p.add_argument("--planner", choices=("rotations", "grasps"), default="rotations")
    p.add_argument("--w-rot", type=float, default=None,
                   help="rotation weight w_rot ≥ 0 (default: the --config's, else 0.01)")
    p.add_argument("--time-budget", type=float, default=120.0, help="search budget, s")
    p.add_argument("--detours", action=argparse.BooleanOptionalAction, default=True,
                   help="attach paths keep 2r from the other fingers and cost the way around them "
                        "(default; --no-detours: the paths around the part alone)")
    p.add_argument("--out", default=None, help="storyboard PNG")
    p.add_argument("--export", default=None, metavar="FILE",
                   help="write the plan as a world-frame trajectory: FILE.json the microhand-trajectory/1 "
                        "record, FILE.csv its samples, one row each")
    p.add_argument("--max-step", type=float, default=1.0,
                   help="trajectory: largest finger move between samples, µm (default 1)")
    p.add_argument("--speed", type=float, default=None,
                   help="trajectory: finger speed of the time law, µm/s (default 100)")
    p.set_defaults(handler=_plan)

    v = commands.add_parser("verify", help="replay an exported trajectory geometrically and report its checks")
    v.add_argument("file", help="a microhand-trajectory/1 JSON file (micromanip plan --export)")
    v.add_argument("--tol", type=float, default=1e-3, help="geometric tolerance, µm (default 1e-3)")
    v.add_argument("--rel-travel", type=float, default=0.01,
                   help="largest relative gap of an attach/detach travel to its cost (default 0.01)")
    v.add_argument("--plot", default=None, metavar="PNG", help="also draw the trajectory in the world frame")
    v.set_defaults(handler=_verify)

    b = bench.add_parser("planners", help="graph sizes and planning times of both planners")
    b.add_argument("--objects", nargs="+", default=["a", "b", "c"])
    b.add_argument("--amplitudes", nargs="+", type=float, default=_AMPLITUDES, help="degrees")
    b.add_argument("--goals", type=int, default=10, help="goals per amplitude (stable-rotation)")
    b.add_argument("--starts", type=int, default=200,
                   help="mid-episode starts per object and start policy (see --start-policies; 0: skip)")
    b.add_argument("--start-seed", type=int, default=0,
                   help="seed of the policies whose states are the mid-episode starts (default 0)")
    b.add_argument("--start-policies", nargs="+", choices=START_POLICIES, default=list(START_POLICIES),
                   help="whose states the mid-episode starts are: a uniform masked random policy and/or a "
                        "learner's stand-in, the expert with a share of random actions (default: both)")
    b.add_argument("--gc-freeze", action=argparse.BooleanOptionalAction, default=True,
                   help="time the mid-episode starts with the objects alive after prepare out of the cyclic "
                        "collector's reach (gc.freeze(), as a real-time loop should; default)")
    b.add_argument("--expert-epsilon", type=_share, default=EXPERT_EPSILON,
                   help=f"share of random actions of the 'expert' start policy, in [0, 1] (default {EXPERT_EPSILON})")
    b.add_argument("--turns", nargs="*", type=int, default=list(range(1, 11)),
                   help="multi-turn amplitudes from rest, turns (none: skip)")
    b.add_argument("--oracle-starts", type=int, default=400,
                   help="states per object of the oracle throughput (0: skip)")
    b.add_argument("--reward-steps", type=int, default=20_000,
                   help="random-policy steps per reward mode of the env throughput (0: skip)")
    b.add_argument("--vector-envs", type=int, default=1024, help="environments of the vector-env throughput")
    b.add_argument("--realtime-only", action="store_true",
                   help="only the real-time sections (no graph sizes, no planner comparison)")
    b.add_argument("--baseline-goals", type=int, default=1, help="goals per amplitude (baseline)")
    b.add_argument("--baseline-budget", type=float, default=3.0, help="baseline budget per query, s")
    b.add_argument("--ratio-amplitude", type=float, default=257.0, help="amplitude of the headline ratio, degrees")
    b.add_argument("--ratio-budget", type=float, default=60.0, help="baseline budget per query there, s")
    b.add_argument("--rotation-budget", type=float, default=5.0, help="stable-rotation budget per query, s")
    b.add_argument("--w-rot", type=float, default=0.01)
    b.add_argument("--detours", action=argparse.BooleanOptionalAction, default=True,
                   help="attach paths keep 2r from the other fingers and cost the way around them, in "
                        "every section (default; --no-detours: the paths around the part alone)")
    b.add_argument("--no-growth", action="store_true", help="skip the sample-doubling study")
    b.add_argument("--out", default="out/bench-planners")
    add_ray_option(b)
    b.set_defaults(handler=_bench)


def _plan(args: argparse.Namespace) -> int:
    from micromanip_env import HandModel
    from micromanip_env.kernel_cache import ensure_compiled

    from .grasps import StableGraspPlanner
    from .rotations import StableRotationPlanner
    from .storyboard import describe_plan, save_storyboard
    from .warmup import PLAN_KERNELS, SEARCH, search_summary

    goal = check_goal(math.radians(args.rotate), "--rotate")
    if args.export:
        from .trajectory import check_suffix

        check_suffix(args.export)  # before the search, not after it
    overrides = {} if args.w_rot is None else {"w_rot": args.w_rot}
    config = model_config(args, **overrides)
    kernels = ensure_compiled(PLAN_KERNELS, load=(SEARCH,))  # compiled or loaded before the timed query
    t0 = time.perf_counter()
    model = HandModel(config.planar_object(), config.hand_params(), config.n_samples)
    tables_seconds = time.perf_counter() - t0
    cls = StableRotationPlanner if args.planner == "rotations" else StableGraspPlanner
    planner = cls(model, w_rot=config.w_rot, time_budget=args.time_budget, detours=args.detours)
    if args.detours:
        planner.rules.detour_model(False)  # the block tables, before the timed query
        planner.rules.detour_model(True)
    plan = planner.plan(goal)
    print(f"{planner.name} planner, object {model.obj.name} (l = {model.n_samples}), "
          f"rotate {args.rotate:g}°, w_rot = {config.w_rot:g}"
          + ("" if args.detours else ", attach paths around the part alone"))
    for line in describe_plan(planner.rules, plan, goal):
        print(line)
    print(search_summary(plan.stats, tables_seconds, kernels))
    if not plan.found:
        return 1
    if args.out:
        out = save_storyboard(planner.rules, plan, args.out,
                              f"object {model.obj.name}: {args.rotate:g}° rotation, cost {plan.cost:.1f} µm",
                              theta_goal=goal)
        print(f"storyboard written to {out}")
    if args.export:
        from .trajectory import save_trajectory

        trajectory = plan.trajectory(max_step=args.max_step, speed=args.speed)
        out = save_trajectory(trajectory, args.export)
        print(f"trajectory written to {out} ({len(trajectory['samples'])} samples, "
              f"{trajectory['samples'][-1]['t']:.2f} s at {trajectory['speed']:g} µm/s)")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from .verify import TrajectoryFormatError, format_report, load_trajectory, verify_trajectory

    for name, value in (("--tol", args.tol), ("--rel-travel", args.rel_travel)):
        if not (math.isfinite(value) and value >= 0):
            print(f"error: {name} must be a finite number ≥ 0, got {value}")
            return 2
    try:
        data = load_trajectory(args.file)
    except TrajectoryFormatError as exc:
        print(f"error: {exc}")
        return 2
    checks = verify_trajectory(data, tol=args.tol, rel_travel=args.rel_travel)
    print(f"{args.file}: object {data['object'].get('name', '?')}, {len(data['samples'])} samples, "
          f"{len(data['plan']['actions'])} actions, r = {data['finger_radius']:g} µm")
    for line in format_report(checks):
        print(line)
    if args.plot:
        from .verify import draw_trajectory

        print(f"drawing written to {draw_trajectory(data, args.plot)}")
    return 0 if all(c.passed for c in checks) else 1


def _bench(args: argparse.Namespace) -> int:
    from tqdm.auto import tqdm

    from .bench import graph_row, time_job
    from .distributed import distributed_map
    from .report import planners_figure, planners_markdown, realtime_markdown

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"cores": available_cpus(), "w_rot": args.w_rot, "detours": args.detours}
    if args.realtime_only:
        report |= _realtime(args, tqdm)
        (out / "planners.json").write_text(json.dumps(report, indent=2))
        md = "\n".join(realtime_markdown(report)) + "\n"
        (out / "planners.md").write_text(md)
        print(md)
        print(f"written: {out / 'planners.json'}, {out / 'planners.md'}")
        return 0
    report["graphs"] = [graph_row(name, w_rot=args.w_rot) for name in tqdm(args.objects, desc="graphs")]
    if not args.no_growth:
        growth = []
        for name in tqdm(args.objects, desc="growth"):
            base = report["graphs"][args.objects.index(name)]["samples"]
            factors = (1, 2, 4) if name == "b" else (1,)
            growth += [graph_row(name, base * f, w_rot=args.w_rot) | {"factor": f} for f in factors]
        report["growth"] = growth
    jobs = [
        (n, a, args.goals, args.w_rot, args.baseline_goals,
         args.ratio_budget if a == args.ratio_amplitude else args.baseline_budget, args.rotation_budget,
         args.detours)
        for n in args.objects for a in args.amplitudes
    ]
    # object-major chunks: each Ray worker prepares the planners of one object only
    report["times"] = distributed_map(time_job, jobs, args.ray, star=True, chunksize=len(args.amplitudes),
                                      desc="planning times")
    report["ray"] = args.ray
    report |= _realtime(args, tqdm)
    (out / "planners.json").write_text(json.dumps(report, indent=2))
    md = planners_markdown(report)
    (out / "planners.md").write_text(md)
    planners_figure(report, out / "planners.png")
    print(md)
    print(f"written: {out / 'planners.json'}, {out / 'planners.md'}, {out / 'planners.png'}")
    return 0


def _realtime(args: argparse.Namespace, tqdm: Any) -> dict[str, Any]:
    """The real-time sections, per object in this order: mid-episode starts (per start policy),
    oracle and reward throughput, multi-turn goals; each row but the reward's starts with the
    model's price memo emptied."""
    from micromanip_env.hand import HandModel

    from .bench import midepisode_row, multiturn_row, oracle_row, planner_like, reward_row
    from .rotations import StableRotationPlanner

    out: dict[str, Any] = {"midepisode": [], "multiturn": [], "oracle": [], "reward": []}
    for name in tqdm(args.objects, desc="real time"):
        model = HandModel(name, progress=False)
        planner = StableRotationPlanner(model, w_rot=args.w_rot, time_budget=args.rotation_budget,
                                        detours=args.detours)
        for i, policy in enumerate(args.start_policies if args.starts else ()):
            timed = planner if i == 0 else planner_like(planner)  # each policy's starts on a planner of its own
            out["midepisode"].append(midepisode_row(timed, name, args.starts, seed=args.start_seed, policy=policy,
                                                    epsilon=args.expert_epsilon, freeze_gc=args.gc_freeze))
        if args.oracle_starts:
            out["oracle"].append(oracle_row(planner, name, args.oracle_starts))
        if args.reward_steps:
            out["reward"].append(reward_row(name, args.reward_steps, args.vector_envs, detours=args.detours))
        for turns in args.turns:  # each row on a planner of its own, nothing priced: the list does not matter
            out["multiturn"].append(multiturn_row(planner_like(planner), name, turns))
    return out
