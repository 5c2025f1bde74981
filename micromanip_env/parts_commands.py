"""Commands of the procedural parts: ``micromanip parts`` (list, check, export a split's parts)
and ``micromanip bench parts`` (reset times of ``MicroHandParts-v0``)."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["bench_parts", "register"]


def _parts(args: argparse.Namespace) -> int:
    import yaml

    from .parts import PartGenerator

    gen = PartGenerator(args.split, args.seed, check=not args.no_check)
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    print(f"{'part':<28} {'vertices':>8} {'extent µm':>10} {'ρ µm':>7}")
    for part in gen.parts(args.count, start=args.start):
        print(f"{part.name:<28} {part.n_vertices:>8} {part.extent:>10.1f} {part.characteristic_length:>7.1f}")
        if out is not None:
            vertices = [[round(float(x), 6), round(float(y), 6)] for x, y in part.vertices + part.origin]
            (out / f"{part.name}.yaml").write_text(yaml.safe_dump({"name": part.name, "vertices": vertices}))
    if not args.no_check:
        print(f"# {gen.rejected} candidate(s) rejected by the check")
    if out is not None:
        print(f"wrote {args.count} part files to {out}")
    return 0


def bench_parts(count: int = 8, cached_resets: int = 200) -> list[dict[str, Any]]:
    """Median reset times of ``MicroHandParts-v0``, in a fresh table cache: onto a part never
    seen (generated, checked, tables computed), onto the same parts after the process forgot
    them (verdicts and tables read from the disk cache), onto a part whose tables alone are
    computed (the check's verdict already known), and onto a part cached in memory."""
    old = os.environ.get("MICROMANIP_CACHE")
    folder = tempfile.mkdtemp(prefix="micromanip-bench-parts-")
    os.environ["MICROMANIP_CACHE"] = folder
    try:
        from . import hand, parts
        from .envs import engine
        from .envs.micro_hand import MicroHandEnv
        from .envs.parts_env import MicroHandPartsEnv

        def forget() -> None:
            parts._VERDICTS.clear()
            with hand._SHARED_LOCK:
                hand._SHARED.clear()
            with engine._LOCK:
                engine._ENGINES.clear()

        MicroHandPartsEnv(split="train", num_parts=1).reset(seed=0)  # compiles, and part 0
        rows = []
        env = MicroHandPartsEnv(split="train", num_parts=count + 1, cache_size=count + 2)

        def timed(label: str, indices: list[int], make_env=None) -> None:
            times = []
            for i in indices:
                target = env if make_env is None else make_env()
                t0 = time.perf_counter()
                target.reset(seed=i, options={"part_index": i})
                times.append(time.perf_counter() - t0)
            rows.append({"case": label, "resets": len(times), "median_s": statistics.median(times),
                         "max_s": max(times)})

        new = list(range(1, count + 1))
        timed("new part: generated, checked (planner), tables computed", new)
        forget()
        fresh = MicroHandPartsEnv(split="train", num_parts=1)  # part 0 only in memory
        fresh.num_parts = count + 1
        env = fresh
        timed("new to the process: verdict and tables read from disk", new)
        cfg = env.config
        candidates = [parts.PartGenerator("train", 1, check=False).part(i) for i in range(count)]
        times = []
        for part in candidates:
            t0 = time.perf_counter()
            inner = MicroHandEnv(config=cfg.replace(object=part))
            inner.reset(seed=0)
            times.append(time.perf_counter() - t0)
        rows.append({"case": "new part, verdict known: tables computed, engine built", "resets": len(times),
                     "median_s": statistics.median(times), "max_s": max(times)})
        timed("cached part (in memory)", [1 + (k % count) for k in range(cached_resets)])
        return rows
    finally:
        if old is None:
            os.environ.pop("MICROMANIP_CACHE", None)
        else:
            os.environ["MICROMANIP_CACHE"] = old


def _bench_parts(args: argparse.Namespace) -> int:
    rows = bench_parts(args.count, args.cached_resets)
    print(f"# micromanip bench parts — {os.cpu_count()} cores, MicroHandParts-v0 (l = 64), fresh table cache")
    print(f"{'case':<58} {'resets':>6} {'median':>10} {'max':>10}")
    for row in rows:
        print(f"{row['case']:<58} {row['resets']:>6} {row['median_s'] * 1e3:>8.3f}ms {row['max_s'] * 1e3:>8.3f}ms")
    if args.json:
        Path(args.json).write_text(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=2))
        print(f"wrote {args.json}")
    return 0


def register(commands: Any, bench: Any) -> None:
    """Add ``parts`` to ``commands`` and ``parts`` to ``bench``."""
    p = commands.add_parser("parts", help="list (and check, export) procedural parts of a split")
    p.add_argument("--split", choices=["train", "test"], default="test", help="split (default: test)")
    p.add_argument("--seed", type=int, default=0, help="generator seed (default: 0)")
    p.add_argument("--count", type=int, default=10, help="parts to list (default: 10)")
    p.add_argument("--start", type=int, default=0, help="first part index (default: 0)")
    p.add_argument("--no-check", action="store_true",
                   help="list the raw candidates, unchecked (fast; a rejected candidate differs from the part "
                        "the environment uses)")
    p.add_argument("--out", default=None, help="write each part as a YAML vertex file into this folder")
    p.set_defaults(handler=_parts)

    b = bench.add_parser("parts", help="MicroHandParts-v0 reset times: new part, from disk, cached")
    b.add_argument("--count", type=int, default=8, help="new parts timed (default: 8)")
    b.add_argument("--cached-resets", type=int, default=200, help="resets onto cached parts (default: 200)")
    b.add_argument("--json", default=None, help="also write the figures to this JSON file")
    b.set_defaults(handler=_bench_parts)
