"""The planner as a process and across runs: replaying a log reproduces its plan, the ``planner``
executable starts and stops cleanly on a signal (complete MCAP log), refuses bad parameters,
a SIGKILLed planner's log is recovered by ``difftraj mcap recover``, and ``difftraj demo`` runs.

Subprocesses run with discovery off on a domain id reserved by ``domain_coordinator``.
"""

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import domain_coordinator
import numpy as np
import pytest
import torch
from difftraj_msgs.msg import LanderState
from log_readers import read_everywhere
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_support import spin_until

from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.demo import BUNDLED_BAG
from difftraj_ros.ros.inputs import STATE
from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, RISK_MAP
from difftraj_ros.ros.mcap_reader import TruncatedLogError, decode, has_footer, read_messages
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.ros.replay import BagReplayer
from difftraj_ros.vehicle.problem import Problem

REPO = Path(__file__).resolve().parents[2]
# One torch thread: on 2 shared cores a second thread mostly waits for the other developer's work.
FAST = {"candidates": 16, "max_refinements": 3, "deadline_s": 120.0, "replan_rate_hz": 0.0, "torch_threads": 1,
        "site_selection": "composition", "risk_threshold": 0.2}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# --- helpers -------------------------------------------------------------------------------------

def make_planner(context, pipeline, mcap_dir, namespace="", **parameters):
    overrides = {**FAST, "mcap_dir": str(mcap_dir), **parameters}
    return PlannerNode(pipeline=pipeline, context=context, namespace=namespace,
                       parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def only_log(directory):
    logs = sorted(Path(directory).glob("*.mcap"))
    assert len(logs) == 1, f"expected one .mcap in {directory}, found {logs}"
    return logs[0]


def topics_of(path):
    return [m.topic for m in read_messages(path)]


def logged_trajectory(path):
    """``(trajectory, t_f)`` of the one /planner/trajectory message of a closed log."""
    [logged] = [m for m in read_messages(path) if m.topic.endswith("/planner/trajectory")]
    return messages.trajectory_from_msg(decode(logged))


def ros_env(domain, discovery="OFF"):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=discovery, ROS_DOMAIN_ID=str(domain),
               AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH") or sys.prefix, PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def start(args, domain, out_dir, name="proc", discovery="OFF"):
    """Popen ``python args...`` in the repository with stdout/stderr going to files in ``out_dir``
    (``discovery``: ROS_AUTOMATIC_DISCOVERY_RANGE; LOCALHOST where two processes talk)."""
    stdout = open(out_dir / f"{name}.out", "w")
    stderr = open(out_dir / f"{name}.err", "w")
    try:
        process = subprocess.Popen([sys.executable, *map(str, args)], cwd=REPO, env=ros_env(domain, discovery),
                                   stdout=stdout, stderr=stderr, text=True)
    finally:
        stdout.close()
        stderr.close()
    process.out_path, process.err_path = out_dir / f"{name}.out", out_dir / f"{name}.err"
    return process


def output(process):
    return process.out_path.read_text(), process.err_path.read_text()


def wait_for(condition, timeout, process=None):
    """Poll ``condition()`` every 50 ms; False on timeout or once ``process`` has exited."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline or (process is not None and process.poll() is not None):
            return condition()
        time.sleep(0.05)
    return True


def finish(process, timeout):
    """Wait for ``process``; kill it (and fail) if it does not exit in ``timeout`` s."""
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        out, err = output(process)
        pytest.fail(f"process did not exit within {timeout} s\nstdout:\n{out}\nstderr:\n{err[-3000:]}")


@pytest.fixture
def domain():
    with domain_coordinator.domain_id() as domain_id:
        yield domain_id


@pytest.fixture
def torch_threads_restored():
    """PlannerNode sets torch's process-wide thread count: put it back for the tests after this one."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


# --- 1. replaying a planner's log reproduces its plan --------------------------------------------

def test_a_namespaced_planner_replaying_its_own_log_on_sim_time_reproduces_its_plan(
        executor, ros_context, bundled_pipeline, obstacle_map, tmp_path, torch_threads_restored):
    planner_a = make_planner(ros_context, bundled_pipeline, tmp_path / "a", namespace="lander1")
    feeder = Node("feeder", namespace="lander1", context=ros_context)
    state_pub = feeder.create_publisher(LanderState, LANDER_STATE, 10)
    map_pub = feeder.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
    executor.add_node(planner_a)
    executor.add_node(feeder)
    assert wait_for(lambda: state_pub.get_subscription_count() and map_pub.get_subscription_count(), 10.0)
    now = feeder.get_clock().now().to_msg()
    map_pub.publish(messages.risk_map_to_msg(obstacle_map, now, "map"))
    state_pub.publish(messages.state_to_msg(Problem().x0, now, "map"))
    assert spin_until(executor, lambda: planner_a.inputs.holds())
    plan_a = planner_a.plan_now()
    assert plan_a.status.accepted, plan_a.message
    planner_a.close_log()
    log_a = only_log(tmp_path / "a")
    assert {"/lander1/lander/state", "/lander1/landing/risk_map", "/lander1/planner/trajectory"} <= set(
        topics_of(log_a))   # the resolved names
    trajectory_a, t_f_a = logged_trajectory(log_a)
    assert np.array_equal(trajectory_a, plan_a.trajectory)
    for node in (planner_a, feeder):   # only B listens from now on
        executor.remove_node(node)
        node.destroy_node()

    # B follows the bag's /clock: with the default 1 s state timeout the recorded stamps are fresh.
    planner_b = make_planner(ros_context, bundled_pipeline, tmp_path / "b", namespace="lander1",
                             use_sim_time=True, state_timeout_s=1.0)
    replay_node = Node("replayer", context=ros_context)
    replayer = BagReplayer(replay_node, log_a, rate=5.0, clock=True)   # default: inputs only, not B's outputs
    assert sorted(p.topic_name for p in replayer.publishers) == ["/lander1/lander/state",
                                                                  "/lander1/landing/risk_map"]
    # The state is volatile: let the replayer's publishers match B before playback starts (first spin).
    assert wait_for(lambda: all(p.get_subscription_count() == 1 for p in replayer.publishers), 10.0)
    executor.add_node(planner_b)
    executor.add_node(replay_node)
    assert spin_until(executor, lambda: replayer.finished and planner_b.inputs.holds(), timeout=20.0)
    assert replayer.published == 2
    assert planner_b.inputs.latest(STATE).msg.header.stamp == now   # the recorded input, not a fresh one
    plan_b = planner_b.plan_now()
    assert plan_b.status.accepted, plan_b.message
    assert plan_b.status == plan_a.status and plan_b.selected == plan_a.selected
    planner_b.close_log()

    log_b = only_log(tmp_path / "b")
    assert "/lander1/planner/trajectory" in topics_of(log_b)
    trajectory_b, t_f_b = logged_trajectory(log_b)
    assert trajectory_b.shape == trajectory_a.shape
    np.testing.assert_allclose(trajectory_b, trajectory_a, rtol=0, atol=1e-6)
    assert abs(t_f_b - t_f_a) <= 1e-6


# --- 2. the planner executable stops cleanly on a signal -----------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_the_planner_executable_stops_cleanly_on_a_signal(domain, tmp_path, sig):
    log_dir = tmp_path / "log"
    process = start(["-m", "difftraj_ros.ros.planner_node", "--ros-args", "-p", f"mcap_dir:={log_dir}",
                     "-p", "replan_rate_hz:=0.0", "-p", "max_refinements:=3"], domain, tmp_path, "planner")
    try:
        started = wait_for(lambda: any(log_dir.glob("*.mcap")) or "planning:" in "".join(output(process)),
                           60.0, process)
        assert started and process.poll() is None, "planner did not start: {}\n{}".format(*output(process))
        # The log file is opened just before the "planning:" line: give the line a moment, so
        # the signal usually arrives while spinning (one during construction must work as well).
        wait_for(lambda: "planning:" in "".join(output(process)), 10.0, process)
        process.send_signal(sig)
        assert finish(process, 20.0) == 0, output(process)[1][-3000:]
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert "up to 3 solves" in "".join(output(process))   # the -p overrides took effect
    log = only_log(log_dir)
    assert has_footer(log)
    assert list(read_messages(log)) == []   # no inputs, no plans: a complete, empty log


# Once failed: a Ctrl-C inside numpy's C initialisation surfaced as an ImportError (now only noted
# during the imports), and the interpreter's exit re-raised a caught one (exit -2/-6; now os._exit).
# Not covered: the first ~50-80 ms, where the interpreter itself starts (site, runpy): docs/planner_node.md.
@pytest.mark.parametrize("delay_s", [0.3, 0.8, 1.5, 2.5, 3.0, 4.0])
def test_sigint_at_any_moment_of_startup_exits_0_with_at_most_one_line(domain, tmp_path, delay_s):
    # as the installed console script runs it (setup.py: planner = difftraj_ros_launch:planner)
    process = start(["-m", "difftraj_ros_launch", "planner", "--ros-args",
                     "-p", f"mcap_dir:={tmp_path / 'log'}", "-p", "replan_rate_hz:=0.0"], domain, tmp_path, "planner")
    time.sleep(delay_s)
    process.send_signal(signal.SIGINT)
    code = finish(process, 60.0)
    out, err = output(process)
    assert code == 0 and "Traceback" not in err and len((out + err).strip().splitlines()) <= 1, (code, out, err)


@pytest.mark.parametrize("script", ["planner", "replay", "risk_map_publisher", "lander_state_publisher"])
def test_every_console_script_has_help(domain, tmp_path, script):
    process = start(["-m", "difftraj_ros_launch", script, "--help"], domain, tmp_path, script)
    assert finish(process, 60.0) == 0, output(process)
    out, err = output(process)
    assert out.startswith("usage: ") and not err, (out, err)


# --- 3. bad parameters at startup ----------------------------------------------------------------

@pytest.mark.parametrize("parameter", ["candidates:=0", "sampler:=euler", "mcap_dir:="])
def test_the_planner_executable_refuses_bad_parameters(domain, tmp_path, parameter):
    process = start(["-m", "difftraj_ros.ros.planner_node", "--ros-args", "-p", parameter,
                     "-p", f"mcap_dir:={tmp_path / 'log'}"], domain, tmp_path, "planner")
    assert finish(process, 60.0) == 2, output(process)
    _, err = output(process)
    name = parameter.split(":=")[0]
    assert name in err and err.count("\n") == 1 and err.startswith("error: "), err   # one line
    assert not list(tmp_path.glob("log/*.mcap"))   # refused before opening a log


@pytest.mark.parametrize("content", [b"not a model", None], ids=["text", "truncated"])
def test_a_bad_model_file_ends_startup_with_one_short_line(domain, tmp_path, content):
    model = tmp_path / "model.pt"
    bundled = REPO / "difftraj_ros" / "models" / "default.pt"
    model.write_bytes(content if content is not None else bundled.read_bytes()[:3000])
    process = start(["-m", "difftraj_ros.ros.planner_node", "--ros-args", "-p", f"model_path:={model}",
                     "-p", f"mcap_dir:={tmp_path / 'log'}"], domain, tmp_path, "planner")
    assert finish(process, 60.0) == 2, output(process)
    _, err = output(process)
    assert err.startswith("error: model_path: ") and str(model) in err and err.count("\n") == 1, err
    assert len(err) <= 300, err   # not torch's paragraph


@pytest.mark.parametrize("text, expected", [
    ("planner:\n  ros__parameters: {candidtes: 8}\n", "unknown parameter 'candidtes'"),
    ("other_node:\n  ros__parameters: {candidates: 8}\n", "no section for node /planner"),
    ("planner:\n  ros__parameters: {candidates: [8\n", "cannot read parameter file"),
    (None, "cannot read parameter file"),
], ids=["misspelt", "wrong-node", "malformed", "missing"])
def test_a_bad_parameter_file_ends_startup_with_one_line(domain, tmp_path, text, expected):
    params = tmp_path / "params.yaml"
    if text is not None:
        params.write_text(text)
    process = start(["-m", "difftraj_ros.ros.planner_node", "--ros-args", "--params-file", params,
                     "-p", f"mcap_dir:={tmp_path / 'log'}"], domain, tmp_path, "planner")
    assert finish(process, 60.0) == 2, output(process)
    _, err = output(process)
    assert err.count("\n") == 1 and err.startswith("error: ") and expected in err and str(params) in err, err


def test_the_planner_starts_without_a_log_when_it_cannot_open_one(domain, tmp_path):
    (tmp_path / "a_file").write_text("")
    process = start(["-m", "difftraj_ros.ros.planner_node", "--ros-args", "-p", f"mcap_dir:={tmp_path / 'a_file'}",
                     "-p", "replan_rate_hz:=0.0", "-p", "max_refinements:=3"], domain, tmp_path, "planner")
    try:
        assert wait_for(lambda: "planning:" in "".join(output(process)), 90.0, process), output(process)
        process.send_signal(signal.SIGTERM)
        assert finish(process, 20.0) == 0, output(process)[1][-3000:]
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert "cannot open a log" in "".join(output(process)) and "without a log" in "".join(output(process))


# --- 4. a SIGKILLed planner's log is recovered ---------------------------------------------------

KILLED_PLANNER = textwrap.dedent("""
    import sys, time
    import numpy as np
    import rclpy
    from difftraj_msgs.msg import LanderState
    from nav_msgs.msg import OccupancyGrid
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from difftraj_ros.ros import conversions as messages
    from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, RISK_MAP
    from difftraj_ros.ros.planner_node import PlannerNode
    from difftraj_ros.vehicle.problem import Problem
    from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field

    params = {**%(fast)r, "mcap_dir": sys.argv[1]}
    context = rclpy.Context()
    rclpy.init(context=context)
    planner = PlannerNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    node = Node("feeder", context=context)
    state_pub = node.create_publisher(LanderState, LANDER_STATE, 10)
    map_pub = node.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(planner)
    executor.add_node(node)
    deadline = time.monotonic() + 30
    while not (state_pub.get_subscription_count() and map_pub.get_subscription_count()):
        assert time.monotonic() < deadline, "no match"
        time.sleep(0.02)
    now = node.get_clock().now().to_msg()
    risk_map = RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng(0)))
    map_pub.publish(messages.risk_map_to_msg(risk_map, now, "map"))
    state_pub.publish(messages.state_to_msg(Problem().x0, now, "map"))
    while not planner.inputs.holds():
        assert time.monotonic() < deadline, "no inputs"
        executor.spin_once(timeout_sec=0.05)
    for _ in range(2):
        plan = planner.plan_now()
        print("plan", plan.status.name, plan.message, flush=True)
    print("PLANNED", flush=True)
    time.sleep(600)
""")


def test_a_sigkilled_planners_log_is_recovered_by_the_cli(domain, tmp_path):
    # Plans with state_timeout_s 0 so a slow plan on a loaded machine cannot make the second stale.
    script = tmp_path / "killed_planner.py"
    script.write_text(KILLED_PLANNER % {"fast": {**FAST, "state_timeout_s": 0.0}})
    log_dir = tmp_path / "log"
    process = start([script, log_dir], domain, tmp_path, "killed")
    try:
        planned = wait_for(lambda: "PLANNED" in output(process)[0], 120.0, process)
        assert planned and process.poll() is None, "no PLANNED: {}\n{}".format(*output(process))
        process.send_signal(signal.SIGKILL)
        assert process.wait(timeout=10) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    plans = re.findall(r"^plan (\w+)", output(process)[0], re.M)
    assert len(plans) == 2 and all(s.startswith("OK") for s in plans), output(process)

    log = only_log(log_dir)
    assert not has_footer(log)
    with pytest.raises(TruncatedLogError):
        read_messages(log)
    cut_bytes = log.read_bytes()

    def recover(*args):
        result = subprocess.run([sys.executable, "-m", "difftraj_ros.cli", "mcap", "recover", *map(str, args)],
                                cwd=REPO, env=ros_env(domain), capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        return result.stdout

    def check_recovered(path):
        assert has_footer(path)
        topics = topics_of(path)
        assert topics.count("/planner/trajectory") == 2 and topics.count("/planner/status") == 2, topics
        assert {"/lander/state", "/landing/risk_map", "/planner/plan_candidates", "/planner/path"} <= set(topics)
        for logged in read_messages(path, topics=["/planner/trajectory"]):
            messages.trajectory_from_msg(decode(logged))   # whole, decodable plans

    out_path = tmp_path / "recovered.mcap"
    stdout = recover(log, "--out", out_path)
    assert re.search(r"recovered (\d+) messages", stdout)
    check_recovered(out_path)
    assert log.read_bytes() == cut_bytes   # --out leaves the source alone

    stdout = recover(log)
    count = int(re.search(r"recovered (\d+) messages", stdout).group(1))
    check_recovered(log)
    assert count == len(topics_of(log)) == len(topics_of(out_path))
    backup = log.with_name(log.name + ".bak")
    assert backup.read_bytes() == cut_bytes and not has_footer(backup)
    assert not log.with_name(log.name + ".recovering").exists()


GOAL_CLIENT = textwrap.dedent("""
    import time
    import numpy as np
    import rclpy
    from difftraj_msgs.action import PlanLanding
    from difftraj_msgs.msg import LanderState
    from nav_msgs.msg import OccupancyGrid
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field
    from difftraj_ros.ros import conversions as messages
    from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, PLAN_ACTION, RISK_MAP
    from difftraj_ros.vehicle.problem import Problem

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("goal_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    map_pub = node.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
    map_pub.publish(messages.risk_map_to_msg(RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng(0))),
                                             node.get_clock().now().to_msg(), "map"))
    client = ActionClient(node, PlanLanding, PLAN_ACTION)
    assert client.wait_for_server(timeout_sec=60.0), "no action server"
    feedback = []
    goal = PlanLanding.Goal(state=messages.state_to_msg(Problem().x0, node.get_clock().now().to_msg(), "map"),
                            use_state=True, deadline_s=30.0)

    def spin_until(condition, timeout):
        end = time.monotonic() + timeout
        while not condition() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return condition()

    for _ in range(50):   # the map is transient local: a goal before it arrives ends NO_INPUT at once
        sent = client.send_goal_async(goal, feedback_callback=feedback.append)
        assert spin_until(sent.done, 30.0) and sent.result().accepted, "goal not accepted"
        result = sent.result().get_result_async()
        if spin_until(lambda: feedback or result.done(), 60.0) and feedback:
            break
        time.sleep(0.2)
    print("PLANNING", flush=True)
    if spin_until(result.done, 60.0):
        r = result.result()
        print("RESULT", r.status, r.result.trajectory.status, r.result.trajectory.status_message, flush=True)
    else:
        print("NO RESULT", flush=True)
""")


def test_sigterm_during_a_slow_goal_delivers_its_aborted_result(domain, tmp_path):
    planner = start(["-m", "difftraj_ros.ros.planner_node", "--ros-args", "-p", f"mcap_dir:={tmp_path / 'log'}",
                     "-p", "replan_rate_hz:=0.0", "-p", "site_selection:=composition", "-p", "candidates:=400",
                     "-p", "steps:=50", "-p", "torch_threads:=1"], domain, tmp_path, "planner", discovery="LOCALHOST")
    script = tmp_path / "goal_client.py"
    script.write_text(GOAL_CLIENT)
    client = start([script], domain, tmp_path, "client", discovery="LOCALHOST")
    try:
        assert wait_for(lambda: "PLANNING" in output(client)[0], 120.0, client), "{}\n{}".format(*output(client))
        planner.send_signal(signal.SIGTERM)
        assert finish(planner, 30.0) == 0, output(planner)[1][-3000:]
        assert finish(client, 30.0) == 0, output(client)[1][-3000:]
    finally:
        for process in (planner, client):
            if process.poll() is None:
                process.kill()
                process.wait()
    [line] = [line for line in output(client)[0].splitlines() if line.startswith(("RESULT", "NO RESULT"))]
    # GoalStatus.STATUS_ABORTED, Trajectory.STATUS_CANCELED with the reason
    assert line.startswith("RESULT 6 15 aborted: the node is shutting down"), line


def test_a_second_planner_of_the_same_name_is_refused_with_one_line(domain, tmp_path):
    args = ["-m", "difftraj_ros.ros.planner_node", "--ros-args", "-p", "replan_rate_hz:=0.0"]
    first = start([*args, "-p", f"mcap_dir:={tmp_path / 'a'}"], domain, tmp_path, "first", discovery="LOCALHOST")
    try:
        assert wait_for(lambda: "planning:" in "".join(output(first)), 120.0, first), output(first)
        second = start([*args, "-p", f"mcap_dir:={tmp_path / 'b'}"], domain, tmp_path, "second",
                       discovery="LOCALHOST")
        assert finish(second, 120.0) == 2
        out, err = output(second)
        refusal = err.strip().splitlines()[-1]   # after configure's one "planning: ..." line
        assert refusal.startswith("error: node: another node named /planner is already running"), err
        assert "Traceback" not in err and err.count("error:") == 1, err
        assert first.poll() is None   # the first one goes on
    finally:
        first.send_signal(signal.SIGTERM)
        finish(first, 30.0)


# --- 5. the demo main job ------------------------------------------------------------------------

PLAN_OK = re.compile(r"^plan {10}(OK|OK_COLD_START)(\s|$)", re.M)


def run_demo_process(domain, tmp_path, *args):
    out_dir = tmp_path / "demo"
    process = start(["-m", "difftraj_ros.cli", "demo", "--out", out_dir, "--param", "candidates=8", *args],
                    domain, tmp_path, "demo")
    code = finish(process, 180.0)
    out, err = output(process)
    assert code == 0, f"{out}\n{err[-3000:]}"
    assert PLAN_OK.search(out), out
    return out_dir, out


def test_the_demo_plans_writes_a_figure_and_a_log(domain, tmp_path):
    out_dir, out = run_demo_process(domain, tmp_path)
    figure = out_dir / "plan.png"
    assert figure.read_bytes()[:8] == PNG_SIGNATURE and figure.stat().st_size > 1000
    log = only_log(out_dir)
    assert "/planner/trajectory" in read_everywhere(log)   # rosbags and mcap open `make demo`'s log
    assert str(log) in out   # the summary names the log


@pytest.mark.skipif(not BUNDLED_BAG.is_file(), reason=f"no bundled bag at {BUNDLED_BAG}")
def test_the_demo_plans_from_the_bundled_bag(domain, tmp_path):
    out_dir, _ = run_demo_process(domain, tmp_path, "--bundled-bag")
    assert "/planner/trajectory" in topics_of(only_log(out_dir))
