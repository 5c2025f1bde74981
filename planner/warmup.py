"""Compiling every kernel ahead of use, and ``micromanip warm-up``.

The planner's kernel groups (:data:`PLANNER_GROUPS`) join the env package's
(:data:`micromanip_env.kernel_cache.ENV_GROUPS`); :func:`warm_up` compiles all of them into
numba's cache and, for the objects asked for, precomputes the stability tables and the
planner's gait table into the table cache (``$MICROMANIP_CACHE``), so that the first
``micromanip plan`` on a new machine starts as fast as a later one.

.. code-block:: console

    $ micromanip warm-up --objects a b c
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TextIO

from micromanip_env.kernel_cache import (
    ENV_GROUPS,
    PATHS,
    TABLES,
    KernelGroup,
    KernelReport,
    ensure_compiled,
    exercise_model,
)

__all__ = [
    "ALL_GROUPS", "GAIT", "PLANNER_GROUPS", "PLAN_KERNELS", "SEARCH", "ObjectWarmUp", "kernel_groups",
    "register", "search_summary", "warm_up", "warm_up_object",
]


def _exercise_rules():
    from micromanip_env.lattice import LatticeRules

    return LatticeRules(exercise_model())


def _exercise_gait() -> None:
    """Gait-table kernels."""
    from .graph import StableRotationGraph
    from .heuristic import GaitHeuristic

    GaitHeuristic(StableRotationGraph(_exercise_rules()), cache=False)


def _exercise_search() -> None:
    """The compiled search: a query from the rest start (lift states ordered by the gait table),
    then from the first resting state of its plan after the rest start (lift states in closed
    form, :func:`planner._search_kernels.lift_select`), that state's resting phase grown
    state by state (:class:`planner.resting.CompiledRestingTree`), and the resting path from the
    rest start to the plan's lift state (:class:`planner.resting.CompiledRestingPath`)."""
    from ._search_kernels import read_clock
    from .held import seed_orders
    from .resting import CompiledRestingPath, CompiledRestingTree, resting_root
    from .rotations import StableRotationPlanner

    read_clock()  # called from Python by prepare(), and from the search
    # a budget the first call's compilation (inside the query, tens of seconds) cannot spend;
    # the part-only paths first (the closed-form resting phase), then the default
    planner = StableRotationPlanner(exercise_model(), time_budget=3600.0, detours=False)
    plan = planner.plan(math.radians(100))
    later = [s for s in plan.states[1:] if s.resting]
    if later:
        planner.plan(-math.radians(100), start=later[0])
        # the resting phase state by state, where the search over its lower bounds cannot decide
        # (where resting detaches can pay), its lift states then ordered by their gait bound
        tree = CompiledRestingTree(planner.rules, resting_root(planner.rules, later[0]), True)
        tree.grow(4 * planner.rules.detach_cost)
        tree.frontier()
        tree.moves_to(resting_root(planner.rules, later[0]))
        seed_orders(tree, planner.gait, planner.graph, range(0, 1))
    lift = [s for s in plan.states if s.resting][-1]  # the last resting state: a lift state
    rules = planner.rules
    path = CompiledRestingPath(rules, resting_root(rules, rules.initial_state()), resting_root(rules, lift))
    path.advance(1 << 20)
    path.bound  # noqa: B018 - compiles the frontier read
    # the default: the attaches priced around the other fingers (the held search's lazy pricing)
    detours = StableRotationPlanner(exercise_model(), time_budget=3600.0, detours=True)
    detours.plan(math.radians(100))
    if later:
        detours.plan(-math.radians(100), start=later[0])


#: The planner's kernel groups.
GAIT = KernelGroup("gait", ("planner._kernels:backward_gait_dijkstra", "planner._kernels:first_attach_bound"),
                   f"{__name__}:_exercise_gait", 1.0, (TABLES, PATHS))
SEARCH = KernelGroup("search", ("planner._search_kernels:held_search", "planner._search_kernels:seed_table_values",
                                "planner._search_kernels:seed_orders", "planner._search_kernels:lift_select",
                                "planner._search_kernels:read_clock", "planner._resting_kernels:grow",
                                "planner._resting_kernels:frontier", "planner._resting_kernels:path_advance",
                                "planner._resting_kernels:path_h", "planner._resting_kernels:encode",
                                "planner._resting_kernels:new_index",
                                "planner._resting_kernels:state_of", "planner._search_kernels:new_memo",
                                "planner._search_kernels:memo_size", "planner._search_kernels:memory_rates"),
                     f"{__name__}:_exercise_search", 20.0, (GAIT,))
PLANNER_GROUPS = (GAIT, SEARCH)
#: Every kernel group, in the order they are compiled.
ALL_GROUPS = ENV_GROUPS + PLANNER_GROUPS
_BY_NAME = {g.name: g for g in ALL_GROUPS}


def kernel_groups(*names: str) -> tuple[KernelGroup, ...]:
    """The groups of these names (none: all of them)."""
    unknown = [n for n in names if n not in _BY_NAME]
    if unknown:
        raise ValueError(f"unknown kernel group(s) {unknown}; known: {sorted(_BY_NAME)}")
    return tuple(_BY_NAME[n] for n in names) if names else ALL_GROUPS


#: The groups ``micromanip plan`` calls: stability tables, finger paths, gait table, search.
PLAN_KERNELS = kernel_groups("tables", "paths", "gait", "search")


def search_summary(stats: dict[str, Any], tables_seconds: float | None = None,
                   kernels: KernelReport | None = None) -> str:
    """The statistics line of ``micromanip plan``: the query time (``stats["seconds"]``, with
    the kernels already compiled or loaded) apart from the one-off costs before it — the model's
    stability tables, the planner's graph and gait table (``graph_seconds``, ``gait_seconds``
    where the planner has them) and the kernels. A planner's first query from the rest start
    also grows its goal-independent resting tree (``resting_expansions``, kept for later
    queries): that work is the query's, and the line says how much of it there was. Only the
    figures the query produced are shown: a query answered without a search says so.

    >>> search_summary({"expansions": 3, "nodes": 4, "edges": 5, "seconds": 3.1e-4, "graph_seconds": 0.5},
    ...                0.08, KernelReport(("search",), 0.4))
    'search: 3 expansions, 4 nodes, 5 edges, 0.31 ms (query); model tables 0.08 s, graph 0.50 s, kernels loaded 0.40 s'
    >>> search_summary({"expansions": None, "seconds": float("nan")})
    'search: none run (the query was answered without a search)'
    """
    parts = [f"{stats[key]} {key}" for key in ("expansions", "nodes", "edges") if isinstance(stats.get(key), int)]
    seconds = stats.get("seconds")
    if parts and isinstance(seconds, int | float) and math.isfinite(seconds):
        resting = stats.get("resting_expansions")
        query = f"query, incl. {resting} resting-tree expansions" if resting else "query"
        parts.append(f"{1000 * seconds:.2f} ms ({query})")
    line = "search: " + (", ".join(parts) if parts else "none run (the query was answered without a search)")
    setup = [] if tables_seconds is None else [f"model tables {tables_seconds:.2f} s"]
    for key, label in (("graph_seconds", "graph"), ("gait_seconds", "gait table")):
        if stats.get(key):
            setup.append(f"{label} {stats[key]:.2f} s")
    if kernels is not None:
        setup.append(kernels.describe())
    return line + ("; " + ", ".join(setup) if setup else "")


@dataclass(frozen=True)
class ObjectWarmUp:
    """What :func:`warm_up_object` did for one object.

    :param name: the object's name.
    :param n_samples: contour samples.
    :param tables_seconds: stability tables: read from the cache or computed and written, s.
    :param tables_from_cache: they were in the cache already.
    :param gait_seconds: the stable-rotation graph and gait table, s.
    :param gait_from_cache: the gait table was in the cache already.
    """

    name: str
    n_samples: int
    tables_seconds: float
    tables_from_cache: bool
    gait_seconds: float
    gait_from_cache: bool


def warm_up_object(spec: str, n_samples: int | None = None, progress: bool = True) -> ObjectWarmUp:
    """Precompute the stability tables and the planner's gait table of one object into the
    table cache (``$MICROMANIP_CACHE``); what is there already is only read.

    :param spec: a built-in object name or a vertex/DXF file.
    :param n_samples: contour samples (default: the object's).
    :param progress: a progress bar while the tables are computed.
    """
    from micromanip_env import HandModel, HandParams, PlanarObject
    from micromanip_env.tables import cache_path

    from .rotations import StableRotationPlanner

    obj = PlanarObject.from_spec(spec)
    l = obj.default_samples if n_samples is None else n_samples
    cached = cache_path(obj, HandParams(), l).exists()
    t0 = time.perf_counter()
    model = HandModel(obj, n_samples=l, progress=progress)
    tables_seconds = time.perf_counter() - t0
    planner = StableRotationPlanner(model)
    gait_seconds = planner.prepare()
    return ObjectWarmUp(obj.name, model.n_samples, tables_seconds, cached, gait_seconds, planner.gait.from_cache)


def warm_up(
    objects: Sequence[str] = (), n_samples: int | None = None, *, progress: bool = True, verbose: bool = True,
) -> dict[str, Any]:
    """Compile (or load) every kernel group, then precompute the tables of ``objects``.

    :param objects: built-in names or object files.
    :param n_samples: contour samples of every object (default: each object's own).
    :param progress: progress bars.
    :param verbose: print a line per group and per object (standard output), and say on standard
        error that kernels are being compiled.
    :returns: ``{"kernels": KernelReport, "groups": {name: (seconds, compiled)},
        "objects": [ObjectWarmUp, …], "seconds": total}``.
    """
    t0 = time.perf_counter()
    out: TextIO | None = sys.stdout if verbose else None
    groups: dict[str, tuple[float, bool]] = {}

    def said(group: KernelGroup, seconds: float, compiled: bool) -> None:
        groups[group.name] = (seconds, compiled)
        if out is not None:
            print(f"kernels {group.name:<9} {'compiled' if compiled else 'loaded':>8} {seconds:6.2f} s", file=out)

    report = ensure_compiled(ALL_GROUPS, progress=progress, force=True, on_group=said,
                             announce=verbose)
    done = []
    if objects:
        from tqdm.auto import tqdm

        for spec in tqdm(objects, desc="tables", unit="object", disable=not progress, leave=False):
            row = warm_up_object(spec, n_samples, progress=progress)
            done.append(row)
            if out is not None:
                print(f"object {row.name} (l = {row.n_samples}): stability tables {row.tables_seconds:.2f} s "
                      f"({'read' if row.tables_from_cache else 'computed'}), graph + gait table "
                      f"{row.gait_seconds:.2f} s ({'read' if row.gait_from_cache else 'computed'})", file=out)
    seconds = time.perf_counter() - t0
    if out is not None:
        from micromanip_env.tables import cache_dir

        where = f"; tables in {cache_dir()}" if objects else ""
        print(f"warm-up done in {seconds:.1f} s ({report.describe()}{where})", file=out)
    return {"kernels": report, "groups": groups, "objects": done, "seconds": seconds}


def _warm_up_command(args: argparse.Namespace) -> int:
    warm_up(args.objects, args.samples, progress=not args.no_progress)
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``warm-up`` to the ``micromanip`` command line."""
    p = commands.add_parser(
        "warm-up", help="compile every numba kernel now (once per machine) and precompute object tables",
        description="Compile every numba kernel into numba's cache (once per machine, or after an "
                    "upgrade) and, with --objects, compute their stability tables and the planner's "
                    "gait tables into the table cache, so that later commands start warm.",
    )
    p.add_argument("--objects", nargs="*", default=[], metavar="OBJECT",
                   help="built-in names or vertex/DXF files whose tables to precompute (default: none)")
    p.add_argument("--samples", type=int, default=None, help="contour samples (default: each object's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(handler=_warm_up_command)
