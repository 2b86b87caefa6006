"""The console scripts' entry points, a top-level module outside the ``difftraj_ros`` package so
that nothing is imported before the guard: a Ctrl-C at any moment of startup (the package's own
imports, ``import torch``, rclpy) ends the program quietly with exit code 0.

Once a node runs, :func:`~difftraj_ros.ros.runner.run_node` handles SIGINT and SIGTERM itself
(finish the callback in flight, close the log, exit 0).
"""

import importlib
import os
import signal
import sys


def _run(module):
    # During the imports a Ctrl-C is only noted: raised inside an extension's initialisation it
    # surfaced as an ImportError (numpy: "PyCapsule_Import could not import module datetime").
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    try:
        main = importlib.import_module(module).main
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        if interrupted:
            raise KeyboardInterrupt
        return main()
    except KeyboardInterrupt:   # before the node's own signal handling is in place
        # No node and no log exist yet. After a caught Ctrl-C a normal exit sometimes re-raised
        # SIGINT on the process (strace: kill(getpid(), SIGINT), exit -2) or aborted in
        # finalization (-6): leave without finalizing.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


def planner():
    return _run("difftraj_ros.ros.planner_node")


def replay():
    return _run("difftraj_ros.ros.replay")


def risk_map_publisher():
    return _run("difftraj_ros.ros.risk_map_publisher")


def lander_state_publisher():
    return _run("difftraj_ros.ros.lander_state_publisher")


if __name__ == "__main__":   # python -m difftraj_ros_launch NAME [ARGS...]
    name = sys.argv.pop(1)
    raise SystemExit(globals()[name]())
