"""The layering rule, executable: the core imports no ROS, and imports only point down.

Layers (an arrow ``a ← b`` means b may import a): core ← vehicle ← scvx ← planning,
core ← diffusion ← composition ← planning, (vehicle, scvx, diffusion) ← data, planning ← ros,
core ← figures ← (ros, studies), anything but ros ← studies, everything ← bench ← cli (the top: its
command modules import lazily per command, ``test_lazy_imports.py``), and nothing imports ``cli``.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "difftraj_ros"

# What each subpackage may import from the package (besides itself).
ALLOWED = {
    "core": set(),
    "figures": {"core"},
    "vehicle": {"core"},
    "scvx": {"core", "vehicle"},
    "diffusion": {"core"},
    "composition": {"core", "diffusion"},
    "planning": {"core", "vehicle", "scvx", "diffusion", "composition"},
    "data": {"core", "vehicle", "scvx", "diffusion"},
    "ros": {"core", "vehicle", "scvx", "diffusion", "composition", "planning", "figures"},
    "studies": {"core", "vehicle", "scvx", "diffusion", "composition", "planning", "data", "figures"},
    "bench": {"core", "vehicle", "scvx", "diffusion", "composition", "planning", "data", "ros", "studies",
              "figures"},
    "cli": {"core", "vehicle", "scvx", "diffusion", "composition", "planning", "data", "ros", "studies", "bench",
            "figures"},
}
ROS_FREE = sorted(set(ALLOWED) - {"ros", "bench", "cli"})


def package_imports(path):
    """The ``difftraj_ros.<subpackage>`` names a module imports (any depth, lazy imports too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "difftraj_ros" and len(parts) > 1 and parts[1] in ALLOWED:
                found.add(parts[1])
    return found


def test_every_subpackage_is_in_the_rule():
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert subpackages == set(ALLOWED)


@pytest.mark.parametrize("subpackage", sorted(ALLOWED))
def test_imports_only_point_down(subpackage):
    wrong = {str(path.relative_to(PACKAGE)): sorted(package_imports(path) - ALLOWED[subpackage] - {subpackage})
             for path in sorted((PACKAGE / subpackage).rglob("*.py"))}
    assert {name: found for name, found in wrong.items() if found} == {}


def test_the_core_imports_without_ros():
    """Every module outside ``ros/`` imports with rclpy and the message packages blocked."""
    modules = [".".join(("difftraj_ros", *path.relative_to(PACKAGE).with_suffix("").parts))
               for sub in ROS_FREE for path in sorted((PACKAGE / sub).rglob("*.py"))]
    modules = [m.removesuffix(".__init__") for m in modules]
    blocked = ["rclpy", "difftraj_msgs", "std_msgs", "nav_msgs", "geometry_msgs", "sensor_msgs",
               "visualization_msgs", "diagnostic_msgs", "builtin_interfaces", "rosidl_runtime_py",
               "ament_index_python", "mcap_ros2"]
    script = (f"import sys\nfor name in {blocked!r}:\n    sys.modules[name] = None\n"
              f"import importlib\nfor module in {modules!r}:\n    importlib.import_module(module)\n"
              f"print('imported', {len(modules)})")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"imported {len(modules)}" in result.stdout


def _import_blocked(modules):
    blocked = ["rclpy", "difftraj_msgs", "std_msgs", "nav_msgs", "geometry_msgs", "sensor_msgs",
               "visualization_msgs", "diagnostic_msgs", "builtin_interfaces", "rosidl_runtime_py",
               "ament_index_python", "mcap_ros2", "rcl_interfaces", "lifecycle_msgs", "std_srvs"]
    script = (f"import sys\nfor name in {blocked!r}:\n    sys.modules[name] = None\n"
              f"import importlib\nfor module in {modules!r}:\n    importlib.import_module(module)\n"
              f"print('imported', {len(modules)})")
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)


def test_the_ros_free_modules_of_ros_import_without_ros():
    """The ``ros/`` modules whose docstring's first line says "(no ROS import)" (staging, plan gate, clock
    watch, configuration, parameters, ...) import with rclpy and the message packages blocked."""
    paths = [path for path in sorted((PACKAGE / "ros").glob("*.py"))
             if "(no ROS import)" in ast.get_docstring(ast.parse(path.read_text())).splitlines()[0]]
    assert len(paths) >= 6
    result = _import_blocked([f"difftraj_ros.ros.{path.stem}" for path in paths])
    assert result.returncode == 0, result.stderr[-3000:]


def test_the_check_catches_an_upward_import(tmp_path):
    module = tmp_path / "bad.py"
    module.write_text("from difftraj_ros.ros.planner_node import PlannerNode\n"
                      "def f():\n    from difftraj_ros.studies import figures\n")
    assert package_imports(module) == {"ros", "studies"}


def test_the_stand_in_publishers_do_not_load_torch():
    script = ("import sys\nimport difftraj_ros.ros.lander_state_publisher, difftraj_ros.ros.risk_map_publisher\n"
              "print(sorted(m for m in ('torch', 'cvxpy') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "[]"
