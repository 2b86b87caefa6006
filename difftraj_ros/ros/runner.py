"""Running nodes: one as a console script (ROS arguments, clean shutdown on SIGINT/SIGTERM), or
several on one executor in this process (:func:`in_process_graph`: the demo, the benchmark).

A signal only sets a flag; the node finishes the callback in flight (a plan, a log write) and is
then destroyed, which closes its MCAP log, so a stopped node leaves a complete file. A node with
``begin_shutdown()`` (the planner) is first asked to stop its requests in flight, and the executor
spins on until it has (at most :data:`SHUTDOWN_GRACE_S`): so an action goal in flight gets its
aborted result before the server goes away. :func:`refuse_second_node` refuses a node whose name is
taken in the graph.
"""

import signal
import sys
import threading
import time
from contextlib import contextmanager

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from difftraj_ros.core.validation import ConfigError

# ValueError covers ModelFileError (diffusion.checkpoint), so the stand-in publishers need not import torch.
STARTUP_ERRORS = (ConfigError, ParameterException, ValueError, OSError)
SHUTDOWN_GRACE_S = 10.0   # how long a stopping node may spin to finish its requests in flight
# A node refusing a second one of its name looks this long (from construction, before configure: its log lines
# would precede the one-line refusal): on the loaded 2 cores another process's node took 2-3 s to appear.
DISCOVERY_S = 3.0


def wants_help(argv):
    """Whether ``-h``/``--help`` is among the arguments before ``--ros-args``."""
    user = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    return any(arg in ("-h", "--help") for arg in user)


def run_node(factory, argv=None, parse_args=None, check=None, executor_factory=SingleThreadedExecutor,
             help_text=None):
    """Create ``factory(context=..., [options])`` and spin it until a signal or ``node.finished``.

    ``argv``: the arguments after the program name (default ``sys.argv[1:]``); ROS arguments
    (``--ros-args ...``) go to rclpy, the rest to ``parse_args`` (a callable returning options
    passed as ``options=``), if given. ``check(argv)`` (optional) may raise ConfigError before
    rclpy reads the arguments (bad parameter files). ``executor_factory(context)`` makes the
    executor. ``help_text()`` is printed for ``-h``/``--help`` (exit 0, no ROS started). Returns the
    exit code: 0, or 2 when the node refuses its parameters or files at startup (the reason is
    printed on one line).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if wants_help(argv):
        print(help_text() if help_text is not None else "usage: [--ros-args -p name:=value ...]")
        return 0
    if check is not None:   # before rcl parses the arguments (it reads the parameter files)
        try:
            check(argv)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    try:
        user_args = remove_ros_args(["_"] + argv)[1:]
    except RuntimeError as exc:   # rcl's RCLInvalidROSArgsError: e.g. "-p name:=" without a value
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    extra = {}
    if parse_args is not None:
        extra["options"] = parse_args(user_args)
    elif user_args:
        print(f"error: unexpected arguments {user_args}; set parameters with --ros-args -p name:=value",
              file=sys.stderr)
        return 2
    context = rclpy.Context()
    rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        try:
            node = factory(context=context, **extra)
        except STARTUP_ERRORS as exc:
            print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        executor = executor_factory(context=context)
        executor.add_node(node)
        while not stop.is_set() and context.ok() and not getattr(node, "finished", False):
            executor.spin_once(timeout_sec=0.1)
        wind_down(node, executor, context)
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def wind_down(node, executor, context):
    """Let ``node`` finish its requests in flight (``begin_shutdown()`` returns when it has), spinning."""
    begin = getattr(node, "begin_shutdown", None)
    if begin is None or not context.ok():
        return
    settled, deadline = begin(), time.monotonic() + SHUTDOWN_GRACE_S
    while not settled() and time.monotonic() < deadline and context.ok():
        executor.spin_once(timeout_sec=0.05)


def refuse_second_node(node, created):
    """Raise ConfigError (after destroying ``node``) when another node of its name and namespace is in the
    graph, looking until :data:`DISCOVERY_S` after ``created`` (monotonic s), as nav2 refuses to start twice
    under one name: both would serve every request under that name."""
    me, until = (node.get_name(), node.get_namespace()), created + DISCOVERY_S
    while True:
        if node.get_node_names_and_namespaces().count(me) > 1:   # the graph lists this node too
            fqn = node.get_fully_qualified_name()
            domain = node.context.get_domain_id()
            node.destroy_node()
            raise ConfigError("node", f"another node named {fqn} is already running in ROS domain {domain}: "
                                      "stop it, or start this one under another name (--ros-args -r __node:=NAME "
                                      "or -r __ns:=/NAMESPACE: its topics, services and action move with it)")
        if time.monotonic() >= until:
            return
        time.sleep(0.05)


def node_help(program, doc, parameters=""):
    """``--help`` text of a node's console script: usage, its module docstring, ``parameters``."""
    usage = f"usage: {program} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]"
    return "\n\n".join(part for part in (usage, doc.strip(), parameters) if part)


@contextmanager
def in_process_graph():
    """``(context, executor)``: a fresh initialised Context and a single-threaded executor on it;
    every node added to the executor is destroyed on exit, then the context is shut down."""
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        for node in executor.get_nodes():
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        context.try_shutdown()
