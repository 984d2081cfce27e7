"""The package's layers, from its import graph: what may import what, and no cycle.

Rules (docs/design.md, "Layers"):

- the core imports only the core, the standard library, numpy, scipy, Pinocchio and yaml
  (its configuration files are YAML), at any depth, a function's own imports included;
- transport imports no node and no runner;
- nodes import no runner;
- no room but ``testing`` imports ``ilc_ros.testing`` (the stand-ins are for tests and
  benchmarks, never part of a run);
- no cycle, between modules or between rooms (``ilc_ros.<room>``, ``ilc_ros.core.<room>``),
  in module-level imports;
- each room imports only the rooms docs/design.md's room table says it may, and the table
  lists every room with exactly the rooms it imports (the diagram is the import graph);
- the package root holds only ``__init__.py`` and rooms.

Each rule is shown failing on a planted violation, so that none of them cannot fail.
"""

from __future__ import annotations

import ast
import re
import sys

import pytest
from conftest import ROOT

PKG = ROOT / "ilc_ros" / "ilc_ros"
CORE_MAY_IMPORT = {"numpy", "scipy", "pinocchio", "yaml"}
CORE_ROOMS = {p.parent.name for p in (PKG / "core").glob("*/__init__.py")}
FORBIDDEN = {"transport": ("ilc_ros.nodes", "ilc_ros.runner"), "nodes": ("ilc_ros.runner",)}


def package_sources() -> dict[str, str]:
    """``{module name: source}`` of every module of the package."""
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p.read_text()
    return out


def _imports(source: str, top_level: bool) -> list[str]:
    """Modules a source imports (``from a import b`` gives ``a`` and ``a.b``)."""
    tree = ast.parse(source)
    out: list[str] = []
    for node in tree.body if top_level else ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out += [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
    return out


def _room(module: str) -> str:
    """``core.laws`` for ``ilc_ros.core.laws.design``, ``core`` for a core base module,
    ``nodes`` for ``ilc_ros.nodes._common``; empty for the package itself."""
    parts = module.split(".")
    if len(parts) < 2:
        return ""
    if parts[1] == "core" and len(parts) > 2 and parts[2] in CORE_ROOMS:
        return f"core.{parts[2]}"
    return parts[1]


def declared_rooms() -> dict[str, set[str]]:
    """docs/design.md's room table: ``{room: rooms it may import}``."""
    text = (ROOT / "docs" / "design.md").read_text()
    text = text[text.index("## 1. Layers"):text.index("## 2. ")]
    out = {}
    for m in re.finditer(r"^\| `([\w.]+)` \|[^|]*\|([^|]*)\|$", text, re.M):
        out[m.group(1)] = {r.strip() for r in m.group(2).split(",") if r.strip()}
    return out


def room_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    """``{room: rooms its modules import}``, function-level imports included."""
    modules = set(sources)
    out: dict[str, set[str]] = {_room(m): set() for m in modules if _room(m)}
    for mod, src in sources.items():
        for name in _imports(src, top_level=False):
            target = name if name in modules else name.rsplit(".", 1)[0]
            if target in modules and _room(target) and _room(target) != _room(mod) \
                    and _room(mod):
                out[_room(mod)].add(_room(target))
    return out


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph``, or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                return [*path[path.index(w):], w]
            if w not in state and (found := visit(w)) is not None:
                return found
        state[v] = 2
        path.pop()
        return None

    for v in sorted(graph):
        if v not in state and (found := visit(v)) is not None:
            return found
    return None


def violations(sources: dict[str, str],
               declared: dict[str, set[str]] | None = None) -> list[str]:
    """Every broken rule of the module docstring, one line each (``declared``: the room
    table, docs/design.md's by default)."""
    out = []
    declared = declared_rooms() if declared is None else declared
    for room, deps in sorted(room_graph(sources).items()):
        if room in declared and deps - declared[room]:
            out.append(f"{room} imports {sorted(deps - declared[room])}, which docs/design.md "
                       f"does not allow it")
    modules = set(sources)
    graph: dict[str, set[str]] = {}
    rooms: dict[str, set[str]] = {}
    for mod, src in sources.items():
        room = _room(mod)
        for name in _imports(src, top_level=False):
            top = name.split(".")[0]
            if room == "core" and not name.startswith("ilc_ros.core") and name != "ilc_ros" \
                    and top not in sys.stdlib_module_names and top not in CORE_MAY_IMPORT:
                out.append(f"{mod}: the core imports {name}")
            if name.startswith(FORBIDDEN.get(room, ("\0",))):
                out.append(f"{mod}: {room} imports {name}")
            if name.startswith("ilc_ros.testing") and room != "testing":
                out.append(f"{mod}: {room or 'the package'} imports {name}, which only tests "
                           f"and scripts may")
        deps = {n for n in _imports(src, top_level=True) if n in modules and n != mod}
        graph[mod] = deps
        for d in deps:
            if _room(d) != room and _room(d) and room:
                rooms.setdefault(room, set()).add(_room(d))
    if (cyc := _cycle(graph)) is not None:
        out.append("module import cycle: " + " -> ".join(cyc))
    if (cyc := _cycle(rooms)) is not None:
        out.append("room import cycle: " + " -> ".join(cyc))
    return out


def test_the_package_keeps_its_layers() -> None:
    sources = package_sources()
    assert {"ilc_ros.core.protocol.events", "ilc_ros.transport.protocol"} <= set(sources)
    assert violations(sources) == []


def test_the_room_table_is_the_import_graph() -> None:
    """Every room is in the table, with exactly the rooms it imports: not a stale diagram."""
    folders = {p.parent.relative_to(PKG).as_posix().replace("/", ".")
               for p in PKG.glob("*/__init__.py")}
    folders |= {f"core.{p.parent.name}" for p in (PKG / "core").glob("*/__init__.py")}
    assert set(declared_rooms()) == folders
    assert room_graph(package_sources()) == declared_rooms()


def test_the_package_root_holds_only_rooms() -> None:
    loose = sorted(p.name for p in PKG.glob("*.py") if p.name != "__init__.py")
    assert loose == []


PLANTED = {
    "core imports rclpy, even lazily": (
        {"ilc_ros.core.x": "def f():\n    import rclpy\n"}, "the core imports rclpy"),
    "core imports transport": (
        {"ilc_ros.core.x": "from ilc_ros.transport import protocol\n"},
        "the core imports ilc_ros.transport"),
    "core imports a library outside its list": (
        {"ilc_ros.core.x": "import matplotlib.pyplot as plt\n"}, "the core imports matplotlib"),
    "transport imports a node": (
        {"ilc_ros.transport.x": "from ilc_ros.nodes import _common\n"},
        "transport imports ilc_ros.nodes"),
    "transport imports the runner": (
        {"ilc_ros.transport.x": "import ilc_ros.runner.cli\n"},
        "transport imports ilc_ros.runner"),
    "a node imports the runner": (
        {"ilc_ros.nodes.x": "def f():\n    from ilc_ros.runner.cli import main\n"},
        "nodes imports ilc_ros.runner"),
    "a room imports the testing room": (
        {"ilc_ros.runner.x": "def f():\n    from ilc_ros.testing.cpucap import cpu_cap\n"},
        "runner imports ilc_ros.testing.cpucap, which only tests and scripts may"),
    "a room imports a higher room": (
        {"ilc_ros.core.model.x": "from ilc_ros.core.sim import plant\n",
         "ilc_ros.core.sim.plant": ""},
        "core.model imports ['core.sim'], which docs/design.md does not allow it"),
    "a core room cycle": (
        {"ilc_ros.core.laws.a": "from ilc_ros.core.model import b\n",
         "ilc_ros.core.model.b": "from ilc_ros.core.laws import c\n", "ilc_ros.core.laws.c": ""},
        "room import cycle: core.laws -> core.model -> core.laws"),
    "a module cycle": (
        {"ilc_ros.live.a": "from ilc_ros.live import b\n",
         "ilc_ros.live.b": "import ilc_ros.live.a\n"},
        "module import cycle"),
    "a room cycle": (
        {"ilc_ros.live.a": "from ilc_ros.sweep import b\n",
         "ilc_ros.sweep.b": "from ilc_ros.live import c\n", "ilc_ros.live.c": ""},
        "room import cycle: live -> sweep -> live"),
}


@pytest.mark.parametrize("case", sorted(PLANTED))
def test_each_rule_fails_on_a_planted_violation(case: str) -> None:
    planted, expected = PLANTED[case]
    found = violations(planted)
    assert any(expected in line for line in found), found
    assert violations({**package_sources(), **planted}) != []  # and beside the real package


def test_what_the_core_may_import_passes() -> None:
    ok = {"ilc_ros.core.x": "import json\nimport numpy as np\nimport pinocchio\n"
                            "from scipy.signal import butter\n"
                            "from ilc_ros.core.protocol import events\n"}
    assert violations(ok) == []
