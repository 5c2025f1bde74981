"""The first run on a new machine: numba's cache told apart, kernels compiled ahead and said
once, the warm-up command, the plan's statistics, and one-line errors for missing extras."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.cli import main
from micromanip_env.envs.micro_hand import MicroHandEnv
from micromanip_env.extras import EXTRA_OF_MODULE, missing_extra, missing_extra_message
from micromanip_env.kernel_cache import KernelReport, ensure_compiled, with_needs
from planner.warmup import ALL_GROUPS, PLAN_KERNELS, kernel_groups, search_summary

from repo_paths import REPO

_DEMO_KERNELS = '''
import numba
import numpy as np

@numba.njit(cache=True)
def _inner(x):
    return 2.0 * x

@numba.njit(cache=True)
def twice(a):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = _inner(a[i])
    return out

@numba.njit(cache=True)
def total(a):
    return a.sum()

def exercise():
    a = np.arange(3.0)
    twice(a)
    total(a)
'''

_DEMO_RUN = '''
import io, json
from micromanip_env.kernel_cache import KernelGroup, ensure_compiled, stale_groups
group = KernelGroup("demo", ("demo_kernels:twice", "demo_kernels:total"), "demo_kernels:exercise", 1.0)
import demo_kernels
stale = [g.name for g in stale_groups([group])]
said = io.StringIO()
ensure_compiled([group], load=(), announce=said, progress=False)  # compiles only if stale
in_memory = len(demo_kernels.twice.signatures)
report = ensure_compiled([group], announce=said, progress=False)  # loads
again = ensure_compiled([group], announce=said, progress=False)
print(json.dumps({"stale_before": stale, "stale_after": [g.name for g in stale_groups([group])],
                  "said": said.getvalue(), "compiled": report.compiled, "kernels": report.kernels_compiled,
                  "rerun": again != report, "lazy_in_memory": in_memory,
                  "loaded": len(demo_kernels.twice.signatures)}))
'''


def _demo_run(src: Path, cache: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": os.pathsep.join([str(src), str(REPO)])}
    out = subprocess.run([sys.executable, "-c", _DEMO_RUN], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_new_machine_is_told_once_and_a_warm_one_not_at_all(tmp_path):
    """An empty numba cache: the group is stale, compiling is said before and after; the next
    process finds it cached and says nothing; an edit of the kernel file or another empty cache
    folder makes it compile again."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "demo_kernels.py").write_text(_DEMO_KERNELS)
    cache = tmp_path / "numba-cache"
    first = _demo_run(src, cache)
    assert first["stale_before"] == ["demo"] and first["stale_after"] == []
    lines = first["said"].splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("compiling numba kernels (demo; once per machine, ~1 s on 2 cores)")
    assert lines[1].startswith("numba kernels compiled in ") and f"(2 kernels, cached in {cache}" in lines[1]
    assert first["compiled"] == ["demo"] and first["kernels"] == 2 and not first["rerun"]
    assert first["lazy_in_memory"] == 1  # the exercise ran the kernels in this process
    second = _demo_run(src, cache)
    assert second["stale_before"] == [] and second["said"] == "" and second["compiled"] == []
    assert second["kernels"] == 0
    # cached and not asked to load: nothing runs; asked: the exercise loads the kernels
    assert second["lazy_in_memory"] == 0
    assert second["loaded"] == 1
    (src / "demo_kernels.py").write_text(_DEMO_KERNELS + "\n# edited\n")  # a new source stamp
    edited = _demo_run(src, cache)
    assert edited["stale_before"] == ["demo"] and edited["said"].startswith("compiling numba kernels")
    elsewhere = _demo_run(src, tmp_path / "another-cache")
    assert elsewhere["stale_before"] == ["demo"] and elsewhere["kernels"] == 2


_SIGNATURES = '''
import json, math, sys
import numpy as np
from numba.core.registry import CPUDispatcher
from micromanip_env.kernel_cache import dispatchers, ensure_compiled
from planner.warmup import ALL_GROUPS
MODULES = ["micromanip_env._kernels", "micromanip_env._path_kernels", "micromanip_env.envs._step_kernels",
           "micromanip_env.envs._env_kernels", "micromanip_env.envs._rules", "micromanip_env.envs._vector_kernels",
           "planner._kernels", "planner._search_kernels"]
ensure_compiled(ALL_GROUPS, announce=False, progress=False)
unused = [k for g in ALL_GROUPS for k, d in dispatchers(g).items() if not d.signatures]
import importlib
kernels = {f"{m}:{k}": v for m in MODULES for k, v in vars(importlib.import_module(m)).items()
           if isinstance(v, CPUDispatcher)}
before = {k: set(map(str, d.signatures)) for k, d in kernels.items()}
# real use: another object and sample count, cached tables, the envs, predicates
import gymnasium as gym
from micromanip_env import HandModel, PlanarObject, HandParams, contact
from micromanip_env.tables import compute_tables
from micromanip_env.envs.registration import register_envs
from micromanip_env.envs.vector import sample_masked_actions
from planner import StableRotationPlanner
compute_tables(PlanarObject.builtin("b"), HandParams(), 30, progress=False)
model = HandModel("b", progress=False)
planner = StableRotationPlanner(model)
planner.prepare(warm_up=(math.radians(229), -math.radians(229)))
planner.plan(math.radians(229)); planner.plan(3 * math.pi)
model.grasp_quality((0, 20, 40)); contact.grasp_quality(model.triangles[[0, 20, 40]])
contact.resists(model.triangles[[0, 20, 40]], np.zeros(3))
register_envs()
env = gym.make("MicroHand-v0", object="b")
obs, info = env.reset(seed=0)
for _ in range(20):
    obs, r, term, trunc, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
    if term or trunc:
        obs, info = env.reset()
venv = gym.make_vec("MicroHand-v0", num_envs=3, vectorization_mode="vector_entry_point", object="b")
obs, info = venv.reset(seed=0)
rng = np.random.default_rng(0)
for _ in range(20):
    obs, r, term, trunc, info = venv.step(np.maximum(sample_masked_actions(info["action_mask"], rng), 0))
new = {k: sorted(set(map(str, d.signatures)) - before[k]) for k, d in kernels.items()}
print(json.dumps({"unused": unused, "new": {k: v for k, v in new.items() if v}, "compared": len(kernels)}))
'''


def test_the_exercises_compile_every_signature_of_real_use():
    """After the exercises (a fresh process), real use on object b — other sample counts, both
    planner, the env and the batched env — compiles nothing more, and every kernel of
    every group was called by its exercise."""
    out = subprocess.run([sys.executable, "-c", _SIGNATURES], capture_output=True, text=True, timeout=900,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["unused"] == []
    assert result["new"] == {}
    assert result["compared"] >= 50


def test_groups_come_after_what_they_need():
    order = [g.name for g in with_needs(kernel_groups("search"))]
    assert order == ["tables", "paths", "gait", "search"]
    assert [g.name for g in with_needs(ALL_GROUPS)] == [g.name for g in ALL_GROUPS]
    assert {g.name for g in PLAN_KERNELS} == {"tables", "paths", "gait", "search"}
    with pytest.raises(ValueError, match=r"unknown kernel group\(s\) \['nope'\]; known: \["):
        kernel_groups("nope")
    with pytest.raises(TypeError, match="groups must be KernelGroup records, got str"):
        ensure_compiled(["tables"])  # type: ignore[list-item]


def test_a_report_remembers_the_first_run_of_the_process():
    first = ensure_compiled(PLAN_KERNELS, announce=False, progress=False)
    again = ensure_compiled(PLAN_KERNELS, announce=False, progress=False)
    assert again == first and first.groups == ("tables", "paths", "gait", "search")
    assert first.describe().startswith("kernels ") and first.describe().endswith(" s")
    assert KernelReport(("a",), 23.4, ("a",), 5).describe() == "kernels compiled 23.40 s"
    assert KernelReport(("a",), 0.41).describe() == "kernels loaded 0.41 s"


def test_search_summary_keeps_the_query_apart():
    kernels = KernelReport(("search",), 0.4)
    line = search_summary({"expansions": 12, "nodes": 30, "edges": 40, "seconds": 3.1e-4, "graph_seconds": 0.5,
                           "gait_seconds": 0.25}, 0.08, kernels)
    assert line == ("search: 12 expansions, 30 nodes, 40 edges, 0.31 ms (query); model tables 0.08 s, "
                    "graph 0.50 s, gait table 0.25 s, kernels loaded 0.40 s")
    no_graph = search_summary({"expansions": 1, "nodes": 2, "edges": 3, "seconds": 0.002}, 1.5, kernels)
    assert no_graph.endswith("2.00 ms (query); model tables 1.50 s, kernels loaded 0.40 s")
    first = search_summary({"expansions": 3, "nodes": 4, "edges": 5, "seconds": 0.2, "resting_expansions": 3383},
                           0.04, kernels)
    assert "200.00 ms (query, incl. 3383 resting-tree expansions); model tables 0.04 s" in first


def test_plan_prints_the_query_apart_from_tables_and_kernels(capsys):
    assert main(["plan", "--object", "b", "--rotate", "229"]) == 0
    out = capsys.readouterr().out.splitlines()
    line = next(x for x in out if x.startswith("search: "))
    match = re.fullmatch(r"search: \d+ expansions, \d+ nodes, \d+ edges, ([0-9.]+) ms \(query[^)]*\); "
                         r"model tables [0-9.]+ s, graph [0-9.]+ s, gait table [0-9.]+ s, "
                         r"kernels (loaded|compiled) [0-9.]+ s", line)
    assert match, line
    assert 0 < float(match.group(1)) < math.inf


def test_warm_up_command_fills_the_table_cache(capsys):
    from micromanip_env.tables import cache_dir

    assert main(["warm-up", "--objects", "square120", "--samples", "24", "--no-progress"]) == 0
    out = capsys.readouterr().out.splitlines()
    groups = [x.split()[1] for x in out if x.startswith("kernels ")]
    assert groups == [g.name for g in ALL_GROUPS]
    (row,) = [x for x in out if x.startswith("object square120 (l = 24)")]
    assert out[-1].startswith("warm-up done in ")
    files = sorted(p.name for p in cache_dir().glob("square120-l24-*.npz"))
    assert len(files) == 2 and any("-gait" in f for f in files), files
    assert main(["warm-up", "--objects", "square120", "--samples", "24", "--no-progress"]) == 0
    again = capsys.readouterr().out
    assert "stability tables" in again and "(read), graph + gait table" in again and again.count("(read)") == 2
    assert "(computed)" in row


def test_warm_up_rejects_unknown_objects(capsys):
    assert main(["warm-up", "--objects", "zzz", "--no-progress"]) == 2
    assert "unknown object 'zzz'" in capsys.readouterr().err


# -- missing extras ------------------------------------------------------------------------------
def test_missing_extra_sees_through_the_wrapping():
    def raised(make):
        try:
            make()
        except BaseException as exc:
            return exc
        raise AssertionError("nothing raised")

    def plain():
        raise ModuleNotFoundError("No module named 'pygame'", name="pygame")

    def from_none():
        try:
            plain()
        except ImportError:
            raise ImportError("figures need it") from None

    def gym_style():
        try:
            raise ModuleNotFoundError("No module named 'matplotlib'", name="matplotlib")
        except ImportError as exc:
            raise gym.error.DependencyNotInstalled("install it") from exc

    def broken():
        raise ModuleNotFoundError("No module named 'torch._C'", name="torch._C")  # torch is installed

    def other():
        raise ModuleNotFoundError("No module named 'zzz'", name="zzz")

    found = [missing_extra(raised(f)) for f in (plain, from_none, gym_style, broken, other)]
    assert found == ["pygame", "pygame", "matplotlib", None, None]
    assert missing_extra(ValueError("x")) is None
    for module, extra in EXTRA_OF_MODULE.items():
        assert f"needs the '{extra}' extra (" in missing_extra_message(module)
        assert missing_extra_message(module).endswith(f"pip install 'microhand[{extra}]'")
    with pytest.raises(ValueError, match="module 'numpy' belongs to no extra"):
        missing_extra_message("numpy")


_WRAPPERS = {
    "cause": lambda inner: _chained(ImportError("needs it"), cause=inner),
    "from None": lambda inner: _chained(ImportError("needs it"), context=inner, suppress=True),
    "gymnasium": lambda inner: _chained(gym.error.DependencyNotInstalled("install it"), cause=inner),
    "runtime": lambda inner: _chained(RuntimeError("worker failed"), context=inner),
}


def _chained(exc: BaseException, cause=None, context=None, suppress=False) -> BaseException:
    exc.__cause__, exc.__context__, exc.__suppress_context__ = cause, context or cause, suppress
    return exc


@given(module=st.sampled_from(sorted(EXTRA_OF_MODULE)), wrappers=st.lists(st.sampled_from(sorted(_WRAPPERS)),
                                                                        max_size=4))
def test_missing_extra_is_found_under_any_wrapping(module, wrappers):
    exc: BaseException = ModuleNotFoundError(f"No module named {module!r}", name=module)
    for kind in wrappers:
        exc = _WRAPPERS[kind](exc)
    assert missing_extra(exc) == module


def test_env_render_mode_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    env = MicroHandEnv(object="b", render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(gym.error.DependencyNotInstalled) as info:
        env.render()
    assert str(info.value) == ("rendering MicroHand needs the 'render' extra (pygame is not installed): "
                               "pip install 'microhand[render]'")


_BLOCKED = textwrap.dedent('''
    import sys
    for name in sys.argv.pop(1).split(","):
        sys.modules[name] = None  # as if not installed
    from agents.cli import main
    raise SystemExit(main())
''')


@pytest.mark.parametrize(
    ("blocked", "args", "extra", "shown"),
    [
        ("pygame", ["render", "--object", "b", "--rotate", "30", "--out", "{tmp}/plan.gif"], "render", "pygame"),
        ("imageio", ["render", "--object", "b", "--rotate", "30", "--out", "{tmp}/plan.gif"], "render", "imageio"),
        ("matplotlib", ["plan", "--object", "b", "--rotate", "30", "--out", "{tmp}/plan.png"], "plot", "matplotlib"),
        ("ezdxf", ["plan", "--object", "{tmp}/part.dxf", "--rotate", "30"], "cad", "ezdxf"),
        ("torch", ["train", str(REPO / "configs" / "agents" / "bc.yml"), "--timesteps", "8", "--out", "{tmp}/run"],
         "agents", "torch"),
        ("ray", ["train-rllib", str(REPO / "configs" / "agents" / "rllib_ppo.yaml"), "--timesteps", "10"],
         "ray", "ray"),
    ],
)
def test_a_missing_extra_is_one_line(tmp_path, blocked, args, extra, shown):
    (tmp_path / "part.dxf").write_text("0\nEOF\n")
    args = [a.format(tmp=tmp_path) for a in args]
    out = subprocess.run([sys.executable, "-c", _BLOCKED, blocked, *args], capture_output=True, text=True,
                         timeout=600, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 2, out.stderr
    # a cold numba cache adds its two compile lines, cold tables a progress bar; nothing else
    lines = [x for x in out.stderr.splitlines()
             if x.strip() and "numba kernels" not in x and not re.search(r"\d+/\d+ \[", x)]
    assert lines == [f"micromanip {args[0]}: error: needs the '{extra}' extra ({shown} is not installed): "
                     f"pip install 'microhand[{extra}]'"]


@pytest.mark.slow
def test_plan_on_a_new_machine_says_it_compiles_once(tmp_path):
    """``micromanip plan`` on an empty numba cache announces the compile; the second run is silent."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
           "MICROMANIP_CACHE": str(tmp_path / "tables")}
    command = [sys.executable, "-m", "agents.cli", "plan", "--object", "b", "--rotate", "229"]
    runs = [subprocess.run(command, env=env, capture_output=True, text=True, timeout=1200) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[0].stderr
    first, second = (r.stderr for r in runs)
    assert first.count("compiling numba kernels (tables, paths, gait, search; once per machine") == 1
    assert first.count("numba kernels compiled in ") == 1
    assert "numba kernels" not in second
    assert "kernels compiled" in runs[0].stdout and "kernels loaded" in runs[1].stdout


def test_docstring_examples():
    import doctest

    from micromanip_env import extras
    from planner import warmup

    results = [doctest.testmod(m, optionflags=doctest.ELLIPSIS) for m in (extras, warmup)]
    assert [r.failed for r in results] == [0, 0] and all(r.attempted >= 1 for r in results)
