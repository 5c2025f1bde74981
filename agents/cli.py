"""The ``micromanip`` command line.

Each package contributes its commands through a ``register(commands, bench)`` function in its
``commands`` module: ``commands`` is the top-level sub-parser collection, ``bench`` the one under
``micromanip bench``. Heavy imports happen inside the command handlers, so ``micromanip --help``
and the model commands work without the optional extras.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import warnings
from collections.abc import Sequence

_COMMAND_MODULES = ("micromanip_env.commands", "planner.commands", "agents.commands", "agents.ray_commands")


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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    shown, warnings.showwarning = warnings.showwarning, _show_warning
    try:
        result = args.handler(args)
    except (ValueError, FileNotFoundError, ConnectionError) as exc:
        print(f"micromanip {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name not in ("ray", "torch", "stable_baselines3", "sb3_contrib", "minari", "matplotlib", "pygame"):
            raise
        print(f"micromanip {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = shown
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
