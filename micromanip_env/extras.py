"""The optional extras of the ``microhand`` distribution and the modules each one brings.

A feature that needs a module that is not installed says which extra provides it, in one line:

>>> missing_extra_message("pygame")
"needs the 'render' extra (pygame is not installed): pip install 'microhand[render]'"

:func:`missing_extra` finds the missing module of an import failure however the library
wrapped it (``ModuleNotFoundError``, an ``ImportError`` raised ``from None``, gymnasium's
``DependencyNotInstalled``, …), so the command line prints that line instead of a traceback.
"""

from __future__ import annotations

import importlib.util

__all__ = ["EXTRA_OF_MODULE", "install_hint", "missing_extra", "missing_extra_message"]

#: Top-level module → the extra of ``pyproject.toml`` that installs it.
EXTRA_OF_MODULE: dict[str, str] = {
    "pygame": "render",
    "imageio": "render",
    "imageio_ffmpeg": "render",
    "av": "render",
    "matplotlib": "plot",
    "ezdxf": "cad",
    "torch": "agents",
    "stable_baselines3": "agents",
    "sb3_contrib": "agents",
    "minari": "agents",
    "h5py": "agents",
    "tensorboard": "agents",
    "ray": "ray",
    "pandas": "ray",
    "pyarrow": "ray",
    "tree": "ray",
    "lz4": "ray",
    "ormsgpack": "ray",
    "tensorboardX": "ray",
}

#: Distribution names where they differ from the module's.
_DISTRIBUTION = {"sb3_contrib": "sb3-contrib", "stable_baselines3": "stable-baselines3", "tree": "dm_tree",
                 "imageio_ffmpeg": "imageio-ffmpeg"}


def install_hint(extra: str) -> str:
    """``pip install 'microhand[extra]'``."""
    return f"pip install 'microhand[{extra}]'"


def missing_extra_message(module: str) -> str:
    """One line naming the extra that provides the top-level ``module`` and how to install it.

    :raises ValueError: ``module`` belongs to no extra.
    """
    top = module.split(".")[0]
    if top not in EXTRA_OF_MODULE:
        raise ValueError(f"module {module!r} belongs to no extra; known: {sorted(EXTRA_OF_MODULE)}")
    extra = EXTRA_OF_MODULE[top]
    return f"needs the '{extra}' extra ({_DISTRIBUTION.get(top, top)} is not installed): {install_hint(extra)}"


def missing_extra(exc: BaseException) -> str | None:
    """The top-level module of an extra whose absence caused ``exc``, or ``None``.

    Follows ``exc`` and its causes and contexts to a ``ModuleNotFoundError`` of a module of
    :data:`EXTRA_OF_MODULE` that is missing as a whole (a module that is installed but fails
    to import, e.g. ``torch._C``, is a broken install, not a missing extra).
    """
    seen: set[int] = set()
    todo: list[BaseException | None] = [exc]
    while todo:
        err = todo.pop()
        if err is None or id(err) in seen:
            continue
        seen.add(id(err))
        name = err.name if isinstance(err, ModuleNotFoundError) else None
        top = name.split(".")[0] if name else None
        if top in EXTRA_OF_MODULE and (name == top or _absent(top)):
            return top
        todo += [err.__cause__, err.__context__]
    return None


def _absent(module: str) -> bool:
    """The top-level ``module`` cannot be imported at all (not installed, or blocked)."""
    try:
        return importlib.util.find_spec(module) is None
    except (ImportError, ValueError):  # ValueError: None in sys.modules (an import blocked on purpose)
        return True
