"""Imports go one way: ``micromanip_env`` ← ``planner`` ← ``agents``. The env reaches the
planner only lazily (inside a function: the planner reward), nothing imports ``agents`` but
``agents``, and no library module imports the tests (checked on the sources with ``ast``)."""

from __future__ import annotations

import ast
from pathlib import Path

from repo_paths import REPO

PACKAGES = ("micromanip_env", "planner", "agents")
#: what each package may import at module level (itself included)
ALLOWED = {"micromanip_env": {"micromanip_env"}, "planner": {"micromanip_env", "planner"},
           "agents": {"micromanip_env", "planner", "agents"}}
#: imports of a package that may appear inside functions only (lazy), by importing package
LAZY = {"micromanip_env": {"planner"}, "planner": set(), "agents": set()}
FORBIDDEN = {"tests", "conftest", "reference_model", "strategies", "rollouts", "repo_paths", "home_folder",
             "env_arrays"}


def _imports(tree: ast.Module, package: str, module: str) -> list[tuple[str, bool]]:
    """``(top-level package imported, at module level)`` of every import statement."""
    out: list[tuple[str, bool]] = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                out.extend((alias.name.split(".")[0], not nested) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:  # relative: inside this package
                    out.append((package, not nested))
                elif child.module:
                    out.append((child.module.split(".")[0], not nested))
            visit(child, inner)

    visit(tree, False)
    return out


def _sources(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


def test_imports_go_one_way_and_never_into_the_tests():
    ours = set(PACKAGES)
    checked = lazy_seen = 0
    for package in PACKAGES:
        files = _sources(package)
        assert len(files) >= 5, package
        for path in files:
            module = ".".join(path.relative_to(REPO).with_suffix("").parts)
            for target, top_level in _imports(ast.parse(path.read_text(encoding="utf-8")), package, module):
                checked += 1
                assert target not in FORBIDDEN, f"{module} imports the tests' {target}"
                if target not in ours:
                    continue
                if top_level:
                    assert target in ALLOWED[package], f"{module} imports {target} at module level"
                else:
                    assert target in ALLOWED[package] | LAZY[package], f"{module} imports {target}"
                    lazy_seen += target in LAZY[package]
    assert checked >= 300
    assert lazy_seen >= 1  # the planner reward's lazy import is seen (the scan reaches into functions)


def test_the_scan_sees_what_it_must_refuse():
    """The scanner itself: a module-level and a nested import, relative and absolute."""
    tree = ast.parse("import agents.x\nfrom . import y\ndef f():\n    from planner import z\n")
    assert _imports(tree, "micromanip_env", "micromanip_env.m") == [
        ("agents", True), ("micromanip_env", True), ("planner", False)]


def test_no_library_file_reads_a_path_into_the_tests():
    hits = []
    scanned = 0
    for package in PACKAGES:
        for path in _sources(package):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            scanned += 1
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and node.value in ("tests", "tests/"):
                    hits.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert scanned >= 40
    assert hits == []


def test_command_hooks_share_one_signature():
    """Every package's ``register`` hook of the ``micromanip`` CLI has the one signature."""
    import argparse
    import importlib
    import inspect

    from agents.cli import _COMMAND_MODULES

    signatures = set()
    for name in _COMMAND_MODULES:
        hook = importlib.import_module(name).register
        signature = inspect.signature(hook, eval_str=True)
        signatures.add(str(signature))
        assert [p.annotation for p in signature.parameters.values()] == [argparse._SubParsersAction] * 2, name
        assert signature.return_annotation is None
    assert len(_COMMAND_MODULES) >= 6
    assert len(signatures) == 1
