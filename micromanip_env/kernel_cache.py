"""Whether the numba kernels are compiled on this machine, and compiling them before use.

Every kernel is compiled with ``cache=True``: its first call on a machine (or after an edit of
its source file, another numba or Python version, another CPU) compiles it — about 40 s of
CPU for those of ``micromanip plan`` — and writes the machine code to numba's
cache (``$NUMBA_CACHE_DIR``, else ``__pycache__`` beside the source); later processes load it
in a fraction of a second.

The kernels that Python code calls come in :class:`KernelGroup` s, one per feature (the
model's tables, the finger paths, the env step, …; the planner adds its own,
:mod:`planner.warmup`); the kernels those call are compiled into them. For each group,
:func:`stale_groups` reads numba's cache index (nothing is loaded or compiled) and tells
whether every kernel of the group has machine code there for this numba, this CPU and this
source. :func:`ensure_compiled` then runs each group's *exercise*, a small workload on a tiny
model that calls every kernel of the group in the signatures real use calls it in: kernels
found in the cache are loaded, the others compiled. When something has to be compiled it says
so once, before the wait, and how long it took after it; a warm machine prints nothing. What
was done is remembered for the rest of the process.
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

__all__ = [
    "ENV", "ENV_GROUPS", "GRASPS", "PATHS", "TABLES", "VECTOR", "KernelGroup", "KernelReport", "cache_location",
    "dispatchers", "ensure_compiled", "exercise_model", "is_cached", "stale_groups", "with_needs",
]


@dataclass(frozen=True)
class KernelGroup:
    """The numba kernels of one feature and the workload that calls all of them.

    :param name: short name (``"tables"``, ``"search"``, …).
    :param kernels: ``"module:function"`` of each kernel that Python code calls (the kernels
        they call are compiled into them).
    :param exercise: ``"module:function"`` of a function without arguments that calls every
        kernel of the group in its signatures of real use, on a tiny model (imported when run).
    :param typical_seconds: compile time of the group on 2 cores, s (for the announcement).
    :param needs: the groups its exercise calls too (done before it).
    """

    name: str
    kernels: tuple[str, ...]
    exercise: str
    typical_seconds: float
    needs: tuple[KernelGroup, ...] = ()

    def run_exercise(self) -> None:
        module, _, function = self.exercise.partition(":")
        getattr(importlib.import_module(module), function)()


@dataclass(frozen=True)
class KernelReport:
    """What :func:`ensure_compiled` did for some groups in this process.

    :param groups: names of the groups, in order.
    :param seconds: time spent compiling or loading them (exercises included), s.
    :param compiled: names of the groups that had kernels to compile (empty: all loaded from
        numba's cache).
    :param kernels_compiled: kernel signatures compiled (not found in numba's cache).
    """

    groups: tuple[str, ...]
    seconds: float
    compiled: tuple[str, ...] = ()
    kernels_compiled: int = 0

    def describe(self) -> str:
        """``"kernels loaded 0.41 s"`` or ``"kernels compiled 23.4 s"``."""
        verb = "compiled" if self.compiled else "loaded"
        return f"kernels {verb} {self.seconds:.2f} s"


@dataclass
class _Done:
    seconds: float
    compiled: bool
    kernels_compiled: int


_DONE: dict[str, _Done] = {}  #: groups compiled or loaded in this process


def dispatchers(group: KernelGroup) -> dict[str, Any]:
    """``{"module:function": dispatcher}`` of the group's kernels (empty when
    ``NUMBA_DISABLE_JIT`` turns kernels into plain functions)."""
    from numba.core.registry import CPUDispatcher

    out: dict[str, Any] = {}
    for name in group.kernels:
        module, _, function = name.partition(":")
        value = getattr(importlib.import_module(module), function)
        if isinstance(value, CPUDispatcher):
            out[name] = value
    return out


def is_cached(dispatcher: Any) -> bool | None:
    """Whether numba's cache holds machine code of ``dispatcher`` for this source, numba version
    and CPU (``None`` when that cannot be told: caching off or a numba without these internals).

    Reads the kernel's cache index only: its stamp (the source file's time and size), numba's
    version, then an entry (of any signature) with this CPU's codegen key and the function's
    bytecode hash: the checks numba makes before it loads a cached kernel.
    """
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None:  # numba's NullCache: caching is off
        return None
    try:
        index = cache_file._load_index()
        if not index:
            return False
        wanted = cache._index_key(None, dispatcher.targetctx.codegen())[1:]
        return any(tuple(key[1:]) == wanted for key in index)
    except Exception:  # numba internals moved: say "cannot tell", never fail
        return None


def _cached_kernels(group: KernelGroup) -> tuple[int, int, int]:
    """``(cached, not cached, unknown)`` counts of the group's kernels."""
    states = [is_cached(d) for d in dispatchers(group).values()]
    return states.count(True), states.count(False), states.count(None)


def stale_groups(groups: Iterable[KernelGroup]) -> list[KernelGroup]:
    """The groups with at least one kernel that numba's cache lacks (they will compile)."""
    return [g for g in groups if _cached_kernels(g)[1] > 0]


def cache_location(groups: Iterable[KernelGroup]) -> str:
    """Where numba caches the kernels of ``groups``: their folder, or the folder common to theirs."""
    places: dict[str, None] = {}
    for g in groups:
        for d in dispatchers(g).values():
            cache = getattr(d, "_cache", None)
            path = getattr(cache, "cache_path", None)
            if path:
                places[str(path)] = None
    if not places:
        return "nowhere (numba's cache is off)"
    return os.path.commonpath(list(places)) if len(places) > 1 else next(iter(places))


def with_needs(groups: Iterable[KernelGroup]) -> list[KernelGroup]:
    """``groups`` and the groups they need, each after its needs, without repeats."""
    out: list[KernelGroup] = []

    def add(group: KernelGroup) -> None:
        for need in group.needs:
            add(need)
        if group not in out:
            out.append(group)

    for g in groups:
        add(g)
    return out


def _misses(groups: Sequence[KernelGroup]) -> int:
    return sum(sum(d.stats.cache_misses.values()) for g in groups for d in dispatchers(g).values())


def ensure_compiled(
    groups: Sequence[KernelGroup], *, load: Iterable[KernelGroup] | None = None, announce: TextIO | bool = True,
    progress: bool = True, force: bool = False, on_group: Callable[[KernelGroup, float, bool], None] | None = None,
) -> KernelReport:
    """Compile the kernels of ``groups`` that numba's cache lacks, by running the exercises of
    the groups with such kernels (and of the groups they need), and load the kernels of the
    ``load`` groups by running theirs, so that they are in memory before a timed section.

    An exercise runs once per process: a group done before is not run again.

    :param groups: the kernel groups a command will call (the groups they need are added).
    :param load: groups to load when cached (default: all of ``groups`` and their needs; ``()``:
        none, cached kernels then load when first called).
    :param announce: say, once and before the wait, that kernels are being compiled and then how
        long it took: on standard error (``True``), on this stream, or not at all (``False``).
        Nothing is said when all are cached.
    :param progress: a progress bar over the groups while compiling.
    :param force: run the exercises of all ``groups`` and their needs, done before or cached.
    :param on_group: called with each group, its seconds and whether it compiled, as it ends.
    :returns: the :class:`KernelReport` of ``groups`` and their needs (the times of this
        process's first run of each; ``0`` for those cached and not loaded).
    """
    for g in groups:
        if not isinstance(g, KernelGroup):
            raise TypeError(f"groups must be KernelGroup records, got {type(g).__name__}")
    groups = with_needs(groups)
    loaded = {g.name for g in (groups if load is None or force else load)}
    stream: TextIO | None = sys.stderr if announce is True else (announce or None)
    todo = [g for g in groups if force or g.name not in _DONE]
    stale = stale_groups(todo)
    run = [g for g in todo if g in stale or g.name in loaded]
    if stale and stream is not None:
        estimate = sum(g.typical_seconds for g in stale)
        print(f"compiling numba kernels ({', '.join(g.name for g in stale)}; once per machine, "
              f"~{estimate:.0f} s on 2 cores)…", file=stream, flush=True)
    if run:
        from tqdm.auto import tqdm

        t_all = time.perf_counter()
        with tqdm(run, desc="compiling kernels", unit="group", disable=not (progress and stale),
                  leave=False, file=stream or sys.stderr) as bar:
            for g in bar:
                bar.set_postfix_str(g.name)
                before = _misses([g])
                t0 = time.perf_counter()
                g.run_exercise()
                seconds = time.perf_counter() - t0
                compiled = _misses([g]) - before
                _DONE[g.name] = _Done(seconds, compiled > 0 or g in stale, compiled)
                if on_group is not None:
                    on_group(g, seconds, _DONE[g.name].compiled)
        total = time.perf_counter() - t_all
        newly = [g for g in run if _DONE[g.name].compiled]
        if newly and stream is not None:
            n = sum(_DONE[g.name].kernels_compiled for g in newly)
            print(f"numba kernels compiled in {total:.1f} s ({n} kernels, cached in "
                  f"{cache_location(newly)}; later runs load them)", file=stream, flush=True)
    done = [_DONE.get(g.name, _Done(0.0, False, 0)) for g in groups]
    return KernelReport(
        tuple(g.name for g in groups), sum(d.seconds for d in done),
        tuple(g.name for g, d in zip(groups, done, strict=True) if d.compiled),
        sum(d.kernels_compiled for d in done),
    )


# -- the env package's groups and their exercises ---------------------------------------------
#: The exercises' model: small enough that the workload itself takes milliseconds.
EXERCISE_OBJECT = "square120"
EXERCISE_SAMPLES = 12


def exercise_model():
    """The tiny model of the exercises (its tables, a few kB, kept in the table cache so that
    loading the search kernels on a warm machine does not load the table kernels too)."""
    from .hand import HandModel

    return HandModel(EXERCISE_OBJECT, n_samples=EXERCISE_SAMPLES, progress=False)


def _exercise_tables() -> None:
    """Wrench triangles and the stability-table kernels."""
    from .geometry import PlanarObject
    from .params import HandParams
    from .tables import compute_tables

    compute_tables(PlanarObject.builtin(EXERCISE_OBJECT), HandParams(), EXERCISE_SAMPLES, progress=False)


def _exercise_grasps() -> None:
    """Grasp predicates: ε-quality of one grasp or many, wrench-set membership."""
    import numpy as np

    from . import _kernels, contact

    model = exercise_model()
    model.grasp_quality((0, 4, 8))
    tri = model.triangles[[0, 4, 8]]
    contact.grasp_quality(tri)
    contact.resists(tri, np.zeros(3))
    _kernels.batch_quality(model.triangles, np.array([[0, 4, 8], [1, 7, -1]], dtype=np.int64))


def _exercise_paths() -> None:
    """Finger path kernels: the attach-cost tables of the lattice rules, a path and a detour
    around a finger that blocks it."""
    import numpy as np

    from .lattice import LatticeRules

    rules = LatticeRules(exercise_model(), detours=True)
    path, _ = rules.paths.path(rules.home[0], rules.park_points[0], False)
    rules.paths.path(rules.home[0], rules.park_points[0], False, path[len(path) // 2][None])  # blocked
    l, n = rules.n_samples, len(rules.places)
    for resting in (False, True):  # the block tables, and one attach priced around two fingers
        blocked = next(((j, q) for j in range(l) for q in range(n) if rules.attach_blocked(resting, l, j, q, q)), None)
        if blocked is not None:
            rules.exact_attach_cost(resting, l, blocked[0], blocked[1], (blocked[1] + 1) % n)
            rules.attach_possible(resting, l, blocked[0], blocked[1], (blocked[1] + 2) % n)
    state = rules.initial_state()
    rules.attach_mask(state, 0)  # the masks and the costs of many samples in one call
    rules.attach_costs(state, 0, np.flatnonzero(rules.attach_mask(state, 0)))


def _exercise_env() -> None:
    """Env step kernels, with the attach paths around the other fingers and without: reset, a
    few masked steps, a success left undecided, compute_reward, a pickled copy (refreshed from
    its arrays)."""
    import pickle

    import numpy as np

    from .envs import _env_kernels
    from .envs.micro_hand import MicroHandEnv

    for detours in (True, False):
        env = MicroHandEnv(object=EXERCISE_OBJECT, n_samples=EXERCISE_SAMPLES, detours=detours)
        obs, info = env.reset(seed=0)
        for _ in range(4):
            feasible = np.flatnonzero(info["action_mask"])
            if not len(feasible):
                break
            obs, _, terminated, truncated, info = env.step(int(feasible[0]))
            if terminated or truncated:
                obs, info = env.reset(seed=1)
        env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        _env_kernels.settle(env._rules, env._step, False, env._outcome, env._fs)
        pickle.loads(pickle.dumps(env)).close()
        env.close()


def _exercise_vector() -> None:
    """Batched env kernels, with the attach paths around the other fingers (rows stepped in
    turn) and without (in parallel): reset, masked steps, pending successes."""
    import numpy as np

    from .envs.vector import MicroHandVectorEnv, sample_masked_actions

    for detours in (True, False):
        venv = MicroHandVectorEnv(num_envs=2, object=EXERCISE_OBJECT, n_samples=EXERCISE_SAMPLES, detours=detours)
        rng = np.random.default_rng(0)
        _, info = venv.reset(seed=0)
        for _ in range(3):
            actions = sample_masked_actions(info["action_mask"], rng)
            _, _, _, _, info = venv.step(np.maximum(actions, 0))
        venv._finish_pending(np.flatnonzero(np.zeros(2, dtype=bool)))
        venv.close()


def _kernels_of(module: str, *functions: str) -> tuple[str, ...]:
    return tuple(f"{module}:{f}" for f in functions)


#: The env package's kernel groups (the planner's: :data:`planner.warmup.PLANNER_GROUPS`).
TABLES = KernelGroup("tables", _kernels_of("micromanip_env._kernels", "wrench_triangles", "pair_tables",
                                           "triple_tables", "detach_table", "pickup_tables"),
                     f"{__name__}:_exercise_tables", 12.0)
GRASPS = KernelGroup("grasps", _kernels_of("micromanip_env._kernels", "quality_ids", "grasp_quality", "contains",
                                           "batch_quality"),
                     f"{__name__}:_exercise_grasps", 5.0, (TABLES,))
PATHS = KernelGroup("paths", _kernels_of("micromanip_env._path_kernels", "visibility_weights", "path_table",
                                          "tangent_adjacency", "finger_path", "path_blocks", "price_attach",
                                          "place_runs", "attach_possible", "attach_possible_many", "price_many"),
                    f"{__name__}:_exercise_paths", 4.0, (TABLES,))
ENV = KernelGroup("env", _kernels_of("micromanip_env.envs._step_kernels", "refresh")
                  + _kernels_of("micromanip_env.envs._env_kernels", "step_quiet", "restart", "settle")
                  + _kernels_of("micromanip_env.envs._rules", "rewards"),
                  f"{__name__}:_exercise_env", 3.0, (TABLES, PATHS))
VECTOR = KernelGroup("vector", _kernels_of("micromanip_env.envs._vector_kernels", "step_batch", "step_batch_serial",
                                           "reset_rows", "finish_rows", "sample_masked"),
                     f"{__name__}:_exercise_vector", 9.0, (ENV,))
ENV_GROUPS = (TABLES, GRASPS, PATHS, ENV, VECTOR)
