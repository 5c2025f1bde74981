"""What a test session wrote into a home folder: listings before and after, and their difference."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

#: what Ray writes into a home folder unless told otherwise: its token (``~/.ray/auth_token``)
#: and the log folders of Tune and RLlib (``~/ray_results``)
RAY_HOME_ENTRIES = (".ray", "ray_results")
FOLDER = "folder"


def listing(home: Path, entries: Iterable[str] | None = None, depth: int | None = None) -> dict[str, str]:
    """Every file, folder and link under ``home`` (or under its ``entries`` only), as
    ``{relative path: what it is}``: ``"folder"``, the sha256 of a file's bytes, or where a
    link points. Links are not followed; with ``depth``, paths of more parts than that are
    left out (a user's ``~/ray_results`` can be large: its runs are enough)."""
    home = Path(home)
    roots = [home] if entries is None else [home / entry for entry in entries]
    found: dict[str, str] = {}
    for root in roots:
        if root.is_symlink() or root.is_file():
            found[str(root.relative_to(home))] = _describe(root)
            continue
        if not root.is_dir():
            continue
        if root != home:
            found[str(root.relative_to(home))] = FOLDER
        for folder, folders, files in os.walk(root):
            relative = Path(folder).relative_to(home)
            if depth is not None and len(relative.parts) >= depth:
                folders.clear()  # nothing below is listed
                continue
            for name in folders + files:
                found[str(relative / name)] = _describe(Path(folder) / name)
    return found


def _describe(path: Path) -> str:
    if path.is_symlink():
        return f"link to {os.readlink(path)}"
    if path.is_dir():
        return FOLDER
    return hashlib.sha256(path.read_bytes()).hexdigest()


def changes(before: Mapping[str, str], after: Mapping[str, str]) -> list[str]:
    """What differs between two listings of the same folder, one line per path, sorted."""
    lines = [f"added {path}" for path in after.keys() - before.keys()]
    lines += [f"removed {path}" for path in before.keys() - after.keys()]
    lines += [f"changed {path}" for path in before.keys() & after.keys() if before[path] != after[path]]
    return sorted(lines)
