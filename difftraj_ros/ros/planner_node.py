"""The ``planner`` ROS 2 node: a thin adapter around :class:`planner.Planner`.

Subscribes ``lander/state`` (difftraj_msgs/LanderState) and ``landing/risk_map``
(nav_msgs/OccupancyGrid, transient local); plans at ``replan_rate_hz`` while both are fresh and
on the ``planner/plan`` service (std_srvs/Trigger); publishes

- ``planner/trajectory`` (difftraj_msgs/Trajectory): accepted plans only,
- ``planner/status`` (difftraj_msgs/PlanStatus): every attempt, with the reason when rejected,
- ``planner/path`` (nav_msgs/Path) and ``planner/candidates`` (visualization_msgs/MarkerArray),
- ``planner/plan_candidates`` (difftraj_msgs/PlanCandidates): every sample with its score,
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): input rejections and plan outcomes,

and logs every attempt (its inputs and outputs) to one MCAP file per run in ``mcap_dir``.
A bad message or a failing plan never stops the node: it publishes a status instead.
"""

import math
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from difftraj_msgs.msg import LanderState, PlanCandidates, PlanStatus as PlanStatusMsg, Trajectory
from nav_msgs.msg import OccupancyGrid, Path as PathMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from difftraj_ros.ros import conversions as messages
from difftraj_ros.diffusion.checkpoint import ModelFileError
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.ros.mcap_log import McapLog
from difftraj_ros.ros.runner import run_node
from difftraj_ros.planning.planner import Plan, Planner, PlanStatus
from difftraj_ros.ros.parameters import default_parameters, from_parameters
from difftraj_ros.scvx.solver import estimate_t_f

NODE_NAME = "planner"
MAP_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


class PlannerNode(Node):
    """The planner node. ``pipeline`` overrides ``model_path`` (tests share one loaded model)."""

    def __init__(self, pipeline=None, **node_options):
        super().__init__(NODE_NAME, **node_options)
        for name, value in default_parameters().items():
            self.declare_parameter(name, value)
        self.settings, config = from_parameters(self._parameter_values())
        torch.set_num_threads(self.settings.torch_threads)
        self.pipeline = pipeline or TrajectoryPipeline.from_file(self.settings.model_path or None)
        self.planner = Planner(self.pipeline, config)
        self.planner.warm_up()

        self.state_msg = self.risk_map_msg = None
        self.state = self.risk_map = None
        self.state_received = None   # time.perf_counter() at arrival
        self.plan_id = 0
        self.last_plan = None
        self._logged_map = None

        self.create_subscription(LanderState, "lander/state", self._on_state, 10)
        self.create_subscription(OccupancyGrid, "landing/risk_map", self._on_risk_map, MAP_QOS)
        self.trajectory_pub = self.create_publisher(Trajectory, "planner/trajectory", 10)
        self.status_pub = self.create_publisher(PlanStatusMsg, "planner/status", 10)
        self.path_pub = self.create_publisher(PathMsg, "planner/path", 10)
        self.markers_pub = self.create_publisher(MarkerArray, "planner/candidates", 10)
        self.candidates_pub = self.create_publisher(PlanCandidates, "planner/plan_candidates", 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "planner/plan", self._on_plan_request)
        self.timer = None
        self._start_timer()
        self.log = self._open_log(self.settings.mcap_dir)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"planning with {config.candidates} candidates, {config.sampler} {config.steps} steps, "
            f"replan {self.settings.replan_rate_hz:g} Hz; log: {self.log.path if self.log else 'off'}")

    # --- parameters -------------------------------------------------------------------------

    def _parameter_values(self, changes=()):
        values = {name: self.get_parameter(name).value for name in default_parameters()}
        values.update({p.name: p.value for p in changes})
        return values

    def _on_set_parameters(self, changes):
        try:
            settings, config = from_parameters(self._parameter_values(changes))
            pipeline = self.pipeline
            if settings.model_path != self.settings.model_path:
                pipeline = TrajectoryPipeline.from_file(settings.model_path or None)
            new_log = self._open_log(settings.mcap_dir) if settings.mcap_dir != self.settings.mcap_dir else None
        except (ConfigError, ModelFileError, ValueError, TypeError, OSError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        old = self.settings
        self.settings, self.pipeline = settings, pipeline
        self.planner = Planner(pipeline, config)
        torch.set_num_threads(settings.torch_threads)
        if settings.replan_rate_hz != old.replan_rate_hz:
            self._start_timer()
        if settings.mcap_dir != old.mcap_dir:
            self.close_log()
            self.log = new_log
        return SetParametersResult(successful=True)

    def _start_timer(self):
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.settings.replan_rate_hz > 0:
            self.timer = self.create_timer(1.0 / self.settings.replan_rate_hz, self._on_timer)

    # --- inputs -----------------------------------------------------------------------------

    def _on_state(self, msg):
        try:
            self._check_frame("lander state", msg.header.frame_id)
            self.state = messages.state_from_msg(msg)
        except messages.InvalidMessage as exc:
            self._reject_input("lander state", exc)
            return
        self.state_msg, self.state_received = msg, time.perf_counter()

    def _on_risk_map(self, msg):
        try:
            self._check_frame("risk map", msg.header.frame_id)
            self.risk_map = messages.risk_map_from_msg(msg)
        except messages.InvalidMessage as exc:
            self._reject_input("risk map", exc)
            return
        self.risk_map_msg = msg

    def _check_frame(self, what, frame_id):
        if frame_id != self.settings.frame_id:
            raise messages.InvalidMessage("header.frame_id", f"{what} is in frame {frame_id!r}, "
                                                             f"expected {self.settings.frame_id!r}")

    def _reject_input(self, what, exc):
        reason = f"{what} rejected: {exc}"
        self.get_logger().warning(reason, throttle_duration_sec=1.0)
        self._publish_diagnostics(DiagnosticStatus.WARN, reason, {})
        status = self._status_msg(Plan(PlanStatus.INVALID_INPUT, reason), 0.0)
        self.status_pub.publish(status)
        self._log([("/planner/status", status, False)])

    def _staleness(self):
        """Why the inputs cannot be planned from now, or None."""
        if self.state is None or self.risk_map is None:
            missing = [name for name, value in (("lander state", self.state), ("risk map", self.risk_map))
                       if value is None]
            return PlanStatus.NO_INPUT, "no " + " and no ".join(missing) + " received yet"
        now = self.get_clock().now().nanoseconds * 1e-9
        for what, msg, limit in (("lander state", self.state_msg, self.settings.state_timeout_s),
                                 ("risk map", self.risk_map_msg, self.settings.risk_map_timeout_s)):
            age = now - messages.stamp_to_seconds(msg.header.stamp)
            if limit > 0 and not -limit <= age <= limit:
                return PlanStatus.STALE_INPUT, f"{what} stamp is {age:.3g} s old (limit {limit:g} s)"
        return None

    # --- triggers ---------------------------------------------------------------------------

    def _on_timer(self):
        self.plan_now()

    def _on_plan_request(self, request, response):
        plan = self.plan_now()
        response.success = plan.status.accepted
        response.message = f"plan {self.plan_id}: {plan.status.name}" + (f": {plan.message}" if plan.message else "")
        return response

    def plan_now(self):
        """One planning attempt on the latest inputs; publishes and logs it; returns the Plan."""
        self.plan_id += 1
        start = time.perf_counter()
        blocked = self._staleness()
        if blocked is not None:
            plan = Plan(*blocked)
        else:
            try:
                plan = self.planner.plan(self.state, self.risk_map)
            except Exception as exc:  # noqa: BLE001 -- the node keeps serving; the reason goes out
                plan = self._internal_error(exc)
        try:
            self._publish(plan, start)
        except Exception as exc:  # noqa: BLE001
            plan = self._internal_error(exc)
            self._publish(plan, start)
        self.last_plan = plan
        return plan

    def _internal_error(self, exc):
        self.get_logger().error(f"plan {self.plan_id} failed: {exc!r}")
        return Plan(PlanStatus.FAILED, f"internal error: {exc!r}")

    # --- outputs ----------------------------------------------------------------------------

    def _publish(self, plan, start):
        stamp = self.get_clock().now().to_msg()
        frame = self.settings.frame_id
        records = []
        if self.state_msg is not None and plan.status not in (PlanStatus.NO_INPUT, PlanStatus.STALE_INPUT):
            records.append(("/lander/state", self.state_msg, False))
            if self.risk_map_msg is not self._logged_map:
                records.append(("/landing/risk_map", self.risk_map_msg, True))
                self._logged_map = self.risk_map_msg
        if len(plan.candidates):
            candidates = self._candidates_msg(plan, stamp)
            self.candidates_pub.publish(candidates)
            self.markers_pub.publish(messages.candidate_markers(
                np.nan_to_num(plan.candidates), plan.candidate_risks, stamp, frame, selected=plan.selected))
            if self.settings.log_candidates:
                records.append(("/planner/plan_candidates", candidates, False))
        if plan.status.accepted:
            trajectory = self._trajectory_msg(plan, stamp)
            path = messages.path_msg(plan.trajectory, stamp, frame)
            self.trajectory_pub.publish(trajectory)
            self.path_pub.publish(path)
            records += [("/planner/trajectory", trajectory, False), ("/planner/path", path, False)]
        total = time.perf_counter() - start
        status = self._status_msg(plan, total)
        self.status_pub.publish(status)
        records.append(("/planner/status", status, False))
        level = DiagnosticStatus.OK if plan.status.accepted else (
            DiagnosticStatus.WARN if plan.status in (PlanStatus.NO_INPUT, PlanStatus.STALE_INPUT)
            else DiagnosticStatus.ERROR)
        self._publish_diagnostics(level, f"plan {self.plan_id}: {plan.status.name}"
                                  + (f": {plan.message}" if plan.message else ""),
                                  {"plan_id": self.plan_id, "t_f": plan.t_f, "landing_risk": plan.landing_risk,
                                   "scvx_iterations": plan.scvx_iterations, "time_sampling": plan.time_sampling,
                                   "time_ranking": plan.time_ranking, "time_refining": plan.time_refining,
                                   "time_total": total})
        self._log(records)

    def _trajectory_msg(self, plan, stamp):
        return messages.trajectory_to_msg(
            plan.trajectory, plan.t_f, stamp=stamp, frame_id=self.settings.frame_id, plan_id=self.plan_id,
            status=int(plan.status), status_message=plan.message, input_stamp=self.state_msg.header.stamp,
            landing_risk=_finite(plan.landing_risk), scvx_iterations=plan.scvx_iterations,
            virtual_control_norm=_finite(plan.virtual_control_norm), propagation_error=_finite(plan.propagation_error),
            candidates_sampled=len(plan.candidates), time_sampling=plan.time_sampling,
            time_ranking=plan.time_ranking, time_refining=plan.time_refining)

    def _candidates_msg(self, plan, stamp):
        msg = PlanCandidates()
        msg.header.stamp, msg.header.frame_id, msg.plan_id = stamp, self.settings.frame_id, self.plan_id
        # A diverged sample may hold NaN; messages carry it as 0 (its score marks it inadmissible).
        for trajectory, risk in zip(np.nan_to_num(plan.candidates), plan.candidate_risks):
            t_f = max(_finite(estimate_t_f(trajectory)), 0.0)   # a diverged sample can imply t_f < 0
            msg.candidates.append(messages.trajectory_to_msg(
                trajectory, t_f, stamp=stamp, frame_id=self.settings.frame_id, plan_id=self.plan_id,
                status=int(PlanStatus.CANDIDATE), landing_risk=_finite(float(risk)),
                candidates_sampled=len(plan.candidates)))
        msg.scores = [float(s) for s in plan.scores]
        msg.selected = int(plan.selected)
        return msg

    def _status_msg(self, plan, total):
        msg = PlanStatusMsg()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.settings.frame_id
        msg.plan_id, msg.status, msg.status_message = self.plan_id, int(plan.status), plan.message
        msg.accepted = plan.status.accepted
        msg.candidates_sampled, msg.candidates_refined = len(plan.candidates), plan.refinements
        msg.time_sampling, msg.time_ranking = plan.time_sampling, plan.time_ranking
        msg.time_refining, msg.time_total = plan.time_refining, total
        return msg

    def _publish_diagnostics(self, level, message, values):
        stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(messages.plan_diagnostics(f"{NODE_NAME}: planning", level, message, values, stamp))

    # --- MCAP log -----------------------------------------------------------------------------

    def _open_log(self, directory):
        if not directory:
            return None
        name = datetime.now(timezone.utc).strftime("planner_%Y%m%dT%H%M%S_%fZ.mcap")
        return McapLog(Path(directory) / name)

    def _log(self, records):
        """Write one attempt's messages, then flush: a crash loses at most the attempt in flight."""
        if self.log is None:
            return
        now = time.time_ns()
        try:
            for topic, msg, transient_local in records:
                self.log.write(topic, msg, log_time_ns=now, transient_local=transient_local)
            self.log.flush()
        except OSError as exc:
            self.get_logger().error(f"MCAP log {self.log.path}: {exc}; logging stops", throttle_duration_sec=5.0)
            self.log = None

    def close_log(self):
        if self.log is not None:
            self.log.close()
            self.log = None

    def destroy_node(self):
        self.close_log()
        return super().destroy_node()


def _finite(value):
    """NaN/inf (a quantity that does not apply) as 0.0 in messages."""
    return float(value) if math.isfinite(value) else 0.0


def main(argv=None):
    """Console script ``planner``: ``planner [--ros-args -p name:=value --params-file FILE]``."""
    return run_node(PlannerNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
