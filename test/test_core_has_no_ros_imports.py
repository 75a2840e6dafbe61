"""quadnn_core imports numpy and the standard library only (STYLE practice 1).

The check walks the AST of every module, so an import inside a function, a ``try`` block or an
``if TYPE_CHECKING:`` block is caught as well as a top-level one.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

CORE_DIR = Path(__file__).resolve().parent.parent / "quadnn_core"

ROS_MODULES = frozenset({"rclpy", "rosidl_runtime_py", "msg_bridge", "quadnn_ros"})
ALLOWED_THIRD_PARTY = frozenset({"numpy"})
CORE_PACKAGE = "quadnn_core"


def _imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    """Return ``(line, dotted module name)`` for every absolute import in ``tree``."""
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module is not None:
            found.append((node.lineno, node.module))
        # Relative imports (level > 0) stay inside quadnn_core by construction.
    return found


def _reason_forbidden(module: str) -> str | None:
    top = module.split(".", 1)[0]
    if top in ROS_MODULES or top.endswith(("_msgs", "_srvs")):
        return "ROS import"
    if top == CORE_PACKAGE or top in ALLOWED_THIRD_PARTY or top in sys.stdlib_module_names:
        return None
    return "not numpy, stdlib or quadnn_core"


def find_forbidden_imports(source: str, filename: str) -> list[str]:
    """Return one ``file:line: import X (reason)`` entry per forbidden import in ``source``."""
    tree = ast.parse(source, filename=filename)
    violations = []
    for line, module in _imported_modules(tree):
        reason = _reason_forbidden(module)
        if reason is not None:
            violations.append(f"{filename}:{line}: import {module} ({reason})")
    return violations


def _core_files() -> list[Path]:
    return sorted(CORE_DIR.rglob("*.py"))


def test_core_package_exists_with_modules() -> None:
    # Given the repository layout, when we list the core, then there is something to check.
    assert (CORE_DIR / "__init__.py").is_file(), f"missing {CORE_DIR / '__init__.py'}"


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: str(p.relative_to(CORE_DIR)))
def test_core_module_imports_only_numpy_and_stdlib(path: Path) -> None:
    # Given a core module, when its imports are walked, then none is ROS or third-party.
    violations = find_forbidden_imports(path.read_text(encoding="utf-8"), str(path))
    assert not violations, "quadnn_core must import numpy and stdlib only:\n" + "\n".join(
        violations
    )


@pytest.mark.parametrize(
    ("source", "module"),
    [
        ("from rclpy.node import Node\n", "rclpy.node"),
        ("import geometry_msgs.msg\n", "geometry_msgs.msg"),
        ("def f():\n    from std_srvs.srv import Trigger\n", "std_srvs.srv"),
        (
            "try:\n    import rosidl_runtime_py\nexcept ImportError:\n    pass\n",
            "rosidl_runtime_py",
        ),
        ("from msg_bridge import pose\n", "msg_bridge"),
        ("import quadnn_tools.cli\n", "quadnn_tools.cli"),
        ("import yaml\n", "yaml"),
        ("import matplotlib.pyplot as plt\n", "matplotlib.pyplot"),
    ],
)
def test_checker_flags_forbidden_import(source: str, module: str) -> None:
    # Given a synthetic forbidden import, when checked, then it is reported with its line.
    violations = find_forbidden_imports(source, "synthetic.py")
    assert len(violations) == 1
    assert f"import {module} (" in violations[0]
    assert violations[0].startswith("synthetic.py:")


def test_checker_flags_ros_node_and_message_imports_together() -> None:
    # Given the two imports a node module would start with, when checked, then both are flagged.
    source = "from rclpy.node import Node\nimport geometry_msgs.msg\n"
    violations = find_forbidden_imports(source, "node_like.py")
    assert violations == [
        "node_like.py:1: import rclpy.node (ROS import)",
        "node_like.py:2: import geometry_msgs.msg (ROS import)",
    ]


def test_checker_accepts_numpy_stdlib_and_core_imports() -> None:
    # Given allowed imports, when checked, then nothing is flagged.
    source = (
        "from __future__ import annotations\n"
        "import math\nfrom dataclasses import dataclass\n"
        "import numpy as np\nfrom numpy.typing import NDArray\n"
        "from quadnn_core.so3 import skew\nfrom . import types\n"
    )
    assert find_forbidden_imports(source, "ok.py") == []
