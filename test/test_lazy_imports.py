"""A cold solve starts fast: ``import difftraj_ros.scvx`` (and its solver and reference modules) and
``difftraj solve`` without ``--warm-start diffusion`` load neither torch nor ROS (torch alone took
1.4 s of the command's 2.0 s before the CLI imported its option names from torch-free modules); nor does
``--warm-start diffusion`` with its default model, the numpy student."""

import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("torch", "rclpy", "cvxpy")
CONFIG = Path(__file__).resolve().parents[1] / "config"


def loaded_after(code):
    """The modules of :data:`HEAVY` loaded after running ``code`` in a fresh interpreter."""
    script = f"import sys\n{code}\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout.strip().splitlines()[-1]


CLI_MODULES = sorted("difftraj_ros.cli." + path.stem for path in (CONFIG.parent / "difftraj_ros" / "cli").glob("*.py")
                     if path.stem not in ("__init__", "__main__"))


@pytest.mark.parametrize("module", ["difftraj_ros.scvx", "difftraj_ros.scvx.solver", "difftraj_ros.scvx.reference",
                                    "difftraj_ros.cli", *CLI_MODULES])
def test_importing_loads_no_torch_or_ros(module):
    assert loaded_after(f"import {module}") == "[]"


def test_every_command_module_is_checked():
    assert {"difftraj_ros.cli.solve", "difftraj_ros.cli.bench", "difftraj_ros.cli.node"} <= set(CLI_MODULES)


def test_building_every_subcommand_parser_loads_no_torch_or_ros():
    """``difftraj --help`` and any subcommand's parsing: every command module registered, no handler run."""
    code = ("from difftraj_ros.cli import build_parser\n"
            "build_parser().parse_args(['bench', 'planner', '--n', '1'])")
    assert loaded_after(code) == "[]"


def test_a_cold_cli_solve_loads_no_torch_or_ros():
    code = (f"from difftraj_ros.cli import main\n"
            f"assert main(['solve', {str(CONFIG / 'default_problem.json')!r}]) == 0")
    assert loaded_after(code) == "[]"


def test_a_diffusion_warm_started_cli_solve_loads_no_torch_or_ros():
    """The default model of ``solve --warm-start diffusion`` is the numpy student (eps_student.npz)."""
    code = (f"from difftraj_ros.cli import main\n"
            f"assert main(['solve', {str(CONFIG / 'default_problem.json')!r}, '--warm-start', 'diffusion']) == 0")
    assert loaded_after(code) == "[]"


def test_the_check_sees_torch():
    assert loaded_after("import difftraj_ros.composition.mcmc") == "['torch']"
