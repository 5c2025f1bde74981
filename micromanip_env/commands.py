"""Model commands of ``micromanip``: ``objects``, ``grasp-map`` and ``bench model``, and the
object and hand options every command that builds a model shares (:func:`add_model_options`)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from .geometry import BUILTIN_OBJECTS, PlanarObject
from .hand import HandModel
from .params import HandParams

__all__ = ["add_model_options", "model_config", "register"]


#: units of the hand parameters, for the help of their flags
_HAND_UNITS = {"finger_radius": "µm", "mu": "friction coefficient", "pull_off": "µN", "max_push": "µN",
               "hold_wrench": "µN", "substrate_pull_off": "µN", "clearance": "µm", "vertex_margin": "µm",
               "substrate_band": "µm", "detach_distance": "µm"}


def add_model_options(p: argparse.ArgumentParser, *, default_object: str = "b") -> None:
    """``--object``, ``--samples``, ``--config`` and one flag per hand parameter
    (``--finger-radius``, ``--mu``, … : the fields of :class:`HandParams`), read back by
    :func:`model_config`. Flags override the ``--config`` file, which overrides the defaults."""
    p.add_argument("--object", default=None,
                   help=f"built-in name ({', '.join(BUILTIN_OBJECTS)}) or a YAML/JSON/DXF part file "
                        f"(default: the --config's, else {default_object}); see `micromanip objects`")
    p.add_argument("--samples", type=int, default=None, help="contour samples l (default: the object's)")
    p.add_argument("--n-samples", type=int, dest="samples", help=argparse.SUPPRESS)  # older spelling
    p.add_argument("--config", default=None, help="environment YAML with object, samples, hand parameters "
                                                  "(configs/env/*.yaml)")
    hand = p.add_argument_group("hand parameters (µm, µN; default: the --config's, else HandParams')")
    defaults = HandParams()
    for name in HandParams.field_names():
        default = getattr(defaults, name)
        shown = "finger_radius" if name == "detach_distance" else f"{default:g}"
        hand.add_argument(f"--{name.replace('_', '-')}", dest=f"hand_{name}", type=float, default=None,
                          metavar="X", help=f"{name}, {_HAND_UNITS[name]} (default {shown})")
    p.set_defaults(default_object=default_object)


def model_config(args: argparse.Namespace, **overrides: Any):
    """The :class:`~micromanip_env.envs.config.MicroHandConfig` of the options of
    :func:`add_model_options` (then ``overrides``): the object, sample count and hand of a command."""
    from .envs.config import MicroHandConfig

    values: dict[str, Any] = {}
    if args.object is not None:
        values["object"] = args.object
    elif args.config is None:
        values["object"] = args.default_object
    if args.samples is not None:
        values["n_samples"] = args.samples
    for name in HandParams.field_names():
        value = getattr(args, f"hand_{name}", None)
        if value is not None:
            values[name] = value
    return MicroHandConfig.resolve(args.config, values | overrides)


def model_from_args(args: argparse.Namespace) -> HandModel:
    """The :class:`HandModel` of the options of :func:`add_model_options`."""
    config = model_config(args)
    return HandModel(config.planar_object(), config.hand_params(), config.n_samples)


def _objects(args: argparse.Namespace) -> int:
    params = HandParams()
    specs = args.files or list(BUILTIN_OBJECTS)
    print(f"| object | vertices | size (µm) | perimeter L (µm) | ρ (µm) | default samples l | ds (µm) "
          f"| dθ at r = {params.finger_radius:g} µm (°) |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in specs:
        obj = PlanarObject.from_spec(spec)
        w, h = np.ptp(obj.vertices, axis=0)
        l = obj.default_samples
        ds = obj.perimeter / l
        print(f"| {spec} | {obj.n_vertices} | {w:.0f} × {h:.0f} | {obj.perimeter:.1f} | "
              f"{obj.characteristic_length:.1f} | {l} | {ds:.2f} | {np.degrees(ds / params.finger_radius):.2f} |")
    if not args.files:
        print("\nYour own part: `--object part.yaml` (or .json, .dxf); the file formats are in docs/objects.md.")
    return 0


def _grasp_map(args: argparse.Namespace) -> int:
    from .plotting import grasp_map_figure

    model = model_from_args(args)
    obj = model.obj
    out = grasp_map_figure(model, args.out)
    counts = model.tables.counts()
    print(f"{obj!r}, l={model.n_samples}, dθ={np.degrees(model.dtheta):.2f}°")
    print(f"stable 2-finger grasps: {counts['stable2']} of {counts['admissible2']} admissible; wrote {out}")
    return 0


_COLD_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
from micromanip_env.geometry import PlanarObject
from micromanip_env.params import HandParams
from micromanip_env.tables import compute_tables
obj = PlanarObject.builtin(sys.argv[1])
t1 = time.perf_counter()
compute_tables(obj, HandParams(), int(sys.argv[2]), progress=False)
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "tables_s": t2 - t1}))
"""


def _cold_tables(name: str, n_samples: int) -> dict[str, float]:
    """Table precompute in a fresh process with an empty numba cache (JIT paid)."""
    with tempfile.TemporaryDirectory() as numba_dir:
        env = dict(os.environ, NUMBA_CACHE_DIR=numba_dir)
        out = subprocess.run(
            [sys.executable, "-c", _COLD_SCRIPT, name, str(n_samples)],
            check=True, capture_output=True, text=True, env=env,
        )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _time_per_grasp(model: HandModel, n: int, seed: int) -> float:
    """Seconds per grasp of the batched ε-quality kernel over ``n`` random grasps."""
    from . import _kernels

    rng = np.random.default_rng(seed)
    grasps = np.stack([rng.choice(model.n_samples, 3, replace=False) for _ in range(n)]).astype(np.int64)
    grasps[: n // 2, 2] = -1  # half 2-finger, half 3-finger grasps
    _kernels.batch_quality(model.triangles, grasps[:2])
    t0 = time.perf_counter()
    _kernels.batch_quality(model.triangles, grasps)
    return (time.perf_counter() - t0) / n


def _time_detours(model: HandModel, n: int, seed: int) -> dict[str, float]:
    """Median µs of a finger path around other fingers (``FingerPaths.path`` with ``fingers``)
    over ``n`` held attaches onto random stable pairs whose part-only path passes within ``2r``
    of the pair's fingers, and over the same moves while the part rests (paths that exist)."""
    from .finger_paths import path_clearance_to_fingers
    from .lattice import LatticeRules

    rules = LatticeRules(model)
    paths, l, r = rules.paths, model.n_samples, model.params.finger_radius
    rng = np.random.default_rng(seed)
    pairs = np.argwhere(np.triu(model.tables.stable2))
    cases: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for _ in range(200 * n):
        if len(cases) == n or not len(pairs):
            break
        s1, s2 = pairs[rng.integers(len(pairs))]
        row, j = int(rng.integers(len(rules.park_points))), int(rng.integers(l))
        fingers = model.centres[[s1, s2]]
        a, b = rules.park_points[row], model.centres[j]
        if (j in (s1, s2) or np.linalg.norm(fingers - b, axis=1).min() < 2 * r
                or np.linalg.norm(fingers - a, axis=1).min() < 2 * r):
            continue
        path, length = paths.path(a, b, False)
        if np.isfinite(length) and path_clearance_to_fingers(path, fingers) < 2 * r:
            cases.append((a, b, fingers))
    out = {"detours": float(len(cases))}
    for resting in (False, True):
        times = []
        for a, b, fingers in cases:
            t0 = time.perf_counter()
            length = paths.path(a, b, resting, fingers)[1]
            if np.isfinite(length):
                times.append(time.perf_counter() - t0)
        out["detour_resting_us" if resting else "detour_held_us"] = float(np.median(times) * 1e6) if times \
            else float("nan")
    return out


def _bench_model(args: argparse.Namespace) -> int:
    from .tables import compute_tables

    for flag, value, least in (("--grasps", args.grasps, 2), ("--detours", args.detours, 0)):
        if value < least:
            print(f"micromanip bench model: {flag} must be an integer ≥ {least}, got {value}", file=sys.stderr)
            return 2

    rows = []
    for name in args.objects:
        obj = PlanarObject.builtin(name)
        l = obj.default_samples
        cold = _cold_tables(name, l) if not args.no_cold else {"tables_s": float("nan")}
        compute_tables(obj, HandParams(), l, progress=False)  # JIT warm in this process
        t0 = time.perf_counter()
        tables = compute_tables(obj, HandParams(), l, progress=False)
        warm = time.perf_counter() - t0
        model = HandModel(obj, HandParams(), l, progress=False)
        kernel = _time_per_grasp(model, args.grasps, seed=0)
        detours = _time_detours(model, args.detours, seed=0)
        row = {"object": name, "n_samples": l, "cold_s": cold["tables_s"], "warm_s": warm,
               **tables.counts(), "kernel_us": kernel * 1e6, **detours}
        rows.append(row)
    print(f"# micromanip bench model — {os.cpu_count()} cores")
    header = ("| object | l | tables cold (s) | tables warm (s) | admissible 2 / stable 2 | "
              "admissible 3 / stable 3 | kernel µs/grasp | detours | detour µs held / resting |")
    print(header)
    print("|" + "---|" * 9)
    for r in rows:
        print(f"| {r['object']} | {r['n_samples']} | {r['cold_s']:.2f} | {r['warm_s']:.2f} | "
              f"{r['admissible2']} / {r['stable2']} | {r['admissible3']} / {r['stable3']} | "
              f"{r['kernel_us']:.2f} | {int(r['detours'])} | {r['detour_held_us']:.0f} / "
              f"{r['detour_resting_us']:.0f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=2))
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``objects``, ``grasp-map`` and ``bench model`` to the ``micromanip`` parser."""
    p = commands.add_parser("objects", help="list the built-in objects (or given part files): sizes, samples")
    p.add_argument("files", nargs="*", help="part files (YAML/JSON/DXF) to describe instead of the built-ins")
    p.set_defaults(handler=_objects)

    p = commands.add_parser("grasp-map", help="draw the stable 2-finger grasps of an object (PNG)")
    add_model_options(p)
    p.add_argument("--out", default="grasp_map.png", help="PNG to write")
    p.set_defaults(handler=_grasp_map)

    b = bench.add_parser("model", help="table precompute times, grasp counts, ε-quality kernel time")
    b.add_argument("--objects", nargs="+", default=["square120", "a", "b", "c"],
                   choices=sorted(BUILTIN_OBJECTS))
    b.add_argument("--grasps", type=int, default=20000, help="random grasps timed per object")
    b.add_argument("--detours", type=int, default=200,
                   help="held attaches blocked by a stable pair's fingers whose detours are timed per object")
    b.add_argument("--no-cold", action="store_true", help="skip the cold-JIT subprocess runs")
    b.add_argument("--json", default=None, help="also write the figures as JSON here")
    b.set_defaults(handler=_bench_model)

    from .envs.commands import register as register_env_commands

    register_env_commands(commands, bench)

    from .parts_commands import register as register_parts_commands

    register_parts_commands(commands, bench)
