"""The package's shape: no import cycle, modules of bounded size, one node registry.

These read the source tree with ``ast`` (nothing is imported), so they run without ROS.
"""

from __future__ import annotations

import ast
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "ilc_ros" / "ilc_ros"
MODULE_MAX = 500  # lines, every module of the package: a backstop, not the design
NODE_MAX = 150  # lines, every node file (nodes/*_node.py)
FUNCTION_MAX = 60  # lines of a function's body, its docstring left out (numpydoc is long)


def _modules() -> dict[str, Path]:
    """Dotted name -> file, for every module of the package (packages as their __init__)."""
    out: dict[str, Path] = {}
    for f in sorted(PKG.rglob("*.py")):
        parts = list(f.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or \
        (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[tuple[str, int, list[str]]]:
    """(module, level, names) of every import statement, at any depth (functions too),
    except under ``if TYPE_CHECKING:`` (never executed)."""
    found: list[tuple[str, int, list[str]]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                found.extend((a.name, 0, []) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                found.append((child.module or "", child.level, [a.name for a in child.names]))
            visit(child)

    visit(tree)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (function-level imports included).

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``.
    A module's own enclosing packages are left out: Python initialises them before it.
    """
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        ancestors = {".".join(name.split(".")[:i]) for i in range(1, len(name.split(".")))}
        for module, level, names in _imports(ast.parse(path.read_text(), str(path))):
            base = ".".join(here[:len(here) - level + 1] + ([module] if module else [])) \
                if level else module
            targets = [f"{base}.{n}" if f"{base}.{n}" in mods else base for n in names] \
                if names else [base]
            for t in targets:
                if t in mods and t != name and t not in ancestors:
                    graph[name].add(t)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return [*stack[stack.index(n):], n]
            if n not in state and (c := dfs(n)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := dfs(m)):
            return c
    return None


def test_cycle_finder_finds_a_planted_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_import_graph_sees_function_level_imports() -> None:
    graph = import_graph()
    # runner.cli imports the supervisor inside main() only
    assert "ilc_ros.runner.supervisor" in graph["ilc_ros.runner.cli"]


def test_no_import_cycle() -> None:
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_registry_is_standard_library_only() -> None:
    """setup.py executes the registry before the dependencies exist."""
    tree = ast.parse((PKG / "runner" / "registry.py").read_text())
    imported = {m.split(".")[0] for m, _, _ in _imports(tree)}
    assert imported <= {"__future__", "typing"}, imported


def test_setup_console_scripts_come_from_the_registry() -> None:
    reg = runpy.run_path(str(PKG / "runner" / "registry.py"))
    scripts = reg["console_scripts"]()
    exes = [s.split(" = ")[0] for s in scripts]
    assert len(exes) == len(set(exes))
    for spec in reg["NODES"]:
        mod = PKG.parent / Path(*spec.module.split("."))
        src = mod.with_suffix(".py").read_text()
        assert f"class {spec.cls}(" in src, f"{spec.module} has no class {spec.cls}"
        assert "def main(" in src, f"{spec.module} has no main()"
    assert 'REGISTRY["console_scripts"]()' in (ROOT / "ilc_ros" / "setup.py").read_text()


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines())


# Backstops: the layering tests guard the design; these only catch a module grown shapeless.
def test_every_module_at_most_500_lines() -> None:
    over = {str(p.relative_to(ROOT)): n for p in _modules().values()
            if (n := _lines(p)) > MODULE_MAX}
    assert not over, f"modules over {MODULE_MAX} lines: {over}"


def test_every_node_file_at_most_150_lines() -> None:
    over = {p.name: n for p in sorted((PKG / "nodes").glob("*_node.py"))
            if (n := _lines(p)) > NODE_MAX}
    assert not over, f"node files over {NODE_MAX} lines: {over}"


def long_functions(source: str, limit: int = FUNCTION_MAX) -> dict[str, int]:
    """``{function name: body lines}`` of the functions in ``source`` longer than ``limit``
    (the docstring is not counted; a nested function counts within its parent too)."""
    over = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and \
                    isinstance(getattr(body[0], "value", None), ast.Constant) and \
                    isinstance(body[0].value.value, str):
                body = body[1:]
            if body and (n := node.end_lineno - body[0].lineno + 1) > limit:
                over[node.name] = n
    return over


def test_every_function_at_most_60_lines() -> None:
    over = {f"{p.relative_to(ROOT)}:{name}": n for p in _modules().values()
            for name, n in long_functions(p.read_text()).items()}
    assert not over, f"functions over {FUNCTION_MAX} lines (docstring aside): {over}"


def test_the_function_measure_leaves_the_docstring_out() -> None:
    doc = '    """' + "\n" * 70 + '    """\n'
    assert long_functions("def f():\n" + doc + "    return 1\n") == {}
    assert long_functions("def f():\n" + "    x = 1\n" * 61) == {"f": 61}


#: What a user of the repository cannot open: the material next to it, and its issue tracker
OUTSIDE = ("shared/", "ARCHITECTURE", "FACTS.md", "ISSUE #", "assumption A2", "(A2")


@pytest.mark.parametrize("where", ["ilc_ros", "config", "scripts", "docs", "README.md",
                                   "CHANGELOG.md"])
def test_nothing_cites_outside_the_repository(where: str) -> None:
    """The design input lives in docs/design.md; only tests may look next to the repo."""
    root = ROOT / where
    files = [root] if root.is_file() else [
        p for p in root.rglob("*") if p.is_file() and "build" not in p.parts
        and p.suffix in (".py", ".yaml", ".md", ".sh", ".txt", ".urdf", ".xml", "")]
    bad = [f"{p.relative_to(ROOT)}:{i}" for p in files
           for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
           if any(ref in line for ref in OUTSIDE)]
    assert not bad, f"citations of {OUTSIDE} (material beside the repository): {bad}"


def runtime_severity_calls(source: str) -> list[int]:
    """Lines that call a logger method chosen at run time (``(log.error if x else
    log.info)(text)``, ``getattr(log, level)(text)``): rclpy ties each call site to one
    severity and raises on the second, so a node crashed the first time both were used."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and isinstance(node.func, (ast.IfExp, ast.Call)):
            f = node.func
            picked = isinstance(f, ast.IfExp) or (isinstance(f, ast.Call) and isinstance(
                f.func, ast.Name) and f.func.id == "getattr")
            if picked and "log" in ast.unparse(f).lower():
                lines.append(node.lineno)
    return lines


def test_no_log_call_picks_its_severity_at_run_time() -> None:
    bad = {f"{p.relative_to(ROOT)}:{n}" for p in _modules().values()
           for n in runtime_severity_calls(p.read_text())}
    assert not bad, f"one call site per severity (rclpy raises otherwise): {sorted(bad)}"
    assert runtime_severity_calls("(log.error if e else log.info)(t)\n") == [1]
    assert runtime_severity_calls("getattr(self.get_logger(), level)(t)\n") == [1]
