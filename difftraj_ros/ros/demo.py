"""The main job on the bundled defaults: a whole planning graph in one process, one plan.

``difftraj demo`` starts the perception stand-in (:mod:`risk_map_publisher`, obstacles from
``config/obstacles.json`` when present), the vehicle stand-in (:mod:`lander_state_publisher`,
the default problem's initial state) and the :mod:`planner_node` on one executor — or, with
``--bag``, replays a recorded bag's inputs instead of the two stand-ins; with ``--keep-outs FILE``
also the keep-out stand-in (:mod:`keep_out_publisher`). It asks the planner
for one plan through the ``planner/plan`` service, waits for the published trajectory, prints a
summary and writes ``plan.png`` (risk map, candidates, plan) beside the planner's MCAP log.
"""

import time
from dataclasses import dataclass
from pathlib import Path

from difftraj_msgs.msg import Trajectory
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from difftraj_ros.figures.plan import plot_plan
from difftraj_ros.ros import inputs
from difftraj_ros.ros.interfaces import LANDER_STATE, PLAN_SERVICE, RISK_MAP, TRAJECTORY
from difftraj_ros.ros.keep_out_publisher import KeepOutPublisher
from difftraj_ros.ros.lander_state_publisher import LanderStatePublisher
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.ros.replay import BagReplayer
from difftraj_ros.ros.risk_map_publisher import RiskMapPublisher
from difftraj_ros.ros.runner import in_process_graph

DEFAULT_OBSTACLES = Path("config/obstacles.json")
BUNDLED_BAG = Path(__file__).resolve().parents[1] / "bags" / "example.mcap"
INPUT_TOPICS = ("/" + LANDER_STATE, "/" + RISK_MAP)


@dataclass
class DemoResult:
    plan: object          # planner.Plan
    trajectory_msg: object
    log_path: Path
    figure_path: Path
    seconds: float


def run_demo(out_dir="out/demo", bag=None, planner_parameters=None, timeout_s=300.0, keep_outs_file=None):
    """Run the graph until one plan is published (or ``timeout_s``); returns a :class:`DemoResult`.
    ``keep_outs_file``: the keep-out volumes the :mod:`keep_out_publisher` stand-in publishes (None: none)."""
    out_dir = Path(out_dir)
    start = time.perf_counter()
    with in_process_graph() as (context, executor):
        # A demo on a shared or slow machine should show a plan, not the flight deadline: 30 s.
        overrides = {"mcap_dir": str(out_dir), "replan_rate_hz": 0.0, "deadline_s": 30.0, **(planner_parameters or {})}
        if bag is not None:
            overrides["state_timeout_s"] = 0.0   # recorded stamps are old by design
        # Each node joins the executor as soon as it exists, so it is destroyed (its log closed) on any error.
        parameters = [Parameter(k, value=v) for k, v in overrides.items()]
        planner = PlannerNode(context=context, parameter_overrides=parameters)
        executor.add_node(planner)
        client_node = Node("difftraj_demo", context=context)
        executor.add_node(client_node)
        received = []
        client_node.create_subscription(Trajectory, TRAJECTORY, received.append, 10)
        if bag is None:
            obstacles = ([Parameter("obstacles_file", value=str(DEFAULT_OBSTACLES))]
                         if DEFAULT_OBSTACLES.is_file() else [])
            executor.add_node(RiskMapPublisher(context=context, parameter_overrides=obstacles))
            executor.add_node(LanderStatePublisher(context=context))
        else:
            BagReplayer(client_node, bag, topics=list(INPUT_TOPICS)).wait_for_subscribers(5.0)
        if keep_outs_file:
            executor.add_node(KeepOutPublisher(context=context, parameter_overrides=[
                Parameter("keep_outs_file", value=str(keep_outs_file))]))
        deadline = time.monotonic() + timeout_s
        waiting_keep_outs = lambda: keep_outs_file and planner.keep_outs.current()[1] is None  # noqa: E731
        while not planner.inputs.holds() or waiting_keep_outs():
            _spin_until(executor, deadline, "the lander state and the risk map (and the keep-outs)")
        client = client_node.create_client(Trigger, PLAN_SERVICE)
        future = client.call_async(Trigger.Request())
        while not future.done():
            _spin_until(executor, deadline, "the plan")
        while future.result().success and not received:
            _spin_until(executor, deadline, "the published trajectory")
        plan = planner.last_plan
        log_path = planner.log.path if planner.log else None
        figure = plot_plan(planner.inputs.latest(inputs.RISK_MAP).value, plan, planner.planner.config.risk_threshold,
                           planner.planner.config.glideslope_deg, out_dir / "plan.png", planner.keep_outs.current()[0])
        planner.close_log()
        return DemoResult(plan, received[0] if received else None, log_path, figure, time.perf_counter() - start)


def _spin_until(executor, deadline, what):
    if time.monotonic() > deadline:
        raise TimeoutError(f"demo: no {what} before the timeout")
    executor.spin_once(timeout_sec=0.05)


def format_summary(result):
    """A few lines about the demo's plan for the terminal."""
    plan = result.plan
    lines = [f"plan          {plan.status.name}" + (f" ({plan.message})" if plan.message else "")]
    if plan.status.accepted:
        site = plan.landing_site
        lines += [
            f"landing site  ({site[0]:.3f}, {site[1]:.3f}), risk {plan.landing_risk:.4f}",
            f"t_f           {plan.t_f:.4f}   fuel {plan.fuel:.4f}   SCvx iterations {plan.scvx_iterations}   "
            f"propagation error {plan.propagation_error:.2e}",
        ]
    lines += [
        f"stage         {plan.stage or '-'}; candidates {len(plan.candidates)} sampled, {plan.refinements} "
        "SCvx solves" + (f", plan from candidate {plan.selected}" if plan.selected >= 0 else ""),
        f"time          sampling {plan.time_sampling:.3f} s, ranking {plan.time_ranking:.3f} s, "
        f"refining {plan.time_refining:.3f} s; whole demo {result.seconds:.1f} s",
        f"MCAP log      {result.log_path} ({result.log_path.stat().st_size / 1024:.0f} KiB)"
        if result.log_path else "MCAP log      off",
        f"figure        {result.figure_path}",
    ]
    return "\n".join(lines)


def exit_code(result):
    return 0 if result.plan.status.accepted else 1

