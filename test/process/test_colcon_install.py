"""``ros2 run difftraj_ros planner`` checked without the ros2 CLI: colcon (from PyPI) builds
msg_schemas and the package into a temporary workspace, and the installed
``lib/difftraj_ros/planner`` executable starts from that install and stops cleanly on SIGTERM."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import domain_coordinator
import pytest

pytest.importorskip("colcon_core", reason="colcon is in the test extra: pip install -e '.[test]'")

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.process, pytest.mark.slow]


def test_colcon_builds_the_package_and_the_installed_planner_runs(tmp_path):
    prefix = Path(sys.prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH") or str(prefix),
               PATH=f"{prefix / 'bin'}:{os.environ['PATH']}")
    colcon = shutil.which("colcon", path=env["PATH"])
    build = subprocess.run([colcon, "build", "--base-paths", str(REPO / "msg_schemas"), str(REPO),
                            "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    install = tmp_path / "install"
    planner = install / "difftraj_ros" / "lib" / "difftraj_ros" / "planner"
    assert planner.is_file() and os.access(planner, os.X_OK)
    assert (install / "difftraj_ros" / "share" / "difftraj_ros" / "config" / "planner.yaml").is_file()

    # What `source install/setup.bash` would set, for the two packages of this workspace.
    site = "lib/python3.11/site-packages"
    with domain_coordinator.domain_id() as domain:
        run_env = dict(env, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="OFF", PYTHONUNBUFFERED="1",
                       PYTHONPATH=f"{install / 'difftraj_ros' / site}:{install / 'difftraj_msgs' / site}",
                       LD_LIBRARY_PATH=f"{install / 'difftraj_msgs' / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}",
                       AMENT_PREFIX_PATH=":".join([str(install / "difftraj_ros"), str(install / "difftraj_msgs"),
                                                   env["AMENT_PREFIX_PATH"]]))
        where = subprocess.run([sys.executable, "-c", "import difftraj_ros, difftraj_msgs; "
                                "print(difftraj_ros.__file__); print(difftraj_msgs.__file__)"],
                               cwd=tmp_path, env=run_env, capture_output=True, text=True, timeout=120)
        assert where.stdout.count(str(install)) == 2, where.stdout + where.stderr   # the installed copies
        log = tmp_path / "planner.log"
        with open(log, "w") as out:
            process = subprocess.Popen([str(planner), "--ros-args", "-p", f"mcap_dir:={tmp_path / 'log'}",
                                        "-p", "max_refinements:=3"],
                                       cwd=tmp_path, env=run_env, stdout=out, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 120
            while "up to 3 solves" not in log.read_text():
                assert process.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
                time.sleep(0.1)
            process.send_signal(signal.SIGTERM)
            assert process.wait(timeout=30) == 0, log.read_text()[-3000:]
            assert len(list((tmp_path / "log").glob("planner_*.mcap"))) == 1
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
