"""Every declared parameter of the ``planner`` executable set to extreme values at runtime, under a
memory cap (issue 28): each set is answered within 1 s, the process lives, and a plan is answered
afterwards. And a storm of random sets while plans run leaves ``planner/plan`` answering: the
figures are printed (``pytest -s``; docs/measurements.md).

The planner runs as its own process (``RLIMIT_AS`` set before anything is imported); this process
is the client, through the real parameter service. Discovery is limited to this machine on a domain
id that ``domain_coordinator`` reserves.
"""

import math
import os
import random
import statistics
import subprocess
import sys
import time
from pathlib import Path

import domain_coordinator
import numpy as np
import pytest
import rclpy
from difftraj_msgs.msg import LanderState
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from ros_support import spin_until
from std_srvs.srv import Trigger

from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, PLAN_SERVICE, RISK_MAP
from difftraj_ros.ros.parameters import declarations
from difftraj_ros.vehicle.problem import Problem

REPO = Path(__file__).resolve().parents[2]
# Idle, the planner maps 1.3 GB (VmPeak); scvx.rk4_substeps 1e9 once asked for 15 GiB in one array.
MEMORY_CAP = 4 * 2**30
PLANNER = ("import resource, sys\n"
           f"resource.setrlimit(resource.RLIMIT_AS, ({MEMORY_CAP}, {MEMORY_CAP}))\n"
           "from difftraj_ros.ros.planner_node import main\n"
           "sys.exit(main())\n")
FAST = {"candidates": 16, "max_refinements": 3, "deadline_s": 10.0, "replan_rate_hz": 0.0,
        "site_selection": "composition", "risk_threshold": 0.2}
ANSWER_S = 1.0    # every set is answered within this
LONG = "x" * 5000


@pytest.fixture
def planner(tmp_path, monkeypatch):
    """``(client, process)``: the planner executable under the memory cap and a client node of this process."""
    with domain_coordinator.domain_id() as domain:
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH")
                   or sys.prefix, PYTHONUNBUFFERED="1")
        overrides = [a for name, value in {**FAST, "mcap_dir": str(tmp_path / "log")}.items()
                     for a in ("-p", f"{name}:={value}")]
        with open(tmp_path / "planner.out", "w") as out:
            process = subprocess.Popen([sys.executable, "-c", PLANNER, "--ros-args", *overrides], cwd=REPO, env=env,
                                       stdout=out, stderr=subprocess.STDOUT)
        client = Client(domain)
        try:
            assert client.ready(process), (tmp_path / "planner.out").read_text()[-3000:]
            yield client, process
        finally:
            client.close()
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()


class Client:
    """A node on the planner's domain: its parameter and plan services, and its inputs."""

    def __init__(self, domain):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("fuzzer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.set_client = self.node.create_client(SetParameters, "/planner/set_parameters")
        self.atomic_client = self.node.create_client(SetParametersAtomically, "/planner/set_parameters_atomically")
        self.get_client = self.node.create_client(GetParameters, "/planner/get_parameters")
        self.plan_client = self.node.create_client(Trigger, "/" + PLAN_SERVICE)
        self.state_pub = self.node.create_publisher(LanderState, "/" + LANDER_STATE, 10)
        self.map_pub = self.node.create_publisher(OccupancyGrid, "/" + RISK_MAP, MAP_QOS)

    def ready(self, process, timeout=120.0):
        """Wait for the planner's services and the input topics to match (startup loads the model)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and process.poll() is None:
            if (self.set_client.service_is_ready() and self.plan_client.service_is_ready()
                    and self.state_pub.get_subscription_count() and self.map_pub.get_subscription_count()):
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return False

    def call(self, client, request, timeout):
        """``(seconds, response or None)`` of one service call."""
        start = time.perf_counter()
        future = client.call_async(request)
        spin_until(self.executor, future.done, timeout)
        return time.perf_counter() - start, future.result() if future.done() else None

    def set(self, name, value):
        """``(seconds, SetParametersResult or None)`` of setting one parameter."""
        request = SetParameters.Request(parameters=[_message(name, value)])
        seconds, response = self.call(self.set_client, request, 30.0)
        return seconds, response.results[0] if response is not None else None

    def get(self, name):
        """The value of parameter ``name`` as the planner answers it."""
        _, response = self.call(self.get_client, GetParameters.Request(names=[name]), 30.0)
        return parameter_value_to_python(response.values[0])

    def send_inputs(self):
        now = self.node.get_clock().now().to_msg()
        self.map_pub.publish(messages.risk_map_to_msg(RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1), now, "map"))
        self.state_pub.publish(messages.state_to_msg(Problem().x0, now, "map"))
        spin_until(self.executor, lambda: False, 0.3)   # let them arrive (the planner polls every 0.1 s)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def _message(name, value):
    if isinstance(value, float):   # NaN and inf keep their type (Parameter infers it from the value)
        return Parameter(name, Parameter.Type.DOUBLE, value).to_parameter_msg()
    return Parameter(name, value=value).to_parameter_msg()


def extremes(default):
    """The issue's extreme values for a parameter of ``default``'s type, and a 5,000-character string."""
    if isinstance(default, list):
        return [[value] * len(default) for value in extremes(default[0])[:-1]] + [LONG]
    if isinstance(default, bool):
        return [LONG]
    if isinstance(default, int):
        return [10**9, -10**9, LONG]
    if isinstance(default, float):
        return [1e12, -1e12, math.nan, math.inf, -math.inf, LONG]
    return [LONG]


def test_extreme_values_of_every_parameter_are_answered_at_once_and_the_node_plans_on(planner):
    client, process = planner
    slowest, accepted = 0.0, []
    for name, (_, default) in declarations().items():
        for value in extremes(default):
            seconds, result = client.set(name, value)
            assert result is not None and seconds <= ANSWER_S, (name, str(value)[:20], seconds)
            assert result.successful or "\n" not in result.reason.strip(), (name, result.reason)   # one line
            slowest = max(slowest, seconds)
            if result.successful:
                accepted.append(name)
    assert process.poll() is None
    # Only free text takes any string (model_path must name a model file), and seed 1e9 is a seed.
    assert set(accepted) <= {"frame_id", "mcap_dir", "seed"}, accepted
    for name in accepted:
        assert client.set(name, declarations()[name][1])[1].successful
    client.send_inputs()
    _, response = client.call(client.plan_client, Trigger.Request(), 120.0)
    assert response is not None and response.message.startswith("plan "), response
    assert process.poll() is None
    print(f"\nslowest set answered in {slowest * 1e3:.0f} ms")


def random_value(name, spec, default, rng, tmp_path):
    """An in-range value (60 %), one just outside the range (20 %), or an extreme one."""
    draw = rng.random()
    if draw >= 0.8 or name == "model_path":
        return rng.choice(extremes(default))
    if isinstance(default, bool):
        return rng.random() < 0.5
    if isinstance(default, str):
        choices = spec.choices or {"mcap_dir": (str(tmp_path / "storm"), ""), "frame_id": ("map", "other")}[name]
        return rng.choice(choices)
    low, high = spec.low, spec.high
    if name == "deadline_s":
        high = 5.0   # a plan holds the planner up to its deadline: the storm keeps them short
    if draw >= 0.6:
        value = rng.choice((low - (high - low) * 0.1 - 1, high + (high - low) * 0.1 + 1))
    elif low > 0 and high / low > 100:
        value = math.exp(rng.uniform(math.log(low), math.log(high)))
    else:
        value = rng.uniform(low, high)
    entry = round(value) if isinstance(default, int) or (isinstance(default, list) and
                                                          isinstance(default[0], int)) else float(value)
    return [entry] * len(default) if isinstance(default, list) else entry


def plan_times(client, count):
    """``(seconds, message)`` of ``count`` planner/plan calls, fresh inputs before each."""
    out = []
    for _ in range(count):
        client.send_inputs()
        seconds, response = client.call(client.plan_client, Trigger.Request(), 120.0)
        assert response is not None, "planner/plan got no answer"
        out.append((seconds, response.message))
    return out


# A set switching between the bundled student and the energy teacher loads the teacher while it is
# validated (1.8 s measured at load 7.5; then it stays loaded): not held to ANSWER_S.
MODEL_SWITCH = "composition.mcmc.kind"


def test_a_storm_of_random_sets_during_plans_leaves_the_plan_service_answering(planner, tmp_path):
    client, process = planner
    before = plan_times(client, 2)
    rng, declared = random.Random(0), declarations()
    names = list(declared)
    set_times, applied, plans, in_flight = [], 0, 0, None
    for _ in range(300):
        if in_flight is None or in_flight.done():
            plans += in_flight is not None
            client.send_inputs()
            in_flight = client.plan_client.call_async(Trigger.Request())
        name = rng.choice(names)
        spec, default = declared[name]
        value = random_value(name, spec, default, rng, tmp_path)
        seconds, result = client.set(name, value)
        assert result is not None and process.poll() is None, (name, str(value)[:20], process.poll())
        set_times.append((seconds, name, str(value)[:12], result.successful))
        applied += result.successful
    assert spin_until(client.executor, in_flight.done, 120.0), "the last plan of the storm got no answer"
    restore = SetParametersAtomically.Request(parameters=[
        _message(name, {**FAST, "mcap_dir": str(tmp_path / "log")}.get(name, default))
        for name, (_, default) in declared.items() if name != "autostart"])
    _, response = client.call(client.atomic_client, restore, 30.0)
    assert response is not None and response.result.successful, response
    # The first plan waits for the build of the restored configuration; inputs sent before it went in
    # force were judged by the storm's last one (frame, timeouts).
    after = plan_times(client, 3)
    assert process.poll() is None
    peak = next(line for line in Path(f"/proc/{process.pid}/status").read_text().splitlines()
                if line.startswith("VmHWM"))
    times = sorted(set_times, reverse=True)
    median = statistics.median(t for t, *_ in times)
    print(f"\n300 sets ({applied} applied) during {plans} plans: set answered median {median * 1e3:.0f} ms, "
          f"slowest {[(round(t, 2), *rest) for t, *rest in times[:4]]}; planner/plan before the storm "
          f"{[(round(t, 2), m[:24]) for t, m in before]}, after {[(round(t, 2), m[:24]) for t, m in after]}; "
          f"planner {peak}")
    assert max(t for t, name, *_ in times if name != MODEL_SWITCH) <= ANSWER_S
    assert all(seconds <= 2 * FAST["deadline_s"] for seconds, _ in after)   # within a plan's own budget


def resident_mib(pid):
    """The process's resident set (VmRSS), MiB."""
    line = next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("VmRSS"))
    return int(line.split()[1]) / 1024


WEIGHTS = 300          # distinct scvx.virtual_control_weight sets (issue 34: 1,000 took RSS from 309 to 3,783 MiB)
GROWTH_MIB = 250       # the most the planner may grow over them


@pytest.mark.slow
def test_distinct_virtual_control_weights_during_10_hz_plans_keep_memory_bounded(planner):
    """The SCvx sub-problem cache once kept one problem per distinct weight; now every set is built and in
    force (the value read back), plans go on at 10 Hz, and the planner grows by at most GROWTH_MIB."""
    client, process = planner
    assert client.set("replan_rate_hz", 10.0)[1].successful
    assert client.set("state_timeout_s", 0.0)[1].successful   # a plan on the loaded machine can outlast 1 s
    weights = np.geomspace(2.0, 5e6, WEIGHTS + 10)
    for weight in weights[:10]:   # the first builds allocate what any build needs (torch, Clarabel)
        assert client.set("scvx.virtual_control_weight", float(weight))[1].successful
    plan_times(client, 1)
    before = resident_mib(process.pid)
    start = time.monotonic()
    for index, weight in enumerate(weights[10:]):
        if index % 10 == 0:
            client.send_inputs()
        seconds, result = client.set("scvx.virtual_control_weight", float(weight))
        assert result is not None and result.successful, (weight, result)
        spin_until(client.executor, lambda: False, 0.05)   # a timer plan in between: each set built
    # The timer off (at 10 Hz on a loaded machine planner/plan mostly answers busy): the first call may still
    # meet a timer plan (busy) or wait for every set answered before it; the next one plans.
    assert client.set("replan_rate_hz", 0.0)[1].successful
    (_, first), (seconds, message) = plan_times(client, 2)
    after = resident_mib(process.pid)
    read_back = client.get("scvx.virtual_control_weight")
    print(f"\n{WEIGHTS} distinct weights in {time.monotonic() - start:.0f} s: RSS {before:.0f} -> {after:.0f} MiB; "
          f"last plan {message[:40]!r} in {seconds:.2f} s")
    assert process.poll() is None and first.startswith(("plan ", "busy")) and ": OK" in message, (first, message)
    assert read_back == float(weights[-1])
    assert after - before <= GROWTH_MIB
