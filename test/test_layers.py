"""The package layers and their order: core <- bridge <- tools <- ros, without import circles.

Every import is read from the AST (inside functions too), so a lazy import cannot hide a
dependency. Layers (README, "Layout"):

- ``quadnn_core``: numpy maths (``test_core_has_no_ros_imports`` keeps it free of everything else);
- ``msg_bridge``: ROS messages <-> core types, bag encoding; rclpy only for its pure message
  helpers (``rclpy.serialization``, ``rclpy.parameter``), never a node;
- ``quadnn_tools``: the ROS-free tools (CLI, compare, sweep, replay check, bags, plots); no rclpy;
- ``quadnn_ros``: rclpy nodes, playback, the closed-loop runner.
"""

from __future__ import annotations

import ast
import re
import subprocess
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("quadnn_core", "msg_bridge", "quadnn_tools", "quadnn_ros")
#: rclpy modules a layer may import (None: any).
RCLPY_ALLOWED: dict[str, frozenset[str] | None] = {
    "quadnn_core": frozenset(),
    "msg_bridge": frozenset({"rclpy.serialization", "rclpy.parameter"}),
    "quadnn_tools": frozenset(),
    "quadnn_ros": None,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every absolute import, and each ``from X import name`` as
    ``X.name`` too (a submodule imported by name)."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
            out.extend((node.lineno, f"{node.module}.{a.name}") for a in node.names)
    return out


def _files(layer: str) -> list[Path]:
    return sorted((ROOT / layer).rglob("*.py"))


def _graph() -> dict[str, set[str]]:
    """First-party module -> the first-party modules it imports."""
    modules = {_module_name(p): p for layer in LAYERS for p in _files(layer)}
    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in modules.items():
        for _line, mod in _imports(path):
            if mod in modules and mod != name:
                graph[name].add(mod)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_violations(layer: str, path: Path) -> list[str]:
    rank = LAYERS.index(layer)
    allowed = RCLPY_ALLOWED[layer]
    bad = []
    for line, mod in _imports(path):
        top = mod.split(".", 1)[0]
        if top in LAYERS and LAYERS.index(top) > rank:
            bad.append(f"{path.relative_to(ROOT)}:{line}: imports {mod} (a higher layer)")
        if top == "rclpy" and allowed is not None and \
                not any(mod == a or mod.startswith(a + ".") for a in allowed):
            bad.append(f"{path.relative_to(ROOT)}:{line}: imports {mod} (rclpy in {layer})")
    return bad


@pytest.mark.parametrize("layer", LAYERS)
def test_each_layer_imports_only_the_layers_below_it(layer: str) -> None:
    # Given every module of a layer, when its imports are walked, then none reaches upwards.
    files = _files(layer)
    assert files, f"{layer} has no modules"
    bad = [v for p in files for v in layer_violations(layer, p)]
    assert not bad, "\n".join(bad)


def test_the_first_party_modules_import_no_circle() -> None:
    # Given the import graph of all four packages, then it has no cycle.
    cycles = _cycles(_graph())
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_checks_catch_an_upward_import_and_a_circle(tmp_path: Path) -> None:
    # Given a synthetic upward import and a synthetic circle, then both are reported.
    mod = ROOT / "quadnn_tools" / "_synthetic_layer_probe.py"
    try:
        mod.write_text("def f():\n    from quadnn_ros.playback import play_bag\n")
        assert layer_violations("quadnn_tools", mod)
    finally:
        mod.unlink()
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_code_cites_only_documents_in_the_repository() -> None:
    # Given every tracked source and params file, then none cites the design notes that live
    # outside the repository (docs/design.md is the design document).
    tracked = subprocess.run(["git", "ls-files", "*.py", "*.yaml", "*.md"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    assert (ROOT / "docs" / "design.md").is_file()
    bad = [f"{rel}:{i}" for rel in tracked if (ROOT / rel).is_file()
           for i, line in enumerate((ROOT / rel).read_text(encoding="utf-8").splitlines(), 1)
           if "DESIGN.md" in line and rel != "test/test_layers.py"]
    assert not bad, "cites DESIGN.md (not in the repository): " + ", ".join(bad)


#: Where a controller's name may be compared: its registry and the controllers' own modules.
NAME_BRANCH_ALLOWED = ("quadnn_core/controllers/",)
CONTROLLER_NAMES = ("nn", "nn_off", "ia", "gnn")
_BRANCH = re.compile(
    r"""(==|!=|\bin\b|\bis\b)\s*\(?\s*["'](""" + "|".join(CONTROLLER_NAMES) + r""")["']"""
    r"""|["'](""" + "|".join(CONTROLLER_NAMES) + r""")["']\s*(==|!=)""")


def test_no_code_outside_the_controllers_branches_on_a_controller_name() -> None:
    # Given every first-party module outside the controllers package, then none compares a
    # value with a controller's name (the contract and the registry answer such questions).
    tracked = subprocess.run(["git", "ls-files", *LAYERS], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    bad = []
    for rel in tracked:
        if not rel.endswith(".py") or rel.startswith(NAME_BRANCH_ALLOWED):
            continue
        for i, line in enumerate((ROOT / rel).read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if _BRANCH.search(code):
                bad.append(f"{rel}:{i}: {line.strip()}")
    assert not bad, "branching on a controller name outside quadnn_core/controllers:\n" + \
        "\n".join(bad)


@pytest.mark.parametrize("line", ['if kind == "gnn":', "x = 1 if name != 'ia' else 2",
                                  'if law in ("nn", "ia"):', 'ok = "nn_off" == kind'])
def test_the_branch_check_catches_a_comparison_with_a_name(line: str) -> None:
    assert _BRANCH.search(line)
