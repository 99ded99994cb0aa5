"""Layers that point one way: a frontend attached over the network loads only the client side,
no module of the package imports another in a cycle, and the public API is where a newcomer
looks for it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pyengine", "frontends")


def test_a_remote_frontend_imports_only_the_client_side() -> None:
    code = (
        "import sys\n"
        "import frontends.monitor, pyengine.show.remote, pyengine.show.wire\n"
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('pyengine'))))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.split()
    for server_side in (
        "pyengine.show.server",
        "pyengine.natnet.client",
        "pyengine.natnet.server",
        "pyengine.natnet.record",
        "pyengine.natnet",
    ):
        assert server_side not in out, f"a remote monitor imports {server_side}"
    assert "pyengine.records" in out


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _top_level_imports(path: Path) -> set[str]:
    """Modules a file imports when it is imported (not under TYPE_CHECKING, not in
    functions, which load lazily)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for sub in ast.walk(node) if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) else ():
            if isinstance(sub, ast.Import):
                found.update(a.name for a in sub.names)
            elif isinstance(sub, ast.ImportFrom) and sub.module and sub.level == 0:
                found.add(sub.module)
                found.update(f"{sub.module}.{a.name}" for a in sub.names)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def test_no_import_cycles() -> None:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    modules = {_module(p): p for p in files}
    graph = {
        m: {i for i in _top_level_imports(p) if i in modules and i != m} for m, p in modules.items()
    }
    # A package's __init__ being imported by its own submodules is how Python loads them,
    # not a cycle of ours; every other edge counts.
    for m, deps in graph.items():
        graph[m] = {d for d in deps if not m.startswith(d + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = [*stack[stack.index(d) :], d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_public_api_is_where_a_newcomer_looks() -> None:
    import pyengine
    import pyengine.modes
    from pyengine import Candidate, Context, Engine, TickSnapshot, register_mode

    assert Engine.__module__ == "pyengine.engine"
    assert TickSnapshot.__module__ == "pyengine.records"
    assert Candidate is pyengine.modes.Candidate
    assert Context is pyengine.modes.Context
    assert register_mode is pyengine.modes.register_mode
    for name in ("Candidate", "Context", "Engine", "TickSnapshot", "register_mode", "Decision"):
        assert name in pyengine.__all__


def test_no_module_writes_another_modules_private_state() -> None:
    offenders = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                targets = node.targets if isinstance(node, ast.Assign) else []
                for t in targets:
                    if (
                        isinstance(t, ast.Attribute)
                        and t.attr.startswith("_")
                        and not t.attr.startswith("__")
                        and not (isinstance(t.value, ast.Name) and t.value.id in ("self", "cls"))
                    ):
                        offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} {ast.unparse(t)}")
    assert not offenders, offenders
