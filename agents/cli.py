"""The ``micromanip`` command line.

Each package contributes its commands through a ``register(commands, bench)`` function in its
``commands`` module: ``commands`` is the top-level sub-parser collection, ``bench`` the one under
``micromanip bench``. Heavy imports happen inside the command handlers, so ``micromanip --help``
and the model commands work without the optional extras.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from micromanip_env.extras import missing_extra, missing_extra_message

_COMMAND_MODULES = (
    "micromanip_env.commands", "planner.commands", "planner.animation", "planner.warmup", "agents.commands",
    "agents.ray_commands", "agents.tasks",
)

_PLANNING = ("tables", "paths", "env", "gait", "search")
#: The numba kernel groups (:mod:`planner.warmup`) each command calls, compiled before it runs
#: when numba's cache lacks them, so that a first run on a new machine says so once instead of
#: stalling in silence.
#: ``plan`` does it itself after checking its arguments; ``warm-up`` is the compiling itself.
_KERNELS: dict[str, tuple[str, ...]] = {
    "grasp-map": ("tables",),
    "render": _PLANNING,
    "demos": _PLANNING,
    "train": _PLANNING,
    "evaluate": _PLANNING,
    "train-rllib": _PLANNING,
    "bench model": ("tables", "grasps"),
    "bench env": (*_PLANNING, "vector"),
    "bench planners": ("tables", "paths", "gait", "search"),
    "bench closed-loop": _PLANNING,
}


class _Parser(argparse.ArgumentParser):
    """An argument parser that reads every negative number as a value, ``-1e9`` and ``-.5``
    included (argparse's own rule knows only ``-5`` and ``-0.5``), so ``--rotate -1e9`` works.
    Sub-parsers are of the same class."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$|^-inf$|^-nan$",
                                                   re.IGNORECASE)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings of the library as one line on stderr (``micromanip: warning: …``)."""
    print(f"micromanip: warning: {message}", file=sys.stderr if file is None else file)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="micromanip",
        description="MicroHand: planar in-hand micro-manipulation — model, planners, env, agents.",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    bench_parser = commands.add_parser("bench", help="benchmarks that print figures and write tables")
    bench = bench_parser.add_subparsers(dest="bench", metavar="WHAT", required=True)
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that package has no commands yet
                continue
            raise
        module.register(commands, bench)
    return parser


def _compile_kernels(args: argparse.Namespace) -> None:
    command = f"bench {args.bench}" if args.command == "bench" else args.command
    names = _KERNELS.get(command)
    if names:
        from micromanip_env.kernel_cache import ensure_compiled
        from planner.warmup import kernel_groups

        ensure_compiled(kernel_groups(*names), load=())  # cached kernels load when first called


def _keep_matplotlib_in_the_cache() -> None:
    """Figures of the commands keep matplotlib's font cache in the table cache folder
    (``<cache>/matplotlib``) when the user has no matplotlib folder of their own (no
    ``MPLCONFIGDIR``, no ``~/.config/matplotlib`` nor ``~/.cache/matplotlib``): a command then
    writes only where it was asked to and into the documented cache. A user's own matplotlib
    set-up is left as it is."""
    if "MPLCONFIGDIR" in os.environ or "matplotlib" in sys.modules:
        return
    home = Path.home()
    config = Path(os.environ.get("XDG_CONFIG_HOME") or home / ".config") / "matplotlib"
    cache = Path(os.environ.get("XDG_CACHE_HOME") or home / ".cache") / "matplotlib"
    if not config.exists() and not cache.exists():
        from micromanip_env.tables import cache_dir

        os.environ["MPLCONFIGDIR"] = str(cache_dir() / "matplotlib")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _keep_matplotlib_in_the_cache()
    shown, warnings.showwarning = warnings.showwarning, _show_warning
    try:
        _compile_kernels(args)
        result = args.handler(args)
    except (ValueError, FileNotFoundError, ConnectionError) as exc:
        print(f"micromanip {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        # an optional extra that is not installed, whatever the library wrapped it in: one line
        module = missing_extra(exc)
        if module is None:
            raise
        print(f"micromanip {args.command}: error: {missing_extra_message(module)}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = shown
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
