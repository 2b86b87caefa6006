"""``scvx/`` is a DAG: no module of the solver imports, at any depth, one that imports it back
(the backends import :mod:`subproblem`; the factory that picks them lives in :mod:`solver`)."""

import ast
from pathlib import Path

import difftraj_ros.scvx

PACKAGE = Path(difftraj_ros.scvx.__file__).parent
PREFIX = "difftraj_ros.scvx."


def scvx_imports(path):
    """The ``scvx`` modules ``path`` imports (lazy imports too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(PREFIX):
            found.add(node.module[len(PREFIX):])
        elif isinstance(node, ast.ImportFrom) and node.module == "difftraj_ros.scvx":
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name[len(PREFIX):] for a in node.names if a.name.startswith(PREFIX))
    return found


def cycles(graph):
    """Every module that can reach itself through ``graph`` (``{module: set of modules}``)."""
    def reach(start):
        seen, stack = set(), list(graph.get(start, ()))
        while stack:
            node = stack.pop()
            if node not in seen:
                seen.add(node)
                stack.extend(graph.get(node, ()))
        return seen
    return sorted(m for m in graph if m in reach(m))


def test_scvx_imports_form_a_dag():
    graph = {path.stem: scvx_imports(path) for path in PACKAGE.glob("*.py") if path.stem != "__init__"}
    assert graph["clarabel_backend"] == graph["cvxpy_backend"] == {"subproblem", "keep_outs"}
    assert graph["keep_outs"] == set()   # the keep-out rows both backends state
    assert cycles(graph) == []


def test_the_check_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == ["a", "b"]
