"""Layers that point one way: every module is in a room, and imports (its functions' included)
only the rooms below it; a frontend attached over the network loads only the client side; no
module imports another in a cycle; the public API is where a newcomer looks for it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pyengine", "frontends")


ROOMS: dict[str, tuple[str, ...]] = {
    # Each room and the rooms it may import (itself always), bottom to top: the tree is the
    # layering. A module's room is the longest prefix of its name listed here.
    "pyengine._core": (),
    "pyengine.system": (),
    "pyengine.records": ("pyengine._core",),
    "pyengine.paths": ("pyengine.system",),
    "pyengine.tomlfile": (),
    "pyengine.net": (),
    "pyengine.music": ("pyengine._core", "pyengine.records", "pyengine.paths"),
    "pyengine.natnet": ("pyengine._core", "pyengine.records", "pyengine.net", "pyengine.system"),
    "pyengine.library": (
        "pyengine._core",
        "pyengine.system",
        "pyengine.records",
        "pyengine.paths",
        "pyengine.tomlfile",
        "pyengine.music",
    ),
    "pyengine.engine": (
        "pyengine._core",
        "pyengine.records",
        "pyengine.paths",
        "pyengine.music",
        "pyengine.library",
    ),
    "pyengine.show": (
        "pyengine._core",
        "pyengine.system",
        "pyengine.net",
        "pyengine.records",
        "pyengine.paths",
        "pyengine.tomlfile",
        "pyengine.music",
        "pyengine.natnet",
        "pyengine.library",
        "pyengine.engine",
    ),
    "frontends": (
        "pyengine.records",
        "pyengine.system",
        "pyengine.net",
        *(
            f"pyengine.show.{m}"
            for m in ("remote", "wire", "control", "codec", "addresses", "keys")
        ),
    ),
    # The composition root and the public API may load anything; nothing loads them.
    "pyengine.cli": ("pyengine", "frontends"),
    "pyengine.__main__": ("pyengine.cli",),
    "pyengine": ("pyengine",),
}

CLIENT_SIDE = {
    "pyengine",
    "pyengine.net",
    "pyengine.system",
    "pyengine.records",
    "pyengine.show",
    "pyengine.show.remote",
    "pyengine.show.wire",
    "pyengine.show.control",
    "pyengine.show.codec",
    "pyengine.show.addresses",
    "pyengine.show.keys",
}
"""Every module of the package a frontend on another machine loads: records and the client
side of the show, not the core, the engine or the library."""


def test_a_remote_frontend_loads_only_the_client_side() -> None:
    code = (
        "import sys\n"
        "import frontends.monitor, frontends.stage, frontends.view3d, pyengine.show.remote\n"
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('pyengine'))))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.split()
    assert set(out) == CLIENT_SIDE, sorted(set(out) ^ CLIENT_SIDE)


def test_import_pyengine_loads_nothing_until_a_name_is_used() -> None:
    code = (
        "import sys, pyengine\n"
        "before = sorted(m for m in sys.modules if m.startswith('pyengine'))\n"
        "pyengine.Engine\n"
        "print(' '.join(before), '|', 'pyengine.engine.engine' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.split("|")
    assert out[0].split() == ["pyengine"]
    assert out[1].strip() == "True"


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, *, lazy: bool) -> set[str]:
    """Modules of the project a file imports (not under TYPE_CHECKING, which only types
    read): when it is imported, or also (``lazy``) inside its functions."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[str] = set()

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if not inner or lazy:
                if isinstance(child, ast.Import):
                    found.update(a.name for a in child.names)
                elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                    # `from pyengine import _core` imports pyengine._core; `from
                    # pyengine.records import X` imports pyengine.records.
                    for a in child.names:
                        sub = f"{child.module}.{a.name}"
                        found.add(sub if sub in KNOWN else child.module)
            visit(child, inner)

    visit(tree, False)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def _modules() -> dict[str, Path]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    return {_module(p): p for p in files}


KNOWN = {*_modules(), "pyengine._core"}
"""Every module of the project (the binding is a compiled one)."""


def _room(module: str) -> str:
    best = ""
    for room in ROOMS:
        if (module == room or module.startswith(room + ".")) and len(room) > len(best):
            best = room
    assert best, f"{module} is in no room: add it to ROOMS"
    return best


def _allowed(room: str, target: str) -> bool:
    if _room(target) == room:
        return True
    return any(target == a or target.startswith(a + ".") for a in ROOMS[room])


def test_no_import_points_up_a_layer() -> None:
    modules = _modules()
    wrong = []
    for m, path in sorted(modules.items()):
        room = _room(m)
        for target in sorted(_imports(path, lazy=True)):
            if not _allowed(room, target):
                wrong.append(f"{m} ({room}) imports {target} ({_room(target)})")
    assert not wrong, "\n".join(wrong)


def test_the_layer_test_sees_a_function_level_import_up_a_layer(tmp_path: Path) -> None:
    # The old test read top-level imports only: this import would have passed it.
    f = tmp_path / "x.py"
    f.write_text("def later():\n    from pyengine.show.server import Show\n")
    assert "pyengine.show.server" in _imports(f, lazy=True)
    assert not _allowed("pyengine.library", "pyengine.show.server")
    assert not _allowed("frontends", "pyengine.engine.engine")
    assert _allowed("frontends", "pyengine.show.remote")


def test_no_import_cycles() -> None:
    modules = _modules()
    graph = {
        m: {i for i in _imports(p, lazy=False) if i in modules and i != m}
        for m, p in modules.items()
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
    import pyengine.engine.modes
    from pyengine import Candidate, Context, Engine, TickSnapshot, register_mode

    assert Engine.__module__ == "pyengine.engine.engine"
    assert TickSnapshot.__module__ == "pyengine.records"
    assert Candidate is pyengine.engine.modes.Candidate
    assert Context is pyengine.engine.modes.Context
    assert register_mode is pyengine.engine.modes.register_mode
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


def test_the_tests_cache_is_not_the_users() -> None:
    from pyengine.paths import cache_dir

    home = Path.home() / ".cache" / "duet"
    assert cache_dir() != home
    assert (
        cache_dir().name.startswith("duet-test-cache-")
        or "DUET_CACHE_DIR" in __import__("os").environ
    )


def test_the_binding_never_imports_the_python_package() -> None:
    # The binding is below every Python room: it hands records over as plain values and the
    # package makes them records. It once imported `pyengine.records` from Rust to build them.
    calls = []
    for src in sorted((ROOT / "rust" / "py" / "src").glob("*.rs")):
        text = src.read_text()
        calls += [f"{src.name}: {m}" for m in ("py.import(", "PyModule::import(") if m in text]
    assert calls == []
    code = (
        "import sys\n"
        "from pyengine import _core\n"
        "from pyengine.paths import default_data_dir\n"
        "m = _core.load_bvh(default_data_dir() / 'waves.bvh').scaled(0.01)\n"
        "g = _core.build_graph([('a', m)], 10, [1.0] * m.num_joints, ('quantile', 0.05), 10)\n"
        "d = g.edge_fields(0)\n"
        "assert isinstance(d['align'], tuple) and isinstance(d['qualities'], dict), d\n"
        "assert 'pyengine.records' not in sys.modules\n"
        "print('ok')\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert run.stdout.strip() == "ok", run.stderr
