"""The package layers and their order: core <- bridge <- tools <- ros, without import circles.

Every import is read from the AST (inside functions too), so a lazy import cannot hide a
dependency. Layers (README, "Layout"):

- ``quadnn_core``: numpy maths (``test_core_has_no_ros_imports`` keeps it free of everything else);
- ``msg_bridge``: ROS messages <-> core types, bag encoding; rclpy only for its pure message
  helpers (``rclpy.serialization``, ``rclpy.parameter``), never a node;
- ``quadnn_tools``: the ROS-free tools (CLI, compare, sweep, replay check, bags, plots); no rclpy;
- ``quadnn_ros``: rclpy nodes, playback, the closed-loop runner.

The ROS interfaces (topic and node names) are written once, in ``msg_bridge/interfaces.py``:
no other first-party module (the packages, the launch file, the tests, the benchmarks) spells
one of them in a string literal (docstrings aside).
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


# -- the interfaces, written once -------------------------------------------------------------

INTERFACES = ROOT / "msg_bridge" / "interfaces.py"
LAUNCH = ROOT / "launch" / "closed_loop.launch.py"
#: First-party Python outside the four packages.
OTHER_FIRST_PARTY = ("launch", "test", "bench")
#: Where a name may be spelled besides the interfaces module: the controller's name is the
#: core's (it names its configuration errors; the core cannot import msg_bridge) and the
#: interfaces re-export it.
DECLARED_ELSEWHERE = {ROOT / "quadnn_core" / "control" / "settings.py": "controller node"}
#: What separates a name from its neighbours in a message, a YAML text or a ``-p`` argument.
_SEPARATORS = re.compile(r"[\s'\"\[\](),:=]+")


def interface_names() -> dict[str, str]:
    """Every topic name and node name (plain and ``/``-qualified) -> what it is."""
    from msg_bridge import interfaces as ifc

    out = {t.name: f"topic {t.name}" for t in ifc.TOPICS}
    out.update({ifc.resolve(t.name): f"topic {t.name}" for t in ifc.TOPICS})
    for what, node in (("controller node", ifc.CONTROLLER_NODE), ("sim node", ifc.SIM_NODE),
                       ("recorder node", ifc.RECORDER_NODE), ("replay node", ifc.REPLAY_NODE)):
        out[node] = out[ifc.fully_qualified(node)] = what
    return out


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) \
                and node.body and isinstance(node.body[0], ast.Expr) \
                and isinstance(node.body[0].value, ast.Constant):
            out.add(id(node.body[0].value))
    return out


def spelled_names(path: Path, names: dict[str, str]) -> list[tuple[int, str]]:
    """``(line, name)`` of every string literal (not a docstring) of ``path`` that contains one
    of ``names`` as a word."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    docs = _docstrings(tree)
    return [(node.lineno, word) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
            and id(node) not in docs
            for word in sorted(set(_SEPARATORS.split(node.value)) & set(names))]


def _first_party_python() -> list[Path]:
    files = [p for d in (*LAYERS, *OTHER_FIRST_PARTY) for p in sorted((ROOT / d).rglob("*.py"))]
    return [*files, ROOT / "setup.py"]


def test_topic_and_node_names_are_spelled_only_in_the_interfaces_module() -> None:
    # Given every first-party Python file but msg_bridge/interfaces.py, then none spells a topic
    # or node name of the interfaces; the controller's name is the core's, re-exported.
    from msg_bridge import interfaces as ifc
    from quadnn_core.control import settings

    names = interface_names()
    files = [p for p in _first_party_python() if p != INTERFACES]
    assert LAUNCH in files and ROOT / "test" / "ros_helpers_controller.py" in files
    bad = [f"{p.relative_to(ROOT)}:{line}: spells the {names[word]} ({word!r}) instead of "
           "importing it from msg_bridge.interfaces"
           for p in files for line, word in spelled_names(p, names)
           if names[word] != DECLARED_ELSEWHERE.get(p)]
    assert not bad, "\n".join(bad)
    assert ifc.CONTROLLER_NODE is settings.NODE_NAME
    # ... while the interfaces module spells every other one (it is where they live)
    here = {word for _line, word in spelled_names(INTERFACES, names)}
    assert {t.name for t in ifc.TOPICS} | {ifc.SIM_NODE, ifc.RECORDER_NODE,
                                           ifc.REPLAY_NODE} <= here


def test_the_name_check_catches_a_spelled_name_but_not_a_docstring(tmp_path: Path) -> None:
    # Given a module that mentions a topic in its docstring and spells names in a message, a
    # -p argument and a constant, then those three literals are reported, the docstring not.
    from msg_bridge import interfaces as ifc

    probe = tmp_path / "probe.py"
    probe.write_text(f'"""Reads {ifc.POSE.name}."""\n'
                     f'MSG = "no pose on {ifc.POSE.name} yet"\n'
                     f'ARG = "wait_for_publishers:=[\'{ifc.WRENCH.name}\']"\n'
                     f'NODE = "{ifc.SIM_NODE}"\n')
    found = spelled_names(probe, interface_names())
    assert sorted(found) == [(2, ifc.POSE.name), (3, ifc.WRENCH.name), (4, ifc.SIM_NODE)]


def test_the_launch_file_takes_its_names_from_the_interfaces_module() -> None:
    # Given the launch file, then it imports the node names and the controller's outputs from
    # msg_bridge.interfaces (and, by the test above, spells none of them).
    imported = {mod for _line, mod in _imports(LAUNCH)}
    for name in ("CONTROLLER_NODE", "SIM_NODE", "RECORDER_NODE", "CONTROLLER_OUTPUTS"):
        assert f"msg_bridge.interfaces.{name}" in imported, name
