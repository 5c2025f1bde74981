"""``micromanip bench env``: steps per second beside ``CartPole-v1``, reset time, memory.

Both environments are built with ``gym.make`` (default wrappers) and driven by the same cheap
random chooser (Python's ``random``), MicroHand over the feasible actions of
``info["action_mask"]``, so the figures compare the environments, not the samplers.

``micromanip bench env --vector`` times the batched env (``vectorization_mode=
"vector_entry_point"``) beside ``SyncVectorEnv`` and ``AsyncVectorEnv`` over the same number of
``MicroHand-v0`` copies, every one driven by the same batched chooser
(:func:`~micromanip_env.envs.vector.sample_masked_actions` on ``infos["action_mask"]``, one
numpy call and one compiled pass per step).
"""

from __future__ import annotations

import json
import os
import random
import statistics
import subprocess
import sys
import time
from typing import Any

__all__ = ["bench_env", "bench_vector", "format_vector", "memory_of_env", "reset_time", "steps_per_second",
           "vector_steps_per_second"]


def steps_per_second(env_id: str, n_steps: int, seed: int = 0, masked: bool = True, **kwargs: Any) -> dict[str, float]:
    """Steps per second of ``gym.make(env_id, **kwargs)`` under random (masked) actions,
    resets included: ``loop`` times the whole loop (choosing the action too) by the wall
    clock, ``loop_cpu`` by this process's CPU time (robust to other load on a shared
    machine), ``step_only`` (CPU time) replays the same actions from the same seed timing only
    ``step`` and ``reset``.

    :param env_id: a registered id.
    :param n_steps: steps to time.
    :param seed: seed of the reset and of the action chooser.
    :param masked: choose among ``info["action_mask"]``'s feasible actions.
    """
    import gymnasium as gym

    env = gym.make(env_id, **kwargs)
    chooser = random.Random(seed)
    n_actions = int(env.action_space.n)
    actions: list[int] = []
    _, info = env.reset(seed=seed)
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(n_steps):
        if masked:  # uniform over the feasible actions (ndarray.nonzero: the cheapest call)
            legal = info["action_mask"].nonzero()[0]
            action = legal.item(int(chooser.random() * legal.size))
        else:
            action = int(chooser.random() * n_actions)
        _, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        if terminated or truncated:
            _, info = env.reset()
            actions.append(-1)
    loop = n_steps / (time.perf_counter() - start)
    loop_cpu = n_steps / (time.process_time() - start_cpu)
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    start_cpu = time.process_time()
    for action in actions:
        if action < 0:
            reset()
        else:
            step(action)
    step_only = n_steps / (time.process_time() - start_cpu)
    env.close()
    return {"loop": loop, "loop_cpu": loop_cpu, "step_only": step_only}


def reset_time(env_id: str, n_resets: int = 2000, **kwargs: Any) -> dict[str, float]:
    """Seconds of ``gym.make`` with the model already in the process, and of ``reset()``."""
    import gymnasium as gym

    gym.make(env_id, **kwargs).close()  # the shared model and kernels are warm from here on
    start = time.perf_counter()
    env = gym.make(env_id, **kwargs)
    make_s = time.perf_counter() - start
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(n_resets):
        env.reset()
    reset_s = (time.perf_counter() - start) / n_resets
    start = time.perf_counter()
    for i in range(n_resets):
        env.reset(seed=i)
    seeded_s = (time.perf_counter() - start) / n_resets
    env.close()
    return {"make_warm_s": make_s, "reset_s": reset_s, "reset_seeded_s": seeded_s}


_MEMORY_SCRIPT = """
import json, sys, time
import gymnasium as gym
import micromanip_env

def rss():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0

gym.make("MicroHand-v0", object="square120").reset(seed=0)  # kernels compiled or loaded
before = rss()
t0 = time.perf_counter()
env = gym.make("MicroHand-v0", object=sys.argv[1])
env.reset(seed=0)
make_s = time.perf_counter() - t0
after = rss()
u = env.unwrapped
tables = sum(getattr(u.model.tables, n).nbytes for n in vars(u.model.tables) if n != "key")
print(json.dumps({"rss_bytes": after - before, "tables_bytes": tables,
                  "engine_bytes": u._engine.nbytes(), "make_cold_process_s": make_s}))
"""


def memory_of_env(name: str) -> dict[str, float]:
    """Memory of one env of object ``name`` in a fresh process (tables from the disk cache):
    resident-set growth, bytes of the stability tables and of the kernel arrays, and the
    time of that first ``gym.make``."""
    out = subprocess.run(
        [sys.executable, "-c", _MEMORY_SCRIPT, name], check=True, capture_output=True, text=True,
        env=dict(os.environ),
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_env(objects: tuple[str, ...] = ("a", "b", "c"), n_steps: int = 100_000, repeats: int = 3,
              seed: int = 0, memory: bool = True) -> dict[str, Any]:
    """Every figure of ``micromanip bench env``; steps/s are medians of ``repeats`` runs, the
    MicroHand and CartPole runs alternating."""
    import gymnasium as gym

    import micromanip_env  # noqa: F401 - registers the ids

    for name in objects:  # tables and kernels warm before timing
        gym.make("MicroHand-v0", object=name).reset(seed=0)
    rows: dict[str, Any] = {"cores": os.cpu_count(), "n_steps": n_steps, "repeats": repeats, "objects": {}}
    cartpole: list[dict[str, float]] = []
    for name in objects:
        micro: list[dict[str, float]] = []
        for r in range(repeats):
            micro.append(steps_per_second("MicroHand-v0", n_steps, seed + r, object=name))
            cartpole.append(steps_per_second("CartPole-v1", n_steps, seed + r, masked=False))
        row: dict[str, Any] = {
            "steps_per_s": statistics.median(m["loop"] for m in micro),
            "cpu_steps_per_s": statistics.median(m["loop_cpu"] for m in micro),
            "step_only_per_s": statistics.median(m["step_only"] for m in micro),
        }
        row.update(reset_time("MicroHand-v0", object=name))
        if memory:
            row.update(memory_of_env(name))
        rows["objects"][name] = row
    rows["cartpole_steps_per_s"] = statistics.median(c["loop"] for c in cartpole)
    rows["cartpole_cpu_steps_per_s"] = statistics.median(c["loop_cpu"] for c in cartpole)
    rows["cartpole_step_only_per_s"] = statistics.median(c["step_only"] for c in cartpole)
    return rows


def format_bench(rows: dict[str, Any]) -> str:
    """The benchmark as a plain-text table."""
    cart = rows["cartpole_steps_per_s"]
    cart_cpu = rows["cartpole_cpu_steps_per_s"]
    cart_step = rows["cartpole_step_only_per_s"]
    lines = [
        f"micromanip bench env — {rows['n_steps']} random masked steps × {rows['repeats']} "
        f"(median), {rows['cores']} cores",
        f"CartPole-v1 (gym.make): {cart:,.0f} steps/s wall, {cart_cpu:,.0f} per CPU s, "
        f"{cart_step:,.0f} step() only per CPU s",
        f"{'object':<8} {'steps/s':>9} {'×CP':>5} {'CPU st/s':>9} {'×CP':>5} {'step() only':>11} "
        f"{'×CP':>5} {'reset µs':>8} {'seeded µs':>9} {'make warm ms':>12} {'make new proc s':>15} "
        f"{'RSS MB':>7} {'tables MB':>9} {'kernel MB':>9}",
    ]
    for name, row in rows["objects"].items():
        mem = (f"{row['make_cold_process_s']:>15.2f} {row['rss_bytes'] / 2**20:>7.1f} "
               f"{row['tables_bytes'] / 2**20:>9.1f} {row['engine_bytes'] / 2**20:>9.1f}"
               if "rss_bytes" in row else f"{'-':>15} {'-':>7} {'-':>9} {'-':>9}")
        lines.append(
            f"{name:<8} {row['steps_per_s']:>9,.0f} {row['steps_per_s'] / cart:>5.2f} "
            f"{row['cpu_steps_per_s']:>9,.0f} {row['cpu_steps_per_s'] / cart_cpu:>5.2f} "
            f"{row['step_only_per_s']:>11,.0f} {row['step_only_per_s'] / cart_step:>5.2f} "
            f"{row['reset_s'] * 1e6:>8.1f} {row['reset_seeded_s'] * 1e6:>9.1f} "
            f"{row['make_warm_s'] * 1e3:>12.2f} {mem}"
        )
    lines.append("steps/s: wall clock, action choice included; CPU st/s: the same loop per CPU second; "
                 "step() only: step and reset alone per CPU second; ×CP: ratio to CartPole-v1")
    return "\n".join(lines)


def vector_steps_per_second(kind: str, num_envs: int, n_steps: int, max_seconds: float, seed: int = 0,
                            threads: int = 1, **kwargs: Any) -> dict[str, float]:
    """Environment steps per second of a vector env of ``num_envs`` ``MicroHand-v0`` copies
    under random masked actions (autoresets included).

    :param kind: ``"batched"`` (the vector entry point), ``"sync"`` or ``"async"``.
    :param num_envs: copies.
    :param n_steps: environment steps to time (``n_steps // num_envs`` vector steps, at least 5).
    :param max_seconds: stop timing after this long (at least 2 vector steps), s.
    :param seed: seed of the reset and of the chooser.
    :param threads: numba threads of the batched env.
    :return: ``steps_per_s`` (wall clock), ``cpu_steps_per_s`` (this process's CPU time; for
        ``async`` the work is in the subprocesses), ``start_s`` (make and reset), ``steps``.
    """
    import gymnasium as gym
    import numpy as np

    from .vector import sample_masked_actions

    mode = {"batched": "vector_entry_point", "sync": "sync", "async": "async"}[kind]
    extra = {"threads": threads} if kind == "batched" else {}
    start = time.perf_counter()
    envs = gym.make_vec("MicroHand-v0", num_envs=num_envs, vectorization_mode=mode, **extra, **kwargs)
    _, infos = envs.reset(seed=seed)
    start_s = time.perf_counter() - start
    rng = np.random.default_rng(seed)
    try:
        for _ in range(2):  # warm
            _, _, _, _, infos = envs.step(np.maximum(sample_masked_actions(infos["action_mask"], rng), 0))
        batches = max(5, n_steps // num_envs)
        done = 0
        start, start_cpu = time.perf_counter(), time.process_time()
        while done < batches:
            actions = sample_masked_actions(infos["action_mask"], rng)
            np.maximum(actions, 0, out=actions)  # rows without a feasible action are autoreset next
            _, _, _, _, infos = envs.step(actions)
            done += 1
            if done >= 2 and time.perf_counter() - start > max_seconds:
                break
        wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    finally:
        envs.close()
    steps = done * num_envs
    return {"steps_per_s": steps / wall, "cpu_steps_per_s": steps / max(cpu, 1e-9), "start_s": start_s,
            "steps": steps}


def bench_vector(sizes: tuple[int, ...] = (1, 16, 256, 1024), n_steps: int = 200_000, object_name: str = "b",
                 max_seconds: float = 5.0, async_max_envs: int = 256, threads: tuple[int, ...] = (1, 2),
                 seed: int = 0) -> dict[str, Any]:
    """Every figure of ``micromanip bench env --vector``: for each size, the batched env (for
    each thread count), ``SyncVectorEnv`` and ``AsyncVectorEnv`` (up to ``async_max_envs``
    processes), one measurement each, with the machine's load average before and after."""
    import gymnasium as gym
    import numba

    import micromanip_env  # noqa: F401 - registers the ids

    threads = tuple(t for t in threads if 1 <= t <= numba.config.NUMBA_NUM_THREADS) or (1,)
    gym.make("MicroHand-v0", object=object_name).reset(seed=0)  # tables and kernels warm
    vector_steps_per_second("batched", 2, 10, 1.0, object=object_name)
    rows: dict[str, Any] = {
        "cores": os.cpu_count(), "object": object_name, "n_steps": n_steps, "max_seconds": max_seconds,
        "threads": list(threads), "async_max_envs": async_max_envs, "load_before": os.getloadavg(),
        "sizes": {},
    }
    for n in sizes:
        row: dict[str, Any] = {}
        for t in threads:
            row[f"batched_{t}"] = vector_steps_per_second("batched", n, n_steps, max_seconds, seed, t,
                                                          object=object_name)
        row["sync"] = vector_steps_per_second("sync", n, n_steps, max_seconds, seed, object=object_name)
        if n <= async_max_envs:
            row["async"] = vector_steps_per_second("async", n, n_steps, max_seconds, seed, object=object_name)
        rows["sizes"][str(n)] = row
    rows["load_after"] = os.getloadavg()
    return rows


def format_vector(rows: dict[str, Any]) -> str:
    """The vector benchmark as a plain-text table."""
    threads = rows["threads"]
    head = "".join(f" {f'batched {t}T':>13}" for t in threads)
    lines = [
        f"micromanip bench env --vector — MicroHand-v0 object {rows['object']}, random masked actions, "
        f"{rows['cores']} cores, load average {rows['load_before'][0]:.1f} before / "
        f"{rows['load_after'][0]:.1f} after",
        f"{'N':>5}{head} {'sync':>11} {'async':>11} {'batched/sync':>12} {'best/sync':>9} "
        f"{'batched CPU/s':>13} {'sync CPU/s':>11}",
    ]
    skipped = []
    for n, row in rows["sizes"].items():
        batched = [row[f"batched_{t}"]["steps_per_s"] for t in threads]
        sync = row["sync"]["steps_per_s"]
        if "async" in row:
            async_cell = f"{row['async']['steps_per_s']:>11,.0f}"
        else:
            async_cell = f"{'skipped':>11}"
            skipped.append(n)
        cells = "".join(f" {b:>13,.0f}" for b in batched)
        lines.append(
            f"{n:>5}{cells} {sync:>11,.0f} {async_cell} {batched[0] / sync:>12.1f} {max(batched) / sync:>9.1f} "
            f"{row[f'batched_{threads[0]}']['cpu_steps_per_s']:>13,.0f} {row['sync']['cpu_steps_per_s']:>11,.0f}"
        )
    lines.append(
        "steps/s: environment steps per wall-clock second (action choice included); nT: the batched env on "
        "n numba threads; batched/sync: the first thread count over SyncVectorEnv; CPU/s: per CPU second "
        f"of this process; each figure stops after {rows['max_seconds']:g} s"
    )
    if skipped:
        lines.append(
            f"AsyncVectorEnv skipped at N = {', '.join(skipped)}: one process per copy on {rows['cores']} cores "
            f"(raise --async-max-envs, now {rows['async_max_envs']}, to time it anyway)"
        )
    return "\n".join(lines)
