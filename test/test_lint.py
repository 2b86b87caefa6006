"""Lint: ruff with the settings of ``ruff.toml`` (line limit, pyflakes, pycodestyle, import order)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_package_and_tests_pass_ruff():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.fail("ruff is not installed: install the package with its 'test' extra")
    result = subprocess.run([ruff, "check", "--no-cache", "difftraj_ros", "test"], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-2000:]


def test_functions_and_command_modules_stay_short():
    """No function over 60 lines (issue 27), and no ``cli/`` command module over 250 lines."""
    import ast

    package = REPO / "difftraj_ros"
    long = set()
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 60:
                long.add(f"{path.relative_to(package)}:{node.name}")
    assert not long, sorted(long)
    sizes = {path.name: len(path.read_text().splitlines()) for path in (package / "cli").glob("*.py")}
    assert max(sizes.values()) <= 250, sizes
